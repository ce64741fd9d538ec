//! The root's leading band: a contact step's dense work cut to the variables it touches.
//!
//! On a tactile window a step's new factors reach back `k_min..k_max` steps and to the step
//! before, so the root holds a run of recent variables that no new factor touches for a few
//! steps (on the tracker's window, steps t−2 … t−9). Ordered first in the root's front, their
//! block column of the Cholesky factor (`L_BB`, `L_TB`) depends only on entries that no new
//! factor changes, and so does the Schur complement `S = A_TT − L_TB L_TBᵀ` they leave on the
//! rest `T` — up to the new factors, which add to it. The band is chosen where the fast path
//! factors the whole root anyway (a split step, or when the last band was touched): the
//! younger half of the untouched variables born after the median touched one, those that
//! stay untouched longest as the window moves on. Until then each step adds its factors to
//! `S`, copies `L_BB`, `L_TB` and `d_B` from the last factor, and factors `S` alone: on the
//! tracker's window a 228-dimension front instead of 252 (0.73 of the flops). The factor is
//! the root's Cholesky factor in the order band first, then the rest; the cache's full front
//! stays in its own order for the next choice. Hand-written: a supernodal refactorisation
//! that keeps a clique's leading block columns is not something faer (or GTSAM) offers.

use super::front::{add_symmetric_lower, EliminatedFront};
use super::{Isam2, NONE};
use crate::GraphError;
use faer::Mat;
use std::time::Instant;

/// Fewest dimensions worth a band (two steps of two SE(2) poses).
const BAND_MIN_DIM: usize = 12;

/// The root's leading band and the Schur complement it leaves on the rest of the root.
pub(super) struct Band {
    /// The band's variables, the root's first frontals, in the cache's order.
    pub(super) vars: Vec<usize>,
    /// Their dimension.
    pub(super) dim: usize,
    /// Lower triangle of `A_TT − L_TB L_TBᵀ` plus every factor added since, over the rest of
    /// the root in the cache's order, unfactored.
    schur: Mat<f64>,
    /// Its right-hand side, `b_T − L_TB d_B` plus the factors added since.
    schur_b: Vec<f64>,
}

impl Band {
    /// Its memory, for the spare fronts.
    pub(super) fn into_front(self) -> Mat<f64> {
        self.schur
    }
}

/// A root front factored on the fast path: the factor, its frontals in the factor's order,
/// and the band to keep (if any).
pub(super) struct FactoredRoot {
    pub(super) elim: EliminatedFront,
    pub(super) frontals: Vec<usize>,
    pub(super) band: Option<Band>,
}

/// The new root's front on the fast path, unfactored: its lower triangle and right-hand side
/// over `frontals` (the cache's order), of which the last `new_dim` dimensions are the step's
/// new variables.
pub(super) struct RootFront<'a> {
    pub(super) h: &'a Mat<f64>,
    pub(super) b: &'a [f64],
    pub(super) frontals: &'a [usize],
    pub(super) new_dim: usize,
}

impl Isam2 {
    /// The new root's factor: with the cached `band` when it still holds (nothing was `split`
    /// this step, the root's factor leads with it, no admitted factor touches it), else with a
    /// band chosen afresh (or none) over the whole front. Its time and flops go to the
    /// profile: those of what was factored. `None` when it is not positive definite.
    pub(super) fn factor_extended_root(
        &mut self,
        root: usize,
        band: Option<Band>,
        split: bool,
        front: RootFront<'_>,
        admitted: &[usize],
    ) -> Option<FactoredRoot> {
        let band = match band {
            Some(band) if !split && self.band_holds(root, &band, admitted) => Some(band),
            Some(stale) => {
                self.band_spare = Some(stale.into_front());
                None
            }
            None => None,
        };
        let factoring = Instant::now();
        let reused = band.is_some();
        let factored = match band {
            Some(band) => {
                let rest: Vec<usize> = front
                    .frontals
                    .iter()
                    .copied()
                    .filter(|v| !band.vars.contains(v))
                    .collect();
                self.banded_root_factor(root, band, &rest, front.new_dim, admitted)
            }
            None => {
                let band = self.choose_band(front.frontals, admitted);
                self.factor_root(front.h, front.b, front.frontals, band)
            }
        }?;
        self.profile.factor += factoring.elapsed().as_secs_f64();
        let n = factored.elim.front.nrows();
        let kept = match (reused, &factored.band) {
            (true, Some(band)) => band.dim,
            _ => 0,
        };
        self.profile.band_reused = kept > 0;
        self.profile.count_front(n - kept, n - kept, admitted.len());
        Some(factored)
    }

    /// The band for a root front whose variables are `frontals` (the cache's order), after
    /// factors `admitted` were added: the younger half, by birth, of the variables no admitted
    /// factor touches that were born after the median touched one; in `frontals`' order.
    /// Empty when it would be smaller than [`BAND_MIN_DIM`].
    fn choose_band(&mut self, frontals: &[usize], admitted: &[usize]) -> Vec<usize> {
        let mut births: Vec<u64> = Vec::new();
        for &f in admitted {
            for &v in &self.factors[f].as_ref().expect("live").vars {
                if self.scratch2[v] == NONE {
                    self.scratch2[v] = 0;
                    births.push(self.var(v).birth);
                }
            }
        }
        let median = super::ordering::median_birth(&mut births);
        let mut candidates: Vec<usize> = match median {
            Some(m) => frontals
                .iter()
                .copied()
                .filter(|&v| self.scratch2[v] == NONE && self.var(v).birth > m)
                .collect(),
            None => Vec::new(),
        };
        for &f in admitted {
            for &v in &self.factors[f].as_ref().expect("live").vars {
                self.scratch2[v] = NONE;
            }
        }
        // Youngest first: they stay untouched longest as the window moves on.
        candidates.sort_unstable_by_key(|&v| std::cmp::Reverse((self.var(v).birth, v)));
        let total: usize = candidates.iter().map(|&v| self.var(v).dim).sum();
        let mut taken = 0;
        let mut band = Vec::new();
        for v in candidates {
            if 2 * taken >= total {
                break;
            }
            taken += self.var(v).dim;
            band.push(v);
        }
        if taken < BAND_MIN_DIM {
            return Vec::new();
        }
        for &v in &band {
            self.scratch2[v] = 0;
        }
        let ordered: Vec<usize> = frontals
            .iter()
            .copied()
            .filter(|&v| self.scratch2[v] == 0)
            .collect();
        for &v in &band {
            self.scratch2[v] = NONE;
        }
        ordered
    }

    /// Factors the root front `(h, b)` over `frontals` (its order) with the band `band`
    /// first — a permuted copy, partially eliminated over the band, its Schur complement kept
    /// for the next steps, then factored — or, with no band, a copy in the front's order.
    /// `None` when it is not positive definite.
    fn factor_root(
        &mut self,
        h: &Mat<f64>,
        b: &[f64],
        frontals: &[usize],
        band: Vec<usize>,
    ) -> Option<FactoredRoot> {
        if band.is_empty() {
            let front = self.spare_copy(h);
            let elim = self
                .partial_cholesky(front, b.to_vec(), h.nrows(), frontals)
                .ok()?;
            return Some(FactoredRoot {
                elim,
                frontals: frontals.to_vec(),
                band: None,
            });
        }
        for &v in &band {
            self.scratch2[v] = 0;
        }
        let rest = frontals.iter().copied().filter(|&v| self.scratch2[v] != 0);
        let order: Vec<usize> = band.iter().copied().chain(rest).collect();
        for &v in &band {
            self.scratch2[v] = NONE;
        }
        // Row of the cached front for each row of the permuted one.
        let mut offset = 0;
        for &v in frontals {
            self.scratch[v] = offset;
            offset += self.var(v).dim;
        }
        let src: Vec<usize> = order
            .iter()
            .flat_map(|&v| self.scratch[v]..self.scratch[v] + self.var(v).dim)
            .collect();
        for &v in frontals {
            self.scratch[v] = NONE;
        }
        let n = src.len();
        let nb: usize = band.iter().map(|&v| self.var(v).dim).sum();
        let mut front = self.unzeroed_front(n);
        permuted_lower(h, &src, &mut front);
        let pb: Vec<f64> = src.iter().map(|&r| b[r]).collect();
        let mut elim = self.partial_cholesky(front, pb, nb, &order).ok()?;
        let nt = n - nb;
        // It grows by each update's new variables until the next choice: room for that once
        // (the last band's memory, which has it), not a reallocation per update.
        let mut schur = match self.band_spare.take() {
            Some(mut m) if m.nrows() >= nt => {
                m.truncate(nt, nt);
                m
            }
            other => {
                if let Some(m) = other {
                    self.keep_spare_front(m);
                }
                let mut m = self.unzeroed_front(nt);
                m.reserve(nt + nt / 4 + 12, nt + nt / 4 + 12);
                m
            }
        };
        for j in 0..nt {
            schur.col_as_slice_mut(j)[j..]
                .copy_from_slice(&elim.front.col_as_slice(nb + j)[nb + j..]);
        }
        let schur_b = elim.b[nb..].to_vec();
        if self
            .factor_trailing(&mut elim.front, &mut elim.b, nb, &order)
            .is_err()
        {
            self.keep_spare_front(schur);
            self.keep_spare_front(elim.front);
            return None;
        }
        elim.nf = n;
        Some(FactoredRoot {
            elim,
            frontals: order,
            band: Some(Band {
                vars: band,
                dim: nb,
                schur,
                schur_b,
            }),
        })
    }

    /// Whether the cached band still holds for the root `root` after `admitted`: the root's
    /// factor leads with it and no admitted factor touches it.
    fn band_holds(&self, root: usize, band: &Band, admitted: &[usize]) -> bool {
        let frontals = &self.clique(root).frontals;
        frontals.len() >= band.vars.len()
            && frontals[..band.vars.len()] == band.vars[..]
            && admitted
                .iter()
                .all(|&f| self.fac(f).vars.iter().all(|v| !band.vars.contains(v)))
    }

    /// The root's factor on a step the band holds: the rest's Schur complement `band.schur`
    /// grown by the new variables' `new_dim` dimensions and given the admitted factors (at
    /// the rest's offsets, `rest` in the cache's order), the band's block column and `d_B`
    /// copied from the root's last factor, then the rest factored. `None` (the band
    /// consumed) when it is not positive definite.
    fn banded_root_factor(
        &mut self,
        root: usize,
        mut band: Band,
        rest: &[usize],
        new_dim: usize,
        admitted: &[usize],
    ) -> Option<FactoredRoot> {
        let nb = band.dim;
        let nt_old = band.schur.nrows();
        // The band's Schur complement is of the rest of the root's last factor.
        if self.clique(root).elim.front.nrows() != nb + nt_old {
            self.keep_spare_front(band.into_front());
            return None;
        }
        let nt = nt_old + new_dim;
        let n = nb + nt;
        band.schur.resize_with(nt, nt, |_, _| 0.0);
        band.schur_b.resize(nt, 0.0);
        let mut offset = 0;
        for &v in rest {
            self.scratch2[v] = offset;
            offset += self.var(v).dim;
        }
        let var_dim = |v: usize| self.var(v).dim;
        for &f in admitted {
            let fs = self.fac(f);
            add_symmetric_lower(
                &mut band.schur,
                &mut band.schur_b,
                &fs.vars,
                &fs.hess,
                &fs.b,
                &self.scratch2,
                var_dim,
            );
        }
        for &v in rest {
            self.scratch2[v] = NONE;
        }
        let mut front = self.unzeroed_front(n);
        let mut b = vec![0.0; n];
        {
            let last = &self.clique(root).elim;
            for j in 0..nb {
                let col = front.col_as_slice_mut(j);
                col[j..nb + nt_old].copy_from_slice(&last.front.col_as_slice(j)[j..]);
                col[nb + nt_old..].fill(0.0);
            }
            b[..nb].copy_from_slice(&last.b[..nb]);
        }
        for j in 0..nt {
            front.col_as_slice_mut(nb + j)[nb + j..]
                .copy_from_slice(&band.schur.col_as_slice(j)[j..]);
        }
        b[nb..].copy_from_slice(&band.schur_b);
        let frontals: Vec<usize> = band.vars.iter().chain(rest).copied().collect();
        if self
            .factor_trailing(&mut front, &mut b, nb, &frontals)
            .is_err()
        {
            self.keep_spare_front(front);
            self.keep_spare_front(band.into_front());
            return None;
        }
        Some(FactoredRoot {
            elim: EliminatedFront { nf: n, front, b },
            frontals,
            band: Some(band),
        })
    }

    /// Factors the trailing block `from..` of a front whose leading columns are factored and
    /// whose trailing block holds their Schur complement, and solves its part of `d`.
    fn factor_trailing(
        &mut self,
        front: &mut Mat<f64>,
        b: &mut [f64],
        from: usize,
        frontals: &[usize],
    ) -> Result<(), GraphError> {
        let n = front.nrows();
        let trailing = front.as_mut().submatrix_mut(from, from, n - from, n - from);
        self.factor_diagonal_block(trailing, &mut b[from..], frontals, from)?;
        self.check_finite(b, frontals)
    }
}

/// Writes the lower triangle of `P h Pᵀ` into `dst`, where row `i` of the result is row
/// `src[i]` of the symmetric `h` (its lower triangle read). The rows come in runs of
/// consecutive source rows (variables keep their dimensions together, a band is one run), so
/// each column is a few slice copies, plus a strided read where a run lies above the source
/// column's diagonal.
fn permuted_lower(h: &Mat<f64>, src: &[usize], dst: &mut Mat<f64>) {
    // Runs (first destination row, first source row, length).
    let mut runs: Vec<(usize, usize, usize)> = Vec::new();
    for (i, &r) in src.iter().enumerate() {
        match runs.last_mut() {
            Some((d0, s0, len)) if *d0 + *len == i && *s0 + *len == r => *len += 1,
            _ => runs.push((i, r, 1)),
        }
    }
    for (j, &c) in src.iter().enumerate() {
        let col = dst.col_as_slice_mut(j);
        for &(d0, s0, len) in &runs {
            if d0 + len <= j {
                continue;
            }
            // Destination rows max(d0, j) .. d0 + len, source rows from s0 on.
            let first = d0.max(j);
            let (lo, hi) = (s0 + first - d0, s0 + len);
            // Source rows at or below the diagonal `c` are read down column `c`; those above
            // it along row `c` (the symmetric entry).
            let split = c.clamp(lo, hi);
            for (k, r) in (lo..split).enumerate() {
                col[first + k] = h[(c, r)];
            }
            let below = first + (split - lo);
            col[below..d0 + len].copy_from_slice(&h.col_as_slice(c)[split..hi]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_permuted_front_is_the_symmetric_gather() {
        let n = 23;
        let h = Mat::<f64>::from_fn(n, n, |i, j| {
            let (a, b) = (i.max(j), i.min(j));
            (a * 31 + b * 7) as f64 * 0.01
        });
        // A band from the middle first, single rows and runs, the rest in order.
        let src: Vec<usize> = (9..15)
            .chain([3, 20])
            .chain(0..3)
            .chain(4..9)
            .chain(15..20)
            .chain(21..23)
            .collect();
        let mut dst = Mat::<f64>::zeros(n, n);
        permuted_lower(&h, &src, &mut dst);
        for j in 0..n {
            for i in j..n {
                assert_eq!(dst[(i, j)], h[(src[i], src[j])], "({i}, {j})");
            }
        }
    }
}
