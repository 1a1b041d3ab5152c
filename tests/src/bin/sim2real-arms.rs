//! `sim2real-arms [--seeds N] [--budget B] [--population P] [--generations G] [--out DIR]`:
//! does closing the sim-to-real loop pay? The paper's question, asked of the emulated rig
//! with one budget of real builds per arm, over several seeds:
//!
//! * **(a) open loop**, the paper's: evolve, then build `B − 3` designs of the final front
//!   (spread over C_MS and lift) and the hand designs MIN, CD-A and CD-B;
//! * **(b) calibrate once**: evolve a quarter of the generations, build 4 designs of that
//!   front, fit a simulator profile to them (`flapfarm calibrate`), evolve the whole run
//!   on the profile and build `B − 4` designs of its front;
//! * **(c) transferability-guided**: the whole run with `[transferability]` (budget `B`,
//!   batches of 4), which builds while it evolves and constrains the search by what it
//!   learns.
//!
//! Every arm is `flapfarm run` of a generated config on its own SQLite store (so every
//! figure is also in `DIR/<arm>-<seed>.db`), with the emulated rig seeded by the seed.
//! Per arm it reports the best and mean real lift of the evolved builds, the mean |STR|
//! (one normaliser per seed: the largest L_S built in any arm), how many builds beat
//! CD-B's measured lift (from arm (a) of the same seed), and the simulator's
//! leave-one-design-out RMSE of L_R before and after a calibration on the arm's builds.
//! Writes `DIR/arms.md` (medians and ranges over seeds), `DIR/builds.csv` and
//! `DIR/real-lift-by-arm.svg`.
//!
//! `cargo build --release --bins && cargo run --release -p flapfarm-tests --bin sim2real-arms`

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode};

use flapfarm_tests::{binary, campaigns, store};
use plotters::prelude::*;
use serde_json::Value;

/// Grams per newton of weight.
const G_PER_N: f64 = 1.0 / 9.806_65e-3;

struct Opts {
    seeds: u64,
    budget: u32,
    population: u32,
    generations: u32,
    out: PathBuf,
}

/// One built design of an arm.
#[derive(Debug, Clone)]
struct Build {
    arm: &'static str,
    seed: u64,
    sim_lift_n: f64,
    real_lift_n: f64,
}

/// An arm's figures for one seed.
#[derive(Debug, Clone, Default)]
struct ArmSeed {
    best_g: f64,
    mean_g: f64,
    mean_abs_str: f64,
    beat_cd_b: usize,
    built: usize,
    loo_before_g: Option<f64>,
    loo_after_g: Option<f64>,
}

fn main() -> ExitCode {
    let opts = match parse(std::env::args().skip(1).collect()) {
        Ok(o) => o,
        Err(e) => {
            eprintln!("sim2real-arms: {e}");
            return ExitCode::from(2);
        }
    };
    match run(&opts) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("sim2real-arms: {e}");
            ExitCode::FAILURE
        }
    }
}

fn parse(args: Vec<String>) -> Result<Opts, String> {
    let mut o = Opts {
        seeds: 3,
        budget: 16,
        population: 100,
        generations: 200,
        out: PathBuf::from("out/sim2real-arms"),
    };
    let mut it = args.into_iter();
    while let Some(flag) = it.next() {
        let mut value = || it.next().ok_or_else(|| format!("{flag} needs a value"));
        match flag.as_str() {
            "--seeds" => o.seeds = value()?.parse().map_err(|e| format!("--seeds: {e}"))?,
            "--budget" => o.budget = value()?.parse().map_err(|e| format!("--budget: {e}"))?,
            "--population" => {
                o.population = value()?.parse().map_err(|e| format!("--population: {e}"))?;
            }
            "--generations" => {
                o.generations = value()?
                    .parse()
                    .map_err(|e| format!("--generations: {e}"))?;
            }
            "--out" => o.out = PathBuf::from(value()?),
            other => return Err(format!("unknown argument {other:?}")),
        }
    }
    if o.budget < 8 || o.generations < 8 || o.seeds == 0 {
        return Err("--budget and --generations must be at least 8, --seeds at least 1".into());
    }
    Ok(o)
}

fn run(o: &Opts) -> Result<(), String> {
    std::fs::create_dir_all(&o.out).map_err(|e| format!("{}: {e}", o.out.display()))?;
    let mut builds: Vec<Build> = Vec::new();
    let mut figures: Vec<(&'static str, u64, ArmSeed)> = Vec::new();
    for seed in 1..=o.seeds {
        let (open, cd_b) = arm_open(o, seed)?;
        let calibrated = arm_calibrated(o, seed)?;
        let guided = arm_guided(o, seed)?;
        let l_max = [&open, &calibrated, &guided]
            .iter()
            .flat_map(|a| a.0.iter())
            .map(|b| b.sim_lift_n)
            .fold(0.0, f64::max);
        for (arm, (bs, loo)) in [
            ("open loop", open),
            ("calibrate once", calibrated),
            ("guided", guided),
        ] {
            figures.push((arm, seed, summarise(&bs, cd_b, l_max, loo)));
            builds.extend(bs.into_iter().map(|b| Build { arm, ..b }));
        }
        eprintln!("seed {seed} done");
    }
    write_csv(&o.out.join("builds.csv"), &builds)?;
    figure(&o.out.join("real-lift-by-arm.svg"), &builds)?;
    let md = table(o, &figures);
    std::fs::write(o.out.join("arms.md"), &md).map_err(|e| e.to_string())?;
    println!("{md}");
    Ok(())
}

/// The shrunk paper config of an arm, with `extra` appended and `[problem.sim]`
/// `profile` set if given.
fn config(
    o: &Opts,
    name: &str,
    seed: u64,
    generations: u32,
    profile: Option<i64>,
    extra: &str,
) -> Result<String, String> {
    let base =
        campaigns::paper_shrunk(name, o.population, generations).map_err(|e| e.to_string())?;
    let cut = base.find("[transfers]").unwrap_or(base.len());
    let mut text = base[..cut].replace("seed = 2026", &format!("seed = {seed}"));
    if let Some(id) = profile {
        text = text.replace(
            "[problem.sim]\n",
            &format!("[problem.sim]\nprofile = {id}\n"),
        );
    }
    Ok(format!("{text}\n{extra}\n"))
}

fn hand_paths() -> String {
    let wings = campaigns::examples_dir().join("wings");
    ["min", "cd-a", "cd-b"]
        .iter()
        .map(|n| {
            format!(
                "{:?}",
                wings.join(format!("{n}.json")).display().to_string()
            )
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// `flapfarm run` of `text` on `db`; fails with its stderr.
fn flapfarm_run(o: &Opts, tag: &str, text: &str, db: &str) -> Result<(), String> {
    let path = o.out.join(format!("{tag}.toml"));
    std::fs::write(&path, text).map_err(|e| e.to_string())?;
    let out = Command::new(binary("flapfarm"))
        .arg("run")
        .arg(&path)
        .args(["--json", "--db", db, "--out"])
        .arg(o.out.join(tag))
        .output()
        .map_err(|e| e.to_string())?;
    if !out.status.success() {
        return Err(format!("{tag}: {}", String::from_utf8_lossy(&out.stderr)));
    }
    Ok(())
}

fn db_of(o: &Opts, tag: &str) -> String {
    let p = o.out.join(format!("{tag}.db"));
    let _ = std::fs::remove_file(&p);
    store::db_arg(&p)
}

fn evolved_builds(db: &str, seed: u64) -> Result<Vec<Build>, String> {
    let rows = store::query(
        db,
        "SELECT l_s_n, l_r_n FROM transfer_gap WHERE campaign_id IS NOT NULL AND l_r_n IS NOT NULL",
    )
    .map_err(|e| e.to_string())?;
    Ok(rows
        .iter()
        .filter_map(|r| {
            Some(Build {
                arm: "",
                seed,
                sim_lift_n: r["l_s_n"].as_f64()?,
                real_lift_n: r["l_r_n"].as_f64()?,
            })
        })
        .collect())
}

/// The simulator's LOO RMSE of L_R before and after calibrating on campaign `id`'s
/// evolved builds, g.
fn loo(db: &str, id: i64) -> Result<(Option<f64>, Option<f64>), String> {
    let out = Command::new(binary("flapfarm"))
        .args([
            "calibrate",
            "--campaign",
            &id.to_string(),
            "--no-hand",
            "--dry-run",
            "--json",
            "--db",
            db,
        ])
        .output()
        .map_err(|e| e.to_string())?;
    if !out.status.success() {
        eprintln!("calibrate {db}: {}", String::from_utf8_lossy(&out.stderr));
        return Ok((None, None));
    }
    let v: Value = serde_json::from_slice(&out.stdout).map_err(|e| e.to_string())?;
    let c = &v["calibration"];
    let g = |k: &str| c[k].as_f64().map(|n| n * G_PER_N);
    Ok((g("rmse_unprofiled_n"), g("rmse_loo_n")))
}

type ArmOut = (Vec<Build>, (Option<f64>, Option<f64>));

/// Arm (a); also CD-B's measured lift, N.
fn arm_open(o: &Opts, seed: u64) -> Result<(ArmOut, f64), String> {
    let tag = format!("open-{seed}");
    let db = db_of(o, &tag);
    let extra = format!(
        "[transfers]\nk = {}\nagent = \"spawn\"\nrig_seed = {seed}\nhand = [{}]",
        o.budget - 3,
        hand_paths()
    );
    flapfarm_run(
        o,
        &tag,
        &config(o, &tag, seed, o.generations, None, &extra)?,
        &db,
    )?;
    let cd_b = store::query(
        &db,
        "SELECT lift_mean_n FROM transfers WHERE label = 'CD-B' AND lift_mean_n IS NOT NULL",
    )
    .map_err(|e| e.to_string())?
    .first()
    .and_then(|r| r["lift_mean_n"].as_f64())
    .ok_or("arm (a) measured no CD-B")?;
    Ok(((evolved_builds(&db, seed)?, loo(&db, 1)?), cd_b))
}

/// Arm (b).
fn arm_calibrated(o: &Opts, seed: u64) -> Result<ArmOut, String> {
    let tag = format!("calibrated-{seed}");
    let db = db_of(o, &tag);
    let first = format!("[transfers]\nk = 4\nagent = \"spawn\"\nrig_seed = {seed}");
    flapfarm_run(
        o,
        &format!("{tag}-first"),
        &config(
            o,
            &format!("{tag}-first"),
            seed,
            o.generations / 4,
            None,
            &first,
        )?,
        &db,
    )?;
    let out = Command::new(binary("flapfarm"))
        .args([
            "calibrate",
            "--campaign",
            "1",
            "--no-hand",
            "--json",
            "--db",
            &db,
        ])
        .output()
        .map_err(|e| e.to_string())?;
    if !out.status.success() {
        return Err(format!(
            "calibrate: {}",
            String::from_utf8_lossy(&out.stderr)
        ));
    }
    let v: Value = serde_json::from_slice(&out.stdout).map_err(|e| e.to_string())?;
    let profile = v["profile_id"]
        .as_i64()
        .ok_or("calibrate stored no profile")?;
    let rest = format!(
        "[transfers]\nk = {}\nagent = \"spawn\"\nrig_seed = {seed}",
        o.budget - 4
    );
    flapfarm_run(
        o,
        &tag,
        &config(o, &tag, seed, o.generations, Some(profile), &rest)?,
        &db,
    )?;
    // The simulator's error on the arm's builds: the second campaign's, on its profile's
    // designs (the first batch is what the profile was fitted to).
    Ok((evolved_builds(&db, seed)?, loo(&db, 2)?))
}

/// Arm (c).
fn arm_guided(o: &Opts, seed: u64) -> Result<ArmOut, String> {
    let tag = format!("guided-{seed}");
    let db = db_of(o, &tag);
    let extra = format!(
        "[transferability]\nbudget = {}\nbatch = 4\nagent = \"spawn\"\nrig_seed = {seed}",
        o.budget
    );
    flapfarm_run(
        o,
        &tag,
        &config(o, &tag, seed, o.generations, None, &extra)?,
        &db,
    )?;
    Ok((evolved_builds(&db, seed)?, loo(&db, 1)?))
}

fn summarise(bs: &[Build], cd_b_n: f64, l_max: f64, loo: (Option<f64>, Option<f64>)) -> ArmSeed {
    let n = bs.len().max(1) as f64;
    ArmSeed {
        best_g: bs
            .iter()
            .map(|b| b.real_lift_n)
            .fold(f64::NEG_INFINITY, f64::max)
            * G_PER_N,
        mean_g: bs.iter().map(|b| b.real_lift_n).sum::<f64>() / n * G_PER_N,
        mean_abs_str: bs
            .iter()
            .map(|b| ((b.real_lift_n - b.sim_lift_n) / l_max).abs())
            .sum::<f64>()
            / n,
        beat_cd_b: bs.iter().filter(|b| b.real_lift_n > cd_b_n).count(),
        built: bs.len(),
        loo_before_g: loo.0,
        loo_after_g: loo.1,
    }
}

fn median_range(mut v: Vec<f64>) -> String {
    v.retain(|x| x.is_finite());
    if v.is_empty() {
        return "–".into();
    }
    v.sort_by(f64::total_cmp);
    let m = if v.len() % 2 == 1 {
        v[v.len() / 2]
    } else {
        0.5 * (v[v.len() / 2 - 1] + v[v.len() / 2])
    };
    format!("{m:.2} [{:.2}–{:.2}]", v[0], v[v.len() - 1])
}

fn table(o: &Opts, figures: &[(&'static str, u64, ArmSeed)]) -> String {
    let mut s = format!(
        "Emulated rig, {} seeds, {} builds per arm, population {} × {} generations; median \
         [min–max] over seeds.\n\n| arm | evolved builds | best L_R (g) | mean L_R (g) | mean \
         abs STR | builds beating CD-B | LOO RMSE of L_R before → after calibration (g) |\n| --- \
         | ---: | ---: | ---: | ---: | ---: | --- |\n",
        o.seeds, o.budget, o.population, o.generations
    );
    for arm in ["open loop", "calibrate once", "guided"] {
        let rows: Vec<&ArmSeed> = figures
            .iter()
            .filter(|f| f.0 == arm)
            .map(|f| &f.2)
            .collect();
        let col = |f: &dyn Fn(&ArmSeed) -> f64| median_range(rows.iter().map(|r| f(r)).collect());
        let _ = writeln!(
            s,
            "| {arm} | {} | {} | {} | {} | {} | {} → {} |",
            col(&|r| r.built as f64),
            col(&|r| r.best_g),
            col(&|r| r.mean_g),
            col(&|r| r.mean_abs_str),
            col(&|r| r.beat_cd_b as f64),
            col(&|r| r.loo_before_g.unwrap_or(f64::NAN)),
            col(&|r| r.loo_after_g.unwrap_or(f64::NAN)),
        );
    }
    s
}

fn write_csv(path: &Path, builds: &[Build]) -> Result<(), String> {
    let mut s = String::from("arm,seed,sim_lift_g,real_lift_g\n");
    for b in builds {
        let _ = writeln!(
            s,
            "{},{},{:.4},{:.4}",
            b.arm,
            b.seed,
            b.sim_lift_n * G_PER_N,
            b.real_lift_n * G_PER_N
        );
    }
    std::fs::write(path, s).map_err(|e| e.to_string())
}

/// Real lift of every build, one column of points per arm (seeds side by side).
fn figure(path: &Path, builds: &[Build]) -> Result<(), String> {
    analysis::plots::register_font();
    let arms = ["open loop", "calibrate once", "guided"];
    let top = builds
        .iter()
        .map(|b| b.real_lift_n * G_PER_N)
        .fold(1.0, f64::max)
        * 1.1;
    let root = SVGBackend::new(path, (720, 420)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "Real lift of every built design, by arm",
            ("sans-serif", 18),
        )
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(52)
        .build_cartesian_2d(-0.5f64..2.5f64, 0f64..top)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_labels(3)
        .x_label_formatter(&|x| {
            arms.get(x.round() as usize)
                .map_or(String::new(), |a| (*a).to_string())
        })
        .y_desc("L_R (g)")
        .draw()
        .map_err(|e| e.to_string())?;
    let seeds = builds.iter().map(|b| b.seed).max().unwrap_or(1) as f64;
    for (i, arm) in arms.iter().enumerate() {
        let pts = builds.iter().filter(|b| b.arm == *arm).map(|b| {
            let dx = 0.5 * ((b.seed as f64 - 0.5) / seeds - 0.5);
            (i as f64 + dx, b.real_lift_n * G_PER_N)
        });
        chart
            .draw_series(pts.map(|p| Circle::new(p, 3, Palette99::pick(i).filled())))
            .map_err(|e| e.to_string())?;
    }
    root.present().map_err(|e| e.to_string())
}
