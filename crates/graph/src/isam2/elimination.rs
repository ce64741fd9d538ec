//! Steps 5–9 of an update: find the affected top of the Bayes tree, re-eliminate it
//! (multifrontal, relaxed supernodes) from the cached linear factors inside it and the orphans'
//! boundaries, put the new cliques in its place, re-attach the orphans and back-substitute.

use super::extend_root::{RootCache, UnfactoredFront, ROOT_CACHE_MIN_DIM};
use super::front::{add_boundary, add_symmetric_lower, EliminatedFront};
use super::{Clique, Isam2, Item, NewClique, NONE};
use crate::{GraphError, UpdateReport};
use std::time::Instant;

/// Relaxed supernodes: most variables a merge may add to a front's separator …
const RELAX_EXTRA: usize = 2;
/// … and most frontal variables of a relaxed front.
const RELAX_FRONTALS: usize = 8;

/// The part of the tree an update re-eliminates.
pub(super) struct Top {
    /// Its cliques: those of the affected variables and all their ancestors.
    pub(super) cliques: Vec<usize>,
    /// Its variables that keep a solved factor (marked in `scratch` until `factors_inside`).
    pub(super) vars: Vec<usize>,
    /// Its variables that lost every solved factor: they leave the system.
    pub(super) dropped: Vec<usize>,
    /// Children of top cliques outside the top.
    pub(super) orphans: Vec<usize>,
}

impl Isam2 {
    /// Steps 5–9: remove the top holding `affected`, re-eliminate it, re-attach the orphans and
    /// back-substitute.
    pub(super) fn reeliminate(
        &mut self,
        affected: &[usize],
        observed: &[usize],
        report: &mut UpdateReport,
    ) -> Result<(), GraphError> {
        if affected.is_empty() {
            return Ok(());
        }
        let started = Instant::now();
        self.ensure_scratch();
        // 5. The top, and 6. the solved factors wholly inside it.
        let top = self.find_top(affected);
        if let Some(cache) = self.root_cache.take_if(|c| top.cliques.contains(&c.clique)) {
            self.keep_spare_front(cache.into_front());
        }
        let items_f = self.factors_inside(&top.vars);
        // 7. Order it (the observed variables last) and eliminate.
        let (order, dense_from) =
            self.constrained_order(&top.vars, observed, &items_f, &top.orphans)?;
        for (p, &v) in order.iter().enumerate() {
            self.scratch[v] = p;
        }
        let result = self.eliminate(&order, dense_from, &items_f, &top.orphans);
        for &v in &order {
            self.scratch[v] = NONE;
            self.scratch2[v] = NONE;
        }
        let (mut new_cliques, root_front) = result?;
        report.reeliminated_variables = order.len();
        report.reeliminated_cliques = new_cliques.len();
        let solving = Instant::now();
        // The symbolic part is what elimination's numeric fronts did not take.
        self.profile.symbolic =
            (solving - started).as_secs_f64() - self.profile.assemble - self.profile.factor;
        // 8. The new cliques replace the top; the orphans hang below them again.
        let ids = self.install_cliques(&top, &mut new_cliques);
        if let (Some((h, b)), Some(&root)) = (root_front, ids.last()) {
            let order = self.clique(root).frontals.clone();
            self.root_cache = Some(RootCache::new(root, order, h, b));
        }
        // 9. Back-substitution.
        report.solved_cliques = self.backsubstitute_top(&ids, &new_cliques);
        self.profile.solve = solving.elapsed().as_secs_f64();
        Ok(())
    }

    /// Step 5: the cliques of `affected` and their ancestors, their variables and the orphans.
    fn find_top(&mut self, affected: &[usize]) -> Top {
        let mut cliques: Vec<usize> = Vec::new();
        let mut vars: Vec<usize> = Vec::new();
        let seen_var = |v: usize, scratch: &mut Vec<usize>, out: &mut Vec<usize>| {
            if scratch[v] == NONE {
                scratch[v] = 0;
                out.push(v);
            }
        };
        for &v in affected {
            let mut c = self.var(v).clique;
            if c == NONE {
                seen_var(v, &mut self.scratch, &mut vars);
                continue;
            }
            while c != NONE && !self.clique_mark[c] {
                self.clique_mark[c] = true;
                cliques.push(c);
                c = self.clique(c).parent;
            }
        }
        for &c in &cliques {
            for &v in &self.cliques[c].as_ref().expect("live").frontals {
                seen_var(v, &mut self.scratch, &mut vars);
            }
        }
        // Variables that lost all their solved factors leave the system.
        let mut dropped: Vec<usize> = Vec::new();
        vars.retain(|&v| {
            let keep = self.var(v).factors.iter().any(|&f| self.fac(f).in_system);
            if !keep {
                dropped.push(v);
            }
            keep
        });
        for &v in &dropped {
            self.scratch[v] = NONE;
        }
        let mut orphans: Vec<usize> = Vec::new();
        for &c in &cliques {
            for &ch in &self.clique(c).children {
                if !self.clique_mark[ch] {
                    orphans.push(ch);
                }
            }
        }
        for &c in &cliques {
            self.clique_mark[c] = false;
        }
        Top {
            cliques,
            vars,
            dropped,
            orphans,
        }
    }

    /// Step 6: the solved factors whose variables all lie in the top (marked in `scratch`),
    /// each listed once, under its first variable; clears the marks.
    fn factors_inside(&mut self, top_vars: &[usize]) -> Vec<usize> {
        let mut items = Vec::new();
        for &v in top_vars {
            for &f in &self.var(v).factors {
                let fs = self.fac(f);
                // A factor is listed under each of its variables: test it under its first.
                if fs.vars[0] == v
                    && fs.in_system
                    && fs.vars.iter().all(|&u| self.scratch[u] != NONE)
                {
                    items.push(f);
                }
            }
        }
        for &v in top_vars {
            self.scratch[v] = NONE;
        }
        items
    }

    /// Step 8: drops the top's cliques, takes the dropped variables out of the system, stores
    /// the new cliques and links them with each other and with the orphans. Returns the new
    /// cliques' ids, children first.
    pub(super) fn install_cliques(
        &mut self,
        top: &Top,
        new_cliques: &mut [NewClique],
    ) -> Vec<usize> {
        for &c in &top.cliques {
            if let Some(dropped) = self.cliques[c].take() {
                self.keep_spare_front(dropped.elim.front);
            }
            self.free_cliques.push(c);
        }
        for &v in &top.dropped {
            self.set_in_system(v, false);
            let s = self.var_mut(v);
            s.clique = NONE;
            s.delta.iter_mut().for_each(|d| *d = 0.0);
        }
        let mut ids = Vec::with_capacity(new_cliques.len());
        for nc in new_cliques.iter_mut() {
            let clique = Clique {
                frontals: std::mem::take(&mut nc.frontals),
                separator: std::mem::take(&mut nc.separator),
                elim: nc.numeric.take().expect("eliminated"),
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
        for (nc, &id) in new_cliques.iter().zip(&ids) {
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
        ids
    }

    /// Step 9: the new cliques top-down (reverse creation), then the wildfire into the orphans,
    /// descending only where Δ changed by more than α. Returns the cliques solved.
    pub(super) fn backsubstitute_top(&mut self, ids: &[usize], new_cliques: &[NewClique]) -> usize {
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
        solved
    }

    /// Symbolic and numeric multifrontal elimination of `order` (positions in `scratch`);
    /// the cliques come back children first, with the last one's unfactored front when it is
    /// a root worth keeping for the fast path.
    fn eliminate(
        &mut self,
        order: &[usize],
        dense_from: Option<usize>,
        items_f: &[usize],
        orphans: &[usize],
    ) -> Result<(Vec<NewClique>, Option<UnfactoredFront>), GraphError> {
        let assigned = self.assign_items(order.len(), items_f, orphans);
        let mut cliques = self.symbolic(order, assigned, dense_from);
        // Numeric, children first: cliques by their last frontal's position.
        let mut by_done: Vec<usize> = (0..cliques.len()).collect();
        by_done
            .sort_unstable_by_key(|&c| self.scratch[*cliques[c].frontals.last().expect("frontal")]);
        let mut root_front = None;
        for (i, &c) in by_done.iter().enumerate() {
            let keep = self.params.extend_root && i + 1 == by_done.len();
            let (e, kept) = self.eliminate_front(&cliques, c, keep)?;
            cliques[c].numeric = Some(e);
            root_front = kept;
        }
        Ok((children_first(cliques, &by_done), root_front))
    }

    /// Each factor and orphan boundary goes to its first-eliminated variable's position.
    fn assign_items(&self, n: usize, items_f: &[usize], orphans: &[usize]) -> Vec<Vec<Item>> {
        let mut assigned: Vec<Vec<Item>> = vec![Vec::new(); n];
        let first = |vars: &[usize]| vars.iter().map(|&v| self.scratch[v]).min();
        for &f in items_f {
            let p = first(&self.fac(f).vars).expect("non-empty factor");
            assigned[p].push(Item::Factor(f));
        }
        for &o in orphans {
            let p = first(&self.clique(o).separator).expect("orphan has a separator");
            assigned[p].push(Item::Orphan(o));
        }
        assigned
    }

    /// The symbolic elimination: each variable's pattern from its items and its children's
    /// separators, merged into relaxed supernodes.
    fn symbolic(
        &self,
        order: &[usize],
        mut assigned: Vec<Vec<Item>>,
        dense_from: Option<usize>,
    ) -> Vec<NewClique> {
        let n = order.len();
        let mut cliques: Vec<NewClique> = Vec::new();
        let mut waiting: Vec<Vec<usize>> = vec![Vec::new(); n]; // new cliques whose separator starts at p
        let mut seen = vec![NONE; n];
        for p in 0..n {
            let children = std::mem::take(&mut waiting[p]);
            let items = std::mem::take(&mut assigned[p]);
            let mut pat = self.pattern(p, &items, &children, &cliques, &mut seen);
            // A dense root: its first position reaches every later one, so each later
            // position's pattern is its child's separator and merges into it.
            if dense_from == Some(p) {
                pat = (p..n).collect();
            }
            let sep: Vec<usize> = pat[1..].iter().map(|&q| order[q]).collect();
            let idx = match merge_target(&cliques, &children, pat.len()) {
                Some(c) => {
                    let k = &mut cliques[c];
                    k.frontals.push(order[p]);
                    k.separator = sep;
                    k.items.extend(items);
                    k.children
                        .extend(children.iter().copied().filter(|&x| x != c));
                    c
                }
                None => {
                    cliques.push(NewClique {
                        frontals: vec![order[p]],
                        separator: sep,
                        items,
                        children,
                        orphans: Vec::new(),
                        numeric: None,
                    });
                    cliques.len() - 1
                }
            };
            if let Some(&first) = pat.get(1) {
                waiting[first].push(idx);
            }
        }
        for k in cliques.iter_mut() {
            k.orphans = k
                .items
                .iter()
                .filter_map(|it| match *it {
                    Item::Orphan(o) => Some(o),
                    Item::Factor(_) => None,
                })
                .collect();
        }
        cliques
    }

    /// The positions position `p` is eliminated with: itself, its items' variables and its
    /// children's separators (sorted, `p` first). `seen[q] == p` marks a position already in
    /// (so only distinct positions are sorted: children's separators overlap heavily).
    fn pattern(
        &self,
        p: usize,
        items: &[Item],
        children: &[usize],
        cliques: &[NewClique],
        seen: &mut [usize],
    ) -> Vec<usize> {
        let mut pat: Vec<usize> = vec![p];
        seen[p] = p;
        let mut add = |q: usize, pat: &mut Vec<usize>| {
            if seen[q] != p {
                seen[q] = p;
                pat.push(q);
            }
        };
        for it in items {
            let vars = match *it {
                Item::Factor(f) => &self.fac(f).vars,
                Item::Orphan(o) => &self.clique(o).separator,
            };
            for &u in vars {
                add(self.scratch[u], &mut pat);
            }
        }
        for &c in children {
            for &u in &cliques[c].separator {
                add(self.scratch[u], &mut pat);
            }
        }
        pat.sort_unstable();
        debug_assert!(pat[0] == p);
        pat
    }

    /// Assembles clique `c`'s front from its items and its children's boundaries and
    /// eliminates its frontal variables; with `keep_root`, a root's unfactored front comes
    /// back too (when it is large enough to be worth keeping).
    fn eliminate_front(
        &mut self,
        cliques: &[NewClique],
        c: usize,
        keep_root: bool,
    ) -> Result<(EliminatedFront, Option<UnfactoredFront>), GraphError> {
        let assembling = Instant::now();
        let k = &cliques[c];
        // Offsets within a front go in the second scratch map.
        let mut dim = 0;
        for &v in k.frontals.iter().chain(&k.separator) {
            self.scratch2[v] = dim;
            dim += self.var(v).dim;
        }
        let nf: usize = k.frontals.iter().map(|&v| self.var(v).dim).sum();
        let mut front = self.zeroed_front(dim);
        let offset = &self.scratch2;
        let mut b = vec![0.0; dim];
        let var_dim = |v: usize| self.var(v).dim;
        let mut factors = 0;
        for it in &k.items {
            match *it {
                Item::Factor(f) => {
                    let fs = self.fac(f);
                    add_symmetric_lower(
                        &mut front, &mut b, &fs.vars, &fs.hess, &fs.b, offset, var_dim,
                    );
                    factors += 1;
                }
                Item::Orphan(o) => {
                    let cl = self.clique(o);
                    let (h, hb) = (cl.elim.boundary_h(), cl.elim.boundary_b());
                    add_boundary(&mut front, &mut b, &cl.separator, h, hb, offset, var_dim);
                }
            }
        }
        let extending = Instant::now();
        for &ch in &k.children {
            let e = cliques[ch]
                .numeric
                .as_ref()
                .expect("child eliminated first");
            let (h, hb) = (e.boundary_h(), e.boundary_b());
            add_boundary(
                &mut front,
                &mut b,
                &cliques[ch].separator,
                h,
                hb,
                offset,
                var_dim,
            );
        }
        let extended = Instant::now();
        // The fast path's copy of the root, before it is factored (assembly's time).
        let kept = (keep_root && k.separator.is_empty() && dim >= ROOT_CACHE_MIN_DIM)
            .then(|| (self.spare_copy(&front), b.clone()));
        let factoring = Instant::now();
        self.profile.assemble += ((extending - assembling) + (factoring - extended)).as_secs_f64();
        self.profile.extend_add += (extended - extending).as_secs_f64();
        let e = self.partial_cholesky(front, b, nf, &k.frontals)?;
        self.profile.factor += factoring.elapsed().as_secs_f64();
        self.profile.count_front(nf, dim, factors);
        Ok((e, kept))
    }
}

/// Fundamental supernodes (a child's separator is exactly this pattern), relaxed: also merge
/// when the pattern adds at most [`RELAX_EXTRA`] variables to the child's separator, up to
/// [`RELAX_FRONTALS`] frontals. The explicit zeros cost little, and fewer, larger fronts save
/// most of the assembly on banded (time-series) graphs.
fn merge_target(cliques: &[NewClique], children: &[usize], pattern_len: usize) -> Option<usize> {
    children
        .iter()
        .copied()
        .filter(|&c| {
            let k = &cliques[c];
            k.separator.len() == pattern_len
                || (k.frontals.len() < RELAX_FRONTALS
                    && k.separator.len() + RELAX_EXTRA >= pattern_len)
        })
        .max_by_key(|&c| cliques[c].separator.len())
}

/// The cliques in `by_done` order (children first: a merged clique can be created early and
/// finish late), so that reverse order is a valid top-down order; child indices renumbered.
fn children_first(cliques: Vec<NewClique>, by_done: &[usize]) -> Vec<NewClique> {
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
    sorted
}
