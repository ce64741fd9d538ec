//! How a loss of a graph's minimiser depends on the factors' noise scales: implicit
//! differentiation of the converged normal equations.
//!
//! At a minimum `x̂` of `E(x; s) = ½ Σ_k s_k⁻² Σ_{i∈k} r̃_i(x)²` (rows `i` of the whitened
//! residuals grouped into scales `s_k`), the gradient `Σ J̃ᵀ r̃` vanishes. Scaling group `k`'s σ
//! by `e^{u}` multiplies its rows and their Jacobians by `e^{−u}`, so the gradient changes by
//! `−2 g_k du` with `g_k = Σ_{i∈k} J̃_iᵀ r̃_i`; the minimiser moves by `dx̂ = 2 H⁻¹ g_k du`
//! (Gauss–Newton `H`), and a loss `L(x̂)` by `2 λᵀ g_k du` with `λ = H⁻¹ ∇L`: one sparse solve
//! gives the derivative with respect to every scale at once.

use crate::sparse::SparseSystem;
use crate::{Factor, GraphError, Key, Values, Variable};
use std::sync::Arc;

/// `dL / d ln s_k` for each of `groups` noise scales at the minimum `minimum` of `factors`.
///
/// `group_of_row(factor, row)` names the scale a factor's residual row belongs to (`None`: a
/// fixed one); `loss_gradient(key, value)` is `∂L/∂δ` in the variable's tangent space (right
/// perturbation for poses; `None`: the loss does not depend on it). Exact (to the Gauss–Newton
/// Hessian) for diagonal noise models, and for any noise model when a group takes all of a
/// factor's rows; robust kernels enter through their weights at the minimum.
pub fn noise_scale_sensitivity(
    factors: &[Arc<dyn Factor>],
    minimum: &Values,
    groups: usize,
    group_of_row: &dyn Fn(&dyn Factor, usize) -> Option<usize>,
    loss_gradient: &dyn Fn(Key, &Variable) -> Option<Vec<f64>>,
) -> Result<Vec<f64>, GraphError> {
    // 1. The whitened system at the minimum.
    let mut system = SparseSystem::new(factors, minimum)?;
    let vars = system.variables(minimum);
    system.linearize(&vars)?;
    // 2. λ = H⁻¹ ∇L.
    let mut rhs = vec![0.0; system.size()];
    for (v, (key, value)) in system.keys().iter().zip(&vars).enumerate() {
        let Some(g) = loss_gradient(*key, value) else {
            continue;
        };
        let range = system.scalar_range(v);
        if g.len() != range.len() || g.iter().any(|x| !x.is_finite()) {
            return Err(GraphError::InvalidInput(format!(
                "loss gradient of {key}: {} finite numbers expected, got {:?}",
                range.len(),
                g
            )));
        }
        rhs[range].copy_from_slice(&g);
    }
    let lambda = system.solve_with(0.0, false, rhs)?;
    // 3. 2 λᵀ g_k, row by row.
    let mut out = vec![0.0; groups];
    for (f, factor) in factors.iter().enumerate() {
        let (residual, jacobians, fvars) = system.whitened(f);
        for (row, r) in residual.iter().enumerate() {
            let Some(k) = group_of_row(factor.as_ref(), row).filter(|&k| k < groups) else {
                continue;
            };
            let mut j_lambda = 0.0;
            for (j, &v) in jacobians.iter().zip(fvars) {
                let range = system.scalar_range(v);
                for (c, l) in lambda[range].iter().enumerate() {
                    j_lambda += j[(row, c)] * l;
                }
            }
            out[k] += 2.0 * r * j_lambda;
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{
        BetweenFactor, FactorGraph, LevenbergMarquardt, LevenbergMarquardtParams, NoiseModel,
        Optimizer, PriorFactor, Vector, VectorBetweenFactor,
    };
    use touchtrack_geometry::Pose2;

    /// Deterministic "noise": fixed offsets of size `a`.
    fn wiggle(t: usize, k: usize, a: f64) -> f64 {
        ((t * 7 + k * 3) % 5) as f64 * a - 2.0 * a
    }

    fn solve(g: &FactorGraph, init: &Values) -> Values {
        let params = LevenbergMarquardtParams {
            relative_tolerance: 1e-14,
            absolute_tolerance: 1e-16,
            ..Default::default()
        };
        LevenbergMarquardt::new(params)
            .optimize(g, init)
            .unwrap()
            .values
    }

    /// Odometry: poses' rows 0–1 (σ × `s[0]`) and 2 (× `s[1]`), points' rows 0 (× `s[0]`)
    /// and 1 (× `s[1]`); absolute fixes (× `s[2]`).
    fn group(f: &dyn Factor, row: usize) -> Option<usize> {
        match (f.label(), row) {
            ("between", 0 | 1) | ("vector-between", 0) => Some(0),
            ("between" | "vector-between", _) => Some(1),
            ("prior", _) => Some(2),
            _ => None,
        }
    }

    /// Compares the implicit derivative with central differences of the re-solved loss.
    fn check(
        build: &dyn Fn([f64; 3]) -> (FactorGraph, Values),
        loss: &dyn Fn(&Values) -> f64,
        gradient: &dyn Fn(Key, &Variable) -> Option<Vec<f64>>,
        tolerance: f64,
    ) {
        let base = [1.0; 3];
        let (g, init) = build(base);
        let minimum = solve(&g, &init);
        let implicit = noise_scale_sensitivity(g.factors(), &minimum, 3, &group, gradient).unwrap();
        let h = 1e-4;
        for (k, d) in implicit.iter().enumerate() {
            let at = |u: f64| {
                let mut s = base;
                s[k] *= u.exp();
                let (g, init) = build(s);
                loss(&solve(&g, &init))
            };
            let numeric = (at(h) - at(-h)) / (2.0 * h);
            // The loss must depend on every scale, or the test would prove nothing.
            assert!(numeric.abs() > 1e-9, "group {k}: {numeric}");
            assert!(
                (d - numeric).abs() <= tolerance * numeric.abs(),
                "group {k}: implicit {d} vs numeric {numeric}"
            );
        }
    }

    /// A linear problem (2-d points, vector odometry and fixes): Gauss–Newton's Hessian is the
    /// Hessian, so the derivative is exact.
    #[test]
    fn the_implicit_derivative_is_exact_on_a_linear_problem() {
        let truth: Vec<[f64; 2]> = (0..8)
            .map(|t| [0.3 * t as f64, 0.05 * (t * t) as f64])
            .collect();
        let build = |s: [f64; 3]| {
            let mut g = FactorGraph::new();
            let odo = NoiseModel::diagonal(&[0.05 * s[0], 0.02 * s[1]]).unwrap();
            let fix = NoiseModel::isotropic(2, 0.1 * s[2]).unwrap();
            let v = |x: [f64; 2]| Variable::Vector(Vector::from_vec(x.to_vec()));
            g.add(PriorFactor::new(Key(0), v(truth[0]), fix.clone()).unwrap());
            for t in 1..truth.len() {
                let d = [
                    truth[t][0] - truth[t - 1][0] + wiggle(t, 0, 0.01),
                    truth[t][1] - truth[t - 1][1] + wiggle(t, 1, 0.01),
                ];
                g.add(
                    VectorBetweenFactor::new(
                        Key(t as u64 - 1),
                        Key(t as u64),
                        d.to_vec(),
                        odo.clone(),
                    )
                    .unwrap(),
                );
                if t % 3 == 0 {
                    let p = [
                        truth[t][0] - wiggle(t, 3, 0.01),
                        truth[t][1] + wiggle(t, 4, 0.01),
                    ];
                    g.add(PriorFactor::new(Key(t as u64), v(p), fix.clone()).unwrap());
                }
            }
            let mut init = Values::new();
            for (t, p) in truth.iter().enumerate() {
                init.insert(Key(t as u64), v(*p));
            }
            (g, init)
        };
        let err = |key: Key, v: &Variable| -> Option<[f64; 2]> {
            let x = v.as_vector()?;
            let p = truth[key.0 as usize];
            Some([x[0] - p[0], x[1] - p[1]])
        };
        let loss = |values: &Values| -> f64 {
            values
                .iter()
                .filter_map(|(k, v)| err(k, v))
                .map(|e| e[0] * e[0] + e[1] * e[1])
                .sum()
        };
        let gradient = |k: Key, v: &Variable| err(k, v).map(|e| vec![2.0 * e[0], 2.0 * e[1]]);
        check(&build, &loss, &gradient, 1e-4);
    }

    /// A pose chain: Gauss–Newton's Hessian leaves out the residuals' curvature, so the
    /// derivative is approximate, the better the smaller the residuals.
    #[test]
    fn the_implicit_derivative_approximates_a_pose_chains() {
        let truth: Vec<Pose2> = (0..8)
            .map(|t| Pose2::new(0.3 * t as f64, 0.05 * (t * t) as f64, 0.1 * t as f64))
            .collect();
        let build = |s: [f64; 3]| {
            let a = 2e-3;
            let mut g = FactorGraph::new();
            let odo = NoiseModel::diagonal(&[0.05 * s[0], 0.05 * s[0], 0.02 * s[1]]).unwrap();
            let fix = NoiseModel::isotropic(3, 0.1 * s[2]).unwrap();
            g.add(PriorFactor::new(Key(0), truth[0], fix.clone()).unwrap());
            for t in 1..truth.len() {
                let d = truth[t - 1].between(&truth[t]);
                let m = Pose2::new(
                    d.x + wiggle(t, 0, a),
                    d.y + wiggle(t, 1, a),
                    d.theta + wiggle(t, 2, a),
                );
                g.add(
                    BetweenFactor::new(Key(t as u64 - 1), Key(t as u64), m, odo.clone()).unwrap(),
                );
                if t % 3 == 0 {
                    let p = Pose2::new(
                        truth[t].x - wiggle(t, 3, a),
                        truth[t].y + wiggle(t, 4, a),
                        truth[t].theta - wiggle(t, 0, a),
                    );
                    g.add(PriorFactor::new(Key(t as u64), p, fix.clone()).unwrap());
                }
            }
            let mut init = Values::new();
            for (t, p) in truth.iter().enumerate() {
                init.insert(Key(t as u64), Pose2::new(p.x + 0.01, p.y - 0.01, p.theta));
            }
            (g, init)
        };
        let err = |key: Key, v: &Variable| -> Option<(Pose2, [f64; 3])> {
            let e = *v.as_pose2()?;
            let p = truth[key.0 as usize];
            Some((e, [e.x - p.x, e.y - p.y, e.theta - p.theta]))
        };
        let loss = |values: &Values| -> f64 {
            values
                .iter()
                .filter_map(|(k, v)| err(k, v))
                .map(|(_, d)| d.iter().map(|x| x * x).sum::<f64>())
                .sum()
        };
        let gradient = |key: Key, v: &Variable| {
            let (e, d) = err(key, v)?;
            // Right perturbation: the position moves by R δ.
            let (c, s) = (e.theta.cos(), e.theta.sin());
            let (gx, gy) = (2.0 * d[0], 2.0 * d[1]);
            Some(vec![c * gx + s * gy, -s * gx + c * gy, 2.0 * d[2]])
        };
        check(&build, &loss, &gradient, 0.15);
    }

    #[test]
    fn a_wrong_loss_gradient_is_an_error_not_a_panic() {
        let mut g = FactorGraph::new();
        let noise = NoiseModel::isotropic(3, 0.1).unwrap();
        g.add(PriorFactor::new(Key(0), Pose2::identity(), noise).unwrap());
        let mut values = Values::new();
        values.insert(Key(0), Pose2::identity());
        let bad = |_: Key, _: &Variable| Some(vec![1.0]);
        let err = noise_scale_sensitivity(g.factors(), &values, 1, &|_, _| Some(0), &bad);
        assert!(matches!(err, Err(GraphError::InvalidInput(_))), "{err:?}");
    }
}
