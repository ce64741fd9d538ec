//! Linearisation of a factor graph into a sparse block Hessian, and its Cholesky solve.
//!
//! The structure (variable ordering, sparsity pattern, where each factor's blocks land, the
//! symbolic Cholesky factorisation) depends only on the graph, so it is built once per solve and
//! reused by every iteration; each iteration only refills the numbers.

use crate::factor::{factor_cost, linearize_whitened};
use crate::{Factor, GraphError, Key, Matrix, Values, Variable};
use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::linalg::cholesky::llt::factor::{LltError, LltRegularization};
use faer::sparse::linalg::amd;
use faer::sparse::linalg::cholesky::{
    factorize_symbolic_cholesky, CholeskySymbolicParams, SymbolicCholesky, SymmetricOrdering,
};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Conj, MatMut, Par, Side};
use rayon::prelude::*;
use std::collections::HashMap;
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
struct BlockTarget {
    /// Local index (within the factor) of the row variable and of the column variable.
    a: usize,
    b: usize,
    diagonal: bool,
    /// Value index of the block's first row, per column of `b`.
    col_starts: Vec<usize>,
}

fn union_find_root(parent: &mut [usize], mut i: usize) -> usize {
    while parent[i] != i {
        parent[i] = parent[parent[i]];
        i = parent[i];
    }
    i
}

impl SparseSystem {
    /// Builds the structure for `factors` over `values`, checking that every factor's variables
    /// exist, every value is constrained, and every connected part has an absolute factor.
    pub fn new(factors: &[Arc<dyn Factor>], values: &Values) -> Result<Self, GraphError> {
        if factors.is_empty() {
            return Err(GraphError::EmptyGraph);
        }
        values.check_finite()?;
        let keys: Vec<Key> = values.keys().collect();
        let key_index: HashMap<Key, usize> =
            keys.iter().enumerate().map(|(i, k)| (*k, i)).collect();
        let nv = keys.len();
        let dims: Vec<usize> = values.iter().map(|(_, v)| v.dim()).collect();

        let mut factor_vars = Vec::with_capacity(factors.len());
        let mut touched = vec![false; nv];
        let mut parent: Vec<usize> = (0..nv).collect();
        let mut anchored = vec![false; nv];
        for (fi, f) in factors.iter().enumerate() {
            let mut vs = Vec::with_capacity(f.keys().len());
            for &k in f.keys() {
                let v = *key_index
                    .get(&k)
                    .ok_or(GraphError::MissingVariable { factor: fi, key: k })?;
                touched[v] = true;
                vs.push(v);
            }
            for w in vs.windows(2) {
                let (ra, rb) = (
                    union_find_root(&mut parent, w[0]),
                    union_find_root(&mut parent, w[1]),
                );
                if ra != rb {
                    parent[ra] = rb;
                }
            }
            if f.anchors_gauge() {
                if let Some(&v) = vs.first() {
                    anchored[v] = true;
                }
            }
            factor_vars.push(vs);
        }
        if let Some(v) = touched.iter().position(|t| !t) {
            return Err(GraphError::UnconstrainedVariable { key: keys[v] });
        }
        // Gauge: every connected part needs an absolute factor.
        let mut part_anchored = vec![false; nv];
        let mut part_size = vec![0usize; nv];
        for (v, &a) in anchored.iter().enumerate() {
            let r = union_find_root(&mut parent, v);
            part_size[r] += 1;
            part_anchored[r] |= a;
        }
        for (v, &key) in keys.iter().enumerate() {
            let r = union_find_root(&mut parent, v);
            if !part_anchored[r] {
                return Err(GraphError::FreeGauge {
                    key,
                    size: part_size[r],
                });
            }
        }

        // Variable adjacency (each variable lists itself too) for the ordering.
        let mut adj: Vec<Vec<usize>> = (0..nv).map(|v| vec![v]).collect();
        for vs in &factor_vars {
            for &a in vs {
                for &b in vs {
                    if a != b {
                        adj[a].push(b);
                    }
                }
            }
        }
        for l in adj.iter_mut() {
            l.sort_unstable();
            l.dedup();
        }
        let position = amd_order(&adj)?;

        // Scalar layout in elimination order.
        let mut by_pos = vec![0usize; nv];
        for (v, &p) in position.iter().enumerate() {
            by_pos[p] = v;
        }
        let mut offsets = vec![0usize; nv];
        let mut n = 0;
        let mut scalar_owner = Vec::new();
        for &v in &by_pos {
            offsets[v] = n;
            n += dims[v];
            scalar_owner.extend(std::iter::repeat_n(v, dims[v]));
        }

        // Upper CSC pattern: column variable b has rows of every neighbour a with pos(a) ≤ pos(b).
        let mut col_ptr = Vec::with_capacity(n + 1);
        let mut row_idx = Vec::new();
        let mut rel: HashMap<(usize, usize), usize> = HashMap::new(); // (a,b) → row offset in b's columns
        col_ptr.push(0);
        let mut diag_pos = vec![0usize; n];
        for &b in &by_pos {
            let mut rows: Vec<usize> = adj[b]
                .iter()
                .copied()
                .filter(|&a| position[a] < position[b])
                .collect();
            rows.sort_unstable_by_key(|&a| position[a]);
            let mut r = 0;
            for &a in &rows {
                rel.insert((a, b), r);
                r += dims[a];
            }
            rel.insert((b, b), r);
            for k in 0..dims[b] {
                for &a in &rows {
                    row_idx.extend(offsets[a]..offsets[a] + dims[a]);
                }
                row_idx.extend(offsets[b]..=offsets[b] + k);
                diag_pos[offsets[b] + k] = row_idx.len() - 1;
                col_ptr.push(row_idx.len());
            }
        }

        let mut block_cols = Vec::with_capacity(factors.len());
        for vs in &factor_vars {
            let mut targets = Vec::new();
            for i in 0..vs.len() {
                for j in i..vs.len() {
                    let (mut a, mut b) = (i, j);
                    if position[vs[a]] > position[vs[b]] {
                        std::mem::swap(&mut a, &mut b);
                    }
                    let (va, vb) = (vs[a], vs[b]);
                    let r = rel[&(va, vb)];
                    let col_starts = (0..dims[vb])
                        .map(|k| col_ptr[offsets[vb] + k] + r)
                        .collect();
                    targets.push(BlockTarget {
                        a,
                        b,
                        diagonal: va == vb,
                        col_starts,
                    });
                }
            }
            block_cols.push(targets);
        }

        let sym = SymbolicSparseColMatRef::new_checked(n, n, &col_ptr, None, &row_idx);
        let symbolic = factorize_symbolic_cholesky(
            sym,
            Side::Upper,
            SymmetricOrdering::Identity,
            CholeskySymbolicParams::default(),
        )
        .map_err(|e| GraphError::LinearAlgebra(format!("symbolic factorisation: {e:?}")))?;
        // Measured on city10000 (2 cores): faer's sequential supernodal factorisation is ~2× faster
        // than its rayon one for pose-graph-sized fronts, so parallelism goes to linearisation.
        let par = Par::Seq;
        let req = StackReq::any_of(&[
            symbolic.factorize_numeric_llt_scratch::<f64>(par, Default::default()),
            symbolic.solve_in_place_scratch::<f64>(1, par),
        ]);
        let mem =
            MemBuffer::try_new(req).map_err(|e| GraphError::LinearAlgebra(format!("{e:?}")))?;
        let work = factors
            .iter()
            .zip(&factor_vars)
            .map(|(f, vs)| FactorWork {
                residual: vec![0.0; f.dim()],
                jacobians: vs
                    .iter()
                    .map(|&v| Matrix::zeros(f.dim(), dims[v]))
                    .collect(),
                cost: 0.0,
            })
            .collect();
        let nnz = row_idx.len();
        let l_len = symbolic.len_val();
        Ok(Self {
            factors: factors.to_vec(),
            keys,
            factor_vars,
            offsets,
            dims,
            scalar_owner,
            n,
            col_ptr,
            row_idx,
            diag_pos,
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
        let mut x: Vec<f64> = self.gradient.iter().map(|g| -g).collect();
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

/// Approximate minimum degree ordering of the variable graph: variable → elimination position.
pub(crate) fn amd_order(adj: &[Vec<usize>]) -> Result<Vec<usize>, GraphError> {
    let nv = adj.len();
    let mut col_ptr = Vec::with_capacity(nv + 1);
    let mut rows = Vec::new();
    col_ptr.push(0usize);
    for (c, l) in adj.iter().enumerate() {
        rows.extend(l.iter().copied().filter(|&r| r <= c));
        col_ptr.push(rows.len());
    }
    let sym = SymbolicSparseColMatRef::new_checked(nv, nv, &col_ptr, None, &rows);
    let mut perm = vec![0usize; nv];
    let mut perm_inv = vec![0usize; nv];
    let mut mem = MemBuffer::try_new(amd::order_scratch::<usize>(nv, rows.len()))
        .map_err(|e| GraphError::LinearAlgebra(format!("{e:?}")))?;
    amd::order(
        &mut perm,
        &mut perm_inv,
        sym,
        amd::Control::default(),
        MemStack::new(&mut mem),
    )
    .map_err(|e| GraphError::LinearAlgebra(format!("ordering: {e:?}")))?;
    // perm[new] = old, perm_inv[old] = new.
    Ok(perm_inv)
}
