//! Top-view planform thumbnails of transferred wings (the Table II column).
//!
//! The stroke axis is at the left, the span runs to the right, the chord downwards
//! from the leading edge (the paper's ribbed wings have the spar on the leading edge).
//! Every thumbnail uses the same scale ([`SCALE_SPAN_MM`] across the image) so sizes
//! compare at a glance. When the wing's JSON is known its blades are drawn as they are;
//! from a CSV row alone the thumbnail is B equal blades over the span S with a nominal
//! chord ([`NOMINAL_CHORD_MM`]), outlined dashed-grey to say so.

use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::error::Result;

use super::plots::{fig_err, register_font, render_both};

/// Span (mm) that the thumbnail's width represents.
pub const SCALE_SPAN_MM: f64 = 560.0;
/// Chord (mm) assumed for CSV-only thumbnails.
pub const NOMINAL_CHORD_MM: f64 = 60.0;
/// Thumbnail size in pixels (width, height): 560 mm × 112 mm at 0.7 px/mm.
pub const THUMB_PX: (u32, u32) = (392, 78);

/// A wing's planform in millimetres.
#[derive(Debug, Clone, PartialEq)]
pub struct Planform {
    /// Distance from the stroke axis to the first blade's root, mm.
    pub root_offset_mm: f64,
    /// Blades root to tip: (span mm, chord mm).
    pub blades: Vec<(f64, f64)>,
    /// Whether the chord and blade split are nominal (CSV only) rather than the wing's.
    pub nominal: bool,
}

impl Planform {
    /// The planform of a wing.
    pub fn of_wing(w: &wing::Wing) -> Self {
        Planform {
            root_offset_mm: w.root_offset_m * 1000.0,
            blades: w
                .blades
                .iter()
                .map(|b| (b.span_m * 1000.0, b.chord_m * 1000.0))
                .collect(),
            nominal: false,
        }
    }

    /// A nominal planform: `blades` equal blades over `span_mm`, chord [`NOMINAL_CHORD_MM`].
    pub fn nominal(blades: usize, span_mm: f64) -> Self {
        let b = blades.max(1);
        Planform {
            root_offset_mm: 0.0,
            blades: vec![(span_mm / b as f64, NOMINAL_CHORD_MM); b],
            nominal: true,
        }
    }

    /// Rectangles (x0, y0, x1, y1) in mm of each blade: x spanwise from the stroke axis,
    /// y chordwise from the leading edge.
    pub fn rects_mm(&self) -> Vec<(f64, f64, f64, f64)> {
        let mut x = self.root_offset_mm;
        self.blades
            .iter()
            .map(|(s, c)| {
                let r = (x, 0.0, x + s, *c);
                x += s;
                r
            })
            .collect()
    }
}

/// Draw `p` to `<stem>.svg` and `<stem>.png`.
pub fn thumbnail(p: &Planform, stem: &Path) -> Result<(PathBuf, PathBuf)> {
    render_both!(stem, THUMB_PX, draw_planform, p)
}

fn draw_planform<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, p: &Planform) -> Result<()> {
    root.fill(&WHITE).map_err(fig_err)?;
    let max_chord = p.blades.iter().map(|b| b.1).fold(0.0, f64::max);
    let h_mm = SCALE_SPAN_MM * THUMB_PX.1 as f64 / THUMB_PX.0 as f64;
    let top = -0.5 * (h_mm - max_chord).max(0.0);
    let mut chart = ChartBuilder::on(root)
        .build_cartesian_2d(-8.0..SCALE_SPAN_MM - 8.0, (top + h_mm)..top)
        .map_err(fig_err)?;
    let fill = if p.nominal {
        RGBColor(200, 200, 200)
    } else {
        RGBColor(150, 190, 235)
    };
    let edge = if p.nominal {
        RGBColor(120, 120, 120)
    } else {
        RGBColor(20, 60, 120)
    };
    chart
        .draw_series(
            p.rects_mm()
                .into_iter()
                .map(|(x0, y0, x1, y1)| Rectangle::new([(x0, y0), (x1, y1)], fill.filled())),
        )
        .map_err(fig_err)?;
    chart
        .draw_series(
            p.rects_mm()
                .into_iter()
                .map(|(x0, y0, x1, y1)| Rectangle::new([(x0, y0), (x1, y1)], edge.stroke_width(2))),
        )
        .map_err(fig_err)?;
    // The stroke axis.
    chart
        .draw_series(LineSeries::new(
            [(-4.0, top), (-4.0, top + h_mm)],
            BLACK.stroke_width(3),
        ))
        .map_err(fig_err)?;
    Ok(())
}
