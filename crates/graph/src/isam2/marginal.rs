//! Dropping variables: marginalisation (an exact Gaussian on the neighbours) and conditioning
//! on the current estimate (no dense marginal, for sliding windows).

use super::{Isam2, NONE};
use crate::linear_container::LinearContainerFactor;
use crate::{
    ConditionedFactor, Factor, FactorId, GraphError, Key, Matrix, UpdateReport, Values, Variable,
};
use faer::Mat;
use std::sync::Arc;

impl Isam2 {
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
}
