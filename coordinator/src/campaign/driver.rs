//! One campaign's generation loop over the store, whatever evaluates the designs.
//!
//! The [`CampaignDriver`] owns a campaign's NSGA-II engine and does everything of a generation
//! except the evaluations themselves: it asks the engine for the generation's
//! genotypes, records them as individuals (with their expressed wing), tells the engine
//! what the store already holds for them (a resume) or what the evaluation cache knows,
//! and hands back the designs left to evaluate. Whoever evaluates them — threads of this
//! process ([`super::runner`]) or the farm's workers ([`crate::farm`]) — stores each
//! result first and then [`CampaignDriver::tell`]s it; when every design is told,
//! [`CampaignDriver::end_generation`] stores the front and its hypervolume in one transaction,
//! with the engine state (enough to resume) every [`ENGINE_STATE_EVERY`] generations.
//!
//! # Deferred writes
//!
//! With [`CampaignDriver::defer_writes`] (the farm) the generation bookkeeping goes through
//! the store's ordered [`Writer`] without being awaited, so the next generation's jobs
//! go out while the store works: a generation after the last one recorded when the
//! driver was opened has its individuals queued (they are surely new: only this driver
//! asks for them), and a generation's summary is queued right after the next
//! generation's cache lookup. The writer keeps the order, so no evaluation is stored
//! before its individual and no summary before its evaluations; a coordinator killed in
//! between resumes and completes the generation from the stored evaluations, without
//! simulating anything again. The caller awaits the [`Ack`]s ([`CampaignDriver::take_acks`])
//! to learn of a failed write; [`CampaignDriver::finish`] awaits everything first.
//!
//! # Identity and resuming
//!
//! A campaign is identified by its name, its exact config text and its simulator
//! version ([`CampaignDriver::open`]). The engine is rebuilt from the newest stored state; the
//! generations after it are replayed (asked again, and told their stored evaluations)
//! and the generation in progress is completed from the evaluations already stored, so
//! a resumed campaign ends with exactly the front an uninterrupted one would have (the
//! engine's random streams depend only on (seed, generation)), and the store holds
//! exactly one evaluation per job key.
//!
//! # The evaluation cache
//!
//! An individual's `genotype_hash` hashes its genes *and* the problem they are
//! expressed in (the morphospace, or the test problem), so two individuals with equal
//! hashes under the same simulator version are the same design simulated the same way.
//! Before a generation is dispatched, every design is looked up (one query for the whole
//! generation); a hit is stored as this job's evaluation, copied from the earlier one
//! (its diagnostics say where from), and never simulated again. NSGA-II makes such
//! clones all the time: offspring that neither crossover nor mutation changed.

use std::collections::HashMap;
use std::sync::Arc;
use std::time::Instant;

use serde_json::{Value, json};

use super::guide::{self, Guide};
use crate::{Error, Result};
use eval::{CampaignConfig, Evaluation, Evaluator, ProblemConfig};
use nsga::indicators::hypervolume;
use nsga::{Batch, Engine, EngineState, Individual, Key, Outcome, Sense};
use store::writer::{Ack, Finish, Writer};
use store::{
    CampaignId, CampaignRow, CampaignStatus, EvalStatus, EvaluationRow, FrontMember,
    GenerationSummary, IndividualRow, JobKey, NewCampaign, Store, StoredEvaluation, WorkerId,
};
use transferability::surrogate::Surrogate;

mod revise;

/// The engine state is stored with every this many generations (and the last one); a
/// resume replays the generations after the newest stored state from their stored
/// evaluations. At population 1,000 the state is ~680 KB of JSON: serialising and
/// writing that with every generation is a sizeable share of a cheap problem's campaign
/// time, while a replayed generation costs only its engine work (its evaluations are
/// stored).
pub const ENGINE_STATE_EVERY: u32 = 10;

/// Progress after one generation, for a progress bar or a watch stream.
#[derive(Debug, Clone, PartialEq)]
pub struct Progress {
    /// The campaign.
    pub campaign: CampaignId,
    /// The generation just completed.
    pub generation: u64,
    /// Generations in the run (the initial population is generation 0).
    pub generations_total: u64,
    /// Evaluations in the campaign so far (cached and resumed ones included).
    pub evaluations: u64,
    /// Evaluations computed in this process's lifetime of the campaign.
    pub evaluations_computed: u64,
    /// Evaluations per second over the last generation (computed ones).
    pub evaluations_per_s: f64,
    /// Hypervolume of the front.
    pub hypervolume: f64,
    /// Best objective 0 on the front (the mean lift, N, for wing campaigns).
    pub best_first_objective: Option<f64>,
}

/// A member of the final front, with its key.
#[derive(Debug, Clone, PartialEq)]
pub struct FrontEntry {
    /// Generation and index of the individual.
    pub member: FrontMember,
    /// The individual.
    pub individual: Individual,
}

/// The end of a run.
#[derive(Debug, Clone)]
pub struct RunSummary {
    /// The campaign's id in the store.
    pub campaign: CampaignId,
    /// True if this run resumed a stored campaign.
    pub resumed: bool,
    /// Objective names in order.
    pub objective_names: Vec<String>,
    /// The final non-dominated front.
    pub front: Vec<FrontEntry>,
    /// Its hypervolume.
    pub hypervolume: f64,
    /// Evaluations in the campaign (the initial population counted).
    pub evaluations: u64,
    /// Evaluations computed by this process.
    pub evaluations_computed: u64,
}

/// A design left to evaluate in the generation in progress.
#[derive(Debug, Clone, PartialEq)]
pub struct Pending {
    /// Its key.
    pub key: Key,
    /// Its genes.
    pub genes: Vec<f64>,
    /// Its expressed wing (wing campaigns whose genotype could be expressed).
    pub wing: Option<wing::model::Wing>,
    /// The cached result its evaluation must reproduce before that result is reused
    /// (with [`CampaignDriver::verify_cache`]).
    pub verifies: Option<CachedResult>,
}

/// A cached result not yet verified, reused only once a worker other than the one that
/// computed it gives the same bits.
#[derive(Debug, Clone, PartialEq)]
pub struct CachedResult {
    /// The stored evaluation's job key.
    pub from: JobKey,
    /// The worker that computed it.
    pub worker: WorkerId,
    /// Its result.
    pub evaluation: Evaluation,
}

struct Open {
    generation: u32,
    started: Instant,
    computed_before: u64,
    remaining: usize,
}

/// A campaign's generation loop; see the module docs.
pub struct CampaignDriver {
    store: Store,
    campaign: CampaignId,
    resumed: bool,
    config: CampaignConfig,
    evaluator: Arc<Evaluator>,
    senses: Vec<Sense>,
    reference: Vec<f64>,
    sim_version: String,
    problem_hash: u64,
    engine: Engine,
    keys: HashMap<Vec<u64>, FrontMember>,
    computed: u64,
    hypervolume: f64,
    open: Option<Open>,
    /// Deferred writes ([`CampaignDriver::defer_writes`]); `None`: every write is awaited.
    writer: Option<Writer>,
    /// The newest generation with anything recorded when the driver was opened: up to
    /// it a generation is replayed from the store, after it nothing can be stored yet.
    recorded_through: Option<u32>,
    /// The last ended generation's summary, not sent to the store yet.
    unsaved: Option<(u32, GenerationSummary)>,
    /// Deferred writes not yet handed to the caller ([`CampaignDriver::take_acks`]).
    acks: Vec<Ack>,
    /// A guided campaign's surrogates ([`super::guide`]); `None` for an open-loop one.
    guide: Option<Guide>,
    /// Reuse a cached result only once verified ([`CampaignDriver::verify_cache`]).
    verify_cache: bool,
}

impl CampaignDriver {
    /// Find the campaign with this name, config text and simulator version in the store
    /// (resuming it; a completed one resumes to its end; one the database failed resumes
    /// too) or create it. Extensions and forks are never found.
    /// A profile named by id (`[problem.sim] profile = ID`) is looked up first
    /// ([`super::profile`]), so the campaign found or created carries its parameters.
    pub async fn open(store: &Store, config_toml: &str) -> Result<CampaignDriver> {
        let resolved = super::profile::resolve_profile(store, config_toml).await?;
        let config_toml = resolved.as_str();
        let config = CampaignConfig::from_toml(config_toml)?;
        let evaluator = Evaluator::new(&config)?;
        let sim_version = evaluator.sim_version();
        for c in store.list_campaigns().await? {
            if c.name == config.name
                && c.config_toml == config_toml
                && c.sim_version == sim_version
                && crate::farm::is_resumable_or_done(&c)
                // An extension or a fork carries another campaign's history: a config
                // run from scratch is not it (see `super::lineage`).
                && store.campaign_lineage(c.id).await?.is_none()
            {
                return CampaignDriver::resume(store, &c).await;
            }
        }
        let id = CampaignDriver::create(store, config_toml).await?;
        let row = store.get_campaign(id).await?;
        let mut d = CampaignDriver::resume(store, &row).await?;
        d.resumed = false;
        Ok(d)
    }

    /// Validate a config and store it as a new campaign (status pending), its profile
    /// looked up ([`super::profile`]); its id.
    pub async fn create(store: &Store, config_toml: &str) -> Result<CampaignId> {
        let resolved = super::profile::resolve_profile(store, config_toml).await?;
        let config_toml = resolved.as_str();
        let config = CampaignConfig::from_toml(config_toml)?;
        let evaluator = Evaluator::new(&config)?;
        let config_json = serde_json::to_value(&config)
            .map_err(|e| Error::invalid("campaign config", format!("cannot be serialised: {e}")))?;
        Ok(store
            .create_campaign(&NewCampaign {
                name: config.name.clone(),
                config_toml: config_toml.to_string(),
                config_json,
                seed: config.seed,
                sim_version: evaluator.sim_version(),
            })
            .await?)
    }

    /// Pick up a stored campaign where its newest stored state left it.
    pub async fn resume(store: &Store, row: &CampaignRow) -> Result<CampaignDriver> {
        let config = CampaignConfig::from_toml(&row.config_toml)?;
        let evaluator = Evaluator::new(&config)?;
        let sim_version = evaluator.sim_version();
        if sim_version != row.sim_version {
            return Err(Error::Precondition {
                reason: format!(
                    "campaign {} was run with simulator {}, this coordinator has {}; \
                     resume it with that flapfarm version",
                    row.id, row.sim_version, sim_version
                ),
            });
        }
        let guide = if config.transferability.is_some() {
            Guide::load(&config, &store.guided_rounds(row.id).await?)?
        } else {
            None
        };
        let mut spec = evaluator.spec();
        if guide.is_some() {
            spec.constraints += 1;
        }
        let engine = match store.latest_engine_state(row.id).await? {
            Some((_, state)) => {
                let state: EngineState = serde_json::from_value(state).map_err(|e| {
                    Error::invalid("stored engine state", format!("cannot be read back: {e}"))
                })?;
                Engine::from_state(state)?
            }
            None => Engine::new(spec.clone(), config.nsga.clone(), config.seed)?,
        };
        let reference = reference_point(&config, &evaluator);
        let mut keys: HashMap<Vec<u64>, FrontMember> = HashMap::new();
        for g in 0..engine.generation() {
            let generation = to_u32(g)?;
            for ind in store.individuals_for_generation(row.id, generation).await? {
                if let Some(genes) = genes_of(&ind.genotype) {
                    keys.entry(bits(&genes)).or_insert(FrontMember {
                        generation,
                        index: ind.index,
                    });
                }
            }
        }
        let mut d = CampaignDriver {
            store: store.clone(),
            campaign: row.id,
            resumed: true,
            problem_hash: problem_hash(&config),
            senses: spec.objectives.clone(),
            reference,
            sim_version,
            config,
            evaluator: Arc::new(evaluator),
            engine,
            keys,
            computed: 0,
            hypervolume: 0.0,
            open: None,
            writer: None,
            recorded_through: store.last_recorded_generation(row.id).await?,
            unsaved: None,
            acks: Vec::new(),
            guide,
            verify_cache: false,
        };
        // A stored state is taken before the round that may follow its generation.
        if let Some(g) = d.engine.generation().checked_sub(1) {
            d.reconstrain_after(to_u32(g)?)?;
        }
        d.hypervolume = d.front_hypervolume()?;
        Ok(d)
    }

    /// The campaign's id.
    pub fn campaign(&self) -> CampaignId {
        self.campaign
    }

    /// The campaign's config.
    pub fn config(&self) -> &CampaignConfig {
        &self.config
    }

    /// The campaign's evaluator (shared with whoever evaluates).
    pub fn evaluator(&self) -> &Arc<Evaluator> {
        &self.evaluator
    }

    /// The simulator version every evaluation of this campaign carries.
    pub fn sim_version(&self) -> &str {
        &self.sim_version
    }

    /// Has every generation completed?
    pub fn is_finished(&self) -> bool {
        self.engine.is_finished()
    }

    /// Generations completed so far.
    pub fn generations_done(&self) -> u64 {
        self.engine.generation()
    }

    /// Hypervolume of the current front.
    pub fn hypervolume(&self) -> f64 {
        self.hypervolume
    }

    /// Send the generation bookkeeping through `writer` without awaiting it (see the
    /// module docs); the caller awaits [`CampaignDriver::take_acks`].
    pub fn defer_writes(&mut self, writer: Writer) {
        self.writer = Some(writer);
    }

    /// Reuse a cached result computed by a worker only once it is verified: an
    /// unverified one is computed again, as a job that must give the same bits
    /// ([`Pending::verifies`]; the farm's checks).
    pub fn verify_cache(&mut self, on: bool) {
        self.verify_cache = on;
    }

    /// The deferred writes queued since the last call, oldest first: await each (in
    /// order) to learn that it was committed, or why not.
    pub fn take_acks(&mut self) -> Vec<Ack> {
        std::mem::take(&mut self.acks)
    }

    /// Store (or queue, with deferred writes) the last ended generation's summary.
    async fn save_summary(&mut self) -> Result<()> {
        let Some((generation, summary)) = self.unsaved.take() else {
            return Ok(());
        };
        match &self.writer {
            Some(w) => {
                let ack = w
                    .complete_generation(self.campaign, generation, summary)
                    .await?;
                self.acks.push(ack);
                Ok(())
            }
            None => Ok(self
                .store
                .complete_generation(self.campaign, generation, &summary)
                .await?),
        }
    }

    /// Start the next generation: record its individuals, tell what the store and the
    /// cache already know, and return the designs left to evaluate (possibly none).
    /// `None` when the campaign is finished.
    ///
    /// Each step is a `debug` span of its own, for the time a generation boundary takes.
    #[tracing::instrument(
        level = "debug",
        skip_all,
        fields(campaign = %self.campaign, generation = tracing::field::Empty)
    )]
    pub async fn begin_generation(&mut self) -> Result<Option<Vec<Pending>>> {
        if self.open.is_some() {
            return Err(Error::invalid(
                "generation",
                "the previous generation is still open",
            ));
        }
        let Some(batch) = self.engine.ask() else {
            self.save_summary().await?;
            return Ok(None);
        };
        let generation = to_u32(batch.generation)?;
        tracing::Span::current().record("generation", generation);
        let deferred = self.defers(generation);
        let ExpressedGeneration {
            mut rows,
            wings,
            cache_hits,
        } = self.express(&batch, deferred).await?;
        let inserted = if deferred {
            rows.len() as u64
        } else {
            self.insert_individuals(generation, &mut rows, &wings)
                .await?
        };
        self.remember_keys(&batch, generation);
        let mut done = vec![false; batch.designs.len()];
        // An evaluation references its individual, so when every individual was new
        // there is nothing stored to look for.
        if inserted != rows.len() as u64 {
            self.tell_stored(generation, &mut done).await?;
        }
        let hits = match cache_hits {
            Some(hits) => hits,
            None => self.look_up_cache(&rows, &done).await?,
        };
        let (copies, mut verifies) = self.cache_copies(generation, &rows, &wings, &hits, &mut done);
        if deferred {
            self.queue_individuals(generation, rows, &wings).await?;
        }
        self.store_cache_copies(generation, copies, deferred)
            .await?;
        let todo: Vec<Pending> = batch
            .designs
            .into_iter()
            .zip(wings)
            .filter(|((k, _), _)| !done[k.index as usize])
            .map(|((key, genes), wing)| Pending {
                verifies: verifies.remove(&key.index),
                key,
                genes,
                wing,
            })
            .collect();
        self.open = Some(Open {
            generation,
            started: Instant::now(),
            computed_before: self.computed,
            remaining: todo.len(),
        });
        Ok(Some(todo))
    }

    /// Are generation `generation`'s writes deferred? Nothing of a generation after the
    /// last one recorded when this driver was opened can be stored yet (only this driver
    /// records them), so its writes may queue behind its jobs. Up to that one, the
    /// generation is replayed: its individuals are there, and its stored results are
    /// told.
    fn defers(&self, generation: u32) -> bool {
        self.writer.is_some() && self.recorded_through.is_none_or(|t| generation > t)
    }

    /// Express every genotype of `batch` once, for its individual row and for its job,
    /// on blocking threads. With deferred writes nothing of this generation is stored,
    /// so every design is wanted from the cache: the store's thread runs that lookup
    /// meanwhile (both are on the critical path between two generations, when the
    /// workers wait).
    #[tracing::instrument(level = "debug", skip_all)]
    async fn express(&self, batch: &Batch, deferred: bool) -> Result<ExpressedGeneration> {
        let hashes: Vec<String> = batch
            .designs
            .iter()
            .map(|(_, genes)| design_hash(self.problem_hash, genes))
            .collect();
        let designs: Vec<Design> = batch
            .designs
            .iter()
            .zip(hashes.iter().cloned())
            .map(|((key, genes), hash)| (key.index, genes.clone(), hash))
            .collect();
        let expressing = express_all(self.evaluator.clone(), designs);
        if deferred {
            let (expressed, hits) = tokio::join!(
                expressing,
                self.store.cached_evaluations(&self.sim_version, &hashes)
            );
            let (rows, wings) = expressed?;
            Ok(ExpressedGeneration {
                rows,
                wings,
                cache_hits: Some(hits?),
            })
        } else {
            let (rows, wings) = expressing.await?;
            Ok(ExpressedGeneration {
                rows,
                wings,
                cache_hits: None,
            })
        }
    }

    /// Without deferred writes: store the last ended generation's summary, then this
    /// generation's individuals (with their wings' JSON). How many were new.
    #[tracing::instrument(level = "debug", skip_all)]
    async fn insert_individuals(
        &mut self,
        generation: u32,
        rows: &mut [IndividualRow],
        wings: &[Option<wing::model::Wing>],
    ) -> Result<u64> {
        self.save_summary().await?;
        wing_json(rows, wings);
        Ok(self
            .store
            .insert_generation_individuals(self.campaign, generation, rows)
            .await?)
    }

    /// Remember which individual each genotype of `batch` first was, for the fronts.
    fn remember_keys(&mut self, batch: &Batch, generation: u32) {
        for (key, genes) in &batch.designs {
            self.keys.entry(bits(genes)).or_insert(FrontMember {
                generation,
                index: key.index,
            });
        }
    }

    /// Tell the engine the results of this generation already stored (a resume
    /// mid-generation): they are told, not recomputed. Marks them in `done`.
    #[tracing::instrument(level = "debug", skip_all)]
    async fn tell_stored(&mut self, generation: u32, done: &mut [bool]) -> Result<()> {
        let stored = self
            .store
            .evaluations_for_generation(self.campaign, generation)
            .await?;
        for stored in stored {
            let idx = stored.row.key.index as usize;
            if idx < done.len() && !done[idx] {
                done[idx] = true;
                self.tell_engine(
                    Key::new(u64::from(generation), stored.row.key.index),
                    stored_outcome(&stored.row),
                )?;
            }
        }
        Ok(())
    }

    /// The evaluation cache's hits for the designs not `done`: designs evaluated before
    /// (in any campaign) under this simulator.
    #[tracing::instrument(level = "debug", skip_all)]
    async fn look_up_cache(
        &self,
        rows: &[IndividualRow],
        done: &[bool],
    ) -> Result<HashMap<String, StoredEvaluation>> {
        let wanted: Vec<String> = rows
            .iter()
            .filter(|r| !done[r.index as usize])
            .map(|r| r.genotype_hash.clone())
            .collect();
        Ok(self
            .store
            .cached_evaluations(&self.sim_version, &wanted)
            .await?)
    }

    /// This generation's evaluation rows copied from the cache's `hits`, for the designs
    /// not `done` (then marked in `done`). A hit is reused only if it passes the checks a
    /// fresh result gets against its design (`wings`, by index): one stored before
    /// results were checked, or altered in the store since, is simulated again instead.
    /// With [`CampaignDriver::verify_cache`], an unverified hit from a worker is not
    /// copied: it is returned, by index, as the result that design's job must reproduce.
    fn cache_copies(
        &self,
        generation: u32,
        rows: &[IndividualRow],
        wings: &[Option<wing::model::Wing>],
        hits: &HashMap<String, StoredEvaluation>,
        done: &mut [bool],
    ) -> (Vec<EvaluationRow>, HashMap<u32, CachedResult>) {
        let mut copies = Vec::new();
        let mut verifies = HashMap::new();
        for r in rows {
            let i = r.index as usize;
            if done[i] {
                continue;
            }
            if let Some(hit) = hits.get(&r.genotype_hash)
                && self.reusable(hit, wings.get(i).and_then(Option::as_ref))
            {
                if self.verify_cache
                    && !hit.is_trusted()
                    && let Some(worker) = hit.row.worker
                {
                    verifies.insert(
                        r.index,
                        CachedResult {
                            from: hit.row.key,
                            worker,
                            evaluation: stored_evaluation(&hit.row),
                        },
                    );
                    continue;
                }
                let mut row = hit.row.clone();
                let from = hit.row.key;
                row.key = JobKey {
                    campaign: self.campaign,
                    generation,
                    index: r.index,
                };
                // No worker ran it: the row says where it came from.
                row.worker = None;
                row.attempt = 1;
                row.wall_time_ms = 0.0;
                row.diagnostics = Some(
                    json!({
                        "cached_from": {
                            "campaign_id": from.campaign.0,
                            "generation": from.generation,
                            "index": from.index,
                        }
                    })
                    .into(),
                );
                copies.push(row);
                done[i] = true;
            }
        }
        (copies, verifies)
    }

    /// Whether the cache's `hit` for a design (expressed as `wing`) may be reused.
    fn reusable(&self, hit: &StoredEvaluation, wing: Option<&wing::model::Wing>) -> bool {
        let row = &hit.row;
        match self.evaluator.check_stored(&stored_evaluation(row), wing) {
            Ok(()) => true,
            Err(why) => {
                tracing::warn!(
                    campaign = %self.campaign,
                    cached = %row.key,
                    %why,
                    "a cached evaluation fails its checks; evaluating the design again"
                );
                false
            }
        }
    }

    /// With deferred writes, behind the cache lookup (the store's one connection was free
    /// for it): queue the previous summary, then these individuals, so that anything of
    /// this generation queued later lands after them.
    #[tracing::instrument(level = "debug", skip_all)]
    async fn queue_individuals(
        &mut self,
        generation: u32,
        rows: Vec<IndividualRow>,
        wings: &[Option<wing::model::Wing>],
    ) -> Result<()> {
        self.save_summary().await?;
        if let Some(w) = &self.writer {
            // The wings' JSON is made by the writer: the jobs need only the models.
            let models = wings.to_vec();
            let finish: Finish = Box::new(move |rows| wing_json(rows, &models));
            let ack = w
                .individuals(self.campaign, generation, rows, Some(finish))
                .await?;
            self.acks.push(ack);
        }
        Ok(())
    }

    /// Store (or, with deferred writes, queue) the evaluations copied from the cache, then
    /// tell them.
    #[tracing::instrument(level = "debug", skip_all, fields(copies = copies.len()))]
    async fn store_cache_copies(
        &mut self,
        generation: u32,
        copies: Vec<EvaluationRow>,
        deferred: bool,
    ) -> Result<()> {
        if copies.is_empty() {
            return Ok(());
        }
        match (&self.writer, deferred) {
            (Some(w), true) => w.write(copies.clone()).await?,
            _ => {
                self.store.ingest_evaluations(&copies).await?;
            }
        }
        for row in &copies {
            self.tell_engine(
                Key::new(u64::from(generation), row.key.index),
                stored_outcome(row),
            )?;
        }
        Ok(())
    }

    /// The store row of an evaluation of the open generation (store it, then
    /// [`tell`](Self::tell) it).
    pub fn evaluation_row(
        &self,
        key: Key,
        ev: &Evaluation,
        worker: Option<WorkerId>,
        attempt: u32,
    ) -> Result<EvaluationRow> {
        evaluation_row(
            self.campaign,
            to_u32(key.generation)?,
            key.index,
            ev,
            &self.sim_version,
            worker,
            attempt,
        )
    }

    /// Tell the engine the (already stored) outcome of a design of the open generation.
    pub fn tell(&mut self, key: Key, outcome: Outcome) -> Result<()> {
        if self.open.is_none() {
            return Err(Error::invalid("generation", "no generation is open"));
        }
        self.tell_engine(key, outcome)?;
        if let Some(open) = self.open.as_mut() {
            open.remaining = open.remaining.saturating_sub(1);
        }
        self.computed += 1;
        Ok(())
    }

    /// Designs of the open generation not told yet.
    pub fn remaining(&self) -> usize {
        self.open.as_ref().map_or(0, |o| o.remaining)
    }

    /// Close the open generation (every design told): store the front and its
    /// hypervolume, and every [`ENGINE_STATE_EVERY`] generations the engine state, in one
    /// transaction (with deferred writes: queue them behind the next generation's cache
    /// lookup).
    pub async fn end_generation(&mut self) -> Result<Progress> {
        let open = self
            .open
            .take()
            .ok_or_else(|| Error::invalid("generation", "no generation is open"))?;
        self.hypervolume = self.front_hypervolume()?;
        let front: Vec<FrontMember> = self
            .engine
            .front()
            .iter()
            .filter_map(|ind| self.keys.get(&bits(&ind.genes)).copied())
            .collect();
        let state = if open.generation % ENGINE_STATE_EVERY == 0 || self.engine.is_finished() {
            Some(serde_json::to_value(self.engine.state()).map_err(|e| {
                Error::invalid("engine state", format!("cannot be serialised: {e}"))
            })?)
        } else {
            None
        };
        self.unsaved = Some((
            open.generation,
            GenerationSummary {
                engine_state: state,
                hypervolume: Some(self.hypervolume),
                igd: None,
                front,
            },
        ));
        if self.writer.is_none() {
            self.save_summary().await?;
        }
        // Only the surviving population can be on a later front: forget the rest, so
        // memory stays O(population) however long the campaign runs.
        let alive: std::collections::HashSet<Vec<u64>> = self
            .engine
            .population()
            .iter()
            .map(|i| bits(&i.genes))
            .collect();
        self.keys.retain(|k, _| alive.contains(k));
        self.reconstrain_after(open.generation)?;
        let secs = open.started.elapsed().as_secs_f64();
        let n = self.computed - open.computed_before;
        Ok(Progress {
            campaign: self.campaign,
            generation: u64::from(open.generation),
            generations_total: self.config.nsga.generations,
            evaluations: self.engine.evaluations(),
            evaluations_computed: self.computed,
            evaluations_per_s: if secs > 0.0 { n as f64 / secs } else { 0.0 },
            hypervolume: self.hypervolume,
            best_first_objective: self.best_first(),
        })
    }

    /// Tell the engine an outcome, with a guided campaign's constraint appended.
    fn tell_engine(&mut self, key: Key, outcome: Outcome) -> Result<()> {
        let outcome = match (&self.guide, outcome) {
            (
                Some(gd),
                Outcome::Evaluated {
                    objectives,
                    mut violations,
                },
            ) => {
                let genes = self
                    .engine
                    .batch_genes()
                    .get(key.index as usize)
                    .ok_or_else(|| Error::invalid("key", format!("{key:?} is not in the batch")))?;
                violations.push(guide::violation(
                    gd.surrogate_for(key.generation),
                    &self.evaluator,
                    genes,
                    gd.sim_lift(&objectives),
                ));
                Outcome::Evaluated {
                    objectives,
                    violations,
                }
            }
            (_, outcome) => outcome,
        };
        self.engine.tell(key, outcome)?;
        Ok(())
    }

    /// Re-constrain the population with the surrogate fitted after generation `g`, if
    /// there is one ([`super::guide`]).
    fn reconstrain_after(&mut self, g: u32) -> Result<()> {
        let Some(gd) = &self.guide else {
            return Ok(());
        };
        let Some(s) = gd.fitted_after(g).cloned() else {
            return Ok(());
        };
        if self.engine.is_finished() {
            return Ok(());
        }
        let evaluator = Arc::clone(&self.evaluator);
        self.engine.reconstrain(|ind| {
            let lift = ind.objectives.as_deref().map_or(0.0, |o| gd.sim_lift(o));
            guide::violation(Some(&s), &evaluator, &ind.genes, lift)
        })?;
        Ok(())
    }

    /// A guided campaign's guide, if this is one.
    pub fn guide(&self) -> Option<&Guide> {
        self.guide.as_ref()
    }

    /// The round due now: the campaign is guided, the last completed generation is
    /// followed by a round, and that round is not fitted yet. Returns (round, generation).
    pub fn due_round(&self) -> Option<(u32, u32)> {
        let t = self.config.transferability.as_ref()?;
        let guide = self.guide.as_ref()?;
        let g = self.engine.generation().checked_sub(1)?;
        let round = t.round_at(g, self.config.nsga.generations)?;
        (!guide.is_fitted(round)).then_some((round, u32::try_from(g).ok()?))
    }

    /// Install the surrogate fitted by round `round` after generation `g` and re-constrain
    /// the population with it.
    pub fn install_surrogate(&mut self, g: u32, round: u32, s: Surrogate) -> Result<()> {
        let guide = self
            .guide
            .as_mut()
            .ok_or_else(|| Error::invalid("transferability", "the campaign is not guided"))?;
        guide.install(g, round, s);
        self.reconstrain_after(g)
    }

    /// The current population's evaluated members: (generation, index) of the individual
    /// first stored with these genes, its genes and its objectives.
    pub fn population_members(&self) -> Vec<(FrontMember, Vec<f64>, Vec<f64>)> {
        self.engine
            .population()
            .iter()
            .filter_map(|ind| {
                let key = *self.keys.get(&bits(&ind.genes))?;
                Some((key, ind.genes.clone(), ind.objectives.clone()?))
            })
            .collect()
    }

    /// Progress as of the last completed generation (for a watcher that just joined).
    pub fn progress(&self) -> Progress {
        Progress {
            campaign: self.campaign,
            generation: self.engine.generation().saturating_sub(1),
            generations_total: self.config.nsga.generations,
            evaluations: self.engine.evaluations(),
            evaluations_computed: self.computed,
            evaluations_per_s: 0.0,
            hypervolume: self.hypervolume,
            best_first_objective: self.best_first(),
        }
    }

    /// Mark the campaign completed and summarise it.
    pub async fn finish(mut self) -> Result<RunSummary> {
        self.save_summary().await?;
        for ack in self.take_acks() {
            ack.await?;
        }
        self.store
            .set_campaign_status(self.campaign, CampaignStatus::Completed)
            .await?;
        let front = self
            .engine
            .front()
            .into_iter()
            .filter_map(|ind| {
                self.keys.get(&bits(&ind.genes)).map(|m| FrontEntry {
                    member: *m,
                    individual: ind.clone(),
                })
            })
            .collect();
        Ok(RunSummary {
            campaign: self.campaign,
            resumed: self.resumed,
            objective_names: self.evaluator.objective_names(),
            front,
            hypervolume: self.hypervolume,
            evaluations: self.engine.evaluations(),
            evaluations_computed: self.computed,
        })
    }

    fn front_hypervolume(&self) -> Result<f64> {
        let pts: Vec<Vec<f64>> = self
            .engine
            .front()
            .iter()
            .filter_map(|i| i.objectives.as_ref().map(|o| minimised(o, &self.senses)))
            .collect();
        if pts.is_empty() || self.reference.is_empty() {
            return Ok(0.0);
        }
        Ok(hypervolume(
            &pts,
            &minimised(&self.reference, &self.senses),
        )?)
    }

    fn best_first(&self) -> Option<f64> {
        let vals = self
            .engine
            .front()
            .into_iter()
            .filter_map(|i| i.objectives.as_ref().and_then(|o| o.first().copied()));
        match self.senses.first() {
            Some(Sense::Maximize) => vals.reduce(f64::max),
            _ => vals.reduce(f64::min),
        }
    }
}

fn reference_point(config: &CampaignConfig, evaluator: &Evaluator) -> Vec<f64> {
    match (&config.problem, evaluator) {
        (ProblemConfig::Wing(w), _) => w.reference_point(),
        (ProblemConfig::Test { .. }, Evaluator::Test { problem, .. }) => {
            use nsga::Problem;
            problem
                .reference_point()
                .unwrap_or_else(|| vec![1.1; problem.spec().objectives.len()])
        }
        (ProblemConfig::External(p), _) => p.reference_point(),
        (ProblemConfig::Test { .. }, _) => Vec::new(),
    }
}

fn minimised(v: &[f64], senses: &[Sense]) -> Vec<f64> {
    v.iter()
        .zip(senses)
        .map(|(x, s)| if *s == Sense::Maximize { -x } else { *x })
        .collect()
}

/// The store row of one evaluation.
pub fn evaluation_row(
    campaign: CampaignId,
    generation: u32,
    index: u32,
    ev: &Evaluation,
    sim_version: &str,
    worker: Option<WorkerId>,
    attempt: u32,
) -> Result<EvaluationRow> {
    let (status, error, objectives) = match &ev.outcome {
        Outcome::Evaluated { objectives, .. } => (EvalStatus::Ok, None, Some(objectives.clone())),
        Outcome::Failed { reason } => (EvalStatus::Failed, Some(reason.clone()), None),
    };
    Ok(EvaluationRow {
        key: JobKey {
            campaign,
            generation,
            index,
        },
        status,
        error,
        objectives,
        lift_mean_n: ev.lift_mean_n,
        lift_cycle_sd_n: ev.lift_cycle_sd_n,
        power_mean_w: ev.power_mean_w,
        peak_torque_nm: ev.peak_torque_nm,
        peak_twist_rad: ev.peak_twist_rad,
        diagnostics: ev.diagnostics.clone(),
        worker,
        attempt,
        wall_time_ms: ev.wall_time_ms,
        sim_version: sim_version.to_string(),
    })
}

/// A stored evaluation's result (without its diagnostics).
pub fn stored_evaluation(row: &EvaluationRow) -> Evaluation {
    Evaluation {
        outcome: stored_outcome(row),
        lift_mean_n: row.lift_mean_n,
        lift_cycle_sd_n: row.lift_cycle_sd_n,
        power_mean_w: row.power_mean_w,
        peak_torque_nm: row.peak_torque_nm,
        peak_twist_rad: row.peak_twist_rad,
        diagnostics: None,
        wall_time_ms: row.wall_time_ms,
    }
}

/// What the engine is told for a stored evaluation.
pub fn stored_outcome(row: &EvaluationRow) -> Outcome {
    match (&row.status, &row.objectives) {
        (EvalStatus::Ok, Some(o)) => Outcome::Evaluated {
            objectives: o.clone(),
            violations: Vec::new(),
        },
        _ => Outcome::Failed {
            reason: row.error.clone().unwrap_or_else(|| "failed".into()),
        },
    }
}

fn genes_of(v: &Value) -> Option<Vec<f64>> {
    v.as_array()?.iter().map(Value::as_f64).collect()
}

fn bits(genes: &[f64]) -> Vec<u64> {
    genes.iter().map(|g| g.to_bits()).collect()
}

fn fnv(mut h: u64, bytes: &[u8]) -> u64 {
    for b in bytes {
        h ^= u64::from(*b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;

/// Hash of what a genotype is expressed in: the problem section of the config (the
/// morphospace, stroke, engine and objectives of a wing campaign; the test problem's
/// name), canonicalised through JSON so formatting of the TOML does not matter.
fn problem_hash(config: &CampaignConfig) -> u64 {
    let canon = serde_json::to_string(&config.problem).unwrap_or_default();
    fnv(FNV_OFFSET, canon.as_bytes())
}

/// A design to express: its index, genes and genotype hash.
type Design = (u32, Vec<f64>, String);
/// Expressed designs: their individual rows and wings, in order.
type Expressed = (Vec<IndividualRow>, Vec<Option<wing::model::Wing>>);

/// A generation's designs, expressed ([`CampaignDriver::express`]).
struct ExpressedGeneration {
    /// Their individual rows, in order (the wings' JSON not filled in yet).
    rows: Vec<IndividualRow>,
    /// Their expressed wings, in order.
    wings: Vec<Option<wing::model::Wing>>,
    /// The evaluation cache's hits for every design, if it was looked up meanwhile.
    cache_hits: Option<HashMap<String, StoredEvaluation>>,
}

/// Generations of at least this many designs are expressed on two threads.
const PARALLEL_EXPRESSION_MIN: usize = 32;

/// The individual rows and expressed wings of a generation's designs, in order, made on
/// tokio's blocking threads; large generations are split over two of them (the cores are
/// idle while a generation begins: the workers wait for its jobs). The blocking threads
/// outlive the call, so a generation does not pay for starting a thread (and warming its
/// allocator).
async fn express_all(evaluator: Arc<Evaluator>, mut designs: Vec<Design>) -> Result<Expressed> {
    fn one(
        evaluator: &Evaluator,
        part: Vec<Design>,
    ) -> Vec<(IndividualRow, Option<wing::model::Wing>)> {
        part.into_iter()
            .map(|(index, genes, hash)| individual_row(evaluator, index, &genes, hash))
            .collect()
    }
    let failed = |e: tokio::task::JoinError| Error::Internal {
        reason: format!("expressing a generation failed: {e}"),
    };
    let second = if designs.len() >= PARALLEL_EXPRESSION_MIN {
        let part = designs.split_off(designs.len() / 2);
        let ev = evaluator.clone();
        Some(tokio::task::spawn_blocking(move || one(&ev, part)))
    } else {
        None
    };
    let mut all = tokio::task::spawn_blocking(move || one(&evaluator, designs))
        .await
        .map_err(failed)?;
    if let Some(second) = second {
        all.extend(second.await.map_err(failed)?);
    }
    Ok(all.into_iter().unzip())
}

/// Fill in the individual rows' wing JSON from their expressed wings (same order).
fn wing_json(rows: &mut [IndividualRow], wings: &[Option<wing::model::Wing>]) {
    for (row, wing) in rows.iter_mut().zip(wings) {
        row.wing = wing.as_ref().and_then(|w| serde_json::to_value(w).ok());
    }
}

/// A design's individual row (its wing's JSON left to [`wing_json`]), and its expressed
/// wing (wing campaigns).
fn individual_row(
    evaluator: &Evaluator,
    index: u32,
    genes: &[f64],
    genotype_hash: String,
) -> (IndividualRow, Option<wing::model::Wing>) {
    // The expressed parts move into the row and the job (no copy of the wing's JSON).
    let (model, blades, span_m, c_ms) = match evaluator.express(genes) {
        Some(e) => (
            Some(e.model),
            u32::try_from(e.blades).ok(),
            Some(e.span_m),
            Some(e.c_ms),
        ),
        None => (None, None, None, None),
    };
    let row = IndividualRow {
        index,
        genotype: Value::from(genes.to_vec()),
        genotype_hash,
        wing: None,
        blades,
        span_m,
        c_ms,
    };
    (row, model)
}

/// The cache key of a design (FNV-1a 64, hex): the problem hash, then the genes' bit
/// patterns. Equal keys under one simulator version mean the same simulation.
pub fn design_hash(problem_hash: u64, genes: &[f64]) -> String {
    let mut h = fnv(FNV_OFFSET, &problem_hash.to_le_bytes());
    for g in genes {
        h = fnv(h, &g.to_bits().to_le_bytes());
    }
    format!("{h:016x}")
}

fn to_u32(g: u64) -> Result<u32> {
    u32::try_from(g).map_err(|_| Error::invalid("generation", format!("{g} exceeds u32")))
}
