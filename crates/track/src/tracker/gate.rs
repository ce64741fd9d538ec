//! The measurement gate: a sensor pose or a tactile measurement the motion so far makes
//! implausible is replaced by the prediction (pose) or left out (tactile).

use serde::{Deserialize, Serialize};
use touchtrack_geometry::Pose2;

pub(super) fn default_gate() -> Option<MeasurementGate> {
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
    pub(super) fn admits(&self, predicted: &Pose2, measured: &Pose2, dt: f64) -> bool {
        let d = predicted.between(measured);
        let bound_xy = self.margin_xy + 0.5 * self.max_acceleration * dt * dt;
        let bound_th = self.margin_theta + 0.5 * self.max_angular_acceleration * dt * dt;
        d.x.hypot(d.y) <= bound_xy && touchtrack_geometry::wrap_angle(d.theta).abs() <= bound_th
    }
}

/// The gate's memory: accepted measurements for the prediction, rejected ones for recovery.
#[derive(Clone, Debug, Default)]
pub(super) struct GateState {
    /// The last two accepted `(time, pose)`, oldest first.
    pub(super) accepted: Vec<(f64, Pose2)>,
    /// Consecutive rejected `(time, pose)` that agree with each other.
    pub(super) rejected: Vec<(f64, Pose2)>,
}

impl GateState {
    /// The constant-velocity prediction at `time` (constant position after one sample).
    pub(super) fn predict(&self, time: f64) -> Option<Pose2> {
        match self.accepted.as_slice() {
            [] => None,
            [(_, p)] => Some(*p),
            [.., (t0, p0), (t1, p1)] => {
                let rate = (time - t1) / (t1 - t0).max(1e-9);
                Some(p1.compose(&Pose2::exp(&(p0.between(p1).log() * rate))))
            }
        }
    }

    pub(super) fn accept(&mut self, time: f64, pose: Pose2) {
        self.accepted.push((time, pose));
        if self.accepted.len() > 2 {
            self.accepted.remove(0);
        }
        self.rejected.clear();
    }
}
