//! Marginalising whole leaf subtrees of the Bayes tree: the oldest variables of a time-ordered
//! tree, as a fixed lag drops them, without re-eliminating anything.
//!
//! The tree is `∏ p(F_c | S_c)`; removing subtrees whose frontals are all dropped leaves the
//! exact marginal of the rest, so the remaining cliques stay as they are. What the removed
//! factors contributed reaches the rest only through each removed subtree's top boundary (its
//! Schur complement on the separator), which becomes a [`LinearContainerFactor`] holding that
//! boundary as its linearisation. A clique hangs below the clique of its separator's first
//! variable, so the container names a frontal of the parent: a re-elimination takes it exactly
//! when it re-eliminates the parent, whose front holds the boundary until then — never twice.

use super::{FactorSlot, Isam2, NONE};
use crate::linear_container::LinearContainerFactor;
use crate::{Factor, GraphError, Key, Matrix, Variable};
use std::sync::Arc;

/// A removed subtree's boundary, as the factor that replaces it.
struct Boundary {
    vars: Vec<usize>,
    hess: Vec<f64>,
    b: Vec<f64>,
    factor: Arc<dyn Factor>,
}

impl Isam2 {
    /// Marginalises those of `keys` whose cliques form whole subtrees of the Bayes tree (every
    /// frontal among `keys`, every descendant too, every factor solved), without re-eliminating:
    /// the rest of the tree is already their marginal. Returns the keys dropped; the others
    /// stay (in a time-ordered tree, those sharing a clique with a newer variable), and a later
    /// call can take them. An unknown key is an error, and nothing changes then.
    pub fn marginalize_leaves(&mut self, keys: &[Key]) -> Result<Vec<Key>, GraphError> {
        let m = self.slots_of(keys)?;
        self.ensure_scratch();
        let dropped = self.droppable_cliques(&m);
        let boundaries = self.removed_boundaries(&dropped);
        for &c in &dropped {
            self.clique_mark[c] = false;
        }
        let boundaries = boundaries?;
        let mut keys_dropped = Vec::new();
        for &c in &dropped {
            keys_dropped.extend(self.clique(c).frontals.iter().map(|&v| self.var(v).key));
        }
        self.remove_subtrees(&dropped);
        for boundary in boundaries {
            self.insert_solved(boundary);
        }
        self.flush_touched();
        keys_dropped.sort_unstable();
        Ok(keys_dropped)
    }

    /// The cliques to drop (marked in `clique_mark`): all frontals in `m`, every factor
    /// solved, every child dropped too.
    fn droppable_cliques(&mut self, m: &[usize]) -> Vec<usize> {
        for &v in m {
            self.scratch[v] = 0;
        }
        let mut cands: Vec<usize> = m
            .iter()
            .map(|&v| self.var(v).clique)
            .filter(|&c| c != NONE)
            .collect();
        cands.sort_unstable();
        cands.dedup();
        for &c in &cands {
            let whole = self.clique(c).frontals.iter().all(|&v| {
                self.scratch[v] != NONE
                    && self.var(v).factors.iter().all(|&f| self.fac(f).in_system)
            });
            self.clique_mark[c] = whole;
        }
        for &v in m {
            self.scratch[v] = NONE;
        }
        // A clique with a kept child stays, and so does every ancestor.
        for &c in &cands {
            if self.clique_mark[c]
                && self
                    .clique(c)
                    .children
                    .iter()
                    .any(|&ch| !self.clique_mark[ch])
            {
                let mut up = c;
                while up != NONE && self.clique_mark[up] {
                    self.clique_mark[up] = false;
                    up = self.clique(up).parent;
                }
            }
        }
        // A top whose separator holds none of its parent's frontals would leave a container
        // that a re-elimination above the parent could take while the parent's front still
        // holds the boundary. Elimination never builds one (a clique hangs below the clique of
        // its separator's first variable); should one appear, that subtree's top stays.
        loop {
            let stray = cands.iter().copied().find(|&c| {
                let parent = self.clique(c).parent;
                self.clique_mark[c]
                    && parent != NONE
                    && !self.clique_mark[parent]
                    && !self
                        .clique(c)
                        .separator
                        .iter()
                        .any(|v| self.clique(parent).frontals.contains(v))
            });
            match stray {
                Some(c) => self.clique_mark[c] = false,
                None => break,
            }
        }
        cands.retain(|&c| self.clique_mark[c]);
        cands
    }

    /// The boundary factor of each dropped subtree's top (the dropped cliques are marked).
    fn removed_boundaries(&self, dropped: &[usize]) -> Result<Vec<Boundary>, GraphError> {
        let mut out = Vec::new();
        for &c in dropped {
            let clique = self.clique(c);
            let parent = clique.parent;
            if parent != NONE && self.clique_mark[parent] || clique.separator.is_empty() {
                continue;
            }
            let vars = clique.separator.clone();
            let n = clique.elim.ns();
            let (h, hb) = (clique.elim.boundary_h(), clique.elim.boundary_b());
            // Only the lower triangle of a boundary is kept up to date.
            let full = Matrix::from_fn(n, n, |r, c| h[(r.max(c), r.min(c))]);
            let b = hb.to_vec();
            let keys: Vec<Key> = vars.iter().map(|&v| self.var(v).key).collect();
            let points: Vec<Variable> = vars.iter().map(|&v| self.var(v).theta.clone()).collect();
            // The solver's layout: the lower triangle packed column by column.
            let hess: Vec<f64> = (0..n)
                .flat_map(|c| (c..n).map(move |r| (r, c)))
                .map(|(r, c)| full[(r, c)])
                .collect();
            let factor =
                LinearContainerFactor::from_information_deferred(keys, points, full, b.clone())?;
            out.push(Boundary {
                vars,
                hess,
                b,
                factor: Arc::new(factor),
            });
        }
        Ok(out)
    }

    /// Drops the cliques, their frontal variables and every factor on those.
    fn remove_subtrees(&mut self, dropped: &[usize]) {
        for &c in dropped {
            if let Some(cache) = self.root_cache.take_if(|r| r.clique == c) {
                self.keep_spare_front(cache.into_front());
            }
            let parent = self.clique(c).parent;
            if let Some(p) = self.cliques.get_mut(parent).and_then(|p| p.as_mut()) {
                p.children.retain(|&ch| ch != c);
            }
        }
        // The dropped variables' own factor lists go with them: only the kept variables'
        // lists lose entries (a block in contact drops ~2000 factors).
        let gone: Vec<usize> = dropped
            .iter()
            .flat_map(|&c| self.clique(c).frontals.iter().copied())
            .collect();
        for &v in &gone {
            self.scratch[v] = 0;
        }
        for &v in &gone {
            for f in std::mem::take(&mut self.var_mut(v).factors) {
                let Some(fs) = self.factors[f].take() else {
                    continue;
                };
                for &u in &fs.vars {
                    if self.scratch[u] == NONE {
                        self.var_mut(u).factors.retain(|&x| x != f);
                    }
                }
                self.free_factors.push(f);
            }
        }
        for &v in &gone {
            self.scratch[v] = NONE;
            self.free_variable(v);
        }
        for &c in dropped {
            if let Some(clique) = self.cliques[c].take() {
                self.free_cliques.push(c);
                self.keep_spare_front(clique.elim.front);
            }
        }
    }

    /// A factor whose linearisation the tree already holds: in the system, nothing affected;
    /// its variables' Θ is frozen from now on.
    fn insert_solved(&mut self, boundary: Boundary) {
        self.store_factor(FactorSlot {
            factor: boundary.factor,
            vars: boundary.vars.clone(),
            hess: boundary.hess,
            b: boundary.b,
            in_system: true,
        });
        for v in boundary.vars {
            self.var_mut(v).fixed = true;
            self.relin_candidates.remove(&v);
        }
    }
}
