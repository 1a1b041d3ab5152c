//! The 1:1 planform template of a build sheet, as SVG.
//!
//! User units are millimetres: the root element has `width`/`height` in `mm` and a
//! `viewBox` of the same numbers, so a printer at 100 % reproduces the wing at full
//! size; a 50 mm scale bar lets the operator check. The template shows the skin outline
//! (the blades' stepped planform), the spar along the leading edge, and every rib at its
//! position with its spring section (the first 15 mm, in red) and a label with its wire
//! gauge.

use std::fmt::Write;

use super::sheet::BuildSheet;

/// Margin around the drawing, mm.
const MARGIN_MM: f64 = 10.0;
/// Space above the spar for the title, mm.
const TITLE_MM: f64 = 12.0;
/// Space below the deepest chord for the rib labels, mm.
const LABELS_MM: f64 = 22.0;
/// Space for the scale bar, mm.
const SCALE_MM: f64 = 14.0;
/// Length of the scale bar, mm.
const SCALE_BAR_MM: f64 = 50.0;

/// Escape text for an XML text node or attribute.
fn xml_escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            c if (c as u32) < 0x20 && c != '\t' && c != '\n' => out.push(' '),
            c => out.push(c),
        }
    }
    out
}

/// Render the planform template of `sheet`.
pub(super) fn planform(sheet: &BuildSheet) -> String {
    let span = sheet.spar_length_m * 1e3;
    let max_chord = sheet
        .ribs
        .iter()
        .map(|r| r.length_m * 1e3)
        .fold(0.0, f64::max);
    let width = 2.0 * MARGIN_MM + span.max(SCALE_BAR_MM + 40.0);
    let height = 2.0 * MARGIN_MM + TITLE_MM + max_chord + LABELS_MM + SCALE_MM;
    let x0 = MARGIN_MM;
    let y0 = MARGIN_MM + TITLE_MM;
    let mut s = String::new();
    let _ = writeln!(s, r#"<?xml version="1.0" encoding="UTF-8"?>"#);
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{width:.2}mm" height="{height:.2}mm" viewBox="0 0 {width:.2} {height:.2}" font-family="sans-serif">"#
    );
    let title = if sheet.label.is_empty() {
        "wing"
    } else {
        &sheet.label
    };
    let _ = writeln!(
        s,
        r#"<title>{} planform template, 1:1</title>"#,
        xml_escape(title)
    );
    let _ = writeln!(
        s,
        r#"<text x="{x0:.2}" y="{:.2}" font-size="4">{} — span {span:.1} mm, {} ribs, {:.2} g. Print at 100 %.</text>"#,
        MARGIN_MM + 5.0,
        xml_escape(title),
        sheet.ribs.len(),
        sheet.estimated_mass_kg * 1e3
    );

    // Skin outline: along the spar to the tip, then back along the stepped trailing edge.
    let mut points = vec![(x0, y0), (x0 + span, y0)];
    for r in sheet.ribs.iter().rev() {
        let c = r.length_m * 1e3;
        points.push((x0 + r.blade_end_m * 1e3, y0 + c));
        points.push((x0 + r.blade_start_m * 1e3, y0 + c));
    }
    let pts: Vec<String> = points
        .iter()
        .map(|(x, y)| format!("{x:.2},{y:.2}"))
        .collect();
    let _ = writeln!(
        s,
        r##"<polygon id="skin" points="{}" fill="#e8eef4" stroke="#333333" stroke-width="0.3"/>"##,
        pts.join(" ")
    );
    // Panel boundaries (dashed), where one blade's chord changes to the next's.
    for r in sheet.ribs.iter().skip(1) {
        let x = x0 + r.blade_start_m * 1e3;
        let _ = writeln!(
            s,
            r##"<line x1="{x:.2}" y1="{y0:.2}" x2="{x:.2}" y2="{:.2}" stroke="#999999" stroke-width="0.2" stroke-dasharray="1,1"/>"##,
            y0 + max_chord
        );
    }
    // Spar along the leading edge, drawn at its real diameter.
    let _ = writeln!(
        s,
        r##"<line id="spar" x1="{x0:.2}" y1="{y0:.2}" x2="{:.2}" y2="{y0:.2}" stroke="#000000" stroke-width="{:.2}"/>"##,
        x0 + span,
        (sheet.spar_diameter_m * 1e3).max(0.3)
    );
    let _ = writeln!(
        s,
        r#"<text x="{x0:.2}" y="{:.2}" font-size="3">ROOT</text>"#,
        y0 - 2.0
    );
    // Ribs.
    for r in &sheet.ribs {
        let x = x0 + r.position_m * 1e3;
        let c = r.length_m * 1e3;
        let rod = (sheet.rib_rod_diameter_m * 1e3).max(0.3);
        let label = match &r.wire {
            Some(w) => {
                let l = w.spring_length_m * 1e3;
                let _ = writeln!(
                    s,
                    r##"<line id="rib{n}-wire" x1="{x:.2}" y1="{y0:.2}" x2="{x:.2}" y2="{:.2}" stroke="#cc0000" stroke-width="{:.2}"/>"##,
                    y0 + l,
                    (w.diameter_m * 1e3).max(0.3),
                    n = r.blade + 1
                );
                let _ = writeln!(
                    s,
                    r##"<line id="rib{n}-rod" x1="{x:.2}" y1="{:.2}" x2="{x:.2}" y2="{:.2}" stroke="#1a4d80" stroke-width="{rod:.2}"/>"##,
                    y0 + l,
                    y0 + c,
                    n = r.blade + 1
                );
                format!(
                    "R{} Ø{:.2} wire, {:.1} mm",
                    r.blade + 1,
                    w.diameter_m * 1e3,
                    c
                )
            }
            None => {
                let _ = writeln!(
                    s,
                    r##"<line id="rib{n}-rod" x1="{x:.2}" y1="{y0:.2}" x2="{x:.2}" y2="{:.2}" stroke="#1a4d80" stroke-width="{rod:.2}"/>"##,
                    y0 + c,
                    n = r.blade + 1
                );
                format!("R{} rigid, {:.1} mm", r.blade + 1, c)
            }
        };
        let ly = y0 + max_chord + 2.0;
        let _ = writeln!(
            s,
            r#"<text x="{x:.2}" y="{ly:.2}" font-size="2.5" transform="rotate(90 {x:.2} {ly:.2})">{}</text>"#,
            xml_escape(&label)
        );
    }
    // Scale bar with 10 mm ticks.
    let sy = height - MARGIN_MM - 4.0;
    let _ = writeln!(
        s,
        r##"<g id="scale-bar"><line x1="{x0:.2}" y1="{sy:.2}" x2="{:.2}" y2="{sy:.2}" stroke="#000000" stroke-width="0.5"/>"##,
        x0 + SCALE_BAR_MM
    );
    for i in 0..=5 {
        let x = x0 + 10.0 * i as f64;
        let _ = writeln!(
            s,
            r##"<line x1="{x:.2}" y1="{:.2}" x2="{x:.2}" y2="{:.2}" stroke="#000000" stroke-width="0.3"/>"##,
            sy - 2.0,
            sy + 2.0
        );
    }
    let _ = writeln!(
        s,
        r#"<text x="{:.2}" y="{:.2}" font-size="3">50 mm</text></g>"#,
        x0 + SCALE_BAR_MM + 3.0,
        sy + 1.0
    );
    let _ = writeln!(s, "</svg>");
    s
}
