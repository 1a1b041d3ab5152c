//! Figures with plotters, each written as SVG and PNG of the same layout.
//!
//! Sized for a journal column: 1050 × 780 px, i.e. 3.5 in at 300 dpi, with axis labels
//! (units in brackets) at 34 px and tick labels at 28 px so they stay readable when
//! the PNG is printed at 3.5 in. Text in PNGs is rasterised with DejaVu Sans, shipped in
//! `src/fonts/` and registered for plotters' pure-Rust `ab_glyph` path (with
//! plotters' default `ttf` feature the system's sans-serif font is used instead).
//! Subscripts are Unicode subscript letters (Cₘₛ, Lᵣ, Lₛ; DejaVu Sans has them), as
//! plotters has no rich text.
//!
//! * [`fig4`]: STR vs C_MS with the labelled points and their error bars (the measured
//!   sd of L_R over L_max), the chosen fit with its bootstrap band, the neighbour bound
//!   region, the linear-decay prediction and the zone where reality beats simulation;
//!   the legend sits in a strip under the plot, never over the data, and the labels are
//!   placed greedily so that they hit no point, error bar nor other label;
//! * [`front`]: a non-dominated front, lift vs a cost (power or torque), coloured by C_MS
//!   (the paper's Fig. 1c); [`front_marked`] also rings and labels chosen designs (the
//!   transferred ones);
//! * [`hypervolume`]: hypervolume per generation.

use std::path::{Path, PathBuf};
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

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

/// Height of the legend strip under Fig. 4's plot area, in pixels.
const FIG4_LEGEND_PX: u32 = 128;

/// One legend entry of Fig. 4: its sample and text.
enum Sample {
    /// A filled box.
    Fill(RGBAColor),
    /// A thick line.
    Line(RGBColor),
    /// A point with an error bar.
    Point,
}

fn draw_fig4<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    a: &GapAnalysis,
    points_legend: &str,
) -> Result<()> {
    root.fill(&WHITE).map_err(fig_err)?;
    let (plot_area, legend_area) = root.split_vertically(HEIGHT_PX - FIG4_LEGEND_PX);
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
    let l_max = a.normalisers.l_max_g;
    // Error bar of each transfer: the measured sd of L_R as STR, sd / L_max.
    let err = |t: &super::Transfer| t.record.lift_real_sd_g.map_or(0.0, |sd| sd / l_max);
    // The y range holds the points with their error bars, the fit and the linear
    // prediction; the band is clipped to it (it can be far wider where data are sparse).
    let ys = a
        .transfers
        .iter()
        .flat_map(|t| [t.str_gap - err(t), t.str_gap + err(t)])
        .chain(curve.iter().map(|p| p.1))
        .chain(lin.iter().map(|p| p.1));
    let (mut y0, mut y1) = ys.fold((f64::MAX, f64::MIN), |(l, h), v| (l.min(v), h.max(v)));
    let pad = 0.08 * (y1 - y0).max(0.1);
    y0 -= pad;
    y1 += pad;
    // Eight ticks over the range: enough decimals that neighbouring ticks differ.
    let y_decimals = decimals_for_step((y1 - y0) / 8.0);
    let mut chart = ChartBuilder::on(&plot_area)
        .margin(24)
        .margin_bottom(0)
        .x_label_area_size(90)
        .y_label_area_size(110)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(fig_err)?;
    chart
        .configure_mesh()
        .x_desc("morphological simulation complexity Cₘₛ (–)")
        .y_desc("STR = (Lᵣ − Lₛ) / Lₘₐₓ (–)")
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
    let mut legend: Vec<(Sample, String)> = Vec::new();
    let blue = RGBColor(70, 130, 220);
    for z in &a.positive_zone {
        chart
            .draw_series(std::iter::once(Rectangle::new(
                [(z.lo, y0), (z.hi, y1)],
                blue.mix(0.15).filled(),
            )))
            .map_err(fig_err)?;
    }
    if !a.positive_zone.is_empty() {
        legend.push((
            Sample::Fill(blue.mix(0.3)),
            "fit STR > 0: reality beats sim".into(),
        ));
    }
    let pink = RGBColor(240, 110, 170);
    chart
        .draw_series(std::iter::once(Polygon::new(
            a.region.polygon(),
            pink.mix(0.3).filled(),
        )))
        .map_err(fig_err)?;
    legend.push((Sample::Fill(pink.mix(0.5)), "neighbour bound region".into()));
    let green = RGBColor(0, 140, 60);
    if let Some(b) = &a.bootstrap {
        let clamp = |v: f64| v.clamp(y0, y1);
        let band: Vec<(f64, f64)> = b
            .band
            .c_ms
            .iter()
            .zip(&b.band.upper)
            .map(|(c, u)| (*c, clamp(*u)))
            .chain(
                b.band
                    .c_ms
                    .iter()
                    .zip(&b.band.lower)
                    .rev()
                    .map(|(c, l)| (*c, clamp(*l))),
            )
            .collect();
        chart
            .draw_series(std::iter::once(Polygon::new(
                band,
                green.mix(0.18).filled(),
            )))
            .map_err(fig_err)?;
        legend.push((
            Sample::Fill(green.mix(0.3)),
            format!(
                "{:.0} % bootstrap band ({} resamples)",
                100.0 * b.level,
                b.resamples
            ),
        ));
    }
    chart
        .draw_series(LineSeries::new(
            [(x0, 0.0), (x1, 0.0)],
            BLACK.mix(0.5).stroke_width(1),
        ))
        .map_err(fig_err)?;
    chart
        .draw_series(DashedLineSeries::new(curve, 14, 8, green.stroke_width(4)))
        .map_err(fig_err)?;
    legend.push((
        Sample::Line(green),
        format!("order-{} least-squares fit", a.fit.order),
    ));
    let red = RGBColor(210, 30, 30);
    chart
        .draw_series(DashedLineSeries::new(lin, 4, 6, red.stroke_width(4)))
        .map_err(fig_err)?;
    legend.push((
        Sample::Line(red),
        format!("linear decay from {}", a.linear.anchor_label),
    ));
    // Error bars (± sd of L_R / L_max) with 6 px caps, then the points over them.
    for t in a.transfers.iter().filter(|t| err(t) > 0.0) {
        let (e, x, y) = (err(t), t.c_ms, t.str_gap);
        let bar = BLACK.mix(0.7).stroke_width(2);
        chart
            .draw_series(std::iter::once(PathElement::new(
                [(x, (y - e).max(y0)), (x, (y + e).min(y1))],
                bar,
            )))
            .map_err(fig_err)?;
        for end in [y - e, y + e].into_iter().filter(|v| (y0..=y1).contains(v)) {
            chart
                .draw_series(std::iter::once(
                    EmptyElement::at((x, end)) + PathElement::new([(-6, 0), (6, 0)], bar),
                ))
                .map_err(fig_err)?;
        }
    }
    chart
        .draw_series(
            a.transfers
                .iter()
                .map(|t| Circle::new((t.c_ms, t.str_gap), 7, BLACK.filled())),
        )
        .map_err(fig_err)?;
    let any_sd = a.transfers.iter().any(|t| err(t) > 0.0);
    legend.push((
        Sample::Point,
        if any_sd {
            format!("{points_legend} ± sd of Lᵣ")
        } else {
            points_legend.to_string()
        },
    ));
    // Labels: greedy placement in pixels (see `place_labels`), avoiding every point and
    // error bar, earlier labels and the plot area's edges.
    let mut order: Vec<&super::Transfer> = a.transfers.iter().collect();
    order.sort_by(|p, q| p.c_ms.total_cmp(&q.c_ms));
    let style = TextStyle::from((FONT, POINT_LABEL_PX).into_font()).color(&BLACK);
    let px: Vec<(i32, i32)> = order
        .iter()
        .map(|t| chart.backend_coord(&(t.c_ms, t.str_gap)))
        .collect();
    let mut obstacles: Vec<Box4> = px
        .iter()
        .map(|(x, y)| (x - 9, y - 9, x + 9, y + 9))
        .collect();
    for t in a.transfers.iter().filter(|t| err(t) > 0.0) {
        let (top, bottom) = (
            chart.backend_coord(&(t.c_ms, (t.str_gap + err(t)).min(y1))),
            chart.backend_coord(&(t.c_ms, (t.str_gap - err(t)).max(y0))),
        );
        obstacles.push((top.0 - 7, top.1 - 2, top.0 + 7, bottom.1 + 2));
    }
    let (xr, yr) = chart.plotting_area().get_pixel_range();
    let bounds = (xr.start, yr.start, xr.end, yr.end);
    let labels: Vec<String> = order.iter().map(|t| t.record.label.clone()).collect();
    let sizes: Vec<(i32, i32)> = labels.iter().map(|l| label_size(root, l, &style)).collect();
    let offsets = place_labels_in(&px, &sizes, &obstacles, bounds);
    for (t, off) in order.iter().zip(offsets) {
        chart
            .draw_series(std::iter::once(
                EmptyElement::at((t.c_ms, t.str_gap))
                    + Text::new(t.record.label.clone(), off, style.clone()),
            ))
            .map_err(fig_err)?;
    }
    draw_legend_strip(&legend_area, &legend)?;
    Ok(())
}

/// A pixel box (left, top, right, bottom).
type Box4 = (i32, i32, i32, i32);

fn overlap(b: &Box4, o: &Box4) -> i64 {
    let w = (b.2.min(o.2) - b.0.max(o.0)).max(0) as i64;
    let h = (b.3.min(o.3) - b.1.max(o.1)).max(0) as i64;
    w * h
}

/// A label's box size in pixels: the font's estimate, never below 0.62 em per
/// character (the SVG viewer's font may be wider than the one measured), plus 2 px.
fn label_size<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    label: &str,
    style: &TextStyle<'_>,
) -> (i32, i32) {
    let h = POINT_LABEL_PX as i32;
    let rough = (label.chars().count() as f64 * 0.62 * h as f64) as i32;
    let w = area
        .estimate_text_size(label, style)
        .map_or(rough, |(w, _)| (w as i32).max(rough));
    (w + 2, h + 2)
}

/// Greedy label placement: for each point in turn, the first of 24 offsets (eight
/// directions at three distances) whose box lies inside `bounds` and hits no obstacle
/// nor an earlier label; when none is free, the candidate with the least overlap.
/// Returns each label's top-left offset from its point, in pixels.
fn place_labels_in(
    px: &[(i32, i32)],
    sizes: &[(i32, i32)],
    obstacles: &[Box4],
    bounds: Box4,
) -> Vec<(i32, i32)> {
    let mut placed: Vec<Box4> = Vec::with_capacity(px.len());
    let mut out = Vec::with_capacity(px.len());
    for ((x, y), (w, h)) in px.iter().zip(sizes) {
        let (w, h) = (*w, *h);
        let candidates: Vec<Box4> = [10, 28, 50]
            .iter()
            .flat_map(|d| {
                [
                    (*d, -h - d + 4),
                    (*d, d - 4),
                    (-w - d, -h - d + 4),
                    (-w - d, d - 4),
                    (d + 2, -h / 2),
                    (-w - d - 2, -h / 2),
                    (-w / 2, -h - d - 4),
                    (-w / 2, d + 4),
                ]
            })
            .map(|(dx, dy)| (x + dx, y + dy, x + dx + w, y + dy + h))
            .collect();
        let inside =
            |b: &Box4| b.0 >= bounds.0 && b.1 >= bounds.1 && b.2 <= bounds.2 && b.3 <= bounds.3;
        let cost = |b: &Box4| -> i64 {
            let hits: i64 = obstacles.iter().chain(&placed).map(|o| overlap(b, o)).sum();
            hits + if inside(b) { 0 } else { 1_000_000 }
        };
        let pick = candidates
            .iter()
            .find(|b| cost(b) == 0)
            .copied()
            .unwrap_or_else(|| {
                *candidates
                    .iter()
                    .min_by_key(|b| cost(b))
                    .expect("24 candidates")
            });
        placed.push(pick);
        out.push((pick.0 - x, pick.1 - y));
    }
    out
}

/// Fig. 4's legend, in two columns in the strip under the plot (off the data).
fn draw_legend_strip<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    entries: &[(Sample, String)],
) -> Result<()> {
    let style = TextStyle::from((FONT, LEGEND_PX).into_font())
        .color(&BLACK)
        .pos(Pos::new(HPos::Left, VPos::Center));
    let rows = entries.len().div_ceil(2) as i32;
    let row_h = 36;
    let top = (FIG4_LEGEND_PX as i32 - rows * row_h) / 2 + row_h / 2;
    let col_x = [40, WIDTH_PX as i32 / 2 + 10];
    for (i, (sample, text)) in entries.iter().enumerate() {
        let (x, y) = (col_x[i % 2], top + (i / 2) as i32 * row_h);
        match sample {
            Sample::Fill(c) => area
                .draw(&Rectangle::new([(x, y - 11), (x + 36, y + 11)], c.filled()))
                .map_err(fig_err)?,
            Sample::Line(c) => area
                .draw(&PathElement::new([(x, y), (x + 36, y)], c.stroke_width(4)))
                .map_err(fig_err)?,
            Sample::Point => {
                let bar = BLACK.mix(0.7).stroke_width(2);
                area.draw(&PathElement::new([(x + 18, y - 14), (x + 18, y + 14)], bar))
                    .map_err(fig_err)?;
                for e in [y - 14, y + 14] {
                    area.draw(&PathElement::new([(x + 12, e), (x + 24, e)], bar))
                        .map_err(fig_err)?;
                }
                area.draw(&Circle::new((x + 18, y), 7, BLACK.filled()))
                    .map_err(fig_err)?;
            }
        }
        area.draw_text(text, &style, (x + 48, y)).map_err(fig_err)?;
    }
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
        .x_desc("mean lift Lₛ (g)")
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
        .y_desc("Cₘₛ (–)")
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
