//! `flapfarm sim`: simulate one wing (a JSON file) or many (a JSONL file, one wing per
//! line) and print one result per wing.
//!
//! A JSONL batch is evaluated on every core with `std::thread::scope` (workers pull line
//! numbers from an atomic counter; each evaluation is single-threaded and deterministic),
//! and printed in input order. A bad line gives an error object naming its line number
//! and a non-zero exit at the end; the other lines are still evaluated.
//!
//! Each wing's twist stiffness is snapped to the music-wire catalogue
//! ([`wing::fabrication::snap_wing`]) before simulating — the simulator simulates what can
//! be built — unless `--no-snap`; the output says which (`"snapped"`).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicUsize, Ordering};

use anyhow::{Context, bail};
use serde::Serialize;
use wing::Wing;
use wing::sim::{self, Diagnostics, EngineKind, ProfileChoice, SimOptions, SimProfile, SimResult};
use wing::stroke::Stroke;

use wing::metrics::grams_of_newtons;

/// Arguments of `flapfarm sim`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// A wing JSON file, or a JSONL file with one wing per line.
    pub input: PathBuf,
    /// Engine: `chain` (fast, default) or `rapier` (reference).
    #[arg(long, default_value = "chain")]
    pub engine: String,
    /// Stroke: `sinusoid:5hz:40deg` (also `phase=30deg`), `triangle:5hz:40deg:smooth=0.2`,
    /// `revolve:10rad/s`, or a JSON file (`{"kind":"sinusoid",...}`). Default: 5 Hz, ±40°.
    #[arg(long)]
    pub stroke: Option<String>,
    /// Measured cycles. Default 5.
    #[arg(long)]
    pub cycles: Option<u32>,
    /// Warm-up cycles, discarded. Default 5.
    #[arg(long)]
    pub warmup_cycles: Option<u32>,
    /// Time step in milliseconds. Default 1.
    #[arg(long)]
    pub dt_ms: Option<f64>,
    /// Print one JSON object per wing instead of a readable summary.
    #[arg(long)]
    pub json: bool,
    /// Write the time series of the measured cycles to this CSV file (single wing only).
    #[arg(long)]
    pub series: Option<PathBuf>,
    /// Simulate the stiffness as given instead of snapping it to the wire catalogue.
    #[arg(long)]
    pub no_snap: bool,
    /// Simulate under a stored simulator profile (`flapfarm calibrate`): its id, or a
    /// name for that name's latest version.
    #[arg(long)]
    pub profile: Option<String>,
    /// The store holding `--profile`: `sqlite://path`, a plain path, or `postgres://...`.
    #[arg(long, env = "FLAPFARM_DB", default_value = store::DEFAULT_URL)]
    pub db: String,
}

/// One result line.
#[derive(Debug, Serialize)]
struct Output<'a> {
    line: usize,
    label: &'a str,
    mean_lift_n: f64,
    lift_cycle_sd_n: f64,
    mean_power_w: f64,
    peak_torque_nm: f64,
    peak_twist_rad: f64,
    mean_lift_g: f64,
    cycle_lift_n: &'a [f64],
    engine: &'static str,
    sim_version: &'static str,
    config_hash: &'a str,
    #[serde(skip_serializing_if = "Option::is_none")]
    profile: Option<SimProfile>,
    snapped: bool,
    diagnostics: &'a Diagnostics,
}

/// One failed line.
#[derive(Debug, Serialize)]
struct Failure<'a> {
    line: usize,
    error: &'a str,
}

/// Parse a stroke spec (see [`Args::stroke`]) or read a stroke JSON file.
pub fn parse_stroke(spec: &str) -> anyhow::Result<Stroke> {
    let path = Path::new(spec);
    let stroke: Stroke = if spec.ends_with(".json") || path.is_file() {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read the stroke file {spec}"))?;
        serde_json::from_str(&text).with_context(|| format!("{spec} is not a stroke"))?
    } else {
        let mut parts = spec.split(':');
        let kind = parts.next().unwrap_or_default();
        let mut stroke = match kind {
            "sinusoid" | "sin" => Stroke::default(),
            "triangle" => Stroke::Triangle {
                frequency_hz: wing::stroke::DEFAULT_FREQUENCY_HZ,
                amplitude_rad: wing::stroke::DEFAULT_AMPLITUDE_RAD,
                phase_rad: 0.0,
                smoothing: wing::stroke::DEFAULT_SMOOTHING,
            },
            "revolve" => Stroke::Revolve {
                rate_rad_per_s: std::f64::consts::TAU,
            },
            other => bail!(
                "unknown stroke kind {other:?} in {spec:?}; use sinusoid, triangle, revolve or a JSON file"
            ),
        };
        for part in parts {
            apply_stroke_token(&mut stroke, part)
                .with_context(|| format!("bad stroke field {part:?} in {spec:?}"))?;
        }
        stroke
    };
    stroke.validate()?;
    Ok(stroke)
}

fn number(text: &str) -> anyhow::Result<f64> {
    let v: f64 = text
        .trim()
        .parse()
        .with_context(|| format!("{text:?} is not a number"))?;
    if !v.is_finite() {
        bail!("{text:?} is not finite");
    }
    Ok(v)
}

fn angle(text: &str) -> anyhow::Result<f64> {
    if let Some(d) = text.strip_suffix("deg") {
        Ok(number(d)?.to_radians())
    } else if let Some(r) = text.strip_suffix("rad") {
        number(r)
    } else {
        bail!("an angle needs a unit: deg or rad")
    }
}

fn apply_stroke_token(stroke: &mut Stroke, token: &str) -> anyhow::Result<()> {
    let t = token.trim().to_ascii_lowercase();
    match stroke {
        Stroke::Sinusoid {
            frequency_hz,
            amplitude_rad,
            phase_rad,
        }
        | Stroke::Triangle {
            frequency_hz,
            amplitude_rad,
            phase_rad,
            ..
        } => {
            if let Some(f) = t.strip_suffix("hz") {
                *frequency_hz = number(f)?;
            } else if let Some(p) = t.strip_prefix("phase=") {
                *phase_rad = angle(p)?;
            } else if let Some(s) = t.strip_prefix("smooth=") {
                match stroke {
                    Stroke::Triangle { smoothing, .. } => *smoothing = number(s)?,
                    _ => bail!("only a triangle stroke has a smoothing"),
                }
            } else {
                *amplitude_rad = angle(&t)?;
            }
        }
        Stroke::Revolve { rate_rad_per_s } => {
            if let Some(r) = t.strip_suffix("rad/s") {
                *rate_rad_per_s = number(r)?;
            } else if let Some(f) = t.strip_suffix("hz") {
                *rate_rad_per_s = number(f)? * std::f64::consts::TAU;
            } else {
                bail!("a revolve rate is given in rad/s or hz");
            }
        }
    }
    Ok(())
}

/// Build the simulation options from the arguments.
fn options(args: &Args) -> anyhow::Result<SimOptions> {
    let mut opts = SimOptions::default();
    if let Some(s) = &args.stroke {
        opts.stroke = parse_stroke(s)?;
    }
    if let Some(c) = args.cycles {
        opts.cycles = c;
    }
    if let Some(c) = args.warmup_cycles {
        opts.warmup_cycles = c;
    }
    if let Some(dt) = args.dt_ms {
        opts.dt_s = dt / 1000.0;
    }
    opts.record_series = args.series.is_some();
    if let Some(p) = &args.profile {
        opts.profile = Some(ProfileChoice::Resolved(stored_profile(&args.db, p)?));
    }
    opts.validate()?;
    Ok(opts)
}

/// The stored profile `spec` names: an id, or a name (its latest version).
fn stored_profile(db: &str, spec: &str) -> anyhow::Result<SimProfile> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let row = rt.block_on(async {
        let store = store::Store::open_read_only(db).await?;
        let row = match spec.parse::<i64>() {
            Ok(id) => store.get_profile(id).await,
            Err(_) => store.latest_profile(spec).await,
        };
        store.close().await;
        anyhow::Ok(row?)
    })?;
    Ok(coordinator::campaign::profile::simulator_profile(&row)?)
}

/// Parse, snap and simulate one wing.
fn evaluate(
    text: &str,
    kind: EngineKind,
    opts: &SimOptions,
    snap: bool,
) -> wing::Result<(Wing, SimResult)> {
    let mut wing = Wing::from_json(text)?;
    if snap {
        wing = wing::fabrication::snap_wing(&wing)?;
    }
    let result = sim::simulate(kind, &wing, opts)?;
    Ok((wing, result))
}

/// Run `flapfarm sim`.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let kind: EngineKind = args.engine.parse()?;
    let opts = options(&args)?;
    let text = std::fs::read_to_string(&args.input)
        .with_context(|| format!("cannot read {}", args.input.display()))?;
    let lines: Vec<&str> = if is_single_wing(&args.input, &text) {
        vec![text.as_str()]
    } else {
        text.lines().collect()
    };
    if lines.iter().all(|l| l.trim().is_empty()) {
        bail!("{} holds no wing", args.input.display());
    }
    if args.series.is_some() && lines.len() > 1 {
        bail!(
            "--series needs a single wing, but the input has {} lines",
            lines.len()
        );
    }
    let hash = sim::config_hash(kind, &opts);
    let snap = !args.no_snap;
    let results = evaluate_all(&lines, kind, &opts, snap);

    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    if let (false, Some(ProfileChoice::Resolved(p))) = (args.json, &opts.profile) {
        writeln!(
            out,
            "profile {}: stroke gain {:.4}, aero force scale {:.4}, twist stiffness scale {:.4}",
            p.id, p.stroke_gain, p.aero_force_scale, p.twist_stiffness_scale
        )?;
    }
    let mut failures = 0usize;
    for (i, r) in results.iter().enumerate() {
        let number = i + 1;
        let Some(r) = r else { continue };
        match r {
            Ok((wing, res)) => {
                if args.json {
                    let o = Output {
                        line: number,
                        label: &wing.label,
                        mean_lift_n: res.mean_lift_n,
                        lift_cycle_sd_n: res.lift_cycle_sd_n,
                        mean_power_w: res.mean_power_w,
                        peak_torque_nm: res.peak_torque_nm,
                        peak_twist_rad: res.peak_twist_rad,
                        mean_lift_g: grams_of_newtons(res.mean_lift_n),
                        cycle_lift_n: &res.cycle_lift_n,
                        engine: kind.name(),
                        sim_version: sim::SIM_VERSION,
                        config_hash: &hash,
                        profile: opts.profile.and_then(|p| p.resolved().ok().copied()),
                        snapped: snap,
                        diagnostics: &res.diagnostics,
                    };
                    serde_json::to_writer(&mut out, &o)?;
                    writeln!(out)?;
                } else {
                    write_summary(&mut out, number, lines.len(), wing, res, kind, snap)?;
                }
                if let (Some(path), Some(series)) = (&args.series, &res.series) {
                    write_series(path, series)?;
                }
            }
            Err(e) => {
                failures += 1;
                let msg = e.to_string();
                if args.json {
                    serde_json::to_writer(
                        &mut out,
                        &Failure {
                            line: number,
                            error: &msg,
                        },
                    )?;
                    writeln!(out)?;
                } else if lines.len() > 1 {
                    // A single wing's error goes to stderr only (below), once.
                    writeln!(out, "line {number}: error: {msg}")?;
                }
            }
        }
    }
    out.flush()?;
    if failures == 0 {
        Ok(ExitCode::SUCCESS)
    } else if lines.len() == 1 {
        // A single wing that failed: the message above, and the exit code of an error.
        drop(out);
        if let Some(Some(Err(e))) = results.first() {
            eprintln!("flapfarm: error: {e}");
        }
        Ok(ExitCode::from(2))
    } else {
        eprintln!(
            "flapfarm: error: {failures} of {} wings failed",
            lines.iter().filter(|l| !l.trim().is_empty()).count()
        );
        Ok(ExitCode::from(1))
    }
}

/// A `.jsonl` file is a batch; otherwise a file that parses as one JSON value is one
/// wing, and anything else is treated as JSONL (so each line's error is reported).
fn is_single_wing(path: &Path, text: &str) -> bool {
    if path.extension().is_some_and(|e| e == "jsonl") {
        return false;
    }
    serde_json::from_str::<serde::de::IgnoredAny>(text).is_ok()
        || text.lines().filter(|l| !l.trim().is_empty()).count() <= 1
}

type Evaluated = Option<wing::Result<(Wing, SimResult)>>;

/// Evaluate every non-empty line on all cores; results in input order.
fn evaluate_all(lines: &[&str], kind: EngineKind, opts: &SimOptions, snap: bool) -> Vec<Evaluated> {
    let threads = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
        .min(lines.len())
        .max(1);
    let next = AtomicUsize::new(0);
    let mut results: Vec<Evaluated> = (0..lines.len()).map(|_| None).collect();
    let chunks: Vec<Vec<(usize, Evaluated)>> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..threads)
            .map(|_| {
                scope.spawn(|| {
                    let mut mine = Vec::new();
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        if i >= lines.len() {
                            break mine;
                        }
                        let line = lines[i];
                        let r = (!line.trim().is_empty()).then(|| evaluate(line, kind, opts, snap));
                        mine.push((i, r));
                    }
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().unwrap_or_default())
            .collect()
    });
    for (i, r) in chunks.into_iter().flatten() {
        results[i] = r;
    }
    results
}

fn write_summary(
    out: &mut impl Write,
    number: usize,
    total: usize,
    wing: &Wing,
    r: &SimResult,
    kind: EngineKind,
    snap: bool,
) -> std::io::Result<()> {
    let label = if wing.label.is_empty() {
        "(unlabelled)"
    } else {
        &wing.label
    };
    if total > 1 {
        write!(out, "line {number}: ")?;
    }
    writeln!(
        out,
        "{label}: {} blades, span {:.1} mm, {:.2} g; engine {}, {} (stiffness {})",
        wing.blade_count(),
        wing.span_m() * 1000.0,
        wing.mass_kg() * 1000.0,
        kind.name(),
        sim::SIM_VERSION,
        if snap {
            "snapped to the wire catalogue"
        } else {
            "as given"
        },
    )?;
    writeln!(
        out,
        "  mean lift {:.5} N ({:.3} g), cycle sd {:.2e} N; mean power {:.4} W; peak torque {:.5} N·m; peak twist {:.1}°",
        r.mean_lift_n,
        grams_of_newtons(r.mean_lift_n),
        r.lift_cycle_sd_n,
        r.mean_power_w,
        r.peak_torque_nm,
        r.peak_twist_rad.to_degrees(),
    )
}

fn write_series(path: &Path, s: &wing::sim::Series) -> anyhow::Result<()> {
    let file =
        std::fs::File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
    let mut w = std::io::BufWriter::new(file);
    writeln!(w, "t_s,stroke_rad,lift_n,torque_nm,power_w,tip_pitch_rad")?;
    for i in 0..s.t_s.len() {
        writeln!(
            w,
            "{},{},{},{},{},{}",
            s.t_s[i],
            s.stroke_rad[i],
            s.lift_n[i],
            s.torque_nm[i],
            s.power_w[i],
            s.tip_pitch_rad[i]
        )?;
    }
    w.flush()
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stroke_specs() {
        let s = parse_stroke("sinusoid:5hz:40deg").expect("parse");
        assert_eq!(s, Stroke::default());
        let t = parse_stroke("triangle:4hz:0.5rad:smooth=0.3").expect("parse");
        assert_eq!(
            t,
            Stroke::Triangle {
                frequency_hz: 4.0,
                amplitude_rad: 0.5,
                phase_rad: 0.0,
                smoothing: 0.3
            }
        );
        let r = parse_stroke("revolve:10rad/s").expect("parse");
        assert_eq!(
            r,
            Stroke::Revolve {
                rate_rad_per_s: 10.0
            }
        );
        assert!(parse_stroke("square:5hz").is_err());
        assert!(parse_stroke("sinusoid:5hz:40").is_err());
        assert!(parse_stroke("sinusoid:-5hz").is_err());
    }
}
