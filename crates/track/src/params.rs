//! Fitting the tracker's weights θ ([`TrackerParams`]) on recordings with ground truth.
//!
//! θ is searched in log space (so every σ and physical constant stays positive) by a
//! compass (pattern) search with the tracker — iSAM2 and all its gates — in the loop: each
//! trial tracks the fit recordings and scores the smoothed trajectories against the truth;
//! after each round θ is scored on the validation recordings, which alone select the result
//! and stop the search. The loss is not differentiable in θ (the measurement gate, the
//! tactile consistency check, robust kernels and relinearisation all make discrete
//! decisions), which is why the search uses no gradient: with 5–8 parameters it costs a few
//! dozen tracking passes.

#[cfg(feature = "learnt")]
use crate::eval::SequenceRun;
use crate::pushlog::{LogMethod, LogRun};
use crate::TrackerConfig;
use serde::{Deserialize, Serialize};
use touchtrack_data::tracker_params::FitRound;
use touchtrack_data::{Param, TrackerParams};

/// Applies θ to a tracker configuration (multiplying its defaults).
pub fn apply(params: &TrackerParams, config: &mut TrackerConfig) {
    let s = &mut config.sigmas;
    for (axis, m) in s.quasi_static_axes.iter_mut().zip(params.quasi_static) {
        *axis *= m;
    }
    s.sdf *= params.sdf;
    s.tactile_scale *= params.tactile;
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

/// The loss of push-log runs (smoothed trajectories against the motion capture).
pub fn log_loss(runs: &[LogRun]) -> f64 {
    let k = LogMethod::ALL
        .iter()
        .position(|m| *m == LogMethod::Smoothed)
        .unwrap_or(1);
    let per: Vec<f64> = runs
        .iter()
        .map(|r| {
            let m = &r.metrics[k];
            (m.trans_rmse_mm + m.rot_rmse_deg).max(RMSE_FLOOR).ln()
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
