//! Central-difference Jacobians, for testing analytic ones.

use crate::{Factor, GraphError, Matrix, Variable};

/// Central-difference Jacobians of `factor`'s unwhitened residual at `vars`, step `h` in each
/// tangent direction. Residual differences are taken with plain subtraction, so factors whose
/// residual is an angle should be tested away from the wrap.
pub fn numerical_jacobians(
    factor: &dyn Factor,
    vars: &[&Variable],
    h: f64,
) -> Result<Vec<Matrix>, GraphError> {
    let m = factor.dim();
    let mut out = Vec::with_capacity(vars.len());
    let mut rp = vec![0.0; m];
    let mut rm = vec![0.0; m];
    for i in 0..vars.len() {
        let d = vars[i].dim();
        let mut j = Matrix::zeros(m, d);
        for k in 0..d {
            let mut delta = vec![0.0; d];
            delta[k] = h;
            let plus = vars[i].retract(&delta);
            delta[k] = -h;
            let minus = vars[i].retract(&delta);
            let mut vp: Vec<&Variable> = vars.to_vec();
            vp[i] = &plus;
            factor.evaluate(&vp, &mut rp, None)?;
            vp[i] = &minus;
            factor.evaluate(&vp, &mut rm, None)?;
            for r in 0..m {
                j[(r, k)] = (rp[r] - rm[r]) / (2.0 * h);
            }
        }
        out.push(j);
    }
    Ok(out)
}

/// Analytic Jacobians of `factor` at `vars` (unwhitened).
pub fn analytic_jacobians(
    factor: &dyn Factor,
    vars: &[&Variable],
) -> Result<Vec<Matrix>, GraphError> {
    let m = factor.dim();
    let mut js: Vec<Matrix> = vars.iter().map(|v| Matrix::zeros(m, v.dim())).collect();
    let mut r = vec![0.0; m];
    factor.evaluate(vars, &mut r, Some(&mut js))?;
    Ok(js)
}

/// Largest absolute difference between analytic and numerical Jacobians.
pub fn max_jacobian_error(
    factor: &dyn Factor,
    vars: &[&Variable],
    h: f64,
) -> Result<f64, GraphError> {
    let a = analytic_jacobians(factor, vars)?;
    let n = numerical_jacobians(factor, vars, h)?;
    Ok(a.iter()
        .zip(&n)
        .map(|(a, n)| (a - n).abs().max())
        .fold(0.0, f64::max))
}
