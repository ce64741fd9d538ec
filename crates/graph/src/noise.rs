//! Gaussian noise models and robust kernels.

use crate::{GraphError, Matrix};

/// A robust kernel ρ applied to the whitened residual norm (iteratively reweighted least squares).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RobustKernel {
    /// Huber: quadratic below `k`, linear above.
    Huber(f64),
    /// Cauchy: `k²/2 · ln(1 + (e/k)²)`.
    Cauchy(f64),
}

impl RobustKernel {
    /// ρ(e) for whitened norm `e` (equals `e²/2` for small `e`).
    pub fn loss(&self, e: f64) -> f64 {
        match *self {
            RobustKernel::Huber(k) => {
                if e <= k {
                    0.5 * e * e
                } else {
                    k * (e - 0.5 * k)
                }
            }
            RobustKernel::Cauchy(k) => 0.5 * k * k * (1.0 + (e / k).powi(2)).ln(),
        }
    }

    /// IRLS weight w(e) = ρ'(e)/e.
    pub fn weight(&self, e: f64) -> f64 {
        match *self {
            RobustKernel::Huber(k) => {
                if e <= k {
                    1.0
                } else {
                    k / e
                }
            }
            RobustKernel::Cauchy(k) => 1.0 / (1.0 + (e / k).powi(2)),
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
enum Whitener {
    Isotropic {
        dim: usize,
        inv_sigma: f64,
    },
    Diagonal {
        inv_sigmas: Vec<f64>,
    },
    /// Upper-triangular `R` with `RᵀR = Σ⁻¹`.
    SqrtInformation(Matrix),
}

/// A Gaussian noise model (whitening `r ↦ R r` with `RᵀR = Σ⁻¹`), optionally robustified.
#[derive(Clone, Debug, PartialEq)]
pub struct NoiseModel {
    whitener: Whitener,
    robust: Option<RobustKernel>,
}

fn check_sigma(s: f64) -> Result<(), GraphError> {
    if s.is_finite() && s > 0.0 {
        Ok(())
    } else {
        Err(GraphError::InvalidNoise(format!(
            "sigma must be positive and finite, got {s}"
        )))
    }
}

impl NoiseModel {
    /// The same σ on every component.
    pub fn isotropic(dim: usize, sigma: f64) -> Result<Self, GraphError> {
        check_sigma(sigma)?;
        Ok(Self {
            whitener: Whitener::Isotropic {
                dim,
                inv_sigma: 1.0 / sigma,
            },
            robust: None,
        })
    }

    /// One σ per component.
    pub fn diagonal(sigmas: &[f64]) -> Result<Self, GraphError> {
        for &s in sigmas {
            check_sigma(s)?;
        }
        Ok(Self {
            whitener: Whitener::Diagonal {
                inv_sigmas: sigmas.iter().map(|s| 1.0 / s).collect(),
            },
            robust: None,
        })
    }

    /// From an information matrix Σ⁻¹ (must be symmetric positive definite).
    pub fn from_information(info: &Matrix) -> Result<Self, GraphError> {
        if info.nrows() != info.ncols() || info.nrows() == 0 {
            return Err(GraphError::InvalidNoise(
                "information matrix must be square".into(),
            ));
        }
        if info.iter().any(|v| !v.is_finite()) {
            return Err(GraphError::InvalidNoise(
                "information matrix has non-finite entries".into(),
            ));
        }
        let n = info.nrows();
        for i in 0..n {
            for j in 0..i {
                let (a, b) = (info[(i, j)], info[(j, i)]);
                if (a - b).abs() > 1e-9 * (1.0 + a.abs().max(b.abs())) {
                    return Err(GraphError::InvalidNoise(
                        "information matrix is not symmetric".into(),
                    ));
                }
            }
        }
        let chol = nalgebra::Cholesky::new(info.clone()).ok_or_else(|| {
            GraphError::InvalidNoise("information matrix is not positive definite".into())
        })?;
        // Σ⁻¹ = L Lᵀ, so R = Lᵀ is upper triangular with RᵀR = Σ⁻¹.
        let r = chol.l().transpose();
        if (0..n).any(|i| r[(i, i)] <= 0.0 || !r[(i, i)].is_finite()) {
            return Err(GraphError::InvalidNoise(
                "information matrix is not positive definite".into(),
            ));
        }
        Ok(Self {
            whitener: Whitener::SqrtInformation(r),
            robust: None,
        })
    }

    /// From a covariance matrix Σ.
    pub fn from_covariance(cov: &Matrix) -> Result<Self, GraphError> {
        let inv = cov
            .clone()
            .try_inverse()
            .ok_or_else(|| GraphError::InvalidNoise("covariance matrix is singular".into()))?;
        Self::from_information(&(0.5 * (&inv + inv.transpose())))
    }

    /// This model wrapped in a robust kernel.
    pub fn with_robust(mut self, kernel: RobustKernel) -> Self {
        self.robust = Some(kernel);
        self
    }

    /// The robust kernel, if any.
    pub fn robust(&self) -> Option<RobustKernel> {
        self.robust
    }

    /// Residual dimension.
    pub fn dim(&self) -> usize {
        match &self.whitener {
            Whitener::Isotropic { dim, .. } => *dim,
            Whitener::Diagonal { inv_sigmas } => inv_sigmas.len(),
            Whitener::SqrtInformation(r) => r.nrows(),
        }
    }

    /// `r ← R r`.
    pub fn whiten_in_place(&self, r: &mut [f64]) {
        match &self.whitener {
            Whitener::Isotropic { inv_sigma, .. } => r.iter_mut().for_each(|v| *v *= inv_sigma),
            Whitener::Diagonal { inv_sigmas } => {
                r.iter_mut().zip(inv_sigmas).for_each(|(v, s)| *v *= s)
            }
            Whitener::SqrtInformation(m) => upper_times_in_place(m, r),
        }
    }

    /// `J ← R J` (J has `dim` rows).
    pub fn whiten_matrix_in_place(&self, j: &mut Matrix) {
        match &self.whitener {
            Whitener::Isotropic { inv_sigma, .. } => *j *= *inv_sigma,
            Whitener::Diagonal { inv_sigmas } => {
                for (row, s) in inv_sigmas.iter().enumerate() {
                    j.row_mut(row).scale_mut(*s);
                }
            }
            Whitener::SqrtInformation(m) => {
                for c in 0..j.ncols() {
                    let mut col = j.column_mut(c);
                    let n = col.len();
                    // Row i of R·col only reads rows ≥ i, so go top-down in place.
                    for i in 0..n {
                        let mut s = 0.0;
                        for k in i..n {
                            s += m[(i, k)] * col[k];
                        }
                        col[i] = s;
                    }
                }
            }
        }
    }

    /// `½ ρ(‖R r‖)` style cost of an unwhitened residual (GTSAM convention `½‖r‖²_Σ`).
    pub fn cost(&self, r: &[f64]) -> f64 {
        self.cost_in_place(&mut r.to_vec())
    }

    /// As [`NoiseModel::cost`], whitening `r` in place.
    pub fn cost_in_place(&self, w: &mut [f64]) -> f64 {
        self.whiten_in_place(w);
        let sq: f64 = w.iter().map(|v| v * v).sum();
        match self.robust {
            None => 0.5 * sq,
            Some(k) => k.loss(sq.sqrt()),
        }
    }
}

/// `r ← R r` for upper-triangular `R`: row i only reads entries ≥ i, so top-down is in place.
fn upper_times_in_place(m: &Matrix, r: &mut [f64]) {
    let n = r.len();
    for i in 0..n {
        let mut s = 0.0;
        for k in i..n {
            s += m[(i, k)] * r[k];
        }
        r[i] = s;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn information_whitening_gives_mahalanobis() {
        let info = Matrix::from_row_slice(3, 3, &[4.0, 1.0, 0.0, 1.0, 3.0, 0.5, 0.0, 0.5, 2.0]);
        let n = NoiseModel::from_information(&info).unwrap();
        let r = [0.3, -0.2, 0.7];
        let rv = crate::Vector::from_column_slice(&r);
        let expect = 0.5 * (rv.transpose() * &info * &rv)[(0, 0)];
        assert!((n.cost(&r) - expect).abs() < 1e-12);
    }

    #[test]
    fn indefinite_information_is_rejected() {
        let info = Matrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 1.0]);
        assert!(NoiseModel::from_information(&info).is_err());
        assert!(NoiseModel::isotropic(3, 0.0).is_err());
        assert!(NoiseModel::diagonal(&[1.0, f64::NAN]).is_err());
    }

    #[test]
    fn robust_kernels_are_quadratic_near_zero() {
        for k in [RobustKernel::Huber(1.0), RobustKernel::Cauchy(1.0)] {
            assert!((k.loss(1e-4) - 0.5e-8).abs() < 1e-14);
            assert!((k.weight(1e-6) - 1.0).abs() < 1e-9);
            assert!(k.loss(10.0) < 0.5 * 100.0);
        }
    }
}
