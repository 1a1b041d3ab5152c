//! The build sheet of a wing: what to cut, what to glue where, and what it should weigh.
//!
//! One rib per blade, at the blade's mid-span, as long as the blade's chord (the paper:
//! "the rib length is the same as the wing shape geometry at that position"). An elastic
//! rib starts with the catalogue's spring length (15 mm) of music wire at the spar, then a carbon
//! stiffener for the rest of the chord; a rigid rib (twist `null`) is carbon all the way.
//! The skin follows the blades' stepped planform. If the design's blade is heavier than
//! its parts, the difference is ballast glued at the rib's mid-chord; if lighter, the
//! sheet says so in its notes (the built wing will be heavier than simulated).

use crate::error::{Error, Result};
use crate::fabrication::{Gauge, Materials, WireCatalogue};
use crate::model::Wing;

/// The spring wire of one elastic rib.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WireSpec {
    /// Wire diameter, metres.
    pub diameter_m: f64,
    /// Free length of the spring section, metres.
    pub spring_length_m: f64,
    /// The stiffness this wire gives, N·m/rad.
    pub stiffness_nm_per_rad: f64,
    /// The stiffness the wing asked for, N·m/rad (equal to the above if already snapped).
    pub design_stiffness_nm_per_rad: f64,
}

/// One rib: where it goes, how long it is, what it is made of.
#[derive(Debug, Clone, PartialEq)]
pub struct RibSpec {
    /// Blade (and rib) index from the root, 0-based.
    pub blade: usize,
    /// Inboard edge of the blade's skin panel, metres from the wing root along the spar.
    pub blade_start_m: f64,
    /// Outboard edge of the blade's skin panel, metres from the wing root.
    pub blade_end_m: f64,
    /// Rib position, metres from the wing root along the spar (the blade's mid-span).
    pub position_m: f64,
    /// Rib length = the blade's chord, metres.
    pub length_m: f64,
    /// The spring wire, or `None` for a rigid rib.
    pub wire: Option<WireSpec>,
    /// Length of the carbon stiffener, metres (chord minus the spring section).
    pub stiffener_length_m: f64,
    /// Mass of wire and stiffener, kg.
    pub structure_mass_kg: f64,
    /// Ballast to glue at the rib's mid-chord so the blade weighs what was simulated, kg.
    pub ballast_kg: f64,
}

/// Everything the operator needs to build one wing.
#[derive(Debug, Clone, PartialEq)]
pub struct BuildSheet {
    /// The wing's label.
    pub label: String,
    /// Spar (carbon rod) length = total span, metres.
    pub spar_length_m: f64,
    /// Spar diameter, metres.
    pub spar_diameter_m: f64,
    /// Spar mass, kg.
    pub spar_mass_kg: f64,
    /// Rib stiffener rod diameter, metres.
    pub rib_rod_diameter_m: f64,
    /// The ribs from root to tip.
    pub ribs: Vec<RibSpec>,
    /// Skin (Mylar) area, m².
    pub skin_area_m2: f64,
    /// Skin mass, kg.
    pub skin_mass_kg: f64,
    /// Estimated mass of the built wing: spar + skin + ribs + ballast, kg.
    pub estimated_mass_kg: f64,
    /// Mass of the wing as simulated, kg.
    pub design_mass_kg: f64,
    /// Warnings for the operator (snapped stiffness, blades lighter than their parts, ...).
    pub notes: Vec<String>,
    /// Distance from the stroke axis to the wing root, metres.
    pub root_offset_m: f64,
    /// The materials the estimate assumed.
    pub materials: Materials,
}

/// The build sheet of a wing with the default [`WireCatalogue`] and [`Materials`].
///
/// Elastic twist joints whose stiffness is not exactly a catalogue gauge are snapped to
/// the nearest one (and noted). Errors if the wing is invalid, a stiffness is outside
/// the catalogue, or an elastic rib is not longer than its spring section.
pub fn build_sheet(wing: &Wing) -> Result<BuildSheet> {
    build_sheet_with(wing, &WireCatalogue::default(), &Materials::default())
}

/// [`build_sheet`] with a given catalogue and materials.
pub fn build_sheet_with(
    wing: &Wing,
    catalogue: &WireCatalogue,
    materials: &Materials,
) -> Result<BuildSheet> {
    wing.validate()?;
    catalogue.validate()?;
    materials.validate()?;
    let mut notes = Vec::new();
    let mut ribs = Vec::with_capacity(wing.blades.len());
    let mut start = 0.0;
    for (i, blade) in wing.blades.iter().enumerate() {
        let wire = match &blade.twist {
            None => None,
            Some(s) => {
                let field = format!("blades[{i}].twist.stiffness_nm_per_rad");
                let gauge: Gauge = match catalogue.exact_gauge(s.stiffness_nm_per_rad) {
                    Some(g) => g,
                    None => {
                        let g = catalogue.snap(&field, s.stiffness_nm_per_rad)?;
                        notes.push(format!(
                            "Rib {}: design twist stiffness {:.3e} N·m/rad is not a stock \
                             gauge; built with {:.2} mm wire ({:.3e} N·m/rad). Simulate the \
                             snapped wing.",
                            i + 1,
                            s.stiffness_nm_per_rad,
                            g.diameter_m * 1e3,
                            g.stiffness_nm_per_rad
                        ));
                        g
                    }
                };
                if blade.chord_m <= catalogue.spring_length_m {
                    return Err(Error::invalid(
                        format!("blades[{i}].chord_m"),
                        format!(
                            "{:.1} mm is too short for an elastic rib: it must exceed the \
                             {:.0} mm spring section",
                            blade.chord_m * 1e3,
                            catalogue.spring_length_m * 1e3
                        ),
                    ));
                }
                Some(WireSpec {
                    diameter_m: gauge.diameter_m,
                    spring_length_m: catalogue.spring_length_m,
                    stiffness_nm_per_rad: gauge.stiffness_nm_per_rad,
                    design_stiffness_nm_per_rad: s.stiffness_nm_per_rad,
                })
            }
        };
        let structure = materials.rib_structure_mass_kg(
            blade.chord_m,
            wire.map(|w| w.diameter_m),
            catalogue.spring_length_m,
        );
        let shell = materials.blade_shell_mass_kg(blade.span_m, blade.chord_m);
        let spare = blade.mass_kg - shell - structure;
        // Below a microgram, a negative spare mass is rounding, not a design problem.
        if spare < -1e-9 {
            notes.push(format!(
                "Blade {}: the design weighs {:.3} g but its skin, spar share and rib weigh \
                 {:.3} g; the built wing will be {:.3} g heavier here.",
                i + 1,
                blade.mass_kg * 1e3,
                (shell + structure) * 1e3,
                -spare * 1e3
            ));
        }
        let end = start + blade.span_m;
        ribs.push(RibSpec {
            blade: i,
            blade_start_m: start,
            blade_end_m: end,
            position_m: 0.5 * (start + end),
            length_m: blade.chord_m,
            wire,
            stiffener_length_m: if wire.is_some() {
                blade.chord_m - catalogue.spring_length_m
            } else {
                blade.chord_m
            },
            structure_mass_kg: structure,
            ballast_kg: spare.max(0.0),
        });
        start = end;
    }
    if wing.blades.iter().any(|b| b.bend.is_some()) {
        notes.push(
            "Bend stiffness is not built per blade: the uniform spar sets it. Expect a \
             sim2real difference if the design's bend springs differ much from the spar's."
                .into(),
        );
    }
    let span = wing.span_m();
    let spar_mass = materials.spar_kg_per_m() * span;
    let skin_area = wing.area_m2();
    let skin_mass = materials.skin_areal_density_kg_per_m2 * skin_area;
    let ribs_mass: f64 = ribs
        .iter()
        .map(|r| r.structure_mass_kg + r.ballast_kg)
        .sum();
    Ok(BuildSheet {
        label: wing.label.clone(),
        spar_length_m: span,
        spar_diameter_m: materials.spar_diameter_m,
        spar_mass_kg: spar_mass,
        rib_rod_diameter_m: materials.rib_rod_diameter_m,
        ribs,
        skin_area_m2: skin_area,
        skin_mass_kg: skin_mass,
        estimated_mass_kg: spar_mass + skin_mass + ribs_mass,
        design_mass_kg: wing.mass_kg(),
        notes,
        root_offset_m: wing.root_offset_m,
        materials: *materials,
    })
}

impl BuildSheet {
    /// The sheet as Markdown: summary, cut list, rib table, mass breakdown, notes; it
    /// names its 1:1 template `planform.svg` (as `flapfarm wing build-sheet` writes it).
    pub fn to_markdown(&self) -> String {
        self.to_markdown_naming("planform.svg")
    }

    /// [`to_markdown`](Self::to_markdown) naming the 1:1 template as it is written
    /// beside the sheet (`template`, e.g. `job-7-template.svg`).
    pub fn to_markdown_naming(&self, template: &str) -> String {
        use std::fmt::Write;
        let mut s = String::new();
        let title = if self.label.is_empty() {
            "wing"
        } else {
            &self.label
        };
        let _ = writeln!(s, "# Build sheet: {title}\n");
        let _ = writeln!(
            s,
            "Span {:.1} mm, {} blades, estimated mass {:.3} g (simulated {:.3} g). Print \
             `{template}` at 100 % (no fit-to-page) and check the 50 mm scale bar.\n",
            self.spar_length_m * 1e3,
            self.ribs.len(),
            self.estimated_mass_kg * 1e3,
            self.design_mass_kg * 1e3
        );
        if self.root_offset_m > 0.0 {
            let _ = writeln!(
                s,
                "Mount the wing root {:.1} mm from the stroke axis.\n",
                self.root_offset_m * 1e3
            );
        }
        let _ = writeln!(s, "## Cut list\n");
        let _ = writeln!(
            s,
            "- Spar: carbon rod Ø {:.2} mm, {:.1} mm long.",
            self.spar_diameter_m * 1e3,
            self.spar_length_m * 1e3
        );
        for r in &self.ribs {
            match &r.wire {
                Some(w) => {
                    let _ = writeln!(
                        s,
                        "- Rib {}: music wire Ø {:.2} mm, {:.0} mm spring section (plus what \
                         you need to glue it), and carbon rod Ø {:.2} mm, {:.1} mm.",
                        r.blade + 1,
                        w.diameter_m * 1e3,
                        w.spring_length_m * 1e3,
                        self.rib_rod_diameter_m * 1e3,
                        r.stiffener_length_m * 1e3
                    );
                }
                None => {
                    let _ = writeln!(
                        s,
                        "- Rib {}: carbon rod Ø {:.2} mm, {:.1} mm (rigid rib).",
                        r.blade + 1,
                        self.rib_rod_diameter_m * 1e3,
                        r.stiffener_length_m * 1e3
                    );
                }
            }
        }
        let _ = writeln!(
            s,
            "- Skin: aluminised Mylar, {:.0} mm², cut to the template outline.\n",
            self.skin_area_m2 * 1e6
        );
        let _ = writeln!(s, "## Ribs (positions from the wing root along the spar)\n");
        let _ = writeln!(
            s,
            "| rib | panel (mm) | position (mm) | length = chord (mm) | wire Ø (mm) | spring (mm) | k (N·m/rad) | stiffener (mm) | ballast (g) |"
        );
        let _ = writeln!(s, "| --- | --- | --- | --- | --- | --- | --- | --- | --- |");
        for r in &self.ribs {
            let (d, l, k) = match &r.wire {
                Some(w) => (
                    format!("{:.2}", w.diameter_m * 1e3),
                    format!("{:.0}", w.spring_length_m * 1e3),
                    format!("{:.3e}", w.stiffness_nm_per_rad),
                ),
                None => ("rigid".into(), "—".into(), "rigid".into()),
            };
            let _ = writeln!(
                s,
                "| {} | {:.1}–{:.1} | {:.1} | {:.1} | {d} | {l} | {k} | {:.1} | {:.3} |",
                r.blade + 1,
                r.blade_start_m * 1e3,
                r.blade_end_m * 1e3,
                r.position_m * 1e3,
                r.length_m * 1e3,
                r.stiffener_length_m * 1e3,
                r.ballast_kg * 1e3
            );
        }
        let _ = writeln!(s, "\n## Mass estimate\n");
        let _ = writeln!(s, "| part | mass (g) |\n| --- | --- |");
        let _ = writeln!(s, "| spar | {:.3} |", self.spar_mass_kg * 1e3);
        let _ = writeln!(s, "| skin | {:.3} |", self.skin_mass_kg * 1e3);
        let structure: f64 = self.ribs.iter().map(|r| r.structure_mass_kg).sum();
        let ballast: f64 = self.ribs.iter().map(|r| r.ballast_kg).sum();
        let _ = writeln!(s, "| ribs (wire + carbon) | {:.3} |", structure * 1e3);
        let _ = writeln!(s, "| ballast | {:.3} |", ballast * 1e3);
        let _ = writeln!(s, "| **total** | **{:.3}** |", self.estimated_mass_kg * 1e3);
        let m = &self.materials;
        let _ = writeln!(
            s,
            "\nDensities: carbon {:.0} kg/m³, music wire {:.0} kg/m³, Mylar skin {:.1} g/m²; \
             adhesive not counted.",
            m.carbon_density_kg_per_m3,
            m.wire_density_kg_per_m3,
            m.skin_areal_density_kg_per_m2 * 1e3
        );
        let _ = writeln!(s, "\n## Steps\n");
        let _ = writeln!(
            s,
            "1. Cut the spar; mark the rib positions from the root end.\n\
             2. Glue each rib's spring wire perpendicular to the spar, then the carbon \
             stiffener in line with it, so the rib's length is as listed.\n\
             3. Glue ballast (if any) at each rib's mid-chord.\n\
             4. Lay the Mylar on the template, glue spar and rib stiffeners to it, trim \
             to the outline. Do not glue the skin over the spring sections' free length.\n\
             5. Weigh the wing: it should be within 10 % of the estimate."
        );
        if !self.notes.is_empty() {
            let _ = writeln!(s, "\n## Notes\n");
            for n in &self.notes {
                let _ = writeln!(s, "- {n}");
            }
        }
        s
    }

    /// The 1:1 planform template as SVG (see the `svg` module).
    pub fn to_svg(&self) -> String {
        super::svg::planform(self)
    }
}
