//! The surrogate of transferability: what the rig will measure for a design, learnt from
//! the designs measured so far, and where the search should not go.
//!
//! # What is modelled
//! The target is the disparity `d = L_R − L_S` (N): what reality adds to (or, mostly,
//! takes from) the simulated mean lift. It is modelled rather than the paper's
//! `STR = d / L_max` so that the target does not change when a later round finds a
//! larger `L_max`; STR of any normaliser follows from it. A [`Gp`] over five design
//! descriptors, each scaled to about [0, 1] ([`Descriptor::features`]): the number of
//! blades B / B_max, the span S / S_max, the paper's complexity C_MS, the aspect ratio
//! S² / area over [`ASPECT_RATIO_SCALE`], and L_S over the lift scale. B, S and C_MS are
//! the paper's axes of the reality gap; aspect ratio and L_S stand for what C_MS does
//! not see (how slender the wing is, how hard it is driven).
//!
//! # Where the search should not go
//! The transferability approach (Koos, Mouret and Doncieux 2013) excludes the design
//! region around a poor transfer. A transfer is *poor* when `L_R / L_S` is below
//! [`Settings::poor_ratio`]. Its region ([`ExclusionRegion`]) is an ellipsoid in
//! descriptor space: along C_MS it reaches, on each side, as far as the surrogate's mean
//! still predicts a poor transfer for that design moved in C_MS alone (between
//! [`Settings::min_cms_halfwidth`] and [`Settings::max_cms_halfwidth`]); across the
//! other descriptors its radius is [`Settings::exclusion_radius`]. So the region's size
//! is tuned by C_MS from the learnt shape of the gap, as the paper proposes for
//! morphology: narrow where the gap changes quickly with complexity (nearby designs of
//! another complexity may transfer well), wide where it stays poor. A design's
//! [`Surrogate::violation`] is its depth inside every region (0 at the border, 1 at the
//! centre) plus, where the surrogate is confident (near measured designs: its sd below
//! [`LOCAL_SD_SHARE`] of the prior's), how far its optimistic real-to-sim ratio
//! `(L_S + μ_d + κ σ_d) / L_S` falls below `poor_ratio`: a probabilistic exclusion that
//! grows as the surrogate learns, and stays local as Koos et al.'s does.
//!
//! Everything is deterministic: a [`Snapshot`] (hyperparameters and data) rebuilds the
//! same surrogate bit for bit, which is how a resumed campaign replays its rounds.

use serde::{Deserialize, Serialize};

use crate::gp::{Gp, Hyper, Prediction};
use crate::{Error, Result};

/// Aspect ratios are divided by this (slender wings of the morphospace reach ~20).
pub const ASPECT_RATIO_SCALE: f64 = 20.0;
/// Index of C_MS in [`Descriptor::features`].
pub const C_MS_FEATURE: usize = 2;
/// Features per design.
pub const FEATURES: usize = 5;
/// The confident-exclusion term applies only where the surrogate's sd is below this
/// share of its prior sd: near measured designs. Far from them the mean falls back to
/// the campaign-wide bias, which says how much reality takes everywhere, not where not
/// to search.
pub const LOCAL_SD_SHARE: f64 = 0.5;
/// C_MS step of the search for a region's extent.
const CMS_STEP: f64 = 0.005;

/// What the surrogate knows of a design.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Descriptor {
    /// Number of blades B.
    pub blades: usize,
    /// Total span S, m.
    pub span_m: f64,
    /// The paper's morphological complexity C_MS (0 to 1).
    pub c_ms: f64,
    /// Aspect ratio S² / planform area.
    pub aspect_ratio: f64,
    /// Simulated mean lift L_S, N.
    pub sim_lift_n: f64,
}

/// How descriptors are scaled into features; fixed for a campaign at its first round.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scales {
    /// The morphospace's B_max.
    pub b_max: usize,
    /// The morphospace's S_max, m.
    pub span_max_m: f64,
    /// L_S is divided by this, N (the campaign's best simulated lift at the first round).
    pub lift_scale_n: f64,
}

impl Descriptor {
    /// The features, each scaled to about [0, 1] (see the module docs).
    pub fn features(&self, s: &Scales) -> Vec<f64> {
        vec![
            self.blades as f64 / s.b_max.max(1) as f64,
            self.span_m / s.span_max_m,
            self.c_ms,
            self.aspect_ratio / ASPECT_RATIO_SCALE,
            self.sim_lift_n / s.lift_scale_n,
        ]
    }
}

/// A measured design.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Observation {
    /// The design.
    pub descriptor: Descriptor,
    /// Its measured mean lift L_R, N.
    pub real_lift_n: f64,
}

/// The surrogate's settings (the `[transferability]` section's model keys).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Settings {
    /// A transfer with `L_R / L_S` below this is poor. Default 0.5.
    pub poor_ratio: f64,
    /// κ: sds of optimism in the confident-exclusion term. Default 1.
    pub confidence: f64,
    /// Radius of an exclusion region across the descriptors other than C_MS (feature
    /// units). Default 0.15.
    pub exclusion_radius: f64,
    /// Smallest C_MS half-width of a region. Default 0.02.
    pub min_cms_halfwidth: f64,
    /// Largest C_MS half-width of a region. Default 0.25.
    pub max_cms_halfwidth: f64,
    /// Prior sd of the disparity before any transfer, as a fraction of the lift scale.
    /// Default 0.5 (reality may lose half of what simulation promises).
    pub prior_sd_fraction: f64,
    /// Measurement sd floor of a rig mean lift, N. Default 0.0005 (0.05 g).
    pub noise_floor_n: f64,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            poor_ratio: 0.5,
            confidence: 1.0,
            exclusion_radius: 0.15,
            min_cms_halfwidth: 0.02,
            max_cms_halfwidth: 0.25,
            prior_sd_fraction: 0.5,
            noise_floor_n: 0.0005,
        }
    }
}

impl Settings {
    /// Check every field; the error names it.
    pub fn validate(&self) -> Result<()> {
        let positive = [
            ("poor_ratio", self.poor_ratio),
            ("exclusion_radius", self.exclusion_radius),
            ("min_cms_halfwidth", self.min_cms_halfwidth),
            ("max_cms_halfwidth", self.max_cms_halfwidth),
            ("prior_sd_fraction", self.prior_sd_fraction),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::invalid(name, format!("{v} must be > 0")));
            }
        }
        if !(self.confidence.is_finite() && self.confidence >= 0.0) {
            return Err(Error::invalid("confidence", "must be >= 0"));
        }
        if !(self.noise_floor_n.is_finite() && self.noise_floor_n >= 0.0) {
            return Err(Error::invalid("noise_floor_n", "must be >= 0 N"));
        }
        if self.min_cms_halfwidth > self.max_cms_halfwidth {
            return Err(Error::invalid(
                "min_cms_halfwidth",
                "must not exceed max_cms_halfwidth",
            ));
        }
        Ok(())
    }
}

/// The region excluded around one poor transfer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExclusionRegion {
    /// Index of the poor observation in the snapshot's data.
    pub observation: usize,
    /// The poor design's features.
    pub centre: Vec<f64>,
    /// How far the region reaches below the design's C_MS.
    pub c_ms_below: f64,
    /// How far above.
    pub c_ms_above: f64,
    /// Radius across the other features.
    pub radius: f64,
}

impl ExclusionRegion {
    /// Depth of `z` inside the region: 1 at the centre, 0 at and beyond the border.
    pub fn depth(&self, z: &[f64]) -> f64 {
        let dc = z[C_MS_FEATURE] - self.centre[C_MS_FEATURE];
        let along = dc
            / if dc < 0.0 {
                self.c_ms_below
            } else {
                self.c_ms_above
            };
        let across2: f64 = z
            .iter()
            .zip(&self.centre)
            .enumerate()
            .filter(|(i, _)| *i != C_MS_FEATURE)
            .map(|(_, (a, b))| ((a - b) / self.radius).powi(2))
            .sum();
        (1.0 - (along * along + across2).sqrt()).max(0.0)
    }
}

/// What the surrogate predicts for a design.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RealPrediction {
    /// Disparity `L_R − L_S`: mean, N.
    pub disparity_mean_n: f64,
    /// Its sd, N.
    pub disparity_sd_n: f64,
    /// Predicted real lift `L_S + μ_d`, N.
    pub real_lift_n: f64,
}

/// Everything needed to rebuild a [`Surrogate`] exactly: stored with each round.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Snapshot {
    /// Feature scaling.
    pub scales: Scales,
    /// The model settings.
    pub settings: Settings,
    /// The GP's hyperparameters.
    pub hyper: Hyper,
    /// The measured designs it was fitted on.
    pub observations: Vec<Observation>,
    /// The exclusion regions.
    pub regions: Vec<ExclusionRegion>,
}

/// A fitted surrogate (see the module docs).
#[derive(Debug, Clone)]
pub struct Surrogate {
    scales: Scales,
    settings: Settings,
    gp: Gp,
    observations: Vec<Observation>,
    regions: Vec<ExclusionRegion>,
}

impl Surrogate {
    /// Fit to `observations` (possibly none: the prior).
    pub fn fit(observations: &[Observation], scales: Scales, settings: Settings) -> Result<Self> {
        settings.validate()?;
        check_scales(&scales)?;
        let x: Vec<Vec<f64>> = observations
            .iter()
            .map(|o| o.descriptor.features(&scales))
            .collect();
        let y: Vec<f64> = observations.iter().map(disparity).collect();
        let prior_sd = settings.prior_sd_fraction * scales.lift_scale_n;
        let gp = Gp::fit(x, y, FEATURES, 0.0, prior_sd, settings.noise_floor_n)?;
        let mut s = Surrogate {
            scales,
            settings,
            gp,
            observations: observations.to_vec(),
            regions: Vec::new(),
        };
        s.regions = s.exclusion_regions();
        Ok(s)
    }

    /// Rebuild from a stored snapshot, bit for bit.
    pub fn from_snapshot(snap: &Snapshot) -> Result<Self> {
        snap.settings.validate()?;
        check_scales(&snap.scales)?;
        let x = snap
            .observations
            .iter()
            .map(|o| o.descriptor.features(&snap.scales))
            .collect();
        let y = snap.observations.iter().map(disparity).collect();
        Ok(Surrogate {
            scales: snap.scales,
            settings: snap.settings,
            gp: Gp::with_hyper(x, y, snap.hyper.clone())?,
            observations: snap.observations.clone(),
            regions: snap.regions.clone(),
        })
    }

    /// The snapshot to store.
    pub fn snapshot(&self) -> Snapshot {
        Snapshot {
            scales: self.scales,
            settings: self.settings,
            hyper: self.gp.hyper().clone(),
            observations: self.observations.clone(),
            regions: self.regions.clone(),
        }
    }

    /// The feature scaling.
    pub fn scales(&self) -> &Scales {
        &self.scales
    }

    /// The settings.
    pub fn settings(&self) -> &Settings {
        &self.settings
    }

    /// The exclusion regions.
    pub fn regions(&self) -> &[ExclusionRegion] {
        &self.regions
    }

    /// The underlying GP (for batch selection's pretend observations).
    pub fn gp(&self) -> &Gp {
        &self.gp
    }

    /// What the rig is predicted to measure for `d`.
    pub fn predict(&self, d: &Descriptor) -> RealPrediction {
        real_prediction(&self.gp, d, &self.scales)
    }

    /// Constraint violation of `d` (0 = allowed; see the module docs).
    pub fn violation(&self, d: &Descriptor) -> f64 {
        let z = d.features(&self.scales);
        let regions: f64 = self.regions.iter().map(|r| r.depth(&z)).sum();
        regions + self.confident_shortfall(d)
    }

    /// How far the optimistic real-to-sim ratio falls below `poor_ratio` (0 if it does
    /// not, or if the design has no positive simulated lift to lose).
    fn confident_shortfall(&self, d: &Descriptor) -> f64 {
        if self.observations.is_empty() || d.sim_lift_n <= 0.0 {
            return 0.0;
        }
        let p = self.predict(d);
        if p.disparity_sd_n >= LOCAL_SD_SHARE * self.gp.hyper().signal_sd {
            return 0.0;
        }
        let optimistic = p.real_lift_n + self.settings.confidence * p.disparity_sd_n;
        (self.settings.poor_ratio - optimistic / d.sim_lift_n).max(0.0)
    }

    /// Leave-one-design-out predictions of every observation's L_R, N: (mean, sd).
    pub fn leave_one_out(&self) -> Vec<(f64, f64)> {
        self.gp
            .leave_one_out()
            .iter()
            .zip(&self.observations)
            .map(|(p, o)| (o.descriptor.sim_lift_n + p.mean, p.sd))
            .collect()
    }

    /// A region around every poor observation, its C_MS extent from the GP mean.
    fn exclusion_regions(&self) -> Vec<ExclusionRegion> {
        self.observations
            .iter()
            .enumerate()
            .filter(|(_, o)| is_poor(o, self.settings.poor_ratio))
            .map(|(i, o)| ExclusionRegion {
                observation: i,
                centre: o.descriptor.features(&self.scales),
                c_ms_below: self.poor_extent(&o.descriptor, -1.0),
                c_ms_above: self.poor_extent(&o.descriptor, 1.0),
                radius: self.settings.exclusion_radius,
            })
            .collect()
    }

    /// How far C_MS can move from `d`'s (in direction `sign`) while the mean still
    /// predicts a poor transfer, clamped to the settings' half-widths.
    fn poor_extent(&self, d: &Descriptor, sign: f64) -> f64 {
        let (lo, hi) = (
            self.settings.min_cms_halfwidth,
            self.settings.max_cms_halfwidth,
        );
        let mut t = CMS_STEP;
        while t <= hi {
            let moved = Descriptor {
                c_ms: d.c_ms + sign * t,
                ..*d
            };
            let p = self.predict(&moved);
            if p.real_lift_n / d.sim_lift_n >= self.settings.poor_ratio {
                break;
            }
            t += CMS_STEP;
        }
        t.clamp(lo, hi)
    }
}

/// The real-lift prediction of `gp` (a disparity model) for `d`.
pub fn real_prediction(gp: &Gp, d: &Descriptor, scales: &Scales) -> RealPrediction {
    let Prediction { mean, sd } = gp.predict(&d.features(scales));
    RealPrediction {
        disparity_mean_n: mean,
        disparity_sd_n: sd,
        real_lift_n: d.sim_lift_n + mean,
    }
}

/// `L_R − L_S` of an observation, N.
pub fn disparity(o: &Observation) -> f64 {
    o.real_lift_n - o.descriptor.sim_lift_n
}

/// Whether a measured design transferred poorly (`L_R / L_S < poor_ratio`, with positive
/// simulated lift).
pub fn is_poor(o: &Observation, poor_ratio: f64) -> bool {
    o.descriptor.sim_lift_n > 0.0 && o.real_lift_n / o.descriptor.sim_lift_n < poor_ratio
}

fn check_scales(s: &Scales) -> Result<()> {
    if s.b_max == 0 {
        return Err(Error::invalid("scales.b_max", "must be >= 1"));
    }
    for (name, v) in [
        ("scales.span_max_m", s.span_max_m),
        ("scales.lift_scale_n", s.lift_scale_n),
    ] {
        if !(v.is_finite() && v > 0.0) {
            return Err(Error::invalid(name, format!("{v} must be > 0")));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scales() -> Scales {
        Scales {
            b_max: 6,
            span_max_m: 0.5,
            lift_scale_n: 0.1,
        }
    }

    fn design(c_ms: f64, lift: f64) -> Descriptor {
        Descriptor {
            blades: 3,
            span_m: 0.25,
            c_ms,
            aspect_ratio: 6.0,
            sim_lift_n: lift,
        }
    }

    /// Reality keeps 90 % of the lift below C_MS 0.5 and 10 % above: a step in the gap.
    fn stepped_gap() -> Vec<Observation> {
        (0..12)
            .map(|i| {
                let c = f64::from(i) / 11.0;
                let d = design(c, 0.08);
                let keep = if c < 0.5 { 0.9 } else { 0.1 };
                Observation {
                    descriptor: d,
                    real_lift_n: keep * d.sim_lift_n,
                }
            })
            .collect()
    }

    #[test]
    fn without_transfers_nothing_is_excluded_and_the_prior_is_wide() {
        let s = Surrogate::fit(&[], scales(), Settings::default()).unwrap();
        let p = s.predict(&design(0.4, 0.05));
        assert_eq!(p.disparity_mean_n, 0.0);
        assert!((p.disparity_sd_n - 0.05).abs() < 1e-12);
        assert_eq!(s.violation(&design(0.4, 0.05)), 0.0);
    }

    #[test]
    fn poor_transfers_exclude_their_side_of_the_gap_only() {
        let s = Surrogate::fit(&stepped_gap(), scales(), Settings::default()).unwrap();
        assert!(
            s.violation(&design(0.8, 0.08)) > 0.0,
            "the poor side is excluded"
        );
        assert_eq!(s.violation(&design(0.2, 0.08)), 0.0, "the good side is not");
        // The regions of poor designs near the step reach less far towards the good
        // side than away from it: their size is tuned along C_MS by the gap's shape.
        let near_step = s
            .regions()
            .iter()
            .find(|r| (r.centre[C_MS_FEATURE] - 6.0 / 11.0).abs() < 1e-9)
            .unwrap();
        assert!(near_step.c_ms_below < near_step.c_ms_above, "{near_step:?}");
    }

    #[test]
    fn predictions_learn_the_gap() {
        let s = Surrogate::fit(&stepped_gap(), scales(), Settings::default()).unwrap();
        let good = s.predict(&design(0.1, 0.08)).real_lift_n;
        let poor = s.predict(&design(0.9, 0.08)).real_lift_n;
        assert!((good - 0.072).abs() < 0.01, "{good}");
        assert!((poor - 0.008).abs() < 0.01, "{poor}");
    }

    #[test]
    fn a_snapshot_rebuilds_the_same_surrogate() {
        let s = Surrogate::fit(&stepped_gap(), scales(), Settings::default()).unwrap();
        let text = serde_json::to_string(&s.snapshot()).unwrap();
        let back: Snapshot = serde_json::from_str(&text).unwrap();
        let r = Surrogate::from_snapshot(&back).unwrap();
        for c in [0.0, 0.33, 0.61, 1.0] {
            let d = design(c, 0.07);
            assert_eq!(s.predict(&d), r.predict(&d));
            assert_eq!(s.violation(&d).to_bits(), r.violation(&d).to_bits());
        }
    }

    #[test]
    fn bad_settings_are_refused_by_name() {
        let bad = Settings {
            poor_ratio: -1.0,
            ..Settings::default()
        };
        let e = Surrogate::fit(&[], scales(), bad).unwrap_err();
        assert!(e.to_string().contains("poor_ratio"), "{e}");
    }
}
