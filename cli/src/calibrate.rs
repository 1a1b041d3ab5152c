//! `flapfarm calibrate --campaign ID [--name NAME] [--db URL] [--json] [--dry-run]`: fit a
//! simulator profile to a campaign's measured transfers (and the hand designs measured
//! beside it), print its parameters with their uncertainty and the leave-one-design-out
//! table, and store it as the next version of NAME (see [`analysis::calibrate`] and
//! `docs/analysis.md`).
//!
//! Each transfer is simulated with the campaign's own simulator settings (time step,
//! warm-up) under the stroke and cycles it was measured with. Its archived recording is
//! read when this host can reach the path the bench-agent stored (checked against the
//! stored SHA-256): the measured stroke amplitude then pins the stroke gain. A recording
//! that cannot be read leaves that transfer's lift in the fit and says so.

use std::io::Write as _;
use std::path::Path;
use std::process::ExitCode;

use analysis::calibrate::{self, Calibration, CalibrationOptions, Observation};
use analysis::campaign::StoredCampaign;
use anyhow::Context as _;
use serde::Serialize;
use store::{CampaignId, MeasuredTransfer, NewProfile, ProfileRow, Store};
use wing::Wing;
use wing::sim::{EngineKind, SimOptions, profile::PARAMETER_NAMES};
use wing::stroke::Stroke;

/// Arguments of `flapfarm calibrate`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The campaign whose measured transfers are fitted (`campaigns.campaign_id`).
    #[arg(long)]
    pub campaign: i64,
    /// The profile's name; a name already stored gets its next version. Default:
    /// `campaign-ID`.
    #[arg(long)]
    pub name: Option<String>,
    /// Leave out the hand designs (transfers of no campaign).
    #[arg(long)]
    pub no_hand: bool,
    /// The store: `sqlite://path`, a plain path, or `postgres://...`.
    #[arg(long, env = "FLAPFARM_DB", default_value = store::DEFAULT_URL)]
    pub db: String,
    /// Skip the leave-one-design-out refits (one fit per design).
    #[arg(long)]
    pub no_loo: bool,
    /// Fit and print, but store nothing.
    #[arg(long)]
    pub dry_run: bool,
    /// Print the result as one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// What `--json` prints.
#[derive(Debug, Serialize)]
struct JsonOut<'a> {
    profile_id: Option<i64>,
    name: &'a str,
    version: Option<i64>,
    sim_version: &'a str,
    parameters: Vec<(&'static str, calibrate::Estimate)>,
    calibration: &'a Calibration,
    without_recording: &'a [i64],
}

/// Run `flapfarm calibrate`.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let campaign = CampaignId(args.campaign);
    let (sc, transfers) = rt.block_on(async {
        let store = Store::open_read_only(&args.db).await?;
        let result = async {
            let sc = StoredCampaign::load(&store, campaign).await?;
            let t = store
                .measured_transfers(Some(campaign), !args.no_hand)
                .await?;
            anyhow::Ok((sc, t))
        }
        .await;
        store.close().await;
        result
    })?;
    let problem = sc.wing()?;
    let base = SimOptions {
        profile: None,
        record_series: false,
        ..problem.sim
    };
    let mut without_recording = Vec::new();
    let obs = transfers
        .iter()
        .map(|t| {
            let o = observation(t, &base)?;
            if o.stroke_amplitude_rad.is_none() {
                without_recording.push(t.transfer_id);
            }
            Ok(o)
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let cal = calibrate::calibrate(
        &obs,
        &CalibrationOptions {
            engine: problem.engine,
            leave_one_out: !args.no_loo,
            ..CalibrationOptions::default()
        },
    )?;
    let name = args
        .name
        .clone()
        .unwrap_or_else(|| format!("campaign-{}", args.campaign));
    let sim_version = wing::sim::sim_version(problem.engine, &base);
    let stored = if args.dry_run {
        None
    } else {
        let p = new_profile(&name, &sim_version, problem.engine, &cal)?;
        Some(rt.block_on(async {
            let store = Store::open(&args.db).await?;
            let row = store.create_profile(&p).await;
            store.close().await;
            row
        })?)
    };
    let mut out = std::io::stdout().lock();
    if args.json {
        let j = JsonOut {
            profile_id: stored.as_ref().map(|r| r.id),
            name: &name,
            version: stored.as_ref().map(|r| r.version),
            sim_version: &sim_version,
            parameters: PARAMETER_NAMES.into_iter().zip(cal.estimates).collect(),
            calibration: &cal,
            without_recording: &without_recording,
        };
        serde_json::to_writer(&mut out, &j)?;
        writeln!(out)?;
    } else {
        print_summary(&mut out, &cal, stored.as_ref(), &name, &without_recording)?;
    }
    out.flush()?;
    Ok(ExitCode::SUCCESS)
}

/// One transfer as the calibration sees it, its recording read when reachable.
fn observation(t: &MeasuredTransfer, base: &SimOptions) -> anyhow::Result<Observation> {
    let wing: Wing = serde_json::from_value(t.design_wing.clone())
        .with_context(|| format!("transfer {}'s design is not a wing", t.transfer_id))?;
    let mut options = *base;
    if let Some(s) = &t.stroke {
        options.stroke = serde_json::from_value::<Stroke>(s.clone())
            .with_context(|| format!("transfer {}'s stroke cannot be read", t.transfer_id))?;
    }
    if let Some(c) = t.cycles {
        options.cycles = c;
    }
    let stroke_amplitude_rad = t
        .artefact
        .as_ref()
        .and_then(|(path, sha)| measured_amplitude(Path::new(path), sha, &options.stroke));
    Ok(Observation {
        transfer_id: t.transfer_id,
        label: t
            .label
            .clone()
            .filter(|l| !l.is_empty())
            .unwrap_or_else(|| wing.label.clone()),
        wing,
        options,
        lift_mean_n: t.lift_mean_n,
        stroke_amplitude_rad,
    })
}

/// The first-harmonic stroke amplitude over the recording's measured cycles, when the
/// archive is on this host and intact.
fn measured_amplitude(path: &Path, sha256: &str, stroke: &Stroke) -> Option<f64> {
    let rec = bench_agent::archive::read_verified(path, sha256).ok()?;
    let frequency_hz = 1.0 / stroke.period_s();
    let start = rec.tare_samples + rec.settle_samples;
    let n = (f64::from(rec.cycles) * stroke.period_s() * rec.sample_rate_hz).round() as usize;
    let end = start.checked_add(n)?;
    if end > rec.len() || n < 8 {
        return None;
    }
    calibrate::stroke_amplitude_rad(
        &rec.t_s[start..end],
        &rec.stroke_rad[start..end],
        frequency_hz,
    )
}

fn new_profile(
    name: &str,
    sim_version: &str,
    engine: EngineKind,
    cal: &Calibration,
) -> anyhow::Result<NewProfile> {
    Ok(NewProfile {
        name: name.to_string(),
        base_sim_version: sim_version.to_string(),
        engine: engine.name().to_string(),
        values: cal.estimates.map(|e| e.value),
        sds: cal.estimates.map(|e| e.sd),
        covariance_log: serde_json::to_value(cal.covariance_log)?,
        lift_sd_n: cal.lift_sd_n,
        rmse_unprofiled_n: cal.rmse_unprofiled_n,
        rmse_loo_n: cal.rmse_loo_n,
        transfers: cal.transfers.clone(),
        loo: serde_json::to_value(&cal.loo)?,
        method: cal.method.clone(),
    })
}

fn print_summary(
    out: &mut impl std::io::Write,
    cal: &Calibration,
    stored: Option<&ProfileRow>,
    name: &str,
    without_recording: &[i64],
) -> std::io::Result<()> {
    match stored {
        Some(r) => writeln!(
            out,
            "profile {} ({name} v{}) fitted on {} transfers ({} with a stroke recording); \
             select it with `[problem.sim] profile = {}` or `flapfarm sim --profile {}`",
            r.id,
            r.version,
            cal.transfers.len(),
            cal.with_amplitude,
            r.id,
            r.id
        )?,
        None => writeln!(
            out,
            "dry run: profile {name} fitted on {} transfers ({} with a stroke recording), not stored",
            cal.transfers.len(),
            cal.with_amplitude
        )?,
    }
    writeln!(
        out,
        "\n| parameter | value ± sd | 95 % interval |\n| --- | --- | --- |"
    )?;
    for (n, e) in PARAMETER_NAMES.iter().zip(&cal.estimates) {
        writeln!(
            out,
            "| {n} | {:.4} ± {:.4} | {:.4} – {:.4} |",
            e.value, e.sd, e.interval_95[0], e.interval_95[1]
        )?;
    }
    writeln!(
        out,
        "\nresidual lift sd {:.2} mN{}",
        cal.lift_sd_n * 1e3,
        cal.amplitude_sd_rad
            .map(|a| format!(", stroke amplitude sd {:.2} mrad", a * 1e3))
            .unwrap_or_default()
    )?;
    if !cal.loo.is_empty() {
        writeln!(
            out,
            "\nleave one design out (mN): L_R measured, L_S unprofiled, L_S fitted on all, \
             L_S fitted without the design ± predictive sd\n\n\
             | transfer | design | L_R | L_S | L_S fit | L_S LOO |\n| --- | --- | --- | --- | --- | --- |"
        )?;
        for r in &cal.loo {
            writeln!(
                out,
                "| {} | {} | {:.1} | {:.1} | {:.1} | {:.1} ± {:.1} |",
                r.transfer_id,
                r.label,
                r.l_r_n * 1e3,
                r.l_s_n * 1e3,
                r.l_s_fit_n * 1e3,
                r.l_s_loo_n * 1e3,
                r.l_s_loo_sd_n * 1e3
            )?;
        }
    }
    writeln!(
        out,
        "\nRMSE of L_R: unprofiled {:.2} mN{}",
        cal.rmse_unprofiled_n * 1e3,
        cal.rmse_loo_n
            .map(|r| format!(", calibrated (leave one out) {:.2} mN", r * 1e3))
            .unwrap_or_default()
    )?;
    if !without_recording.is_empty() {
        writeln!(
            out,
            "note: {} transfers have no readable recording on this host (lift only): {:?}",
            without_recording.len(),
            without_recording
        )?;
    }
    Ok(())
}
