//! Undo of a failed update: what it added, admitted, removed and relinearised, so that an
//! error (a singular system, a factor that cannot be linearised) leaves the solver as it was.

use super::Isam2;
use crate::Variable;

/// Undo record for a failed update.
#[derive(Default)]
pub(super) struct Undo {
    pub(super) new_vars: Vec<usize>,
    pub(super) new_factors: Vec<usize>,
    pub(super) admitted_vars: Vec<usize>,
    pub(super) admitted_factors: Vec<usize>,
    pub(super) removed_factors: Vec<usize>,
    pub(super) relinearized: Vec<(usize, Variable, Vec<f64>)>,
    pub(super) refreshed_factors: Vec<(usize, Vec<f64>, Vec<f64>)>,
}

impl Isam2 {
    pub(super) fn drop_factor(&mut self, f: usize) {
        if let Some(fs) = self.factors[f].take() {
            if !fs.in_system {
                self.pending.retain(|&p| p != f);
            }
            for v in fs.vars {
                if let Some(vs) = self.vars[v].as_mut() {
                    vs.factors.retain(|&x| x != f);
                }
            }
            self.free_factors.push(f);
        }
    }

    pub(super) fn rollback(&mut self, undo: Undo) {
        for (f, h, b) in undo.refreshed_factors {
            let fs = self.factors[f].as_mut().expect("live");
            fs.hess = h;
            fs.b = b;
        }
        for (v, theta, delta) in undo.relinearized {
            let s = self.var_mut(v);
            s.theta = theta;
            s.delta = delta;
            self.touched.push(v);
        }
        for f in undo.removed_factors {
            if let Some(fs) = self.factors[f].as_mut() {
                fs.in_system = !fs.hess.is_empty() && !undo.new_factors.contains(&f);
            }
        }
        for f in undo.admitted_factors {
            if let Some(fs) = self.factors[f].as_mut() {
                fs.in_system = false;
            }
        }
        for v in undo.admitted_vars {
            if self.vars[v].is_some() {
                self.set_in_system(v, false);
                self.var_mut(v).delta.iter_mut().for_each(|d| *d = 0.0);
            }
        }
        for f in undo.new_factors.into_iter().rev() {
            self.drop_factor(f);
        }
        for v in undo.new_vars.into_iter().rev() {
            if let Some(vs) = self.vars[v].take() {
                self.key_slot.remove(&vs.key);
                self.estimate.remove(vs.key);
                self.free_vars.push(v);
            }
        }
        self.flush_touched();
        self.update_count = self.update_count.saturating_sub(1);
        self.pending = (0..self.factors.len())
            .filter(|&f| self.factors[f].as_ref().is_some_and(|s| !s.in_system))
            .collect();
    }
}
