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

    fn label(&self) -> &'static str {
        "prior"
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

    fn label(&self) -> &'static str {
        "between"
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

/// A random walk between two vectors of one length: residual `x₂ − x₁ − measured`
/// (a slowly varying parameter, or a constant one with a small σ).
#[derive(Clone, Debug)]
pub struct VectorBetweenFactor {
    keys: [Key; 2],
    measured: Vec<f64>,
    noise: NoiseModel,
}

impl VectorBetweenFactor {
    /// A measurement of `x₂ − x₁`. Errors if the noise's dimension is not the vector's.
    pub fn new(
        key1: Key,
        key2: Key,
        measured: Vec<f64>,
        noise: NoiseModel,
    ) -> Result<Self, GraphError> {
        if noise.dim() != measured.len() {
            return Err(GraphError::InvalidNoise(format!(
                "vector between {key1}–{key2}: noise dimension {} but vector length {}",
                noise.dim(),
                measured.len()
            )));
        }
        if !measured.iter().all(|x| x.is_finite()) {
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
}

impl Factor for VectorBetweenFactor {
    fn keys(&self) -> &[Key] {
        &self.keys
    }

    fn label(&self) -> &'static str {
        "vector-between"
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
        let vector = |k: usize| {
            vars[k]
                .as_vector()
                .filter(|v| v.len() == self.measured.len())
                .ok_or_else(|| GraphError::WrongVariable {
                    key: self.keys[k],
                    expected: format!("a vector of length {}", self.measured.len()),
                })
        };
        let (a, b) = (vector(0)?, vector(1)?);
        for (r, ((x, y), m)) in residual
            .iter_mut()
            .zip(a.iter().zip(b.iter()).zip(&self.measured))
        {
            *r = y - x - m;
        }
        if let Some(j) = jacobians {
            let n = self.measured.len();
            j[0].fill(0.0);
            j[1].fill(0.0);
            for i in 0..n {
                j[0][(i, i)] = -1.0;
                j[1][(i, i)] = 1.0;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod vector_tests {
    use super::*;

    #[test]
    fn a_vector_random_walk_is_the_difference_with_unit_jacobians() {
        let f = VectorBetweenFactor::new(
            Key::symbol('p', 0),
            Key::symbol('p', 1),
            vec![0.5, 0.0],
            NoiseModel::isotropic(2, 0.1).unwrap(),
        )
        .unwrap();
        let a = Variable::Vector(crate::Vector::from_vec(vec![1.0, 2.0]));
        let b = Variable::Vector(crate::Vector::from_vec(vec![2.0, 1.0]));
        let mut r = [0.0; 2];
        let mut j = vec![Matrix::zeros(2, 2), Matrix::zeros(2, 2)];
        f.evaluate(&[&a, &b], &mut r, Some(&mut j)).unwrap();
        assert_eq!(r, [0.5, -1.0]);
        assert_eq!(j[0][(0, 0)], -1.0);
        assert_eq!(j[1][(1, 1)], 1.0);
        assert_eq!(j[1][(0, 1)], 0.0);
        let wrong = Variable::Vector(crate::Vector::from_vec(vec![1.0]));
        assert!(f.evaluate(&[&a, &wrong], &mut r, None).is_err());
        assert!(VectorBetweenFactor::new(
            Key::symbol('p', 0),
            Key::symbol('p', 1),
            vec![0.0; 3],
            NoiseModel::isotropic(2, 0.1).unwrap()
        )
        .is_err());
    }
}
