//! The elimination order of the re-eliminated top: the variables of the new factors last
//! (constrained ordering), each group by approximate minimum degree or by insertion order.

use super::extend_root::ROOT_CACHE_MIN_DIM;
use super::{Isam2, NONE};
use crate::{GraphError, TopOrdering};

/// Largest last group made one dense root ([`Isam2::dense_root_from`]): a tactile window of
/// 40 steps of two SE(2) poses is 246 dimensions; a first update with every variable observed
/// (a batch) is eliminated by its own structure.
const DENSE_ROOT_MAX_DIM: usize = 384;

impl Isam2 {
    /// The top's variables in elimination order: the unconstrained ones, then the `observed`
    /// ones (those of the factors admitted now), each group ordered as the parameters say;
    /// and, where the last group is to be one dense root clique ([`Self::dense_root_from`]),
    /// its first position.
    pub(super) fn constrained_order(
        &mut self,
        top: &[usize],
        observed: &[usize],
        items_f: &[usize],
        orphans: &[usize],
    ) -> Result<(Vec<usize>, Option<usize>), GraphError> {
        let mut order = Vec::with_capacity(top.len());
        let groups = self.order_groups(top, observed);
        let dense_from = self.dense_root_from(&groups);
        for members in groups {
            if members.is_empty() {
                continue;
            }
            if self.params.ordering == TopOrdering::Insertion {
                let mut m = members;
                m.sort_by_key(|&v| self.var(v).birth);
                order.extend(m);
            } else {
                order.extend(self.amd_of(&members, items_f, orphans)?);
            }
        }
        Ok((order, dense_from))
    }

    /// In time order, with the fast path on, the last group — the observed variables and the
    /// ones newer than the median observed — is eliminated as one root clique where it is as
    /// large as a root the fast path keeps and not larger than [`DENSE_ROOT_MAX_DIM`] (a
    /// small group, as a physics-only chain's four poses, keeps its own structure: made one
    /// clique, a physics-only tracker's tree under full smoothing turned into a chain whose
    /// relinearisations re-eliminated most of it). Eliminated by its own structure, a window
    /// that is still filling (a contact's first 40 steps, whose new factors reach back to its
    /// first step) leaves its oldest observed variables in a chain of cliques below the root,
    /// so the next step, which observes them again, takes the general path with them; in one
    /// root, the next step extends the root. The root is dense after its first few variables
    /// anyway (a tactile window's fill-in): the explicit zeros cost little.
    fn dense_root_from(&self, groups: &[Vec<usize>; 2]) -> Option<usize> {
        let dim: usize = groups[1].iter().map(|&v| self.var(v).dim).sum();
        (self.params.ordering == TopOrdering::Insertion
            && self.params.extend_root
            && (ROOT_CACHE_MIN_DIM..=DENSE_ROOT_MAX_DIM).contains(&dim))
        .then_some(groups[0].len())
    }

    /// `top` split into the unconstrained variables and the observed ones (with, in time
    /// order, those newer than the median observed one), each in `top`'s order.
    fn order_groups(&mut self, top: &[usize], observed: &[usize]) -> [Vec<usize>; 2] {
        // scratch2 holds the group: 0 unconstrained, 1 observed.
        for &v in top {
            self.scratch2[v] = 0;
        }
        let mut births: Vec<u64> = Vec::new();
        for &v in observed {
            if self.scratch2[v] == 0 {
                self.scratch2[v] = 1;
                births.push(self.var(v).birth);
            }
        }
        // In time order, the variables newer than the median observed one go last as well: a
        // tactile window's gap (steps t−1 … t−k_min, not observed now, observed soon) then
        // stays in the root with the window, and the next update touches the root alone.
        if let Some(median) =
            median_birth(&mut births).filter(|_| self.params.ordering == TopOrdering::Insertion)
        {
            for &v in top {
                if self.scratch2[v] == 0 && self.var(v).birth > median {
                    self.scratch2[v] = 1;
                }
            }
        }
        let group = |g: usize| -> Vec<usize> {
            top.iter()
                .copied()
                .filter(|&v| self.scratch2[v] == g)
                .collect()
        };
        let groups = [group(0), group(1)];
        for &v in top {
            self.scratch2[v] = NONE;
        }
        groups
    }

    /// `members` by approximate minimum degree on the graph the top's factors and the orphans'
    /// separators make among them.
    fn amd_of(
        &mut self,
        members: &[usize],
        items_f: &[usize],
        orphans: &[usize],
    ) -> Result<Vec<usize>, GraphError> {
        // scratch2 holds the local index.
        for (i, &v) in members.iter().enumerate() {
            self.scratch2[v] = i;
        }
        let local = &self.scratch2;
        let mut adj: Vec<Vec<usize>> = (0..members.len()).map(|i| vec![i]).collect();
        let mut connect = |vars: &[usize]| {
            let l: Vec<usize> = vars
                .iter()
                .map(|&v| local[v])
                .filter(|&i| i != NONE)
                .collect();
            for &a in &l {
                for &b in &l {
                    if a != b {
                        adj[a].push(b);
                    }
                }
            }
        };
        for &f in items_f {
            connect(&self.fac(f).vars);
        }
        for &o in orphans {
            connect(&self.clique(o).separator);
        }
        for l in adj.iter_mut() {
            l.sort_unstable();
            l.dedup();
        }
        for &v in members {
            self.scratch2[v] = NONE;
        }
        let pos = crate::sparse::amd_order(&adj)?;
        let mut by_pos = vec![0usize; members.len()];
        for (i, &p) in pos.iter().enumerate() {
            by_pos[p] = members[i];
        }
        Ok(by_pos)
    }
}

/// The median of distinct variables' insertion counters: where a time series' observed
/// window is centred. The ordering keeps what is newer in the root, and the fast path
/// (`extend_root`) splits off what is older — one rule, so the two agree on the window.
pub(super) fn median_birth(births: &mut [u64]) -> Option<u64> {
    births.sort_unstable();
    births.get(births.len() / 2).copied()
}
