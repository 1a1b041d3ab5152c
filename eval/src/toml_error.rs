//! A TOML parse error as a bounded message. toml's own rendering echoes the whole
//! offending line (and a key or value it quotes in full), so one 5 KB line of a config
//! sent over gRPC made an error too large for a status header: the caller got
//! RESOURCE_EXHAUSTED instead of the INVALID_ARGUMENT that names the mistake. Here the
//! line is shown as a window of at most [`EXCERPT_BYTES`] around the error, and toml's
//! message is cut at [`MESSAGE_BYTES`], each cut marked with `…`.

/// Largest part of the offending line shown, bytes.
pub const EXCERPT_BYTES: usize = 200;
/// Largest part of toml's own message shown, bytes.
pub const MESSAGE_BYTES: usize = 300;
/// How much of the line before the error the window shows, bytes (when it must cut).
const BEFORE_BYTES: usize = 60;

/// `e`, raised parsing `text`, in toml's layout (position, the line with a caret under
/// the error, the message) with the line and the message bounded.
pub fn describe(text: &str, e: &toml::de::Error) -> String {
    let message = cut(e.message().trim_end(), MESSAGE_BYTES);
    let Some(span) = e.span() else {
        return format!("TOML parse error: {message}");
    };
    let at = floor_boundary(text, span.start.min(text.len()));
    let line_start = text[..at].rfind('\n').map_or(0, |i| i + 1);
    let line_end = text[at..].find('\n').map_or(text.len(), |i| at + i);
    let line = text[..at].matches('\n').count() + 1;
    let column = text[line_start..at].chars().count() + 1;
    let whole = &text[line_start..line_end];
    let offset = at - line_start;
    let from = if whole.len() <= EXCERPT_BYTES {
        0
    } else {
        floor_boundary(whole, offset.saturating_sub(BEFORE_BYTES))
    };
    let to = floor_boundary(whole, (from + EXCERPT_BYTES).min(whole.len()));
    let shown = whole[from..to].trim_end_matches('\r');
    let lead = if from > 0 { "…" } else { "" };
    let tail = if to < whole.len() { "…" } else { "" };
    let caret_at = lead.chars().count() + whole[from..offset.max(from)].chars().count();
    let span_end = floor_boundary(whole, (span.end.saturating_sub(line_start)).min(to));
    let carets = whole[offset.min(span_end)..span_end].chars().count().max(1);
    let gutter = " ".repeat(line.to_string().len());
    format!(
        "TOML parse error at line {line}, column {column}\n{gutter} |\n{line} | {lead}{shown}{tail}\n\
         {gutter} | {}{}\n{message}",
        " ".repeat(caret_at),
        "^".repeat(carets)
    )
}

/// `s` cut to at most `max` bytes (at a character boundary), marked with `…` if cut.
fn cut(s: &str, max: usize) -> String {
    if s.len() <= max {
        s.to_string()
    } else {
        format!("{}…", &s[..floor_boundary(s, max)])
    }
}

/// The largest character boundary of `s` at or before `i`.
fn floor_boundary(s: &str, mut i: usize) -> usize {
    while i > 0 && !s.is_char_boundary(i) {
        i -= 1;
    }
    i
}

#[cfg(test)]
mod tests {
    use super::*;

    fn error_of(text: &str) -> String {
        let e = toml::from_str::<toml::Table>(text).expect_err("invalid TOML");
        describe(text, &e)
    }

    #[test]
    fn a_short_line_is_shown_whole_with_a_caret() {
        let m = error_of("name = \"t\"\nseed = = 3\n");
        assert!(
            m.starts_with("TOML parse error at line 2, column 8\n"),
            "{m}"
        );
        assert!(m.contains("2 | seed = = 3\n"), "{m}");
        assert!(m.contains("  |        ^"), "{m}");
    }

    #[test]
    fn a_5_kb_line_is_shown_as_a_bounded_window() {
        let long = format!("name = \"{}\" x = 1\n", "é".repeat(2_500));
        let m = error_of(&long);
        assert!(
            m.len() < EXCERPT_BYTES + MESSAGE_BYTES + 200,
            "{} bytes",
            m.len()
        );
        assert!(
            m.starts_with("TOML parse error at line 1, column 2511\n"),
            "{m}"
        );
        assert!(m.contains("1 | …"), "{m}");
        // The window shows the error's place: the caret is under the `x`.
        let lines: Vec<&str> = m.lines().collect();
        let caret = lines[3].find('^').expect("a caret");
        assert_eq!(
            lines[2].chars().nth(lines[3][..caret].chars().count()),
            Some('x'),
            "{m}"
        );
    }

    #[test]
    fn a_long_quoted_key_does_not_make_the_message_long() {
        let text = format!("[{}\n", "k".repeat(5_000));
        let m = error_of(&text);
        assert!(
            m.len() < EXCERPT_BYTES + MESSAGE_BYTES + 200,
            "{} bytes: {m}",
            m.len()
        );
    }

    #[test]
    fn cuts_keep_characters_whole() {
        assert_eq!(cut("ééé", 3), "é…");
        assert_eq!(cut("abc", 3), "abc");
    }
}
