//! The factor trait and the whitening / robust reweighting shared by all factors.

use crate::{GraphError, Key, Matrix, NoiseModel, Values, Variable};

/// A measurement: a residual `r(x)` over some variables, with its noise model.
///
/// Implementors provide the *unwhitened* residual and its analytic Jacobians with respect to
/// each variable's tangent space (right perturbation for poses). Whitening by the noise model and
/// robust reweighting are applied by the solvers.
pub trait Factor: Send + Sync + std::fmt::Debug {
    /// The variables this factor depends on, in the order `evaluate` expects them.
    fn keys(&self) -> &[Key];

    /// The noise model; its dimension is the residual dimension.
    fn noise(&self) -> &NoiseModel;

    /// Writes the unwhitened residual into `residual` (length `noise().dim()`) and, when asked,
    /// the Jacobian blocks: `jacobians[i]` is pre-sized to `dim × vars[i].dim()`.
    fn evaluate(
        &self,
        vars: &[&Variable],
        residual: &mut [f64],
        jacobians: Option<&mut [Matrix]>,
    ) -> Result<(), GraphError>;

    /// Whether this factor fixes the gauge (absolute position) of the variables it touches.
    /// Unary factors do by default; relative factors do not.
    fn anchors_gauge(&self) -> bool {
        self.keys().len() == 1
    }

    /// Residual dimension.
    fn dim(&self) -> usize {
        self.noise().dim()
    }

    /// What kind of measurement this is (`"prior"`, `"between"`, …), for code that treats
    /// groups of factors alike — e.g. learning one noise scale per kind
    /// ([`crate::noise_scale_sensitivity`]). Empty when the factor does not say.
    fn label(&self) -> &'static str {
        ""
    }
}

/// Collects the variables of `factor` from `values`.
pub(crate) fn gather<'a>(
    factor: &dyn Factor,
    index: usize,
    values: &'a Values,
) -> Result<Vec<&'a Variable>, GraphError> {
    factor
        .keys()
        .iter()
        .map(|&key| {
            values
                .get(key)
                .ok_or(GraphError::MissingVariable { factor: index, key })
        })
        .collect()
}

/// The cost `½‖r‖²_Σ` (or the robust ρ) of one factor.
pub(crate) fn factor_cost(factor: &dyn Factor, vars: &[&Variable]) -> Result<f64, GraphError> {
    let dim = factor.dim();
    let mut stack = [0.0; 16];
    let mut heap = Vec::new();
    let r: &mut [f64] = if dim <= 16 {
        &mut stack[..dim]
    } else {
        heap.resize(dim, 0.0);
        &mut heap
    };
    factor.evaluate(vars, r, None)?;
    let c = factor.noise().cost_in_place(r);
    if !c.is_finite() {
        return Err(GraphError::NonFinite {
            what: format!(
                "residual of factor on {}",
                factor
                    .keys()
                    .iter()
                    .map(|k| k.to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        });
    }
    Ok(c)
}

/// Evaluates, whitens and robustly reweights: on return `r` and `jacobians` are the rows of the
/// whitened least-squares problem. Returns the factor's cost.
pub(crate) fn linearize_whitened(
    factor: &dyn Factor,
    vars: &[&Variable],
    r: &mut [f64],
    jacobians: &mut [Matrix],
) -> Result<f64, GraphError> {
    factor.evaluate(vars, r, Some(jacobians))?;
    let noise = factor.noise();
    noise.whiten_in_place(r);
    for j in jacobians.iter_mut() {
        noise.whiten_matrix_in_place(j);
    }
    let sq: f64 = r.iter().map(|v| v * v).sum();
    let cost = match noise.robust() {
        None => 0.5 * sq,
        Some(kernel) => {
            let e = sq.sqrt();
            let s = kernel.weight(e).sqrt();
            r.iter_mut().for_each(|v| *v *= s);
            for j in jacobians.iter_mut() {
                *j *= s;
            }
            kernel.loss(e)
        }
    };
    if !cost.is_finite() || jacobians.iter().any(|j| j.iter().any(|v| !v.is_finite())) {
        return Err(GraphError::NonFinite {
            what: format!(
                "linearisation of factor on {:?}",
                factor
                    .keys()
                    .iter()
                    .map(|k| k.to_string())
                    .collect::<Vec<_>>()
            ),
        });
    }
    Ok(cost)
}
