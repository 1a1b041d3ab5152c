//! The campaign configs the end-to-end tests run.
//!
//! Every config is a pure function of its arguments, so two runs built from the same
//! call submit the same text, and the store identifies them as the same campaign
//! (name + config text + simulator version).

use std::path::PathBuf;

use crate::{Error, Result};

/// A seeded ZDT1 campaign: `population` individuals, `generations` generations (the
/// initial population counted, so `population × generations` evaluations).
pub fn zdt1(name: &str, seed: u64, population: u32, generations: u32) -> String {
    format!(
        "name = \"{name}\"\nseed = {seed}\n\n[problem]\ntype = \"test\"\nname = \"zdt1\"\n\n\
         [nsga]\npopulation_size = {population}\ngenerations = {generations}\n"
    )
}

/// Evaluations of a campaign, as `docs/campaign.md` defines them: N × generations.
pub fn expected_evaluations(population: u32, generations: u32) -> i64 {
    i64::from(population) * i64::from(generations)
}

/// The workspace's `examples/` directory.
pub fn examples_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join("examples")
}

/// `examples/paper.toml` (the paper's wing experiment) shrunk to `population`
/// individuals and `generations` generations, renamed `name`, without its `[transfers]`
/// section (only `flapfarm run` runs it; a coordinator refuses a campaign with one);
/// every other key as shipped.
pub fn paper_shrunk(name: &str, population: u32, generations: u32) -> Result<String> {
    let path = examples_dir().join("paper.toml");
    let text = std::fs::read_to_string(&path).map_err(|source| Error::Io {
        what: format!("read {}", path.display()),
        source,
    })?;
    let mut seen = [false; 3];
    let mut in_transfers = false;
    let lines: Vec<String> = text
        .lines()
        .filter(|l| {
            let t = l.trim();
            if t.starts_with('[') {
                in_transfers = t == "[transfers]" || t.starts_with("[transfers.");
            }
            !in_transfers
        })
        .map(|l| {
            let key = l.split('=').next().unwrap_or("").trim();
            match key {
                "name" if !seen[0] => {
                    seen[0] = true;
                    format!("name = \"{name}\"")
                }
                "population_size" => {
                    seen[1] = true;
                    format!("population_size = {population}")
                }
                "generations" => {
                    seen[2] = true;
                    format!("generations = {generations}")
                }
                _ => l.to_string(),
            }
        })
        .collect();
    if seen != [true; 3] {
        return Err(Error::Process(format!(
            "{} no longer has top-level name, population_size and generations lines",
            path.display()
        )));
    }
    Ok(lines.join("\n") + "\n")
}

/// A wing campaign from `paper_shrunk` whose simulations are `factor` times longer
/// (more warm-up and measured cycles), to keep workers busy for a while.
pub fn paper_slow(name: &str, population: u32, generations: u32, factor: u32) -> Result<String> {
    let text = paper_shrunk(name, population, generations)?;
    Ok(text
        .lines()
        .map(|l| match l.split('=').next().unwrap_or("").trim() {
            "warmup_cycles" => format!("warmup_cycles = {}", 5 * factor),
            "cycles" => format!("cycles = {}", 5 * factor),
            _ => l.to_string(),
        })
        .collect::<Vec<_>>()
        .join("\n")
        + "\n")
}
