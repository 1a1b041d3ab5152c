//! Calibration recovers the hidden parameters of a rig whose reality is the simulator
//! under a profile the test chooses, plus measurement noise: every parameter within 3
//! of its stated sds, the sds small enough to mean something, and the leave-one-out
//! predictions of L_R better than the unprofiled simulator's.
//!
//! The emulated rig's own physics is structurally different from the simulator (no
//! profile reproduces it exactly), so this is the test with a known answer; the user
//! path, `flapfarm calibrate` on the emulated rig's transfers, is exercised end to end in
//! `tests/tests/calibrate.rs`.

use analysis::calibrate::{self, CalibrationOptions, Observation};
use wing::Wing;
use wing::morphospace::Morphospace;
use wing::sim::{EngineKind, ProfileChoice, SimOptions, SimProfile};

/// A cheap but converged-enough setting for a test (2 ms steps, 3 + 2 cycles).
fn options() -> SimOptions {
    SimOptions {
        dt_s: 2e-3,
        warmup_cycles: 3,
        cycles: 2,
        ..SimOptions::default()
    }
}

/// Deterministic standard normal deviates (SplitMix64 + Box–Muller).
struct Normal(u64);

impl Normal {
    fn uniform(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
    fn next(&mut self) -> f64 {
        let u1 = 1.0 - self.uniform();
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

/// The shipped wings and a spread of genotypes of the default morphospace.
fn designs() -> Vec<Wing> {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../examples/wings");
    let mut wings: Vec<Wing> = ["min", "cd-b", "ev-a", "ev-c", "ev-i", "ev-l", "ev-m"]
        .iter()
        .map(|n| {
            let text = std::fs::read_to_string(format!("{dir}/{n}.json")).expect("wing file");
            Wing::from_json(&text).expect("wing")
        })
        .collect();
    let space = Morphospace::default();
    let genes = space.genes();
    let mut u = Normal(11);
    while wings.len() < 12 {
        let g: Vec<f64> = genes
            .iter()
            .map(|s| {
                let v = s.lo + u.uniform() * (s.hi - s.lo);
                if s.integer {
                    v.round().clamp(s.lo, s.hi)
                } else {
                    v
                }
            })
            .collect();
        if let Ok(w) = space.express(&g) {
            wings.push(w);
        }
    }
    wings
}

/// What a rig with reality = simulator under `hidden` measures, with 2 % + 0.3 mN lift
/// noise and 3 mrad of position-sensor error on the amplitude.
fn measure(wings: &[Wing], hidden: SimProfile, seed: u64) -> Vec<Observation> {
    let mut noise = Normal(seed);
    let amplitude = calibrate::commanded_amplitude_rad(&options().stroke).expect("sinusoid");
    wings
        .iter()
        .enumerate()
        .map(|(i, w)| {
            let real = SimOptions {
                profile: Some(ProfileChoice::Resolved(hidden)),
                ..options()
            };
            let l = wing::sim::simulate(EngineKind::Chain, w, &real)
                .expect("simulates")
                .mean_lift_n;
            let lift = l * (1.0 + 0.02 * noise.next()) + 3e-4 * noise.next();
            Observation {
                transfer_id: i as i64 + 1,
                label: w.label.clone(),
                wing: w.clone(),
                options: options(),
                lift_mean_n: lift,
                stroke_amplitude_rad: Some(hidden.stroke_gain * amplitude + 3e-3 * noise.next()),
            }
        })
        .collect()
}

#[test]
fn calibration_recovers_hidden_parameters_within_its_uncertainty() {
    let hidden = SimProfile::from_values(0, [0.9, 0.75, 1.8]);
    let obs = measure(&designs(), hidden, 5);
    let cal = calibrate::calibrate(&obs, &CalibrationOptions::default()).expect("calibrates");
    for ((name, est), truth) in wing::sim::profile::PARAMETER_NAMES
        .iter()
        .zip(&cal.estimates)
        .zip(hidden.values())
    {
        eprintln!(
            "{name}: {:.4} ± {:.4} (hidden {truth}), 95 % {:.4} – {:.4}",
            est.value, est.sd, est.interval_95[0], est.interval_95[1]
        );
        assert!(
            (est.value - truth).abs() <= 3.0 * est.sd,
            "{name}: {} ± {} does not cover {truth}",
            est.value,
            est.sd
        );
        assert!(
            est.sd < 0.2 * truth,
            "{name}: sd {} is too wide to say anything",
            est.sd
        );
    }
    let loo = cal.rmse_loo_n.expect("leave-one-out table");
    eprintln!(
        "RMSE unprofiled {:.2} mN, leave one out {:.2} mN",
        cal.rmse_unprofiled_n * 1e3,
        loo * 1e3
    );
    assert_eq!(cal.loo.len(), obs.len());
    assert!(
        loo < 0.5 * cal.rmse_unprofiled_n,
        "calibration should halve the error at least"
    );
}

#[test]
fn too_few_or_bad_transfers_are_refused() {
    let obs = measure(&designs()[..2], SimProfile::identity(), 1);
    let e = calibrate::calibrate(&obs, &CalibrationOptions::default())
        .expect_err("two designs")
        .to_string();
    assert!(e.contains("at least 3"), "{e}");
    let mut obs = measure(&designs()[..3], SimProfile::identity(), 1);
    obs[1].lift_mean_n = f64::NAN;
    let e = calibrate::calibrate(&obs, &CalibrationOptions::default())
        .expect_err("NaN")
        .to_string();
    assert!(e.contains("transfer 2"), "{e}");
}

#[test]
fn the_first_harmonic_amplitude_of_a_sampled_sinusoid() {
    let f = 5.0;
    let t: Vec<f64> = (0..2000).map(|i| i as f64 / 1000.0).collect();
    let a: Vec<f64> = t
        .iter()
        .map(|t| 0.6 * (std::f64::consts::TAU * f * t + 0.3).sin() + 0.01)
        .collect();
    let amp = calibrate::stroke_amplitude_rad(&t, &a, f).expect("amplitude");
    assert!((amp - 0.6).abs() < 1e-9, "{amp}");
    assert_eq!(calibrate::stroke_amplitude_rad(&t[..4], &a[..4], f), None);
}
