//! JSON kept as its serialised text between where it is made and the column it is stored
//! in.
//!
//! An evaluation's diagnostics travel from a worker's report through the engine's
//! bookkeeping to the store's writer: as a [`serde_json::Value`] tree that meant a
//! tree built, cloned on every hand-over and printed again for the `INSERT`, per
//! evaluation. A [`JsonText`] is the compact text (what `Value`'s `Display` prints, so
//! the stored bytes are unchanged) behind an `Arc`: cloning it is a reference count, and
//! the SQLite driver binds the `Arc<str>` without copying it.

use std::fmt;
use std::sync::Arc;

use serde_json::Value;

/// Compact JSON text of one value, as stored in a JSON column.
///
/// Made only from a [`Value`] (or from text this crate wrote the same way), so it is
/// always valid JSON in `Value`'s canonical form: keys in sorted order, no whitespace.
#[derive(Clone, PartialEq, Eq)]
pub struct JsonText(Arc<str>);

impl JsonText {
    /// Parse untrusted JSON text (e.g. from a worker) and keep it in canonical form:
    /// the text is validated and normalised exactly as storing its parsed `Value`
    /// would, with the tree dropped at once.
    pub fn parse(text: &str) -> serde_json::Result<Self> {
        Ok(JsonText::from(&serde_json::from_str::<Value>(text)?))
    }

    /// Text this crate has already written in canonical form (a compact object with its
    /// keys in sorted order, built from canonical parts).
    pub fn from_canonical(text: String) -> Self {
        debug_assert_eq!(
            serde_json::from_str::<Value>(&text)
                .map(|v| v.to_string())
                .as_deref()
                .ok(),
            Some(text.as_str()),
            "JsonText::from_canonical given non-canonical JSON"
        );
        JsonText(text.into())
    }

    /// The text.
    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// The shared text, to bind without a copy.
    pub fn shared(&self) -> Arc<str> {
        self.0.clone()
    }

    /// The value, parsed back.
    pub fn to_value(&self) -> Value {
        serde_json::from_str(&self.0).expect("a JsonText is valid JSON")
    }
}

impl From<&Value> for JsonText {
    fn from(v: &Value) -> Self {
        JsonText(v.to_string().into())
    }
}

impl From<Value> for JsonText {
    fn from(v: Value) -> Self {
        JsonText::from(&v)
    }
}

impl fmt::Debug for JsonText {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl fmt::Display for JsonText {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn parsed_text_is_what_the_value_prints() {
        let t = JsonText::parse(r#"{ "b": [1.5, -0.0, 2e-7], "a": {"z": null, "y": "é\n"} }"#)
            .expect("valid");
        let v: Value = serde_json::from_str(t.as_str()).expect("valid");
        assert_eq!(t.as_str(), v.to_string());
        assert_eq!(
            t.as_str(),
            r#"{"a":{"y":"é\n","z":null},"b":[1.5,-0.0,2e-7]}"#
        );
        assert_eq!(t.to_value(), v);
        assert_eq!(JsonText::from(&v), t);
    }

    #[test]
    fn invalid_text_is_refused() {
        assert!(JsonText::parse("{").is_err());
        assert!(JsonText::parse("").is_err());
        assert!(JsonText::parse("[1] 2").is_err());
    }

    #[test]
    fn from_a_value_is_its_display() {
        let v = json!({"steps": 1200, "engine": "chain"});
        assert_eq!(JsonText::from(v.clone()).as_str(), v.to_string());
    }
}
