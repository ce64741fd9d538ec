//! Tracking a pushed object by touch, on top of the generic solver.
//!
//! This crate owns what is specific to tactile pushing (docs/design.md §6): the factors that tie object
//! poses `o_t` and sensor poses `e_t` together — [`TactileRelativeFactor`] (the learned relative
//! sensor motion in the object frame), [`QuasiStaticFactor`] (quasi-static pushing physics),
//! [`SdfFactor`] (the contact lies on the object surface), [`ContactNormalFactor`] (an absolute
//! reading of how the sensor is turned against the surface it touches, where the contact sits
//! on the gel: [`TactileSource::gel_contact`]) — plus the paper's noise settings
//! ([`FactorSigmas`]) and the variable naming ([`object_key`], [`sensor_key`]). Priors and the
//! "object at rest" link reuse the graph crate's `PriorFactor` and `BetweenFactor`. The online
//! [`Tracker`] adds, per step, the new poses and factors (tactile factors come from any
//! [`TactileSource`]: a learned model, a constant, the oracle, or none) and updates the
//! incremental solver, refusing NaN and out-of-order frames and gating implausible inputs
//! ([`MeasurementGate`]: a robot glitch is reported and bridged, never fused), optionally over a
//! fixed lag for endless streams; [`trajectory_error`] gives the paper's metrics. [`TouchTracker`] is the
//! streaming API from raw frames (image, sensor pose, time): contact detection calibrated on the
//! first frames, features and the trained network ([`LearntTactile`], with the network's own σ
//! per pair inflated by its validated design effect, or the per-class rule: [`TactileSigma`]).
//! [`eval`] runs every mode on simulated sequences and summarises them as docs/design.md §8 asks;
//! [`tactile_calibration`] scores a model's σ on the pairs of the scored recordings. A round probe
//! pushes through [`ProbePushFactor`] (the contact at the surface point nearest the probe
//! centre, sticking, frictionless, along a measured force, or sticking-or-sliding on the
//! motion cone with a friction μ that [`friction`] fits on training recordings; at radius 0
//! the gel's sliding contact), and [`pushlog`] tracks recorded pushing logs against their
//! motion capture. [`params`] fits the tracker's weights θ on recordings with ground truth: a
//! compass search with the tracker in the loop, and for the noise σ's gradient descent on the
//! implicit derivative of each run's converged graph. Jacobians are analytic and checked
//! against central differences in the tests, except the probe and contact-normal factors',
//! which are central differences (their residuals go through the SDF's gradient).
//!
//! The perception layer — [`TouchTracker`], [`LearntTactile`], [`tactile_calibration`] and
//! [`eval`], everything that runs a network — is the default feature `learnt`; without it the
//! crate is the tracking core alone and its dependency tree holds no network framework.
//!
//! ```
//! use std::sync::Arc;
//! use touchtrack_geometry::{Pose2, Shape};
//! use touchtrack_track::{NoTactile, Tracker, TrackerConfig, TrackerFrame};
//! let disc = Shape::Disc { radius: 0.088 };
//! let mut tracker = Tracker::new(TrackerConfig::new(disc.limit_surface_ratio()), Arc::new(disc), Pose2::identity())?;
//! for t in 0..40 {
//!     // 1 mm per frame along +x: 12 frames of approach, then it pushes the disc.
//!     let x = -0.1 + 0.001 * t as f64;
//!     let frame = TrackerFrame {
//!         sensor: Pose2::new(x, 0.0, 0.0),
//!         contact: x >= -0.088,
//!         time: t as f64 / 30.0,
//!         new_episode: false,
//!     };
//!     tracker.step(&frame, &mut NoTactile)?;
//! }
//! let last = tracker.trajectory()[39];
//! assert!(last.x > 0.02 && last.y.abs() < 1e-3, "{last:?}");
//! # Ok::<(), touchtrack_graph::GraphError>(())
//! ```

#![warn(missing_docs)]

mod contact_normal;
#[cfg(feature = "learnt")]
pub mod eval;
mod factors;
pub mod friction;
mod limit_surface;
#[cfg(feature = "learnt")]
mod object_sdf;
pub mod params;
#[cfg(feature = "learnt")]
mod perception;
mod probe;
pub mod pushlog;
pub mod rig;
pub mod stats;
#[cfg(feature = "learnt")]
pub mod tactile_calibration;
mod tracker;

#[cfg(feature = "learnt")]
pub use perception::{
    default_class, ContactPerception, FrameTiming, LearntTactile, TactileSigma, TouchFrame,
    TouchTracker, DEFAULT_SIGMA_SCALE,
};

/// Errors of tracking.
#[derive(Debug, thiserror::Error)]
pub enum TrackError {
    /// The solver failed.
    #[error(transparent)]
    Graph(#[from] touchtrack_graph::GraphError),
    /// A model failed or is unusable.
    #[cfg(feature = "learnt")]
    #[error(transparent)]
    Learn(#[from] touchtrack_learn::LearnError),
    /// A dataset problem.
    #[error(transparent)]
    Dataset(#[from] touchtrack_data::DatasetError),
    /// Input that cannot be used.
    #[error("{0}")]
    Invalid(String),
}

pub use contact_normal::{ContactNormalFactor, GelContact};
pub use factors::{
    object_key, sensor_key, FactorSigmas, QuasiStaticFactor, SdfFactor, SignedDistance,
    TactileMeasurement, TactileRelativeFactor,
};
pub use limit_surface::SupportLimitSurface;
pub use probe::{
    motion_cone_in_contact, motion_cone_twist, ContactForceFactor, ContactModel, ProbePushFactor,
    SLIP_FRACTION,
};
pub use tracker::{
    trajectory_error, ClassSigma, ConstTactile, MeasurementGate, NoTactile, OracleTactile,
    RobustLoss, RoundProbe, StepResult, StepStages, TactileConsistency, TactileSource, Tracker,
    TrackerConfig, TrackerFrame, TrajectoryError, DEFAULT_FIXED_LAG, DEFAULT_TACTILE_WINDOW,
};
