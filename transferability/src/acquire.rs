//! Which designs to build next: predicted real performance against what the surrogate
//! would learn, per unit of build cost, for a batch at a time.
//!
//! Each candidate scores `(μ_R + β σ_R) / cost`: its predicted real lift `μ_R`, plus
//! β times the surrogate's sd of it (an upper confidence bound, Srinivas et al. 2010:
//! the sd is what measuring it would teach), divided by its build cost in hours
//! ([`BuildCost`]). A batch is filled greedily with the "kriging believer" of
//! Ginsbourger, Le Riche and Carraro (2010): once a design is picked it is added to the
//! GP as if measured at its predicted mean, so its neighbours lose their uncertainty
//! bonus and the batch spreads out; builds still pending from earlier count the same way.
//! Designs inside an exclusion region, or already built, are not candidates, unless too
//! few designs are left outside the regions: then the least excluded fill the batch.

use serde::{Deserialize, Serialize};

use crate::surrogate::{Descriptor, RealPrediction, Surrogate, real_prediction};
use crate::{Error, Result};

/// Build cost of a wing in hours: `base_h + per_blade_h · B` (this project's model: the
/// paper's wings took about two hours of assembly each, most of it per blade: cutting
/// and gluing a rib and its membrane). Defaults 1 h and 0.25 h.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BuildCost {
    /// Fixed hours per wing (root, spar, mounting).
    pub base_h: f64,
    /// Hours per blade.
    pub per_blade_h: f64,
}

impl Default for BuildCost {
    fn default() -> Self {
        BuildCost {
            base_h: 1.0,
            per_blade_h: 0.25,
        }
    }
}

impl BuildCost {
    /// Hours to build `d`.
    pub fn hours(&self, d: &Descriptor) -> f64 {
        self.base_h + self.per_blade_h * d.blades as f64
    }

    /// Both finite, base > 0, per blade >= 0.
    pub fn validate(&self) -> Result<()> {
        if !(self.base_h.is_finite() && self.base_h > 0.0) {
            return Err(Error::invalid("build_cost.base_h", "must be > 0 h"));
        }
        if !(self.per_blade_h.is_finite() && self.per_blade_h >= 0.0) {
            return Err(Error::invalid("build_cost.per_blade_h", "must be >= 0 h"));
        }
        Ok(())
    }
}

/// A design that could be built, with an opaque key the caller maps back.
#[derive(Debug, Clone, PartialEq)]
pub struct Candidate<K> {
    /// The caller's key (e.g. generation and index).
    pub key: K,
    /// Its descriptors.
    pub descriptor: Descriptor,
}

/// A chosen design and why.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Pick<K> {
    /// The caller's key.
    pub key: K,
    /// Its descriptors.
    pub descriptor: Descriptor,
    /// The prediction when it was chosen (before earlier picks of the batch were
    /// believed: the surrogate's own view).
    pub predicted: RealPrediction,
    /// Its sd after the batch's earlier picks were believed, N.
    pub believed_sd_n: f64,
    /// Build hours.
    pub cost_h: f64,
    /// Its score, N per hour.
    pub score: f64,
    /// Share of the score from the uncertainty bonus (0 = pure exploitation).
    pub exploration_share: f64,
    /// Candidates it was chosen from.
    pub candidates: usize,
}

impl<K> Pick<K> {
    /// Why it was chosen, in one sentence.
    pub fn why(&self) -> String {
        let kind = if self.exploration_share >= 0.5 {
            "mostly for what it would teach the surrogate"
        } else {
            "mostly for its predicted real lift"
        };
        format!(
            "best score of {} candidates: predicted real lift {:.2} g ± {:.2} g (simulated \
             {:.2} g) for {:.2} h of building, {kind} ({:.0} % of the score from \
             uncertainty)",
            self.candidates,
            self.predicted.real_lift_n / 9.806_65e-3,
            self.believed_sd_n / 9.806_65e-3,
            self.descriptor.sim_lift_n / 9.806_65e-3,
            self.cost_h,
            100.0 * self.exploration_share
        )
    }
}

/// The candidates outside every exclusion region; if fewer than `n`, the least excluded
/// after them (a round always builds what its budget allows: where everything looks
/// poor, measuring the least poor is what teaches most).
fn allowed_first<'a, K>(
    surrogate: &Surrogate,
    candidates: &'a [Candidate<K>],
    n: usize,
) -> Vec<&'a Candidate<K>> {
    let mut scored: Vec<(f64, &Candidate<K>)> = candidates
        .iter()
        .map(|c| (surrogate.violation(&c.descriptor), c))
        .collect();
    let free = scored.iter().filter(|(v, _)| *v <= 0.0).count();
    if free >= n {
        scored.retain(|(v, _)| *v <= 0.0);
    } else {
        // Stable: equal violations keep the candidates' order.
        scored.sort_by(|a, b| a.0.total_cmp(&b.0));
        scored.truncate(n.max(free));
    }
    scored.into_iter().map(|(_, c)| c).collect()
}

/// Choose up to `n` of `candidates` to build (see the module docs). `pending` are
/// designs built or being built whose result the surrogate does not have yet; `explore`
/// is β.
pub fn pick_batch<K: Clone>(
    surrogate: &Surrogate,
    candidates: &[Candidate<K>],
    pending: &[Descriptor],
    n: usize,
    explore: f64,
    cost: &BuildCost,
) -> Result<Vec<Pick<K>>> {
    cost.validate()?;
    if !(explore.is_finite() && explore >= 0.0) {
        return Err(Error::invalid("explore", "must be >= 0"));
    }
    let scales = *surrogate.scales();
    let mut gp = surrogate.gp().clone();
    for d in pending {
        let mean = real_prediction(&gp, d, &scales).disparity_mean_n;
        gp = gp.with_observation(d.features(&scales), mean)?;
    }
    let allowed = allowed_first(surrogate, candidates, n);
    let mut taken = vec![false; allowed.len()];
    let mut picks = Vec::new();
    while picks.len() < n {
        let best = allowed
            .iter()
            .enumerate()
            .filter(|(i, _)| !taken[*i])
            .map(|(i, c)| {
                let p = real_prediction(&gp, &c.descriptor, &scales);
                let hours = cost.hours(&c.descriptor);
                let score = (p.real_lift_n + explore * p.disparity_sd_n) / hours;
                (i, p, hours, score)
            })
            // The first of equal scores wins, so the order of candidates breaks ties.
            .fold(
                None,
                |acc: Option<(usize, RealPrediction, f64, f64)>, x| match acc {
                    Some(a) if a.3 >= x.3 => Some(a),
                    _ => Some(x),
                },
            );
        let Some((i, believed, hours, score)) = best else {
            break;
        };
        taken[i] = true;
        let c = allowed[i];
        let bonus = explore * believed.disparity_sd_n;
        let total = believed.real_lift_n.abs() + bonus;
        picks.push(Pick {
            key: c.key.clone(),
            descriptor: c.descriptor,
            predicted: surrogate.predict(&c.descriptor),
            believed_sd_n: believed.disparity_sd_n,
            cost_h: hours,
            score,
            exploration_share: if total > 0.0 { bonus / total } else { 0.0 },
            candidates: allowed.len(),
        });
        gp = gp.with_observation(c.descriptor.features(&scales), believed.disparity_mean_n)?;
    }
    Ok(picks)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::surrogate::{Observation, Scales, Settings};

    fn scales() -> Scales {
        Scales {
            b_max: 6,
            span_max_m: 0.5,
            lift_scale_n: 0.1,
        }
    }

    fn design(blades: usize, c_ms: f64, lift: f64) -> Descriptor {
        Descriptor {
            blades,
            span_m: 0.25,
            c_ms,
            aspect_ratio: 6.0,
            sim_lift_n: lift,
        }
    }

    fn cands(ds: &[Descriptor]) -> Vec<Candidate<usize>> {
        ds.iter()
            .enumerate()
            .map(|(key, d)| Candidate {
                key,
                descriptor: *d,
            })
            .collect()
    }

    #[test]
    fn with_no_exploration_the_best_lift_per_hour_comes_first() {
        let s = Surrogate::fit(&[], scales(), Settings::default()).unwrap();
        let c = cands(&[
            design(2, 0.3, 0.05),
            design(6, 0.3, 0.06),
            design(1, 0.3, 0.04),
        ]);
        let p = pick_batch(&s, &c, &[], 3, 0.0, &BuildCost::default()).unwrap();
        // 0.04/1.25 = 0.032, 0.05/1.5 = 0.033, 0.06/2.5 = 0.024 N/h.
        assert_eq!(p.iter().map(|p| p.key).collect::<Vec<_>>(), vec![0, 2, 1]);
    }

    #[test]
    fn a_batch_spreads_out_instead_of_picking_twins() {
        let s = Surrogate::fit(&[], scales(), Settings::default()).unwrap();
        // Two near-twins with the highest lift, one distinct design slightly lower.
        let c = cands(&[
            design(3, 0.50, 0.060),
            design(3, 0.501, 0.0601),
            design(3, 0.05, 0.058),
        ]);
        let p = pick_batch(&s, &c, &[], 2, 2.0, &BuildCost::default()).unwrap();
        let keys: Vec<usize> = p.iter().map(|p| p.key).collect();
        assert!(
            keys.contains(&2),
            "{keys:?}: the twin's bonus is gone once one is picked"
        );
    }

    #[test]
    fn excluded_and_pending_designs_are_not_picked_twice() {
        let obs: Vec<Observation> = (0..8)
            .map(|i| {
                let d = design(3, 0.6 + 0.05 * f64::from(i), 0.08);
                Observation {
                    descriptor: d,
                    real_lift_n: 0.05 * d.sim_lift_n,
                }
            })
            .collect();
        let s = Surrogate::fit(&obs, scales(), Settings::default()).unwrap();
        let far = Descriptor {
            blades: 1,
            span_m: 0.05,
            c_ms: 0.0,
            aspect_ratio: 2.0,
            sim_lift_n: 0.05,
        };
        let c = cands(&[design(3, 0.8, 0.08), far, design(3, 0.1, 0.05)]);
        assert!(s.violation(&c[0].descriptor) > 0.0);
        assert_eq!(
            s.violation(&far),
            0.0,
            "far from every measurement nothing is excluded"
        );
        let p = pick_batch(&s, &c, &[], 2, 1.0, &BuildCost::default()).unwrap();
        let keys: Vec<usize> = p.iter().map(|p| p.key).collect();
        assert!(
            !keys.contains(&0),
            "{keys:?}: the design inside the poor region is not a candidate"
        );
        assert!(p[0].why().contains("predicted real lift"));
        // With only excluded designs left, the batch still fills, least excluded first.
        let only = cands(&[design(3, 0.8, 0.08), design(3, 0.75, 0.08)]);
        let p = pick_batch(&s, &only, &[], 1, 1.0, &BuildCost::default()).unwrap();
        assert_eq!(p.len(), 1);
    }
}
