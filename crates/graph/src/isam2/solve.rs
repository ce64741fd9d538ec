//! Back-substitution: one clique's conditional solved for its frontal Δ, the whole tree, and the
//! convergence iterations at the end of a run.

use super::{Isam2, NONE};
use crate::{FactorGraph, GraphError, Values};
use faer::linalg::matmul::matmul;
use faer::linalg::triangular_solve::solve_upper_triangular_in_place;
use faer::{Accum, MatMut, Par};

impl Isam2 {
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
    pub(super) fn solve_clique(&mut self, c: usize) -> f64 {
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
}
