//! Batch optimisers: Gauss-Newton and Levenberg-Marquardt.

use crate::sparse::SparseSystem;
use crate::values::Variable;
use crate::{FactorGraph, GraphError, Values};
use std::time::Instant;

/// One iteration of an optimiser.
#[derive(Clone, Debug, PartialEq)]
pub struct IterationInfo {
    /// 1-based iteration number.
    pub iteration: usize,
    /// Total error after the iteration.
    pub error: f64,
    /// Damping used by the accepted step (0 for Gauss-Newton).
    pub lambda: f64,
    /// Linear solves tried in this iteration (LM retries with larger λ).
    pub solves: usize,
    /// Wall time of this iteration (s).
    pub seconds: f64,
}

/// What an optimiser returns.
#[derive(Clone, Debug)]
pub struct OptimizationResult {
    /// The optimised values.
    pub values: Values,
    /// Error at the initial values.
    pub initial_error: f64,
    /// Error at the returned values.
    pub final_error: f64,
    /// Per-iteration record.
    pub iterations: Vec<IterationInfo>,
    /// True when a convergence criterion was met (false: iteration limit or no progress).
    pub converged: bool,
    /// Wall time of the whole optimisation, setup included (s).
    pub solve_seconds: f64,
}

/// A batch nonlinear least-squares optimiser.
pub trait Optimizer {
    /// Minimises the graph's error starting from `initial`.
    fn optimize(
        &self,
        graph: &FactorGraph,
        initial: &Values,
    ) -> Result<OptimizationResult, GraphError>;
}

/// Convergence test shared by the optimisers (GTSAM's `checkConvergence`).
fn converged(rel_tol: f64, abs_tol: f64, current: f64, new: f64) -> bool {
    if new <= 0.0 {
        return true;
    }
    let abs_dec = current - new;
    let rel_dec = abs_dec / current;
    (rel_dec >= 0.0 && rel_dec <= rel_tol) || (abs_dec >= 0.0 && abs_dec <= abs_tol)
}

/// Parameters of [`GaussNewton`].
#[derive(Clone, Debug, PartialEq)]
pub struct GaussNewtonParams {
    /// Iteration limit.
    pub max_iterations: usize,
    /// Stop when the error decreases by less than this fraction.
    pub relative_tolerance: f64,
    /// Stop when the error decreases by less than this amount.
    pub absolute_tolerance: f64,
}

impl Default for GaussNewtonParams {
    fn default() -> Self {
        Self {
            max_iterations: 100,
            relative_tolerance: 1e-5,
            absolute_tolerance: 1e-5,
        }
    }
}

/// Gauss-Newton: full steps `H δ = −g`. Fails on an indeterminate (singular) system.
#[derive(Clone, Debug, Default)]
pub struct GaussNewton {
    /// Parameters.
    pub params: GaussNewtonParams,
}

impl GaussNewton {
    /// With the given parameters.
    pub fn new(params: GaussNewtonParams) -> Self {
        Self { params }
    }
}

impl Optimizer for GaussNewton {
    fn optimize(
        &self,
        graph: &FactorGraph,
        initial: &Values,
    ) -> Result<OptimizationResult, GraphError> {
        let start = Instant::now();
        let mut sys = SparseSystem::new(graph.factors(), initial)?;
        let mut vars = sys.variables(initial);
        let initial_error = sys.error(&vars)?;
        let mut error = initial_error;
        let mut iterations = Vec::new();
        let mut done = false;
        for it in 1..=self.params.max_iterations {
            let t = Instant::now();
            sys.linearize(&vars)?;
            let delta = sys.solve(0.0, false)?;
            let next = sys.retract(&vars, &delta);
            let new_error = sys.error(&next)?;
            vars = next;
            let prev = error;
            error = new_error;
            iterations.push(IterationInfo {
                iteration: it,
                error,
                lambda: 0.0,
                solves: 1,
                seconds: t.elapsed().as_secs_f64(),
            });
            if converged(
                self.params.relative_tolerance,
                self.params.absolute_tolerance,
                prev,
                new_error,
            ) {
                done = true;
                break;
            }
        }
        Ok(OptimizationResult {
            values: sys.to_values(&vars),
            initial_error,
            final_error: error,
            iterations,
            converged: done,
            solve_seconds: start.elapsed().as_secs_f64(),
        })
    }
}

/// Up to `max_iterations` Gauss-Newton iterations from `vars`; returns the lowest point
/// reached and its error when it is below `error` (the start's).
fn gauss_newton_polish(
    sys: &mut SparseSystem,
    vars: &[Variable],
    error: f64,
    max_iterations: usize,
    tolerances: (f64, f64),
    log: &mut Vec<IterationInfo>,
) -> Result<Option<(Vec<Variable>, f64)>, GraphError> {
    let mut at = vars.to_vec();
    let mut at_error = error;
    let mut best: Option<(Vec<Variable>, f64)> = None;
    for it in 1..=max_iterations {
        let t = Instant::now();
        sys.linearize(&at)?;
        let Ok(delta) = sys.solve(0.0, false) else {
            break;
        };
        let next = sys.retract(&at, &delta);
        let e = match sys.error(&next) {
            Ok(e) => e,
            Err(GraphError::NonFinite { .. }) => break,
            Err(e) => return Err(e),
        };
        log.push(IterationInfo {
            iteration: log.last().map_or(it, |l| l.iteration + 1),
            error: e,
            lambda: 0.0,
            solves: 1,
            seconds: t.elapsed().as_secs_f64(),
        });
        if e < best.as_ref().map_or(error, |b| b.1) {
            best = Some((next.clone(), e));
        }
        let settled = converged(tolerances.0, tolerances.1, at_error, e);
        at = next;
        at_error = e;
        if settled {
            break;
        }
    }
    Ok(best)
}

/// Parameters of [`LevenbergMarquardt`] (defaults as GTSAM's).
#[derive(Clone, Debug, PartialEq)]
pub struct LevenbergMarquardtParams {
    /// Iteration limit (an iteration is one linearisation).
    pub max_iterations: usize,
    /// Stop when the error decreases by less than this fraction.
    pub relative_tolerance: f64,
    /// Stop when the error decreases by less than this amount.
    pub absolute_tolerance: f64,
    /// Initial damping.
    pub lambda_initial: f64,
    /// Factor by which λ grows on a rejected step and shrinks on an accepted one.
    pub lambda_factor: f64,
    /// Give up (converged as far as possible) when λ would exceed this.
    pub lambda_upper_bound: f64,
    /// λ never goes below this.
    pub lambda_lower_bound: f64,
    /// Damp with `λ·diag(H)` instead of `λ·I`.
    pub diagonal_damping: bool,
    /// After convergence, up to this many Gauss-Newton iterations from the solution, kept only
    /// if they end lower (0: none). Monotone LM can stall in the curved valleys of long
    /// chains (a 200k-pose chain stopped 1.4 above GN's minimum); undamped steps, which may go
    /// up before they come down, cross them.
    pub gauss_newton_polish: usize,
}

impl Default for LevenbergMarquardtParams {
    fn default() -> Self {
        Self {
            max_iterations: 100,
            relative_tolerance: 1e-5,
            absolute_tolerance: 1e-5,
            lambda_initial: 1e-5,
            lambda_factor: 10.0,
            lambda_upper_bound: 1e5,
            lambda_lower_bound: 0.0,
            diagonal_damping: false,
            gauss_newton_polish: 10,
        }
    }
}

/// Levenberg-Marquardt with the standard multiplicative λ update: a step is accepted when it
/// lowers the error (then λ ← λ/f), otherwise λ ← λ·f and the step is solved again from the same
/// linearisation.
#[derive(Clone, Debug, Default)]
pub struct LevenbergMarquardt {
    /// Parameters.
    pub params: LevenbergMarquardtParams,
}

impl LevenbergMarquardt {
    /// With the given parameters.
    pub fn new(params: LevenbergMarquardtParams) -> Self {
        Self { params }
    }
}

/// Gain-ratio update of λ after an accepted step (Nielsen 1999): shrink λ by up to 3× when the
/// quadratic model predicted the decrease well, keep it when it did not. A fixed ÷10 / ×10
/// bang-bang oscillates on long, soft chains and crawls along their valleys far above the
/// minimum.
fn lambda_after_success(lambda: f64, prev: f64, new_error: f64, predicted: f64) -> f64 {
    let rho = (prev - new_error) / predicted.max(f64::MIN_POSITIVE);
    let shrink = (1.0 - (2.0 * rho - 1.0).powi(3)).max(1.0 / 3.0);
    lambda * shrink.min(1.0)
}

impl LevenbergMarquardt {
    /// One damped solve at `lambda` from the current linearisation: the step's variables, their
    /// error and the decrease the model predicted, or `None` when the step does not lower the
    /// error (or the damped system is singular while λ may still grow).
    #[allow(clippy::type_complexity)]
    fn try_step(
        &self,
        sys: &mut SparseSystem,
        vars: &[crate::Variable],
        lambda: f64,
        error: f64,
    ) -> Result<Option<(Vec<crate::Variable>, f64, f64)>, GraphError> {
        let p = &self.params;
        match sys.solve(lambda, p.diagonal_damping) {
            Ok(delta) => {
                let next = sys.retract(vars, &delta);
                let predicted = sys.predicted_decrease(&delta);
                match sys.error(&next) {
                    Ok(e) if e < error => Ok(Some((next, e, predicted))),
                    Ok(_) => Ok(None),
                    // A step into a region where a factor is undefined is just a bad step.
                    Err(GraphError::NonFinite { .. }) => Ok(None),
                    Err(e) => Err(e),
                }
            }
            // H + λI singular: only possible for tiny λ on a rank-deficient system.
            Err(GraphError::IndeterminateSystem { key })
                if lambda * p.lambda_factor > p.lambda_upper_bound =>
            {
                Err(GraphError::IndeterminateSystem { key })
            }
            Err(GraphError::IndeterminateSystem { .. }) => Ok(None),
            Err(e) => Err(e),
        }
    }
}

impl LevenbergMarquardt {
    /// Gauss-Newton steps after convergence, kept only when they lower the error further.
    fn polish(
        &self,
        sys: &mut SparseSystem,
        vars: &mut Vec<crate::Variable>,
        error: &mut f64,
        iterations: &mut Vec<IterationInfo>,
    ) -> Result<(), GraphError> {
        let p = &self.params;
        let mut log = iterations.clone();
        if let Some((better, e)) = gauss_newton_polish(
            sys,
            vars,
            *error,
            p.gauss_newton_polish,
            (p.relative_tolerance, p.absolute_tolerance),
            &mut log,
        )? {
            *vars = better;
            *error = e;
            *iterations = log;
        }
        Ok(())
    }
}

impl Optimizer for LevenbergMarquardt {
    fn optimize(
        &self,
        graph: &FactorGraph,
        initial: &Values,
    ) -> Result<OptimizationResult, GraphError> {
        let p = &self.params;
        let start = Instant::now();
        let mut sys = SparseSystem::new(graph.factors(), initial)?;
        let mut vars = sys.variables(initial);
        let initial_error = sys.error(&vars)?;
        let mut error = initial_error;
        let mut lambda = p.lambda_initial;
        // Growth of λ on consecutive rejections (Nielsen): 2, 4, 8 …
        let mut nu = 2.0;
        let mut iterations = Vec::new();
        let mut done = false;
        'outer: for it in 1..=p.max_iterations {
            let t = Instant::now();
            sys.linearize(&vars)?;
            let mut solves = 0;
            loop {
                solves += 1;
                let step = self.try_step(&mut sys, &vars, lambda, error)?;
                match step {
                    Some((next, new_error, predicted)) => {
                        vars = next;
                        let prev = error;
                        error = new_error;
                        iterations.push(IterationInfo {
                            iteration: it,
                            error,
                            lambda,
                            solves,
                            seconds: t.elapsed().as_secs_f64(),
                        });
                        lambda = lambda_after_success(lambda, prev, new_error, predicted)
                            .max(p.lambda_lower_bound);
                        nu = 2.0;
                        if converged(p.relative_tolerance, p.absolute_tolerance, prev, new_error) {
                            done = true;
                            break 'outer;
                        }
                        break;
                    }
                    None => {
                        lambda *= nu;
                        nu *= 2.0;
                        if lambda > p.lambda_upper_bound {
                            // No step lowers the error any more: we are at a minimum.
                            iterations.push(IterationInfo {
                                iteration: it,
                                error,
                                lambda,
                                solves,
                                seconds: t.elapsed().as_secs_f64(),
                            });
                            done = true;
                            break 'outer;
                        }
                    }
                }
            }
        }
        if done && p.gauss_newton_polish > 0 {
            self.polish(&mut sys, &mut vars, &mut error, &mut iterations)?;
        }
        Ok(OptimizationResult {
            values: sys.to_values(&vars),
            initial_error,
            final_error: error,
            iterations,
            converged: done,
            solve_seconds: start.elapsed().as_secs_f64(),
        })
    }
}
