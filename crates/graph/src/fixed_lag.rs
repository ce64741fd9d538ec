//! Fixed-lag smoothing: an [`Isam2`] that marginalises variables older than a time window.

use crate::hash::IntMap;
use crate::{FactorGraph, GraphError, Isam2, Isam2Params, Key, UpdateReport, Values, Variable};
use std::collections::BTreeSet;

/// Keeps the variables whose timestamp lies within `lag` of the newest; older ones are
/// marginalised into a [`crate::LinearContainerFactor`] on their neighbours (linearisation point
/// kept) — where they are leaves of the Bayes tree without re-eliminating anything
/// ([`Isam2::marginalize_leaves`]), the rest by [`Isam2::marginalize`] — so per-step cost and
/// memory stay flat on endless streams. Factor, variable and clique slots are reused.
#[derive(Debug)]
pub struct FixedLagSmoother {
    isam: Isam2,
    lag: f64,
    stamp: IntMap<Key, f64>,
    /// (timestamp, key) in time order.
    by_time: BTreeSet<(OrderedTime, Key)>,
}

#[derive(Clone, Copy, Debug)]
struct OrderedTime(f64);
impl PartialEq for OrderedTime {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other).is_eq()
    }
}
impl Eq for OrderedTime {}
impl PartialOrd for OrderedTime {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for OrderedTime {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.0.total_cmp(&other.0)
    }
}

/// What one fixed-lag update did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FixedLagReport {
    /// The incremental update.
    pub update: UpdateReport,
    /// Variables marginalised after it.
    pub marginalized: Vec<Key>,
}

impl FixedLagSmoother {
    /// A smoother with window `lag` (in the timestamps' unit).
    pub fn new(lag: f64, params: Isam2Params) -> Result<Self, GraphError> {
        if !(lag.is_finite() && lag >= 0.0) {
            return Err(GraphError::InvalidInput(format!(
                "lag must be finite and non-negative, got {lag}"
            )));
        }
        Ok(Self {
            isam: Isam2::new(params),
            lag,
            stamp: IntMap::default(),
            by_time: BTreeSet::new(),
        })
    }

    /// The window length.
    pub fn lag(&self) -> f64 {
        self.lag
    }

    /// The underlying incremental solver.
    pub fn isam(&self) -> &Isam2 {
        &self.isam
    }

    /// Adds factors and variables (each new variable needs a timestamp), then marginalises every
    /// variable older than `newest − lag`.
    pub fn update(
        &mut self,
        new_factors: &FactorGraph,
        new_values: &Values,
        timestamps: &[(Key, f64)],
    ) -> Result<FixedLagReport, GraphError> {
        let given: IntMap<Key, f64> = timestamps.iter().copied().collect();
        for (k, _) in new_values.iter() {
            match given.get(&k) {
                Some(t) if t.is_finite() => {}
                Some(t) => {
                    return Err(GraphError::NonFinite {
                        what: format!("timestamp {t} of variable {k}"),
                    })
                }
                None => {
                    return Err(GraphError::WrongVariable {
                        key: k,
                        expected: "a timestamp for every new variable".into(),
                    })
                }
            }
        }
        let update = self.isam.update(new_factors, new_values, &[])?;
        for (k, _) in new_values.iter() {
            let t = given[&k];
            self.stamp.insert(k, t);
            self.by_time.insert((OrderedTime(t), k));
        }
        let newest = self
            .by_time
            .iter()
            .next_back()
            .map(|(t, _)| t.0)
            .unwrap_or(0.0);
        let cutoff = newest - self.lag;
        let old: Vec<Key> = self
            .by_time
            .iter()
            .take_while(|(t, _)| t.0 < cutoff)
            .map(|(_, k)| *k)
            .collect();
        if !old.is_empty() {
            // Leaves first (nothing re-eliminated); what shares a clique with a kept variable
            // the general way.
            let gone = self.isam.marginalize_leaves(&old)?;
            let rest: Vec<Key> = old
                .iter()
                .copied()
                .filter(|k| gone.binary_search(k).is_err())
                .collect();
            if !rest.is_empty() {
                self.isam.marginalize(&rest)?;
            }
            for k in &old {
                if let Some(t) = self.stamp.remove(k) {
                    self.by_time.remove(&(OrderedTime(t), *k));
                }
            }
        }
        Ok(FixedLagReport {
            update,
            marginalized: old,
        })
    }

    /// The estimate of one variable inside the window.
    pub fn estimate(&self, key: Key) -> Option<Variable> {
        self.isam.estimate(key)
    }

    /// The estimate of every variable inside the window.
    pub fn calculate_estimate(&self) -> Values {
        self.isam.calculate_estimate()
    }
}
