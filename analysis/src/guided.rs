//! A guided campaign's rounds for the report: what each round built and why, what the
//! rig measured against what the surrogate predicted, and how the surrogate's
//! leave-one-out error moved as it learnt.

use serde::Serialize;
use store::{GuidedRound, PickStatus};

use crate::campaign::grams_of_newtons;

/// One pick as the report shows it.
#[derive(Debug, Clone, Serialize)]
pub struct PickReport {
    /// Its label (`R<round>.<pick>`).
    pub label: String,
    /// Generation and index of the design.
    pub generation: u32,
    /// Its index.
    pub index: u32,
    /// B.
    pub blades: Option<u64>,
    /// C_MS.
    pub c_ms: Option<f64>,
    /// L_S, g.
    pub sim_lift_g: f64,
    /// The surrogate's L_R when picked, g.
    pub predicted_real_lift_g: f64,
    /// Its sd, g.
    pub predicted_sd_g: f64,
    /// Measured L_R, g.
    pub real_lift_g: Option<f64>,
    /// Where it ended (`measured`, `failed`, ...).
    pub status: String,
    /// Why it was picked.
    pub why: String,
    /// Why it was not measured, if it was not.
    pub reason: Option<String>,
}

/// One round as the report shows it.
#[derive(Debug, Clone, Serialize)]
pub struct RoundReport {
    /// Its number, from 1.
    pub round: u32,
    /// The generation it followed.
    pub after_generation: u32,
    /// Whether its surrogate was fitted.
    pub fitted: bool,
    /// Measured designs the surrogate fitted after it had.
    pub observations: Option<usize>,
    /// Its exclusion regions.
    pub exclusion_regions: Option<usize>,
    /// Leave-one-out RMSE of L_R after it, g.
    pub loo_rmse_g: Option<f64>,
    /// The picks.
    pub picks: Vec<PickReport>,
}

/// The rounds of `rows` for the report.
pub fn rounds(rows: &[GuidedRound]) -> Vec<RoundReport> {
    rows.iter()
        .map(|r| {
            let count = |key: &str| {
                r.surrogate
                    .as_ref()
                    .and_then(|s| s.get(key))
                    .and_then(serde_json::Value::as_array)
                    .map(Vec::len)
            };
            RoundReport {
                round: r.round + 1,
                after_generation: r.after_generation,
                fitted: r.surrogate.is_some(),
                observations: count("observations"),
                exclusion_regions: count("regions"),
                loo_rmse_g: r.loo_rmse_n.map(grams_of_newtons),
                picks: r.picks.iter().map(pick_report).collect(),
            }
        })
        .collect()
}

fn pick_report(p: &store::GuidedPick) -> PickReport {
    let d = &p.new.descriptor;
    PickReport {
        label: p.new.label.clone(),
        generation: p.new.generation,
        index: p.new.index,
        blades: d.get("blades").and_then(serde_json::Value::as_u64),
        c_ms: d.get("c_ms").and_then(serde_json::Value::as_f64),
        sim_lift_g: grams_of_newtons(p.new.sim_lift_n),
        predicted_real_lift_g: grams_of_newtons(p.new.predicted_real_lift_n),
        predicted_sd_g: grams_of_newtons(p.new.predicted_sd_n),
        real_lift_g: p.real_lift_n.map(grams_of_newtons),
        status: p.status.as_str().to_string(),
        why: p.new.why.clone(),
        reason: p.reason.clone(),
    }
}

/// The report's section: a table per round and one line on the surrogate after it.
pub fn markdown(rounds: &[RoundReport]) -> String {
    let mut s = String::new();
    for r in rounds {
        s.push_str(&format!(
            "### Round {} (after generation {})\n\n",
            r.round, r.after_generation
        ));
        s.push_str(
            "| pick | design | B | C_MS | L_S (g) | predicted L_R (g) | measured L_R (g) | outcome |\n\
             | --- | --- | ---: | ---: | ---: | ---: | ---: | --- |\n",
        );
        for p in &r.picks {
            s.push_str(&format!(
                "| {} | {}/{} | {} | {} | {:.2} | {:.2} ± {:.2} | {} | {} |\n",
                p.label,
                p.generation,
                p.index,
                p.blades.map_or("–".into(), |b| b.to_string()),
                p.c_ms.map_or("–".into(), |c| format!("{c:.3}")),
                p.sim_lift_g,
                p.predicted_real_lift_g,
                p.predicted_sd_g,
                p.real_lift_g.map_or("–".into(), |l| format!("{l:.2}")),
                match (&p.reason, p.status.as_str()) {
                    (Some(why), st) if st != PickStatus::Measured.as_str() =>
                        format!("{st}: {why}"),
                    (_, st) => st.to_string(),
                }
            ));
        }
        s.push('\n');
        match (r.fitted, r.observations, r.exclusion_regions) {
            (true, Some(n), Some(k)) => s.push_str(&format!(
                "After it the surrogate had {n} measured designs and {k} exclusion regions; its \
                 leave-one-out error of L_R is {}.\n\n",
                r.loo_rmse_g
                    .map_or("not defined yet".into(), |e| format!("{e:.2} g RMSE"))
            )),
            _ => s.push_str("Its surrogate is not fitted yet (the round is in progress).\n\n"),
        }
        if let Some(p) = r.picks.first() {
            s.push_str(&format!("Why {} was picked: {}.\n\n", p.label, p.why));
        }
    }
    s
}
