//! What a [`Tracker`](super::Tracker) is configured with: sigmas, windows, the physics, the
//! probe, the robust loss and the tactile consistency check.

use super::*;
use crate::factors::FactorSigmas;
use crate::limit_surface::SupportLimitSurface;
use crate::probe::ContactModel;
use serde::{Deserialize, Serialize};
use touchtrack_graph::{Key, NoiseModel, RobustKernel};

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
    /// Add a [`crate::ContactNormalFactor`] at each contact step whose tactile source reads
    /// where the contact sits on the gel.
    #[serde(default = "yes")]
    pub gel_contact: bool,
    /// Incremental solver settings.
    pub relinearize_threshold: f64,
    /// Incremental solver settings.
    pub relinearize_skip: usize,
    /// Plausibility gate on the inputs (`None`: accept everything).
    #[serde(default = "default_gate")]
    pub gate: Option<MeasurementGate>,
    /// Fixed-lag smoothing: keep at least this many recent steps, dropping older ones in
    /// blocks of half this size (marginalised where they are leaves of the Bayes tree), so
    /// per-step cost and memory stay flat on endless streams (`None`: smooth everything). Must
    /// exceed the tactile window's `k_max`. [`DEFAULT_FIXED_LAG`] by default.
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
    /// With the sliding gel contact: an episode's first step of contact gets the pushing
    /// factor too, its push counted from where the gel reached the object
    /// ([`ProbePushFactor::with_first_contact`](crate::ProbePushFactor::with_first_contact)),
    /// in place of the at-rest link (`false`: the at-rest link, as before). Round probes keep
    /// the at-rest link.
    #[serde(default = "yes")]
    pub push_on_first_contact: bool,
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
    /// A probe's exact limit surface: these supports' friction in place of the ellipsoid of
    /// `c_squared` for the sticking, frictionless and measured contacts, moved to the centre
    /// of friction and scaled to `c` (`None`: the ellipsoid).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub limit_surface: Option<SupportLimitSurface>,
    /// The solver's root-extension fast path on contact steps (the same system solved; off
    /// only to compare with the general re-elimination).
    #[serde(default = "yes", skip_serializing_if = "is_true")]
    pub extend_root: bool,
}

pub(super) fn unit_scale() -> [f64; 3] {
    [1.0; 3]
}

fn yes() -> bool {
    true
}

fn is_true(b: &bool) -> bool {
    *b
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

/// The random walk of the estimated force friction's `ln μ` per √s: all but constant over
/// a push (one probe on one object), loose enough to follow a change of surface.
pub const FRICTION_WALK_PER_SQRT_SECOND: f64 = 0.02;

/// Key of the estimated force friction's `ln(μ / μ₀)` at step `t`
/// ([`RoundProbe::force_friction_log_sigma`]).
pub fn friction_key(t: usize) -> Key {
    Key::symbol('u', t as u64)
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
    /// Coulomb μ of that factor: the force leans `atan μ` off the normal towards the probe's
    /// slip while it slides (0: along the normal).
    #[serde(default)]
    pub force_friction: f64,
    /// σ of `ln(μ / force_friction)`'s prior when that μ is estimated with the poses (a
    /// slowly varying variable a step, [`FRICTION_WALK_PER_SQRT_SECOND`]); 0: μ fixed.
    #[serde(default)]
    pub force_friction_log_sigma: f64,
    /// Pusher–object friction μ of [`ContactModel::Sliding`].
    #[serde(default)]
    pub friction: f64,
    /// The centre of friction in the object frame (m; the frame's origin by default).
    #[serde(default)]
    pub centre: [f64; 2],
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
            gel_contact: true,
            // GTSAM's default threshold. At 0.01 a noisy measurement relinearises variables
            // near the start of an episode, and re-eliminating from there costs 10–20 ms.
            relinearize_threshold: 0.1,
            relinearize_skip: 1,
            gate: default_gate(),
            fixed_lag_steps: Some(DEFAULT_FIXED_LAG),
            probe: None,
            gel_friction: None,
            push_on_first_contact: true,
            robust: RobustLoss::None,
            consistency: None,
            covariance_scale: [1.0; 3],
            physics: None,
            limit_surface: None,
            extend_root: true,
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

/// Half-angle of the gel's normals about the sensor axis (rad): the DIGIT-like gel's arc,
/// 20 mm wide on a 25 mm radius, spans ±asin(10/25) = ±23.6°. The sliding gel contact takes
/// its normal within it (a vertex meets the gel along a normal the gel has).
pub const GEL_NORMAL_RANGE: f64 = 0.411_516_846_067_488;

/// Radius of the DIGIT-like gel's arc in the pushing plane (m): the sliding gel contact
/// touches where this arc meets the surface, not at the sensor's reference point.
pub const GEL_RADIUS: f64 = 0.025;
