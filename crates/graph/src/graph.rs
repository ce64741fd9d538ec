//! The nonlinear factor graph container.

use crate::factor::{factor_cost, gather};
use crate::{Factor, GraphError, Values};
use std::sync::Arc;

/// A collection of factors. Factors are shared (`Arc`) so that graphs can be cheaply split,
/// merged or handed to an incremental solver.
#[derive(Clone, Debug, Default)]
pub struct FactorGraph {
    factors: Vec<Arc<dyn Factor>>,
}

impl FactorGraph {
    /// An empty graph.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds a factor.
    pub fn add(&mut self, factor: impl Factor + 'static) {
        self.factors.push(Arc::new(factor));
    }

    /// Adds a shared factor.
    pub fn add_shared(&mut self, factor: Arc<dyn Factor>) {
        self.factors.push(factor);
    }

    /// The factors.
    pub fn factors(&self) -> &[Arc<dyn Factor>] {
        &self.factors
    }

    /// Number of factors.
    pub fn len(&self) -> usize {
        self.factors.len()
    }

    /// True when there are no factors.
    pub fn is_empty(&self) -> bool {
        self.factors.is_empty()
    }

    /// Total error `½ Σ ‖r‖²_Σ` (robust factors contribute ρ), GTSAM's convention.
    pub fn error(&self, values: &Values) -> Result<f64, GraphError> {
        let mut total = 0.0;
        for (i, f) in self.factors.iter().enumerate() {
            let vars = gather(f.as_ref(), i, values)?;
            total += factor_cost(f.as_ref(), &vars)?;
        }
        Ok(total)
    }
}
