//! A design evaluated by a worker (the wire task the coordinator builds, run by
//! `eval::wire::evaluate_job`, read back by the campaign's evaluator) gives the
//! same objectives, bit for bit, as the in-process evaluator: the property that makes
//! farm and in-process campaigns end with the same front.

use eval::{CampaignConfig, Evaluator};
use flapfarm_proto::v1;
use nsga::Outcome;
use rand::{RngExt, SeedableRng};

fn config() -> CampaignConfig {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../examples/paper.toml"
    ))
    .expect("examples/paper.toml");
    CampaignConfig::from_toml(&text).expect("a valid config")
}

fn objective_bits(o: &Outcome) -> Option<Vec<u64>> {
    match o {
        Outcome::Evaluated { objectives, .. } => {
            Some(objectives.iter().map(|v| v.to_bits()).collect())
        }
        Outcome::Failed { .. } => None,
    }
}

#[test]
fn worker_and_in_process_evaluations_are_bit_identical() {
    let config = config();
    let ev = Evaluator::new(&config).unwrap();
    let spec = ev.spec();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let mut evaluated = 0;
    for i in 0..12u32 {
        let genes: Vec<f64> = spec
            .vars
            .iter()
            .map(|v| {
                let x = v.lo + rng.random::<f64>() * (v.hi - v.lo);
                if v.integer { x.round() } else { x }
            })
            .collect();
        let local = ev.evaluate(&genes);
        let job = v1::Job {
            key: Some(v1::JobKey {
                campaign_id: 1,
                generation: 0,
                index: i,
            }),
            attempt: 1,
            sim_version: ev.sim_version(),
            task: Some(ev.task(&genes).expect("the design can be built")),
        };
        let result = eval::wire::evaluate_job(&job);
        let design = eval::wire::job_design(&job);
        let remote = ev
            .from_result(&result, design.as_ref())
            .expect("a well-formed result");
        assert_eq!(
            objective_bits(&local.outcome),
            objective_bits(&remote.outcome),
            "design {i}"
        );
        assert_eq!(
            local.lift_mean_n.map(f64::to_bits),
            remote.lift_mean_n.map(f64::to_bits)
        );
        assert_eq!(
            local.peak_twist_rad.map(f64::to_bits),
            remote.peak_twist_rad.map(f64::to_bits)
        );
        if objective_bits(&local.outcome).is_some() {
            evaluated += 1;
        }
    }
    assert!(
        evaluated >= 6,
        "most random designs simulate ({evaluated}/12)"
    );
}
