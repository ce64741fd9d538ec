//! Fitting the tracker's weights θ ([`TrackerParams`]) on recordings with ground truth.
//!
//! θ is searched in log space (so every σ and physical constant stays positive). Two methods:
//!
//! - [`pattern_search`]: a compass search with the tracker — iSAM2 and all its gates — in the
//!   loop: each trial tracks the fit recordings and scores the smoothed trajectories against
//!   the truth. It needs no gradient, which the tracked loss does not have (the measurement
//!   gate, the tactile consistency check, robust kernels and relinearisation all make
//!   discrete decisions); with 5–8 parameters it costs a few dozen tracking passes.
//! - [`gradient_descent`] on the noise σ's ([`NOISE_PARAMS`]) with the derivative from
//!   [`log_rmse_sensitivity`]: implicit differentiation of the converged graph of each run
//!   (`touchtrack_graph::noise_scale_sensitivity`), one tracking pass per step for every σ
//!   at once. Physical constants (c², μ) change the residuals themselves and stay with the
//!   search.
//!
//! Either way, after each round θ is scored on the validation recordings, which alone select
//! the result and stop the search.

#[cfg(feature = "learnt")]
use crate::eval::SequenceRun;
use crate::factors::{labels, object_key};
use crate::pushlog::{LogMethod, LogRun};
use crate::{Tracker, TrackerConfig};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use touchtrack_data::tracker_params::FitRound;
use touchtrack_data::{Param, TrackerParams};
use touchtrack_geometry::{wrap_angle, Pose2};
use touchtrack_graph::{
    Factor, GraphError, LevenbergMarquardt, LevenbergMarquardtParams, Optimizer,
};

/// Applies θ to a tracker configuration (multiplying its defaults).
pub fn apply(params: &TrackerParams, config: &mut TrackerConfig) {
    let s = &mut config.sigmas;
    for (axis, m) in s.quasi_static_axes.iter_mut().zip(params.quasi_static) {
        *axis *= m;
    }
    s.sdf *= params.sdf;
    s.tactile_scale *= params.tactile;
    s.gel_contact_scale *= params.gel_contact;
    config.c_squared *= params.limit_surface;
    for (d, m) in config.covariance_scale.iter_mut().zip(params.covariance) {
        *d *= m;
    }
    if let Some(mu) = &mut config.gel_friction {
        *mu *= params.friction;
    }
    if let Some(probe) = &mut config.probe {
        probe.force_direction_sigma = probe
            .force_direction_sigma
            .map(|s| s * params.force_direction);
        probe.friction *= params.friction;
        probe.force_friction *= params.friction;
    }
}

/// What the search minimises.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FitObjective {
    /// Mean over recordings of the smoothed trajectory's negative log-likelihood of the truth
    /// under its own marginals (per pose, per component): accuracy and calibration at once.
    Nll,
    /// Mean over recordings of ln(translation RMSE in mm + rotation RMSE in degrees),
    /// smoothed: accuracy alone, every recording weighing the same whatever its scale. One
    /// log of the sum, not a sum of logs: a sum of logs trades any loss in translation for a
    /// larger relative gain in a rotation that is already small (a rectangle's 1.5° → 0.2°
    /// paid for 8 → 28 mm).
    #[default]
    LogRmse,
}

impl FitObjective {
    /// In words.
    pub fn describe(self) -> &'static str {
        match self {
            FitObjective::Nll => {
                "mean negative log-likelihood of the true poses under the smoothed marginals"
            }
            FitObjective::LogRmse => {
                "mean of ln(translation RMSE in mm + rotation RMSE in degrees) of the smoothed trajectories"
            }
        }
    }
}

/// Smallest error the log loss sees (mm + deg): below it a recording is as good as perfect,
/// and ln must not reward polishing it further over fixing another.
const RMSE_FLOOR: f64 = 0.05;

/// The loss of gel runs.
#[cfg(feature = "learnt")]
pub fn sequence_loss(runs: &[SequenceRun], objective: FitObjective) -> f64 {
    let per: Vec<f64> = runs
        .iter()
        .map(|r| match objective {
            FitObjective::Nll => r.smoothed_nll.unwrap_or(f64::INFINITY),
            FitObjective::LogRmse => {
                let e = r.final_smoothed();
                (e.trans_euclidean * 1e3 + e.rot.to_degrees())
                    .max(RMSE_FLOOR)
                    .ln()
            }
        })
        .collect();
    mean_or_infinite(&per)
}

/// The loss of push-log runs (smoothed trajectories against the motion capture): mean
/// ln(translation RMSE in mm + rotation RMSE in degrees), the rotation left out where it is
/// not observable (a disc's: tens of degrees that no θ can make right would rule the mean).
pub fn log_loss(runs: &[LogRun]) -> f64 {
    let k = LogMethod::ALL
        .iter()
        .position(|m| *m == LogMethod::Smoothed)
        .unwrap_or(1);
    let per: Vec<f64> = runs
        .iter()
        .map(|r| {
            let m = &r.metrics[k];
            let rot = if r.rotation_observable {
                m.rot_rmse_deg
            } else {
                0.0
            };
            (m.trans_rmse_mm + rot).max(RMSE_FLOOR).ln()
        })
        .collect();
    mean_or_infinite(&per)
}

fn mean_or_infinite(v: &[f64]) -> f64 {
    if v.is_empty() || v.iter().any(|x| !x.is_finite()) {
        return f64::INFINITY;
    }
    v.iter().sum::<f64>() / v.len() as f64
}

/// Settings of [`pattern_search`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SearchSettings {
    /// First step in ln θ (ln 2: halve or double).
    pub initial_step: f64,
    /// The search ends when the step falls below this.
    pub min_step: f64,
    /// Most rounds (one round tries every parameter up and down).
    pub max_rounds: usize,
    /// Rounds without a better validation loss before it stops.
    pub patience: usize,
    /// Bounds of every multiplier.
    pub bounds: (f64, f64),
}

impl Default for SearchSettings {
    fn default() -> Self {
        Self {
            initial_step: 2f64.ln(),
            min_step: 1.2f64.ln(),
            max_rounds: 8,
            patience: 2,
            bounds: (1e-3, 1e3),
        }
    }
}

/// The result of a search.
#[derive(Clone, Debug, PartialEq)]
pub struct SearchOutcome {
    /// θ with the best validation loss seen (the start when nothing beat it).
    pub best: TrackerParams,
    /// Its validation loss.
    pub validation_loss: f64,
    /// The start's validation loss.
    pub start_validation_loss: f64,
    /// Every round that moved θ.
    pub rounds: Vec<FitRound>,
    /// Loss evaluations on the fit recordings.
    pub evaluations: usize,
}

/// Compass search over `active` from `start`: each round tries every active multiplier
/// × e^{±step} on `fit_loss` and keeps any improvement; a round that improves nothing halves
/// the step. After a round that moved θ, `validation_loss` scores it; the best validation θ
/// is returned, and `patience` rounds without a better one stop the search.
pub fn pattern_search<E>(
    start: &TrackerParams,
    active: &[Param],
    settings: &SearchSettings,
    fit_loss: &mut dyn FnMut(&TrackerParams) -> Result<f64, E>,
    validation_loss: &mut dyn FnMut(&TrackerParams) -> Result<f64, E>,
) -> Result<SearchOutcome, E> {
    let mut theta = start.clone();
    let mut loss = fit_loss(&theta)?;
    let start_validation = validation_loss(&theta)?;
    let mut out = SearchOutcome {
        best: theta.clone(),
        validation_loss: start_validation,
        start_validation_loss: start_validation,
        rounds: Vec::new(),
        evaluations: 1,
    };
    let mut step = settings.initial_step;
    let mut stalled = 0;
    for _ in 0..settings.max_rounds {
        let mut moved = false;
        for &p in active {
            for direction in [1.0, -1.0] {
                let mut trial = theta.clone();
                let v = trial.get_mut(p);
                *v = (*v * (direction * step).exp()).clamp(settings.bounds.0, settings.bounds.1);
                if trial == theta {
                    continue;
                }
                let l = fit_loss(&trial)?;
                out.evaluations += 1;
                if l < loss - 1e-9 * loss.abs().max(1.0) {
                    (theta, loss, moved) = (trial, l, true);
                    break;
                }
            }
        }
        if !moved {
            step /= 2.0;
            if step < settings.min_step {
                break;
            }
            continue;
        }
        let v = validation_loss(&theta)?;
        out.rounds.push(FitRound {
            shape: None,
            params: theta.clone(),
            fit_loss: loss,
            validation_loss: v,
        });
        if v < out.validation_loss {
            out.best = theta.clone();
            out.validation_loss = v;
            stalled = 0;
        } else {
            stalled += 1;
            if stalled >= settings.patience {
                break;
            }
        }
    }
    Ok(out)
}

/// The multipliers of θ that are noise σ's, in the order of [`NoiseSensitivity::gradient`]:
/// what [`gradient_descent`] fits.
pub const NOISE_PARAMS: [Param; 6] = [
    Param::QuasiStaticX,
    Param::QuasiStaticY,
    Param::QuasiStaticTheta,
    Param::Sdf,
    Param::ForceDirection,
    Param::Tactile,
];

/// Which of [`NOISE_PARAMS`] scales a factor's residual row (as [`apply`] does).
fn noise_group(factor: &dyn Factor, row: usize) -> Option<usize> {
    match factor.label() {
        labels::QUASI_STATIC | labels::PUSHING => (row < 3).then_some(row),
        labels::SDF => Some(3),
        labels::CONTACT_FORCE => Some(4),
        labels::TACTILE => Some(5),
        _ => None,
    }
}

/// A run's loss and its derivative with respect to the noise multipliers.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NoiseSensitivity {
    /// ln(translation RMSE in mm + rotation RMSE in degrees) of the converged trajectory.
    pub loss: f64,
    /// `d loss / d ln θ_p` for each of [`NOISE_PARAMS`].
    pub gradient: [f64; 6],
}

/// The log-RMSE loss ([`FitObjective::LogRmse`]) of `tracker`'s trajectory against `truth`,
/// converged by Levenberg–Marquardt on every factor it holds, and the loss's derivative with
/// respect to ln of each noise multiplier by implicit differentiation of that minimum.
/// Steps the fixed lag dropped count in the loss at their frozen poses and have no
/// derivative.
pub fn log_rmse_sensitivity(
    tracker: &Tracker,
    truth: &[Pose2],
) -> Result<NoiseSensitivity, GraphError> {
    let truth: Vec<Option<Pose2>> = truth.iter().copied().map(Some).collect();
    scored_sensitivity(tracker, &truth, Pose2::identity(), true)
}

/// [`log_rmse_sensitivity`] for a run scored as push logs are: only the steps with a truth
/// count, and each estimate is scored as `estimate ∘ frame` (the log tracker estimates the
/// object's centroid; `frame` takes it back to the log's object frame); the rotation counts
/// only if `rotation_scored` (as [`log_loss`] has it).
pub fn scored_sensitivity(
    tracker: &Tracker,
    truth: &[Option<Pose2>],
    frame: Pose2,
    rotation_scored: bool,
) -> Result<NoiseSensitivity, GraphError> {
    let solver = tracker.solver();
    let graph = solver.factor_graph();
    // Converged well past the tracker's tolerance: the derivative holds at a minimum only.
    let converge = LevenbergMarquardtParams {
        relative_tolerance: 1e-10,
        absolute_tolerance: 1e-12,
        ..Default::default()
    };
    let minimum = LevenbergMarquardt::new(converge)
        .optimize(&graph, &solver.calculate_estimate())?
        .values;
    // 1. The loss over the scored steps, the held ones at the minimum.
    let steps = tracker.steps().min(truth.len());
    let mut held = HashMap::new();
    let (mut trans, mut rot, mut n) = (0.0, 0.0, 0usize);
    for (k, p) in truth.iter().enumerate().take(steps) {
        let Some(p) = p else { continue };
        let e = match minimum.pose2(object_key(k)) {
            Some(e) => {
                held.insert(object_key(k), k);
                e
            }
            None => tracker.object_estimate(k).unwrap_or(Pose2::identity()),
        }
        .compose(&frame);
        trans += (e.x - p.x).powi(2) + (e.y - p.y).powi(2);
        rot += wrap_angle(e.theta - p.theta).powi(2);
        n += 1;
    }
    let n = n.max(1) as f64;
    let (t_rms, r_rms) = ((trans / n).sqrt(), (rot / n).sqrt());
    let r_rms = if rotation_scored { r_rms } else { 0.0 };
    let total = t_rms * 1e3 + r_rms.to_degrees();
    let loss = total.max(RMSE_FLOOR).ln();
    if total <= RMSE_FLOOR {
        return Ok(NoiseSensitivity {
            loss,
            gradient: [0.0; 6],
        });
    }
    // 2. ∂loss/∂δ of each held pose. Right perturbation: the estimate's position moves by
    //    R δ_xy, the scored point `e ∘ frame` also by R [−f_y, f_x] δθ.
    let per_m = if t_rms > 0.0 {
        1e3 / (n * t_rms * total)
    } else {
        0.0
    };
    let per_rad = if r_rms > 0.0 {
        1f64.to_degrees() / (n * r_rms * total)
    } else {
        0.0
    };
    let loss_gradient = |key, v: &touchtrack_graph::Variable| {
        let k = *held.get(&key)?;
        let (e, p) = (v.as_pose2()?, truth[k]?);
        let s = e.compose(&frame);
        let (gx, gy) = ((s.x - p.x) * per_m, (s.y - p.y) * per_m);
        let (c, sn) = (e.theta.cos(), e.theta.sin());
        // R [−f_y, f_x]: the lever of the scored point about the estimate.
        let (lx, ly) = (-c * frame.y - sn * frame.x, -sn * frame.y + c * frame.x);
        let gt = wrap_angle(s.theta - p.theta) * per_rad + gx * lx + gy * ly;
        Some(vec![c * gx + sn * gy, -sn * gx + c * gy, gt])
    };
    // 3. Through the minimum to every noise scale.
    let d = touchtrack_graph::noise_scale_sensitivity(
        graph.factors(),
        &minimum,
        NOISE_PARAMS.len(),
        &noise_group,
        &loss_gradient,
    )?;
    let mut gradient = [0.0; 6];
    gradient.copy_from_slice(&d);
    Ok(NoiseSensitivity { loss, gradient })
}

/// Normalised gradient descent in ln θ over `active` (a subset of [`NOISE_PARAMS`]) from
/// `start`: each round steps every active multiplier by `−step · g / max|g|` and keeps the
/// step if `fit` says the loss fell, else halves the step (down to `min_step`). After a round
/// that moved θ, `validation_loss` scores it; the best validation θ is returned, and
/// `patience` rounds without a better one stop the descent. `fit` returns the loss and
/// `d loss / d ln θ_p` for each of [`NOISE_PARAMS`].
pub fn gradient_descent<E>(
    start: &TrackerParams,
    active: &[Param],
    settings: &SearchSettings,
    fit: &mut dyn FnMut(&TrackerParams) -> Result<NoiseSensitivity, E>,
    validation_loss: &mut dyn FnMut(&TrackerParams) -> Result<f64, E>,
) -> Result<SearchOutcome, E> {
    let mut theta = start.clone();
    let mut at = fit(&theta)?;
    let start_validation = validation_loss(&theta)?;
    let mut out = SearchOutcome {
        best: theta.clone(),
        validation_loss: start_validation,
        start_validation_loss: start_validation,
        rounds: Vec::new(),
        evaluations: 1,
    };
    let slot = |p: Param| NOISE_PARAMS.iter().position(|q| *q == p);
    let mut step = settings.initial_step;
    let mut stalled = 0;
    for _ in 0..settings.max_rounds * 2 {
        let g: Vec<(Param, f64)> = active
            .iter()
            .filter_map(|&p| slot(p).map(|i| (p, at.gradient[i])))
            .collect();
        let largest = g.iter().map(|(_, d)| d.abs()).fold(0.0, f64::max);
        if !(largest > 0.0 && largest.is_finite()) || step < settings.min_step {
            break;
        }
        let mut trial = theta.clone();
        for (p, d) in &g {
            let v = trial.get_mut(*p);
            *v = (*v * (-step * d / largest).exp()).clamp(settings.bounds.0, settings.bounds.1);
        }
        let next = fit(&trial)?;
        out.evaluations += 1;
        // A NaN loss is no improvement either.
        let improved = next.loss < at.loss - 1e-9 * at.loss.abs().max(1.0);
        if !improved {
            step /= 2.0;
            continue;
        }
        (theta, at) = (trial, next);
        let v = validation_loss(&theta)?;
        out.rounds.push(FitRound {
            shape: None,
            params: theta.clone(),
            fit_loss: at.loss,
            validation_loss: v,
        });
        if v < out.validation_loss {
            out.best = theta.clone();
            out.validation_loss = v;
            stalled = 0;
        } else {
            stalled += 1;
            if stalled >= settings.patience {
                break;
            }
        }
    }
    Ok(out)
}

/// The σ's among `active` by [`gradient_descent`] from `start`, then the rest (c², μ) by
/// [`pattern_search`] from where it ended; one outcome, the descent's rounds first.
pub fn descend_then_search<E>(
    start: &TrackerParams,
    active: &[Param],
    settings: &SearchSettings,
    sensitivity: &mut dyn FnMut(&TrackerParams) -> Result<NoiseSensitivity, E>,
    fit_loss: &mut dyn FnMut(&TrackerParams) -> Result<f64, E>,
    validation_loss: &mut dyn FnMut(&TrackerParams) -> Result<f64, E>,
) -> Result<SearchOutcome, E> {
    let (sigmas, constants): (Vec<Param>, Vec<Param>) =
        active.iter().partition(|p| NOISE_PARAMS.contains(p));
    let noise = gradient_descent(start, &sigmas, settings, sensitivity, validation_loss)?;
    let mut out = pattern_search(&noise.best, &constants, settings, fit_loss, validation_loss)?;
    out.start_validation_loss = noise.start_validation_loss;
    out.evaluations += noise.evaluations;
    let mut rounds = noise.rounds;
    rounds.append(&mut out.rounds);
    out.rounds = rounds;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A loss with its minimum at known multipliers: the search finds it, and validation
    /// picks the round nearest the validation optimum.
    #[test]
    fn pattern_search_finds_a_quadratic_minimum_in_log_space() {
        let target = [4.0, 0.25, 1.0];
        let params = [Param::Sdf, Param::Tactile, Param::LimitSurface];
        let loss = |t: &TrackerParams| -> Result<f64, ()> {
            Ok(params
                .iter()
                .zip(target)
                .map(|(p, x)| (t.get(*p).ln() - f64::ln(x)).powi(2))
                .sum())
        };
        let settings = SearchSettings {
            min_step: 0.01,
            max_rounds: 50,
            ..Default::default()
        };
        let out = pattern_search(
            &TrackerParams::default(),
            &params,
            &settings,
            &mut { loss },
            &mut { loss },
        )
        .unwrap();
        for (p, x) in params.iter().zip(target) {
            assert!(
                (out.best.get(*p) / x - 1.0).abs() < 0.05,
                "{p:?} {}",
                out.best.get(*p)
            );
        }
        assert!(out.validation_loss < out.start_validation_loss);
        // Untouched parameters stay at the default.
        assert_eq!(out.best.quasi_static, [1.0; 3]);
    }

    #[test]
    fn nothing_better_keeps_the_start() {
        let flat = |_: &TrackerParams| -> Result<f64, ()> { Ok(1.0) };
        let out = pattern_search(
            &TrackerParams::default(),
            &[Param::Sdf],
            &SearchSettings::default(),
            &mut { flat },
            &mut { flat },
        )
        .unwrap();
        assert_eq!(out.best, TrackerParams::default());
        assert!(out.rounds.is_empty());
    }

    /// An off-centre push of a 10 cm square (it turns), with a constant tactile rotation.
    fn tracked_square(theta: &TrackerParams, truth: Option<&[Pose2]>) -> (Vec<Pose2>, Tracker) {
        use crate::factors::TactileMeasurement;
        use crate::tracker::{ConstTactile, TrackerFrame};
        let square = touchtrack_geometry::Shape::Rect {
            width: 0.1,
            height: 0.1,
        };
        let mut config = TrackerConfig::new(square.limit_surface_ratio());
        config.sigmas.tactile = [1.0, 1.0, 0.02];
        apply(theta, &mut config);
        let mut tracker =
            Tracker::new(config, std::sync::Arc::new(square), Pose2::identity()).unwrap();
        let mut tactile = ConstTactile(TactileMeasurement::Rotation(0.004));
        for t in 0..60 {
            let x = -0.06 + 0.001 * t as f64;
            let frame = TrackerFrame {
                sensor: Pose2::new(x, 0.02, 0.0),
                contact: x >= -0.05,
                time: t as f64 / 30.0,
                new_episode: false,
            };
            tracker.step(&frame, &mut tactile).unwrap();
        }
        let estimate = truth.map_or_else(|| tracker.trajectory(), |t| t.to_vec());
        (estimate, tracker)
    }

    /// The square push's "truth": the same push tracked under another limit surface and
    /// rotation σ.
    fn other_truth() -> Vec<Pose2> {
        let other = TrackerParams {
            limit_surface: 2.0,
            quasi_static: [1.0, 1.0, 0.3],
            ..Default::default()
        };
        tracked_square(&other, None).0
    }

    /// `run(θ)`'s implicit derivative against central differences of its converged loss, for
    /// every noise multiplier the run has factors of (the gel has no contact-force factor).
    fn check_against_central_differences(run: &dyn Fn(&TrackerParams) -> NoiseSensitivity) {
        let base = TrackerParams::default();
        let s = run(&base);
        let h = 0.05;
        for (i, p) in NOISE_PARAMS.iter().enumerate() {
            if *p == Param::ForceDirection {
                assert_eq!(s.gradient[i], 0.0, "no contact-force factor on the gel");
                continue;
            }
            let at = |u: f64| {
                let mut theta = base.clone();
                *theta.get_mut(*p) *= u.exp();
                run(&theta).loss
            };
            let numeric = (at(h) - at(-h)) / (2.0 * h);
            assert!(
                numeric.abs() > 1e-4,
                "{p:?}: the loss must depend on it ({numeric})"
            );
            assert!(
                (s.gradient[i] - numeric).abs() <= 0.1 * numeric.abs(),
                "{p:?}: implicit {} vs numeric {numeric}",
                s.gradient[i]
            );
        }
    }

    #[test]
    fn the_noise_sensitivity_matches_central_differences() {
        let truth = other_truth();
        check_against_central_differences(&|theta| {
            let (_, t) = tracked_square(theta, Some(&truth));
            log_rmse_sensitivity(&t, &truth).unwrap()
        });
    }

    /// The same through a scoring frame and with steps without a truth (as push logs score).
    #[test]
    fn the_scored_sensitivity_matches_central_differences_through_a_frame() {
        let frame = Pose2::new(0.01, -0.02, 0.1);
        let truth: Vec<Option<Pose2>> = other_truth()
            .iter()
            .enumerate()
            .map(|(k, p)| (k % 3 != 1).then(|| p.compose(&frame)))
            .collect();
        // With the rotation scored, and without it (a disc's loss).
        for rotation in [true, false] {
            check_against_central_differences(&|theta| {
                let (_, t) = tracked_square(theta, Some(&[]));
                scored_sensitivity(&t, &truth, frame, rotation).unwrap()
            });
        }
    }

    /// A loss with its minimum at known multipliers and its exact log-space gradient: the
    /// descent walks to it, and untouched multipliers stay.
    #[test]
    fn gradient_descent_finds_a_quadratic_minimum_in_log_space() {
        let target = [2.0, 0.5];
        let params = [Param::Sdf, Param::Tactile];
        let sensitivity = |t: &TrackerParams| -> Result<NoiseSensitivity, ()> {
            let mut gradient = [0.0; 6];
            let mut loss = 0.0;
            for (p, x) in params.iter().zip(target) {
                let d = t.get(*p).ln() - f64::ln(x);
                loss += d * d;
                let i = NOISE_PARAMS.iter().position(|q| q == p).unwrap();
                gradient[i] = 2.0 * d;
            }
            Ok(NoiseSensitivity { loss, gradient })
        };
        let validation = |t: &TrackerParams| sensitivity(t).map(|s| s.loss);
        let settings = SearchSettings {
            min_step: 1e-3,
            max_rounds: 60,
            patience: 60,
            ..Default::default()
        };
        let out = gradient_descent(
            &TrackerParams::default(),
            &params,
            &settings,
            &mut { sensitivity },
            &mut { validation },
        )
        .unwrap();
        for (p, x) in params.iter().zip(target) {
            assert!(
                (out.best.get(*p) / x - 1.0).abs() < 0.05,
                "{p:?} {}",
                out.best.get(*p)
            );
        }
        assert_eq!(out.best.quasi_static, [1.0; 3]);
        assert!(out.validation_loss < out.start_validation_loss);
    }

    #[test]
    fn apply_multiplies_the_defaults() {
        let mut c = TrackerConfig::new(0.05);
        let base = c.clone();
        let theta = TrackerParams {
            quasi_static: [2.0, 3.0, 4.0],
            sdf: 0.5,
            tactile: 3.0,
            limit_surface: 1.5,
            ..Default::default()
        };
        apply(&theta, &mut c);
        assert_eq!(c.sigmas.quasi_static_axes, [2.0, 3.0, 4.0]);
        assert_eq!(c.sigmas.sdf, base.sigmas.sdf * 0.5);
        assert_eq!(c.sigmas.tactile_scale, 3.0);
        assert!((c.c_squared - base.c_squared * 1.5).abs() < 1e-15);
    }
}
