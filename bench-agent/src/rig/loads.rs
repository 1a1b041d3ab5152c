//! What a design will put on the rig, predicted from its simulation before anything is
//! built: the peak of each force/torque channel of the sensor and the peak drive torque
//! the actuator must supply. The agent refuses, at submit, a design whose predicted
//! peaks exceed the sensor's calibrated ranges or the force limit, since its run would
//! end in a saturated sensor or an aborted run after the operator has built it.
//!
//! # The mounting geometry
//!
//! The sensor sits under the stroke axis with its z axis up, so Fz is lift. The lift
//! acts at the wing's second-moment radius r₂ ([`wing::Wing::second_moment_radius_m`])
//! along the span, so its moment about the sensor is r₂·L about the horizontal axis
//! across the span; the drive torque τ about z is reacted as Tz, and the aerodynamic and
//! inertial tangential force that balances it is τ/r₂ along the stroke tangent. At
//! stroke angle φ, with the span along (cos φ, sin φ):
//!
//! `Fx = −(τ/r₂) sin φ, Fy = (τ/r₂) cos φ, Fz = L, Tx = r₂ L sin φ, Ty = −r₂ L cos φ, Tz = τ`.
//!
//! [`sensor_load`] is that mapping, used both here and by the emulated rig's sensor, so
//! a prediction and an emulated reading agree on the geometry.
//!
//! # Actuator
//!
//! The prediction's drive torque is the wing's (aerodynamic and inertial) from the
//! simulator; the rig's own hub and plunger add to it, so it is a lower bound on what
//! the actuator supplies. A design beyond the actuator's capacity is *not* refused by
//! default: a real solenoid then loses amplitude, and that loss is part of the reality
//! gap the rig exists to measure (set `limits.refuse_actuator_overload` to refuse it).

use serde::Serialize;
use wing::Wing;
use wing::sim::{EngineKind, SimOptions, simulate};
use wing::stroke::Stroke;

use crate::error::{Error, Result};

/// Channel names in sensor order.
pub const CHANNELS: [&str; 6] = ["Fx", "Fy", "Fz", "Tx", "Ty", "Tz"];
/// Channel units in sensor order.
pub const UNITS: [&str; 6] = ["N", "N", "N", "N·m", "N·m", "N·m"];

/// The six sensor channels (Fx, Fy, Fz in N; Tx, Ty, Tz in N·m) for lift `lift_n`, drive
/// torque `torque_nm` and stroke angle `phi_rad` of a wing with second-moment radius
/// `r2_m` (see the module docs).
pub fn sensor_load(lift_n: f64, torque_nm: f64, phi_rad: f64, r2_m: f64) -> [f64; 6] {
    let f_tan = torque_nm / r2_m;
    let (sp, cp) = phi_rad.sin_cos();
    [
        -f_tan * sp,
        f_tan * cp,
        lift_n,
        r2_m * sp * lift_n,
        -r2_m * cp * lift_n,
        torque_nm,
    ]
}

/// A design's predicted peaks on the rig.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PeakLoads {
    /// Peak |value| per channel over the measured cycles (N, N·m), in [`CHANNELS`] order.
    pub channels: [f64; 6],
    /// Peak |drive torque| of the wing, N·m.
    pub drive_torque_nm: f64,
    /// The lever arm r₂, m.
    pub r2_m: f64,
}

/// Simulate `wing` on `stroke` (the default engine, its default warm-up, `cycles`
/// measured cycles) and take the peak of each channel.
pub fn predict(wing: &Wing, stroke: Stroke, cycles: u32) -> Result<PeakLoads> {
    let opts = SimOptions {
        stroke,
        cycles: cycles.max(1),
        record_series: true,
        ..SimOptions::default()
    };
    let r = simulate(EngineKind::default(), wing, &opts).map_err(|e| Error::State {
        reason: format!("simulating the wing for its predicted loads failed: {e}"),
    })?;
    let series = r
        .series
        .ok_or_else(|| Error::internal("the simulator returned no series although asked"))?;
    let r2_m = wing.second_moment_radius_m();
    let mut channels = [0.0_f64; 6];
    for ((&l, &tq), &phi) in series
        .lift_n
        .iter()
        .zip(&series.torque_nm)
        .zip(&series.stroke_rad)
    {
        for (peak, v) in channels.iter_mut().zip(sensor_load(l, tq, phi, r2_m)) {
            *peak = peak.max(v.abs());
        }
    }
    Ok(PeakLoads {
        channels,
        drive_torque_nm: r.peak_torque_nm,
        r2_m,
    })
}

/// What a rig can take: its sensor's calibrated ranges, the force limit of a run and,
/// when the rig knows it, its actuator's torque capacity.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoadLimits {
    /// Calibrated range per channel (N, N·m).
    pub sensor_range: [f64; 6],
    /// Largest |Fx|, |Fy| or |Fz| accepted during a run, N.
    pub max_force_n: f64,
    /// The actuator's peak torque at the stroke shaft, N·m, if known.
    pub actuator_torque_nm: Option<f64>,
    /// Refuse a design whose drive torque exceeds `actuator_torque_nm`.
    pub refuse_actuator_overload: bool,
}

/// Refuse `design` if its predicted peaks exceed `limits`; otherwise the warnings to
/// record with the job (an actuator overload that is allowed).
pub fn check(design: &str, peaks: &PeakLoads, limits: &LoadLimits) -> Result<Vec<String>> {
    for c in 0..6 {
        let (value, range) = (peaks.channels[c], limits.sensor_range[c]);
        if value >= range {
            return Err(Error::Limit {
                limit: "sensor_range",
                reason: format!(
                    "design {design:?}: predicted peak {} {} exceeds the sensor's {} range {} {}",
                    CHANNELS[c],
                    fmt_load(value, UNITS[c]),
                    CHANNELS[c],
                    fmt_load(range, UNITS[c]),
                    lever_note(c, peaks)
                )
                .trim_end()
                .to_string(),
            });
        }
        if c < 3 && value > limits.max_force_n {
            return Err(Error::Limit {
                limit: "max_force_n",
                reason: format!(
                    "design {design:?}: predicted peak {} {} exceeds the rig's force limit {} N",
                    CHANNELS[c],
                    fmt_load(value, UNITS[c]),
                    limits.max_force_n
                ),
            });
        }
    }
    let Some(capacity) = limits.actuator_torque_nm else {
        return Ok(Vec::new());
    };
    if peaks.drive_torque_nm <= capacity {
        return Ok(Vec::new());
    }
    let text = format!(
        "design {design:?}: predicted peak drive torque {} exceeds the actuator's {} at \
         the stroke shaft, so the rig will not reach the commanded amplitude",
        fmt_load(peaks.drive_torque_nm, "N·m"),
        fmt_load(capacity, "N·m")
    );
    if limits.refuse_actuator_overload {
        return Err(Error::Limit {
            limit: "actuator_torque",
            reason: text,
        });
    }
    Ok(vec![text])
}

fn fmt_load(v: f64, unit: &str) -> String {
    format!("{v:.3} {unit}")
}

/// For the moment channels, where the value comes from.
fn lever_note(channel: usize, p: &PeakLoads) -> String {
    match channel {
        3 | 4 => format!(
            "(the lift at r₂ = {:.0} mm; peak lift {:.3} N)",
            p.r2_m * 1e3,
            p.channels[2]
        ),
        _ => String::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sensor_load_is_the_mounting_geometry() {
        // Span along x (φ = 0): the lift's moment is about −y, the tangential force along +y.
        let l = sensor_load(2.0, 0.1, 0.0, 0.05);
        assert_eq!(l, [-0.0, 2.0, 2.0, 0.0, -0.1, 0.1]);
        // Span along y (φ = 90°): the moment is about +x.
        let l = sensor_load(2.0, 0.1, std::f64::consts::FRAC_PI_2, 0.05);
        assert!((l[0] + 2.0).abs() < 1e-12 && l[1].abs() < 1e-12);
        assert!((l[3] - 0.1).abs() < 1e-12 && l[4].abs() < 1e-12);
    }

    fn limits() -> LoadLimits {
        LoadLimits {
            sensor_range: [12.0, 12.0, 17.0, 0.12, 0.12, 0.12],
            max_force_n: 10.0,
            actuator_torque_nm: Some(0.1),
            refuse_actuator_overload: false,
        }
    }

    fn peaks(fz: f64, ty: f64, drive: f64) -> PeakLoads {
        PeakLoads {
            channels: [0.1, 0.1, fz, 0.01, ty, drive],
            drive_torque_nm: drive,
            r2_m: 0.2,
        }
    }

    #[test]
    fn an_over_range_moment_is_refused_naming_design_axis_value_and_range() {
        let e = check("EV-3", &peaks(0.8, 0.16, 0.05), &limits()).unwrap_err();
        let text = e.to_string();
        for want in [
            "\"EV-3\"",
            "Ty",
            "0.160 N·m",
            "range 0.120 N·m",
            "r₂ = 200 mm",
        ] {
            assert!(text.contains(want), "{want:?} missing in {text:?}");
        }
    }

    #[test]
    fn a_force_over_the_run_limit_is_refused_below_the_sensor_range() {
        let e = check("big", &peaks(11.0, 0.05, 0.05), &limits()).unwrap_err();
        assert!(e.to_string().contains("force limit 10 N"), "{e}");
    }

    #[test]
    fn an_actuator_overload_warns_by_default_and_is_refused_when_asked() {
        let w = check("heavy", &peaks(0.5, 0.05, 0.11), &limits()).unwrap();
        assert_eq!(w.len(), 1);
        assert!(
            w[0].contains("will not reach the commanded amplitude"),
            "{w:?}"
        );
        let strict = LoadLimits {
            refuse_actuator_overload: true,
            ..limits()
        };
        assert!(check("heavy", &peaks(0.5, 0.05, 0.11), &strict).is_err());
        // Tz within the sensor range and the torque within capacity: no word.
        assert!(
            check("fine", &peaks(0.5, 0.05, 0.09), &limits())
                .unwrap()
                .is_empty()
        );
    }

    #[test]
    fn predicted_peaks_follow_the_simulation() {
        let w = wing::Wing::from_json(include_str!("../../../examples/wings/cd-b.json")).unwrap();
        let p = predict(&w, Stroke::default(), 2).unwrap();
        // |Ty| peak ≤ r₂ · peak lift, and reaches it where the span crosses x (φ = 0)
        // within the stroke's sampling.
        assert!(p.channels[4] <= p.r2_m * p.channels[2] + 1e-12);
        assert!(p.channels[4] > 0.5 * p.r2_m * p.channels[2]);
        assert!((p.channels[5] - p.drive_torque_nm).abs() <= 1e-9 * p.drive_torque_nm.max(1e-9));
        assert!(p.r2_m > 0.0 && p.r2_m < w.span_m());
    }
}
