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

use crate::factor::linearize_whitened;
use crate::linear_container::LinearContainerFactor;
use crate::sparse::with_refs;
use crate::{ConditionedFactor, Factor, FactorGraph, GraphError, Key, Matrix, Values, Variable};
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::{cholesky_in_place, cholesky_in_place_scratch, LltError};
use faer::linalg::matmul::matmul;
use faer::linalg::triangular_solve::{
    solve_lower_triangular_in_place, solve_upper_triangular_in_place,
};
use faer::reborrow::*;
use faer::{Accum, Mat, MatMut, Par};
use std::collections::HashMap;
use std::sync::Arc;

const NONE: usize = usize::MAX;

/// Parameters of [`Isam2`] (defaults as GTSAM's `ISAM2Params`).
#[derive(Clone, Debug, PartialEq)]
pub struct Isam2Params {
    /// β: a variable is relinearised when `‖Δ_j‖∞` exceeds this.
    pub relinearize_threshold: f64,
    /// Check for relinearisation every this many updates (≥ 1).
    pub relinearize_skip: usize,
    /// α: back-substitution stops descending where Δ changed by no more than this.
    pub wildfire_threshold: f64,
    /// How the re-eliminated top is ordered (the variables of new factors always go last).
    pub ordering: TopOrdering,
}

/// Relaxed supernodes: most variables a merge may add to a front's separator …
const RELAX_EXTRA: usize = 2;
/// … and most frontal variables of a relaxed front.
const RELAX_FRONTALS: usize = 8;

/// Elimination ordering of the re-eliminated top of the Bayes tree.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum TopOrdering {
    /// Approximate minimum degree (general graphs).
    #[default]
    Amd,
    /// Insertion order of the variables. For time series whose factors span a bounded window
    /// (tracking), this keeps old variables out of the top: AMD, blind to time, may place an
    /// old variable above recent ones, and then every later update re-eliminates it.
    Insertion,
}

impl Default for Isam2Params {
    fn default() -> Self {
        Self {
            relinearize_threshold: 0.1,
            relinearize_skip: 10,
            wildfire_threshold: 0.001,
            ordering: TopOrdering::Amd,
        }
    }
}

/// Handle of a factor inside an [`Isam2`], for removing it later.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct FactorId(pub usize);

/// What one update did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct UpdateReport {
    /// Ids of the new factors, in the order given.
    pub factor_ids: Vec<FactorId>,
    /// Variables relinearised in this update.
    pub relinearized_variables: usize,
    /// Variables re-eliminated (the size of the removed top).
    pub reeliminated_variables: usize,
    /// Cliques created by the re-elimination.
    pub reeliminated_cliques: usize,
    /// Cliques whose Δ was recomputed in back-substitution.
    pub solved_cliques: usize,
    /// Variables held back because nothing constrains them yet.
    pub held_back_variables: usize,
    /// Cliques in the tree after the update.
    pub cliques: usize,
}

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
}

struct FactorSlot {
    factor: Arc<dyn Factor>,
    vars: Vec<usize>,
    /// `H = JᵀJ` (column-major, `m × m`, `m` = Σ dims) and `b = −Jᵀr` at Θ.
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

/// The result of partially eliminating a front: the conditional `L₁₁ᵀ δ_F + L₂₁ᵀ δ_S = d` and
/// the boundary factor `(H, b)` on the separator.
struct EliminatedFront {
    nf: usize,
    /// The factored front: `L₁₁` (lower triangle of the top-left block), `L₂₁` (bottom-left) and
    /// the boundary `H` (bottom-right); the top-right block is scratch.
    front: Mat<f64>,
    /// `d` (first `nf` entries) and the boundary `b` (the rest).
    b: Vec<f64>,
}

impl EliminatedFront {
    fn ns(&self) -> usize {
        self.front.nrows() - self.nf
    }
    fn l11(&self) -> faer::MatRef<'_, f64> {
        self.front.as_ref().submatrix(0, 0, self.nf, self.nf)
    }
    fn l21(&self) -> faer::MatRef<'_, f64> {
        self.front
            .as_ref()
            .submatrix(self.nf, 0, self.ns(), self.nf)
    }
    fn boundary_h(&self) -> faer::MatRef<'_, f64> {
        self.front
            .as_ref()
            .submatrix(self.nf, self.nf, self.ns(), self.ns())
    }
    fn d(&self) -> &[f64] {
        &self.b[..self.nf]
    }
    fn boundary_b(&self) -> &[f64] {
        &self.b[self.nf..]
    }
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
    key_slot: HashMap<Key, usize>,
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

/// Undo record for a failed update.
#[derive(Default)]
struct Undo {
    new_vars: Vec<usize>,
    new_factors: Vec<usize>,
    admitted_vars: Vec<usize>,
    admitted_factors: Vec<usize>,
    removed_factors: Vec<usize>,
    relinearized: Vec<(usize, Variable, Vec<f64>)>,
    refreshed_factors: Vec<(usize, Vec<f64>, Vec<f64>)>,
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
            key_slot: HashMap::new(),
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
            estimate: Values::new(),
            touched: Vec::new(),
            relin_candidates: std::collections::BTreeSet::new(),
            in_system_vars: 0,
        }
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
            if slot.in_system && slot.delta.iter().any(|d| d.abs() > beta) {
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

    /// Adds factors and variables, removes factors, and updates the estimate.
    pub fn update(
        &mut self,
        new_factors: &FactorGraph,
        new_values: &Values,
        remove: &[FactorId],
    ) -> Result<UpdateReport, GraphError> {
        self.update_inner(new_factors.factors(), new_values, remove, &[])
    }

    /// Marginalises variables out: each is eliminated from the linearisation of its factors at
    /// Θ, and the resulting Gaussian on its neighbours replaces those factors as a
    /// [`LinearContainerFactor`]. The variables are then gone from the solver. Exact for the
    /// linearised system; the neighbours' linearisation point is frozen in the new factor.
    pub fn marginalize(&mut self, keys: &[Key]) -> Result<UpdateReport, GraphError> {
        let m = self.slots_of(keys)?;
        self.ensure_scratch();
        for &v in &m {
            self.scratch[v] = 0;
        }
        let mut fs: Vec<usize> = m
            .iter()
            .flat_map(|&v| self.var(v).factors.iter().copied())
            .collect();
        fs.sort_unstable();
        fs.dedup();
        let mut neighbours: Vec<usize> = Vec::new();
        for &f in &fs {
            let vars = self.fac(f).vars.clone();
            for u in vars {
                if self.scratch[u] == NONE {
                    self.scratch[u] = 1;
                    neighbours.push(u);
                }
            }
        }
        for &u in m.iter().chain(&neighbours) {
            self.scratch[u] = NONE;
        }
        let mut new_factor: Vec<Arc<dyn Factor>> = Vec::new();
        let solved: Vec<usize> = fs
            .iter()
            .copied()
            .filter(|&f| self.fac(f).in_system)
            .collect();
        if !neighbours.is_empty() && !solved.is_empty() {
            // Joint information over [M, N] from the solved factors' cached linearisations.
            let order: Vec<usize> = m.iter().chain(&neighbours).copied().collect();
            let mut off = Vec::with_capacity(order.len());
            let mut n = 0;
            for &v in &order {
                self.scratch[v] = n;
                off.push(n);
                n += self.var(v).dim;
            }
            let nm: usize = m.iter().map(|&v| self.var(v).dim).sum();
            let mut h = Mat::<f64>::zeros(n, n);
            let mut b = vec![0.0; n];
            for &f in &solved {
                self.scatter_factor(f, h.as_mut(), &mut b);
            }
            for &v in &order {
                self.scratch[v] = NONE;
            }
            let e = self.partial_cholesky(h, b, nm, &m)?;
            let (h2, b2) = (e.boundary_h().to_owned(), e.boundary_b().to_vec());
            let keys_n: Vec<Key> = neighbours.iter().map(|&u| self.var(u).key).collect();
            let points: Vec<Variable> = neighbours
                .iter()
                .map(|&u| self.var(u).theta.clone())
                .collect();
            // Only the lower triangle of a boundary is kept up to date.
            let hn = Matrix::from_fn(h2.nrows(), h2.ncols(), |r, c| h2[(r.max(c), r.min(c))]);
            if let Some(lc) = LinearContainerFactor::from_information(keys_n, points, &hn, &b2)? {
                new_factor.push(Arc::new(lc));
            }
        }
        let remove: Vec<FactorId> = fs.iter().map(|&f| FactorId(f)).collect();
        self.update_inner(&new_factor, &Values::new(), &remove, &m)
    }

    /// Drops the variables `keys` by conditioning on their current estimate: every factor on
    /// them is replaced by a [`ConditionedFactor`] over its other variables (or removed when it
    /// has none). Unlike [`Isam2::marginalize`] no dense marginal appears over the neighbours,
    /// so a sliding window costs the same whatever the factors' reach; the dropped variables'
    /// remaining uncertainty is lost.
    pub fn condition(&mut self, keys: &[Key]) -> Result<UpdateReport, GraphError> {
        let m = self.slots_of(keys)?;
        let fixed: Vec<(Key, Variable)> = m
            .iter()
            .map(|&v| {
                let key = self.var(v).key;
                // Every live variable has an estimate (kept with the slots).
                let value = self
                    .estimate(key)
                    .unwrap_or_else(|| self.var(v).theta.clone());
                (key, value)
            })
            .collect();
        let mut fs: Vec<usize> = m
            .iter()
            .flat_map(|&v| self.var(v).factors.iter().copied())
            .collect();
        fs.sort_unstable();
        fs.dedup();
        let new_factors: Vec<Arc<dyn Factor>> = fs
            .iter()
            .filter(|&&f| self.fac(f).in_system)
            .filter_map(|&f| ConditionedFactor::new(Arc::clone(&self.fac(f).factor), &fixed))
            .map(|c| Arc::new(c) as Arc<dyn Factor>)
            .collect();
        let remove: Vec<FactorId> = fs.iter().map(|&f| FactorId(f)).collect();
        self.update_inner(&new_factors, &Values::new(), &remove, &m)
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

    /// Adds factor `f`'s cached information into `h`, `b` at the offsets in `scratch`.
    fn scatter_factor(&self, f: usize, mut h: MatMut<'_, f64>, b: &mut [f64]) {
        let fs = self.fac(f);
        let m = fs.b.len();
        let mut local = 0;
        for &vi in &fs.vars {
            let di = self.var(vi).dim;
            let oi = self.scratch[vi];
            let mut localj = 0;
            for &vj in &fs.vars {
                let dj = self.var(vj).dim;
                let oj = self.scratch[vj];
                for c in 0..dj {
                    for r in 0..di {
                        h[(oi + r, oj + c)] += fs.hess[(localj + c) * m + local + r];
                    }
                }
                localj += dj;
            }
            for r in 0..di {
                b[oi + r] += fs.b[local + r];
            }
            local += di;
        }
    }

    fn reserve_mem(&mut self, dim: usize) {
        let req = cholesky_in_place_scratch::<f64>(dim, Par::Seq, Default::default());
        if self.mem.len() < req.unaligned_bytes_required() + 256 {
            self.mem = MemBuffer::new(req.or(faer::dyn_stack::StackReq::new::<u8>(1 << 16)));
        }
    }

    fn linearize_factor(&self, f: &FactorSlot) -> Result<(Vec<f64>, Vec<f64>), GraphError> {
        let thetas: Vec<Variable> = f.vars.iter().map(|&v| self.var(v).theta.clone()).collect();
        let m = f.factor.dim();
        let mut r = vec![0.0; m];
        let mut js: Vec<Matrix> = thetas.iter().map(|t| Matrix::zeros(m, t.dim())).collect();
        let idx: Vec<usize> = (0..thetas.len()).collect();
        with_refs(&thetas, &idx, |refs| {
            linearize_whitened(f.factor.as_ref(), refs, &mut r, &mut js)
        })?;
        let n: usize = thetas.iter().map(|t| t.dim()).sum();
        let mut j = Matrix::zeros(m, n);
        let mut c = 0;
        for jb in &js {
            j.columns_mut(c, jb.ncols()).copy_from(jb);
            c += jb.ncols();
        }
        let h = j.transpose() * &j;
        let b = -(j.transpose() * crate::Vector::from_vec(r));
        Ok((h.as_slice().to_vec(), b.as_slice().to_vec()))
    }

    fn update_inner(
        &mut self,
        new_factors: &[Arc<dyn Factor>],
        new_values: &Values,
        remove: &[FactorId],
        forget: &[usize],
    ) -> Result<UpdateReport, GraphError> {
        // Validate before touching anything.
        new_values.check_finite()?;
        for (k, _) in new_values.iter() {
            if self.key_slot.contains_key(&k) {
                return Err(GraphError::WrongVariable {
                    key: k,
                    expected: "a new key (this variable already exists)".into(),
                });
            }
        }
        for (i, f) in new_factors.iter().enumerate() {
            for &k in f.keys() {
                if !self.key_slot.contains_key(&k) && !new_values.contains(k) {
                    return Err(GraphError::MissingVariable { factor: i, key: k });
                }
            }
        }
        let mut remove_slots: Vec<usize> = Vec::with_capacity(remove.len());
        for id in remove {
            if self.factors.get(id.0).is_none_or(|f| f.is_none()) {
                return Err(GraphError::LinearAlgebra(format!(
                    "factor id {} does not exist (already removed?)",
                    id.0
                )));
            }
            remove_slots.push(id.0);
        }
        remove_slots.sort_unstable();
        remove_slots.dedup();

        let mut undo = Undo::default();
        let mut report = UpdateReport::default();

        // 1. New variables and factors, held back until admitted.
        for (k, v) in new_values.iter() {
            let slot = VarSlot {
                key: k,
                dim: v.dim(),
                delta: vec![0.0; v.dim()],
                theta: v.clone(),
                clique: NONE,
                factors: Vec::new(),
                in_system: false,
                birth: self.births,
            };
            self.births += 1;
            let s = match self.free_vars.pop() {
                Some(s) => {
                    self.vars[s] = Some(slot);
                    s
                }
                None => {
                    self.vars.push(Some(slot));
                    self.vars.len() - 1
                }
            };
            self.key_slot.insert(k, s);
            self.touched.push(s);
            undo.new_vars.push(s);
        }
        self.ensure_scratch();
        for f in new_factors {
            let vars: Vec<usize> = f.keys().iter().map(|k| self.key_slot[k]).collect();
            let slot = FactorSlot {
                factor: Arc::clone(f),
                vars: vars.clone(),
                hess: Vec::new(),
                b: Vec::new(),
                in_system: false,
            };
            let s = match self.free_factors.pop() {
                Some(s) => {
                    self.factors[s] = Some(slot);
                    s
                }
                None => {
                    self.factors.push(Some(slot));
                    self.factors.len() - 1
                }
            };
            for &v in &vars {
                self.var_mut(v).factors.push(s);
            }
            self.pending.push(s);
            undo.new_factors.push(s);
            report.factor_ids.push(FactorId(s));
        }

        let mut affected: Vec<usize> = Vec::new();
        // 2. Removals.
        for &f in &remove_slots {
            let fs = self.factors[f].as_mut().expect("checked");
            if fs.in_system {
                fs.in_system = false;
                affected.extend(fs.vars.iter().copied());
            }
            undo.removed_factors.push(f);
        }

        // 3. Fluid relinearisation.
        self.update_count += 1;
        if self
            .update_count
            .is_multiple_of(self.params.relinearize_skip)
        {
            let beta = self.params.relinearize_threshold;
            // The candidates are exactly the in-system variables with some |Δ| > β, in slot
            // order, as a scan of every variable would find them.
            let relin: Vec<usize> = self
                .relin_candidates
                .iter()
                .copied()
                .filter(|&v| {
                    self.vars[v]
                        .as_ref()
                        .is_some_and(|s| s.in_system && s.delta.iter().any(|d| d.abs() > beta))
                })
                .collect();
            report.relinearized_variables = relin.len();
            let mut refresh: Vec<usize> = Vec::new();
            for &v in &relin {
                let slot = self.var_mut(v);
                let old_theta = slot.theta.clone();
                let old_delta = std::mem::replace(&mut slot.delta, vec![0.0; slot.dim]);
                slot.theta = old_theta.retract(&old_delta);
                undo.relinearized.push((v, old_theta, old_delta));
                self.touched.push(v);
                affected.push(v);
                refresh.extend(self.var(v).factors.iter().copied());
            }
            refresh.sort_unstable();
            refresh.dedup();
            for f in refresh {
                if !self.fac(f).in_system {
                    continue;
                }
                match self.linearize_factor(self.fac(f)) {
                    Ok((h, b)) => {
                        affected.extend(self.fac(f).vars.iter().copied());
                        let fs = self.factors[f].as_mut().expect("live");
                        let old_h = std::mem::replace(&mut fs.hess, h);
                        let old_b = std::mem::replace(&mut fs.b, b);
                        undo.refreshed_factors.push((f, old_h, old_b));
                    }
                    Err(e) => {
                        self.rollback(undo);
                        return Err(e);
                    }
                }
            }
        }

        // 4. Admission (new factors are linearised at the updated Θ) of held-back variables and factors.
        let result = self.admit(&mut undo, &mut affected, &remove_slots);
        if let Err(e) = result {
            self.rollback(undo);
            return Err(e);
        }
        let observed: Vec<usize> = undo
            .admitted_factors
            .iter()
            .flat_map(|&f| self.fac(f).vars.clone())
            .collect();

        // 5–8. Re-eliminate the affected top.
        match self.reeliminate(&affected, &observed, &mut report) {
            Ok(()) => {}
            Err(e) => {
                self.rollback(undo);
                return Err(e);
            }
        }
        // Commit removals and forgotten variables.
        for &f in &remove_slots {
            self.drop_factor(f);
        }
        for &v in forget {
            if self.vars[v].as_ref().is_some_and(|s| s.factors.is_empty()) {
                self.set_in_system(v, false);
                let key = self.var(v).key;
                self.key_slot.remove(&key);
                self.estimate.remove(key);
                self.vars[v] = None;
                self.free_vars.push(v);
            }
        }
        self.flush_touched();
        report.held_back_variables = self.key_slot.len() - self.in_system_vars;
        report.cliques = self.num_cliques();
        Ok(report)
    }

    fn drop_factor(&mut self, f: usize) {
        if let Some(fs) = self.factors[f].take() {
            if !fs.in_system {
                self.pending.retain(|&p| p != f);
            }
            for v in fs.vars {
                if let Some(vs) = self.vars[v].as_mut() {
                    vs.factors.retain(|&x| x != f);
                }
            }
            self.free_factors.push(f);
        }
    }

    fn rollback(&mut self, undo: Undo) {
        for (f, h, b) in undo.refreshed_factors {
            let fs = self.factors[f].as_mut().expect("live");
            fs.hess = h;
            fs.b = b;
        }
        for (v, theta, delta) in undo.relinearized {
            let s = self.var_mut(v);
            s.theta = theta;
            s.delta = delta;
            self.touched.push(v);
        }
        for f in undo.removed_factors {
            if let Some(fs) = self.factors[f].as_mut() {
                fs.in_system = !fs.hess.is_empty() && !undo.new_factors.contains(&f);
            }
        }
        for f in undo.admitted_factors {
            if let Some(fs) = self.factors[f].as_mut() {
                fs.in_system = false;
            }
        }
        for v in undo.admitted_vars {
            if self.vars[v].is_some() {
                self.set_in_system(v, false);
                self.var_mut(v).delta.iter_mut().for_each(|d| *d = 0.0);
            }
        }
        for f in undo.new_factors.into_iter().rev() {
            self.drop_factor(f);
        }
        for v in undo.new_vars.into_iter().rev() {
            if let Some(vs) = self.vars[v].take() {
                self.key_slot.remove(&vs.key);
                self.estimate.remove(vs.key);
                self.free_vars.push(v);
            }
        }
        self.flush_touched();
        self.update_count = self.update_count.saturating_sub(1);
        self.pending = (0..self.factors.len())
            .filter(|&f| self.factors[f].as_ref().is_some_and(|s| !s.in_system))
            .collect();
    }

    /// Admits held-back variables whose part of the graph is now constrained, and the held-back
    /// factors whose variables are all admitted; linearises the admitted factors.
    fn admit(
        &mut self,
        undo: &mut Undo,
        affected: &mut Vec<usize>,
        removing: &[usize],
    ) -> Result<(), GraphError> {
        let pending_factors: Vec<usize> = self
            .pending
            .iter()
            .copied()
            .filter(|f| !removing.contains(f))
            .collect();
        if pending_factors.is_empty() {
            return Ok(());
        }
        // Union-find over held-back variables through held-back factors.
        let mut parent: HashMap<usize, usize> = HashMap::new();
        fn root(p: &mut HashMap<usize, usize>, mut x: usize) -> usize {
            while let Some(&q) = p.get(&x) {
                if q == x {
                    break;
                }
                x = q;
            }
            x
        }
        for &f in &pending_factors {
            let held: Vec<usize> = self
                .fac(f)
                .vars
                .iter()
                .copied()
                .filter(|&v| !self.var(v).in_system)
                .collect();
            for &v in &held {
                parent.entry(v).or_insert(v);
            }
            for w in held.windows(2) {
                let (a, b) = (root(&mut parent, w[0]), root(&mut parent, w[1]));
                if a != b {
                    parent.insert(a, b);
                }
            }
        }
        let mut anchored: HashMap<usize, bool> = HashMap::new();
        for &f in &pending_factors {
            let fs = self.fac(f);
            let touches_system = fs.vars.iter().any(|&v| self.var(v).in_system);
            let anchors = touches_system || fs.factor.anchors_gauge();
            if let Some(&v) = fs.vars.iter().find(|&&v| !self.var(v).in_system) {
                let r = root(&mut parent, v);
                *anchored.entry(r).or_insert(false) |= anchors;
            }
        }
        let held: Vec<usize> = parent.keys().copied().collect();
        let mut admitted_vars: Vec<usize> = held
            .into_iter()
            .filter(|&v| {
                anchored
                    .get(&root(&mut parent, v))
                    .copied()
                    .unwrap_or(false)
            })
            .collect();
        admitted_vars.sort_unstable();
        for &v in &admitted_vars {
            self.set_in_system(v, true);
            undo.admitted_vars.push(v);
        }
        for &f in &pending_factors {
            if self.fac(f).vars.iter().all(|&v| self.var(v).in_system) {
                let (h, b) = self.linearize_factor(self.fac(f))?;
                let fs = self.factors[f].as_mut().expect("live");
                fs.hess = h;
                fs.b = b;
                fs.in_system = true;
                affected.extend(fs.vars.iter().copied());
                undo.admitted_factors.push(f);
            }
        }
        if !undo.admitted_factors.is_empty() {
            let admitted = &undo.admitted_factors;
            self.pending.retain(|f| !admitted.contains(f));
        }
        Ok(())
    }

    /// Steps 5–9: remove the top holding `affected`, re-eliminate it, re-attach the orphans and
    /// back-substitute.
    fn reeliminate(
        &mut self,
        affected: &[usize],
        observed: &[usize],
        report: &mut UpdateReport,
    ) -> Result<(), GraphError> {
        if affected.is_empty() {
            return Ok(());
        }
        self.ensure_scratch();
        // Top cliques: those of affected variables and all their ancestors.
        let mut top_cliques: Vec<usize> = Vec::new();
        let mut top_vars: Vec<usize> = Vec::new();
        let seen_var = |v: usize, scratch: &mut Vec<usize>, out: &mut Vec<usize>| {
            if scratch[v] == NONE {
                scratch[v] = 0;
                out.push(v);
            }
        };
        for &v in affected {
            let c0 = self.var(v).clique;
            if c0 == NONE {
                seen_var(v, &mut self.scratch, &mut top_vars);
                continue;
            }
            let mut c = c0;
            while c != NONE && !self.clique_mark[c] {
                self.clique_mark[c] = true;
                top_cliques.push(c);
                c = self.clique(c).parent;
            }
        }
        for &c in &top_cliques {
            for &v in &self.cliques[c].as_ref().expect("live").frontals {
                seen_var(v, &mut self.scratch, &mut top_vars);
            }
        }
        // Variables that lost all their solved factors leave the system.
        let mut dropped: Vec<usize> = Vec::new();
        top_vars.retain(|&v| {
            let keep = self.var(v).factors.iter().any(|&f| self.fac(f).in_system);
            if !keep {
                dropped.push(v);
            }
            keep
        });
        for &v in &dropped {
            self.scratch[v] = NONE;
        }
        // Orphans: children of top cliques not in the top.
        let mut orphans: Vec<usize> = Vec::new();
        for &c in &top_cliques {
            for &ch in &self.clique(c).children {
                if !self.clique_mark[ch] {
                    orphans.push(ch);
                }
            }
        }
        for &c in &top_cliques {
            self.clique_mark[c] = false;
        }
        // Factors wholly inside the top.
        let mut items_f: Vec<usize> = Vec::new();
        for &v in &top_vars {
            for &f in &self.var(v).factors {
                let fs = self.fac(f);
                if fs.in_system
                    && fs.vars.iter().all(|&u| self.scratch[u] != NONE)
                    && fs.vars[0] == v
                {
                    items_f.push(f);
                }
            }
        }
        // Factors are listed once: under their first variable. (A factor whose first variable
        // is outside the top is not wholly inside it.)
        for &v in &top_vars {
            self.scratch[v] = NONE;
        }

        // Constrained ordering: AMD on the unconstrained variables, then the observed ones.
        let order = self.constrained_order(&top_vars, observed, &items_f, &orphans)?;
        for (p, &v) in order.iter().enumerate() {
            self.scratch[v] = p;
        }
        let result = self.eliminate(&order, &items_f, &orphans);
        for &v in &order {
            self.scratch[v] = NONE;
            self.scratch2[v] = NONE;
        }
        let mut new_cliques = result?;
        report.reeliminated_variables = order.len();
        report.reeliminated_cliques = new_cliques.len();

        // Commit: drop the top, insert the new cliques, re-attach orphans.
        for &c in &top_cliques {
            self.cliques[c] = None;
            self.free_cliques.push(c);
        }
        for &v in &dropped {
            self.set_in_system(v, false);
            let s = self.var_mut(v);
            s.clique = NONE;
            s.delta.iter_mut().for_each(|d| *d = 0.0);
        }
        let mut ids = Vec::with_capacity(new_cliques.len());
        for nc in new_cliques.iter_mut() {
            let e = nc.numeric.take().expect("eliminated");
            let clique = Clique {
                frontals: std::mem::take(&mut nc.frontals),
                separator: std::mem::take(&mut nc.separator),
                elim: e,
                parent: NONE,
                children: Vec::new(),
            };
            let id = match self.free_cliques.pop() {
                Some(id) => {
                    self.cliques[id] = Some(clique);
                    id
                }
                None => {
                    self.cliques.push(Some(clique));
                    self.cliques.len() - 1
                }
            };
            ids.push(id);
        }
        for (i, nc) in new_cliques.iter().enumerate() {
            let id = ids[i];
            for &v in &self.clique(id).frontals.clone() {
                self.var_mut(v).clique = id;
            }
            let children: Vec<usize> = nc
                .children
                .iter()
                .map(|&c| ids[c])
                .chain(nc.orphans.iter().copied())
                .collect();
            for &ch in &children {
                self.cliques[ch].as_mut().expect("live").parent = id;
            }
            self.cliques[id].as_mut().expect("live").children = children;
        }

        // Back-substitution: new cliques top-down (reverse creation), then wildfire into orphans.
        let mut solved = 0;
        for &id in ids.iter().rev() {
            self.solve_clique(id);
            solved += 1;
        }
        let mut stack: Vec<usize> = new_cliques
            .iter()
            .flat_map(|nc| nc.orphans.iter().copied())
            .collect();
        let alpha = self.params.wildfire_threshold;
        while let Some(c) = stack.pop() {
            let change = self.solve_clique(c);
            solved += 1;
            if change > alpha {
                stack.extend(self.clique(c).children.iter().copied());
            }
        }
        report.solved_cliques = solved;
        Ok(())
    }

    /// Back-substitutes the whole tree (no wildfire cut-off), so that Δ is the exact solution of
    /// the current linear system. Returns the number of cliques solved.
    pub fn backsubstitute_all(&mut self) -> usize {
        let mut stack: Vec<usize> = (0..self.cliques.len())
            .filter(|&c| self.cliques[c].as_ref().is_some_and(|k| k.parent == NONE))
            .collect();
        let mut solved = 0;
        while let Some(c) = stack.pop() {
            self.solve_clique(c);
            solved += 1;
            stack.extend(self.clique(c).children.iter().copied());
        }
        self.flush_touched();
        solved
    }

    /// Convergence iterations at the end of a run: a full back-substitution, then an update with
    /// no new factors that relinearises what moved by more than β, repeated until nothing is
    /// relinearised (at most `max_iterations` times). Returns the iterations done.
    pub fn refine(&mut self, max_iterations: usize) -> Result<usize, GraphError> {
        let saved = self.params.clone();
        self.params.relinearize_skip = 1;
        let mut done = 0;
        let result = (|| {
            for _ in 0..max_iterations {
                self.backsubstitute_all();
                let r = self.update(&FactorGraph::new(), &Values::new(), &[])?;
                done += 1;
                if r.relinearized_variables == 0 {
                    break;
                }
            }
            self.backsubstitute_all();
            Ok(done)
        })();
        self.params = saved;
        result
    }

    /// Solves one clique's conditional for its frontal Δ; returns the largest change.
    fn solve_clique(&mut self, c: usize) -> f64 {
        let cl = self.cliques[c].as_ref().expect("live");
        let e = &cl.elim;
        let nf = e.nf;
        // Small fronts (the common case) use stack buffers.
        let mut rhs_stack = [0.0; 64];
        let mut rhs_heap = Vec::new();
        let rhs: &mut [f64] = if nf <= 64 {
            &mut rhs_stack[..nf]
        } else {
            rhs_heap.resize(nf, 0.0);
            &mut rhs_heap
        };
        rhs.copy_from_slice(e.d());
        if !cl.separator.is_empty() {
            let ns = e.ns();
            let mut ds_stack = [0.0; 64];
            let mut ds_heap = Vec::new();
            let ds: &mut [f64] = if ns <= 64 {
                &mut ds_stack[..ns]
            } else {
                ds_heap.resize(ns, 0.0);
                &mut ds_heap
            };
            let mut o = 0;
            for &v in &cl.separator {
                let d = &self.var(v).delta;
                ds[o..o + d.len()].copy_from_slice(d);
                o += d.len();
            }
            matmul(
                MatMut::from_column_major_slice_mut(rhs, nf, 1),
                Accum::Add,
                e.l21().transpose(),
                faer::MatRef::from_column_major_slice(ds, ns, 1),
                -1.0,
                Par::Seq,
            );
        }
        solve_upper_triangular_in_place(
            e.l11().transpose(),
            MatMut::from_column_major_slice_mut(rhs, nf, 1),
            Par::Seq,
        );
        let mut off = 0;
        let mut change: f64 = 0.0;
        for &v in &cl.frontals {
            let s = self.vars[v].as_mut().expect("live");
            for (d, new) in s.delta.iter_mut().zip(&rhs[off..off + s.dim]) {
                change = change.max((*d - new).abs());
                *d = *new;
            }
            off += s.dim;
            self.touched.push(v);
        }
        change
    }

    /// AMD over the unconstrained top variables followed by AMD over the observed ones.
    fn constrained_order(
        &mut self,
        top: &[usize],
        observed: &[usize],
        items_f: &[usize],
        orphans: &[usize],
    ) -> Result<Vec<usize>, GraphError> {
        // Group: 0 unconstrained, 1 observed (last); scratch2 holds the group, then the local index.
        for &v in top {
            self.scratch2[v] = 0;
        }
        for &v in observed {
            if self.scratch2[v] == 0 {
                self.scratch2[v] = 1;
            }
        }
        let groups: Vec<Vec<usize>> = (0..2)
            .map(|g| {
                top.iter()
                    .copied()
                    .filter(|&v| self.scratch2[v] == g)
                    .collect()
            })
            .collect();
        for &v in top {
            self.scratch2[v] = NONE;
        }
        let mut order = Vec::with_capacity(top.len());
        for members in groups {
            if members.is_empty() {
                continue;
            }
            if self.params.ordering == TopOrdering::Insertion {
                let mut m = members;
                m.sort_by_key(|&v| self.var(v).birth);
                order.extend(m);
                continue;
            }
            for (i, &v) in members.iter().enumerate() {
                self.scratch2[v] = i;
            }
            let local = &self.scratch2;
            let mut adj: Vec<Vec<usize>> = (0..members.len()).map(|i| vec![i]).collect();
            let mut connect = |vars: &[usize]| {
                let l: Vec<usize> = vars
                    .iter()
                    .map(|&v| local[v])
                    .filter(|&i| i != NONE)
                    .collect();
                for &a in &l {
                    for &b in &l {
                        if a != b {
                            adj[a].push(b);
                        }
                    }
                }
            };
            for &f in items_f {
                connect(&self.fac(f).vars);
            }
            for &o in orphans {
                connect(&self.clique(o).separator);
            }
            for l in adj.iter_mut() {
                l.sort_unstable();
                l.dedup();
            }
            for &v in &members {
                self.scratch2[v] = NONE;
            }
            let pos = crate::sparse::amd_order(&adj)?;
            let mut by_pos = vec![0usize; members.len()];
            for (i, &p) in pos.iter().enumerate() {
                by_pos[p] = members[i];
            }
            order.extend(by_pos);
        }
        Ok(order)
    }

    /// Symbolic and numeric multifrontal elimination of `order` (positions in `scratch`).
    fn eliminate(
        &mut self,
        order: &[usize],
        items_f: &[usize],
        orphans: &[usize],
    ) -> Result<Vec<NewClique>, GraphError> {
        let n = order.len();
        let pos_of = |s: &Vec<usize>, v: usize| s[v];
        // Assign items to their first-eliminated variable.
        let mut assigned: Vec<Vec<Item>> = vec![Vec::new(); n];
        for &f in items_f {
            let p = self
                .fac(f)
                .vars
                .iter()
                .map(|&v| pos_of(&self.scratch, v))
                .min()
                .expect("non-empty factor");
            assigned[p].push(Item::Factor(f));
        }
        for &o in orphans {
            let p = self
                .clique(o)
                .separator
                .iter()
                .map(|&v| pos_of(&self.scratch, v))
                .min()
                .expect("orphan has a separator");
            assigned[p].push(Item::Orphan(o));
        }
        // Symbolic: patterns and supernodes.
        let mut cliques: Vec<NewClique> = Vec::new();
        let mut waiting: Vec<Vec<usize>> = vec![Vec::new(); n]; // new cliques whose separator starts at p
        for p in 0..n {
            let v = order[p];
            let mut pat: Vec<usize> = vec![p];
            for it in &assigned[p] {
                match *it {
                    Item::Factor(f) => {
                        pat.extend(self.fac(f).vars.iter().map(|&u| self.scratch[u]))
                    }
                    Item::Orphan(o) => {
                        pat.extend(self.clique(o).separator.iter().map(|&u| self.scratch[u]))
                    }
                }
            }
            let children = std::mem::take(&mut waiting[p]);
            for &c in &children {
                pat.extend(cliques[c].separator.iter().map(|&u| self.scratch[u]));
            }
            pat.sort_unstable();
            pat.dedup();
            debug_assert!(pat[0] == p);
            let sep: Vec<usize> = pat[1..].iter().map(|&q| order[q]).collect();
            let items = std::mem::take(&mut assigned[p]);
            // Fundamental supernodes (the child's separator is exactly this pattern), relaxed:
            // also merge when the pattern adds at most RELAX_EXTRA variables to the child's
            // separator, up to RELAX_FRONTALS frontals. The explicit zeros cost little, and
            // fewer, larger fronts save most of the assembly on banded (time-series) graphs.
            let merge = children
                .iter()
                .copied()
                .filter(|&c| {
                    let k = &cliques[c];
                    k.separator.len() == pat.len()
                        || (k.frontals.len() < RELAX_FRONTALS
                            && k.separator.len() + RELAX_EXTRA >= pat.len())
                })
                .max_by_key(|&c| cliques[c].separator.len());
            let idx = match merge {
                Some(c) => {
                    let k = &mut cliques[c];
                    k.frontals.push(v);
                    k.separator = sep;
                    k.items.extend(items);
                    k.children
                        .extend(children.iter().copied().filter(|&x| x != c));
                    c
                }
                None => {
                    cliques.push(NewClique {
                        frontals: vec![v],
                        separator: sep,
                        items,
                        children,
                        orphans: Vec::new(),
                        numeric: None,
                    });
                    cliques.len() - 1
                }
            };
            for it in &cliques[idx].items {
                if let Item::Orphan(o) = *it {
                    if !cliques[idx].orphans.contains(&o) {
                        // Recorded below.
                    }
                }
            }
            if let Some(&first) = pat.get(1) {
                waiting[first].push(idx);
            }
        }
        for k in cliques.iter_mut() {
            k.orphans = k
                .items
                .iter()
                .filter_map(|it| {
                    if let Item::Orphan(o) = *it {
                        Some(o)
                    } else {
                        None
                    }
                })
                .collect();
        }
        // Numeric, children first: order cliques by their last frontal's position.
        let mut by_done: Vec<usize> = (0..cliques.len()).collect();
        by_done
            .sort_unstable_by_key(|&c| self.scratch[*cliques[c].frontals.last().expect("frontal")]);
        // Offsets within a front go in a second scratch map.
        for &c in &by_done {
            let k = &cliques[c];
            let mut dim = 0;
            for &v in k.frontals.iter().chain(&k.separator) {
                self.scratch2[v] = dim;
                dim += self.var(v).dim;
            }
            let offset = &self.scratch2;
            let nf: usize = k.frontals.iter().map(|&v| self.var(v).dim).sum();
            let mut front = Mat::<f64>::zeros(dim, dim);
            let mut b = vec![0.0; dim];
            for it in &k.items {
                match *it {
                    Item::Factor(f) => {
                        let fs = self.fac(f);
                        let m = fs.b.len();
                        add_symmetric_lower(
                            &mut front,
                            &mut b,
                            &fs.vars,
                            |r, c| fs.hess[c * m + r],
                            &fs.b,
                            offset,
                            |v| self.var(v).dim,
                        );
                    }
                    Item::Orphan(o) => {
                        let cl = self.clique(o);
                        add_boundary(
                            &mut front,
                            &mut b,
                            &cl.separator,
                            cl.elim.boundary_h(),
                            cl.elim.boundary_b(),
                            offset,
                            |v| self.var(v).dim,
                        );
                    }
                }
            }
            for &ch in &k.children {
                let e = cliques[ch]
                    .numeric
                    .as_ref()
                    .expect("child eliminated first");
                add_boundary(
                    &mut front,
                    &mut b,
                    &cliques[ch].separator,
                    e.boundary_h(),
                    e.boundary_b(),
                    offset,
                    |v| self.var(v).dim,
                );
            }
            let e = self.partial_cholesky(front, b, nf, &k.frontals)?;
            cliques[c].numeric = Some(e);
        }
        // Return the cliques children-first (a merged clique can be created early and finish
        // late), so that reverse order is a valid top-down order.
        let mut rank = vec![0usize; cliques.len()];
        for (r, &c) in by_done.iter().enumerate() {
            rank[c] = r;
        }
        let mut slots: Vec<Option<NewClique>> = cliques.into_iter().map(Some).collect();
        let mut sorted: Vec<NewClique> = by_done
            .iter()
            .map(|&c| slots[c].take().expect("each once"))
            .collect();
        for k in sorted.iter_mut() {
            for ch in k.children.iter_mut() {
                *ch = rank[*ch];
            }
        }
        Ok(sorted)
    }

    /// Partial Cholesky of a front: returns `L₁₁`, `L₂₁`, `d = L₁₁⁻¹b₁`, and the boundary
    /// `(A₂₂ − L₂₁L₂₁ᵀ, b₂ − L₂₁d)`.
    fn partial_cholesky(
        &mut self,
        mut front: Mat<f64>,
        mut b: Vec<f64>,
        nf: usize,
        frontals: &[usize],
    ) -> Result<EliminatedFront, GraphError> {
        let n = front.nrows();
        let ns = n - nf;
        self.reserve_mem(nf);
        {
            let (top, rest) = front.as_mut().split_at_row_mut(nf);
            let (mut l11, _) = top.split_at_col_mut(nf);
            if let Err(LltError::NonPositivePivot { index }) = cholesky_in_place(
                l11.rb_mut(),
                Default::default(),
                Par::Seq,
                MemStack::new(&mut self.mem),
                Default::default(),
            ) {
                let mut acc = 0;
                let mut key = self.var(frontals[0]).key;
                for &v in frontals {
                    if index < acc + self.var(v).dim {
                        key = self.var(v).key;
                        break;
                    }
                    acc += self.var(v).dim;
                }
                return Err(GraphError::IndeterminateSystem { key });
            }
            let (mut l21, mut a22) = rest.split_at_col_mut(nf);
            if ns > 0 {
                solve_lower_triangular_in_place(l11.rb(), l21.rb_mut().transpose_mut(), Par::Seq);
                // Only the lower triangle of the Schur complement is used.
                faer::linalg::matmul::triangular::matmul(
                    a22.rb_mut(),
                    faer::linalg::matmul::triangular::BlockStructure::TriangularLower,
                    Accum::Add,
                    l21.rb(),
                    faer::linalg::matmul::triangular::BlockStructure::Rectangular,
                    l21.rb().transpose(),
                    faer::linalg::matmul::triangular::BlockStructure::Rectangular,
                    -1.0,
                    Par::Seq,
                );
            }
            let (b1, b2) = b.split_at_mut(nf);
            solve_lower_triangular_in_place(
                l11.rb(),
                MatMut::from_column_major_slice_mut(b1, nf, 1),
                Par::Seq,
            );
            if ns > 0 {
                matmul(
                    MatMut::from_column_major_slice_mut(b2, ns, 1),
                    Accum::Add,
                    l21.rb(),
                    faer::MatRef::from_column_major_slice(b1, nf, 1),
                    -1.0,
                    Par::Seq,
                );
            }
        }
        if b.iter().any(|v| !v.is_finite()) {
            return Err(GraphError::NonFinite {
                what: format!("elimination of variable {}", self.var(frontals[0]).key),
            });
        }
        Ok(EliminatedFront { nf, front, b })
    }
}

fn add_boundary(
    front: &mut Mat<f64>,
    b: &mut [f64],
    vars: &[usize],
    h: faer::MatRef<'_, f64>,
    hb: &[f64],
    offset: &[usize],
    dim: impl Fn(usize) -> usize,
) {
    // Boundaries keep only their lower triangle.
    add_symmetric_lower(
        front,
        b,
        vars,
        |r, c| h[(r.max(c), r.min(c))],
        hb,
        offset,
        dim,
    );
}

/// Adds a symmetric matrix over `vars` (entries from `h(row, col)`, row ≥ col read) and its
/// vector into the lower triangle of `front` at the variables' offsets. Fronts are used through
/// their lower triangle only, so half the entries are never written.
fn add_symmetric_lower(
    front: &mut Mat<f64>,
    b: &mut [f64],
    vars: &[usize],
    h: impl Fn(usize, usize) -> f64,
    hb: &[f64],
    offset: &[usize],
    dim: impl Fn(usize) -> usize,
) {
    let mut lj = 0;
    for &vj in vars {
        let (oj, dj) = (offset[vj], dim(vj));
        for c in 0..dj {
            let col = front.col_as_slice_mut(oj + c);
            let mut li = 0;
            for &vi in vars {
                let (oi, di) = (offset[vi], dim(vi));
                if oi + di > oj + c {
                    // Rows at or below the diagonal of this column.
                    let r0 = (oj + c).saturating_sub(oi);
                    for r in r0..di {
                        col[oi + r] += h(li + r, lj + c);
                    }
                }
                li += di;
            }
        }
        for r in 0..dj {
            b[oj + r] += hb[lj + r];
        }
        lj += dj;
    }
}
