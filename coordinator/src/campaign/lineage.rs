//! Extensions and forks: new campaigns that continue from a stored generation of another.
//!
//! # How a derived campaign is stored
//!
//! Both are a **new campaign row** (the parent is never changed) whose store starts as a
//! copy of the parent's generations `0..=G` — individuals, evaluations, fronts and
//! engine states — with the engine state after G replaced by the engine under the new
//! campaign's settings, and a `campaign_lineage` row saying where it came from
//! ([`store::Lineage`]). Resuming it is then the ordinary resume of a campaign
//! ([`super::driver`]): it continues at generation G + 1, and every view and tool
//! reads it as a campaign of its own, its history included. A new row rather than an
//! update of the parent keeps what was submitted and measured (the parent's config,
//! its front, transfers referring to it) as it was, and an extension can be forked or
//! extended again.
//!
//! * **extend** (`ExtendCampaign`): G is the parent's last generation and the config
//!   is the parent's with `nsga.generations` raised by N. The engine's random streams
//!   depend only on (seed, generation), and the generation count only says when to
//!   stop, so the extension ends with the front of a campaign asked for the raised
//!   count from the start, bit for bit.
//! * **fork** (`ForkCampaign`): any completed G, and a config that may change the
//!   seed, the operators' settings, the generation count, the name, limits and
//!   transfers. The problem, the simulator version and the population size must stay
//!   (the copied population was evaluated under them). With the config unchanged, the
//!   fork ends with the parent's front.
//!
//! The engine state after G is rebuilt from the newest stored state at or before G
//! (stored every [`super::driver::ENGINE_STATE_EVERY`] generations) by replaying the
//! generations after it from their stored evaluations, as a resume does.

use eval::{CampaignConfig, Evaluator};
use nsga::{Engine, EngineState, Key};
use store::{CampaignId, CampaignRow, CampaignStatus, Lineage, LineageKind, NewCampaign, Store};

use super::driver::stored_outcome;
use crate::config::ServerLimits;
use crate::{Error, Result};

/// Store an extension of the finished campaign `parent` by `generations` more
/// generations (see the module docs), held to `limits`; its id.
pub async fn extend(
    store: &Store,
    limits: &ServerLimits,
    parent: CampaignId,
    generations: u32,
) -> Result<CampaignId> {
    if generations == 0 {
        return Err(Error::invalid("generations", "must be at least 1"));
    }
    let row = store.get_campaign(parent).await?;
    if row.status != CampaignStatus::Completed {
        return Err(Error::Precondition {
            reason: format!(
                "campaign {parent} is {}; only a finished campaign can be extended \
                 (fork it from a completed generation instead)",
                row.status.as_str()
            ),
        });
    }
    let config = CampaignConfig::from_toml(&row.config_toml)?;
    let total = config
        .nsga
        .generations
        .checked_add(u64::from(generations))
        .ok_or_else(|| Error::invalid("generations", "the total overflows"))?;
    let last = to_u32(config.nsga.generations - 1)?;
    let text =
        eval::overrides::apply_strs(&row.config_toml, &[format!("nsga.generations={total}")])?;
    derive(store, limits, &row, last, &text, LineageKind::Extend).await
}

/// Store a fork of `parent` from its completed generation `from_generation`, with
/// `config_toml` (the parent's if `None`) and the `key=value` overrides `sets` (see
/// the module docs), held to `limits`; its id.
pub async fn fork(
    store: &Store,
    limits: &ServerLimits,
    parent: CampaignId,
    from_generation: u32,
    config_toml: Option<&str>,
    sets: &[String],
) -> Result<CampaignId> {
    let row = store.get_campaign(parent).await?;
    let base = config_toml.unwrap_or(&row.config_toml);
    let text = if sets.is_empty() {
        base.to_string()
    } else {
        eval::overrides::apply_strs(base, sets)?
    };
    let text = super::profile::resolve_profile(store, &text).await?;
    if !store.generation_completed(parent, from_generation).await? {
        return Err(Error::Precondition {
            reason: format!("campaign {parent} has not completed generation {from_generation}"),
        });
    }
    derive(
        store,
        limits,
        &row,
        from_generation,
        &text,
        LineageKind::Fork,
    )
    .await
}

/// Check that `config_toml` can continue `parent` after generation `through` (and is
/// within `limits`), rebuild
/// the engine there under its settings, and store the derived campaign.
async fn derive(
    store: &Store,
    limits: &ServerLimits,
    parent: &CampaignRow,
    through: u32,
    config_toml: &str,
    kind: LineageKind,
) -> Result<CampaignId> {
    let parent_config = CampaignConfig::from_toml(&parent.config_toml)?;
    let config = CampaignConfig::from_toml(config_toml)?;
    limits.check_campaign(config.nsga.population_size as u64, config.nsga.generations)?;
    let evaluator = Evaluator::new(&config)?;
    check_continuable(parent, &parent_config, &config, &evaluator, through)?;
    let mut state = state_after(store, parent, &parent_config, through).await?;
    state.config = config.nsga.clone();
    state.seed = config.seed;
    // Validates the state under the new settings before anything is stored.
    Engine::from_state(state.clone())?;
    let engine_state = serde_json::to_value(&state)
        .map_err(|e| Error::invalid("engine state", format!("cannot be serialised: {e}")))?;
    let config_json = serde_json::to_value(&config)
        .map_err(|e| Error::invalid("campaign config", format!("cannot be serialised: {e}")))?;
    let campaign = NewCampaign {
        name: config.name.clone(),
        config_toml: config_toml.to_string(),
        config_json,
        seed: config.seed,
        sim_version: evaluator.sim_version(),
    };
    let lineage = Lineage {
        parent: parent.id,
        parent_generation: through,
        kind,
    };
    Ok(store
        .create_derived_campaign(&campaign, &lineage, &engine_state)
        .await?)
}

/// What a derived campaign may not change, and that it must have generations left.
fn check_continuable(
    parent: &CampaignRow,
    parent_config: &CampaignConfig,
    config: &CampaignConfig,
    evaluator: &Evaluator,
    through: u32,
) -> Result<()> {
    let same_problem = serde_json::to_value(&parent_config.problem).ok()
        == serde_json::to_value(&config.problem).ok();
    if !same_problem {
        return Err(Error::invalid(
            "problem",
            format!(
                "differs from campaign {}'s: its population was evaluated on that problem, \
                 so a derived campaign keeps it (submit a new campaign instead)",
                parent.id
            ),
        ));
    }
    if evaluator.sim_version() != parent.sim_version {
        return Err(Error::invalid(
            "problem",
            format!(
                "evaluates with simulator {}, campaign {} with {}: a derived campaign keeps \
                 its parent's simulator",
                evaluator.sim_version(),
                parent.id,
                parent.sim_version
            ),
        ));
    }
    if config.nsga.population_size != parent_config.nsga.population_size {
        return Err(Error::invalid(
            "nsga.population_size",
            format!(
                "is {}, campaign {}'s population has {}: a derived campaign keeps its size",
                config.nsga.population_size, parent.id, parent_config.nsga.population_size
            ),
        ));
    }
    let next = u64::from(through) + 1;
    if config.nsga.generations <= next {
        return Err(Error::invalid(
            "nsga.generations",
            format!(
                "is {}, so nothing would run after generation {through}: it must be more than {next}",
                config.nsga.generations
            ),
        ));
    }
    Ok(())
}

/// The engine state of `parent` after generation `through`: the newest stored state at
/// or before it, with the generations after it replayed from their stored evaluations.
async fn state_after(
    store: &Store,
    parent: &CampaignRow,
    parent_config: &CampaignConfig,
    through: u32,
) -> Result<EngineState> {
    let mut state = match store.engine_state_through(parent.id, through).await? {
        Some((_, v)) => serde_json::from_value::<EngineState>(v).map_err(|e| {
            Error::invalid("stored engine state", format!("cannot be read back: {e}"))
        })?,
        None => {
            let evaluator = Evaluator::new(parent_config)?;
            Engine::new(
                evaluator.spec(),
                parent_config.nsga.clone(),
                parent_config.seed,
            )?
            .state()
            .clone()
        }
    };
    // The generation count only says when to stop; the replay must reach `through`.
    state.config.generations = state.config.generations.max(u64::from(through) + 1);
    let mut engine = Engine::from_state(state)?;
    while engine.generation() <= u64::from(through) {
        replay_generation(store, parent.id, &mut engine).await?;
    }
    Ok(engine.state().clone())
}

/// Ask `engine` for its generation and tell it the stored evaluations of `campaign`.
async fn replay_generation(store: &Store, campaign: CampaignId, engine: &mut Engine) -> Result<()> {
    let generation = engine.generation();
    let batch = engine.ask().ok_or_else(|| Error::Internal {
        reason: format!("the replay of campaign {campaign} ended before generation {generation}"),
    })?;
    let stored = store
        .evaluations_for_generation(campaign, to_u32(generation)?)
        .await?;
    if stored.len() != batch.designs.len() {
        return Err(Error::Precondition {
            reason: format!(
                "campaign {campaign}'s generation {generation} holds {} of its {} evaluations",
                stored.len(),
                batch.designs.len()
            ),
        });
    }
    for s in &stored {
        engine.tell(
            Key::new(generation, s.row.key.index),
            stored_outcome(&s.row),
        )?;
    }
    Ok(())
}

fn to_u32(g: u64) -> Result<u32> {
    u32::try_from(g).map_err(|_| Error::invalid("generation", format!("{g} exceeds u32")))
}
