//! Signal processing against synthetic signals with known answers: a known lift waveform
//! plus noise, bias and drift recovered; the filter's gain and phase; segmentation counts;
//! degenerate input refused with clear errors.

use bench_agent::Error;
use bench_agent::rig::Recording;
use bench_agent::signal::filter::Butterworth;
use bench_agent::signal::{ReduceConfig, reduce, segment};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha12Rng;
use std::f64::consts::TAU;
use wing::stroke::Stroke;

fn gauss(rng: &mut ChaCha12Rng) -> f64 {
    let u1 = 1.0 - rng.random::<f64>();
    let u2 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (TAU * u2).cos()
}

const FS: f64 = 10_000.0;
const F: f64 = 5.0;
const AMP: f64 = 0.7;

struct Synth {
    mean_lift_n: f64,
    noise_sd_n: f64,
    bias: [f64; 6],
    drift_fz_n_per_s: f64,
    cycles: u32,
    settle: u32,
    with_post_tare: bool,
}

impl Default for Synth {
    fn default() -> Self {
        Synth {
            mean_lift_n: 0.02,
            noise_sd_n: 0.01,
            bias: [0.1, -0.2, 0.3, 1e-3, -2e-3, 5e-4],
            drift_fz_n_per_s: 1e-3,
            cycles: 5,
            settle: 3,
            with_post_tare: true,
        }
    }
}

/// Lift = mean + 2f and 4f harmonics (zero mean over a cycle) while the stroke runs; the
/// sensor adds a bias per channel, a linear drift on Fz and white noise.
fn synth(s: &Synth, seed: u64) -> Recording {
    let mut rng = ChaCha12Rng::seed_from_u64(seed);
    let tare = (0.5 * FS) as usize;
    let run = ((f64::from(s.settle + s.cycles) + 1.25) / F * FS) as usize;
    let post = if s.with_post_tare { tare } else { 0 };
    let n = tare + run + post;
    let mut rec = Recording {
        sample_rate_hz: FS,
        t_s: Vec::new(),
        stroke_rad: Vec::new(),
        ft: Vec::new(),
        tare_samples: tare,
        settle_samples: (f64::from(s.settle) / F * FS) as usize,
        post_tare_samples: post,
        cycles: s.cycles,
        emulated: false,
        drive_current_a: Some(Vec::new()),
        drive_voltage_v: Some(Vec::new()),
    };
    for i in 0..n {
        let t = i as f64 / FS;
        let running = i >= tare && i < tare + run;
        let u = t - tare as f64 / FS;
        let (phi, lift, v, cur) = if running {
            let w = TAU * F * u;
            let lift = s.mean_lift_n + 0.05 * (2.0 * w + 0.4).sin() + 0.01 * (4.0 * w).sin();
            // Drive: V = 2 + sin w, I = 0.5 sin w  ->  mean V·I = 0.25 W.
            (AMP * w.sin(), lift, 2.0 + w.sin(), 0.5 * w.sin())
        } else {
            (0.0, 0.0, 0.0, 0.0)
        };
        let mut ft = s.bias;
        for c in ft.iter_mut() {
            *c += s.noise_sd_n * gauss(&mut rng);
        }
        ft[2] += lift + s.drift_fz_n_per_s * t;
        rec.t_s.push(t);
        rec.stroke_rad.push(phi + 2e-4 * gauss(&mut rng));
        rec.ft.push(ft);
        rec.drive_voltage_v.as_mut().unwrap().push(v);
        rec.drive_current_a.as_mut().unwrap().push(cur);
    }
    rec
}

fn stroke() -> Stroke {
    Stroke::Sinusoid {
        frequency_hz: F,
        amplitude_rad: AMP,
        phase_rad: 0.0,
    }
}

#[test]
fn known_lift_with_noise_bias_and_drift_is_recovered() {
    let s = Synth::default();
    for seed in 0..3 {
        let rec = synth(&s, seed);
        let m = reduce(&rec, &stroke(), &ReduceConfig::default()).expect("reduce");
        assert_eq!(m.cycles, 5);
        assert_eq!(m.per_cycle_lift_n.len(), 5);
        assert!(
            (m.lift_mean_n - 0.02).abs() < 4e-4,
            "mean lift {} vs 0.02 N (seed {seed})",
            m.lift_mean_n
        );
        assert!(m.lift_sd_n < 5e-4, "cycle sd {}", m.lift_sd_n);
        // The bias is the no-load mean: 0.3 N on Fz plus the drift over the tare window.
        assert!((m.bias_ft[2] - (0.3 + 1e-3 * 0.25)).abs() < 2e-3, "{:?}", m.bias_ft);
        assert!((m.bias_ft[0] - 0.1).abs() < 2e-3);
        assert!((m.bias_drift_per_s[2] - 1e-3).abs() < 5e-4, "{:?}", m.bias_drift_per_s);
        let p = m.drive_power_mean_w.expect("drive measured");
        assert!((p - 0.25).abs() < 2e-3, "drive power {p}");
        assert!((m.stroke_amplitude_rad - AMP).abs() < 2e-3);
        assert!((m.frequency_hz - F).abs() < 1e-3);
        assert!(!m.emulated);
    }
}

#[test]
fn without_drift_correction_the_drift_leaks_into_the_mean() {
    let s = Synth {
        drift_fz_n_per_s: 5e-3,
        noise_sd_n: 1e-3,
        ..Synth::default()
    };
    let rec = synth(&s, 9);
    let on = reduce(&rec, &stroke(), &ReduceConfig::default()).unwrap();
    let off = reduce(
        &rec,
        &stroke(),
        &ReduceConfig {
            drift_correction: false,
            ..ReduceConfig::default()
        },
    )
    .unwrap();
    assert!((on.lift_mean_n - 0.02).abs() < 3e-4, "{}", on.lift_mean_n);
    // The measured cycles sit 1.1–2.1 s after the tare window's middle: 5 mN/s × ~1.6 s.
    let err_off = off.lift_mean_n - 0.02;
    assert!(err_off > 5e-3 && err_off < 1.1e-2, "uncorrected error {err_off}");
    // A recording without a post-run window cannot be drift-corrected.
    let rec = synth(
        &Synth {
            with_post_tare: false,
            ..s
        },
        9,
    );
    let m = reduce(&rec, &stroke(), &ReduceConfig::default()).unwrap();
    assert_eq!(m.bias_drift_per_s, [0.0; 6]);
}

#[test]
fn lift_sign_and_channel_map_the_sensor_frame() {
    let mut rec = synth(&Synth::default(), 4);
    // Mount the sensor upside down: Fz reads −lift.
    for s in rec.ft.iter_mut() {
        s[2] = -s[2];
    }
    let m = reduce(
        &rec,
        &stroke(),
        &ReduceConfig {
            lift_sign: -1.0,
            ..ReduceConfig::default()
        },
    )
    .unwrap();
    assert!((m.lift_mean_n - 0.02).abs() < 4e-4, "{}", m.lift_mean_n);
    let bad = ReduceConfig {
        lift_channel: 4,
        ..ReduceConfig::default()
    };
    let e = reduce(&rec, &stroke(), &bad).unwrap_err().to_string();
    assert!(e.contains("lift_channel"), "{e}");
}

fn amplitude_in_middle(y: &[f64]) -> f64 {
    let mid = &y[y.len() / 4..3 * y.len() / 4];
    mid.iter().fold(0.0f64, |a, v| a.max(v.abs()))
}

#[test]
fn filter_has_unit_dc_gain_half_amplitude_at_cutoff_and_no_lag() {
    let f = Butterworth::lowpass(4, 60.0, FS).unwrap();
    let dc = f.filtfilt(&vec![3.25; 5000]).unwrap();
    assert!(dc.iter().all(|v| (v - 3.25).abs() < 1e-9), "DC gain 1, no edge droop");

    let n = 20_000;
    let sine = |fr: f64, ph: f64| -> Vec<f64> {
        (0..n)
            .map(|i| (TAU * fr * i as f64 / FS + ph).sin())
            .collect()
    };
    let at_cut = f.filtfilt(&sine(60.0, 0.3)).unwrap();
    let a = amplitude_in_middle(&at_cut);
    assert!((a - 0.5).abs() < 0.01, "amplitude at cutoff {a}, want 0.5 (−6 dB)");
    let above = f.filtfilt(&sine(240.0, 0.0)).unwrap();
    assert!(amplitude_in_middle(&above) < 1e-4, "two octaves above: strongly attenuated");

    // Zero phase: a 10 Hz sine comes out in phase, with the analytic gain.
    let x = sine(10.0, 0.7);
    let y = f.filtfilt(&x).unwrap();
    let g = f.zero_phase_gain(10.0);
    let worst = x[2000..18_000]
        .iter()
        .zip(&y[2000..18_000])
        .map(|(x, y)| (g * x - y).abs())
        .fold(0.0f64, f64::max);
    assert!(worst < 1e-6, "output = gain × input sample by sample (worst {worst})");
    // A causal single pass of the same filter lags visibly.
    let causal = f.filter(&x);
    let worst_causal = x[2000..18_000]
        .iter()
        .zip(&causal[2000..18_000])
        .map(|(x, y)| (x - y).abs())
        .fold(0.0f64, f64::max);
    assert!(worst_causal > 0.05, "single pass has phase lag ({worst_causal})");
}

#[test]
fn segmentation_count_is_exact_for_a_jittered_noisy_sinusoid() {
    let mut rng = ChaCha12Rng::seed_from_u64(11);
    for trial in 0..5 {
        // 23 cycles whose periods jitter ±5 % around 0.2 s, plus position noise.
        let periods: Vec<f64> = (0..23).map(|_| 0.2 * (0.95 + 0.1 * rng.random::<f64>())).collect();
        let total: f64 = periods.iter().sum();
        let n = (total * FS) as usize;
        let mut t = Vec::with_capacity(n);
        let mut x = Vec::with_capacity(n);
        let (mut k, mut start) = (0usize, 0.0);
        for i in 0..n {
            let ti = i as f64 / FS;
            while k + 1 < periods.len() && ti >= start + periods[k] {
                start += periods[k];
                k += 1;
            }
            let phase = (ti - start) / periods[k];
            t.push(ti);
            // Start just after a rising crossing so every crossing after it is complete.
            x.push(0.6 * (TAU * phase + 0.01).sin() + 0.01 * gauss(&mut rng));
        }
        let c = segment::oscillating(&t, &x).unwrap();
        // Rising crossings at the start of cycles 1..22 → 21 complete cycles (the first
        // crossing at t≈0 is not armed: the signal has not been below −h yet).
        assert_eq!(c.len(), 21, "trial {trial}");
        let mut start = periods[0];
        for (cy, p) in c.iter().zip(&periods[1..]) {
            assert!((cy.start_s - start).abs() < 2e-3, "start {} vs {start}", cy.start_s);
            assert!((cy.period_s() - p).abs() < 3e-3);
            start += p;
        }
    }
}

#[test]
fn degenerate_recordings_are_refused_with_clear_errors() {
    let cfg = ReduceConfig::default();
    let good = synth(&Synth::default(), 1);
    let msg = |r: &Recording| match reduce(r, &stroke(), &cfg) {
        Err(Error::Signal(m)) => m,
        other => panic!("expected a signal error, got {other:?}"),
    };

    let mut short = good.clone();
    short.t_s.truncate(good.tare_samples + good.settle_samples + 10);
    short.stroke_rad.truncate(short.t_s.len());
    short.ft.truncate(short.t_s.len());
    short.drive_current_a = None;
    short.drive_voltage_v = None;
    short.post_tare_samples = 0;
    assert!(msg(&short).contains("too short"), "{}", msg(&short));

    let mut nan = good.clone();
    nan.ft[7000][2] = f64::NAN;
    let m = msg(&nan);
    assert!(m.contains("ft[7000].Fz") && m.contains("not finite"), "{m}");

    let mut flat = good.clone();
    flat.stroke_rad.iter_mut().for_each(|v| *v = 0.0);
    assert!(msg(&flat).contains("does not move"), "{}", msg(&flat));

    let mut no_tare = good.clone();
    no_tare.tare_samples = 0;
    assert!(msg(&no_tare).contains("no tare window"));

    let mut ragged = good.clone();
    ragged.stroke_rad.pop();
    assert!(msg(&ragged).contains("lengths differ"));

    let mut backwards = good.clone();
    backwards.t_s[100] = backwards.t_s[99];
    assert!(msg(&backwards).contains("does not increase"));

    // The stroke is the wrong one: 5 Hz recorded, 2 Hz claimed.
    let slow = Stroke::Sinusoid {
        frequency_hz: 2.0,
        amplitude_rad: AMP,
        phase_rad: 0.0,
    };
    let e = reduce(&good, &slow, &cfg).unwrap_err().to_string();
    assert!(e.contains("does not follow the stroke"), "{e}");

    let mut empty = good.clone();
    empty.t_s.clear();
    empty.stroke_rad.clear();
    empty.ft.clear();
    empty.drive_current_a = None;
    empty.drive_voltage_v = None;
    assert!(reduce(&empty, &stroke(), &cfg).is_err());
}
