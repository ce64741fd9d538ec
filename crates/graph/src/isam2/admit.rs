//! Held-back variables: a variable joins the solved system once a part of the graph that is
//! anchored (touching the system, or holding an absolute factor) constrains it; its factors
//! join when all their variables have.

use super::undo::Undo;
use super::Isam2;
use crate::hash::IntMap;
use crate::GraphError;

/// The representative of `x` in a union-find forest.
fn root(parent: &IntMap<usize, usize>, mut x: usize) -> usize {
    while let Some(&q) = parent.get(&x) {
        if q == x {
            break;
        }
        x = q;
    }
    x
}

impl Isam2 {
    /// Step 4: admits held-back variables whose part of the graph is now constrained, and the
    /// held-back factors whose variables are all admitted, linearising them (at the updated Θ).
    pub(super) fn admit(
        &mut self,
        undo: &mut Undo,
        affected: &mut Vec<usize>,
        removing: &[usize],
    ) -> Result<(), GraphError> {
        let pending_factors: Vec<usize> = self
            .pending
            .iter()
            .copied()
            .filter(|f| !removing.contains(f))
            .collect();
        if pending_factors.is_empty() {
            return Ok(());
        }
        for v in self.anchored_held_back(&pending_factors) {
            self.set_in_system(v, true);
            undo.admitted_vars.push(v);
        }
        for &f in &pending_factors {
            if self.fac(f).vars.iter().all(|&v| self.var(v).in_system) {
                let (h, b) = self.linearize_factor(self.fac(f))?;
                let fs = self.factors[f].as_mut().expect("live");
                fs.hess = h;
                fs.b = b;
                fs.in_system = true;
                affected.extend(fs.vars.iter().copied());
                undo.admitted_factors.push(f);
            }
        }
        if !undo.admitted_factors.is_empty() {
            let admitted = &undo.admitted_factors;
            self.pending.retain(|f| !admitted.contains(f));
        }
        Ok(())
    }

    /// The held-back variables (sorted) of the components that the held-back factors
    /// `pending` make, where some factor of the component touches the system or anchors the
    /// gauge.
    fn anchored_held_back(&self, pending: &[usize]) -> Vec<usize> {
        // Union-find over held-back variables through held-back factors.
        let mut parent: IntMap<usize, usize> = IntMap::default();
        let mut held: Vec<usize> = Vec::new();
        for &f in pending {
            held.clear();
            held.extend(
                self.fac(f)
                    .vars
                    .iter()
                    .copied()
                    .filter(|&v| !self.var(v).in_system),
            );
            for &v in &held {
                parent.entry(v).or_insert(v);
            }
            for w in held.windows(2) {
                let (a, b) = (root(&parent, w[0]), root(&parent, w[1]));
                if a != b {
                    parent.insert(a, b);
                }
            }
        }
        let mut anchored: IntMap<usize, bool> = IntMap::default();
        for &f in pending {
            let fs = self.fac(f);
            let touches_system = fs.vars.iter().any(|&v| self.var(v).in_system);
            let anchors = touches_system || fs.factor.anchors_gauge();
            if let Some(&v) = fs.vars.iter().find(|&&v| !self.var(v).in_system) {
                *anchored.entry(root(&parent, v)).or_insert(false) |= anchors;
            }
        }
        let mut admitted: Vec<usize> = parent
            .keys()
            .copied()
            .filter(|&v| anchored.get(&root(&parent, v)).copied().unwrap_or(false))
            .collect();
        admitted.sort_unstable();
        admitted
    }
}
