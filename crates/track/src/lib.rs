//! Tracking a pushed object by touch, on top of the generic solver.
//!
//! This crate owns what is specific to tactile pushing (SPEC §6): the factors that tie object
//! poses `o_t` and sensor poses `e_t` together — [`TactileRelativeFactor`] (the learned relative
//! sensor motion in the object frame), [`QuasiStaticFactor`] (quasi-static pushing physics),
//! [`SdfFactor`] (the contact lies on the object surface) — plus the paper's noise settings
//! ([`FactorSigmas`]) and the variable naming ([`object_key`], [`sensor_key`]). Priors and the
//! "object at rest" link reuse the graph crate's `PriorFactor` and `BetweenFactor`. The online
//! [`Tracker`] adds, per step, the new poses and factors (tactile factors come from any
//! [`TactileSource`]: a learned model, a constant, the oracle, or none) and updates the
//! incremental solver, refusing NaN and out-of-order frames and gating implausible inputs
//! ([`MeasurementGate`]: a robot glitch is reported and bridged, never fused), optionally over a
//! fixed lag for endless streams; [`trajectory_error`] gives the paper's metrics. [`TouchTracker`] is the
//! streaming API from raw frames (image, sensor pose, time): contact detection calibrated on the
//! first frames, features and the trained network ([`LearntTactile`]). [`eval`] runs every mode
//! on simulated sequences and summarises them as SPEC §8 asks. A round probe
//! pushes through [`ProbePushFactor`] (the contact at the surface point nearest the probe
//! centre, sticking or frictionless), and [`pushlog`] tracks recorded pushing logs against their
//! motion capture. Jacobians are analytic and checked against central differences in the tests,
//! except the probe factor's, which are central differences (its residual goes through the
//! SDF's gradient).

pub mod eval;
mod factors;
mod perception;
mod probe;
pub mod pushlog;
mod tracker;

pub use perception::{
    default_class, ContactPerception, LearntTactile, TactileSigma, TouchFrame, TouchTracker,
    DEFAULT_SIGMA_SCALE,
};

/// Errors of tracking.
#[derive(Debug, thiserror::Error)]
pub enum TrackError {
    /// The solver failed.
    #[error(transparent)]
    Graph(#[from] touchtrack_graph::GraphError),
    /// A model failed or is unusable.
    #[error(transparent)]
    Learn(#[from] touchtrack_learn::LearnError),
    /// A dataset problem.
    #[error(transparent)]
    Dataset(#[from] touchtrack_data::DatasetError),
    /// Input that cannot be used.
    #[error("{0}")]
    Invalid(String),
}

pub use factors::{
    object_key, sensor_key, FactorSigmas, QuasiStaticFactor, SdfFactor, SignedDistance,
    TactileMeasurement, TactileRelativeFactor,
};
pub use probe::{ContactForceFactor, ContactModel, ProbePushFactor};
pub use tracker::{
    trajectory_error, ClassSigma, ConstTactile, MeasurementGate, NoTactile, OracleTactile,
    RoundProbe, StepResult, TactileSource, Tracker, TrackerConfig, TrackerFrame, TrajectoryError,
};
