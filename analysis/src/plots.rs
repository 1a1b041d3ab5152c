//! Figures with plotters, each written as SVG and PNG of the same layout.
//!
//! Sized for a journal column: 1050 × 780 px, i.e. 3.5 in at 300 dpi, with axis labels
//! (units in brackets) at 34 px and tick labels at 28 px so they stay readable when
//! the PNG is printed at 3.5 in. Text in PNGs is rasterised with DejaVu Sans, shipped in
//! `src/fonts/` and registered for plotters' pure-Rust `ab_glyph` path (with
//! plotters' default `ttf` feature the system's sans-serif font is used instead).
//!
//! * [`fig4`]: STR vs C_MS with the labelled points, the chosen fit, the neighbour bound
//!   region, the linear-decay prediction and the zone where reality beats simulation;
//! * [`front`]: a non-dominated front, lift vs a cost (power or torque), coloured by C_MS
//!   (the paper's Fig. 1c); [`front_marked`] also rings and labels chosen designs (the
//!   transferred ones);
//! * [`hypervolume`]: hypervolume per generation.

use std::path::{Path, PathBuf};
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::error::{Error, Result};

use super::GapAnalysis;

/// Figure width in pixels (3.5 in at 300 dpi).
pub const WIDTH_PX: u32 = 1050;
/// Figure height in pixels.
pub const HEIGHT_PX: u32 = 780;
const FONT: &str = "sans-serif";
const AXIS_PX: u32 = 34;
const TICK_PX: u32 = 28;
const LEGEND_PX: u32 = 26;
const POINT_LABEL_PX: u32 = 22;

static FONT_BYTES: &[u8] = include_bytes!("fonts/DejaVuSans.ttf");

/// Register the shipped font with plotters (once; harmless when plotters uses `ttf`).
pub fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The font is compiled in and known to parse; a failure leaves the system font.
        let _ = plotters::style::register_font(FONT, FontStyle::Normal, FONT_BYTES);
    });
}

/// A plotters error as the crate's error.
pub(crate) fn fig_err(e: impl std::fmt::Debug) -> Error {
    Error::invalid("figure", format!("{e:?}"))
}

/// A point of a non-dominated front.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrontPoint {
    /// Mean lift in grams-force.
    pub lift_g: f64,
    /// The cost objective (e.g. mean drive power in W or peak torque in N·m).
    pub cost: f64,
    /// The design's C_MS.
    pub c_ms: f64,
}

/// Write `draw` to `<stem>.svg` and `<stem>.png`; returns both paths.
macro_rules! render_both {
    ($stem:expr, $size:expr, $draw:ident, $($arg:expr),*) => {{
        register_font();
        let stem: &Path = $stem;
        let svg = stem.with_extension("svg");
        let png = stem.with_extension("png");
        {
            let root = SVGBackend::new(&svg, $size).into_drawing_area();
            $draw(&root, $($arg),*)?;
            root.present().map_err(fig_err)?;
        }
        {
            let root = BitMapBackend::new(&png, $size).into_drawing_area();
            $draw(&root, $($arg),*)?;
            root.present().map_err(fig_err)?;
        }
        Ok((svg, png))
    }};
}
pub(crate) use render_both;

/// Draw Fig. 4 of `a` to `<stem>.svg` and `<stem>.png`.
pub fn fig4(a: &GapAnalysis, stem: &Path) -> Result<(PathBuf, PathBuf)> {
    fig4_labelled(a, "transfer", stem)
}

/// Fig. 4 with `points_legend` as the transfers' legend entry (e.g. `"transfer
/// (emulated rig)"`, so emulated results are never passed off as measured).
pub fn fig4_labelled(
    a: &GapAnalysis,
    points_legend: &str,
    stem: &Path,
) -> Result<(PathBuf, PathBuf)> {
    render_both!(stem, (WIDTH_PX, HEIGHT_PX), draw_fig4, a, points_legend)
}

fn draw_fig4<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    a: &GapAnalysis,
    points_legend: &str,
) -> Result<()> {
    root.fill(&WHITE).map_err(fig_err)?;
    let (lo, hi) = a.c_ms_range;
    let x0 = (lo - 0.05).min(0.0);
    let x1 = (hi + 0.05).max(1.0);
    let curve: Vec<(f64, f64)> = (0..=200)
        .map(|k| lo + (hi - lo) * k as f64 / 200.0)
        .map(|x| (x, a.fit.eval(x)))
        .collect();
    let lin: Vec<(f64, f64)> = [a.linear.anchor_c_ms, x1 - 0.02]
        .iter()
        .map(|x| (*x, a.linear.eval(*x)))
        .collect();
    let ys = a
        .transfers
        .iter()
        .map(|t| t.str_gap)
        .chain(curve.iter().map(|p| p.1))
        .chain(lin.iter().map(|p| p.1));
    let (mut y0, mut y1) = ys.fold((f64::MAX, f64::MIN), |(l, h), v| (l.min(v), h.max(v)));
    let pad = 0.08 * (y1 - y0).max(0.1);
    y0 -= pad;
    y1 += pad;
    // Eight ticks over the range: enough decimals that neighbouring ticks differ.
    let y_decimals = decimals_for_step((y1 - y0) / 8.0);
    let mut chart = ChartBuilder::on(root)
        .margin(24)
        .x_label_area_size(90)
        .y_label_area_size(110)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(fig_err)?;
    chart
        .configure_mesh()
        .x_desc("morphological simulation complexity C_MS (–)")
        .y_desc("STR = (L_R − L_S) / L_max (–)")
        .axis_desc_style((FONT, AXIS_PX))
        .label_style((FONT, TICK_PX))
        .x_labels(6)
        .y_labels(8)
        .light_line_style(WHITE.mix(0.0))
        .bold_line_style(BLACK.mix(0.08))
        .x_label_formatter(&|v| format!("{v:.1}"))
        .y_label_formatter(&|v| tick_label(*v, y_decimals))
        .draw()
        .map_err(fig_err)?;
    let blue = RGBColor(70, 130, 220);
    for (i, z) in a.positive_zone.iter().enumerate() {
        let s = chart
            .draw_series(std::iter::once(Rectangle::new(
                [(z.lo, y0), (z.hi, y1)],
                blue.mix(0.15).filled(),
            )))
            .map_err(fig_err)?;
        if i == 0 {
            s.label("fit STR > 0: reality beats sim")
                .legend(move |(x, y)| {
                    Rectangle::new([(x, y - 10), (x + 30, y + 10)], blue.mix(0.3).filled())
                });
        }
    }
    let pink = RGBColor(240, 110, 170);
    chart
        .draw_series(std::iter::once(Polygon::new(
            a.region.polygon(),
            pink.mix(0.3).filled(),
        )))
        .map_err(fig_err)?
        .label("neighbour bound region")
        .legend(move |(x, y)| {
            Rectangle::new([(x, y - 10), (x + 30, y + 10)], pink.mix(0.5).filled())
        });
    chart
        .draw_series(LineSeries::new(
            [(x0, 0.0), (x1, 0.0)],
            BLACK.mix(0.5).stroke_width(1),
        ))
        .map_err(fig_err)?;
    let green = RGBColor(0, 140, 60);
    chart
        .draw_series(DashedLineSeries::new(curve, 14, 8, green.stroke_width(4)))
        .map_err(fig_err)?
        .label(format!("order-{} least-squares fit", a.fit.order))
        .legend(move |(x, y)| PathElement::new([(x, y), (x + 30, y)], green.stroke_width(4)));
    let red = RGBColor(210, 30, 30);
    chart
        .draw_series(DashedLineSeries::new(lin, 4, 6, red.stroke_width(4)))
        .map_err(fig_err)?
        .label(format!("linear decay from {}", a.linear.anchor_label))
        .legend(move |(x, y)| PathElement::new([(x, y), (x + 30, y)], red.stroke_width(4)));
    chart
        .draw_series(
            a.transfers
                .iter()
                .map(|t| Circle::new((t.c_ms, t.str_gap), 7, BLACK.filled())),
        )
        .map_err(fig_err)?
        .label(points_legend)
        .legend(|(x, y)| Circle::new((x + 15, y), 7, BLACK.filled()));
    // Labels: greedy placement in pixels, first of eight offsets around the point whose
    // box hits no other point nor an already placed label.
    let mut order: Vec<&super::Transfer> = a.transfers.iter().collect();
    order.sort_by(|p, q| p.c_ms.total_cmp(&q.c_ms));
    let style = TextStyle::from((FONT, POINT_LABEL_PX).into_font()).color(&BLACK);
    let px: Vec<(i32, i32)> = order
        .iter()
        .map(|t| chart.backend_coord(&(t.c_ms, t.str_gap)))
        .collect();
    let h = POINT_LABEL_PX as i32;
    let mut boxes: Vec<(i32, i32, i32, i32)> = px
        .iter()
        .map(|(x, y)| (x - 8, y - 8, x + 8, y + 8))
        .collect();
    let hit = |b: &(i32, i32, i32, i32), o: &(i32, i32, i32, i32)| {
        b.0 < o.2 && o.0 < b.2 && b.1 < o.3 && o.1 < b.3
    };
    for (t, (x, y)) in order.iter().zip(&px) {
        let w = (t.record.label.chars().count() as f64 * 0.62 * h as f64) as i32;
        let offsets = [
            (10, -h - 8),
            (10, 8),
            (-w - 10, -h - 8),
            (-w - 10, 8),
            (12, -h / 2),
            (-w - 12, -h / 2),
            (-w / 2, -h - 14),
            (-w / 2, 14),
        ];
        let pick = offsets
            .iter()
            .map(|(dx, dy)| (x + dx, y + dy, x + dx + w, y + dy + h))
            .find(|b| !boxes.iter().any(|o| hit(b, o)))
            .unwrap_or((x + 10, y - h - 8, x + 10 + w, y - 8));
        boxes.push(pick);
        chart
            .draw_series(std::iter::once(
                EmptyElement::at((t.c_ms, t.str_gap))
                    + Text::new(
                        t.record.label.clone(),
                        (pick.0 - x, pick.1 - y),
                        style.clone(),
                    ),
            ))
            .map_err(fig_err)?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerLeft)
        .label_font((FONT, LEGEND_PX))
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK.mix(0.4))
        .margin(12)
        .draw()
        .map_err(fig_err)?;
    Ok(())
}

/// Draw a non-dominated front (lift vs `cost_label`, colour = C_MS) to `<stem>.svg/png`.
/// `cost_label` is the y-axis title with its unit, e.g. `"mean drive power (W)"`.
/// Errors on an empty front or a non-finite value.
pub fn front(points: &[FrontPoint], cost_label: &str, stem: &Path) -> Result<(PathBuf, PathBuf)> {
    front_marked(
        &FrontFigure {
            points,
            cost_label,
            marked: &[],
            marked_legend: "",
        },
        stem,
    )
}

/// A front figure with some designs marked and labelled (the paper's Fig. 1c with the
/// transferred designs ringed).
#[derive(Debug, Clone, Copy)]
pub struct FrontFigure<'a> {
    /// The front.
    pub points: &'a [FrontPoint],
    /// The y-axis title with its unit, e.g. `"mean drive power (W)"`.
    pub cost_label: &'a str,
    /// Designs to ring and label: (index into `points`, label).
    pub marked: &'a [(usize, String)],
    /// Legend entry of the ringed designs, e.g. `"transferred (emulated rig)"`.
    pub marked_legend: &'a str,
}

/// Draw `f` to `<stem>.svg` and `<stem>.png`. Errors on an empty front, a non-finite
/// value, or a mark outside the front.
pub fn front_marked(f: &FrontFigure<'_>, stem: &Path) -> Result<(PathBuf, PathBuf)> {
    let points = f.points;
    if points.is_empty() {
        return Err(Error::invalid("front", "no points to plot"));
    }
    if points
        .iter()
        .any(|p| !(p.lift_g.is_finite() && p.cost.is_finite() && p.c_ms.is_finite()))
    {
        return Err(Error::invalid("front", "a point holds a non-finite value"));
    }
    if let Some((i, _)) = f.marked.iter().find(|(i, _)| *i >= points.len()) {
        return Err(Error::invalid(
            "front",
            format!("mark {i} is outside the front of {} points", points.len()),
        ));
    }
    render_both!(stem, (WIDTH_PX, HEIGHT_PX), draw_front, f)
}

fn span(v: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = v.fold((f64::MAX, f64::MIN), |(l, h), x| (l.min(x), h.max(x)));
    let pad = 0.06 * (hi - lo).max(1e-9 + hi.abs() * 0.1);
    (lo - pad, hi + pad)
}

/// Place `labels` next to pixel positions `px` greedily: the first of eight offsets
/// whose box hits no point (`avoid`, ±8 px) nor an already placed label. Returns each
/// label's top-left offset from its point, in pixels.
fn place_labels(
    px: &[(i32, i32)],
    labels: &[String],
    avoid: &[(i32, i32)],
    h: i32,
) -> Vec<(i32, i32)> {
    let mut boxes: Vec<(i32, i32, i32, i32)> = avoid
        .iter()
        .map(|(x, y)| (x - 8, y - 8, x + 8, y + 8))
        .collect();
    let hit = |b: &(i32, i32, i32, i32), o: &(i32, i32, i32, i32)| {
        b.0 < o.2 && o.0 < b.2 && b.1 < o.3 && o.1 < b.3
    };
    let mut out = Vec::with_capacity(px.len());
    for ((x, y), l) in px.iter().zip(labels) {
        let w = (l.chars().count() as f64 * 0.62 * h as f64) as i32;
        let offsets = [
            (12, -h - 8),
            (12, 8),
            (-w - 12, -h - 8),
            (-w - 12, 8),
            (14, -h / 2),
            (-w - 14, -h / 2),
            (-w / 2, -h - 16),
            (-w / 2, 16),
        ];
        let pick = offsets
            .iter()
            .map(|(dx, dy)| (x + dx, y + dy, x + dx + w, y + dy + h))
            .find(|b| !boxes.iter().any(|o| hit(b, o)))
            .unwrap_or((x + 12, y - h - 8, x + 12 + w, y - 8));
        boxes.push(pick);
        out.push((pick.0 - x, pick.1 - y));
    }
    out
}

fn draw_front<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    f: &FrontFigure<'_>,
) -> Result<()> {
    let points = f.points;
    root.fill(&WHITE).map_err(fig_err)?;
    let (main, bar) = root.split_horizontally(WIDTH_PX - 190);
    let (x0, x1) = span(points.iter().map(|p| p.lift_g));
    let (y0, y1) = span(points.iter().map(|p| p.cost));
    let cmin = points.iter().map(|p| p.c_ms).fold(f64::MAX, f64::min);
    let cmax = points.iter().map(|p| p.c_ms).fold(f64::MIN, f64::max);
    let cmax = if cmax > cmin { cmax } else { cmin + 1e-6 };
    let colour = |c: f64| ViridisRGB::get_color_normalized(c, cmin, cmax);
    let mut chart = ChartBuilder::on(&main)
        .margin(24)
        .x_label_area_size(90)
        .y_label_area_size(120)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(fig_err)?;
    chart
        .configure_mesh()
        .x_desc("mean lift L_S (g)")
        .y_desc(f.cost_label)
        .axis_desc_style((FONT, AXIS_PX))
        .label_style((FONT, TICK_PX))
        .x_labels(6)
        .y_labels(7)
        .x_label_formatter(&|v| format!("{v:.0}"))
        .light_line_style(WHITE.mix(0.0))
        .bold_line_style(BLACK.mix(0.08))
        .draw()
        .map_err(fig_err)?;
    chart
        .draw_series(
            points
                .iter()
                .map(|p| Circle::new((p.lift_g, p.cost), 8, colour(p.c_ms).filled())),
        )
        .map_err(fig_err)?;
    let outline = chart
        .draw_series(
            points
                .iter()
                .map(|p| Circle::new((p.lift_g, p.cost), 8, BLACK.mix(0.6).stroke_width(1))),
        )
        .map_err(fig_err)?;
    if !f.marked.is_empty() {
        let mid = ViridisRGB::get_color_normalized(0.5, 0.0, 1.0);
        outline
            .label("simulated front design")
            .legend(move |(x, y)| Circle::new((x + 15, y), 8, mid.filled()));
        chart
            .draw_series(f.marked.iter().map(|(i, _)| {
                let p = points[*i];
                Circle::new((p.lift_g, p.cost), 14, BLACK.stroke_width(3))
            }))
            .map_err(fig_err)?
            .label(f.marked_legend)
            .legend(|(x, y)| Circle::new((x + 15, y), 13, BLACK.stroke_width(3)));
        let px: Vec<(i32, i32)> = f
            .marked
            .iter()
            .map(|(i, _)| chart.backend_coord(&(points[*i].lift_g, points[*i].cost)))
            .collect();
        let avoid: Vec<(i32, i32)> = points
            .iter()
            .map(|p| chart.backend_coord(&(p.lift_g, p.cost)))
            .collect();
        let labels: Vec<String> = f.marked.iter().map(|(_, l)| l.clone()).collect();
        let offsets = place_labels(&px, &labels, &avoid, POINT_LABEL_PX as i32);
        let style = TextStyle::from((FONT, POINT_LABEL_PX).into_font()).color(&BLACK);
        for (((i, l), _), off) in f.marked.iter().zip(&px).zip(offsets) {
            let p = points[*i];
            chart
                .draw_series(std::iter::once(
                    EmptyElement::at((p.lift_g, p.cost)) + Text::new(l.clone(), off, style.clone()),
                ))
                .map_err(fig_err)?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .label_font((FONT, LEGEND_PX))
            .background_style(WHITE.mix(0.9))
            .border_style(BLACK.mix(0.4))
            .margin(12)
            .draw()
            .map_err(fig_err)?;
    }
    // Colour bar.
    let mut cb = ChartBuilder::on(&bar)
        .margin_top(24)
        .margin_bottom(114)
        .margin_right(10)
        .y_label_area_size(0)
        .right_y_label_area_size(100)
        .build_cartesian_2d(0.0..1.0, cmin..cmax)
        .map_err(fig_err)?;
    cb.configure_mesh()
        .disable_x_axis()
        .disable_mesh()
        .y_desc("C_MS (–)")
        .axis_desc_style((FONT, AXIS_PX))
        .label_style((FONT, TICK_PX))
        .y_labels(6)
        .y_label_formatter(&|v| format!("{v:.2}"))
        .draw()
        .map_err(fig_err)?;
    let steps = 100;
    cb.draw_series((0..steps).map(|k| {
        let a = cmin + (cmax - cmin) * k as f64 / steps as f64;
        let b = cmin + (cmax - cmin) * (k + 1) as f64 / steps as f64;
        Rectangle::new([(0.0, a), (1.0, b)], colour(0.5 * (a + b)).filled())
    }))
    .map_err(fig_err)?;
    Ok(())
}

/// Draw hypervolume per generation (`(generation, hypervolume)`) to `<stem>.svg/png`.
/// `hv_label` is the y-axis title with its unit. Errors on no points or a non-finite one.
pub fn hypervolume(hv: &[(u64, f64)], hv_label: &str, stem: &Path) -> Result<(PathBuf, PathBuf)> {
    if hv.is_empty() {
        return Err(Error::invalid("hypervolume", "no generations to plot"));
    }
    if hv.iter().any(|p| !p.1.is_finite()) {
        return Err(Error::invalid("hypervolume", "a hypervolume is not finite"));
    }
    render_both!(stem, (WIDTH_PX, HEIGHT_PX), draw_hv, hv, hv_label)
}

fn draw_hv<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    hv: &[(u64, f64)],
    hv_label: &str,
) -> Result<()> {
    root.fill(&WHITE).map_err(fig_err)?;
    let g0 = hv.iter().map(|p| p.0).min().unwrap_or(0) as f64;
    let g1 = (hv.iter().map(|p| p.0).max().unwrap_or(0) as f64).max(g0 + 1.0);
    // A little room either side so the first and last markers are not cut by the axes.
    let (g0, g1) = (g0 - 0.02 * (g1 - g0), g1 + 0.02 * (g1 - g0));
    let (y0, y1) = span(hv.iter().map(|p| p.1));
    let mut chart = ChartBuilder::on(root)
        .margin(24)
        .x_label_area_size(90)
        .y_label_area_size(130)
        .build_cartesian_2d(g0..g1, y0..y1)
        .map_err(fig_err)?;
    chart
        .configure_mesh()
        .x_desc("generation")
        .y_desc(hv_label)
        .axis_desc_style((FONT, AXIS_PX))
        .label_style((FONT, TICK_PX))
        .x_labels(6)
        .y_labels(7)
        .x_label_formatter(&|v| format!("{v:.0}"))
        .light_line_style(WHITE.mix(0.0))
        .bold_line_style(BLACK.mix(0.08))
        .draw()
        .map_err(fig_err)?;
    let blue = RGBColor(30, 90, 180);
    chart
        .draw_series(LineSeries::new(
            hv.iter().map(|p| (p.0 as f64, p.1)),
            blue.stroke_width(3),
        ))
        .map_err(fig_err)?;
    chart
        .draw_series(
            hv.iter()
                .map(|p| Circle::new((p.0 as f64, p.1), 5, blue.filled())),
        )
        .map_err(fig_err)?
        .label("front of each generation")
        .legend(move |(x, y)| PathElement::new([(x, y), (x + 30, y)], blue.stroke_width(3)));
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .label_font((FONT, LEGEND_PX))
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK.mix(0.4))
        .margin(12)
        .draw()
        .map_err(fig_err)?;
    Ok(())
}

/// Decimals a tick label needs so that ticks `step` apart print differently.
fn decimals_for_step(step: f64) -> usize {
    if !(step.is_finite() && step > 0.0) {
        return 2;
    }
    (-step.log10().floor()).clamp(0.0, 6.0) as usize
}

/// A tick label with `decimals` decimals, never "-0.0".
fn tick_label(v: f64, decimals: usize) -> String {
    let s = format!("{v:.decimals$}");
    if s.trim_start_matches('-')
        .chars()
        .all(|c| c == '0' || c == '.')
    {
        s.trim_start_matches('-').to_string()
    } else {
        s
    }
}

#[cfg(test)]
mod tick_tests {
    use super::{decimals_for_step, tick_label};

    #[test]
    fn neighbouring_ticks_differ_and_zero_has_no_sign() {
        assert_eq!(decimals_for_step(0.03), 2);
        assert_eq!(decimals_for_step(0.3), 1);
        assert_eq!(decimals_for_step(3.0), 0);
        assert_eq!(tick_label(-0.0001, 2), "0.00");
        assert_eq!(tick_label(-0.05, 2), "-0.05");
        assert_ne!(tick_label(-0.10, 2), tick_label(-0.15, 2));
    }
}
