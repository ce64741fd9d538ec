//! The elimination order of a sparse system: approximate minimum degree on the variable graph.

use crate::GraphError;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::sparse::linalg::amd;
use faer::sparse::SymbolicSparseColMatRef;

/// The variable graph of `factor_vars` over `nv` variables: each variable lists itself and
/// every variable it shares a factor with, sorted.
pub(super) fn variable_adjacency(nv: usize, factor_vars: &[Vec<usize>]) -> Vec<Vec<usize>> {
    let mut adj: Vec<Vec<usize>> = (0..nv).map(|v| vec![v]).collect();
    for vs in factor_vars {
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
    adj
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
        .map_err(|e| GraphError::LinearAlgebra(format!("ordering workspace: {e:?}")))?;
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_chain_is_ordered_without_fill() {
        // 0 – 1 – 2 – 3: AMD starts from an end; each position is used once.
        let adj = variable_adjacency(4, &[vec![0, 1], vec![1, 2], vec![2, 3]]);
        assert_eq!(adj[1], vec![0, 1, 2]);
        let mut pos = amd_order(&adj).unwrap();
        let first = pos.iter().position(|&p| p == 0).unwrap();
        assert!(first == 0 || first == 3, "{pos:?}");
        pos.sort_unstable();
        assert_eq!(pos, vec![0, 1, 2, 3]);
    }
}
