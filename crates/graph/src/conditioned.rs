//! A factor with some of its variables fixed at known values: what is left of a factor when a
//! sliding window drops (conditions on) the variables that left it.

use crate::{Factor, GraphError, Key, Matrix, NoiseModel, Variable};
use std::sync::Arc;

/// Where one of the inner factor's variables comes from.
#[derive(Clone, Debug)]
enum Slot {
    /// The i-th variable of the conditioned factor.
    Free(usize),
    /// A fixed value.
    Fixed(Variable),
}

/// `inner` evaluated with some variables held at fixed values; its keys are the others.
///
/// Conditioning, unlike marginalisation, treats the fixed variables as known: no dense marginal
/// appears over their neighbours, so a window slides at a cost independent of how densely the
/// dropped variables were connected, at the price of their remaining uncertainty.
#[derive(Clone, Debug)]
pub struct ConditionedFactor {
    inner: Arc<dyn Factor>,
    keys: Vec<Key>,
    slots: Vec<Slot>,
}

impl ConditionedFactor {
    /// `inner` with the variables in `fixed` (key → value) held; `None` when every variable of
    /// `inner` is fixed (nothing is left to constrain).
    pub fn new(inner: Arc<dyn Factor>, fixed: &[(Key, Variable)]) -> Option<ConditionedFactor> {
        let mut keys = Vec::new();
        let slots: Vec<Slot> = inner
            .keys()
            .iter()
            .map(|k| match fixed.iter().find(|(f, _)| f == k) {
                Some((_, v)) => Slot::Fixed(v.clone()),
                None => {
                    keys.push(*k);
                    Slot::Free(keys.len() - 1)
                }
            })
            .collect();
        (!keys.is_empty()).then_some(ConditionedFactor { inner, keys, slots })
    }
}

impl Factor for ConditionedFactor {
    fn keys(&self) -> &[Key] {
        &self.keys
    }

    fn noise(&self) -> &NoiseModel {
        self.inner.noise()
    }

    /// Fixed values pin the gauge as a prior would.
    fn anchors_gauge(&self) -> bool {
        true
    }

    /// The inner factor's: the same measurement, with the same rows.
    fn label(&self) -> &'static str {
        self.inner.label()
    }

    fn evaluate(
        &self,
        vars: &[&Variable],
        residual: &mut [f64],
        jacobians: Option<&mut [Matrix]>,
    ) -> Result<(), GraphError> {
        let full: Vec<&Variable> = self
            .slots
            .iter()
            .map(|s| match s {
                Slot::Free(i) => vars[*i],
                Slot::Fixed(v) => v,
            })
            .collect();
        let Some(out) = jacobians else {
            return self.inner.evaluate(&full, residual, None);
        };
        let dim = self.inner.dim();
        let mut all: Vec<Matrix> = full.iter().map(|v| Matrix::zeros(dim, v.dim())).collect();
        self.inner.evaluate(&full, residual, Some(&mut all))?;
        for (slot, j) in self.slots.iter().zip(all) {
            if let Slot::Free(i) = slot {
                out[*i] = j;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{BetweenFactor, Values};
    use touchtrack_geometry::Pose2;

    #[test]
    fn matches_the_inner_factor_at_the_fixed_value() {
        let inner: Arc<dyn Factor> = Arc::new(
            BetweenFactor::new(
                Key(0),
                Key(1),
                Pose2::new(1.0, 0.2, 0.3),
                NoiseModel::isotropic(3, 0.1).unwrap(),
            )
            .unwrap(),
        );
        let a = Variable::from(Pose2::new(0.1, -0.2, 0.4));
        let b = Variable::from(Pose2::new(1.2, 0.1, 0.6));
        let c = ConditionedFactor::new(Arc::clone(&inner), &[(Key(0), a.clone())]).unwrap();
        assert_eq!(c.keys(), &[Key(1)]);
        let (mut r1, mut r2) = ([0.0; 3], [0.0; 3]);
        let mut j_full = vec![Matrix::zeros(3, 3), Matrix::zeros(3, 3)];
        let mut j_cond = vec![Matrix::zeros(3, 3)];
        inner
            .evaluate(&[&a, &b], &mut r1, Some(&mut j_full))
            .unwrap();
        c.evaluate(&[&b], &mut r2, Some(&mut j_cond)).unwrap();
        assert_eq!(r1, r2);
        assert_eq!(j_full[1], j_cond[0]);
        let mut v = Values::new();
        v.insert(Key(1), b);
        assert!(ConditionedFactor::new(inner, &[(Key(0), a.clone()), (Key(1), a)]).is_none());
    }
}
