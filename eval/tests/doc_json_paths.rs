//! Every JSON path into `campaigns.config_json` that the docs show names a key the
//! stored config really has: the store writes `config_json` as the serialised
//! [`CampaignConfig`], so a path is checked against that of `examples/paper.toml`.

use eval::CampaignConfig;
use serde_json::Value;

fn doc(name: &str) -> String {
    let path = format!("{}/../docs/{name}", env!("CARGO_MANIFEST_DIR"));
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"))
}

/// The paths of `json_extract(config_json, '$.a.b')` (SQLite) and
/// `config_json #>> '{a,b}'` (PostgreSQL) in `text`, as key lists.
fn config_paths(text: &str) -> Vec<Vec<String>> {
    let mut out = Vec::new();
    for (open, close, sep) in [
        ("json_extract(config_json, '$.", "'", '.'),
        ("config_json #>> '{", "}'", ','),
    ] {
        let mut rest = text;
        while let Some(i) = rest.find(open) {
            rest = &rest[i + open.len()..];
            let end = rest.find(close).expect("a closed path");
            out.push(rest[..end].split(sep).map(str::to_string).collect());
            rest = &rest[end..];
        }
    }
    out
}

#[test]
fn config_json_paths_in_the_docs_name_real_keys() {
    let text = std::fs::read_to_string(format!(
        "{}/../examples/paper.toml",
        env!("CARGO_MANIFEST_DIR")
    ))
    .expect("examples/paper.toml");
    let config = CampaignConfig::from_toml(&text).expect("the example is valid");
    let json = serde_json::to_value(&config).expect("serialisable");
    let mut checked = 0;
    for name in ["schema.md", "campaign.md", "analysis.md", "python.md"] {
        for path in config_paths(&doc(name)) {
            let mut v = &json;
            for key in &path {
                v = v.get(key).unwrap_or_else(|| {
                    panic!("docs/{name}: config_json has no {path:?} (no {key:?} in {v})")
                });
            }
            assert!(!matches!(v, Value::Null), "docs/{name}: {path:?} is null");
            checked += 1;
        }
    }
    assert!(checked >= 2, "the docs' config_json paths were not found");
}
