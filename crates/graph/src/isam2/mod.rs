//! Incremental smoothing in the manner of iSAM2 (Kaess et al., IJRR 2012), on a Bayes tree.
//!
//! State kept between updates: every nonlinear factor with its linearisation (information form
//! `H = JᵀJ`, `b = −Jᵀr`) at the linearisation point Θ; Θ and the current step Δ per variable;
//! and the Bayes tree — cliques holding the square-root conditional `p(F | S)` of their frontal
//! variables on their separator (`L₁₁ᵀ δ_F + L₂₁ᵀ δ_S = d`) and the cached boundary factor (the
//! Schur complement on `S`) that a parent sees.
//!
//! An update inserts new factors and variables, relinearises variables whose Δ exceeds β
//! (every `relinearize_skip` updates), removes the affected top of the tree (the cliques of the
//! affected variables and all their ancestors), re-eliminates it from the cached linear factors
//! that lie wholly inside it plus the orphaned subtrees' boundary factors — ordered by AMD with
//! the variables of the new factors constrained last — re-attaches the orphans, and
//! back-substitutes from the top, descending into an orphan's children only where its Δ changed
//! by more than the wildfire threshold α. Every tree walk is iterative: chains are thousands of
//! cliques deep.
//!
//! Variables that no anchored part of the graph constrains yet (e.g. a pose whose only edges
//! reach poses not yet added) are *held back*: kept with their initial value, with their factors,
//! until a later update connects them to the solved system or to an absolute factor. Numerically
//! singular systems are a clear error naming a variable, and leave the solver as it was.
//!
//! The module is laid out as the update reads: [`params`] (what the solver is given and
//! reports), `gather` (steps 0–3: validation, new variables and factors, removals, fluid
//! relinearisation), `admit` (step 4: held-back variables), `ordering` and `elimination`
//! (steps 5–9: the top, its constrained ordering, multifrontal re-elimination, re-attaching
//! orphans, back-substitution), `front` (the dense kernels of one front), `solve`
//! (back-substitution and convergence), `marginal` (marginalising and conditioning variables
//! away) and `undo` (leaving the solver as it was after an error). [`Isam2::update`] is the
//! list of steps.

mod admit;
mod covariance;
mod elimination;
mod extend_root;
mod front;
mod gather;
mod leaves;
mod marginal;
mod ordering;
pub mod params;
mod root_band;
mod solve;
mod undo;

pub use params::{FactorId, Isam2Params, TopOrdering, UpdateProfile, UpdateReport};

use crate::hash::IntMap;
use crate::{Factor, FactorGraph, GraphError, Key, Values, Variable};
use faer::dyn_stack::MemBuffer;
use front::EliminatedFront;
use std::sync::Arc;
use std::time::Instant;
use undo::Undo;

/// Marks an unused slot or scratch entry.
const NONE: usize = usize::MAX;

struct VarSlot {
    key: Key,
    theta: Variable,
    delta: Vec<f64>,
    dim: usize,
    clique: usize,
    /// Factor slots touching this variable.
    factors: Vec<usize>,
    in_system: bool,
    /// Insertion counter (for [`TopOrdering::Insertion`]).
    birth: u64,
    /// Θ frozen: a leaf marginal's container holds the variable at Θ (`leaves.rs`), and
    /// relinearising it would only make that Gaussian's linearisation inconsistent (as GTSAM's
    /// fixed variables).
    fixed: bool,
}

struct FactorSlot {
    factor: Arc<dyn Factor>,
    vars: Vec<usize>,
    /// `H = JᵀJ` (its lower triangle packed column by column, order `m` = Σ dims) and
    /// `b = −Jᵀr` at Θ.
    hess: Vec<f64>,
    b: Vec<f64>,
    in_system: bool,
}

struct Clique {
    frontals: Vec<usize>,
    separator: Vec<usize>,
    elim: EliminatedFront,
    parent: usize,
    children: Vec<usize>,
}

/// A factor or an orphan's boundary, as an input of re-elimination.
#[derive(Clone, Copy)]
enum Item {
    Factor(usize),
    Orphan(usize),
}

/// A clique being built by re-elimination.
struct NewClique {
    frontals: Vec<usize>,
    separator: Vec<usize>,
    items: Vec<Item>,
    children: Vec<usize>,
    orphans: Vec<usize>,
    numeric: Option<EliminatedFront>,
}

/// The incremental solver. See the module documentation.
pub struct Isam2 {
    params: Isam2Params,
    vars: Vec<Option<VarSlot>>,
    free_vars: Vec<usize>,
    key_slot: IntMap<Key, usize>,
    factors: Vec<Option<FactorSlot>>,
    free_factors: Vec<usize>,
    cliques: Vec<Option<Clique>>,
    free_cliques: Vec<usize>,
    update_count: usize,
    births: u64,
    /// Scratch: per variable slot, a position or offset (NONE when unused).
    scratch: Vec<usize>,
    /// Second per-variable scratch (offsets inside a front, groups of the ordering).
    scratch2: Vec<usize>,
    /// Per clique: marked as part of the top (false between updates).
    clique_mark: Vec<bool>,
    /// Factor slots not yet in the system (held back).
    pending: Vec<usize>,
    mem: MemBuffer,
    /// Dense fronts of dropped cliques, reused by the next re-elimination: a fresh front is
    /// new memory whose first touch page-faults (a 250-dimension front is 500 KB).
    spare_fronts: Vec<faer::Mat<f64>>,
    /// `Θ ⊕ Δ` of every variable, kept current where the solution changed (the wildfire
    /// knows where), so reading the estimate never costs O(graph) per step.
    estimate: Values,
    /// Variable slots whose Θ or Δ changed since the estimate was last brought up to date.
    touched: Vec<usize>,
    /// In-system variables with some |Δ| above the relinearisation threshold: the candidates
    /// of fluid relinearisation, kept as Δ changes instead of scanning every variable.
    relin_candidates: std::collections::BTreeSet<usize>,
    /// Variables in the system (the rest are held back).
    in_system_vars: usize,
    /// The current update's profile (moved into its report).
    profile: UpdateProfile,
    /// The root clique's unfactored front, for the next update's fast path.
    root_cache: Option<extend_root::RootCache>,
    /// The last band's Schur complement: its memory, sized for a band's growth, for the next
    /// band (a new one would be fresh pages on the split step that chooses it).
    band_spare: Option<faer::Mat<f64>>,
}

/// Seconds since `clock`, which moves to now.
fn lap(clock: &mut Instant) -> f64 {
    let now = Instant::now();
    let s = (now - *clock).as_secs_f64();
    *clock = now;
    s
}

impl std::fmt::Debug for Isam2 {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Isam2")
            .field("params", &self.params)
            .field("variables", &self.key_slot.len())
            .field("factors", &self.num_factors())
            .field("cliques", &self.num_cliques())
            .finish()
    }
}

impl Default for Isam2 {
    fn default() -> Self {
        Self::new(Isam2Params::default())
    }
}

impl Isam2 {
    /// An empty solver.
    pub fn new(params: Isam2Params) -> Self {
        Self {
            params: Isam2Params {
                relinearize_skip: params.relinearize_skip.max(1),
                ..params
            },
            vars: Vec::new(),
            free_vars: Vec::new(),
            key_slot: IntMap::default(),
            factors: Vec::new(),
            free_factors: Vec::new(),
            cliques: Vec::new(),
            free_cliques: Vec::new(),
            update_count: 0,
            births: 0,
            scratch: Vec::new(),
            scratch2: Vec::new(),
            clique_mark: Vec::new(),
            pending: Vec::new(),
            mem: MemBuffer::new(faer::dyn_stack::StackReq::empty()),
            spare_fronts: Vec::new(),
            estimate: Values::new(),
            touched: Vec::new(),
            relin_candidates: std::collections::BTreeSet::new(),
            in_system_vars: 0,
            profile: UpdateProfile::default(),
            root_cache: None,
            band_spare: None,
        }
    }

    /// Adds factors and variables, removes factors, and updates the estimate.
    pub fn update(
        &mut self,
        new_factors: &FactorGraph,
        new_values: &Values,
        remove: &[FactorId],
    ) -> Result<UpdateReport, GraphError> {
        self.update_inner(new_factors.factors(), new_values, remove, &[])
    }

    /// One update, as docs/solver.md lists its steps; `forget` are variable slots to drop once their
    /// factors are gone (marginalisation, conditioning). An error leaves the solver as it was.
    fn update_inner(
        &mut self,
        new_factors: &[Arc<dyn Factor>],
        new_values: &Values,
        remove: &[FactorId],
        forget: &[usize],
    ) -> Result<UpdateReport, GraphError> {
        let mut clock = Instant::now();
        self.profile = UpdateProfile::default();
        // 0. Validate before anything changes.
        let removed = self.validate_update(new_factors, new_values, remove)?;
        let mut undo = Undo::default();
        let mut report = UpdateReport::default();
        // 1. Gather the new variables and factors (held back until admitted).
        self.insert_variables(new_values, &mut undo);
        report.factor_ids = self.insert_factors(new_factors, &mut undo);
        self.profile.gather = lap(&mut clock);
        // 2–5. Removals, relinearisation, admission, re-elimination and back-substitution.
        if let Err(e) = self.update_steps(&removed, &mut undo, &mut report) {
            self.rollback(undo);
            return Err(e);
        }
        // 6. Commit the removals and the forgotten variables.
        lap(&mut clock);
        self.commit_removals(&removed, forget);
        self.flush_touched();
        report.held_back_variables = self.key_slot.len() - self.in_system_vars;
        report.cliques = self.num_cliques();
        self.profile.estimate = lap(&mut clock);
        report.profile = self.profile;
        Ok(report)
    }

    /// Steps 2–5 of an update (the caller rolls `undo` back on an error).
    fn update_steps(
        &mut self,
        removed: &[usize],
        undo: &mut Undo,
        report: &mut UpdateReport,
    ) -> Result<(), GraphError> {
        let started = Instant::now();
        // 2. The removed factors leave the system; their variables are affected.
        let mut affected = self.mark_removed(removed, undo);
        // 3. Fluid relinearisation: variables whose Δ exceeds β move Θ, their factors follow.
        report.relinearized_variables = self.relinearize(undo, &mut affected)?;
        // 4. Held-back variables and factors that are now constrained join the system.
        self.admit(undo, &mut affected, removed)?;
        let observed: Vec<usize> = undo
            .admitted_factors
            .iter()
            .flat_map(|&f| self.fac(f).vars.iter().copied())
            .collect();
        self.profile.relinearize = started.elapsed().as_secs_f64();
        // 5. Re-eliminate the affected top, re-attach the orphans, back-substitute — on the
        // fast path when the update only extends the root.
        let only_adds = removed.is_empty() && report.relinearized_variables == 0;
        if only_adds
            && self.params.extend_root
            && self.try_extend_root(&affected, &undo.admitted_factors, report)
        {
            return Ok(());
        }
        self.reeliminate(&affected, &observed, report)
    }

    /// Brings the estimate and the relinearisation candidates up to date for every touched
    /// variable (a few per step: the re-eliminated top and the wildfire's reach).
    fn flush_touched(&mut self) {
        let beta = self.params.relinearize_threshold;
        for v in std::mem::take(&mut self.touched) {
            let Some(slot) = self.vars.get(v).and_then(|s| s.as_ref()) else {
                self.relin_candidates.remove(&v);
                continue;
            };
            let value = if slot.in_system {
                slot.theta.retract(&slot.delta)
            } else {
                slot.theta.clone()
            };
            if slot.in_system && !slot.fixed && slot.delta.iter().any(|d| d.abs() > beta) {
                self.relin_candidates.insert(v);
            } else {
                self.relin_candidates.remove(&v);
            }
            self.estimate.insert(slot.key, value);
        }
    }

    /// Marks a variable slot `v` as in or out of the system, keeping the count.
    fn set_in_system(&mut self, v: usize, in_system: bool) {
        let s = self.vars[v].as_mut().expect("live variable slot");
        if s.in_system != in_system {
            s.in_system = in_system;
            if in_system {
                self.in_system_vars += 1;
            } else {
                self.in_system_vars -= 1;
            }
        }
        self.touched.push(v);
    }

    /// The parameters.
    pub fn params(&self) -> &Isam2Params {
        &self.params
    }

    /// Number of variables (held-back ones included).
    pub fn num_variables(&self) -> usize {
        self.key_slot.len()
    }

    /// Number of factors (held-back ones included).
    pub fn num_factors(&self) -> usize {
        self.factors.iter().filter(|f| f.is_some()).count()
    }

    /// Number of cliques in the Bayes tree.
    pub fn num_cliques(&self) -> usize {
        self.cliques.len() - self.free_cliques.len()
    }

    /// Allocated slots (variables, factors, cliques): flat in steady state when slots are reused.
    pub fn capacity(&self) -> (usize, usize, usize) {
        (self.vars.len(), self.factors.len(), self.cliques.len())
    }

    /// A one-line-per-clique description of the Bayes tree (frontals | separator), for debugging.
    pub fn describe_tree(&self) -> String {
        let mut out = String::new();
        for (i, c) in self.cliques.iter().enumerate() {
            if let Some(c) = c {
                let names = |vs: &[usize]| {
                    vs.iter()
                        .map(|&v| self.var(v).key.to_string())
                        .collect::<Vec<_>>()
                        .join(" ")
                };
                out += &format!(
                    "#{i} [{}] | [{}] parent {}\n",
                    names(&c.frontals),
                    names(&c.separator),
                    if c.parent == NONE {
                        "-".to_string()
                    } else {
                        c.parent.to_string()
                    }
                );
            }
        }
        out
    }

    /// Keys that are held back (not yet constrained).
    pub fn held_back(&self) -> Vec<Key> {
        let mut k: Vec<Key> = self
            .vars
            .iter()
            .flatten()
            .filter(|v| !v.in_system)
            .map(|v| v.key)
            .collect();
        k.sort();
        k
    }

    /// True if `key` is a variable of the solver.
    pub fn contains(&self, key: Key) -> bool {
        self.key_slot.contains_key(&key)
    }

    /// The current estimate `Θ ⊕ Δ` of one variable (held-back variables: their initial value).
    pub fn estimate(&self, key: Key) -> Option<Variable> {
        self.estimate.get(key).cloned()
    }

    /// The current estimate of every variable, maintained incrementally: borrowing it costs
    /// nothing, whatever the graph's size.
    pub fn current_estimate(&self) -> &Values {
        &self.estimate
    }

    /// `Θ ⊕ Δ` recomputed from every variable (O(variables)): the reference the persistent
    /// estimate is checked against.
    pub fn rebuild_estimate(&self) -> Values {
        self.vars
            .iter()
            .flatten()
            .map(|v| {
                let value = if v.in_system {
                    v.theta.retract(&v.delta)
                } else {
                    v.theta.clone()
                };
                (v.key, value)
            })
            .collect()
    }

    /// The current estimate of every variable, as an owned copy (O(variables)).
    pub fn calculate_estimate(&self) -> Values {
        self.estimate.clone()
    }

    /// The linearisation point Θ.
    pub fn linearization_point(&self) -> Values {
        let mut out = Values::new();
        for v in self.vars.iter().flatten() {
            out.insert(v.key, v.theta.clone());
        }
        out
    }

    /// All factors currently held (held-back ones included), with their ids.
    pub fn factors(&self) -> Vec<(FactorId, Arc<dyn Factor>)> {
        self.factors
            .iter()
            .enumerate()
            .filter_map(|(i, f)| f.as_ref().map(|f| (FactorId(i), Arc::clone(&f.factor))))
            .collect()
    }

    /// The factors as a graph (for batch comparisons and error evaluation).
    pub fn factor_graph(&self) -> FactorGraph {
        let mut g = FactorGraph::new();
        for (_, f) in self.factors() {
            g.add_shared(f);
        }
        g
    }

    /// Total nonlinear error of the solved factors at the current estimate.
    pub fn error(&self) -> Result<f64, GraphError> {
        let est = self.calculate_estimate();
        let mut g = FactorGraph::new();
        for f in self.factors.iter().flatten().filter(|f| f.in_system) {
            g.add_shared(Arc::clone(&f.factor));
        }
        if g.is_empty() {
            return Ok(0.0);
        }
        g.error(&est)
    }

    /// The variable slots of `keys`, sorted and deduplicated; an unknown key is an error.
    fn slots_of(&self, keys: &[Key]) -> Result<Vec<usize>, GraphError> {
        let mut m = keys
            .iter()
            .map(|k| {
                self.key_slot
                    .get(k)
                    .copied()
                    .ok_or(GraphError::MissingVariable {
                        factor: usize::MAX,
                        key: *k,
                    })
            })
            .collect::<Result<Vec<usize>, _>>()?;
        m.sort_unstable();
        m.dedup();
        Ok(m)
    }

    fn ensure_scratch(&mut self) {
        if self.scratch.len() < self.vars.len() {
            self.scratch.resize(self.vars.len(), NONE);
            self.scratch2.resize(self.vars.len(), NONE);
        }
        if self.clique_mark.len() < self.cliques.len() {
            self.clique_mark.resize(self.cliques.len(), false);
        }
    }

    fn var(&self, v: usize) -> &VarSlot {
        self.vars[v].as_ref().expect("live variable slot")
    }

    fn var_mut(&mut self, v: usize) -> &mut VarSlot {
        self.vars[v].as_mut().expect("live variable slot")
    }

    fn fac(&self, f: usize) -> &FactorSlot {
        self.factors[f].as_ref().expect("live factor slot")
    }

    fn clique(&self, c: usize) -> &Clique {
        self.cliques[c].as_ref().expect("live clique")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{BetweenFactor, NoiseModel, PriorFactor};
    use touchtrack_geometry::Pose2;

    fn chain(isam: &mut Isam2, n: u64) {
        let noise = NoiseModel::isotropic(3, 0.1).unwrap();
        for k in 0..n {
            let mut g = FactorGraph::new();
            let mut v = Values::new();
            v.insert(Key(k), Pose2::new(k as f64 * 1.1, 0.05, 0.0));
            if k == 0 {
                g.add(PriorFactor::new(Key(0), Pose2::identity(), noise.clone()).unwrap());
            } else {
                let step = Pose2::new(1.0, 0.0, 0.0);
                g.add(BetweenFactor::new(Key(k - 1), Key(k), step, noise.clone()).unwrap());
            }
            isam.update(&g, &v, &[]).unwrap();
        }
    }

    #[test]
    fn a_chain_is_solved_exactly() {
        let mut isam = Isam2::new(Isam2Params::default());
        chain(&mut isam, 20);
        isam.refine(5).unwrap();
        let p = isam.estimate(Key(19)).unwrap();
        let p = p.as_pose2().unwrap();
        assert!((p.x - 19.0).abs() < 1e-9 && p.y.abs() < 1e-9, "{p:?}");
        assert_eq!(isam.num_variables(), 20);
    }

    #[test]
    fn a_variable_reached_only_from_the_future_is_held_back_then_admitted() {
        let mut isam = Isam2::new(Isam2Params::default());
        chain(&mut isam, 3);
        let noise = NoiseModel::isotropic(3, 0.1).unwrap();
        let step = Pose2::new(1.0, 0.0, 0.0);
        // Key 10 with an edge to the not-yet-added key 11: held back.
        let mut v = Values::new();
        v.insert(Key(10), Pose2::identity());
        v.insert(Key(11), Pose2::identity());
        let mut g = FactorGraph::new();
        g.add(BetweenFactor::new(Key(10), Key(11), step, noise.clone()).unwrap());
        let r = isam.update(&g, &v, &[]).unwrap();
        assert_eq!(r.held_back_variables, 2);
        assert_eq!(isam.held_back(), vec![Key(10), Key(11)]);
        // An edge to the solved chain anchors them.
        let mut g = FactorGraph::new();
        g.add(BetweenFactor::new(Key(2), Key(10), step, noise).unwrap());
        let r = isam.update(&g, &Values::new(), &[]).unwrap();
        assert_eq!(r.held_back_variables, 0);
    }

    #[test]
    fn a_failed_update_leaves_the_solver_as_it_was() {
        let mut isam = Isam2::new(Isam2Params::default());
        chain(&mut isam, 4);
        let before = isam.calculate_estimate();
        let (factors, cliques) = (isam.num_factors(), isam.num_cliques());
        // An unknown factor id, and a factor on a missing variable: refused up front.
        assert!(isam
            .update(&FactorGraph::new(), &Values::new(), &[FactorId(99)])
            .is_err());
        let mut g = FactorGraph::new();
        let noise = NoiseModel::isotropic(3, 0.1).unwrap();
        g.add(BetweenFactor::new(Key(3), Key(7), Pose2::identity(), noise).unwrap());
        assert!(isam.update(&g, &Values::new(), &[]).is_err());
        assert_eq!(isam.calculate_estimate(), before);
        assert_eq!((isam.num_factors(), isam.num_cliques()), (factors, cliques));
    }

    #[test]
    fn removing_and_marginalising_keep_the_rest_solved() {
        let mut isam = Isam2::new(Isam2Params::default());
        chain(&mut isam, 6);
        isam.marginalize(&[Key(0), Key(1)]).unwrap();
        assert!(!isam.contains(Key(0)) && isam.contains(Key(2)));
        isam.refine(5).unwrap();
        let p = isam.estimate(Key(5)).unwrap();
        assert!((p.as_pose2().unwrap().x - 5.0).abs() < 1e-6);
    }
}
