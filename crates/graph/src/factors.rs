//! The generic factors every graph needs: priors and relative-pose measurements.

use crate::{Factor, GraphError, Key, Matrix, NoiseModel, Variable};
use touchtrack_geometry::Pose2;

/// A prior `x ≈ prior`: residual `local(prior, x)`.
#[derive(Clone, Debug)]
pub struct PriorFactor {
    keys: [Key; 1],
    prior: Variable,
    noise: NoiseModel,
}

impl PriorFactor {
    /// A prior on `key`. Errors if the noise dimension differs from the variable's.
    pub fn new(
        key: Key,
        prior: impl Into<Variable>,
        noise: NoiseModel,
    ) -> Result<Self, GraphError> {
        let prior = prior.into();
        if noise.dim() != prior.dim() {
            return Err(GraphError::InvalidNoise(format!(
                "prior on {key}: noise dimension {} but variable dimension {}",
                noise.dim(),
                prior.dim()
            )));
        }
        if !prior.is_finite() {
            return Err(GraphError::NonFinite {
                what: format!("prior on {key}"),
            });
        }
        Ok(Self {
            keys: [key],
            prior,
            noise,
        })
    }

    /// The prior value.
    pub fn prior(&self) -> &Variable {
        &self.prior
    }
}

impl Factor for PriorFactor {
    fn keys(&self) -> &[Key] {
        &self.keys
    }
    fn noise(&self) -> &NoiseModel {
        &self.noise
    }
    fn evaluate(
        &self,
        vars: &[&Variable],
        residual: &mut [f64],
        jacobians: Option<&mut [Matrix]>,
    ) -> Result<(), GraphError> {
        let (e, _, jx) =
            self.prior
                .local_with_jacobians(vars[0])
                .ok_or_else(|| GraphError::WrongVariable {
                    key: self.keys[0],
                    expected: self.prior.kind_name(),
                })?;
        residual.copy_from_slice(e.as_slice());
        if let Some(j) = jacobians {
            j[0].copy_from(&jx);
        }
        Ok(())
    }
}

/// A relative-pose measurement between two poses: residual `local(measured, x1⁻¹·x2)`.
#[derive(Clone, Debug)]
pub struct BetweenFactor {
    keys: [Key; 2],
    measured: Pose2,
    noise: NoiseModel,
}

impl BetweenFactor {
    /// A measurement of `x1⁻¹·x2`. Errors if the noise is not 3-dimensional.
    pub fn new(
        key1: Key,
        key2: Key,
        measured: Pose2,
        noise: NoiseModel,
    ) -> Result<Self, GraphError> {
        if noise.dim() != 3 {
            return Err(GraphError::InvalidNoise(format!(
                "between {key1}–{key2}: noise dimension {} but Pose2 needs 3",
                noise.dim()
            )));
        }
        if !measured.is_finite() {
            return Err(GraphError::NonFinite {
                what: format!("measurement between {key1} and {key2}"),
            });
        }
        Ok(Self {
            keys: [key1, key2],
            measured,
            noise,
        })
    }

    /// The measured relative pose.
    pub fn measured(&self) -> Pose2 {
        self.measured
    }
}

impl Factor for BetweenFactor {
    fn keys(&self) -> &[Key] {
        &self.keys
    }
    fn noise(&self) -> &NoiseModel {
        &self.noise
    }
    fn evaluate(
        &self,
        vars: &[&Variable],
        residual: &mut [f64],
        jacobians: Option<&mut [Matrix]>,
    ) -> Result<(), GraphError> {
        let a = vars[0].pose2_for(self.keys[0])?;
        let b = vars[1].pose2_for(self.keys[1])?;
        let (d, ja, _) = a.between_with_jacobians(&b);
        let (e, _, jd) = self.measured.local_with_jacobians(&d);
        residual.copy_from_slice(e.as_slice());
        if let Some(j) = jacobians {
            let j1 = jd * ja;
            for r in 0..3 {
                for c in 0..3 {
                    j[0][(r, c)] = j1[(r, c)];
                    j[1][(r, c)] = jd[(r, c)];
                }
            }
        }
        Ok(())
    }
}
