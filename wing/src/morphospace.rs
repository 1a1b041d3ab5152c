//! The genotype: a fixed-length vector of genes, its bounds (the [`Morphospace`]), and its
//! expression into a buildable [`Wing`].
//!
//! The paper's genotype is a *wing generator evaluated at a set of evolved positions
//! along the span*. Here the generator's values are carried by the genes directly: each
//! of `b_max` blade **slots** holds a position along the span and the generator's values
//! there (chord, twist and bend stiffness, rib mass). The blade-count gene says how many
//! slots are expressed; the others are carried along silently, as in the paper, so
//! crossover can switch them back on.
//!
//! # Gene layout (length `2 + 5 · b_max`)
//!
//! | index | name | meaning | bounds (default) |
//! | --- | --- | --- | --- |
//! | 0 | `span_m` | total span S, metres | `span_min_m..span_max_m` (0.05–0.526) |
//! | 1 | `blades` | blade count B, **integer gene** (rounded half away from zero) | `1..b_max` (1–6) |
//! | 2 + 5k | `slot[k].position` | where slot k's rib sits, as a fraction of S | 0–1 |
//! | 3 + 5k | `slot[k].chord_m` | chord (= rib length), metres | `chord_min_m..chord_max_m` (0.02–0.10) |
//! | 4 + 5k | `slot[k].log10_twist_nm_per_rad` | log₁₀ of the twist (rib spring) stiffness | log₁₀ of `twist_min/max` (8e-4–0.2) |
//! | 5 + 5k | `slot[k].log10_bend_nm_per_rad` | log₁₀ of the bend stiffness to the inboard blade | log₁₀ of `bend_min/max` (0.05–5) |
//! | 6 + 5k | `slot[k].rib_mass_kg` | mass of the rib (wire + stiffener + ballast), kg | `rib_mass_min_kg..rib_mass_max_kg` (9e-5–3e-4) |
//!
//! # Expression
//!
//! 1. Every gene is checked against its bounds; a NaN or out-of-range gene is an
//!    [`Error::Invalid`] naming it (nothing is clamped). The blade-count gene is rounded.
//! 2. The first B slots are sorted by position (ties by slot index). Blade extents come
//!    from the positions: the boundary between blades i and i+1 is the midpoint of their
//!    positions, the first blade starts at the root and the last ends at the tip; this
//!    share eᵢ is blended with the equal share, fᵢ = (1 − λ)·eᵢ + λ/B with
//!    λ = `min_blade_share`, so no blade is shorter than λ·S/B however close two
//!    positions are. Blade i spans fᵢ·S.
//! 3. Each blade gets its slot's chord, twist stiffness, bend stiffness, and mass =
//!    skin + spar share + rib mass ([`Materials`]); spar on the leading edge
//!    (`pitch_axis_chords` = 0).
//! 4. Damping: every joint gets damping c = 2ζ√(k·I) with ζ = `damping_ratio` and I the
//!    moment of inertia, about the joint's axis, of all blades outboard of it (twist:
//!    Σ mⱼcⱼ²/3 about the spar; bend: Σ mⱼ(sⱼ²/12 + dⱼ²) about the joint, dⱼ the distance
//!    of blade j's centre from the joint). Joints are never undamped.
//! 5. [`Morphospace::express`] then snaps each twist stiffness to the music-wire
//!    catalogue ([`crate::fabrication::snap_wing`]): the returned wing is the one that
//!    can be built, and the one to simulate.
//!
//! # Calibration against the paper (why the fronts lift ~10× more than Fig. 1c)
//!
//! The default bounds span the paper's designs: spans 50–526 mm and 1–5 blades (its
//! Table II, also `examples/transfers/`), the chords of the wings mapped from
//! its designs (20–88 mm, `examples/wings/`), wing masses 0.16–1.74 g (the paper: "a
//! completed wing approximately weighed 1 gram"). A lift–power front of this morphospace at
//! the paper's stated stroke (5 Hz, ±40°) reaches ≈ 1.25 N, ~10× the paper's front
//! (Fig. 1c: 10–200 mN) and its largest simulated lift (Table II: L_S = 13.9 g, EV-M).
//! The chord range is not the cause. On the same geometries (the shipped example wings;
//! `cargo run --release -p wing --example chain_check -- scan`), mean lift in grams:
//!
//! | wing | paper L_S | ±40° | ±20° | ±40°, chords × 0.75 | ±40°, chords × 0.5 |
//! | --- | --- | --- | --- | --- | --- |
//! | CD-B | 3.8 | 6.6 | 2.6 | 6.9 | 4.2 |
//! | EV-A | 3.4 | 13.2 | 3.3 | 9.5 | 4.4 |
//! | EV-C | 2.9 | 13.4 | 2.9 | 8.5 | 3.4 |
//! | EV-I | 5.4 | 30.8 | 7.3 | 23.0 | 11.6 |
//! | EV-L | 10.1 | 44.6 | 10.2 | 33.0 | 17.0 |
//! | EV-M | 13.9 | 52.8 | 13.2 | 40.5 | 21.7 |
//!
//! At ±40° this simulator gives 1.7–5.7× the paper's L_S (EV wings 3.8–5.7×); at ±20° it
//! reproduces them (0.68–1.35×, EV-A, EV-C, EV-L, EV-M within 5 %). Translational lift
//! goes as (A·f)², so the paper's simulated stroke behaves as half the stated amplitude
//! (±40° read as a 40° peak-to-peak range), or its force model carries an equivalent
//! factor ≈ 4. Its *measured* lifts fit ±40° instead (CD-B: L_R 6.4 g, ours 6.6 g). Halving
//! every chord removes only 1.6–3.9× and would leave the paper's own designs outside the
//! bounds; a 136 mN wing of 526 mm at ±40° would need a mean chord near 13 mm (at
//! C_L ≈ 1.5: L = ½ρ C_L ⟨φ̇²⟩ c S³/3), below the 15 mm spring section every rib must
//! hold. The rest of the factor 10 (EV-M 52.8 g → 127 g) is the search filling a corner
//! of the bounds: the best of the `examples/paper.toml` front (seed 2026, 1.248 N) has 2
//! blades over 526 mm, both at the 100 mm chord bound, the stiffest twist gauge and bend
//! springs at their 5 N·m/rad bound — a stiff plate the size of the paper's largest
//! design, but untapered (the example EV wings taper to 28–46 mm at the tip). The
//! same campaign at ±20° (amplitude 0.349 rad) ends with a front of 0.7 µN–0.347 N,
//! against the paper's 10–200 mN: the same order, its top 1.7× higher. So the bounds are
//! kept; to compare absolute lifts with the paper's simulated ones, run the campaign at
//! ±20°.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::fabrication::{self, Materials, WireCatalogue};
use crate::model::{Blade, MAX_BLADES, MAX_SPAN_M, Spring, Wing};

/// Genes per blade slot: position, chord, log₁₀ twist, log₁₀ bend, rib mass.
pub const GENES_PER_SLOT: usize = 5;
/// Genes before the first slot: span, blade count.
pub const HEADER_GENES: usize = 2;

/// The bounds of the genotype and the constants of its expression.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Morphospace {
    /// Smallest total span, metres. The paper's designs go 50–526 mm. Default 0.05.
    pub span_min_m: f64,
    /// Largest total span, metres. Default 0.526 (the paper's largest transferred design,
    /// which is also its C_MS normaliser S_max).
    pub span_max_m: f64,
    /// Largest blade count B_max (the smallest is 1); also the number of blade slots.
    /// Default 6 (the paper's C_MS normaliser B_max).
    pub b_max: usize,
    /// Smallest chord, metres; must exceed the 15 mm spring section so every rib can be
    /// built. Default 0.02.
    pub chord_min_m: f64,
    /// Largest chord, metres. Default 0.10.
    pub chord_max_m: f64,
    /// Softest twist (rib spring) stiffness, N·m/rad; gene on a log₁₀ scale. Must be
    /// within the wire catalogue's range. Default 8e-4 (≈ the 0.20 mm gauge).
    pub twist_min_nm_per_rad: f64,
    /// Stiffest twist stiffness, N·m/rad. Large 5–6-blade wings need stiff ribs to keep
    /// their serial twist under 90°. Default 0.2 (snaps to the 0.80 mm gauge).
    pub twist_max_nm_per_rad: f64,
    /// Softest bend stiffness, N·m/rad; gene on a log₁₀ scale. (A 1 mm carbon spar has
    /// EI ≈ 6e-3 N·m², i.e. 0.06–0.6 N·m/rad over 10–100 mm.) Default 0.05.
    pub bend_min_nm_per_rad: f64,
    /// Stiffest bend stiffness, N·m/rad. Default 5.
    pub bend_max_nm_per_rad: f64,
    /// Lightest rib, kg; must be at least the heaviest structural rib (wire + stiffener at
    /// `chord_max_m` and the gauge `twist_max` snaps to) so the build can realise it with
    /// ballast. Default 9e-5 (0.09 g).
    pub rib_mass_min_kg: f64,
    /// Heaviest rib, kg. Default 3e-4 (0.3 g).
    pub rib_mass_max_kg: f64,
    /// Damping ratio ζ of every joint, relative to the outboard inertia (see the module
    /// doc), in `[0, 2]`. Default 0.05.
    pub damping_ratio: f64,
    /// λ in `[0, 1)`: each blade is at least λ·S/B long. Default 0.5.
    pub min_blade_share: f64,
    /// Root offset of the expressed wing from the stroke axis, metres. Default 0.
    pub root_offset_m: f64,
}

impl Default for Morphospace {
    fn default() -> Self {
        Morphospace {
            span_min_m: 0.05,
            span_max_m: 0.526,
            b_max: 6,
            chord_min_m: 0.02,
            chord_max_m: 0.10,
            twist_min_nm_per_rad: 8e-4,
            twist_max_nm_per_rad: 0.2,
            bend_min_nm_per_rad: 0.05,
            bend_max_nm_per_rad: 5.0,
            rib_mass_min_kg: 9e-5,
            rib_mass_max_kg: 3e-4,
            damping_ratio: 0.05,
            min_blade_share: 0.5,
            root_offset_m: 0.0,
        }
    }
}

/// One gene's name and bounds (inclusive).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GeneSpec {
    /// Name, e.g. `span_m` or `slot[2].chord_m`.
    pub name: String,
    /// Lower bound (inclusive).
    pub lo: f64,
    /// Upper bound (inclusive).
    pub hi: f64,
    /// Whether the gene is rounded to an integer on expression.
    pub integer: bool,
}

/// A genotype file: `{"genes": [...]}` with an optional morphospace and label.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Genotype {
    /// Free-form label given to the expressed wing. Default empty.
    #[serde(default)]
    pub label: String,
    /// The genes, in the layout of [`Morphospace::genes`].
    pub genes: Vec<f64>,
    /// The morphospace the genes belong to. Default: [`Morphospace::default`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub morphospace: Option<Morphospace>,
}

impl Genotype {
    /// Parse a genotype file.
    pub fn from_json(text: &str) -> Result<Self> {
        Ok(serde_json::from_str(text)?)
    }
}

impl Morphospace {
    /// Parse a morphospace from JSON (missing fields take their defaults) and validate it.
    pub fn from_json(text: &str) -> Result<Self> {
        let m: Morphospace = serde_json::from_str(text)?;
        m.validate()?;
        Ok(m)
    }

    /// Check that every range is finite, ordered and physically buildable.
    pub fn validate(&self) -> Result<()> {
        let pairs = [
            ("span", self.span_min_m, self.span_max_m),
            ("chord", self.chord_min_m, self.chord_max_m),
            (
                "twist",
                self.twist_min_nm_per_rad,
                self.twist_max_nm_per_rad,
            ),
            ("bend", self.bend_min_nm_per_rad, self.bend_max_nm_per_rad),
            ("rib_mass", self.rib_mass_min_kg, self.rib_mass_max_kg),
        ];
        for (name, lo, hi) in pairs {
            if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && lo <= hi) {
                return Err(Error::invalid(
                    format!("morphospace.{name}"),
                    format!("range {lo}..{hi} must be finite, > 0 and ordered"),
                ));
            }
        }
        if self.span_max_m > MAX_SPAN_M {
            return Err(Error::invalid(
                "morphospace.span_max_m",
                format!("{} m exceeds {MAX_SPAN_M} m", self.span_max_m),
            ));
        }
        if !(1..=MAX_BLADES).contains(&self.b_max) {
            return Err(Error::invalid(
                "morphospace.b_max",
                format!("{} must be in 1..={MAX_BLADES}", self.b_max),
            ));
        }
        let catalogue = WireCatalogue::standard();
        if self.chord_min_m <= catalogue.spring_length_m {
            return Err(Error::invalid(
                "morphospace.chord_min_m",
                format!(
                    "{} m leaves no room for the rib: it must exceed the {} m spring section",
                    self.chord_min_m, catalogue.spring_length_m
                ),
            ));
        }
        let (klo, khi) = catalogue.snappable_range_nm_per_rad();
        if self.twist_min_nm_per_rad < klo || self.twist_max_nm_per_rad > khi {
            return Err(Error::invalid(
                "morphospace.twist",
                format!(
                    "range {}..{} N·m/rad is outside what the wire catalogue can build \
                     ({klo:.3e}..{khi:.3e})",
                    self.twist_min_nm_per_rad, self.twist_max_nm_per_rad
                ),
            ));
        }
        let heaviest = catalogue
            .snap(
                "morphospace.twist_max_nm_per_rad",
                self.twist_max_nm_per_rad,
            )?
            .diameter_m;
        let rib = Materials::default().rib_structure_mass_kg(
            self.chord_max_m,
            Some(heaviest),
            catalogue.spring_length_m,
        );
        if self.rib_mass_min_kg < rib {
            return Err(Error::invalid(
                "morphospace.rib_mass_min_kg",
                format!(
                    "{} kg is lighter than the heaviest rib that can be built ({rib:.3e} kg)",
                    self.rib_mass_min_kg
                ),
            ));
        }
        if !(self.damping_ratio.is_finite() && (0.0..=2.0).contains(&self.damping_ratio)) {
            return Err(Error::invalid(
                "morphospace.damping_ratio",
                format!("{} is outside [0, 2]", self.damping_ratio),
            ));
        }
        if !(self.min_blade_share.is_finite() && (0.0..1.0).contains(&self.min_blade_share)) {
            return Err(Error::invalid(
                "morphospace.min_blade_share",
                format!("{} is outside [0, 1)", self.min_blade_share),
            ));
        }
        if !(self.root_offset_m.is_finite() && self.root_offset_m >= 0.0) {
            return Err(Error::invalid(
                "morphospace.root_offset_m",
                format!("{} must be a finite number >= 0", self.root_offset_m),
            ));
        }
        Ok(())
    }

    /// Number of genes: `2 + 5 · b_max`.
    pub fn gene_count(&self) -> usize {
        HEADER_GENES + GENES_PER_SLOT * self.b_max
    }

    /// Names and bounds of every gene, in genotype order (see the module doc).
    pub fn genes(&self) -> Vec<GeneSpec> {
        let spec = |name: String, lo: f64, hi: f64, integer: bool| GeneSpec {
            name,
            lo,
            hi,
            integer,
        };
        let mut out = Vec::with_capacity(self.gene_count());
        out.push(spec(
            "span_m".into(),
            self.span_min_m,
            self.span_max_m,
            false,
        ));
        out.push(spec("blades".into(), 1.0, self.b_max as f64, true));
        for k in 0..self.b_max {
            out.push(spec(format!("slot[{k}].position"), 0.0, 1.0, false));
            out.push(spec(
                format!("slot[{k}].chord_m"),
                self.chord_min_m,
                self.chord_max_m,
                false,
            ));
            out.push(spec(
                format!("slot[{k}].log10_twist_nm_per_rad"),
                self.twist_min_nm_per_rad.log10(),
                self.twist_max_nm_per_rad.log10(),
                false,
            ));
            out.push(spec(
                format!("slot[{k}].log10_bend_nm_per_rad"),
                self.bend_min_nm_per_rad.log10(),
                self.bend_max_nm_per_rad.log10(),
                false,
            ));
            out.push(spec(
                format!("slot[{k}].rib_mass_kg"),
                self.rib_mass_min_kg,
                self.rib_mass_max_kg,
                false,
            ));
        }
        out
    }

    /// Bounds of gene `i` (as in [`genes`](Self::genes), without building its name).
    fn gene_bounds(&self, i: usize) -> (f64, f64) {
        match i {
            0 => (self.span_min_m, self.span_max_m),
            1 => (1.0, self.b_max as f64),
            _ => match (i - HEADER_GENES) % GENES_PER_SLOT {
                0 => (0.0, 1.0),
                1 => (self.chord_min_m, self.chord_max_m),
                2 => (
                    self.twist_min_nm_per_rad.log10(),
                    self.twist_max_nm_per_rad.log10(),
                ),
                3 => (
                    self.bend_min_nm_per_rad.log10(),
                    self.bend_max_nm_per_rad.log10(),
                ),
                _ => (self.rib_mass_min_kg, self.rib_mass_max_kg),
            },
        }
    }

    /// Express a genotype into the wing that is built and simulated: twist stiffness
    /// snapped to the wire catalogue. Errors name the offending gene.
    pub fn express(&self, genes: &[f64]) -> Result<Wing> {
        // express_unsnapped validated the wing; the standard catalogue is valid.
        fabrication::snap_validated(self.express_unsnapped(genes)?, WireCatalogue::standard())
    }

    /// Express a genotype without snapping twist stiffness to the wire catalogue (the
    /// continuous phenotype; not buildable as it stands).
    pub fn express_unsnapped(&self, genes: &[f64]) -> Result<Wing> {
        self.validate()?;
        if genes.len() != self.gene_count() {
            return Err(Error::invalid(
                "genes",
                format!(
                    "{} genes; this morphospace has {}",
                    genes.len(),
                    self.gene_count()
                ),
            ));
        }
        for (i, g) in genes.iter().enumerate() {
            let (lo, hi) = self.gene_bounds(i);
            if !(g.is_finite() && *g >= lo && *g <= hi) {
                // Names are built only for the message (expressing runs per design).
                let name = &self.genes()[i].name;
                return Err(Error::invalid(
                    format!("genes[{i}] ({name})"),
                    format!("{g} is outside [{lo}, {hi}]"),
                ));
            }
        }
        let span_m = genes[0];
        let b = genes[1].round() as usize; // in 1..=b_max: checked above
        let slot = |k: usize, j: usize| genes[HEADER_GENES + GENES_PER_SLOT * k + j];

        let mut order: Vec<usize> = (0..b).collect();
        order.sort_by(|&i, &j| slot(i, 0).total_cmp(&slot(j, 0)).then(i.cmp(&j)));
        let positions: Vec<f64> = order.iter().map(|&k| slot(k, 0)).collect();
        let shares = blade_shares(&positions, self.min_blade_share);

        let materials = Materials::default();
        let mut blades: Vec<Blade> = order
            .iter()
            .zip(&shares)
            .map(|(&k, share)| {
                let span = share * span_m;
                let chord = slot(k, 1);
                Blade {
                    span_m: span,
                    chord_m: chord,
                    mass_kg: materials.blade_shell_mass_kg(span, chord) + slot(k, 4),
                    pitch_axis_chords: 0.0,
                    twist: Some(Spring {
                        stiffness_nm_per_rad: 10f64.powf(slot(k, 2)),
                        damping_nms_per_rad: 0.0,
                    }),
                    bend: Some(Spring {
                        stiffness_nm_per_rad: 10f64.powf(slot(k, 3)),
                        damping_nms_per_rad: 0.0,
                    }),
                }
            })
            .collect();
        apply_damping_ratio(&mut blades, self.damping_ratio);
        let wing = Wing {
            label: String::new(),
            root_offset_m: self.root_offset_m,
            blades,
        };
        wing.validate()?;
        Ok(wing)
    }
}

/// Blade span shares (summing to 1) from sorted positions in `[0, 1]`: midpoint
/// boundaries, blended with the equal share by `lambda`.
fn blade_shares(sorted_positions: &[f64], lambda: f64) -> Vec<f64> {
    let b = sorted_positions.len();
    let mut bounds = Vec::with_capacity(b + 1);
    bounds.push(0.0);
    for w in sorted_positions.windows(2) {
        bounds.push(0.5 * (w[0] + w[1]));
    }
    bounds.push(1.0);
    bounds
        .windows(2)
        .map(|w| (1.0 - lambda) * (w[1] - w[0]) + lambda / b as f64)
        .collect()
}

/// Set every elastic joint's damping to c = 2ζ√(k·I), with I the inertia of the blades
/// outboard of the joint about its axis (see the module doc).
pub fn apply_damping_ratio(blades: &mut [Blade], damping_ratio: f64) {
    let n = blades.len();
    for i in 0..n {
        let outboard = &blades[i..];
        let twist_inertia: f64 = outboard
            .iter()
            .map(|b| b.mass_kg * b.chord_m * b.chord_m / 3.0)
            .sum();
        let mut d = 0.0;
        let mut bend_inertia = 0.0;
        for b in outboard {
            let centre = d + 0.5 * b.span_m;
            bend_inertia += b.mass_kg * (b.span_m * b.span_m / 12.0 + centre * centre);
            d += b.span_m;
        }
        let blade = &mut blades[i];
        for (dof, inertia) in [
            (&mut blade.twist, twist_inertia),
            (&mut blade.bend, bend_inertia),
        ] {
            if let Some(s) = dof {
                s.damping_nms_per_rad =
                    2.0 * damping_ratio * (s.stiffness_nm_per_rad * inertia).sqrt();
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shares_sum_to_one_and_respect_the_floor() {
        for pos in [
            vec![0.5],
            vec![0.3, 0.3, 0.3],
            vec![0.0, 1.0],
            vec![0.1, 0.2, 0.9, 0.95],
        ] {
            let s = blade_shares(&pos, 0.5);
            assert!((s.iter().sum::<f64>() - 1.0).abs() < 1e-12);
            let floor = 0.5 / pos.len() as f64;
            assert!(s.iter().all(|x| *x >= floor - 1e-12), "{s:?}");
        }
        // Without blending, evenly spread positions give the midpoint split.
        let s = blade_shares(&[0.25, 0.75], 0.0);
        assert_eq!(s, vec![0.5, 0.5]);
    }

    #[test]
    fn gene_bounds_are_the_gene_specs_bounds() {
        let m = Morphospace::default();
        let specs = m.genes();
        assert_eq!(specs.len(), m.gene_count());
        for (i, s) in specs.iter().enumerate() {
            assert_eq!(m.gene_bounds(i), (s.lo, s.hi), "gene {i} ({})", s.name);
        }
    }

    #[test]
    fn default_morphospace_is_valid() {
        Morphospace::default()
            .validate()
            .expect("defaults are valid");
        assert_eq!(Morphospace::default().gene_count(), 32);
    }
}
