//! The online tracker: per step, add the new poses and factors and update the incremental
//! solver (docs/design.md §6). A streaming API a robot program can call.

mod config;
mod gate;
mod metrics;
mod source;
mod step;
mod tactile;

pub use config::*;
pub use gate::MeasurementGate;
use gate::{default_gate, GateState};
pub use metrics::{trajectory_error, TrajectoryError};
pub use source::*;
use tactile::{RecentTactile, TouchFactors};

use crate::factors::{object_key, SignedDistance};
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use touchtrack_geometry::Pose2;
use touchtrack_graph::{
    GraphError, Isam2, Isam2Params, LevenbergMarquardt, Optimizer, TopOrdering, UpdateProfile,
};

/// What one step did.
#[derive(Clone, Debug, PartialEq)]
pub struct StepResult {
    /// Estimate of the object pose at this step.
    pub object: Pose2,
    /// Wall time of the update and estimate (s).
    pub seconds: f64,
    /// Factors added.
    pub factors: usize,
    /// Variables the solver relinearised in this update.
    pub relinearized: usize,
    /// Variables the solver re-eliminated in this update.
    pub reeliminated: usize,
    /// The measured sensor pose was implausible and the prediction stood in for it.
    pub rejected_sensor: bool,
    /// Tactile measurements rejected as gross outliers (or non-finite).
    pub rejected_tactile: usize,
    /// Tactile factors added.
    pub tactile_factors: usize,
    /// The tactile stream disagreed with the physics and was down-weighted at this step.
    pub tactile_flagged: bool,
    /// Marginal covariance of this step's object pose `[x, y, θ]` (tangent space, from the
    /// Bayes tree's root: a 6×6 solve per step); `None` when the pose is not in the root.
    pub covariance: Option<[[f64; 3]; 3]>,
    /// Whether the step was in contact.
    pub contact: bool,
    /// Where this step's wall time went.
    pub stages: StepStages,
    /// Inside the iSAM2 update: its phases and the dense work of its fronts.
    pub update_profile: UpdateProfile,
}

/// Wall time of one [`Tracker::step`] by stage (s); together they are the whole call.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StepStages {
    /// Checks, gating, the tactile source's measurements (a learnt source runs its network
    /// here) and the factors built from them.
    pub factors: f64,
    /// The consistency check's physics-only tracker (its whole step).
    pub shadow: f64,
    /// The iSAM2 update.
    pub update: f64,
    /// The estimate read back, the fixed lag's window slid and the current marginal.
    pub finish: f64,
}

impl StepStages {
    /// The whole step (s).
    pub fn total(&self) -> f64 {
        self.factors + self.shadow + self.update + self.finish
    }
}

/// The online estimator of the object pose.
pub struct Tracker {
    config: TrackerConfig,
    sdf: Arc<dyn SignedDistance>,
    isam: Isam2,
    t: usize,
    /// Step at which the current contact episode began (None out of contact).
    episode_start: Option<usize>,
    last_object: Pose2,
    last_time: Option<f64>,
    gate: GateState,
    /// Consecutive steps whose sensor measurement was rejected.
    rejected_run: usize,
    /// Per step up to the fixed lag's drop point: the object pose as last estimated once its
    /// variable is dropped, `None` while the solver still holds it.
    frozen: Vec<Option<Pose2>>,
    /// Variables of steps the fixed lag asked to drop that the solver still holds (step, key).
    drop_waiting: Vec<(usize, touchtrack_graph::Key)>,
    /// The physics-only tracker of the consistency check.
    shadow: Option<Box<Tracker>>,
    /// Median disagreement of each recent contact step with measurements (rad).
    disagreement: std::collections::VecDeque<f64>,
    /// The tactile factors of the last `window` steps, as added (id, factor): re-weighted when
    /// the stream's flag changes, so the steps before the check could tell are covered too.
    /// `None`: left out (flagged with an infinite inflation).
    recent_tactile: std::collections::VecDeque<RecentTactile>,
    /// Whether the stream is flagged now.
    flagged: bool,
    /// The last step's physics estimate `[δx, δy, s]` ([`PhysicsEstimate`]).
    last_physics: [f64; 3],
    /// The last step's estimated force friction `ln(μ / μ₀)`.
    last_friction_log: f64,
    /// The config's exact limit surface, shared by the pushing factors.
    support: Option<Arc<crate::SupportLimitSurface>>,
}

impl std::fmt::Debug for Tracker {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Tracker")
            .field("config", &self.config)
            .field("steps", &self.t)
            .finish()
    }
}

impl Tracker {
    /// A tracker for an object with signed distance `sdf`, starting at `initial_object`.
    pub fn new(
        config: TrackerConfig,
        sdf: Arc<dyn SignedDistance>,
        initial_object: Pose2,
    ) -> Result<Self, GraphError> {
        let valid = initial_object.is_finite()
            && config.c_squared.is_finite()
            && config.c_squared > 0.0
            && 0 < config.tactile_k.0
            && config.tactile_k.0 < config.tactile_k.1
            && config
                .fixed_lag_steps
                .is_none_or(|l| l > config.tactile_k.1);
        if !valid {
            return Err(GraphError::InvalidInput(
                "tracker config: need a finite initial pose, c² > 0, 0 < k_min < k_max and a \
                 fixed lag above k_max"
                    .into(),
            ));
        }
        let isam = Isam2::new(Isam2Params {
            relinearize_threshold: config.relinearize_threshold,
            relinearize_skip: config.relinearize_skip,
            wildfire_threshold: 0.001,
            // Tactile factors span a bounded window of steps: time order keeps the
            // re-eliminated top to that window.
            ordering: TopOrdering::Insertion,
            extend_root: config.extend_root,
        });
        let support = config.limit_surface.clone().map(Arc::new);
        Ok(Self {
            config,
            sdf,
            isam,
            t: 0,
            episode_start: None,
            last_object: initial_object,
            last_time: None,
            gate: GateState::default(),
            rejected_run: 0,
            frozen: Vec::new(),
            drop_waiting: Vec::new(),
            shadow: None,
            disagreement: std::collections::VecDeque::new(),
            recent_tactile: std::collections::VecDeque::new(),
            flagged: false,
            last_physics: [0.0; 3],
            last_friction_log: 0.0,
            support,
        })
        .and_then(|mut tracker: Tracker| {
            if tracker.config.consistency.is_some() {
                let mut physics = tracker.config.clone();
                physics.consistency = None;
                physics.fixed_lag_steps = Some(shadow_lag(&tracker.config));
                let shadow = Tracker::new(physics, Arc::clone(&tracker.sdf), initial_object)?;
                tracker.shadow = Some(Box::new(shadow));
            }
            Ok(tracker)
        })
    }

    /// The object pose of step `k` as held now (dropped steps: as last estimated).
    pub fn object_estimate(&self, k: usize) -> Option<Pose2> {
        self.frozen.get(k).copied().flatten().or_else(|| {
            self.isam
                .estimate(object_key(k))
                .and_then(|v| v.as_pose2().copied())
        })
    }

    /// Checks a frame without changing anything: a finite sensor pose and a finite time after
    /// the previous frame's.
    pub fn check_frame(&self, frame: &TrackerFrame) -> Result<(), GraphError> {
        if !frame.sensor.is_finite() || !frame.time.is_finite() {
            return Err(GraphError::NonFinite {
                what: format!("sensor pose or time at step {}", self.t),
            });
        }
        if let Some(last) = self.last_time {
            if frame.time <= last {
                return Err(GraphError::InvalidInput(format!(
                    "step {}: time {} s is not after the previous frame's {} s \
                     (frames must arrive in time order)",
                    self.t, frame.time, last
                )));
            }
        }
        Ok(())
    }

    /// Steps taken.
    pub fn steps(&self) -> usize {
        self.t
    }

    /// The solver (for trajectory estimates).
    pub fn solver(&self) -> &Isam2 {
        &self.isam
    }

    /// The smoothed object trajectory `o_0..o_t` as the solver holds it now.
    pub fn trajectory(&self) -> Vec<Pose2> {
        // Object poses only: evaluation calls this every step, so no full estimate map.
        (0..self.t)
            .map(|k| self.object_estimate(k).unwrap_or(Pose2::identity()))
            .collect()
    }

    /// The marginal covariance of every object pose the solver holds (`[x, y, θ]`, tangent
    /// space), from one pass down the Bayes tree (`Isam2::marginal_covariances`): for the end
    /// of a run — its cost is the cube of each clique's size (the tactile window makes cliques
    /// of up to ~240 dimensions), not flat per step. `None` for dropped (fixed-lag) steps, or
    /// all `None` if a conditional is singular.
    pub fn smoothed_covariances(&self) -> Vec<Option<[[f64; 3]; 3]>> {
        let all = self.isam.marginal_covariances().unwrap_or_default();
        (0..self.t)
            .map(|k| {
                all.get(&object_key(k))
                    .filter(|m| m.nrows() == 3 && m.ncols() == 3)
                    .map(|m| self.calibrated(m))
            })
            .collect()
    }

    /// A solver marginal `D Σ D` with `D = diag(covariance_scale)`.
    fn calibrated(&self, m: &touchtrack_graph::Matrix) -> [[f64; 3]; 3] {
        let d = self.config.covariance_scale;
        std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)] * d[r] * d[c]))
    }

    /// The physics estimate `[δx, δy, s]` after the last step ([`PhysicsEstimate`]).
    pub fn physics_estimate(&self) -> [f64; 3] {
        self.last_physics
    }

    /// The contact force's friction μ as last estimated, when the graph estimates it
    /// ([`RoundProbe::force_friction_log_sigma`]).
    pub fn force_friction_estimate(&self) -> Option<f64> {
        let probe = self.config.probe.filter(|_| self.friction_estimated())?;
        Some(probe.force_friction * self.last_friction_log.exp())
    }

    /// Convergence at the end of a run: full back-substitution and relinearisation of whatever
    /// moved, up to `iterations` times (robust weights are re-evaluated with it). Returns the
    /// iterations done.
    pub fn refine(&mut self, iterations: usize) -> Result<usize, GraphError> {
        self.isam.refine(iterations)
    }

    /// The batch reference: Levenberg-Marquardt to convergence on every factor the tracker has
    /// added, from its current estimate; the smoothed object trajectory `o_0..o_t`.
    pub fn batch_trajectory(&self) -> Result<Vec<Pose2>, GraphError> {
        let result = LevenbergMarquardt::default()
            .optimize(&self.isam.factor_graph(), &self.isam.calculate_estimate())?;
        Ok((0..self.t)
            .map(|k| {
                self.frozen
                    .get(k)
                    .copied()
                    .flatten()
                    .or_else(|| result.values.pose2(object_key(k)))
                    .unwrap_or(Pose2::identity())
            })
            .collect())
    }
}

/// The consistency check's physics-only tracker reads its estimates of the last `k_max`
/// steps only: it keeps a short lag ([`SHADOW_MIN_LAG`] steps, or the tactile window's reach
/// and 10 more if that is longer; never more than the tracker's own), so its cost stays flat
/// on long streams. With the tracker's 500 steps (or full smoothing) its relinearisations
/// re-eliminated up to the whole lag: the update's p99 was 6.2–6.7 ms on a 9000-step oracle
/// stream (1.5–1.7 with 100; 160, 250 and 400 steps gave 3.0–3.6, 5.3 and 7.3).
fn shadow_lag(config: &TrackerConfig) -> usize {
    let short = SHADOW_MIN_LAG.max(config.tactile_k.1 + 10);
    config.fixed_lag_steps.map_or(short, |lag| lag.min(short))
}

/// Fewest steps the consistency check's physics-only tracker keeps ([`shadow_lag`]).
const SHADOW_MIN_LAG: usize = 100;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::factors::TactileMeasurement;
    use touchtrack_geometry::Shape;

    /// Every pair says the sensor turned 0.3 rad in the object frame (it did not).
    struct Wrong;

    impl TactileSource for Wrong {
        fn measure(&mut self, _i: usize, _j: usize) -> Option<TactileMeasurement> {
            Some(TactileMeasurement::Rotation(0.3))
        }
        fn sigma(&self, _i: usize, _j: usize) -> Option<[f64; 3]> {
            Some([1.0, 1.0, 0.05])
        }
    }

    /// Step `t` of a straight central push at 1 mm per frame, touching the 10 cm square from
    /// step 10 on.
    fn square_push_frame(t: usize) -> TrackerFrame {
        let x = -0.06 + 0.001 * t as f64;
        TrackerFrame {
            sensor: Pose2::new(x, 0.0, 0.0),
            contact: x >= -0.05,
            time: t as f64 / 30.0,
            new_episode: false,
        }
    }

    /// Final rotation error of a straight central push of a square under `tactile`, and the
    /// steps flagged.
    fn push_square(
        consistency: Option<TactileConsistency>,
        tactile: &mut dyn TactileSource,
    ) -> (f64, usize) {
        let square = Shape::Rect {
            width: 0.1,
            height: 0.1,
        };
        let mut config = TrackerConfig::new(square.limit_surface_ratio());
        config.consistency = consistency;
        let mut tracker = Tracker::new(config, Arc::new(square), Pose2::identity()).unwrap();
        let mut flagged = 0;
        for t in 0..120 {
            let frame = square_push_frame(t);
            flagged += tracker.step(&frame, tactile).unwrap().tactile_flagged as usize;
        }
        (tracker.trajectory()[119].theta.abs(), flagged)
    }

    #[test]
    fn a_tactile_stream_that_fights_the_physics_is_flagged_and_bounded() {
        // Trusted, the wrong stream turns the square far from the truth (no rotation).
        let (physics, _) = push_square(None, &mut NoTactile);
        let (trusted, none) = push_square(None, &mut Wrong);
        assert!(
            physics < 1e-3 && trusted > 0.5 && none == 0,
            "{physics} {trusted} {none}"
        );
        // Checked, it is flagged within half a window; left out, the track is back to the
        // physics' alone, the steps before the flag included (to the solver's relinearisation
        // threshold).
        let drop = TactileConsistency {
            inflation: f64::INFINITY,
            ..Default::default()
        };
        let (dropped, flagged) = push_square(Some(drop), &mut Wrong);
        assert!((dropped - physics).abs() < 0.02, "{dropped} vs {physics}");
        assert!(flagged > 80, "flagged {flagged} steps");
        // Down-weighted by the default ×1000 it pulls less.
        let (weighted, _) = push_square(Some(TactileConsistency::default()), &mut Wrong);
        assert!(weighted < 0.7 * trusted, "{weighted} vs {trusted}");
        // A stream that agrees with the physics is never flagged.
        let (agrees, flagged) = push_square(
            Some(TactileConsistency::default()),
            &mut ConstTactile(TactileMeasurement::Rotation(0.0)),
        );
        assert!(agrees < 1e-3 && flagged == 0, "{agrees} {flagged}");
    }

    /// The gel's reading says the face is square until step 60 and turned by 0.1 rad (within
    /// the reading's gate) from then on, and the pairs, when `pairs`, that the sensor turned
    /// 0.3 rad ([`Wrong`]).
    struct WrongGel {
        pairs: bool,
    }

    impl TactileSource for WrongGel {
        fn measure(&mut self, i: usize, j: usize) -> Option<TactileMeasurement> {
            self.pairs.then(|| Wrong.measure(i, j)).flatten()
        }
        fn sigma(&self, i: usize, j: usize) -> Option<[f64; 3]> {
            Wrong.sigma(i, j)
        }
        fn gel_contact(&mut self, t: usize) -> Option<crate::GelContact> {
            Some(crate::GelContact {
                point: [0.0, 0.0],
                normal_angle: if t < 60 { 0.0 } else { 0.1 },
                sigma: 0.01,
            })
        }
    }

    #[test]
    fn a_flagged_stream_takes_its_gel_reading_with_it() {
        let (physics, _) = push_square(None, &mut NoTactile);
        let (gel, _) = push_square(None, &mut WrongGel { pairs: false });
        assert!(
            gel > 0.05,
            "the wrong reading alone turns the square by {gel}"
        );
        // Left out once flagged (by step 60), the gel's readings from the same images go too:
        // the track is back to the physics' alone.
        let drop = TactileConsistency {
            inflation: f64::INFINITY,
            ..Default::default()
        };
        let (dropped, flagged) = push_square(Some(drop), &mut WrongGel { pairs: true });
        assert!(flagged > 80, "flagged {flagged} steps");
        assert!((dropped - physics).abs() < 0.02, "{dropped} vs {physics}");
    }

    /// Wrong (0.3 rad) for the pairs ending before step 70, right (no rotation) after.
    struct WrongThenRight;

    impl TactileSource for WrongThenRight {
        fn measure(&mut self, _i: usize, j: usize) -> Option<TactileMeasurement> {
            Some(TactileMeasurement::Rotation(if j < 70 { 0.3 } else { 0.0 }))
        }
        fn sigma(&self, _i: usize, _j: usize) -> Option<[f64; 3]> {
            Some([1.0, 1.0, 0.05])
        }
    }

    #[test]
    fn a_cleared_flag_keeps_what_disagreed_down_weighted() {
        let (physics, _) = push_square(None, &mut NoTactile);
        let (trusted, _) = push_square(None, &mut WrongThenRight);
        assert!(
            trusted > 0.1,
            "the wrong phase alone turns the square by {trusted}"
        );
        let square = Shape::Rect {
            width: 0.1,
            height: 0.1,
        };
        let mut config = TrackerConfig::new(square.limit_surface_ratio());
        config.consistency = Some(TactileConsistency::default());
        let mut tracker = Tracker::new(config, Arc::new(square), Pose2::identity()).unwrap();
        let flags: Vec<bool> = (0..120)
            .map(|t| {
                let frame = square_push_frame(t);
                tracker
                    .step(&frame, &mut WrongThenRight)
                    .unwrap()
                    .tactile_flagged
            })
            .collect();
        // Flagged in the wrong phase, cleared once the stream agrees again…
        assert!(flags[..80].iter().any(|&f| f), "never flagged");
        assert!(!flags[119], "still flagged at the end");
        // …and the measurements made while it disagreed did not come back at full weight.
        let cleared = tracker.trajectory()[119].theta.abs();
        assert!(
            (cleared - physics).abs() < 0.2 * trusted,
            "{cleared} against the physics' {physics} (trusted {trusted})"
        );
    }

    #[test]
    fn every_step_reports_the_current_poses_marginal_covariance() {
        let square = Shape::Rect {
            width: 0.1,
            height: 0.1,
        };
        let config = TrackerConfig::new(square.limit_surface_ratio());
        let mut tracker = Tracker::new(config, Arc::new(square), Pose2::identity()).unwrap();
        let mut variances = Vec::new();
        for t in 0..80 {
            let frame = square_push_frame(t);
            let step = tracker.step(&frame, &mut NoTactile).unwrap();
            let c = step.covariance.expect("the newest pose is in the root");
            for r in 0..3 {
                assert!(c[r][r] > 0.0 && c[r][r].is_finite(), "step {t}: {c:?}");
                for k in 0..3 {
                    assert!((c[r][k] - c[k][r]).abs() <= 1e-12 * c[r][r].max(c[k][k]));
                }
            }
            variances.push(c[0][0]);
        }
        // At rest the object keeps the first pose's certainty; pushing adds uncertainty.
        assert!(
            variances[5] < 1e-9 && variances[79] > variances[15],
            "{variances:?}"
        );
    }

    #[test]
    fn the_covariance_recalibration_scales_the_reported_marginals_only() {
        let square = Shape::Rect {
            width: 0.1,
            height: 0.1,
        };
        let run = |scale: [f64; 3]| {
            let mut config = TrackerConfig::new(square.limit_surface_ratio());
            config.covariance_scale = scale;
            let mut tracker = Tracker::new(config, Arc::new(square), Pose2::identity()).unwrap();
            let mut last = None;
            for t in 0..60 {
                last = Some(tracker.step(&square_push_frame(t), &mut NoTactile).unwrap());
            }
            let step = last.unwrap();
            (
                step.object,
                step.covariance.unwrap(),
                tracker.smoothed_covariances(),
            )
        };
        let (a, ca, sa) = run([1.0; 3]);
        let (b, cb, sb) = run([2.0, 1.0, 0.5]);
        assert_eq!(a, b, "the estimate does not depend on it");
        let d = [2.0, 1.0, 0.5];
        for r in 0..3 {
            for c in 0..3 {
                let want = ca[r][c] * d[r] * d[c];
                assert!((cb[r][c] - want).abs() <= 1e-12 * want.abs().max(1e-30));
            }
        }
        let (ea, eb) = (sa[59].unwrap(), sb[59].unwrap());
        assert!((eb[0][0] / ea[0][0] - 4.0).abs() < 1e-9);
    }

    /// A round probe pushing the square off centre for `steps`, with the force measured and
    /// the physics (centre of friction, c) estimated: three variables a step.
    fn probe_push(lag: Option<usize>, steps: usize) -> (Vec<Pose2>, usize, usize) {
        let square = Shape::Rect {
            width: 0.1,
            height: 0.1,
        };
        let probe = RoundProbe {
            radius: 0.005,
            contact: crate::probe::ContactModel::Measured,
            force_direction_sigma: Some(0.1),
            friction_cone: 0.0,
            force_friction: 0.0,
            force_friction_log_sigma: 0.0,
            friction: 0.0,
            centre: [0.0, 0.0],
        };
        let mut config = TrackerConfig::for_probe(square.limit_surface_ratio(), probe);
        config.physics = Some(PhysicsEstimate::for_extent(0.05));
        config.fixed_lag_steps = lag;
        let mut tracker = Tracker::new(config, Arc::new(square), Pose2::identity()).unwrap();
        let mut most = 0;
        for t in 0..steps {
            let x = -0.056 + 0.0005 * t as f64;
            let frame = TrackerFrame {
                sensor: Pose2::new(x, 0.01, 0.0),
                contact: x >= -0.055,
                time: t as f64 / 100.0,
                new_episode: false,
            };
            let force = frame
                .contact
                .then(|| touchtrack_geometry::Vector2::new(1.0, 0.0));
            tracker
                .step_with_force(&frame, &mut NoTactile, force)
                .unwrap_or_else(|e| panic!("lag {lag:?}, step {t}: {e}"));
            most = most.max(tracker.solver().num_variables());
        }
        (tracker.trajectory(), most, tracker.solver().num_variables())
    }

    #[test]
    fn the_fixed_lag_drops_a_probe_pushs_three_variables_a_step_and_stays_bounded() {
        let (full, _, all) = probe_push(None, 400);
        let (lagged, most, _) = probe_push(Some(60), 400);
        assert_eq!(all, 3 * 400);
        // At most the lag and two blocks (a variable that waits one drop), three a step.
        assert!(most <= 3 * (60 + 2 * 30 + 1), "{most} variables held");
        // Marginalised, the old steps still inform the window: the tracks stay together.
        let gap = full
            .iter()
            .zip(&lagged)
            .map(|(a, b)| a.local(b).abs().max())
            .fold(0.0, f64::max);
        assert!(gap < 2e-3, "fixed lag moved a pose by {gap}");
        assert!(lagged[399].x > 0.1, "{:?}", lagged[399]);
    }

    #[test]
    fn the_consistency_check_keeps_a_short_lag_within_the_trackers_own() {
        let mut config = TrackerConfig::new(1.0);
        config.fixed_lag_steps = None;
        assert_eq!(shadow_lag(&config), SHADOW_MIN_LAG);
        config.fixed_lag_steps = Some(500);
        assert_eq!(shadow_lag(&config), SHADOW_MIN_LAG);
        config.fixed_lag_steps = Some(60);
        assert_eq!(shadow_lag(&config), 60);
        config.fixed_lag_steps = None;
        config.tactile_k = (10, 150);
        assert_eq!(shadow_lag(&config), 160);
    }
}
