//! Linearisation of a factor graph into a sparse block Hessian, and its Cholesky solve.
//!
//! The structure (variable ordering, sparsity pattern, where each factor's blocks land, the
//! symbolic Cholesky factorisation) depends only on the graph, so it is built once per solve and
//! reused by every iteration; each iteration only refills the numbers. [`structure`] builds it
//! (validation and gauge, scalar layout, pattern, block targets, symbolic factorisation),
//! [`ordering`] orders the variables (AMD), and this module linearises and solves.

mod ordering;
mod structure;

pub(crate) use ordering::amd_order;

use crate::factor::{factor_cost, linearize_whitened};
use crate::{Factor, GraphError, Key, Matrix, Values, Variable};
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::{LltError, LltRegularization};
use faer::sparse::linalg::cholesky::SymbolicCholesky;
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Conj, MatMut, Par, Side};
use rayon::prelude::*;
use std::sync::Arc;

/// Per-factor scratch reused across iterations.
struct FactorWork {
    residual: Vec<f64>,
    jacobians: Vec<Matrix>,
    cost: f64,
}

/// The fixed structure of one graph's normal equations.
pub(crate) struct SparseSystem {
    factors: Vec<Arc<dyn Factor>>,
    /// Variable index → key (variables are indexed in key order).
    keys: Vec<Key>,
    /// Per factor: its variables' indices, in the factor's key order.
    factor_vars: Vec<Vec<usize>>,
    /// Variable index → first scalar column in the (permuted) system.
    offsets: Vec<usize>,
    dims: Vec<usize>,
    /// Scalar column → variable index (for naming a failed pivot).
    scalar_owner: Vec<usize>,
    n: usize,
    col_ptr: Vec<usize>,
    row_idx: Vec<usize>,
    /// Value index of each scalar diagonal entry.
    diag_pos: Vec<usize>,
    /// Per factor, per block pair `(i ≤ j)` of its variables (after ordering by position):
    /// the value index of the block's first row in each of its columns.
    block_cols: Vec<Vec<BlockTarget>>,
    symbolic: SymbolicCholesky<usize>,
    work: Vec<FactorWork>,
    /// The numbers of `H` (upper triangle, CSC) and `g = Jᵀr` at the last linearisation.
    pub hessian: Vec<f64>,
    pub gradient: Vec<f64>,
    l_values: Vec<f64>,
    mem: MemBuffer,
    par: Par,
}

/// Where a block `J_aᵀ J_b` goes.
pub(crate) struct BlockTarget {
    /// Local index (within the factor) of the row variable and of the column variable.
    a: usize,
    b: usize,
    diagonal: bool,
    /// Value index of the block's first row, per column of `b`.
    col_starts: Vec<usize>,
}

impl SparseSystem {
    /// Builds the structure for `factors` over `values`, checking that every factor's variables
    /// exist, every value is constrained, and every connected part has an absolute factor.
    pub fn new(factors: &[Arc<dyn Factor>], values: &Values) -> Result<Self, GraphError> {
        // 1. Which variables each factor touches, and the checks on them.
        let index = structure::GraphIndex::new(factors, values)?;
        // 2. The elimination order (AMD on the variable graph) and the scalar layout.
        let adj = ordering::variable_adjacency(index.keys.len(), &index.factor_vars);
        let position = amd_order(&adj)?;
        let layout = structure::ScalarLayout::new(&position, &index.dims);
        // 3. The upper-triangle CSC pattern and where each factor's blocks land in it.
        let pattern = structure::UpperPattern::new(&adj, &position, &layout, &index.dims);
        let block_cols = structure::block_targets(
            &index.factor_vars,
            &position,
            &pattern,
            &layout,
            &index.dims,
        );
        // 4. The symbolic Cholesky factorisation and its workspace.
        let (symbolic, mem, par) = structure::symbolic_cholesky(layout.n, &pattern)?;
        let work = factors
            .iter()
            .zip(&index.factor_vars)
            .map(|(f, vs)| FactorWork {
                residual: vec![0.0; f.dim()],
                jacobians: vs
                    .iter()
                    .map(|&v| Matrix::zeros(f.dim(), index.dims[v]))
                    .collect(),
                cost: 0.0,
            })
            .collect();
        let nnz = pattern.row_idx.len();
        let l_len = symbolic.len_val();
        let n = layout.n;
        Ok(Self {
            factors: factors.to_vec(),
            keys: index.keys,
            factor_vars: index.factor_vars,
            offsets: layout.offsets,
            dims: index.dims,
            scalar_owner: layout.scalar_owner,
            n,
            col_ptr: pattern.col_ptr,
            row_idx: pattern.row_idx,
            diag_pos: pattern.diag_pos,
            block_cols,
            symbolic,
            work,
            hessian: vec![0.0; nnz],
            gradient: vec![0.0; n],
            l_values: vec![0.0; l_len],
            mem,
            par,
        })
    }

    /// Variables in index order, taken from `values` (which must hold the same keys).
    pub fn variables(&self, values: &Values) -> Vec<Variable> {
        self.keys
            .iter()
            .map(|k| values.get(*k).cloned().expect("same keys"))
            .collect()
    }

    /// Puts variables back into a `Values`.
    pub fn to_values(&self, vars: &[Variable]) -> Values {
        let mut out = Values::new();
        for (k, v) in self.keys.iter().zip(vars) {
            out.insert(*k, v.clone());
        }
        out
    }

    /// Total cost at `vars` (no Jacobians).
    pub fn error(&self, vars: &[Variable]) -> Result<f64, GraphError> {
        let costs: Result<Vec<f64>, GraphError> = self
            .factors
            .par_iter()
            .zip(&self.factor_vars)
            .map(|(f, vs)| with_refs(vars, vs, |refs| factor_cost(f.as_ref(), refs)))
            .collect();
        Ok(costs?.iter().sum())
    }

    /// Linearises at `vars`: fills `hessian` and `gradient`; returns the total cost.
    pub fn linearize(&mut self, vars: &[Variable]) -> Result<f64, GraphError> {
        self.work
            .par_iter_mut()
            .zip(self.factors.par_iter())
            .zip(self.factor_vars.par_iter())
            .try_for_each(|((w, f), vs)| {
                w.cost = with_refs(vars, vs, |refs| {
                    linearize_whitened(f.as_ref(), refs, &mut w.residual, &mut w.jacobians)
                })?;
                Ok::<(), GraphError>(())
            })?;
        self.hessian.iter_mut().for_each(|v| *v = 0.0);
        self.gradient.iter_mut().for_each(|v| *v = 0.0);
        let mut total = 0.0;
        for ((w, vs), targets) in self
            .work
            .iter()
            .zip(&self.factor_vars)
            .zip(&self.block_cols)
        {
            total += w.cost;
            let m = w.residual.len();
            for (i, &v) in vs.iter().enumerate() {
                let j = &w.jacobians[i];
                let off = self.offsets[v];
                for c in 0..j.ncols() {
                    let mut s = 0.0;
                    for r in 0..m {
                        s += j[(r, c)] * w.residual[r];
                    }
                    self.gradient[off + c] += s;
                }
            }
            for t in targets {
                let ja = &w.jacobians[t.a];
                let jb = &w.jacobians[t.b];
                for (k, &start) in t.col_starts.iter().enumerate() {
                    let rows = if t.diagonal { k + 1 } else { ja.ncols() };
                    let colb = jb.column(k);
                    for ra in 0..rows {
                        let cola = ja.column(ra);
                        self.hessian[start + ra] += cola.dot(&colb);
                    }
                }
            }
        }
        Ok(total)
    }

    /// Solves `(H + λ·D) δ = −g` where `D` is the identity (`diagonal_damping` false) or
    /// `diag(H)` clamped to `[1e-6, 1e32]` (true). `δ` is returned per variable index.
    pub fn solve(&mut self, lambda: f64, diagonal_damping: bool) -> Result<Vec<f64>, GraphError> {
        let rhs = self.gradient.iter().map(|g| -g).collect();
        self.solve_with(lambda, diagonal_damping, rhs)
    }

    /// Solves `(H + λ·D) x = rhs` (`D` as in [`SparseSystem::solve`]), `rhs` in the system's
    /// scalar layout.
    pub fn solve_with(
        &mut self,
        lambda: f64,
        diagonal_damping: bool,
        mut x: Vec<f64>,
    ) -> Result<Vec<f64>, GraphError> {
        let mut a = self.hessian.clone();
        if lambda > 0.0 {
            for &p in &self.diag_pos {
                let d = if diagonal_damping {
                    self.hessian[p].clamp(1e-6, 1e32)
                } else {
                    1.0
                };
                a[p] += lambda * d;
            }
        }
        // SAFETY: `col_ptr` and `row_idx` are the pattern `new` built and checked with
        // `SymbolicSparseColMatRef::new_checked` (in `structure::symbolic_cholesky`); neither
        // changes after construction, so the invariants that check established still hold.
        let sym = unsafe {
            SymbolicSparseColMatRef::new_unchecked(
                self.n,
                self.n,
                &self.col_ptr,
                None,
                &self.row_idx,
            )
        };
        let mat = SparseColMatRef::new(sym, &a);
        let stack = MemStack::new(&mut self.mem);
        let llt = self
            .symbolic
            .factorize_numeric_llt(
                &mut self.l_values,
                mat,
                Side::Upper,
                LltRegularization::default(),
                self.par,
                stack,
                Default::default(),
            )
            .map_err(|e| {
                let LltError::NonPositivePivot { index } = e;
                GraphError::IndeterminateSystem {
                    key: self.keys[self.scalar_owner[index.min(self.n - 1)]],
                }
            })?;
        let stack = MemStack::new(&mut self.mem);
        llt.solve_in_place_with_conj(
            Conj::No,
            MatMut::from_column_major_slice_mut(&mut x, self.n, 1),
            self.par,
            stack,
        );
        if x.iter().any(|v| !v.is_finite()) {
            return Err(GraphError::NonFinite {
                what: "linear solve produced a non-finite step".into(),
            });
        }
        Ok(x)
    }

    /// The variables' keys, in index order.
    pub fn keys(&self) -> &[Key] {
        &self.keys
    }

    /// Variable index → its first scalar in the system's layout, and its dimension.
    pub fn scalar_range(&self, variable: usize) -> std::ops::Range<usize> {
        self.offsets[variable]..self.offsets[variable] + self.dims[variable]
    }

    /// The scalar size of the system.
    pub fn size(&self) -> usize {
        self.n
    }

    /// Factor `f` as last linearised: its whitened residual, Jacobian blocks and variable
    /// indices (in its key order).
    pub fn whitened(&self, f: usize) -> (&[f64], &[Matrix], &[usize]) {
        let w = &self.work[f];
        (&w.residual, &w.jacobians, &self.factor_vars[f])
    }

    /// The decrease of the quadratic model `½‖r‖²` predicted for `delta`:
    /// `−gᵀδ − ½ δᵀHδ` at the current linearisation.
    pub fn predicted_decrease(&self, delta: &[f64]) -> f64 {
        let g: f64 = self.gradient.iter().zip(delta).map(|(g, d)| g * d).sum();
        // H is stored as its upper triangle in compressed columns.
        let mut quad = 0.0;
        for c in 0..self.n {
            for p in self.col_ptr[c]..self.col_ptr[c + 1] {
                let r = self.row_idx[p];
                let h = self.hessian[p] * delta[r] * delta[c];
                quad += if r == c { h } else { 2.0 * h };
            }
        }
        -g - 0.5 * quad
    }

    /// `vars ⊕ δ`, with `δ` in the system's scalar layout.
    pub fn retract(&self, vars: &[Variable], delta: &[f64]) -> Vec<Variable> {
        vars.iter()
            .enumerate()
            .map(|(v, x)| x.retract(&delta[self.offsets[v]..self.offsets[v] + self.dims[v]]))
            .collect()
    }
}

/// Calls `f` with references to the variables `idx` of `vars`, without a heap allocation for
/// the common case of factors on at most eight variables.
pub(crate) fn with_refs<R>(
    vars: &[Variable],
    idx: &[usize],
    f: impl FnOnce(&[&Variable]) -> R,
) -> R {
    if idx.len() <= 8 && !idx.is_empty() {
        let mut buf: [&Variable; 8] = [&vars[idx[0]]; 8];
        for (slot, &i) in buf.iter_mut().zip(idx) {
            *slot = &vars[i];
        }
        f(&buf[..idx.len()])
    } else {
        let refs: Vec<&Variable> = idx.iter().map(|&i| &vars[i]).collect();
        f(&refs)
    }
}
