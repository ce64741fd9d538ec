//! Tracking a recorded push against its motion capture.
//!
//! [`track_log`] brings a [`PushLog`]'s streams onto the tip clock ([`timeline`]), decides
//! contact ([`contact`]), runs the online [`Tracker`] with a round probe at the log's own rate
//! (quasi-static σ per second, so the factors weigh the same at 250 Hz as at 30 Hz), and
//! scores the causal and smoothed estimates and two baselines ([`baselines`]) against the
//! motion capture on the steps that have it.

pub mod baselines;
pub mod contact;
pub mod timeline;

use crate::probe::ContactModel;
use crate::tracker::{NoTactile, RobustLoss, RoundProbe, Tracker, TrackerConfig, TrackerFrame};
use crate::{SupportLimitSurface, TrackError};
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use touchtrack_data::PushLog;
use touchtrack_geometry::{wrap_angle, Matrix3, ObjectOutline, Pose2, Vector2};

pub use contact::{
    contact_counts, precision_recall, BiasDrift, ContactCounts, ContactSignal, ForceContact,
};
pub use timeline::{resample, Timeline};

/// How to track a log.
#[derive(Clone, Debug)]
pub struct LogTrackOptions {
    /// The object (from the command line or the log).
    pub outline: ObjectOutline,
    /// Probe radius (m).
    pub probe_radius: f64,
    /// Where contact comes from.
    pub contact: ContactSignal,
    /// Contact from force.
    pub force: ForceContact,
    /// The pushing physics the estimator assumes ([`ContactModel::Measured`] falls back to
    /// frictionless on logs without force, and on steps whose force is below the contact
    /// threshold).
    pub contact_model: ContactModel,
    /// The initial object pose (`None`: the first motion-capture pose; tracking starts there).
    pub initial_pose: Option<Pose2>,
    /// σ of the SDF factor (m).
    pub sdf_sigma: f64,
    /// σ of the contact-force direction factor (rad; `None`: none), where force is measured.
    pub force_direction_sigma: Option<f64>,
    /// Friction-cone half-angle of that factor (rad; 0: the force along the normal).
    pub friction_cone: f64,
    /// Coulomb μ of that factor: the force leans `atan μ` towards the probe's slip while it
    /// slides (0: along the normal).
    pub force_friction: f64,
    /// σ of `ln μ`'s prior about `force_friction` when μ is estimated with the poses per log
    /// (0: fixed).
    pub force_friction_log_sigma: f64,
    /// σ of the quasi-static residual per second (m/s).
    pub quasi_static_per_second: f64,
    /// Geometric contact: the probe pushes at step `t` when, moved to its new pose, it would
    /// be closer than this to the object held at its previous estimate (m; 0: it would
    /// penetrate). A probe merely near the surface is not pushing: counting it would let the
    /// SDF factor drag the estimate along with a probe that has slid off.
    pub geometry_tolerance: f64,
    /// Pusher–object friction μ of [`ContactModel::Sliding`].
    pub friction: f64,
    /// Robust loss on the pushing, SDF and force-direction factors.
    pub robust: RobustLoss,
    /// Incremental solver: relinearise a variable whose update exceeds this.
    pub relinearize_threshold: f64,
    /// The centre of friction in the log's object frame (m; `None`: the centroid, where a
    /// uniform pressure puts it).
    pub centre_of_friction: Option<Vector2>,
    /// The limit surface's c (m; `None`: from the shape under uniform pressure).
    pub limit_surface_c: Option<f64>,
    /// Estimate the centre of friction and c with the poses, from the ones above
    /// ([`crate::tracker::PhysicsEstimate`]).
    pub estimate_limit_surface: bool,
    /// The limit surface's shape: exact for a uniform pressure, or its ellipsoid.
    pub limit_surface_shape: LimitSurfaceShape,
    /// Fitted multipliers of the estimator's weights and physics (`touchtrack fit`); the
    /// open-loop baseline keeps the defaults, so it does not move with the estimator.
    pub params: touchtrack_data::TrackerParams,
}

impl LogTrackOptions {
    /// Defaults for `outline` pushed by a probe of `probe_radius`: the measured force's
    /// direction drives the limit surface where a force sensor is there (frictionless
    /// contact, no friction known, where it is not), and is evidence of the surface normal;
    /// the exact limit surface of a uniform pressure, its centre of friction and c estimated
    /// with the poses from the centroid and the shape's c; contact from the log's signals.
    /// The σ's and the physics were chosen on simulated validation pushes (seeds 100–111,
    /// 200–211 and 300–311, realistic and hard worlds), never on the pushes the tests score.
    pub fn new(outline: ObjectOutline, probe_radius: f64) -> Self {
        LogTrackOptions {
            outline,
            probe_radius,
            contact: ContactSignal::Auto,
            force: ForceContact::default(),
            contact_model: ContactModel::Measured,
            initial_pose: None,
            sdf_sigma: DEFAULT_SDF_SIGMA,
            force_direction_sigma: Some(DEFAULT_FORCE_DIRECTION_SIGMA),
            friction_cone: 0.0,
            force_friction: DEFAULT_FORCE_FRICTION,
            force_friction_log_sigma: DEFAULT_FORCE_FRICTION_LOG_SIGMA,
            quasi_static_per_second: DEFAULT_QS_PER_SECOND,
            geometry_tolerance: 0.0,
            friction: DEFAULT_PROBE_FRICTION,
            robust: RobustLoss::None,
            relinearize_threshold: TrackerConfig::new(1.0).relinearize_threshold,
            params: touchtrack_data::TrackerParams::default(),
            centre_of_friction: None,
            limit_surface_c: None,
            estimate_limit_surface: true,
            limit_surface_shape: LimitSurfaceShape::Exact,
        }
    }
}

/// The shape of the limit surface a probe's pushing factors assume (the sliding contact's
/// motion cone is always the ellipsoid's).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LimitSurfaceShape {
    /// The exact surface of a uniform pressure over the footprint
    /// ([`SupportLimitSurface::uniform`] on a grid of [`SUPPORT_GRID_CELLS`]²): chosen on
    /// validation pushes, where it cut the rotation error against the rollout by about 30%
    /// (docs/results.md, *The exact limit surface*).
    #[default]
    Exact,
    /// The ellipsoid of the same c (the paper's).
    Ellipsoid,
}

impl LimitSurfaceShape {
    /// Whether the pushing factors of `model` move on the exact surface (the sliding
    /// contact's motion cone is the ellipsoid's whatever the shape).
    pub fn applies_to(self, model: ContactModel) -> bool {
        self == LimitSurfaceShape::Exact && model != ContactModel::Sliding
    }
}

/// Grid cells per side of the exact limit surface's supports: 8–16 measured alike on
/// validation pushes; 12 puts 70–144 supports inside the objects measured.
pub const SUPPORT_GRID_CELLS: usize = 12;

/// σ of the SDF factor for a rigid probe (m).
pub const DEFAULT_SDF_SIGMA: f64 = 1e-3;
/// σ of the contact-force direction (rad): the force leaves the normal by up to the friction
/// angle (μ 0.1–0.3 for a steel probe on plastic), so μ 0.2's angle. On the exact limit
/// surface 0.15–0.25 beat 0.1 on three validation seed sets (smoothed beats the rollout 0.79
/// → 0.84, median error 4.78 → 4.26 mm, at twice the pushes ending above 1.1× causal:
/// docs/results.md, *The force direction's σ, again*); on the ellipsoid 0.1 had measured best.
pub const DEFAULT_FORCE_DIRECTION_SIGMA: f64 = 0.2;
/// Coulomb μ of the contact-force factor's slip-signed lean: on three validation seed sets
/// 0.05 and 0.1 beat none (0.1 best with [`crate::SLIP_FRACTION`] 0.3: smoothed beats the
/// rollout 0.842 → 0.868, median 4.26 → 3.77 mm, pushes above 1.1× causal 28 → 24 of 432), 0.2
/// was worse than none; `fit --logs` fits it (θ's μ).
pub const DEFAULT_FORCE_FRICTION: f64 = 0.1;

/// σ of `ln μ` about [`DEFAULT_FORCE_FRICTION`] when the contact force's μ is estimated per
/// log (0: fixed). Fixed by default: on the three validation seed sets 0.15, 0.3 and 1.0 moved
/// nothing beyond the sets' spread and tripled the p99 step — the lean is confounded with the
/// normal's direction, which on a disc nothing else fixes (docs/results.md).
pub const DEFAULT_FORCE_FRICTION_LOG_SIGMA: f64 = 0.0;
/// Pusher–object friction μ of the sliding contact when none is given: a steel or plastic
/// probe on a metal or plastic block is μ 0.1–0.3; the middle of that range.
pub const DEFAULT_PROBE_FRICTION: f64 = 0.2;
/// Quasi-static σ per second (m/s): the paper's 1e-3 per 30 Hz step.
pub const DEFAULT_QS_PER_SECOND: f64 = 0.03;

/// Errors of one trajectory against the motion capture.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LogMetrics {
    /// Euclidean translation RMSE (mm).
    pub trans_rmse_mm: f64,
    /// Rotation RMSE (degrees).
    pub rot_rmse_deg: f64,
    /// Translation error at the last scored step (mm).
    pub final_trans_mm: f64,
    /// Rotation error at the last scored step (degrees).
    pub final_rot_deg: f64,
}

/// The trajectories a run produces.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LogMethod {
    /// The estimator's online estimate at each step.
    Causal,
    /// The estimator's smoothed trajectory at the end.
    Smoothed,
    /// Quasi-static rollout, open loop.
    OpenLoop,
    /// The object glued to the probe.
    Glued,
}

impl LogMethod {
    /// Every method, estimator first.
    pub const ALL: [LogMethod; 4] = [
        LogMethod::Causal,
        LogMethod::Smoothed,
        LogMethod::OpenLoop,
        LogMethod::Glued,
    ];

    /// Its name in reports.
    pub fn name(self) -> &'static str {
        match self {
            LogMethod::Causal => "causal",
            LogMethod::Smoothed => "smoothed",
            LogMethod::OpenLoop => "open-loop",
            LogMethod::Glued => "glued",
        }
    }
}

/// One tracked log.
#[derive(Clone, Debug)]
pub struct LogRun {
    /// The streams on one timeline.
    pub timeline: Timeline,
    /// Contact per step.
    pub contact: Vec<bool>,
    /// How contact was decided, in words.
    pub contact_source: String,
    /// The physics the estimator used, in words.
    pub physics: String,
    /// Trajectory per method (object frame of the log), in [`LogMethod::ALL`]'s order.
    pub trajectories: Vec<Vec<Pose2>>,
    /// Scores per method, same order.
    pub metrics: Vec<LogMetrics>,
    /// Steps with ground truth.
    pub scored_steps: usize,
    /// Median update time per step (ms).
    pub median_update_ms: f64,
    /// 99th percentile of the update time per step (ms).
    pub p99_update_ms: f64,
    /// Tip rate (Hz).
    pub rate_hz: f64,
    /// The initial pose used.
    pub initial: Pose2,
    /// Each smoothed pose's marginal covariance in its tangent space `[x, y, θ]` (the log's
    /// object frame), from the Bayes tree after the last step.
    pub smoothed_covariance: Vec<Option<Matrix3>>,
    /// The estimated limit surface at the end (`--limit-surface estimated`): the centre of
    /// friction in the log's object frame (m) and c (m).
    pub limit_surface: Option<([f64; 2], f64)>,
    /// The contact force's friction μ as estimated at the end (`force_friction_log_sigma`
    /// above 0).
    pub force_friction: Option<f64>,
    /// Whether the object's rotation can be told at all (not a disc, which looks and pushes
    /// the same at every angle): `fit`'s loss scores it only then.
    pub rotation_observable: bool,
}

/// Whether pushing and touching `outline` can tell its rotation (every outline but a disc).
pub fn rotation_observable(outline: &ObjectOutline) -> bool {
    !matches!(
        outline.base(),
        touchtrack_geometry::OutlineBase::Shape(touchtrack_geometry::Shape::Disc { .. })
    )
}

fn invalid(log: &PushLog, problem: String) -> TrackError {
    TrackError::Invalid(format!("{}: {problem}", log.path.display()))
}

/// Tracks `log` with `opts`.
pub fn track_log(log: &PushLog, opts: &LogTrackOptions) -> Result<LogRun, TrackError> {
    track_log_tracker(log, opts).map(|(run, _, _)| run)
}

/// [`track_log`], and the log's loss on its motion capture differentiated with respect to
/// θ's noise multipliers ([`crate::params::scored_sensitivity`], the converged graph of the run).
pub fn log_sensitivity(
    log: &PushLog,
    opts: &LogTrackOptions,
) -> Result<(LogRun, crate::params::NoiseSensitivity), TrackError> {
    let (run, tracker, from_centroid) = track_log_tracker(log, opts)?;
    let s = crate::params::scored_sensitivity(
        &tracker,
        &run.timeline.truth,
        from_centroid,
        run.rotation_observable,
    )
    .map_err(|e| invalid(log, format!("sensitivity: {e}")))?;
    Ok((run, s))
}

/// [`track_log`], the tracker after the last step and the pose taking its (centroid) estimates
/// to the log's object frame.
fn track_log_tracker(
    log: &PushLog,
    opts: &LogTrackOptions,
) -> Result<(LogRun, Tracker, Pose2), TrackError> {
    // 1. One timeline, from the first motion-capture pose (or the whole log with a given pose).
    let (timeline, initial) = timeline_and_start(log, opts)?;
    // 2. Work about the centroid (the centre of friction of a uniform pressure).
    let (outline, centroid) = opts.outline.centred();
    let to_centroid = Pose2::new(centroid[0], centroid[1], 0.0);
    let start = initial.compose(&to_centroid);
    // 3. Contact, and the force on the object where it is measured.
    let (flags, contact_source) = decide_contact(log, &timeline, opts)?;
    let forces = forces_on_object(&timeline, &opts.force, true);
    let model = match (opts.contact_model, &forces) {
        (ContactModel::Measured, None) => ContactModel::Frictionless,
        (m, _) => m,
    };
    let physics = describe_physics(model, &outline, forces.is_some(), opts);
    let forces = forces.unwrap_or_else(|| vec![None; timeline.times.len()]);
    // 4. The estimator, online.
    let probe = round_probe(opts, model, &centroid);
    let c = opts
        .limit_surface_c
        .unwrap_or_else(|| outline.limit_surface_ratio());
    let mut tracker = log_tracker(opts, &outline, probe, c, start)?;
    let online = run_online(
        &mut tracker,
        &timeline,
        &flags,
        &forces,
        &outline,
        opts,
        start,
    )?;
    // 5. A log the probe never touches, or whose motion capture misses the push, is refused.
    if !online.contact.iter().any(|c| *c) {
        return Err(invalid(
            log,
            format!("the probe never touches the object ({contact_source})"),
        ));
    }
    check_mocap_covers_push(log, &timeline, &online.contact)?;
    // 6. Baselines, and everything back in the log's object frame. Not refined further:
    //    converging harder (iSAM2 refinement, or batch Levenberg–Marquardt) made
    //    smoothed-over-causal worse on validation pushes, the gap is the model's.
    let smoothed = tracker.trajectory();
    let from_centroid = to_centroid.inverse();
    let smoothed_covariance = covariances_in_frame(&tracker, &from_centroid);
    let (open, glued) = baseline_rollouts(&outline, start, &timeline, opts, &online.contact);
    let trajectories: Vec<Vec<Pose2>> = [online.causal, smoothed, open, glued]
        .into_iter()
        .map(|t| t.iter().map(|p| p.compose(&from_centroid)).collect())
        .collect();
    let metrics = trajectories
        .iter()
        .map(|t| score(t, &timeline.truth))
        .collect();
    let period = timeline::median_period(&timeline.times);
    let limit_surface = opts.estimate_limit_surface.then(|| {
        let [dx, dy, s] = tracker.physics_estimate();
        let centre = centroid + Vector2::from(probe.centre) + Vector2::new(dx, dy);
        ([centre[0], centre[1]], c * s.exp())
    });
    let run = LogRun {
        scored_steps: timeline.truth.iter().flatten().count(),
        median_update_ms: crate::stats::quantile(&online.update_ms, 0.5),
        p99_update_ms: crate::stats::quantile(&online.update_ms, 0.99),
        rate_hz: if period > 0.0 { 1.0 / period } else { 0.0 },
        contact: online.contact,
        contact_source,
        physics,
        trajectories,
        metrics,
        timeline,
        initial,
        smoothed_covariance,
        limit_surface,
        force_friction: tracker.force_friction_estimate(),
        rotation_observable: rotation_observable(&opts.outline),
    };
    Ok((run, tracker, from_centroid))
}

/// The probe as the options describe it, its centre of friction (if given) about the
/// outline's centroid.
fn round_probe(opts: &LogTrackOptions, contact: ContactModel, centroid: &Vector2) -> RoundProbe {
    RoundProbe {
        radius: opts.probe_radius,
        contact,
        force_direction_sigma: opts.force_direction_sigma,
        friction_cone: opts.friction_cone,
        force_friction: opts.force_friction,
        force_friction_log_sigma: opts.force_friction_log_sigma,
        friction: opts.friction,
        centre: opts
            .centre_of_friction
            .map_or([0.0; 2], |c| [c[0] - centroid[0], c[1] - centroid[1]]),
    }
}

/// The baselines from `start`: the open-loop rollout — the strongest there is: the measured
/// force's direction where there is one, its bias as first defined (held at the first
/// rest's), whatever the estimator does — and the object glued to the probe.
fn baseline_rollouts(
    outline: &ObjectOutline,
    start: Pose2,
    timeline: &Timeline,
    opts: &LogTrackOptions,
    contact: &[bool],
) -> (Vec<Pose2>, Vec<Pose2>) {
    let forces = forces_on_object(timeline, &opts.force, false)
        .unwrap_or_else(|| vec![None; timeline.times.len()]);
    let open = baselines::open_loop(
        outline,
        outline.limit_surface_ratio().powi(2),
        ContactModel::Measured,
        start,
        &timeline.tip,
        contact,
        &forces,
    );
    (open, baselines::glued(start, &timeline.tip, contact))
}

/// The log's streams on one timeline from the first motion-capture pose (the whole log with
/// a given initial pose), and the initial pose: given, else the motion capture at rest.
fn timeline_and_start(
    log: &PushLog,
    opts: &LogTrackOptions,
) -> Result<(Timeline, Pose2), TrackError> {
    let from = match opts.initial_pose {
        Some(_) => f64::NEG_INFINITY,
        None => log.object_pose[0].0,
    };
    let timeline = resample(log, from);
    let initial = match (opts.initial_pose, timeline.truth.first()) {
        (Some(p), _) => p,
        (None, Some(Some(p))) => resting_start_pose(log, &timeline).unwrap_or(*p),
        _ => {
            return Err(invalid(
                log,
                "stream \"tip_pose\" has no row after the first \"object_pose\" row".into(),
            ))
        }
    };
    Ok((timeline, initial))
}

/// The physics the estimator assumes, in words (for the report).
fn describe_physics(
    model: ContactModel,
    outline: &ObjectOutline,
    measured_force: bool,
    opts: &LogTrackOptions,
) -> String {
    // The σ and μ the factors use: the options' times θ's multipliers.
    let theta = &opts.params;
    let surface = match opts.limit_surface_shape.applies_to(model) {
        true => "exact",
        false => "ellipsoidal",
    };
    format!(
        "quasi-static pushing, {} contact, {surface} limit surface of a uniform pressure, c = {:.2} mm from the shape{}; {}",
        match model {
            ContactModel::Sliding => format!("sliding (μ {:.2})", opts.friction * theta.friction),
            m => m.name().to_string(),
        },
        outline.limit_surface_ratio() * 1e3,
        if opts.estimate_limit_surface {
            " (centre of friction and c estimated from there)"
        } else {
            ""
        },
        match (measured_force, opts.force_direction_sigma) {
            (true, Some(s)) if opts.force_friction > 0.0 => format!(
                "force direction along the normal leaning atan μ with the probe's slip, σ {:.2} rad, μ {:.2}{}",
                s * theta.force_direction,
                opts.force_friction * theta.friction,
                match opts.force_friction_log_sigma > 0.0 {
                    true => " estimated from there",
                    false => "",
                }
            ),
            (true, Some(s)) => format!(
                "force direction along the normal, σ {:.2} rad",
                s * theta.force_direction
            ),
            _ => "no force direction (no usable force stream)".into(),
        }
    )
}

/// The online tracker of a log: a round probe on `outline` (centred) with the options' σ's,
/// physics and fitted θ, starting at `start`.
fn log_tracker(
    opts: &LogTrackOptions,
    outline: &ObjectOutline,
    probe: RoundProbe,
    c: f64,
    start: Pose2,
) -> Result<Tracker, TrackError> {
    let mut config = TrackerConfig::for_probe(c, probe);
    config.sigmas.sdf = opts.sdf_sigma;
    config.sigmas.quasi_static_per_second = Some(opts.quasi_static_per_second);
    config.robust = opts.robust;
    if opts.estimate_limit_surface {
        let h = outline.half_extents();
        config.physics = Some(crate::tracker::PhysicsEstimate::for_extent(h[0].max(h[1])));
    }
    if opts.limit_surface_shape.applies_to(probe.contact) {
        config.limit_surface = SupportLimitSurface::uniform(outline, SUPPORT_GRID_CELLS);
    }
    config.relinearize_threshold = opts.relinearize_threshold;
    crate::params::apply(&opts.params, &mut config);
    Ok(Tracker::new(config, Arc::new(outline.clone()), start)?)
}

/// What the online pass over a log gives, per step.
struct Online {
    causal: Vec<Pose2>,
    contact: Vec<bool>,
    update_ms: Vec<f64>,
}

/// Steps `tracker` through the timeline: contact decided per step from `flags` and the
/// probe's distance to (and speed into) the object held at its previous estimate.
fn run_online(
    tracker: &mut Tracker,
    timeline: &Timeline,
    flags: &ContactFlags,
    forces: &[Option<Vector2>],
    outline: &ObjectOutline,
    opts: &LogTrackOptions,
    start: Pose2,
) -> Result<Online, TrackError> {
    let n = timeline.times.len();
    let mut out = Online {
        causal: Vec::with_capacity(n),
        contact: Vec::with_capacity(n),
        update_ms: Vec::with_capacity(n),
    };
    for (k, (&time, tip)) in timeline.times.iter().zip(&timeline.tip).enumerate() {
        let last = out.causal.last().copied().unwrap_or(start);
        let local = last.transform_to(&tip.translation());
        let (distance, outward) = outline.sdf_with_gradient(&local);
        let gap = distance - opts.probe_radius;
        let inward = match (k, timeline.tip.get(k.wrapping_sub(1))) {
            (1.., Some(prev)) if time > timeline.times[k - 1] => {
                let v = (tip.translation() - prev.translation()) / (time - timeline.times[k - 1]);
                -(last.rotation() * outward).dot(&v)
            }
            _ => 0.0,
        };
        let was = out.contact.last().copied().unwrap_or(false);
        let touching = flags.at(k, gap, inward, was, opts);
        let frame = TrackerFrame {
            sensor: *tip,
            contact: touching,
            time,
            new_episode: false,
        };
        let step = tracker.step_with_force(&frame, &mut NoTactile, forces[k])?;
        out.causal.push(step.object);
        out.contact.push(touching);
        out.update_ms.push(step.seconds * 1e3);
    }
    Ok(out)
}

/// Each smoothed pose's marginal covariance moved into the frame `to` (the log's object
/// frame): `o ∘ T` perturbed in `o`'s tangent is `(o ∘ T) ∘ exp(Ad(T⁻¹) δ)`.
fn covariances_in_frame(tracker: &Tracker, to: &Pose2) -> Vec<Option<Matrix3>> {
    let ad = to.adjoint();
    tracker
        .smoothed_covariances()
        .into_iter()
        .map(|c| {
            c.map(|c| {
                let m = Matrix3::from_fn(|r, k| c[r][k]);
                ad * m * ad.transpose()
            })
        })
        .collect()
}

/// A force above the on-threshold is a contact only where the probe is within this of the
/// estimated object (m): a spike while the probe is in free air is not.
pub const FORCE_GATE_M: f64 = 0.02;
/// A force above the lower (near) threshold is a contact where the probe is within this of
/// the estimated surface (m).
pub const NEAR_GATE_M: f64 = 0.005;

/// A contact holds on a weak force (above [`HOLD_SIGMAS`] noise σ) while the probe stays
/// within this of the estimated surface (m) and keeps moving into it ([`HOLD_SPEED_M_S`]):
/// a probe moving into an object it touches pushes it, however weak the force reads.
pub const HOLD_GATE_M: f64 = 0.002;
/// The speed into the estimated surface (m/s) a held contact needs.
pub const HOLD_SPEED_M_S: f64 = 0.005;
/// The force, in noise σ, a held contact needs (noise alone exceeds it in 14% of samples).
pub const HOLD_SIGMAS: f64 = 2.0;

/// How each step's contact is decided.
enum ContactFlags {
    /// Given per step (the log's contact stream).
    Fixed(Vec<bool>),
    /// From force, confirmed by the probe's distance to the estimated object.
    Force {
        /// Above the on-threshold.
        strict: Vec<bool>,
        /// Above the lower threshold.
        near: Vec<bool>,
        /// The force in noise σ.
        sigmas: Vec<f64>,
    },
    /// From geometry alone (no force or contact stream).
    Geometry,
}

impl ContactFlags {
    /// Contact at step `k`, the probe `gap` from the estimated object, moving into it at
    /// `inward` m/s; `was`: in contact the step before.
    fn at(&self, k: usize, gap: f64, inward: f64, was: bool, opts: &LogTrackOptions) -> bool {
        match self {
            ContactFlags::Fixed(f) => f[k],
            ContactFlags::Force {
                strict,
                near,
                sigmas,
            } => {
                (strict[k] && gap <= FORCE_GATE_M)
                    || (near[k] && gap <= NEAR_GATE_M)
                    || (was
                        && gap <= HOLD_GATE_M
                        && inward > HOLD_SPEED_M_S
                        && sigmas[k] >= HOLD_SIGMAS)
            }
            ContactFlags::Geometry => gap <= opts.geometry_tolerance,
        }
    }
}

/// The contact flags and how they were decided.
fn decide_contact(
    log: &PushLog,
    timeline: &Timeline,
    opts: &LogTrackOptions,
) -> Result<(ContactFlags, String), TrackError> {
    let choice = match opts.contact {
        ContactSignal::Auto if timeline.recorded_contact.is_some() => ContactSignal::Recorded,
        ContactSignal::Auto if timeline.wrench.is_some() => ContactSignal::FilteredForce,
        ContactSignal::Auto => ContactSignal::Geometry,
        other => other,
    };
    match choice {
        ContactSignal::Recorded => {
            let flags = timeline.recorded_contact.clone().ok_or_else(|| {
                invalid(log, "has no \"contact\" stream (--contact recorded)".into())
            })?;
            Ok((
                ContactFlags::Fixed(flags),
                "contact from the log's \"contact\" stream".into(),
            ))
        }
        ContactSignal::Force | ContactSignal::FilteredForce => {
            let filtered = choice == ContactSignal::FilteredForce;
            let wrench = timeline.wrench.as_ref().ok_or_else(|| {
                invalid(log, "has no \"ft_wrench\" stream (--contact force)".into())
            })?;
            let detector = if filtered {
                ForceContact::filtered()
            } else {
                opts.force
            };
            let r = detector
                .detect(&timeline.times, &timeline.tip, wrench)
                .map_err(|e| invalid(log, format!("stream \"ft_wrench\": {e}")))?;
            if !filtered {
                let text = format!(
                    "contact from \"ft_wrench\": bias [{:.3}, {:.3}] N removed, on above {:.3} \
                     N, off below {:.3} N, at least {:.0} ms; peak {:.3} N",
                    r.bias[0],
                    r.bias[1],
                    r.on_n,
                    r.on_n * detector.off_fraction,
                    detector.min_duration_s * 1e3,
                    r.peak_n
                );
                return Ok((ContactFlags::Fixed(r.flags), text));
            }
            let text = format!(
                "contact from \"ft_wrench\" ({:.0} ms average, bias [{:.3}, {:.3}] N removed \
                 and followed out of contact): on above {:.3} N within {:.0} mm of the \
                 estimated object or {:.3} N within {:.0} mm, off below half that, at least {:.0} \
                 ms; peak {:.3} N",
                detector.smooth_s * 1e3,
                r.bias[0],
                r.bias[1],
                r.on_n,
                FORCE_GATE_M * 1e3,
                r.near_on_n,
                NEAR_GATE_M * 1e3,
                detector.min_duration_s * 1e3,
                r.peak_n
            );
            Ok((
                ContactFlags::Force {
                    strict: r.flags,
                    near: r.near_flags,
                    sigmas: r.sigmas,
                },
                text,
            ))
        }
        ContactSignal::Geometry | ContactSignal::Auto => Ok((
            ContactFlags::Geometry,
            format!(
                "contact from geometry: the probe would come within {:.1} mm of the object \
                 held at its previous estimate (no force or contact stream)",
                opts.geometry_tolerance * 1e3
            ),
        )),
    }
}

/// The force on the object per step (world, bias removed), where it clears the contact
/// threshold; `None` without a usable force stream. The sign is the data's: the force on the
/// object does positive work along the probe's motion, so a sensor reporting the reaction is
/// flipped.
fn forces_on_object(
    timeline: &Timeline,
    force: &ForceContact,
    remove_drift: bool,
) -> Option<Vec<Option<Vector2>>> {
    let wrench = timeline.wrench.as_ref()?;
    let r = force.detect(&timeline.times, &timeline.tip, wrench).ok()?;
    let drift = remove_drift
        .then(|| {
            BiasDrift::between_rests(
                &timeline.times,
                &timeline.tip,
                wrench,
                force.min_bias_samples,
            )
        })
        .flatten();
    let detrended = drift.map(|d| d.remove(&timeline.times, wrench));
    let wrench = detrended.as_ref().unwrap_or(wrench);
    // The raw samples against the raw threshold: the force factors and the open-loop baseline
    // stay as they were, whatever the contact detector does.
    let f: Vec<Vector2> = wrench
        .iter()
        .map(|w| Vector2::new(w[0] - r.raw_bias[0], w[1] - r.raw_bias[1]))
        .collect();
    let work: f64 = (1..f.len())
        .filter(|&k| f[k].norm() > r.raw_on_n)
        .map(|k| f[k].dot(&(timeline.tip[k].translation() - timeline.tip[k - 1].translation())))
        .sum();
    let sign = if work < 0.0 { -1.0 } else { 1.0 };
    Some(
        f.iter()
            .map(|f| (f.norm() > r.raw_on_n).then_some(f * sign))
            .collect(),
    )
}

/// The object's pose before the push, from every motion-capture row until the tip first
/// moves (the object rests there): the per-component median (the heading about the first
/// row's), so a glitching frame does not count. One row carries the motion capture's whole
/// noise (about 0.5 mm and 0.5° on a real rig) into every estimate; 30 rows at rest carry a
/// fifth of it. `None` without a row before the tip moves.
fn resting_start_pose(log: &PushLog, timeline: &Timeline) -> Option<Pose2> {
    let start = timeline.tip.first()?.translation();
    let moves = timeline
        .tip
        .iter()
        .position(|p| (p.translation() - start).norm() > 1e-3)
        .map_or(f64::INFINITY, |k| timeline.times[k]);
    let from = *timeline.times.first()?;
    let rows: Vec<Pose2> = log
        .object_pose
        .iter()
        .filter(|(t, _)| *t >= from && *t <= moves)
        .map(|(_, p)| *p)
        .collect();
    let first = *rows.first()?;
    let median = |f: &dyn Fn(&Pose2) -> f64| {
        crate::stats::quantile(&rows.iter().map(f).collect::<Vec<_>>(), 0.5)
    };
    let heading = median(&|p| wrap_angle(p.theta - first.theta));
    Some(Pose2::new(
        median(&|p| p.x),
        median(&|p| p.y),
        first.theta + heading,
    ))
}

/// The motion capture must cover the push: it has to start before the first contact and go on
/// to the last, or the final pose cannot be scored.
fn check_mocap_covers_push(
    log: &PushLog,
    timeline: &Timeline,
    contact: &[bool],
) -> Result<(), TrackError> {
    let last_contact = contact.iter().rposition(|c| *c).unwrap_or(0);
    let t_push_end = timeline.times[last_contact];
    let t_mocap_end = log.object_pose.last().map_or(f64::NEG_INFINITY, |r| r.0);
    let slack = timeline::MAX_GAP_PERIODS * timeline.mocap_period;
    if t_mocap_end + slack < t_push_end {
        let t0 = timeline.times[0];
        return Err(invalid(
            log,
            format!(
                "stream \"object_pose\" ends at {:.3} s but the push goes on to {:.3} s (times \
                 from the first tip row tracked): the motion capture must cover the push",
                t_mocap_end - t0,
                t_push_end - t0
            ),
        ));
    }
    Ok(())
}

/// Errors of `est` against the steps of `truth` that have a pose.
pub fn score(est: &[Pose2], truth: &[Option<Pose2>]) -> LogMetrics {
    let pairs: Vec<(Pose2, Pose2)> = est
        .iter()
        .zip(truth)
        .filter_map(|(e, t)| t.map(|t| (*e, t)))
        .collect();
    let Some((le, lt)) = pairs.last() else {
        return LogMetrics::default();
    };
    let err = |e: &Pose2, t: &Pose2| {
        (
            (e.translation() - t.translation()).norm(),
            touchtrack_geometry::wrap_angle(e.theta - t.theta).abs(),
        )
    };
    let n = pairs.len() as f64;
    let (st, sr) = pairs.iter().fold((0.0, 0.0), |(a, b), (e, t)| {
        let (dt, dr) = err(e, t);
        (a + dt * dt, b + dr * dr)
    });
    let (ft, fr) = err(le, lt);
    LogMetrics {
        trans_rmse_mm: (st / n).sqrt() * 1e3,
        rot_rmse_deg: (sr / n).sqrt().to_degrees(),
        final_trans_mm: ft * 1e3,
        final_rot_deg: fr.to_degrees(),
    }
}

/// The probe's path and the object outline at a pose, in the world (for plots).
pub fn outline_at(outline: &ObjectOutline, pose: &Pose2, points: usize) -> Vec<Vector2> {
    outline
        .boundary(points)
        .iter()
        .map(|p| pose.transform_from(p))
        .collect()
}

/// One method's scores over many logs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MethodSummary {
    /// The method.
    pub method: LogMethod,
    /// Logs scored.
    pub logs: usize,
    /// Median translation RMSE (mm).
    pub median_trans_rmse_mm: f64,
    /// Median rotation RMSE (degrees).
    pub median_rot_rmse_deg: f64,
    /// Median final translation error (mm).
    pub median_final_trans_mm: f64,
    /// Median final rotation error (degrees).
    pub median_final_rot_deg: f64,
    /// Mean translation RMSE (mm).
    pub mean_trans_rmse_mm: f64,
}

/// Per-method medians and means over `runs`.
pub fn summarise(runs: &[LogRun]) -> Vec<MethodSummary> {
    let median = |v: Vec<f64>| crate::stats::quantile(&v, 0.5);
    LogMethod::ALL
        .iter()
        .enumerate()
        .map(|(i, &method)| {
            let m: Vec<LogMetrics> = runs.iter().map(|r| r.metrics[i]).collect();
            let col = |f: fn(&LogMetrics) -> f64| m.iter().map(f).collect::<Vec<f64>>();
            MethodSummary {
                method,
                logs: m.len(),
                median_trans_rmse_mm: median(col(|x| x.trans_rmse_mm)),
                median_rot_rmse_deg: median(col(|x| x.rot_rmse_deg)),
                median_final_trans_mm: median(col(|x| x.final_trans_mm)),
                median_final_rot_deg: median(col(|x| x.final_rot_deg)),
                mean_trans_rmse_mm: col(|x| x.trans_rmse_mm).iter().sum::<f64>()
                    / m.len().max(1) as f64,
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use touchtrack_data::PushLogFormat;
    type StampedPose = (f64, Pose2);

    #[test]
    fn the_initial_pose_is_the_median_of_the_motion_capture_at_rest() {
        // The tip rests 0.3 s, then moves; the object's motion capture is noisy and glitches
        // once at rest; after the tip moves its rows do not count.
        let tip: Vec<StampedPose> = (0..200)
            .map(|k| {
                let t = k as f64 * 0.004;
                (t, Pose2::new(-0.1 + 0.1 * (t - 0.3).max(0.0), 0.0, 0.0))
            })
            .collect();
        let object_pose: Vec<StampedPose> = (0..80)
            .map(|k| {
                let t = k as f64 * 0.01;
                let noise = 1e-3 * (((k * 7919) % 11) as f64 / 5.0 - 1.0);
                let glitch = if k == 3 { 0.05 } else { 0.0 };
                let after = if t > 0.3 { 0.02 } else { 0.0 };
                (
                    t,
                    Pose2::new(0.01 + noise + glitch + after, 0.02 - noise, 0.5 + noise),
                )
            })
            .collect();
        let log = PushLog {
            path: "x.json".into(),
            format: PushLogFormat::MitPush,
            object: None,
            probe_radius: None,
            tip,
            object_pose,
            wrench: Vec::new(),
            contact: None,
        };
        let timeline = resample(&log, log.object_pose[0].0);
        let p = resting_start_pose(&log, &timeline).unwrap();
        assert!(
            (p.x - 0.01).abs() < 3e-4 && (p.y - 0.02).abs() < 3e-4,
            "{p:?}"
        );
        assert!((p.theta - 0.5).abs() < 3e-4, "{p:?}");
        // The first row alone would carry its noise and the glitch's neighbourhood.
        let first = log.object_pose[0].1;
        assert!((first.x - 0.01).abs() > (p.x - 0.01).abs());
    }
}
