//! Fabrication mapping: from a simulated [`Wing`] to a wing an operator can build.
//!
//! The paper builds every wing the same way (Methods, "Manufacture and Test"): a carbon
//! fibre rod is the spar and sets the span; chordwise ribs are glued to it, one per
//! blade; each rib's first 15 mm at the spar is a piece of music wire (the spring that
//! lets the rib twist), the rest a rigid carbon rod so that the rib is as long as the
//! chord at its position; aluminised Mylar is the skin. A wing weighs about 1 g.
//!
//! Stiffness goes as the wire diameter to the fourth power, so a genotype's continuous
//! twist stiffness cannot be built exactly: it is **snapped** to the nearest purchasable
//! gauge (in log space, since gauges are roughly geometric), and the simulator simulates
//! the snapped value. This module holds:
//!
//! # Layout
//!
//! * [`WireCatalogue`] — the purchasable music-wire diameters and the torsion formula
//!   `k_t = G π d⁴ / (32 L)`; [`WireCatalogue::snap`] picks a gauge.
//! * [`Materials`] — densities and section sizes of spar, rib stiffener, skin and wire,
//!   used both by [`crate::morphospace`] (blade masses) and by the build sheet (estimated
//!   mass), so the two agree.
//! * [`snap_wing`] — snaps every elastic twist joint of a wing to the default catalogue.
//! * [`build_sheet`] / [`BuildSheet`] (submodule `sheet`) — spar, ribs, wires, mass, as
//!   Markdown and as a 1:1 SVG planform template (submodule `svg`).
//!
//! # Torsion or bending?
//!
//! The model (`docs/physics.md`) treats the 15 mm wire as a torsion spring. A wire running
//! chordwise from the spar, loaded by a rotation of the rib about the spar, is strictly
//! loaded in bending, `k_b = E π d⁴ / (64 L)`, which for music wire (E ≈ 200 GPa,
//! G ≈ 81.7 GPa) is `E / (2G) ≈ 1.22` times `k_t` — less than half a gauge step. We keep
//! the torsion formula, as specified, and note this as a known source of sim2real gap.

mod sheet;
mod svg;

pub use sheet::{BuildSheet, RibSpec, WireSpec, build_sheet, build_sheet_with};

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::model::{Spring, Wing};

/// Shear modulus of music wire (ASTM A228) in Pa (range 79–83 GPa; `docs/physics.md`
/// lists the sources of every parameter).
pub const MUSIC_WIRE_SHEAR_MODULUS_PA: f64 = 81.7e9;

/// The paper's spring section: the wire occupies the first 15 mm of each rib, metres.
pub const SPRING_SECTION_LENGTH_M: f64 = 0.015;

/// Common hobby music-wire diameters in millimetres.
///
/// Source: ASTM A228 music wire is sold by hobby suppliers (e.g. K&S Precision Metals'
/// metric music-wire range, and the usual 0.1 mm-step spring-wire assortments) in these
/// metric sizes; the list is this project's choice. Replace the catalogue if your supplier differs.
pub const HOBBY_MUSIC_WIRE_DIAMETERS_MM: [f64; 13] = [
    0.20, 0.25, 0.30, 0.35, 0.40, 0.45, 0.50, 0.55, 0.60, 0.70, 0.80, 0.90, 1.00,
];

/// Torsional stiffness of a round wire, `k_t = G π d⁴ / (32 L)`, in N·m/rad.
///
/// `diameter_m` and `length_m` in metres, `shear_modulus_pa` in Pa.
pub fn torsion_stiffness_nm_per_rad(diameter_m: f64, length_m: f64, shear_modulus_pa: f64) -> f64 {
    shear_modulus_pa * std::f64::consts::PI * diameter_m.powi(4) / (32.0 * length_m)
}

/// A catalogue of purchasable wire gauges, all of one material and spring length.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WireCatalogue {
    /// Wire diameters in metres, strictly increasing. Default: [`HOBBY_MUSIC_WIRE_DIAMETERS_MM`].
    pub diameters_m: Vec<f64>,
    /// Free (spring) length of each wire, metres. Default 0.015 ([`SPRING_SECTION_LENGTH_M`]).
    pub spring_length_m: f64,
    /// Shear modulus in Pa. Default 81.7e9 ([`MUSIC_WIRE_SHEAR_MODULUS_PA`]).
    pub shear_modulus_pa: f64,
}

impl Default for WireCatalogue {
    fn default() -> Self {
        WireCatalogue {
            diameters_m: HOBBY_MUSIC_WIRE_DIAMETERS_MM
                .iter()
                .map(|d| d * 1e-3)
                .collect(),
            spring_length_m: SPRING_SECTION_LENGTH_M,
            shear_modulus_pa: MUSIC_WIRE_SHEAR_MODULUS_PA,
        }
    }
}

/// The gauge a stiffness was snapped to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gauge {
    /// Index into [`WireCatalogue::diameters_m`].
    pub index: usize,
    /// Wire diameter, metres.
    pub diameter_m: f64,
    /// The stiffness this gauge gives, N·m/rad.
    pub stiffness_nm_per_rad: f64,
}

impl WireCatalogue {
    /// The default catalogue, built once (every expressed genotype is snapped to it).
    pub fn standard() -> &'static WireCatalogue {
        static STANDARD: std::sync::LazyLock<WireCatalogue> =
            std::sync::LazyLock::new(WireCatalogue::default);
        &STANDARD
    }

    /// Check the catalogue: at least one gauge, diameters finite, positive and strictly
    /// increasing, spring length and modulus finite and positive.
    pub fn validate(&self) -> Result<()> {
        if self.diameters_m.is_empty() {
            return Err(Error::invalid(
                "wire_catalogue.diameters_m",
                "the catalogue is empty",
            ));
        }
        for (i, d) in self.diameters_m.iter().enumerate() {
            if !(d.is_finite() && *d > 0.0) {
                return Err(Error::invalid(
                    format!("wire_catalogue.diameters_m[{i}]"),
                    format!("{d} must be a finite number > 0"),
                ));
            }
            if i > 0 && *d <= self.diameters_m[i - 1] {
                return Err(Error::invalid(
                    format!("wire_catalogue.diameters_m[{i}]"),
                    "diameters must be strictly increasing",
                ));
            }
        }
        for (name, v) in [
            ("wire_catalogue.spring_length_m", self.spring_length_m),
            ("wire_catalogue.shear_modulus_pa", self.shear_modulus_pa),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::invalid(
                    name,
                    format!("{v} must be a finite number > 0"),
                ));
            }
        }
        Ok(())
    }

    /// Stiffness of gauge `index`, N·m/rad. Panics only if `index` is out of range
    /// (an invariant of callers that iterate the catalogue).
    pub fn gauge(&self, index: usize) -> Gauge {
        let d = self.diameters_m[index];
        Gauge {
            index,
            diameter_m: d,
            stiffness_nm_per_rad: torsion_stiffness_nm_per_rad(
                d,
                self.spring_length_m,
                self.shear_modulus_pa,
            ),
        }
    }

    /// All gauges, thinnest first.
    pub fn gauges(&self) -> Vec<Gauge> {
        (0..self.diameters_m.len()).map(|i| self.gauge(i)).collect()
    }

    /// The range of stiffness [`WireCatalogue::snap`] accepts, N·m/rad: from half a
    /// (log) step below the thinnest gauge to half a step above the thickest. With a
    /// single gauge, a factor √2 either side.
    pub fn snappable_range_nm_per_rad(&self) -> (f64, f64) {
        snappable_range(&self.gauges())
    }

    /// The gauge nearest to `stiffness_nm_per_rad` in log space (ties go to the thinner
    /// gauge). A stiffness that is not finite and positive, or that lies more than half
    /// a step outside the catalogue (see [`WireCatalogue::snappable_range_nm_per_rad`]),
    /// is an [`Error::Invalid`] naming `field`.
    pub fn snap(&self, field: &str, stiffness_nm_per_rad: f64) -> Result<Gauge> {
        self.snap_named(|| field.to_string(), stiffness_nm_per_rad)
    }

    /// [`snap`](Self::snap), formatting the field's name only for an error.
    fn snap_named(
        &self,
        field: impl FnOnce() -> String,
        stiffness_nm_per_rad: f64,
    ) -> Result<Gauge> {
        if !(stiffness_nm_per_rad.is_finite() && stiffness_nm_per_rad > 0.0) {
            return Err(Error::invalid(
                field(),
                format!("{stiffness_nm_per_rad} must be a finite stiffness > 0 N·m/rad"),
            ));
        }
        // The gauges are formed once per call (range and search share them).
        let gauges = self.gauges();
        let (lo, hi) = snappable_range(&gauges);
        if stiffness_nm_per_rad < lo || stiffness_nm_per_rad > hi {
            return Err(Error::invalid(
                field(),
                format!(
                    "{stiffness_nm_per_rad:.3e} N·m/rad cannot be built: the wire catalogue \
                     ({:.2}–{:.2} mm over {:.0} mm) covers {lo:.3e}–{hi:.3e} N·m/rad",
                    self.diameters_m[0] * 1e3,
                    self.diameters_m[self.diameters_m.len() - 1] * 1e3,
                    self.spring_length_m * 1e3,
                ),
            ));
        }
        let target = stiffness_nm_per_rad.ln();
        let best = gauges
            .into_iter()
            .map(|g| ((g.stiffness_nm_per_rad.ln() - target).abs(), g))
            .min_by(|(da, a), (db, b)| da.total_cmp(db).then(a.index.cmp(&b.index)))
            .expect("a validated catalogue has at least one gauge");
        Ok(best.1)
    }

    /// The gauge whose stiffness equals `stiffness_nm_per_rad` to 1e-9 relative, if any:
    /// how a build sheet recognises an already snapped joint.
    pub fn exact_gauge(&self, stiffness_nm_per_rad: f64) -> Option<Gauge> {
        self.gauges().into_iter().find(|g| {
            (g.stiffness_nm_per_rad - stiffness_nm_per_rad).abs() <= 1e-9 * g.stiffness_nm_per_rad
        })
    }
}

/// The range of [`WireCatalogue::snappable_range_nm_per_rad`] from the catalogue's
/// gauges (at least one, thinnest first).
fn snappable_range(g: &[Gauge]) -> (f64, f64) {
    let n = g.len();
    let first = g[0].stiffness_nm_per_rad;
    let last = g[n - 1].stiffness_nm_per_rad;
    if n == 1 {
        return (first / 2f64.sqrt(), last * 2f64.sqrt());
    }
    let lo = first / (g[1].stiffness_nm_per_rad / first).sqrt();
    let hi = last * (last / g[n - 2].stiffness_nm_per_rad).sqrt();
    (lo, hi)
}

/// Snap one elastic twist joint: the stiffness goes to the nearest gauge and the damping
/// scales by √(k_new / k_old), which keeps the joint's damping ratio ζ = c / (2√(k I)).
pub fn snap_spring(catalogue: &WireCatalogue, field: &str, spring: &Spring) -> Result<Spring> {
    snap_spring_named(catalogue, || field.to_string(), spring)
}

/// [`snap_spring`], formatting the field's name only for an error.
fn snap_spring_named(
    catalogue: &WireCatalogue,
    field: impl FnOnce() -> String,
    spring: &Spring,
) -> Result<Spring> {
    let gauge = catalogue.snap_named(field, spring.stiffness_nm_per_rad)?;
    let scale = (gauge.stiffness_nm_per_rad / spring.stiffness_nm_per_rad).sqrt();
    Ok(Spring {
        stiffness_nm_per_rad: gauge.stiffness_nm_per_rad,
        damping_nms_per_rad: spring.damping_nms_per_rad * scale,
    })
}

/// The wing as it can be built: every elastic twist joint snapped to the default
/// [`WireCatalogue`] (see [`snap_spring`]); rigid joints stay rigid; bend joints are not
/// realised by wire (the spar sets them) and are left as they are. Snapping is
/// idempotent. Errors if the wing is invalid or a twist stiffness is out of the
/// catalogue's range.
pub fn snap_wing(wing: &Wing) -> Result<Wing> {
    // Every expressed genotype is snapped: the default catalogue is built once.
    static DEFAULT: std::sync::LazyLock<WireCatalogue> =
        std::sync::LazyLock::new(WireCatalogue::default);
    snap_wing_with(wing, &DEFAULT)
}

/// [`snap_wing`] with a given catalogue.
pub fn snap_wing_with(wing: &Wing, catalogue: &WireCatalogue) -> Result<Wing> {
    wing.validate()?;
    catalogue.validate()?;
    snap_validated(wing.clone(), catalogue)
}

/// Snap a wing and catalogue both already validated (a just-expressed wing, the
/// standard catalogue): the work of [`snap_wing_with`] without checking them again.
pub(crate) fn snap_validated(mut wing: Wing, catalogue: &WireCatalogue) -> Result<Wing> {
    for (i, blade) in wing.blades.iter_mut().enumerate() {
        if let Some(s) = &blade.twist {
            let field = || format!("blades[{i}].twist.stiffness_nm_per_rad");
            blade.twist = Some(snap_spring_named(catalogue, field, s)?);
        }
    }
    Ok(wing)
}

/// Materials and section sizes of the paper's build, used for blade masses and the
/// build sheet's mass estimate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Materials {
    /// Spar: pultruded carbon-fibre rod diameter, metres. Default 0.001 (1 mm).
    pub spar_diameter_m: f64,
    /// Rib stiffener: carbon-fibre rod diameter, metres. Default 0.0005 (0.5 mm).
    pub rib_rod_diameter_m: f64,
    /// Density of pultruded carbon-fibre rod, kg/m³ (typically 1500–1600). Default 1550.
    pub carbon_density_kg_per_m3: f64,
    /// Density of music wire (high-carbon steel), kg/m³. Default 7850.
    pub wire_density_kg_per_m3: f64,
    /// Skin: areal density of aluminised Mylar, kg/m² (6 µm PET at 1390 kg/m³ plus the
    /// aluminium coat ≈ 8.5 g/m²). Default 0.0085.
    pub skin_areal_density_kg_per_m2: f64,
}

impl Default for Materials {
    fn default() -> Self {
        Materials {
            spar_diameter_m: 0.001,
            rib_rod_diameter_m: 0.0005,
            carbon_density_kg_per_m3: 1550.0,
            wire_density_kg_per_m3: 7850.0,
            skin_areal_density_kg_per_m2: 0.0085,
        }
    }
}

impl Materials {
    /// Mass per metre of spar, kg/m.
    pub fn spar_kg_per_m(&self) -> f64 {
        rod_kg_per_m(self.spar_diameter_m, self.carbon_density_kg_per_m3)
    }

    /// Mass of a blade's skin (span × chord of Mylar) and its share of the spar, kg:
    /// what a blade weighs before its rib.
    pub fn blade_shell_mass_kg(&self, span_m: f64, chord_m: f64) -> f64 {
        self.skin_areal_density_kg_per_m2 * span_m * chord_m + self.spar_kg_per_m() * span_m
    }

    /// Structural mass of one rib, kg: `spring_length_m` of wire of `wire_diameter_m`
    /// plus a carbon stiffener for the rest of the chord, or (rigid rib,
    /// `wire_diameter_m = None`) a carbon rod the whole chord long.
    pub fn rib_structure_mass_kg(
        &self,
        chord_m: f64,
        wire_diameter_m: Option<f64>,
        spring_length_m: f64,
    ) -> f64 {
        let carbon = rod_kg_per_m(self.rib_rod_diameter_m, self.carbon_density_kg_per_m3);
        match wire_diameter_m {
            None => carbon * chord_m,
            Some(d) => {
                rod_kg_per_m(d, self.wire_density_kg_per_m3) * spring_length_m
                    + carbon * (chord_m - spring_length_m).max(0.0)
            }
        }
    }

    /// Check every field is finite and positive.
    pub fn validate(&self) -> Result<()> {
        for (name, v) in [
            ("materials.spar_diameter_m", self.spar_diameter_m),
            ("materials.rib_rod_diameter_m", self.rib_rod_diameter_m),
            (
                "materials.carbon_density_kg_per_m3",
                self.carbon_density_kg_per_m3,
            ),
            (
                "materials.wire_density_kg_per_m3",
                self.wire_density_kg_per_m3,
            ),
            (
                "materials.skin_areal_density_kg_per_m2",
                self.skin_areal_density_kg_per_m2,
            ),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::invalid(
                    name,
                    format!("{v} must be a finite number > 0"),
                ));
            }
        }
        Ok(())
    }
}

/// Mass per metre of a solid round rod, kg/m.
fn rod_kg_per_m(diameter_m: f64, density_kg_per_m3: f64) -> f64 {
    density_kg_per_m3 * std::f64::consts::PI * diameter_m * diameter_m / 4.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn snappable_range_brackets_the_catalogue() {
        let c = WireCatalogue::default();
        let (lo, hi) = c.snappable_range_nm_per_rad();
        let g = c.gauges();
        assert!(lo < g[0].stiffness_nm_per_rad && hi > g[12].stiffness_nm_per_rad);
        assert_eq!(c.snap("k", lo * 1.0001).expect("in range").index, 0);
        assert!(c.snap("k", lo * 0.999).is_err());
        assert_eq!(c.snap("k", hi * 0.999).expect("in range").index, 12);
        assert!(c.snap("k", hi * 1.001).is_err());
        assert!(c.snap("k", f64::NAN).is_err());
    }

    #[test]
    fn rigid_rib_is_a_full_carbon_rod() {
        let m = Materials::default();
        let rod = m.rib_structure_mass_kg(0.05, None, 0.015);
        let expect = 1550.0 * std::f64::consts::PI * 0.0005f64.powi(2) / 4.0 * 0.05;
        assert!((rod - expect).abs() < 1e-15);
    }
}
