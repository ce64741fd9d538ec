//! A Gaussian factor frozen at a linearisation point, usable as a nonlinear factor.

use crate::{Factor, GraphError, Key, Matrix, NoiseModel, Variable};
use std::sync::OnceLock;

/// `½‖R·δ − d‖²` with `δ_j = local(x0_j, x_j)`: a linear (Gaussian) factor kept at the
/// linearisation point `x0` of its variables, as GTSAM's `LinearContainerFactor`. It is what
/// marginalisation leaves behind (fixed-lag smoothing) and behaves as an ordinary factor in every
/// solver.
#[derive(Clone, Debug)]
pub struct LinearContainerFactor {
    keys: Vec<Key>,
    linearization_point: Vec<Variable>,
    /// `R`, `d` and the unit noise of `R`'s rows: given, or computed on first use from
    /// `information`.
    square_root: OnceLock<SquareRoot>,
    /// `(H, b)` when the square root is deferred ([`Self::from_information_deferred`]).
    information: Option<(Matrix, Vec<f64>)>,
}

#[derive(Clone, Debug)]
struct SquareRoot {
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
            square_root: OnceLock::from(SquareRoot { r, d, noise }),
            information: None,
        })
    }

    /// From information form `H δ = b` (`H` symmetric positive semi-definite, full), with the
    /// square root left until the factor is first evaluated — then a Cholesky with diagonal
    /// pivoting that stops at pivots below `1e-12 · max diag`. For the Bayes tree's leaf
    /// marginalisation: the solver keeps `H` and `b` as the factor's linearisation, and most
    /// such factors are dropped again before anything evaluates them.
    pub fn from_information_deferred(
        keys: Vec<Key>,
        linearization_point: Vec<Variable>,
        h: Matrix,
        b: Vec<f64>,
    ) -> Result<Self, GraphError> {
        let cols: usize = linearization_point.iter().map(|v| v.dim()).sum();
        if keys.len() != linearization_point.len()
            || h.nrows() != cols
            || h.ncols() != cols
            || b.len() != cols
        {
            return Err(GraphError::InvalidInput(format!(
                "linear container: {} keys, {} points, H {}×{}, b {}",
                keys.len(),
                linearization_point.len(),
                h.nrows(),
                h.ncols(),
                b.len()
            )));
        }
        if h.iter().chain(b.iter()).any(|v| !v.is_finite()) {
            return Err(GraphError::NonFinite {
                what: "linear container factor".into(),
            });
        }
        Ok(Self {
            keys,
            linearization_point,
            square_root: OnceLock::new(),
            information: Some((h, b)),
        })
    }

    fn square_root(&self) -> &SquareRoot {
        self.square_root.get_or_init(|| {
            let (h, b) = self
                .information
                .as_ref()
                .expect("a container without a square root holds its information");
            let (r, d) = pivoted_square_root(h, b);
            let noise = NoiseModel::isotropic(r.nrows(), 1.0).expect("at least one row");
            SquareRoot { r, d, noise }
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
        &self.square_root().noise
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
        let sqrt = self.square_root();
        let m = sqrt.r.nrows();
        residual.iter_mut().zip(&sqrt.d).for_each(|(r, d)| *r = -d);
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
            let block = sqrt.r.columns(col, dim);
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

/// `(R, d)` with `RᵀR = H` and `Rᵀd = b` on `H`'s range: Cholesky with diagonal pivoting
/// (symmetric swaps of the whole matrix, so the rows of `L` found so far follow), stopped at
/// the first pivot below `1e-12 ·` the largest diagonal. A zero `H` gives one zero row.
fn pivoted_square_root(h: &Matrix, b: &[f64]) -> (Matrix, Vec<f64>) {
    let n = h.nrows();
    let mut a = 0.5 * (h + h.transpose());
    let mut perm: Vec<usize> = (0..n).collect();
    let tol = 1e-12 * (0..n).map(|i| a[(i, i)]).fold(0.0, f64::max);
    let mut rank = 0;
    for k in 0..n {
        let (j, pivot) = (k..n)
            .map(|j| (j, a[(j, j)]))
            .fold((k, f64::NEG_INFINITY), |m, x| if x.1 > m.1 { x } else { m });
        if pivot.is_nan() || pivot <= tol {
            break;
        }
        a.swap_rows(k, j);
        a.swap_columns(k, j);
        perm.swap(k, j);
        let l = pivot.sqrt();
        a[(k, k)] = l;
        for i in k + 1..n {
            a[(i, k)] /= l;
        }
        for c in k + 1..n {
            let lc = a[(c, k)];
            if lc == 0.0 {
                continue;
            }
            for i in k + 1..n {
                a[(i, c)] -= a[(i, k)] * lc;
            }
        }
        rank += 1;
    }
    if rank == 0 {
        return (Matrix::zeros(1, n), vec![0.0]);
    }
    let mut r = Matrix::zeros(rank, n);
    for row in 0..rank {
        for c in row..n {
            r[(row, perm[c])] = a[(c, row)];
        }
    }
    let mut d = vec![0.0; rank];
    for i in 0..rank {
        let s: f64 = (0..i).map(|j| a[(i, j)] * d[j]).sum();
        d[i] = (b[perm[i]] - s) / a[(i, i)];
    }
    (r, d)
}

#[cfg(test)]
mod tests {
    use super::*;
    use touchtrack_geometry::Pose2;

    /// A rank-deficient `H = JᵀJ` (4 rows over 6 columns) and `b = Jᵀy`.
    fn information() -> (Matrix, Vec<f64>) {
        let j = Matrix::from_fn(4, 6, |r, c| {
            ((r * 7 + c * 3) % 5) as f64 - 1.5 + 0.1 * c as f64
        });
        let y = [0.3, -1.0, 2.0, 0.5];
        let b = (0..6)
            .map(|c| (0..4).map(|r| j[(r, c)] * y[r]).sum())
            .collect();
        (j.transpose() * &j, b)
    }

    #[test]
    fn the_pivoted_square_root_reproduces_a_singular_information() {
        let (h, b) = information();
        let (r, d) = pivoted_square_root(&h, &b);
        assert_eq!(r.nrows(), 4);
        assert!((r.transpose() * &r - &h).abs().max() < 1e-10);
        let rd: Vec<f64> = (0..6)
            .map(|c| (0..r.nrows()).map(|k| r[(k, c)] * d[k]).sum())
            .collect();
        for (x, y) in rd.iter().zip(&b) {
            assert!((x - y).abs() < 1e-10, "{rd:?} against {b:?}");
        }
        let (zero, dz) = pivoted_square_root(&Matrix::zeros(3, 3), &[0.0; 3]);
        assert_eq!((zero.shape(), dz), ((1, 3), vec![0.0]));
    }

    #[test]
    fn a_deferred_container_evaluates_as_its_information_says() {
        let (h, b) = information();
        let points = vec![Variable::Pose2(Pose2::new(0.1, 0.2, 0.3)); 2];
        let lazy = LinearContainerFactor::from_information_deferred(
            vec![Key(1), Key(2)],
            points.clone(),
            h.clone(),
            b.clone(),
        )
        .unwrap();
        let eager = LinearContainerFactor::from_information(vec![Key(1), Key(2)], points, &h, &b)
            .unwrap()
            .unwrap();
        let x = [
            Variable::Pose2(Pose2::new(0.15, 0.1, 0.25)),
            Variable::Pose2(Pose2::new(0.0, 0.3, 0.35)),
        ];
        let refs: Vec<&Variable> = x.iter().collect();
        let cost = |f: &LinearContainerFactor| {
            let mut r = vec![0.0; f.dim()];
            f.evaluate(&refs, &mut r, None).unwrap();
            r.iter().map(|v| v * v).sum::<f64>()
        };
        // The same quadratic up to a constant: compare differences between two points.
        let at_point = {
            let p = vec![Variable::Pose2(Pose2::new(0.1, 0.2, 0.3)); 2];
            let pr: Vec<&Variable> = p.iter().collect();
            let c = |f: &LinearContainerFactor| {
                let mut r = vec![0.0; f.dim()];
                f.evaluate(&pr, &mut r, None).unwrap();
                r.iter().map(|v| v * v).sum::<f64>()
            };
            (c(&lazy), c(&eager))
        };
        let (dl, de) = (cost(&lazy) - at_point.0, cost(&eager) - at_point.1);
        assert!((dl - de).abs() < 1e-9 * (1.0 + de.abs()), "{dl} {de}");
        assert_eq!(lazy.dim(), 4);
    }
}
