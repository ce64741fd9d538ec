//! Steps 0–3 and the commit of an update: validating the input, adding the new variables and
//! factors (held back until admitted), marking removed factors, fluid relinearisation, and
//! linearising a factor into its cached information form.

use super::undo::Undo;
use super::{FactorSlot, Isam2, VarSlot, NONE};
use crate::factor::linearize_whitened;
use crate::{Factor, FactorId, GraphError, Matrix, Values, Variable};
use faer::MatMut;
use std::cell::RefCell;
use std::sync::Arc;

impl Isam2 {
    /// Step 0: checks the input before anything changes; returns the slots of the factors to
    /// remove, sorted and deduplicated.
    pub(super) fn validate_update(
        &self,
        new_factors: &[Arc<dyn Factor>],
        new_values: &Values,
        remove: &[FactorId],
    ) -> Result<Vec<usize>, GraphError> {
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
        let mut slots: Vec<usize> = Vec::with_capacity(remove.len());
        for id in remove {
            if self.factors.get(id.0).is_none_or(|f| f.is_none()) {
                return Err(GraphError::InvalidInput(format!(
                    "factor id {} does not exist (already removed?)",
                    id.0
                )));
            }
            slots.push(id.0);
        }
        slots.sort_unstable();
        slots.dedup();
        Ok(slots)
    }

    /// Step 1a: the new variables, held back (not yet in the system).
    pub(super) fn insert_variables(&mut self, new_values: &Values, undo: &mut Undo) {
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
                fixed: false,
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
    }

    /// Step 1b: the new factors, pending admission; returns their ids.
    pub(super) fn insert_factors(
        &mut self,
        new_factors: &[Arc<dyn Factor>],
        undo: &mut Undo,
    ) -> Vec<FactorId> {
        let mut ids = Vec::with_capacity(new_factors.len());
        for f in new_factors {
            let vars: Vec<usize> = f.keys().iter().map(|k| self.key_slot[k]).collect();
            let s = self.store_factor(FactorSlot {
                factor: Arc::clone(f),
                vars,
                hess: Vec::new(),
                b: Vec::new(),
                in_system: false,
            });
            self.pending.push(s);
            undo.new_factors.push(s);
            ids.push(FactorId(s));
        }
        ids
    }

    /// Puts a factor in a free slot (or a new one) and lists it under each of its variables;
    /// returns the slot.
    pub(super) fn store_factor(&mut self, slot: FactorSlot) -> usize {
        let vars = slot.vars.clone();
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
        for v in vars {
            self.var_mut(v).factors.push(s);
        }
        s
    }

    /// Step 2: takes the removed factors out of the system; returns the variables they touched.
    pub(super) fn mark_removed(&mut self, removed: &[usize], undo: &mut Undo) -> Vec<usize> {
        let mut affected = Vec::new();
        for &f in removed {
            let fs = self.factors[f].as_mut().expect("checked");
            if fs.in_system {
                fs.in_system = false;
                affected.extend(fs.vars.iter().copied());
            }
            undo.removed_factors.push(f);
        }
        affected
    }

    /// Step 3, fluid relinearisation (every `relinearize_skip` updates): every in-system
    /// variable with some |Δ| > β moves its Θ to Θ ⊕ Δ and its factors are relinearised.
    /// Returns how many variables moved.
    pub(super) fn relinearize(
        &mut self,
        undo: &mut Undo,
        affected: &mut Vec<usize>,
    ) -> Result<usize, GraphError> {
        self.update_count += 1;
        if !self
            .update_count
            .is_multiple_of(self.params.relinearize_skip)
        {
            return Ok(0);
        }
        let beta = self.params.relinearize_threshold;
        // The candidates are exactly the in-system variables with some |Δ| > β, in slot order,
        // as a scan of every variable would find them.
        let relin: Vec<usize> = self
            .relin_candidates
            .iter()
            .copied()
            .filter(|&v| {
                self.vars[v].as_ref().is_some_and(|s| {
                    s.in_system && !s.fixed && s.delta.iter().any(|d| d.abs() > beta)
                })
            })
            .collect();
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
        self.refresh_linearizations(&refresh, undo, affected)?;
        Ok(relin.len())
    }

    /// Relinearises the in-system factors among `factors` at the current Θ.
    fn refresh_linearizations(
        &mut self,
        factors: &[usize],
        undo: &mut Undo,
        affected: &mut Vec<usize>,
    ) -> Result<(), GraphError> {
        for &f in factors {
            if !self.fac(f).in_system {
                continue;
            }
            let (h, b) = self.linearize_factor(self.fac(f))?;
            affected.extend(self.fac(f).vars.iter().copied());
            let fs = self.factors[f].as_mut().expect("live");
            let old_h = std::mem::replace(&mut fs.hess, h);
            let old_b = std::mem::replace(&mut fs.b, b);
            undo.refreshed_factors.push((f, old_h, old_b));
        }
        Ok(())
    }

    /// Step 6: drops the removed factors and the forgotten variables left without factors.
    pub(super) fn commit_removals(&mut self, removed: &[usize], forget: &[usize]) {
        for &f in removed {
            self.drop_factor(f);
        }
        for &v in forget {
            if self.vars[v].as_ref().is_some_and(|s| s.factors.is_empty()) {
                self.free_variable(v);
            }
        }
    }

    /// Takes variable slot `v` out of the solver: out of the system, its key and estimate
    /// gone, the slot free for reuse.
    pub(super) fn free_variable(&mut self, v: usize) {
        self.set_in_system(v, false);
        let key = self.var(v).key;
        self.key_slot.remove(&key);
        self.estimate.remove(key);
        self.vars[v] = None;
        self.free_vars.push(v);
    }

    /// A factor's whitened linearisation at Θ in information form `(H = JᵀJ, b = −Jᵀr)`.
    pub(super) fn linearize_factor(
        &self,
        f: &FactorSlot,
    ) -> Result<(Vec<f64>, Vec<f64>), GraphError> {
        let m = f.factor.dim();
        let k = f.vars.len();
        // A contact step linearises ~30 small factors: the scratch (Jacobian blocks, residual,
        // the variables' references and the stacked columns) is reused, not allocated per factor.
        JACOBIANS.with_borrow_mut(|pool| {
            if pool.len() < k {
                pool.resize_with(k, || Matrix::zeros(0, 0));
            }
            let js = &mut pool[..k];
            for (j, &v) in js.iter_mut().zip(&f.vars) {
                let d = self.var(v).dim;
                if j.shape() == (m, d) {
                    j.fill(0.0);
                } else {
                    *j = Matrix::zeros(m, d);
                }
            }
            let mut r_stack = [0.0; SMALL];
            let mut r_heap = Vec::new();
            let r: &mut [f64] = if m <= SMALL {
                &mut r_stack[..m]
            } else {
                r_heap.resize(m, 0.0);
                &mut r_heap
            };
            let first = &self.var(f.vars[0]).theta;
            let mut refs_stack = [first; SMALL];
            let mut refs_heap = Vec::new();
            let refs: &[&Variable] = if k <= SMALL {
                for (slot, &v) in refs_stack.iter_mut().zip(&f.vars) {
                    *slot = &self.var(v).theta;
                }
                &refs_stack[..k]
            } else {
                refs_heap.extend(f.vars.iter().map(|&v| &self.var(v).theta));
                &refs_heap
            };
            linearize_whitened(f.factor.as_ref(), refs, r, js)?;
            Ok(information(js, r, m))
        })
    }

    /// Adds factor `f`'s cached information into `h`, `b` at the offsets in `scratch`.
    pub(super) fn scatter_factor(&self, f: usize, mut h: MatMut<'_, f64>, b: &mut [f64]) {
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
                        let v = packed_lower(&fs.hess, m, local + r, localj + c);
                        h[(oi + r, oj + c)] += v;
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
}

/// Factors with at most this many variables, rows or stacked columns use stack scratch.
const SMALL: usize = 16;

thread_local! {
    /// Jacobian blocks reused across linearisations (a factor's rows × its variables' dims).
    static JACOBIANS: RefCell<Vec<Matrix>> = const { RefCell::new(Vec::new()) };
}

/// `JᵀJ` as its packed lower triangle, column by column (half the bytes every re-elimination
/// reads), and `b = −Jᵀr`, from the whitened Jacobian blocks of one factor (`m` rows each).
fn information(js: &[Matrix], r: &[f64], m: usize) -> (Vec<f64>, Vec<f64>) {
    let n: usize = js.iter().map(|j| j.ncols()).sum();
    // Most factors have 1–3 rows: their columns fit fixed arrays the compiler unrolls over.
    if n <= 4 * SMALL {
        match m {
            1 => return information_rows::<1>(js, r, n),
            2 => return information_rows::<2>(js, r, n),
            3 => return information_rows::<3>(js, r, n),
            _ => {}
        }
    }
    information_any(js, r, m, n)
}

/// [`information`] for `M` rows and at most `4 · SMALL` columns; the same sums in the same
/// order as [`information_any`].
fn information_rows<const M: usize>(js: &[Matrix], r: &[f64], n: usize) -> (Vec<f64>, Vec<f64>) {
    let mut cols = [[0.0; M]; 4 * SMALL];
    let mut c = 0;
    for jb in js {
        for col in jb.as_slice().chunks_exact(M) {
            cols[c].copy_from_slice(col);
            c += 1;
        }
    }
    let cols = &cols[..n];
    let mut packed = Vec::with_capacity(n * (n + 1) / 2);
    for (c, cc) in cols.iter().enumerate() {
        for cq in &cols[c..] {
            let mut s = 0.0;
            for k in 0..M {
                s += cq[k] * cc[k];
            }
            packed.push(s);
        }
    }
    let b = cols
        .iter()
        .map(|cc| {
            let mut s = 0.0;
            for k in 0..M {
                s -= cc[k] * r[k];
            }
            s
        })
        .collect();
    (packed, b)
}

/// [`information`] for any number of rows.
fn information_any(js: &[Matrix], r: &[f64], m: usize, n: usize) -> (Vec<f64>, Vec<f64>) {
    let mut packed = vec![0.0; n * (n + 1) / 2];
    let mut b = vec![0.0; n];
    // Row by row: each whitened row `j` adds `jᵀj` to the packed lower triangle and `−j r` to b.
    let mut row = [0.0; 4 * SMALL];
    let mut row_heap = Vec::new();
    let row: &mut [f64] = if n <= row.len() {
        &mut row[..n]
    } else {
        row_heap.resize(n, 0.0);
        &mut row_heap
    };
    for (k, &rk) in r.iter().enumerate().take(m) {
        let mut c = 0;
        for jb in js {
            for q in 0..jb.ncols() {
                row[c] = jb[(k, q)];
                c += 1;
            }
        }
        let mut at = 0;
        for c in 0..n {
            let rc = row[c];
            for (p, &rq) in packed[at..at + n - c].iter_mut().zip(&row[c..]) {
                *p += rq * rc;
            }
            at += n - c;
            b[c] -= rc * rk;
        }
    }
    (packed, b)
}

/// Entry `(r, c)` of a symmetric `m × m` matrix stored as its packed lower triangle, column by
/// column.
pub(super) fn packed_lower(packed: &[f64], m: usize, r: usize, c: usize) -> f64 {
    let (r, c) = (r.max(c), r.min(c));
    packed[packed_column_start(m, c) + r - c]
}

/// Where column `c` (its rows `c..m`) starts in a packed lower triangle of order `m`.
pub(super) fn packed_column_start(m: usize, c: usize) -> usize {
    c * m - c * c.saturating_sub(1) / 2
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_unrolled_information_equals_the_general_one_bit_for_bit() {
        for m in 1..=3 {
            let dims = [3, 3, 2, 3];
            let js: Vec<Matrix> = dims
                .iter()
                .enumerate()
                .map(|(b, &d)| {
                    Matrix::from_fn(m, d, |i, j| ((i * 7 + j * 3 + b * 5) as f64 * 0.37).sin())
                })
                .collect();
            let r: Vec<f64> = (0..m).map(|k| (k as f64 * 1.3).cos()).collect();
            let n = dims.iter().sum();
            let fast = information(&js, &r, m);
            let general = information_any(&js, &r, m, n);
            assert_eq!(fast.0.len(), n * (n + 1) / 2);
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&fast.0), bits(&general.0), "{m} rows");
            assert_eq!(bits(&fast.1), bits(&general.1), "{m} rows");
            // And it is JᵀJ, −Jᵀr.
            let mut j = Matrix::zeros(m, n);
            let mut at = 0;
            for jb in &js {
                j.columns_mut(at, jb.ncols()).copy_from(jb);
                at += jb.ncols();
            }
            let h = j.transpose() * &j;
            let mut p = 0;
            for c in 0..n {
                for q in c..n {
                    assert!((fast.0[p] - h[(q, c)]).abs() < 1e-12);
                    p += 1;
                }
            }
        }
    }

    #[test]
    fn a_packed_lower_triangle_gives_back_every_entry_of_the_symmetric_matrix() {
        let m = 4;
        let full = |r: usize, c: usize| (10 * r.max(c) + r.min(c)) as f64;
        let packed: Vec<f64> = (0..m)
            .flat_map(|c| (c..m).map(move |r| full(r, c)))
            .collect();
        assert_eq!(packed.len(), m * (m + 1) / 2);
        for r in 0..m {
            for c in 0..m {
                assert_eq!(packed_lower(&packed, m, r, c), full(r, c), "({r}, {c})");
            }
        }
    }
}
