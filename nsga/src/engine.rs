//! The NSGA-II engine with an ask/tell interface by generation.
//!
//! # Life of a generation
//! 1. [`Engine::ask`] gives the generation number and its genotypes, each with a [`Key`]
//!    `(generation, index)`. Generation 0 is the random initial population; every later
//!    generation is `population_size` offspring of the current population.
//! 2. [`Engine::tell`] takes one result per key, in any order (a farm of workers finishes
//!    in any order). A result for another generation, an unknown index or a key already
//!    told is refused with a typed error and changes nothing.
//! 3. When the last result of the generation arrives, the engine does environmental
//!    selection (rank and crowding on parents ∪ offspring), records the new population,
//!    and prepares the next generation; [`Engine::state`] is then the resumable snapshot.
//!
//! # Failed evaluations
//! An [`Outcome::Failed`] design (the simulator crashed), or one reporting a non-finite
//! objective or violation, is kept as *infeasible* with total violation
//! [`FAILED_VIOLATION`] (1e30) and no objectives: under constrained domination it ranks
//! behind every feasible design and every design with a real (smaller) violation, loses
//! every tournament against them, and is only kept if nothing better exists.
//!
//! # Determinism
//! All randomness of generation `g` comes from streams keyed by `(seed, g)` (see
//! [`super::rng`]); results are stored by index, never by arrival, and every sort breaks
//! ties by index or by a seeded draw. So a run is a pure function of (problem, config,
//! seed), and [`Engine::from_state`] on a snapshot continues bit-identically.

use std::collections::HashSet;
use std::hash::{BuildHasherDefault, Hasher};

use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};

use super::crowding::{crowding_distances, truncate_by_crowding};
use super::operators::{self, Contender};
use super::rng::{self, Purpose};
use super::sort::constrained_ranks;
use super::{Config, Key, Outcome, ProblemSpec, Sense};
use crate::{Error, Result};

/// Total constraint violation given to a failed evaluation (see the module docs).
pub const FAILED_VIOLATION: f64 = 1e30;

/// Rounds of regeneration spent replacing duplicate offspring before accepting them.
const DUPLICATE_ROUNDS: usize = 100;

/// One evaluated design of the population.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Individual {
    /// The genotype as evaluated (integer genes hold integers).
    pub genes: Vec<f64>,
    /// Objective values as reported, in the problem's senses; `None` if it failed.
    pub objectives: Option<Vec<f64>>,
    /// Total constraint violation (sum of the positive parts); 0 if feasible.
    pub violation: f64,
}

impl Individual {
    /// Whether the design is feasible (evaluated, no violation).
    pub fn is_feasible(&self) -> bool {
        self.objectives.is_some() && self.violation <= 0.0
    }
}

/// The resumable state of a run, taken after a completed generation: a plain serde value.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EngineState {
    /// The settings of the run.
    pub config: Config,
    /// The problem's variables and objectives.
    pub problem: ProblemSpec,
    /// The run's seed.
    pub seed: u64,
    /// How many generations are complete (0: the initial population is not yet in).
    pub completed_generations: u64,
    /// The current population (empty before generation 0 completes).
    pub population: Vec<Individual>,
}

/// The genotypes of one generation to evaluate.
#[derive(Debug, Clone, PartialEq)]
pub struct Batch {
    /// The generation number (0 = initial population).
    pub generation: u64,
    /// Every design of the generation with its key, told or not.
    pub designs: Vec<(Key, Vec<f64>)>,
}

/// What a successful [`Engine::tell`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Told {
    /// Recorded; this many results of the generation are still missing.
    Pending {
        /// Results still missing.
        remaining: usize,
    },
    /// It was the last one: the generation is complete and selection has run.
    GenerationComplete {
        /// The generation that completed.
        generation: u64,
    },
}

/// The NSGA-II engine (see the module docs).
#[derive(Debug, Clone)]
pub struct Engine {
    state: EngineState,
    /// Rank of each population member (constrained domination).
    rank: Vec<u32>,
    /// Crowding distance of each population member within its front.
    crowding: Vec<f64>,
    /// Genotypes of the generation in evaluation (empty when finished).
    batch: Vec<Vec<f64>>,
    /// Results told so far for `batch`, by index; their `genes` stay empty until the
    /// generation completes and the genotypes are moved over from `batch` (no copy).
    told: Vec<Option<Individual>>,
    remaining: usize,
}

impl Engine {
    /// A new run of `config` on `problem` with `seed`.
    pub fn new(problem: ProblemSpec, config: Config, seed: u64) -> Result<Engine> {
        Engine::from_state(EngineState {
            config,
            problem,
            seed,
            completed_generations: 0,
            population: Vec::new(),
        })
    }

    /// Resume from a snapshot taken by [`Engine::state`]; continues bit-identically.
    pub fn from_state(state: EngineState) -> Result<Engine> {
        state.config.validate()?;
        state.problem.validate()?;
        let n = state.config.population_size;
        if state.completed_generations > 0 && state.population.len() != n {
            return Err(Error::invalid(
                "population",
                format!(
                    "must hold population_size = {n} individuals after a completed generation, has {}",
                    state.population.len()
                ),
            ));
        }
        if state.completed_generations == 0 && !state.population.is_empty() {
            return Err(Error::invalid(
                "population",
                "must be empty before the initial generation completes",
            ));
        }
        for ind in &state.population {
            check_individual(&state.problem, ind)?;
        }
        let mut engine = Engine {
            state,
            rank: Vec::new(),
            crowding: Vec::new(),
            batch: Vec::new(),
            told: Vec::new(),
            remaining: 0,
        };
        if !engine.state.population.is_empty() {
            let all: Vec<usize> = (0..n).collect();
            let (rank, crowding) = engine.rank_and_crowding(&engine.state.population, &all);
            engine.rank = rank;
            engine.crowding = crowding;
        }
        engine.prepare_batch();
        Ok(engine)
    }

    /// Replace the total constraint violation of every evaluated member of the
    /// population by `violation(member)`, then redo the ranks, the crowding and the next
    /// generation's genotypes from them: for a constraint that changes between
    /// generations (a transferability surrogate refitted on new rig results). Members
    /// whose evaluation failed keep [`FAILED_VIOLATION`]. Only between generations (no
    /// result of the next one told yet); deterministic, like everything else here.
    pub fn reconstrain(&mut self, mut violation: impl FnMut(&Individual) -> f64) -> Result<()> {
        if self.told.iter().any(Option::is_some) {
            return Err(Error::invalid(
                "reconstrain",
                "results of the generation in progress were already told",
            ));
        }
        if self.state.population.is_empty() {
            return Ok(());
        }
        for ind in &mut self.state.population {
            if ind.objectives.is_some() {
                let v = violation(ind);
                ind.violation = if v.is_nan() {
                    FAILED_VIOLATION
                } else {
                    v.clamp(0.0, FAILED_VIOLATION)
                };
            }
        }
        let all: Vec<usize> = (0..self.state.population.len()).collect();
        let (rank, crowding) = self.rank_and_crowding(&self.state.population, &all);
        self.rank = rank;
        self.crowding = crowding;
        self.prepare_batch();
        Ok(())
    }

    /// Replace the result of every member of the population for which `revised`
    /// returns a new outcome, then redo the ranks, the crowding and the next
    /// generation's genotypes: for results found to be wrong after they were told (a
    /// worker caught lying, its results recomputed). Returns how many members changed.
    /// Only between generations, like [`Engine::reconstrain`]; a finished run may be
    /// revised too (its front changes).
    pub fn revise(
        &mut self,
        mut revised: impl FnMut(&Individual) -> Option<Outcome>,
    ) -> Result<usize> {
        if self.told.iter().any(Option::is_some) {
            return Err(Error::invalid(
                "revise",
                "results of the generation in progress were already told",
            ));
        }
        // Every new result is checked before any is applied: an error changes nothing.
        let mut new = Vec::new();
        for (i, member) in self.state.population.iter().enumerate() {
            if let Some(outcome) = revised(member) {
                new.push((i, self.individual(outcome)?));
            }
        }
        let changed = new.len();
        for (i, mut ind) in new {
            ind.genes = std::mem::take(&mut self.state.population[i].genes);
            self.state.population[i] = ind;
        }
        if changed > 0 {
            let all: Vec<usize> = (0..self.state.population.len()).collect();
            let (rank, crowding) = self.rank_and_crowding(&self.state.population, &all);
            self.rank = rank;
            self.crowding = crowding;
            self.prepare_batch();
        }
        Ok(changed)
    }

    /// The resumable snapshot after the last completed generation.
    pub fn state(&self) -> &EngineState {
        &self.state
    }

    /// The run's settings.
    pub fn config(&self) -> &Config {
        &self.state.config
    }

    /// The problem description.
    pub fn problem(&self) -> &ProblemSpec {
        &self.state.problem
    }

    /// Whether every configured generation is complete.
    pub fn is_finished(&self) -> bool {
        self.state.completed_generations >= self.state.config.generations
    }

    /// The generation being evaluated (equal to the number of completed ones).
    pub fn generation(&self) -> u64 {
        self.state.completed_generations
    }

    /// Evaluations told in completed generations so far.
    pub fn evaluations(&self) -> u64 {
        self.state.completed_generations * self.state.config.population_size as u64
    }

    /// The current population.
    pub fn population(&self) -> &[Individual] {
        &self.state.population
    }

    /// The rank of each population member (0 = non-dominated, feasible first).
    pub fn ranks(&self) -> &[u32] {
        &self.rank
    }

    /// The feasible non-dominated members of the current population.
    pub fn front(&self) -> Vec<&Individual> {
        self.state
            .population
            .iter()
            .zip(&self.rank)
            .filter(|(ind, r)| **r == 0 && ind.is_feasible())
            .map(|(ind, _)| ind)
            .collect()
    }

    /// The generation to evaluate, or `None` when the run is finished.
    pub fn ask(&self) -> Option<Batch> {
        if self.is_finished() {
            return None;
        }
        let generation = self.generation();
        Some(Batch {
            generation,
            designs: self
                .batch
                .iter()
                .enumerate()
                .map(|(i, g)| (Key::new(generation, i as u32), g.clone()))
                .collect(),
        })
    }

    /// The genotypes of the generation in evaluation, by index (what [`Engine::ask`]
    /// gives, borrowed instead of copied); empty when the run is finished.
    pub fn batch_genes(&self) -> &[Vec<f64>] {
        if self.is_finished() { &[] } else { &self.batch }
    }

    /// The keys of the current generation not yet told.
    pub fn pending(&self) -> Vec<Key> {
        let g = self.generation();
        (0..self.told.len())
            .filter(|&i| self.told[i].is_none())
            .map(|i| Key::new(g, i as u32))
            .collect()
    }

    /// Record the result for `key`. Any order; the last one of a generation runs
    /// selection. Errors leave the engine unchanged.
    pub fn tell(&mut self, key: Key, outcome: Outcome) -> Result<Told> {
        if self.is_finished() {
            return Err(Error::RunFinished);
        }
        if key.generation != self.generation() {
            return Err(Error::WrongGeneration {
                got: key.generation,
                expected: self.generation(),
            });
        }
        let idx = key.index as usize;
        if idx >= self.batch.len() {
            return Err(Error::UnknownKey {
                generation: key.generation,
                index: key.index,
            });
        }
        if self.told[idx].is_some() {
            return Err(Error::DuplicateResult {
                generation: key.generation,
                index: key.index,
            });
        }
        let ind = self.individual(outcome)?;
        self.told[idx] = Some(ind);
        self.remaining -= 1;
        if self.remaining > 0 {
            return Ok(Told::Pending {
                remaining: self.remaining,
            });
        }
        let generation = self.generation();
        self.complete_generation();
        Ok(Told::GenerationComplete { generation })
    }

    /// The result for `batch[idx]`, genes left empty (see `told`).
    fn individual(&self, outcome: Outcome) -> Result<Individual> {
        let genes = Vec::new();
        let spec = &self.state.problem;
        match outcome {
            Outcome::Failed { .. } => Ok(Individual {
                genes,
                objectives: None,
                violation: FAILED_VIOLATION,
            }),
            Outcome::Evaluated {
                objectives,
                violations,
            } => {
                if objectives.len() != spec.objectives.len() {
                    return Err(Error::invalid(
                        "objectives",
                        format!(
                            "expected {} values, got {}",
                            spec.objectives.len(),
                            objectives.len()
                        ),
                    ));
                }
                if violations.len() != spec.constraints {
                    return Err(Error::invalid(
                        "violations",
                        format!(
                            "expected {} values, got {}",
                            spec.constraints,
                            violations.len()
                        ),
                    ));
                }
                let total: f64 = 0.0 + violations.iter().map(|v| v.max(0.0)).sum::<f64>();
                let finite = objectives.iter().all(|v| v.is_finite())
                    && violations.iter().all(|v| !v.is_nan())
                    && total.is_finite();
                if !finite {
                    return Ok(Individual {
                        genes,
                        objectives: None,
                        violation: FAILED_VIOLATION,
                    });
                }
                Ok(Individual {
                    genes,
                    objectives: Some(objectives),
                    violation: total.min(FAILED_VIOLATION),
                })
            }
        }
    }

    /// Minimised objective rows and violations of `inds[members]`.
    fn minimised(&self, inds: &[Individual], members: &[usize]) -> (Vec<f64>, Vec<f64>) {
        let senses = &self.state.problem.objectives;
        let m = senses.len();
        let mut obj = Vec::with_capacity(members.len() * m);
        let mut cv = Vec::with_capacity(members.len());
        for &i in members {
            let ind = &inds[i];
            match &ind.objectives {
                Some(f) => obj.extend(f.iter().zip(senses).map(|(v, s)| match s {
                    Sense::Minimize => *v,
                    Sense::Maximize => -*v,
                })),
                None => obj.extend(std::iter::repeat_n(0.0, m)),
            }
            cv.push(if ind.objectives.is_some() {
                ind.violation
            } else {
                FAILED_VIOLATION
            });
        }
        (obj, cv)
    }

    /// Rank and crowding of `inds[members]` (crowding 0 for infeasible fronts).
    fn rank_and_crowding(&self, inds: &[Individual], members: &[usize]) -> (Vec<u32>, Vec<f64>) {
        let m = self.state.problem.objectives.len();
        let (obj, cv) = self.minimised(inds, members);
        let rank = constrained_ranks(&obj, m, &cv);
        let mut crowding = vec![0.0; members.len()];
        for front in fronts(&rank) {
            if cv[front[0]] > 0.0 {
                continue;
            }
            let d = crowding_distances(&obj, m, &front);
            for (&p, d) in front.iter().zip(d) {
                crowding[p] = d;
            }
        }
        (rank, crowding)
    }

    fn complete_generation(&mut self) {
        let batch = std::mem::take(&mut self.batch);
        let offspring: Vec<Individual> = self
            .told
            .drain(..)
            .zip(batch)
            .map(|(o, genes)| Individual {
                genes,
                ..o.expect("every result is present when none remain")
            })
            .collect();
        let g = self.generation();
        let n = self.state.config.population_size;
        let mut merged = std::mem::take(&mut self.state.population);
        merged.extend(offspring);
        let all: Vec<usize> = (0..merged.len()).collect();
        let (rank, crowding) = self.rank_and_crowding(&merged, &all);
        let (obj, violation) = self.minimised(&merged, &all);
        let mut tie = rng::stream(self.state.seed, g, Purpose::Survival);
        let mut chosen: Vec<usize> = Vec::with_capacity(n);
        let mut crowding = crowding;
        let m = self.state.problem.objectives.len();
        for front in fronts(&rank) {
            if chosen.len() + front.len() <= n {
                chosen.extend_from_slice(&front);
            } else {
                let take = n - chosen.len();
                let keys: Vec<u64> = front.iter().map(|_| tie.random::<u64>()).collect();
                if violation[front[0]] > 0.0 {
                    // An infeasible front (one violation value): keep a random subset.
                    let mut keyed: Vec<(u64, usize)> = keys.into_iter().zip(front).collect();
                    keyed.sort_unstable();
                    chosen.extend(keyed.iter().take(take).map(|k| k.1));
                } else {
                    for (p, d) in truncate_by_crowding(&obj, m, &front, take, &keys) {
                        crowding[p] = d;
                        chosen.push(p);
                    }
                }
            }
            if chosen.len() == n {
                break;
            }
        }
        chosen.sort_unstable();
        self.rank = chosen.iter().map(|&i| rank[i]).collect();
        self.crowding = chosen.iter().map(|&i| crowding[i]).collect();
        let mut slots: Vec<Option<Individual>> = merged.into_iter().map(Some).collect();
        self.state.population = chosen
            .iter()
            .map(|&i| slots[i].take().expect("each survivor is chosen once"))
            .collect();
        self.state.completed_generations += 1;
        self.prepare_batch();
    }

    /// Build the genotypes of the generation now in evaluation.
    fn prepare_batch(&mut self) {
        self.batch.clear();
        self.told.clear();
        self.remaining = 0;
        if self.is_finished() {
            return;
        }
        let g = self.generation();
        let n = self.state.config.population_size;
        let vars = self.state.problem.vars.clone();
        let eliminate = self.state.config.eliminate_duplicates;
        let mut seen: HashSet<u128, BuildHasherDefault<FingerprintHasher>> = self
            .state
            .population
            .iter()
            .map(|ind| bits(&ind.genes))
            .collect();
        let mut out: Vec<Vec<f64>> = Vec::with_capacity(n);
        let mut rng = if g == 0 {
            rng::stream(self.state.seed, g, Purpose::Initial)
        } else {
            rng::stream(self.state.seed, g, Purpose::Variation)
        };
        let mut round = 0;
        while out.len() < n {
            let need = n - out.len();
            let candidates = if g == 0 {
                (0..need)
                    .map(|_| operators::sample(&vars, &mut rng))
                    .collect()
            } else {
                self.offspring(need, &mut rng)
            };
            let last_round = round >= DUPLICATE_ROUNDS;
            for c in candidates {
                if out.len() == n {
                    break;
                }
                let fresh = seen.insert(bits(&c));
                if fresh || !eliminate || last_round {
                    out.push(c);
                }
            }
            round += 1;
        }
        self.batch = out;
        self.told = vec![None; n];
        self.remaining = n;
    }

    /// `count` offspring (rounded up to pairs) by tournament, SBX and PM.
    fn offspring<R: Rng + ?Sized>(&self, count: usize, rng: &mut R) -> Vec<Vec<f64>> {
        let pop = &self.state.population;
        let n = pop.len();
        let matings = count.div_ceil(2);
        let m = self.state.problem.objectives.len();
        let all: Vec<usize> = (0..n).collect();
        let (obj, cv) = self.minimised(pop, &all);
        let contender = |i: usize| Contender {
            objectives: &obj[i * m..(i + 1) * m],
            violation: cv[i],
            crowding: self.crowding[i],
            rank: self.rank[i],
        };
        let kind = self.state.config.tournament;
        // Competitors from concatenated random permutations, as pymoo does, so every
        // member enters about the same number of tournaments.
        let mut competitors: Vec<usize> = Vec::with_capacity(4 * matings);
        while competitors.len() < 4 * matings {
            let mut perm = all.clone();
            for i in (1..n).rev() {
                let j = rng.random_range(0..=i);
                perm.swap(i, j);
            }
            competitors.extend(perm);
        }
        let vars = &self.state.problem.vars;
        let sbx = self.state.config.sbx();
        let pm = self.state.config.pm(vars.len());
        let mut children = Vec::with_capacity(2 * matings);
        for k in 0..matings {
            let mut parent = [0usize; 2];
            for (p, slot) in parent.iter_mut().enumerate() {
                let a = competitors[4 * k + 2 * p];
                let b = competitors[4 * k + 2 * p + 1];
                *slot = if operators::tournament_a_wins(&contender(a), &contender(b), kind, rng) {
                    a
                } else {
                    b
                };
            }
            let (mut c1, mut c2) = operators::sbx(
                &pop[parent[0]].genes,
                &pop[parent[1]].genes,
                vars,
                &sbx,
                rng,
            );
            operators::polynomial_mutation(&mut c1, vars, &pm, rng);
            operators::polynomial_mutation(&mut c2, vars, &pm, rng);
            children.push(c1);
            children.push(c2);
        }
        children.truncate(count);
        children
    }
}

/// A 128-bit fingerprint of a genotype's bit patterns (-0.0 taken as 0.0), for exact
/// duplicate detection; two independent 64-bit mixes make a false match (which would
/// only cause one extra regeneration) negligible (~2⁻¹²⁸ per pair).
fn bits(genes: &[f64]) -> u128 {
    let (mut a, mut b) = (0x243F_6A88_85A3_08D3u64, 0x1319_8A2E_0370_7344u64);
    for g in genes {
        let x = (g + 0.0).to_bits();
        a = (a ^ x).wrapping_mul(0x9E37_79B9_7F4A_7C15).rotate_left(29);
        b = (b.rotate_left(17) ^ x).wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
    }
    (u128::from(a) << 64) | u128::from(b ^ (b >> 31))
}

/// A hasher for [`bits`] fingerprints, which are already well mixed: it folds the 128 bits
/// to 64 instead of running SipHash over them (the set is only asked "seen before?", so
/// its iteration order, the one thing a hasher could change, is never used).
#[derive(Default)]
struct FingerprintHasher(u64);

impl Hasher for FingerprintHasher {
    fn finish(&self) -> u64 {
        self.0
    }

    fn write(&mut self, bytes: &[u8]) {
        // Only `write_u128` is used; any other input is folded in FNV-1a style.
        for &b in bytes {
            self.0 = (self.0 ^ u64::from(b)).wrapping_mul(0x0100_0000_01B3);
        }
    }

    fn write_u128(&mut self, x: u128) {
        self.0 ^= (x as u64) ^ ((x >> 64) as u64);
    }
}

/// The members of each rank, ranks ascending, members ascending.
fn fronts(rank: &[u32]) -> Vec<Vec<usize>> {
    let max = rank.iter().copied().max().map_or(0, |r| r as usize + 1);
    let mut fronts = vec![Vec::new(); max];
    for (i, &r) in rank.iter().enumerate() {
        fronts[r as usize].push(i);
    }
    fronts.retain(|f| !f.is_empty());
    fronts
}

fn check_individual(problem: &ProblemSpec, ind: &Individual) -> Result<()> {
    if ind.genes.len() != problem.vars.len() {
        return Err(Error::invalid(
            "population.genes",
            format!(
                "expected {} genes, got {}",
                problem.vars.len(),
                ind.genes.len()
            ),
        ));
    }
    if let Some(f) = &ind.objectives
        && (f.len() != problem.objectives.len() || f.iter().any(|v| !v.is_finite()))
    {
        return Err(Error::invalid(
            "population.objectives",
            format!(
                "expected {} finite values, got {:?}",
                problem.objectives.len(),
                f
            ),
        ));
    }
    if !(ind.violation >= 0.0 && ind.violation.is_finite()) {
        return Err(Error::invalid(
            "population.violation",
            format!("must be finite and >= 0, got {}", ind.violation),
        ));
    }
    Ok(())
}
