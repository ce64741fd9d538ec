//! The online tracker: per step, add the new poses and factors and update the incremental
//! solver (docs/design.md §6). A streaming API a robot program can call.

use crate::factors::{
    object_key, sensor_key, FactorSigmas, QuasiStaticFactor, SdfFactor, SignedDistance,
    TactileMeasurement, TactileRelativeFactor,
};
use crate::probe::{ContactForceFactor, ContactModel, ProbePushFactor};
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use std::time::Instant;
use touchtrack_geometry::{Pose2, Vector2};
use touchtrack_graph::{
    BetweenFactor, FactorGraph, FactorId, GraphError, Isam2, Isam2Params, Key, LevenbergMarquardt,
    NoiseModel, Optimizer, PriorFactor, RobustKernel, TopOrdering, UpdateProfile, Values, Variable,
    VectorBetweenFactor,
};

/// The paper's tactile window: factors from step t back to t − k for k in `[10, 40)`.
pub const DEFAULT_TACTILE_WINDOW: (usize, usize) = (10, 40);

/// The default fixed lag (steps): a stream of any length keeps a flat per-step cost and
/// memory. At 30 Hz it smooths over 17–33 s; a sequence shorter than twice it (the paper's
/// 450 steps) is smoothed whole, exactly as without a lag.
pub const DEFAULT_FIXED_LAG: usize = 500;

/// Settings of a [`Tracker`]; defaults are the paper's sigmas and windows.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrackerConfig {
    /// Factor sigmas.
    pub sigmas: FactorSigmas,
    /// Tactile factors from step t back to t−k for k in `[k_min, k_max)` inside the episode.
    pub tactile_k: (usize, usize),
    /// Nominal limit-surface ratio squared c² of the object (m²).
    pub c_squared: f64,
    /// Offset of the sensor reference point from the surface (m) in the SDF factor.
    pub sdf_offset: f64,
    /// Use the full SE(2) tactile factor instead of rotation only.
    pub full_tactile: bool,
    /// Incremental solver settings.
    pub relinearize_threshold: f64,
    /// Incremental solver settings.
    pub relinearize_skip: usize,
    /// Plausibility gate on the inputs (`None`: accept everything).
    #[serde(default = "default_gate")]
    pub gate: Option<MeasurementGate>,
    /// Fixed-lag smoothing: keep at least this many recent steps, dropping older ones in
    /// blocks of this size (by conditioning on their estimates), so per-step cost and memory
    /// stay flat on endless streams (`None`: smooth everything). Must exceed the tactile
    /// window's `k_max`. [`DEFAULT_FIXED_LAG`] by default.
    #[serde(default)]
    pub fixed_lag_steps: Option<usize>,
    /// The pusher is a round probe centred at the sensor pose (`None`: the tactile sensor,
    /// whose contact point is its reference point).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub probe: Option<RoundProbe>,
    /// The gel pusher's contact: `None` sticks (the paper's [`QuasiStaticFactor`]); `Some(μ)`
    /// sticks or slides with pusher–object friction μ ([`ContactModel::Sliding`] at the
    /// sensor's reference point). A probe has its own contact model.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gel_friction: Option<f64>,
    /// Robust kernel on the measurement factors (pushing, SDF, force direction, tactile);
    /// priors and the at-rest link stay Gaussian.
    #[serde(default)]
    pub robust: RobustLoss,
    /// Compare the tactile stream with the physics alone and down-weight it while the two
    /// persistently disagree (`None`: trust it as its σ says).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub consistency: Option<TactileConsistency>,
    /// Per-component multipliers `[x, y, θ]` of the σ the reported marginals carry (a
    /// recalibration fitted on validation data; the estimate does not depend on it).
    #[serde(default = "unit_scale")]
    pub covariance_scale: [f64; 3],
    /// Estimate the limit surface with the poses (a probe's pushing factors only; `None`:
    /// the centre of friction and c as configured).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub physics: Option<PhysicsEstimate>,
}

fn unit_scale() -> [f64; 3] {
    [1.0; 3]
}

/// The limit surface as a slowly varying variable of the graph: per step a vector
/// `φ_t = [δx, δy, s]`, the centre of friction's offset from the configured one (object
/// frame, m) and `ln(c / c_configured)`, with a prior at the first step and a random walk
/// between steps. A real object's pressure is not uniform: its centre of friction is off the
/// centroid and its c off the shape's, and a pushing factor with the wrong ones turns every
/// observed rotation into a wrong contact point, which smoothing then spreads back along
/// the push.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PhysicsEstimate {
    /// Prior σ of the centre of friction's offset (m, per axis).
    pub centre_sigma: f64,
    /// Prior σ of `ln(c / c_configured)`.
    pub log_c_sigma: f64,
    /// Random-walk σ per √second `[δx (m), δy (m), s]`.
    pub walk_per_sqrt_second: [f64; 3],
}

impl PhysicsEstimate {
    /// For an object whose outline reaches `half_extent` (m) from its centroid: the centre
    /// within 5% of it and c within 5%, all but constant over a push. Chosen on validation
    /// pushes (seeds 100–107): a looser prior (20%, 25%) or a faster walk let the centre
    /// absorb what the contact point should explain, and translation doubled.
    pub fn for_extent(half_extent: f64) -> Self {
        let centre = 0.05 * half_extent;
        Self {
            centre_sigma: centre,
            log_c_sigma: 0.05,
            walk_per_sqrt_second: [1e-4 * half_extent, 1e-4 * half_extent, 1e-4],
        }
    }
}

/// Key of the physics variable at step `t` ([`PhysicsEstimate`]).
pub fn physics_key(t: usize) -> Key {
    Key::symbol('p', t as u64)
}

/// The check that a tactile stream agrees with the physics. A physics-only tracker runs
/// beside the fused one (a no-tactile step costs ~2% of a tactile one); each tactile
/// measurement's rotation is compared with the relative rotation that tracker estimates
/// over the same pair of steps (10–40 steps apart: short enough that the physics' drift is
/// small). While the median disagreement of the last `window` contact steps exceeds
/// `threshold`, the stream is flagged and its factors' σ multiplied by `inflation`, so a
/// model that is wrong on this contact costs a bounded amount instead of steering the track.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TactileConsistency {
    /// Contact steps whose disagreements are pooled (median).
    pub window: usize,
    /// Disagreement that flags the stream (rad).
    pub threshold: f64,
    /// σ multiplier of the tactile factors while flagged.
    pub inflation: f64,
}

impl Default for TactileConsistency {
    /// Chosen on validation sequences (realistic world, 4 per shape) with the demo's model, a
    /// model trained on another shape and the `const` baseline: 8° leaves good models alone
    /// (the physics' own relative rotation over 10–40 steps is off by up to ~6° on discs),
    /// and ×1000 bounds a wrong model at the physics' error (×10 and ×100 did not).
    fn default() -> Self {
        Self {
            window: 30,
            threshold: 8f64.to_radians(),
            inflation: 1000.0,
        }
    }
}

/// A robust loss on the whitened residual: a residual many σ out (an impact, a lost contact,
/// a slip the model cannot explain) costs a bounded amount instead of bending the trajectory.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase", tag = "loss", content = "k")]
pub enum RobustLoss {
    /// Gaussian (least squares).
    #[default]
    None,
    /// Huber with threshold `k` σ (1.345: 95% efficiency on Gaussian noise).
    Huber(f64),
    /// Cauchy with scale `k` σ (2.385: 95% efficiency on Gaussian noise).
    Cauchy(f64),
}

impl RobustLoss {
    /// Huber at its 95%-efficiency threshold.
    pub const HUBER: RobustLoss = RobustLoss::Huber(1.345);
    /// Cauchy at its 95%-efficiency scale.
    pub const CAUCHY: RobustLoss = RobustLoss::Cauchy(2.385);

    /// `noise` with this loss.
    pub fn apply(self, noise: NoiseModel) -> NoiseModel {
        match self {
            RobustLoss::None => noise,
            RobustLoss::Huber(k) => noise.with_robust(RobustKernel::Huber(k)),
            RobustLoss::Cauchy(k) => noise.with_robust(RobustKernel::Cauchy(k)),
        }
    }

    /// Its name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            RobustLoss::None => "none",
            RobustLoss::Huber(_) => "huber",
            RobustLoss::Cauchy(_) => "cauchy",
        }
    }
}

/// A round probe as the pusher: the SDF factor keeps its centre `radius` off the surface and
/// the pushing factor is a [`ProbePushFactor`] with `contact` physics.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RoundProbe {
    /// Probe radius (m).
    pub radius: f64,
    /// How the probe's force meets the object.
    pub contact: ContactModel,
    /// σ of the contact-force direction factor (rad; `None`: no such factor), added at steps
    /// with a measured force.
    #[serde(default)]
    pub force_direction_sigma: Option<f64>,
    /// Friction-cone half-angle of that factor (rad): no cost inside it.
    #[serde(default)]
    pub friction_cone: f64,
    /// Pusher–object friction μ of [`ContactModel::Sliding`].
    #[serde(default)]
    pub friction: f64,
    /// The centre of friction in the object frame (m; the frame's origin by default).
    #[serde(default)]
    pub centre: [f64; 2],
}

fn default_gate() -> Option<MeasurementGate> {
    Some(MeasurementGate::default())
}

/// Rejects inputs no robot can produce, so one glitch cannot poison the trajectory.
///
/// The sensor pose is predicted from the last two accepted measurements at constant velocity;
/// a measurement whose translation differs from the prediction by more than
/// `margin_xy + ½·max_acceleration·dt²` (or whose rotation differs by more than the angular
/// equivalent) is rejected, and the prediction stands in for it with σ inflated by
/// `predicted_sigma_factor` per consecutive rejection. When `recovery_frames` consecutive
/// rejected measurements agree with each other, the robot really is there (a re-homing, a
/// recalibration): the gate re-anchors on them. A tactile measurement is rejected when it is
/// not finite or differs from the current prediction by more than
/// `max(tactile_sigmas · σ, tactile_floor)` in a component: only gross outliers, since the
/// prediction of a new step is itself a step behind.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MeasurementGate {
    /// Allowed translation innovation at dt = 0 (m).
    pub margin_xy: f64,
    /// Allowed rotation innovation at dt = 0 (rad).
    pub margin_theta: f64,
    /// Largest plausible sensor acceleration (m/s²).
    pub max_acceleration: f64,
    /// Largest plausible angular acceleration (rad/s²).
    pub max_angular_acceleration: f64,
    /// σ of a predicted sensor pose, as a multiple of the end-effector prior's σ.
    pub predicted_sigma_factor: f64,
    /// Consistent rejected measurements in a row after which the gate re-anchors.
    pub recovery_frames: usize,
    /// Tactile gate in σ.
    pub tactile_sigmas: f64,
    /// Tactile gate floor `[x (m), y (m), θ (rad)]`.
    pub tactile_floor: [f64; 3],
}

impl Default for MeasurementGate {
    fn default() -> Self {
        Self {
            // About 3× the largest constant-velocity innovation of the simulator's planner
            // (3.6 cm, 0.21 rad per frame at the abrupt starts and stops of a reposition):
            // generous for any arm, and still 100× below a 10 m glitch.
            margin_xy: 0.1,
            margin_theta: 0.6,
            max_acceleration: 10.0,
            max_angular_acceleration: 50.0,
            predicted_sigma_factor: 10.0,
            recovery_frames: 5,
            tactile_sigmas: 10.0,
            tactile_floor: [0.02, 0.02, 0.3],
        }
    }
}

impl MeasurementGate {
    fn admits(&self, predicted: &Pose2, measured: &Pose2, dt: f64) -> bool {
        let d = predicted.between(measured);
        let bound_xy = self.margin_xy + 0.5 * self.max_acceleration * dt * dt;
        let bound_th = self.margin_theta + 0.5 * self.max_angular_acceleration * dt * dt;
        d.x.hypot(d.y) <= bound_xy && touchtrack_geometry::wrap_angle(d.theta).abs() <= bound_th
    }
}

/// The gate's memory: accepted measurements for the prediction, rejected ones for recovery.
#[derive(Clone, Debug, Default)]
struct GateState {
    /// The last two accepted `(time, pose)`, oldest first.
    accepted: Vec<(f64, Pose2)>,
    /// Consecutive rejected `(time, pose)` that agree with each other.
    rejected: Vec<(f64, Pose2)>,
}

impl GateState {
    /// The constant-velocity prediction at `time` (constant position after one sample).
    fn predict(&self, time: f64) -> Option<Pose2> {
        match self.accepted.as_slice() {
            [] => None,
            [(_, p)] => Some(*p),
            [.., (t0, p0), (t1, p1)] => {
                let rate = (time - t1) / (t1 - t0).max(1e-9);
                Some(p1.compose(&Pose2::exp(&(p0.between(p1).log() * rate))))
            }
        }
    }

    fn accept(&mut self, time: f64, pose: Pose2) {
        self.accepted.push((time, pose));
        if self.accepted.len() > 2 {
            self.accepted.remove(0);
        }
        self.rejected.clear();
    }
}

/// One step's tactile factors: the step, and per factor its id in the solver (`None`: left
/// out while flagged) and the factor.
type RecentTactile = (usize, Vec<(Option<FactorId>, TactileRelativeFactor)>);

/// The noise of a tactile measurement with σ `sigma × inflation`.
fn tactile_noise(
    m: &TactileMeasurement,
    sigma: [f64; 3],
    inflation: f64,
) -> Result<Option<NoiseModel>, GraphError> {
    if inflation.is_infinite() {
        return Ok(None);
    }
    let sigma = sigma.map(|x| x * inflation);
    match m {
        TactileMeasurement::Rotation(_) => NoiseModel::isotropic(1, sigma[2]),
        TactileMeasurement::Full(_) => NoiseModel::diagonal(&sigma),
    }
    .map(Some)
}

impl TrackerConfig {
    /// With the kinematic prior as tight as the measured sensor poses' stated noise
    /// `[xy (m), θ (rad)]` (never below 1e-6).
    pub fn with_sensor_noise(mut self, [xy, theta]: [f64; 2]) -> Self {
        self.sigmas.ee_prior = [xy.max(1e-6), xy.max(1e-6), theta.max(1e-6)];
        self
    }

    /// Defaults for an object with limit-surface ratio `c`.
    pub fn new(c: f64) -> Self {
        Self {
            sigmas: FactorSigmas::default(),
            tactile_k: DEFAULT_TACTILE_WINDOW,
            c_squared: c * c,
            sdf_offset: 0.0,
            full_tactile: false,
            // GTSAM's default threshold. At 0.01 a noisy measurement relinearises variables
            // near the start of an episode, and re-eliminating from there costs 10–20 ms.
            relinearize_threshold: 0.1,
            relinearize_skip: 1,
            gate: default_gate(),
            fixed_lag_steps: Some(DEFAULT_FIXED_LAG),
            probe: None,
            gel_friction: None,
            robust: RobustLoss::None,
            consistency: None,
            covariance_scale: [1.0; 3],
            physics: None,
        }
    }

    /// Defaults for an object with limit-surface ratio `c` pushed by a round probe, with the
    /// quasi-static σ per second of the paper's per-step σ at 30 Hz.
    pub fn for_probe(c: f64, probe: RoundProbe) -> Self {
        let mut config = Self::new(c);
        config.sdf_offset = probe.radius;
        config.probe = Some(probe);
        config.sigmas.quasi_static_per_second = Some(config.sigmas.quasi_static * 30.0);
        config
    }
}

/// One input frame: the measured sensor pose and whether the sensor touches the object
/// (from the contact detector on the image).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackerFrame {
    /// Measured sensor pose (robot kinematics).
    pub sensor: Pose2,
    /// Contact detected on the tactile image.
    pub contact: bool,
    /// Timestamp (s).
    pub time: f64,
    /// A new contact episode starts here although the previous frame was in contact too
    /// (recordings joined from episodes): no pushing factor links it to the previous frame, the
    /// object is held still across the join, and the sensor gate starts afresh.
    pub new_episode: bool,
}

/// Where tactile measurements come from (a learned model, a constant, the oracle, or none).
pub trait TactileSource {
    /// The measured `T_ij` between steps `i < j` of one contact episode, or `None`.
    fn measure(&mut self, i: usize, j: usize) -> Option<TactileMeasurement>;

    /// The σ `[x, y, θ]` of that measurement, when the source knows it (the config's otherwise).
    fn sigma(&self, _i: usize, _j: usize) -> Option<[f64; 3]> {
        None
    }
}

impl<T: TactileSource + ?Sized> TactileSource for Box<T> {
    fn measure(&mut self, i: usize, j: usize) -> Option<TactileMeasurement> {
        (**self).measure(i, j)
    }
    fn sigma(&self, i: usize, j: usize) -> Option<[f64; 3]> {
        (**self).sigma(i, j)
    }
}

/// A source whose measurements get a σ per contact class of step i (e.g. a model's validation
/// error per class).
pub struct ClassSigma<S> {
    /// The measurements.
    pub inner: S,
    /// Contact class index per step.
    pub class_of_step: Vec<usize>,
    /// σ per class index (`None`: the config's).
    pub sigma_by_class: Vec<Option<[f64; 3]>>,
}

impl<S: TactileSource> TactileSource for ClassSigma<S> {
    fn measure(&mut self, i: usize, j: usize) -> Option<TactileMeasurement> {
        self.inner.measure(i, j)
    }
    fn sigma(&self, i: usize, j: usize) -> Option<[f64; 3]> {
        let c = *self.class_of_step.get(i)?;
        self.sigma_by_class
            .get(c)
            .copied()
            .flatten()
            .or_else(|| self.inner.sigma(i, j))
    }
}

/// No tactile factors.
#[derive(Clone, Copy, Debug, Default)]
pub struct NoTactile;

impl TactileSource for NoTactile {
    fn measure(&mut self, _i: usize, _j: usize) -> Option<TactileMeasurement> {
        None
    }
}

/// The same measurement for every pair (the paper's `const` baseline: the mean training target).
#[derive(Clone, Copy, Debug)]
pub struct ConstTactile(pub TactileMeasurement);

impl TactileSource for ConstTactile {
    fn measure(&mut self, _i: usize, _j: usize) -> Option<TactileMeasurement> {
        Some(self.0)
    }
}

/// Exact measurements from the true sensor poses in the object frame `E_t = o_t⁻¹·e_t`
/// (the `oracle` mode).
#[derive(Clone, Debug)]
pub struct OracleTactile {
    /// `E_t` per step.
    pub sensor_in_object: Vec<Pose2>,
}

impl TactileSource for OracleTactile {
    fn measure(&mut self, i: usize, j: usize) -> Option<TactileMeasurement> {
        let (ei, ej) = (self.sensor_in_object.get(i)?, self.sensor_in_object.get(j)?);
        Some(TactileMeasurement::Full(ei.between(ej)))
    }
}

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
    /// Object poses of the steps already dropped (fixed lag), as last estimated.
    frozen: Vec<Pose2>,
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
        });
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
            shadow: None,
            disagreement: std::collections::VecDeque::new(),
            recent_tactile: std::collections::VecDeque::new(),
            flagged: false,
            last_physics: [0.0; 3],
        })
        .and_then(|mut tracker: Tracker| {
            if tracker.config.consistency.is_some() {
                let mut physics = tracker.config.clone();
                physics.consistency = None;
                let shadow = Tracker::new(physics, Arc::clone(&tracker.sdf), initial_object)?;
                tracker.shadow = Some(Box::new(shadow));
            }
            Ok(tracker)
        })
    }

    /// The physics-only estimate of the sensor's rotation relative to the object from step
    /// `i` to step `t` (consistency check).
    fn physics_relative_rotation(&self, i: usize, t: usize) -> Option<f64> {
        let shadow = self.shadow.as_deref()?;
        let theta = |k: Key| {
            shadow
                .isam
                .estimate(k)
                .and_then(|v| v.as_pose2().map(|p| p.theta))
        };
        let rel = |k: usize| Some(theta(sensor_key(k))? - theta(object_key(k))?);
        Some(rel(t)? - rel(i)?)
    }

    /// Whether the recent tactile factors can be removed and re-added: under a fixed lag only
    /// when no dropped step can be among their variables (the check's window of steps, each
    /// reaching `k_max` back, stays inside the lag).
    fn reweighting_is_safe(&self) -> bool {
        let window = self.config.consistency.map_or(0, |c| c.window);
        self.config
            .fixed_lag_steps
            .is_none_or(|lag| lag > self.config.tactile_k.1 + window)
    }

    /// σ multiplier of the tactile factors for this flag.
    fn tactile_inflation(&self, flagged: bool) -> f64 {
        match (flagged, self.config.consistency) {
            (true, Some(c)) => c.inflation,
            _ => 1.0,
        }
    }

    /// The tactile factor between steps `i` and `t` at its own σ, and as added now (σ ×
    /// `inflation`; `None`: left out).
    fn tactile_factor(
        &self,
        i: usize,
        t: usize,
        m: TactileMeasurement,
        sigma: [f64; 3],
        inflation: f64,
    ) -> Result<(TactileRelativeFactor, Option<TactileRelativeFactor>), GraphError> {
        let make = |noise: NoiseModel| -> Result<TactileRelativeFactor, GraphError> {
            Ok(
                TactileRelativeFactor::new(i, t, m, self.config.robust.apply(noise))?
                    .with_sigma(sigma),
            )
        };
        let own = tactile_noise(&m, sigma, 1.0)?.ok_or_else(|| {
            GraphError::InvalidNoise(format!("tactile σ {sigma:?} between steps {i} and {t}"))
        })?;
        let added = tactile_noise(&m, sigma, inflation)?.map(make).transpose()?;
        Ok((make(own)?, added))
    }

    /// Keeps this step's tactile factors (and the re-weighted recent ones) with their ids,
    /// for the consistency check's window.
    fn remember_tactile(
        &mut self,
        t: usize,
        ids: &[FactorId],
        first: usize,
        added: Vec<(TactileRelativeFactor, Option<TactileRelativeFactor>)>,
        readded: usize,
    ) {
        let Some(check) = self.config.consistency else {
            return;
        };
        let mut ids = ids[first..].iter().copied();
        let mut fresh = Vec::with_capacity(added.len());
        for (own, now) in added {
            match now {
                Some(f) => fresh.push((ids.next(), f)),
                None => fresh.push((None, own)),
            }
        }
        if readded > 0 {
            for (_, factors) in self.recent_tactile.iter_mut() {
                for (id, _) in factors.iter_mut() {
                    *id = ids.next();
                }
            }
        }
        if !fresh.is_empty() {
            self.recent_tactile.push_back((t, fresh));
        }
        while self
            .recent_tactile
            .front()
            .is_some_and(|(k, _)| k + check.window.max(1) <= t)
        {
            self.recent_tactile.pop_front();
        }
    }

    /// Records this step's disagreements; whether the stream is flagged now (as before until
    /// half a window of contact steps has been compared).
    fn flag_tactile(&mut self, disagreements: &mut [f64]) -> bool {
        let Some(check) = self.config.consistency else {
            return false;
        };
        if disagreements.is_empty() {
            return self.flagged;
        }
        disagreements.sort_by(f64::total_cmp);
        self.disagreement
            .push_back(disagreements[disagreements.len() / 2]);
        while self.disagreement.len() > check.window.max(1) {
            self.disagreement.pop_front();
        }
        if self.disagreement.len() * 2 < check.window {
            return self.flagged;
        }
        let mut recent: Vec<f64> = self.disagreement.iter().copied().collect();
        recent.sort_by(f64::total_cmp);
        recent[recent.len() / 2] > check.threshold
    }

    /// Fixed lag: once `2 · lag` steps are held, drops the oldest `lag` of them at once
    /// (conditioning the factors that reach them on their estimates), keeping those estimates.
    /// A drop re-eliminates the window up to the newest step whatever its size (the tactile
    /// factors tie each step to 30 later ones), so it is done in blocks: its cost lands on one
    /// step in `lag`, and the solver holds `lag` to `2 · lag` steps.
    fn slide_window(&mut self) -> Result<(), GraphError> {
        let Some(lag) = self.config.fixed_lag_steps else {
            return Ok(());
        };
        let block = lag.max(1);
        let first = self.frozen.len();
        if self.t < first + lag + block {
            return Ok(());
        }
        let mut keys = Vec::with_capacity(2 * block);
        for k in first..first + block {
            let pose = self
                .isam
                .estimate(object_key(k))
                .and_then(|v| v.as_pose2().copied())
                .unwrap_or(Pose2::identity());
            self.frozen.push(pose);
            keys.extend([object_key(k), sensor_key(k)]);
            if self.config.physics.is_some() && self.config.probe.is_some() {
                keys.push(physics_key(k));
            }
        }
        // Conditioning, not marginalisation: a marginal would be dense over the tactile window.
        self.isam.condition(&keys)?;
        Ok(())
    }

    /// The object pose of step `k` as held now (dropped steps: as last estimated).
    pub fn object_estimate(&self, k: usize) -> Option<Pose2> {
        self.frozen.get(k).copied().or_else(|| {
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

    /// The sensor pose to use at this step and its prior σ: the measurement, or the gate's
    /// prediction when the measurement is implausible (then `true`).
    fn gated_sensor(&mut self, frame: &TrackerFrame) -> (Pose2, [f64; 3], bool) {
        let ee = self.config.sigmas.ee_prior;
        let (Some(gate), Some(predicted)) = (&self.config.gate, self.gate.predict(frame.time))
        else {
            self.gate.accept(frame.time, frame.sensor);
            return (frame.sensor, ee, false);
        };
        let dt = frame.time - self.gate.accepted.last().map_or(frame.time, |a| a.0);
        if gate.admits(&predicted, &frame.sensor, dt) {
            self.gate.accept(frame.time, frame.sensor);
            return (frame.sensor, ee, false);
        }
        let agrees = self
            .gate
            .rejected
            .last()
            .is_none_or(|(t, p)| gate.admits(p, &frame.sensor, frame.time - t));
        if !agrees {
            self.gate.rejected.clear();
        }
        self.gate.rejected.push((frame.time, frame.sensor));
        if self.gate.rejected.len() >= gate.recovery_frames.max(1) {
            // Consistent for long enough: the robot is really there.
            self.gate.accepted.clear();
            self.gate.accept(frame.time, frame.sensor);
            return (frame.sensor, ee, false);
        }
        let scale = gate.predicted_sigma_factor * (self.rejected_run + 1) as f64;
        (predicted, ee.map(|s| s * scale), true)
    }

    /// Whether a tactile measurement between steps `i` and `t` is a gross outlier against the
    /// current estimate of step `i` and the prediction of step `t`.
    fn tactile_outlier(
        &self,
        i: usize,
        sensor_t: &Pose2,
        m: &TactileMeasurement,
        sigma: &[f64; 3],
    ) -> bool {
        let Some(gate) = &self.config.gate else {
            return false;
        };
        let pose = |k| self.isam.estimate(k).and_then(|v| v.as_pose2().copied());
        let (Some(oi), Some(ei)) = (pose(object_key(i)), pose(sensor_key(i))) else {
            return false;
        };
        let predicted = oi.between(&ei).between(&self.last_object.between(sensor_t));
        let bound = |c: usize| (gate.tactile_sigmas * sigma[c]).max(gate.tactile_floor[c]);
        let off_th =
            |theta: f64| touchtrack_geometry::wrap_angle(theta - predicted.theta).abs() > bound(2);
        match m {
            TactileMeasurement::Rotation(th) => !th.is_finite() || off_th(*th),
            TactileMeasurement::Full(p) => {
                !p.is_finite()
                    || off_th(p.theta)
                    || (p.x - predicted.x).abs() > bound(0)
                    || (p.y - predicted.y).abs() > bound(1)
            }
        }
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
                    .or_else(|| result.values.pose2(object_key(k)))
                    .unwrap_or(Pose2::identity())
            })
            .collect())
    }

    /// The physics variable of step `t` (at `time`), tied to the last one by the random walk
    /// (or, at the first step, to the configured physics by the prior).
    fn add_physics_variable(
        &mut self,
        g: &mut FactorGraph,
        v: &mut Values,
        t: usize,
        time: f64,
    ) -> Result<(), GraphError> {
        let Some(physics) = self.config.physics.filter(|_| self.config.probe.is_some()) else {
            return Ok(());
        };
        let vector = |x: [f64; 3]| Variable::Vector(touchtrack_graph::Vector::from_vec(x.to_vec()));
        v.insert(physics_key(t), vector(self.last_physics));
        if t == 0 {
            let [c, s] = [physics.centre_sigma, physics.log_c_sigma];
            g.add(PriorFactor::new(
                physics_key(0),
                vector([0.0; 3]),
                NoiseModel::diagonal(&[c, c, s])?,
            )?);
            return Ok(());
        }
        let dt = self.last_time.map_or(0.0, |last| (time - last).max(0.0));
        // A floor keeps two samples at one time from pinning the walk.
        let sigma = physics
            .walk_per_sqrt_second
            .map(|w| (w * dt.sqrt()).max(w * 1e-3));
        g.add(VectorBetweenFactor::new(
            physics_key(t - 1),
            physics_key(t),
            vec![0.0; 3],
            NoiseModel::diagonal(&sigma)?,
        )?);
        Ok(())
    }

    /// The quasi-static factor between steps `t − 1` and `t` (at `time`), for the pusher the
    /// config names.
    fn add_pushing_factor(
        &self,
        g: &mut FactorGraph,
        t: usize,
        time: f64,
        force: Option<Vector2>,
    ) -> Result<(), GraphError> {
        let s = &self.config.sigmas;
        let sigma = match (s.quasi_static_per_second, self.last_time) {
            (Some(per_second), Some(last)) => per_second * (time - last),
            _ => s.quasi_static,
        };
        let robust = self.config.robust;
        let noise = robust.apply(if s.quasi_static_axes == [1.0; 3] {
            NoiseModel::isotropic(3, sigma)?
        } else {
            NoiseModel::diagonal(&s.quasi_static_axes.map(|a| a * sigma))?
        });
        let c2 = self.config.c_squared;
        let keys = [
            object_key(t - 1),
            object_key(t),
            sensor_key(t - 1),
            sensor_key(t),
        ];
        let sdf = Arc::clone(&self.sdf);
        match (self.config.probe, self.config.gel_friction) {
            (None, None) => g.add(QuasiStaticFactor::new(t, c2, noise)?),
            (None, Some(mu)) => g.add(
                ProbePushFactor::new(keys, c2, ContactModel::Sliding, sdf, noise)?
                    .with_friction(mu),
            ),
            (Some(probe), _) => {
                let f = ProbePushFactor::new(keys, c2, probe.contact, sdf, noise)?
                    .with_force(force)
                    .with_friction(probe.friction)
                    .with_centre(Vector2::from(probe.centre));
                g.add(match self.config.physics {
                    Some(_) => f.with_physics(physics_key(t)),
                    None => f,
                })
            }
        };
        if let (Some(probe), Some(f)) = (self.config.probe, force) {
            if let Some(sigma) = probe.force_direction_sigma {
                g.add(
                    ContactForceFactor::new(
                        [object_key(t), sensor_key(t)],
                        f,
                        Arc::clone(&self.sdf),
                        robust.apply(NoiseModel::isotropic(1, sigma)?),
                    )?
                    .with_dead_zone(probe.friction_cone),
                );
            }
        }
        Ok(())
    }

    /// Adds one frame; returns the estimate of the current object pose.
    pub fn step(
        &mut self,
        frame: &TrackerFrame,
        tactile: &mut dyn TactileSource,
    ) -> Result<StepResult, GraphError> {
        self.step_with_force(frame, tactile, None)
    }

    /// [`Tracker::step`] with the force measured on the object at this step (world frame,
    /// from a force/torque sensor at the pusher), for a probe with
    /// [`ContactModel::Measured`] physics.
    pub fn step_with_force(
        &mut self,
        frame: &TrackerFrame,
        tactile: &mut dyn TactileSource,
        force: Option<Vector2>,
    ) -> Result<StepResult, GraphError> {
        let entered = Instant::now();
        // 1. The frame is checked; a new episode starts the gate afresh.
        self.check_frame(frame)?;
        if frame.new_episode {
            self.gate.accepted.clear();
            self.gate.rejected.clear();
        }
        // 2. The consistency check's physics-only step (part of this step's cost).
        let shadow_seconds = match self.shadow.as_deref_mut() {
            Some(shadow) => {
                shadow
                    .step_with_force(frame, &mut NoTactile, force)?
                    .seconds
            }
            None => 0.0,
        };
        // 3. This step's variables and priors, and the motion since the last step.
        let t = self.t;
        let (sensor, sensor_sigma, rejected_sensor) = self.gated_sensor(frame);
        let (mut g, mut v) = (FactorGraph::new(), Values::new());
        self.add_step_variables(&mut g, &mut v, sensor, &sensor_sigma, frame.time)?;
        self.add_motion_factor(&mut g, frame, force)?;
        // 4. In contact: the SDF factor and the tactile factors, gated and checked.
        let mut touch = TouchFactors {
            flagged: self.flagged,
            ..Default::default()
        };
        if frame.contact {
            touch = self.add_contact_factors(&mut g, &sensor, tactile)?;
        }
        // 5. A changed flag puts the recent tactile factors back at the new weight.
        let (remove, readded) = self.reweight_tactile(touch.flagged)?;
        self.flagged = touch.flagged;
        let tactile_factors = touch.new.iter().filter(|(_, f)| f.is_some()).count();
        let first_tactile = g.len();
        for f in touch
            .new
            .iter()
            .filter_map(|(_, f)| f.as_ref())
            .chain(&readded)
        {
            g.add(f.clone());
        }
        // 6. The update.
        let start = Instant::now();
        let factors_seconds = ((start - entered).as_secs_f64() - shadow_seconds).max(0.0);
        let report = self.isam.update(&g, &v, &remove)?;
        let update_seconds = start.elapsed().as_secs_f64();
        self.remember_tactile(
            t,
            &report.factor_ids,
            first_tactile,
            touch.new,
            readded.len(),
        );
        // 7. The estimate read back, the window slid, the current marginal.
        let object = self.finish_step(frame, rejected_sensor)?;
        let seconds = start.elapsed().as_secs_f64() + shadow_seconds;
        let covariance = self.current_marginal(t);
        let finish = entered.elapsed().as_secs_f64() - factors_seconds - shadow_seconds;
        Ok(StepResult {
            covariance,
            object,
            seconds,
            factors: g.len(),
            relinearized: report.relinearized_variables,
            reeliminated: report.reeliminated_variables,
            rejected_sensor,
            rejected_tactile: touch.rejected,
            tactile_factors,
            tactile_flagged: touch.flagged,
            contact: frame.contact,
            update_profile: report.profile,
            stages: StepStages {
                factors: factors_seconds,
                shadow: shadow_seconds,
                update: update_seconds,
                finish: (finish - update_seconds).max(0.0),
            },
        })
    }

    /// Step 3: the step's object (at the last estimate) and sensor (at its gated measurement)
    /// variables, the sensor's prior, the first pose's prior and the physics variable.
    fn add_step_variables(
        &mut self,
        g: &mut FactorGraph,
        v: &mut Values,
        sensor: Pose2,
        sensor_sigma: &[f64; 3],
        time: f64,
    ) -> Result<(), GraphError> {
        let t = self.t;
        v.insert(object_key(t), self.last_object);
        v.insert(sensor_key(t), sensor);
        let noise = NoiseModel::diagonal(sensor_sigma)?;
        g.add(PriorFactor::new(sensor_key(t), sensor, noise)?);
        if t == 0 {
            let noise = NoiseModel::isotropic(3, self.config.sigmas.first_pose)?;
            g.add(PriorFactor::new(object_key(0), self.last_object, noise)?);
        }
        self.add_physics_variable(g, v, t, time)
    }

    /// Step 3: the motion since the last step — the pushing factor inside a contact episode,
    /// at rest out of contact and at an episode's first step — and the episode bookkeeping.
    fn add_motion_factor(
        &mut self,
        g: &mut FactorGraph,
        frame: &TrackerFrame,
        force: Option<Vector2>,
    ) -> Result<(), GraphError> {
        let t = self.t;
        let in_episode =
            frame.contact && t > 0 && self.episode_start.is_some() && !frame.new_episode;
        if frame.contact && (self.episode_start.is_none() || frame.new_episode) {
            self.episode_start = Some(t);
        }
        if !frame.contact {
            self.episode_start = None;
        }
        if t == 0 {
            return Ok(());
        }
        if in_episode {
            return self.add_pushing_factor(g, t, frame.time, force);
        }
        let noise = NoiseModel::isotropic(3, self.config.sigmas.at_rest)?;
        g.add(BetweenFactor::new(
            object_key(t - 1),
            object_key(t),
            Pose2::identity(),
            noise,
        )?);
        Ok(())
    }

    /// Step 4: the SDF factor, and the tactile measurements of this step's pairs within the
    /// episode — each against the gate, its rotation compared with the physics' — as factors
    /// at the weight the stream's flag gives.
    fn add_contact_factors(
        &mut self,
        g: &mut FactorGraph,
        sensor: &Pose2,
        tactile: &mut dyn TactileSource,
    ) -> Result<TouchFactors, GraphError> {
        let t = self.t;
        let sdf_noise = NoiseModel::isotropic(1, self.config.sigmas.sdf)?;
        g.add(SdfFactor::new(
            t,
            Arc::clone(&self.sdf),
            self.config.sdf_offset,
            self.config.robust.apply(sdf_noise),
        )?);
        let mut touch = TouchFactors {
            flagged: self.flagged,
            ..Default::default()
        };
        let Some(start) = self.episode_start else {
            return Ok(touch);
        };
        let (measured, mut disagreements) =
            self.tactile_measurements(start, sensor, tactile, &mut touch.rejected);
        touch.flagged = self.flag_tactile(&mut disagreements);
        let inflation = self.tactile_inflation(touch.flagged);
        for (i, m, sigma) in measured {
            touch
                .new
                .push(self.tactile_factor(i, t, m, sigma, inflation)?);
        }
        Ok(touch)
    }

    /// Step 4: this step's tactile measurements `(i, measurement, σ)` for `i` in the tactile
    /// window since `start`, the gate's outliers counted in `rejected` and left out, and
    /// each one's rotation disagreement with the physics.
    fn tactile_measurements(
        &mut self,
        start: usize,
        sensor: &Pose2,
        tactile: &mut dyn TactileSource,
        rejected: &mut usize,
    ) -> (Vec<PairMeasurement>, Vec<f64>) {
        let (t, s) = (self.t, &self.config.sigmas);
        let (kmin, kmax) = self.config.tactile_k;
        let mut measured = Vec::with_capacity(kmax - kmin);
        let mut disagreements = Vec::with_capacity(kmax - kmin);
        for k in kmin..kmax {
            if t < k || t - k < start {
                break;
            }
            let Some(m) = tactile.measure(t - k, t) else {
                continue;
            };
            let sigma = tactile
                .sigma(t - k, t)
                .unwrap_or(s.tactile)
                .map(|x| x * s.tactile_scale);
            let m = match m {
                TactileMeasurement::Full(p) if !self.config.full_tactile => {
                    TactileMeasurement::Rotation(p.theta)
                }
                m => m,
            };
            if self.tactile_outlier(t - k, sensor, &m, &sigma) {
                *rejected += 1;
                continue;
            }
            if let Some(phys) = self.physics_relative_rotation(t - k, t) {
                let theta = match m {
                    TactileMeasurement::Rotation(th) => th,
                    TactileMeasurement::Full(p) => p.theta,
                };
                disagreements.push(touchtrack_geometry::wrap_angle(theta - phys).abs());
            }
            measured.push((t - k, m, sigma));
        }
        (measured, disagreements)
    }

    /// Step 5: when the stream's flag changed (and re-weighting is safe), the recent tactile
    /// factors to remove and to add back at the new weight (none at an infinite inflation).
    fn reweight_tactile(
        &mut self,
        flagged: bool,
    ) -> Result<(Vec<FactorId>, Vec<TactileRelativeFactor>), GraphError> {
        let (mut remove, mut readded) = (Vec::new(), Vec::new());
        if flagged == self.flagged || !self.reweighting_is_safe() {
            return Ok((remove, readded));
        }
        let inflation = self.tactile_inflation(flagged);
        let robust = self.config.robust;
        for (_, factors) in self.recent_tactile.iter_mut() {
            for (id, f) in factors.iter_mut() {
                remove.extend(id.take());
                let Some(noise) = tactile_noise(&f.measured(), f.sigma(), inflation)? else {
                    continue;
                };
                let (i, j) = f.steps();
                *f = TactileRelativeFactor::new(i, j, f.measured(), robust.apply(noise))?
                    .with_sigma(f.sigma());
                readded.push(f.clone());
            }
        }
        Ok((remove, readded))
    }

    /// Step 7: the marginal covariance of step `t`'s object pose, calibrated (from the Bayes
    /// tree's root; `None` when the pose is not in it).
    fn current_marginal(&self, t: usize) -> Option<[[f64; 3]; 3]> {
        self.isam
            .root_marginal_covariance(object_key(t))
            .filter(|m| m.nrows() == 3 && m.ncols() == 3)
            .map(|m| self.calibrated(&m))
    }

    /// Step 7: the object's (and physics') estimate read back, the step counted, the fixed
    /// lag's window slid. Returns the object's pose.
    fn finish_step(
        &mut self,
        frame: &TrackerFrame,
        rejected_sensor: bool,
    ) -> Result<Pose2, GraphError> {
        let t = self.t;
        let object = self
            .isam
            .estimate(object_key(t))
            .and_then(|x| x.as_pose2().copied())
            .unwrap_or(self.last_object);
        self.last_object = object;
        if let Some(p) = self
            .isam
            .estimate(physics_key(t))
            .and_then(|x| x.as_vector().cloned())
            .filter(|p| p.len() == 3)
        {
            self.last_physics = [p[0], p[1], p[2]];
        }
        self.last_time = Some(frame.time);
        self.rejected_run = match rejected_sensor {
            true => self.rejected_run + 1,
            false => 0,
        };
        self.t += 1;
        self.slide_window()?;
        Ok(object)
    }
}

/// A tactile measurement of the pair `(i, this step)` and its σ.
type PairMeasurement = (usize, TactileMeasurement, [f64; 3]);

/// The contact factors of one step: the new tactile factors (each at its own σ and as added
/// now), how many measurements the gate rejected, and the stream's flag.
#[derive(Default)]
struct TouchFactors {
    new: Vec<(TactileRelativeFactor, Option<TactileRelativeFactor>)>,
    rejected: usize,
    flagged: bool,
}

/// Per-step errors of an estimate against the truth.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TrajectoryError {
    /// RMSE of the Euclidean translation error (m).
    pub trans_euclidean: f64,
    /// The paper's per-axis translation RMSE, sqrt(mean of dx² and dy² pooled) (m).
    pub trans_per_axis: f64,
    /// RMSE of the wrapped rotation error (rad).
    pub rot: f64,
}

/// RMSE of `est` against `truth` over their common length.
pub fn trajectory_error(est: &[Pose2], truth: &[Pose2]) -> TrajectoryError {
    let n = est.len().min(truth.len());
    if n == 0 {
        return TrajectoryError::default();
    }
    let (mut st, mut sr) = (0.0, 0.0);
    for (e, t) in est.iter().zip(truth) {
        st += (e.x - t.x).powi(2) + (e.y - t.y).powi(2);
        sr += touchtrack_geometry::wrap_angle(e.theta - t.theta).powi(2);
    }
    let n = n as f64;
    TrajectoryError {
        trans_euclidean: (st / n).sqrt(),
        trans_per_axis: (st / (2.0 * n)).sqrt(),
        rot: (sr / n).sqrt(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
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
}
