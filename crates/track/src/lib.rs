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
//! incremental solver; [`trajectory_error`] gives the paper's metrics. All
//! Jacobians are analytic and checked against central differences in the tests.

mod factors;
mod tracker;

pub use factors::{
    object_key, sensor_key, FactorSigmas, QuasiStaticFactor, SdfFactor, SignedDistance,
    TactileMeasurement, TactileRelativeFactor,
};
pub use tracker::{
    trajectory_error, ConstTactile, NoTactile, OracleTactile, StepResult, TactileSource, Tracker,
    TrackerConfig, TrackerFrame, TrajectoryError,
};
