//! The contact step's fast path: extending the root.
//!
//! On a tactile window every contact step's new factors reach back into the root clique, so
//! the general path removes the root, re-assembles it from every cached factor inside it (~650
//! on the learnt mode's window) and the orphans' boundaries, and re-runs the symbolic phase,
//! before the dense factorisation that is the step's floor. When an update only adds factors
//! and variables (nothing removed, nothing relinearised) and every variable its new factors
//! touch lies in the root or is new, the new top is the root alone — and the root's assembled,
//! unfactored front from the last update already holds all of it but the new factors. This
//! path takes the root's oldest variables that no new factor touches (older than the median
//! touched one, four steps' worth at once) out into a child clique (assembled from their own
//! factors and orphans, as the general path would, so its boundary is what a later
//! re-elimination expects), folds their Schur complement into the kept front, appends the new
//! variables, adds the new factors and factors the root. The Bayes tree is a valid elimination
//! of the same system: with exact back-substitution its numbers agree with the general path's
//! up to rounding, and with a wildfire threshold within that threshold's reach (the two trees
//! stop descending in different cliques). Anything else takes the general path, which keeps
//! the cache current ([`Isam2Params::extend_root`] turns this path off, for comparisons).
//! Where the root's factor leads with a band of variables no new factor touches, only the
//! rest is factored ([`super::root_band`]).
//!
//! [`Isam2Params::extend_root`]: super::Isam2Params::extend_root

use super::elimination::Top;
use super::front::{add_boundary, add_symmetric_lower, EliminatedFront};
use super::root_band::{Band, FactoredRoot, RootFront};
use super::{Isam2, NewClique, NONE};
use crate::UpdateReport;
use faer::Mat;
use std::time::Instant;

/// The root clique's front before factorisation, kept for the next update's fast path.
pub(super) struct RootCache {
    /// The root clique it belongs to.
    pub(super) clique: usize,
    /// The front's variables in its order: the root's frontals, in the root's order unless
    /// a band leads the root's factor.
    order: Vec<usize>,
    /// Lower triangle of the front over `order`.
    h: Mat<f64>,
    /// Its right-hand side.
    b: Vec<f64>,
    /// The root's dimension when the general path last ordered it: this path may grow it
    /// (when the oldest variables are still touched) only so far before the general path
    /// orders it afresh.
    base_dim: usize,
    /// The root factor's leading band, while it holds ([`super::root_band`]).
    band: Option<Band>,
}

/// A front's lower triangle and right-hand side before factorisation.
pub(super) type UnfactoredFront = (Mat<f64>, Vec<f64>);

/// Fewest dimensions split off the root at once (four steps of two SE(2) poses): a split
/// clique keeps a front as large as its separator (the whole window), so splitting one step's
/// variables at a time allocates and keeps a new ~0.5 MB front every step (`bench
/// contact-step`: 0.51 ms per contact update splitting every step, 0.39 every second, 0.41
/// every fourth, 0.44 every sixth). Every fourth holds what the general path holds (387 against
/// 388 MB on a 3000-step oracle stream; every second 455 MB) for 5% more per contact update.
const SPLIT_MIN_DIM: usize = 24;

/// Smallest root worth keeping: below it the general path's assembly is cheap.
pub(super) const ROOT_CACHE_MIN_DIM: usize = 48;

impl RootCache {
    /// The cache of a root front the general path just assembled over `order`, the root's
    /// frontals.
    pub(super) fn new(clique: usize, order: Vec<usize>, h: Mat<f64>, b: Vec<f64>) -> Self {
        let base_dim = h.nrows();
        Self {
            clique,
            order,
            h,
            b,
            base_dim,
            band: None,
        }
    }

    /// Its memory, for the spare fronts.
    pub(super) fn into_front(self) -> Mat<f64> {
        self.h
    }

    /// The largest root this path builds before the general path orders it afresh.
    fn growth_limit(&self) -> usize {
        self.base_dim + self.base_dim / 4 + 12
    }
}

/// The child clique split off the root: its frontals, separator, conditional and orphans,
/// and its separator block as assembled, before elimination (what the elimination took from
/// it is the Schur complement the root folds in).
struct SplitChild {
    frontals: Vec<usize>,
    separator: Vec<usize>,
    elim: EliminatedFront,
    orphans: Vec<usize>,
    assembled: (Mat<f64>, Vec<f64>),
}

impl Isam2 {
    /// Steps 5–9 on the fast path when it applies; false (nothing changed) when it does not.
    /// The caller has checked that nothing was removed or relinearised.
    pub(super) fn try_extend_root(
        &mut self,
        affected: &[usize],
        admitted: &[usize],
        report: &mut UpdateReport,
    ) -> bool {
        let saved = self.profile;
        let extended = self.extend_root(affected, admitted, report);
        if !extended {
            self.profile = saved;
        }
        extended
    }

    /// The fast path's steps: the root and its split, the split child, the new root's front,
    /// then installing both and back-substituting.
    fn extend_root(
        &mut self,
        affected: &[usize],
        admitted: &[usize],
        report: &mut UpdateReport,
    ) -> bool {
        let started = Instant::now();
        if affected.is_empty() || admitted.is_empty() {
            return false;
        }
        let Some(root) = self.extendable_root(affected) else {
            return false;
        };
        self.ensure_scratch();
        let old = self.root_cache.as_ref().expect("checked").order.clone();
        if old.len() != self.clique(root).frontals.len() {
            return false;
        }
        let new_vars = self.new_variables(affected);
        let (lead, kept) = self.split_of_root(&old, admitted);
        let dim_of = |s: &Self, vs: &[usize]| vs.iter().map(|&v| s.var(v).dim).sum::<usize>();
        let new_dim = dim_of(self, &kept) + dim_of(self, &new_vars);
        let cache = self.root_cache.as_ref().expect("checked");
        // Nothing of the root kept (the new factors do not reach it): a new tree, not this
        // root's extension.
        if kept.is_empty()
            || cache.h.nrows() != dim_of(self, &old)
            || new_dim > cache.growth_limit()
        {
            return false;
        }
        // The kept frontals' rows in the cached front (increasing: they keep the root's order).
        let mut rows = Vec::with_capacity(new_dim);
        let mut offset = 0;
        for (p, &v) in old.iter().enumerate() {
            self.scratch[v] = p;
            let d = self.var(v).dim;
            if !lead.contains(&v) {
                rows.extend(offset..offset + d);
            }
            offset += d;
        }
        self.profile.symbolic += started.elapsed().as_secs_f64();
        let child = if lead.is_empty() {
            Ok(None)
        } else {
            self.split_child(root, &lead)
        };
        for &v in &old {
            self.scratch[v] = NONE;
        }
        let Ok(child) = child else {
            return false;
        };
        let frontals: Vec<usize> = kept.iter().chain(&new_vars).copied().collect();
        let (h, b) = self.extended_root_front(&frontals, new_dim, &rows, child.as_ref(), admitted);
        let band = self.root_cache.as_mut().expect("checked").band.take();
        let new_dim = dim_of(self, &new_vars);
        let root_front = RootFront {
            h: &h,
            b: &b,
            frontals: &frontals,
            new_dim,
        };
        let factored = self.factor_extended_root(root, band, child.is_some(), root_front, admitted);
        let child = child.map(|mut c| {
            self.keep_spare_front(std::mem::replace(&mut c.assembled.0, Mat::new()));
            c
        });
        let Some(factored) = factored else {
            // The cache was consumed: the general path assembles the root afresh.
            self.keep_spare_front(h);
            self.root_cache = None;
            if let Some(c) = child {
                self.keep_spare_front(c.elim.front);
            }
            return false;
        };
        self.install_extended_root(root, frontals, factored, child, (h, b), report);
        self.profile.extended_root = true;
        true
    }

    /// The cached root, when every affected variable lies in it or is new.
    fn extendable_root(&self, affected: &[usize]) -> Option<usize> {
        let root = self.root_cache.as_ref()?.clique;
        let rc = self.cliques.get(root)?.as_ref()?;
        if rc.parent != NONE || !rc.separator.is_empty() {
            return None;
        }
        affected
            .iter()
            .all(|&v| {
                let s = self.var(v);
                s.clique == root || (s.clique == NONE && s.in_system)
            })
            .then_some(root)
    }

    /// The affected variables not yet in the tree, once each, by insertion.
    fn new_variables(&self, affected: &[usize]) -> Vec<usize> {
        let mut vars: Vec<usize> = affected
            .iter()
            .copied()
            .filter(|&v| self.var(v).clique == NONE)
            .collect();
        vars.sort_unstable_by_key(|&v| (self.var(v).birth, v));
        vars.dedup();
        vars
    }

    /// The root's frontals split into those that leave it for a child clique — no admitted
    /// factor touches them and they are older than the median variable the admitted factors
    /// touch (a window moving on), at least [`SPLIT_MIN_DIM`] dimensions of them — and those it keeps,
    /// each in the root's order.
    fn split_of_root(
        &mut self,
        frontals: &[usize],
        admitted: &[usize],
    ) -> (Vec<usize>, Vec<usize>) {
        let mut births: Vec<u64> = Vec::new();
        for &f in admitted {
            for &v in &self.factors[f].as_ref().expect("live").vars {
                if self.scratch2[v] == NONE {
                    self.scratch2[v] = 0;
                    births.push(self.vars[v].as_ref().expect("live").birth);
                }
            }
        }
        let median =
            super::ordering::median_birth(&mut births).expect("admitted factors have variables");
        let (mut lead, mut kept): (Vec<usize>, Vec<usize>) = frontals
            .iter()
            .partition(|&&v| self.scratch2[v] == NONE && self.var(v).birth < median);
        if lead.iter().map(|&v| self.var(v).dim).sum::<usize>() < SPLIT_MIN_DIM {
            kept = frontals.to_vec();
            lead.clear();
        }
        for &f in admitted {
            for &v in &self.factors[f].as_ref().expect("live").vars {
                self.scratch2[v] = NONE;
            }
        }
        (lead, kept)
    }

    /// The child clique of the root frontals `lead` (root positions in `scratch`): assembled
    /// from the factors and orphans of the root that touch them, and partially eliminated. `Err` when it is not positive definite (the general path then
    /// reports it).
    fn split_child(
        &mut self,
        root: usize,
        lead: &[usize],
    ) -> Result<Option<SplitChild>, crate::GraphError> {
        let assembling = Instant::now();
        let mut factors: Vec<usize> = Vec::new();
        for &v in lead {
            for &f in &self.var(v).factors {
                let fs = self.fac(f);
                if fs.in_system && fs.vars.iter().all(|&u| self.scratch[u] != NONE) {
                    factors.push(f);
                }
            }
        }
        factors.sort_unstable();
        factors.dedup();
        let n_lead = lead.len();
        for &v in lead {
            self.scratch2[v] = 0;
        }
        let orphans: Vec<usize> = self
            .clique(root)
            .children
            .iter()
            .copied()
            .filter(|&ch| {
                self.clique(ch)
                    .separator
                    .iter()
                    .any(|&u| self.scratch2[u] == 0)
            })
            .collect();
        // Its pattern: the leading frontals, then what its items reach, in root order.
        let mut pattern: Vec<usize> = Vec::new();
        for &f in &factors {
            pattern.extend(self.fac(f).vars.iter().copied());
        }
        for &o in &orphans {
            pattern.extend(self.clique(o).separator.iter().copied());
        }
        // The lead first (marked 0 in scratch2), the rest in root order.
        pattern.sort_unstable_by_key(|&v| (self.scratch2[v] != 0, self.scratch[v]));
        pattern.dedup();
        for &v in lead {
            self.scratch2[v] = NONE;
        }
        debug_assert!(pattern.len() >= n_lead && pattern[..n_lead] == *lead);
        let separator = pattern[n_lead..].to_vec();
        if separator.is_empty() {
            // Not connected to the rest of the root: the general path makes it a root.
            return Err(crate::GraphError::InvalidInput(
                "a split with no separator".into(),
            ));
        }
        let mut dim = 0;
        for &v in &pattern {
            self.scratch2[v] = dim;
            dim += self.var(v).dim;
        }
        let nf: usize = lead.iter().map(|&v| self.var(v).dim).sum();
        let mut front = self.zeroed_front(dim);
        let mut b = vec![0.0; dim];
        self.add_factors(&mut front, &mut b, &factors);
        let var_dim = |v: usize| self.var(v).dim;
        for &o in &orphans {
            let cl = self.clique(o);
            let (h, hb) = (cl.elim.boundary_h(), cl.elim.boundary_b());
            add_boundary(
                &mut front,
                &mut b,
                &cl.separator,
                h,
                hb,
                &self.scratch2,
                var_dim,
            );
        }
        for &v in &pattern {
            self.scratch2[v] = NONE;
        }
        let ns = dim - nf;
        let mut assembled = self.unzeroed_front(ns);
        for j in 0..ns {
            assembled.col_as_slice_mut(j)[j..]
                .copy_from_slice(&front.col_as_slice(nf + j)[nf + j..]);
        }
        let assembled_b = b[nf..].to_vec();
        let factoring = Instant::now();
        self.profile.assemble += (factoring - assembling).as_secs_f64();
        let elim = match self.partial_cholesky(front, b, nf, lead) {
            Ok(e) => e,
            Err(e) => {
                self.keep_spare_front(assembled);
                return Err(e);
            }
        };
        self.profile.factor += factoring.elapsed().as_secs_f64();
        self.profile.count_front(nf, dim, factors.len());
        Ok(Some(SplitChild {
            frontals: lead.to_vec(),
            separator,
            elim,
            orphans,
            assembled: (assembled, assembled_b),
        }))
    }

    /// The new root's front, unfactored (the next cache): the cached one's `rows` (the kept
    /// frontals'), the split child's Schur complement folded in, the new variables appended
    /// and the admitted factors added.
    fn extended_root_front(
        &mut self,
        frontals: &[usize],
        dim: usize,
        rows: &[usize],
        child: Option<&SplitChild>,
        admitted: &[usize],
    ) -> (Mat<f64>, Vec<f64>) {
        let assembling = Instant::now();
        // The cached front becomes the new one in place: its kept rows move up, the new
        // variables' rows are zeroed (no copy of the whole window per step).
        let cache = self.root_cache.as_mut().expect("checked");
        let limit = cache.growth_limit();
        let mut h = std::mem::replace(&mut cache.h, Mat::new());
        let mut b = std::mem::take(&mut cache.b);
        h.reserve(limit, limit);
        keep_rows(&mut h, &mut b, rows);
        h.resize_with(dim, dim, |_, _| 0.0);
        b.resize(dim, 0.0);
        let mut offset = 0;
        for &v in frontals {
            self.scratch2[v] = offset;
            offset += self.var(v).dim;
        }
        let folding = Instant::now();
        if let Some(c) = child {
            self.fold_child(&mut h, &mut b, c);
        }
        let adding = Instant::now();
        self.add_factors(&mut h, &mut b, admitted);
        for &v in frontals {
            self.scratch2[v] = NONE;
        }
        let p = &mut self.profile;
        p.assemble += ((folding - assembling) + adding.elapsed()).as_secs_f64();
        p.extend_add += (adding - folding).as_secs_f64();
        (h, b)
    }

    /// Subtracts the split child's Schur complement `L₂₁L₂₁ᵀ` (and `L₂₁d` from `b`) at its
    /// separator's offsets (in `scratch2`). The child's elimination already took it from its
    /// assembled separator block, so it is read off as the boundary minus that block — one
    /// pass over the block instead of a second rank-`nf` product. In place where the
    /// separator's rows are one contiguous block of the root's (the usual case: a window's
    /// variables in time order).
    fn fold_child(&mut self, h: &mut Mat<f64>, b: &mut [f64], c: &SplitChild) {
        let (nf, ns) = (c.elim.nf, c.elim.ns());
        let (assembled, assembled_b) = (&c.assembled.0, &c.assembled.1);
        let boundary_b = c.elim.boundary_b();
        let first = self.scratch2[c.separator[0]];
        let mut next = first;
        let contiguous = c.separator.iter().all(|&v| {
            let at = self.scratch2[v] == next;
            next += self.var(v).dim;
            at
        });
        let add_difference = |dst: &mut Mat<f64>, at: usize, db: &mut [f64]| {
            for j in 0..ns {
                let boundary = &c.elim.front.col_as_slice(nf + j)[nf + j..];
                let before = &assembled.col_as_slice(j)[j..];
                let col = &mut dst.col_as_slice_mut(at + j)[at + j..at + ns];
                for ((d, a), p) in col.iter_mut().zip(boundary).zip(before) {
                    *d += a - p;
                }
            }
            for ((d, a), p) in db.iter_mut().zip(boundary_b).zip(assembled_b) {
                *d += a - p;
            }
        };
        if contiguous {
            add_difference(h, first, &mut b[first..first + ns]);
            return;
        }
        let mut update = self.zeroed_front(ns);
        let mut ub = vec![0.0; ns];
        add_difference(&mut update, 0, &mut ub);
        let var_dim = |v: usize| self.var(v).dim;
        add_boundary(
            h,
            b,
            &c.separator,
            update.as_ref(),
            &ub,
            &self.scratch2,
            var_dim,
        );
        self.keep_spare_front(update);
    }

    /// Steps 8–9 of the fast path: the child and the new root replace the old root, the cache
    /// moves to the new root, back-substitution.
    fn install_extended_root(
        &mut self,
        root: usize,
        order: Vec<usize>,
        factored: FactoredRoot,
        child: Option<SplitChild>,
        (h, b): (Mat<f64>, Vec<f64>),
        report: &mut UpdateReport,
    ) {
        let solving = Instant::now();
        let old_children = self.clique(root).children.clone();
        let mut new_cliques = Vec::with_capacity(2);
        let mut moved: Vec<usize> = Vec::new();
        if let Some(c) = child {
            moved = c.orphans.clone();
            report.reeliminated_variables += c.frontals.len();
            new_cliques.push(NewClique {
                frontals: c.frontals,
                separator: c.separator,
                items: Vec::new(),
                children: Vec::new(),
                orphans: c.orphans,
                numeric: Some(c.elim),
            });
        }
        let FactoredRoot {
            elim: root_elim,
            frontals,
            band,
        } = factored;
        report.reeliminated_variables += frontals.len();
        new_cliques.push(NewClique {
            frontals,
            separator: Vec::new(),
            items: Vec::new(),
            children: (0..new_cliques.len()).collect(),
            orphans: old_children
                .iter()
                .copied()
                .filter(|o| !moved.contains(o))
                .collect(),
            numeric: Some(root_elim),
        });
        report.reeliminated_cliques = new_cliques.len();
        let top = Top {
            cliques: vec![root],
            vars: Vec::new(),
            dropped: Vec::new(),
            orphans: old_children,
        };
        let ids = self.install_cliques(&top, &mut new_cliques);
        let new_root = *ids.last().expect("the root");
        let cache = self.root_cache.as_mut().expect("checked");
        cache.h = h;
        cache.b = b;
        cache.order = order;
        cache.band = band;
        cache.clique = new_root;
        report.solved_cliques = self.backsubstitute_top(&ids, &new_cliques);
        self.profile.solve = solving.elapsed().as_secs_f64();
    }

    /// Adds the cached information of `factors` at the offsets in `scratch2`.
    fn add_factors(&self, front: &mut Mat<f64>, b: &mut [f64], factors: &[usize]) {
        let var_dim = |v: usize| self.var(v).dim;
        for &f in factors {
            let fs = self.fac(f);
            add_symmetric_lower(front, b, &fs.vars, &fs.hess, &fs.b, &self.scratch2, var_dim);
        }
    }

    /// A copy of `src`'s lower triangle, in a spare front when one fits.
    pub(super) fn spare_copy(&mut self, src: &Mat<f64>) -> Mat<f64> {
        let n = src.nrows();
        let mut dst = self.unzeroed_front(n);
        for j in 0..n {
            dst.col_as_slice_mut(j)[j..].copy_from_slice(&src.col_as_slice(j)[j..]);
        }
        dst
    }
}

/// Keeps the rows and columns `rows` (increasing) of a front's lower triangle and its
/// right-hand side, moved up and to the left in place, and truncates it to them. Column `j`
/// reads column `rows[j] ≥ j` at rows `rows[i] ≥ i`, so ascending order reads every entry
/// before it is overwritten.
fn keep_rows(h: &mut Mat<f64>, b: &mut Vec<f64>, rows: &[usize]) {
    let kept = rows.len();
    let contiguous = rows.windows(2).all(|w| w[1] == w[0] + 1);
    for j in 0..kept {
        let src = rows[j];
        if src == j {
            if contiguous {
                break; // the identity from here on
            }
            let col = h.col_as_slice_mut(j);
            for i in j..kept {
                col[i] = col[rows[i]];
            }
        } else {
            let (left, right) = h.as_mut().split_at_col_mut(src);
            let from = right
                .col(0)
                .try_as_col_major()
                .expect("a front is column-major");
            let to = left
                .col_mut(j)
                .try_as_col_major_mut()
                .expect("a front is column-major")
                .as_slice_mut();
            let from = from.as_slice();
            if contiguous {
                to[j..kept].copy_from_slice(&from[src..src + kept - j]);
            } else {
                for i in j..kept {
                    to[i] = from[rows[i]];
                }
            }
        }
    }
    for (j, &src) in rows.iter().enumerate() {
        b[j] = b[src];
    }
    h.truncate(kept, kept);
    b.truncate(kept);
}
