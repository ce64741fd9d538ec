//! The world the simulator pushes in, which the estimator does not share (docs/design.md §9).
//!
//! The estimator assumes an ellipsoidal limit surface with the nominal c, a rigid gel, the
//! nominal shape and white kinematic noise of a stated size. A world departs from each:
//! - **support friction** from a sampled pressure distribution (Zhou et al. 2017 sample
//!   physically consistent support points with one noise parameter): 32 points uniform over
//!   the footprint, log-normal pressure weights (σ `pressure_spread`; the pressure centre, and
//!   so the centre of friction, leaves the geometric centre) and per-point friction
//!   coefficients (log-normal σ `friction_spread`; Yu et al. 2016 measured friction varying
//!   with position on every surface), moved exactly by maximal dissipation
//!   ([`SupportFriction`]);
//! - **kinematics as robots have them**: a constant calibration offset of the sensor on the
//!   arm, a random-walk drift on top of the white noise, and a latency of whole frames
//!   between the image and pose streams;
//! - **a compliant gel** whose indentation follows the normal force, so the contact point
//!   moves with it (the SDF factor's rigid arc becomes an approximation);
//! - **shape error**: sizes off by a fraction of a millimetre, rectangle corners rounded.
//!
//! One magnitude, the *level*, scales every departure: 0 is `ideal` (the estimator's own
//! model, byte for byte today's simulator), 0.5 `realistic`, 1 `hard`. Every sampled value is
//! recorded with the sequence ([`WorldSample`]); the estimator reads only nominal values.

use crate::mechanics::{Body, Outline, SupportFriction};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};
use touchtrack_geometry::{Pose2, Shape, Vector2};

/// The named worlds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum WorldPreset {
    /// The estimator's own model (today's simulator).
    Ideal,
    /// Level 0.5 of every departure.
    Realistic,
    /// Level 1.
    Hard,
}

impl WorldPreset {
    /// Its level.
    pub fn level(&self) -> f64 {
        match self {
            WorldPreset::Ideal => 0.0,
            WorldPreset::Realistic => 0.5,
            WorldPreset::Hard => 1.0,
        }
    }
}

/// The departures of the `hard` world (level 1); a level scales each linearly.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct WorldRanges {
    /// Support points sampled over the footprint.
    pub support_points: usize,
    /// Log-normal σ of the support pressure weights.
    pub pressure_spread: f64,
    /// Log-normal σ of the per-point friction coefficient.
    pub friction_spread: f64,
    /// Calibration offset of the sensor on the arm, at most this in x and y (m) …
    pub offset_xy: f64,
    /// … and in θ (rad), uniform.
    pub offset_theta: f64,
    /// Random-walk drift of the measured pose, σ per √s in x and y (m) …
    pub drift_xy: f64,
    /// … and in θ (rad).
    pub drift_theta: f64,
    /// Latency of the pose stream behind the images, up to this many frames.
    pub latency_frames: f64,
    /// Gel indentation at a push needing the full support friction (m).
    pub gel_compliance: f64,
    /// Error of each object dimension, up to this (m), uniform.
    pub size_error: f64,
    /// Rectangle corner rounding radius, up to this (m), uniform.
    pub corner_radius: f64,
}

impl WorldRanges {
    /// The `hard` world's departures.
    pub const HARD: WorldRanges = WorldRanges {
        support_points: 32,
        pressure_spread: 1.0,
        friction_spread: 0.3,
        offset_xy: 1e-3,
        offset_theta: 0.6f64 * std::f64::consts::PI / 180.0,
        drift_xy: 4e-4,
        drift_theta: 0.1 * std::f64::consts::PI / 180.0,
        latency_frames: 2.0,
        gel_compliance: 1.5e-3,
        size_error: 8e-4,
        corner_radius: 3e-3,
    };
}

/// What was sampled for one sequence (recorded in its file as `world`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WorldSample {
    /// The level (0 ideal, 0.5 realistic, 1 hard).
    pub level: f64,
    /// The object's true outline.
    pub body: Body,
    /// Support points `[x, y, pressure weight, μ]` (object frame; weights sum to 1).
    pub support: Vec<[f64; 4]>,
    /// Centre of pressure (object frame, m).
    pub pressure_centre: [f64; 2],
    /// Calibration offset of the sensor on the arm `[x, y, θ]` (sensor frame).
    pub calibration_offset: [f64; 3],
    /// Drift σ per √s `[xy (m), θ (rad)]`.
    pub drift: [f64; 2],
    /// Frames the pose stream lags the images.
    pub latency_frames: usize,
    /// Gel indentation at full support friction (m).
    pub gel_compliance: f64,
}

impl WorldSample {
    /// Samples the world of one sequence at `level` for the nominal `shape` (`None` at level
    /// 0: the ideal world draws nothing, so it stays byte-identical).
    pub fn sample(level: f64, shape: &Shape, seed: u64) -> Option<WorldSample> {
        if level <= 0.0 {
            return None;
        }
        let r = WorldRanges::HARD;
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x0057_0A1D);
        let mut sym = |a: f64| rng.random_range(-1.0..=1.0) * a * level;
        let d = r.size_error;
        let shape = match *shape {
            Shape::Disc { radius } => Shape::Disc {
                radius: radius + sym(d),
            },
            Shape::Rect { width, height } => Shape::Rect {
                width: width + sym(d),
                height: height + sym(d),
            },
            Shape::Ellip { width, height } => Shape::Ellip {
                width: width + sym(d),
                height: height + sym(d),
            },
        };
        let offset = [sym(r.offset_xy), sym(r.offset_xy), sym(r.offset_theta)];
        let corner = match shape {
            Shape::Rect { .. } => rng.random_range(0.0..=1.0) * r.corner_radius * level,
            _ => 0.0,
        };
        let body = Body {
            shape,
            corner_radius: corner,
        };
        let latency = (rng.random_range(0.0..=1.0) * (r.latency_frames * level + 0.5)).floor();
        let support = sample_support(&body, body.shape.half_extents(), &r, level, &mut rng);
        let pressure_centre = support
            .iter()
            .fold([0.0, 0.0], |c, s| [c[0] + s[0] * s[2], c[1] + s[1] * s[2]]);
        Some(WorldSample {
            level,
            body,
            support,
            pressure_centre,
            calibration_offset: offset,
            drift: [r.drift_xy * level, r.drift_theta * level],
            latency_frames: latency as usize,
            gel_compliance: r.gel_compliance * level,
        })
    }

    /// The support friction of this world, for pusher–object friction `mu` scaled away
    /// (the support coefficients are relative: only their ratios move the object).
    pub fn support_friction(&self) -> SupportFriction {
        let pts: Vec<Vector2> = self
            .support
            .iter()
            .map(|s| Vector2::new(s[0], s[1]))
            .collect();
        let w: Vec<f64> = self.support.iter().map(|s| s[2]).collect();
        let mu: Vec<f64> = self.support.iter().map(|s| s[3]).collect();
        SupportFriction::new(&pts, &w, &mu)
    }

    /// The measured sensor poses of a sequence in this world, from the true poses and the
    /// white noise already drawn: `e_meas[t] = e[t − L]·δ + drift[t] + white[t]`.
    pub fn measured_poses(
        &self,
        truth: &[Pose2],
        white: &[Pose2],
        dt: f64,
        seed: u64,
    ) -> Vec<Pose2> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x00D2_1F75);
        let step_xy = Normal::new(0.0, (self.drift[0] * dt.sqrt()).max(1e-300)).expect("finite");
        let step_th = Normal::new(0.0, (self.drift[1] * dt.sqrt()).max(1e-300)).expect("finite");
        let [ox, oy, ot] = self.calibration_offset;
        let offset = Pose2::new(ox, oy, ot);
        let mut drift = [0.0f64; 3];
        (0..truth.len())
            .map(|t| {
                drift[0] += step_xy.sample(&mut rng);
                drift[1] += step_xy.sample(&mut rng);
                drift[2] += step_th.sample(&mut rng);
                let lagged = truth[t.saturating_sub(self.latency_frames)].compose(&offset);
                let w = white[t];
                Pose2::new(
                    lagged.x + drift[0] + w.x,
                    lagged.y + drift[1] + w.y,
                    lagged.theta + drift[2] + w.theta,
                )
            })
            .collect()
    }
}

/// Support points uniform over the footprint with log-normal pressure and friction.
/// Support points `[x, y, weight, μ]` uniform over `body` (bounding half-extents `h`), with
/// log-normal pressure weights (normalised to sum 1) and friction coefficients.
pub(crate) fn sample_support(
    body: &impl Outline,
    h: Vector2,
    r: &WorldRanges,
    level: f64,
    rng: &mut ChaCha8Rng,
) -> Vec<[f64; 4]> {
    let pressure = Normal::new(0.0, r.pressure_spread * level).expect("finite");
    let friction = Normal::new(0.0, r.friction_spread * level).expect("finite");
    let mut out = Vec::with_capacity(r.support_points);
    while out.len() < r.support_points {
        let p = Vector2::new(rng.random_range(-h[0]..h[0]), rng.random_range(-h[1]..h[1]));
        if body.sdf(&p) < 0.0 {
            out.push([
                p[0],
                p[1],
                pressure.sample(rng).exp(),
                friction.sample(rng).exp(),
            ]);
        }
    }
    let total: f64 = out.iter().map(|s| s[2]).sum();
    for s in out.iter_mut() {
        s[2] /= total;
    }
    out
}
