//! A Gaussian factor frozen at a linearisation point, usable as a nonlinear factor.

use crate::{Factor, GraphError, Key, Matrix, NoiseModel, Variable};

/// `½‖R·δ − d‖²` with `δ_j = local(x0_j, x_j)`: a linear (Gaussian) factor kept at the
/// linearisation point `x0` of its variables, as GTSAM's `LinearContainerFactor`. It is what
/// marginalisation leaves behind (fixed-lag smoothing) and behaves as an ordinary factor in every
/// solver.
#[derive(Clone, Debug)]
pub struct LinearContainerFactor {
    keys: Vec<Key>,
    linearization_point: Vec<Variable>,
    r: Matrix,
    d: Vec<f64>,
    noise: NoiseModel,
}

impl LinearContainerFactor {
    /// From square-root information `R` (rows = residual dimension, columns = Σ variable
    /// dimensions in `keys` order) and `d`.
    pub fn new(
        keys: Vec<Key>,
        linearization_point: Vec<Variable>,
        r: Matrix,
        d: Vec<f64>,
    ) -> Result<Self, GraphError> {
        let cols: usize = linearization_point.iter().map(|v| v.dim()).sum();
        if keys.len() != linearization_point.len()
            || r.ncols() != cols
            || r.nrows() != d.len()
            || r.nrows() == 0
        {
            return Err(GraphError::InvalidInput(format!(
                "linear container: {} keys, {} points, R {}×{}, d {}",
                keys.len(),
                linearization_point.len(),
                r.nrows(),
                r.ncols(),
                d.len()
            )));
        }
        if r.iter().chain(d.iter()).any(|v| !v.is_finite()) {
            return Err(GraphError::NonFinite {
                what: "linear container factor".into(),
            });
        }
        let noise = NoiseModel::isotropic(r.nrows(), 1.0)?;
        Ok(Self {
            keys,
            linearization_point,
            r,
            d,
            noise,
        })
    }

    /// From information form `H δ = b` (`H` symmetric positive semi-definite): keeps the
    /// directions with eigenvalue above `1e-12 · max`. Returns `None` when `H` is zero.
    pub fn from_information(
        keys: Vec<Key>,
        linearization_point: Vec<Variable>,
        h: &Matrix,
        b: &[f64],
    ) -> Result<Option<Self>, GraphError> {
        let sym = 0.5 * (h + h.transpose());
        let eig = nalgebra::SymmetricEigen::new(sym);
        let max = eig.eigenvalues.iter().cloned().fold(0.0, f64::max);
        if max <= 0.0 {
            return Ok(None);
        }
        let keep: Vec<usize> = (0..eig.eigenvalues.len())
            .filter(|&i| eig.eigenvalues[i] > 1e-12 * max)
            .collect();
        let n = h.nrows();
        let mut r = Matrix::zeros(keep.len(), n);
        let mut d = vec![0.0; keep.len()];
        for (row, &i) in keep.iter().enumerate() {
            let s = eig.eigenvalues[i].sqrt();
            let q = eig.eigenvectors.column(i);
            let mut qb = 0.0;
            for c in 0..n {
                r[(row, c)] = s * q[c];
                qb += q[c] * b[c];
            }
            d[row] = qb / s;
        }
        Self::new(keys, linearization_point, r, d).map(Some)
    }
}

impl Factor for LinearContainerFactor {
    fn keys(&self) -> &[Key] {
        &self.keys
    }
    fn noise(&self) -> &NoiseModel {
        &self.noise
    }
    fn anchors_gauge(&self) -> bool {
        true
    }
    fn evaluate(
        &self,
        vars: &[&Variable],
        residual: &mut [f64],
        jacobians: Option<&mut [Matrix]>,
    ) -> Result<(), GraphError> {
        let m = self.r.nrows();
        residual.iter_mut().zip(&self.d).for_each(|(r, d)| *r = -d);
        let mut col = 0;
        let mut jacs = jacobians;
        for (i, (x0, x)) in self.linearization_point.iter().zip(vars).enumerate() {
            let (delta, _, jx) =
                x0.local_with_jacobians(x)
                    .ok_or_else(|| GraphError::WrongVariable {
                        key: self.keys[i],
                        expected: x0.kind_name(),
                    })?;
            let dim = x0.dim();
            let block = self.r.columns(col, dim);
            for r in 0..m {
                let mut s = 0.0;
                for c in 0..dim {
                    s += block[(r, c)] * delta[c];
                }
                residual[r] += s;
            }
            if let Some(j) = jacs.as_deref_mut() {
                j[i].copy_from(&(block * jx));
            }
            col += dim;
        }
        Ok(())
    }
}
