//! Building a sparse system's fixed structure: the variables of each factor and the checks on
//! them (missing, unconstrained, free gauge), the scalar layout in elimination order, the
//! upper-triangle CSC pattern, where each factor's blocks land, and the symbolic Cholesky.

use super::BlockTarget;
use crate::hash::IntMap;
use crate::{Factor, GraphError, Key, Values};
use faer::dyn_stack::{MemBuffer, StackReq};
use faer::sparse::linalg::cholesky::{
    factorize_symbolic_cholesky, CholeskySymbolicParams, SymbolicCholesky, SymmetricOrdering,
};
use faer::sparse::SymbolicSparseColMatRef;
use faer::{Par, Side};
use std::sync::Arc;

fn union_find_root(parent: &mut [usize], mut i: usize) -> usize {
    while parent[i] != i {
        parent[i] = parent[parent[i]];
        i = parent[i];
    }
    i
}

/// The variables (in key order) and which of them each factor touches.
pub(super) struct GraphIndex {
    /// Variable index → key.
    pub keys: Vec<Key>,
    /// Variable index → tangent dimension.
    pub dims: Vec<usize>,
    /// Per factor: its variables' indices, in the factor's key order.
    pub factor_vars: Vec<Vec<usize>>,
}

impl GraphIndex {
    /// Indexes `factors` over `values`: every factor's variables must exist, every value must
    /// be constrained, and every connected part needs an absolute factor.
    pub fn new(factors: &[Arc<dyn Factor>], values: &Values) -> Result<Self, GraphError> {
        if factors.is_empty() {
            return Err(GraphError::EmptyGraph);
        }
        values.check_finite()?;
        let keys: Vec<Key> = values.keys().collect();
        let key_index: IntMap<Key, usize> = keys.iter().enumerate().map(|(i, k)| (*k, i)).collect();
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
        check_gauge(&keys, &mut parent, &anchored)?;
        Ok(GraphIndex {
            keys,
            dims,
            factor_vars,
        })
    }
}

/// Every connected part (union-find `parent`) needs an absolute factor.
fn check_gauge(keys: &[Key], parent: &mut [usize], anchored: &[bool]) -> Result<(), GraphError> {
    let nv = keys.len();
    let mut part_anchored = vec![false; nv];
    let mut part_size = vec![0usize; nv];
    for (v, &a) in anchored.iter().enumerate() {
        let r = union_find_root(parent, v);
        part_size[r] += 1;
        part_anchored[r] |= a;
    }
    for (v, &key) in keys.iter().enumerate() {
        let r = union_find_root(parent, v);
        if !part_anchored[r] {
            return Err(GraphError::FreeGauge {
                key,
                size: part_size[r],
            });
        }
    }
    Ok(())
}

/// Scalars of the variables in elimination order.
pub(super) struct ScalarLayout {
    /// Elimination position → variable index.
    pub by_pos: Vec<usize>,
    /// Variable index → first scalar column.
    pub offsets: Vec<usize>,
    /// Scalar column → variable index.
    pub scalar_owner: Vec<usize>,
    /// Scalars in all.
    pub n: usize,
}

impl ScalarLayout {
    /// The layout for `position` (variable → elimination position) and `dims`.
    pub fn new(position: &[usize], dims: &[usize]) -> Self {
        let nv = position.len();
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
        ScalarLayout {
            by_pos,
            offsets,
            scalar_owner,
            n,
        }
    }
}

/// The upper triangle's CSC pattern.
pub(super) struct UpperPattern {
    /// Column pointers.
    pub col_ptr: Vec<usize>,
    /// Row indices.
    pub row_idx: Vec<usize>,
    /// Value index of each scalar diagonal entry.
    pub diag_pos: Vec<usize>,
    /// `(a, b)` → row offset of variable `a`'s block in `b`'s columns.
    pub rel: IntMap<(usize, usize), usize>,
}

impl UpperPattern {
    /// Column variable `b` has the rows of every neighbour `a` with `pos(a) ≤ pos(b)`.
    pub fn new(
        adj: &[Vec<usize>],
        position: &[usize],
        layout: &ScalarLayout,
        dims: &[usize],
    ) -> Self {
        let offsets = &layout.offsets;
        let mut col_ptr = Vec::with_capacity(layout.n + 1);
        let mut row_idx = Vec::new();
        let mut rel: IntMap<(usize, usize), usize> = IntMap::default();
        col_ptr.push(0);
        let mut diag_pos = vec![0usize; layout.n];
        for &b in &layout.by_pos {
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
        UpperPattern {
            col_ptr,
            row_idx,
            diag_pos,
            rel,
        }
    }
}

/// Per factor, per block pair `(i ≤ j)` of its variables (ordered by position): where the
/// block's columns start in the pattern's values.
pub(super) fn block_targets(
    factor_vars: &[Vec<usize>],
    position: &[usize],
    pattern: &UpperPattern,
    layout: &ScalarLayout,
    dims: &[usize],
) -> Vec<Vec<BlockTarget>> {
    let mut block_cols = Vec::with_capacity(factor_vars.len());
    for vs in factor_vars {
        let mut targets = Vec::new();
        for i in 0..vs.len() {
            for j in i..vs.len() {
                let (mut a, mut b) = (i, j);
                if position[vs[a]] > position[vs[b]] {
                    std::mem::swap(&mut a, &mut b);
                }
                let (va, vb) = (vs[a], vs[b]);
                let r = pattern.rel[&(va, vb)];
                let col_starts = (0..dims[vb])
                    .map(|k| pattern.col_ptr[layout.offsets[vb] + k] + r)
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
    block_cols
}

/// The symbolic Cholesky of the pattern (already in elimination order), its numeric
/// workspace, and the parallelism of the numeric factorisation.
pub(super) fn symbolic_cholesky(
    n: usize,
    pattern: &UpperPattern,
) -> Result<(SymbolicCholesky<usize>, MemBuffer, Par), GraphError> {
    let sym = SymbolicSparseColMatRef::new_checked(n, n, &pattern.col_ptr, None, &pattern.row_idx);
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
    let mem = MemBuffer::try_new(req)
        .map_err(|e| GraphError::LinearAlgebra(format!("factorisation workspace: {e:?}")))?;
    Ok((symbolic, mem, par))
}
