//! One step of the tracker as numbered stages: the step's variables, the motion and pushing
//! factors, the contact factors, the incremental update, the estimate read back, and the fixed
//! lag's window slid.

use super::*;
use crate::factors::{object_key, sensor_key, QuasiStaticFactor};
use crate::probe::{ContactForceFactor, ContactModel, ProbePushFactor};
use std::sync::Arc;
use std::time::Instant;
use touchtrack_geometry::{Pose2, Vector2};
use touchtrack_graph::{
    BetweenFactor, FactorGraph, GraphError, NoiseModel, PriorFactor, Values, Variable,
    VectorBetweenFactor,
};

impl Tracker {
    /// Fixed lag: once `lag + block` steps are held ([`drop_block`]), drops the oldest `block`
    /// by marginalising them where they are leaves of the Bayes tree — nothing is
    /// re-eliminated, so a drop costs less than a step. A variable that shares a clique with a
    /// newer one waits for the next drop; one still there after it is conditioned on its
    /// estimate (which re-eliminates up to the root), so the solver holds at most
    /// `lag + 2 · block` steps whatever the tree's shape.
    pub(super) fn slide_window(&mut self) -> Result<(), GraphError> {
        let Some(lag) = self.config.fixed_lag_steps else {
            return Ok(());
        };
        let block = drop_block(lag);
        let first = self.frozen.len();
        if self.t < first + lag + block {
            return Ok(());
        }
        for k in first..first + block {
            self.frozen.push(None);
            let mut keys = vec![object_key(k), sensor_key(k)];
            if self.config.physics.is_some() && self.config.probe.is_some() {
                keys.push(physics_key(k));
            }
            if self.friction_estimated() {
                keys.push(friction_key(k));
            }
            self.drop_waiting.extend(
                keys.into_iter()
                    .filter(|&key| self.isam.contains(key))
                    .map(|key| (k, key)),
            );
        }
        // The object poses as last estimated, read before their variables go.
        let poses: Vec<(usize, Pose2)> = self
            .drop_waiting
            .iter()
            .filter(|&&(k, key)| key == object_key(k))
            .map(|&(k, key)| {
                let pose = self.isam.estimate(key).and_then(|v| v.as_pose2().copied());
                (k, pose.unwrap_or(Pose2::identity()))
            })
            .collect();
        let keys: Vec<_> = self.drop_waiting.iter().map(|&(_, key)| key).collect();
        self.isam.marginalize_leaves(&keys)?;
        let stale: Vec<_> = self
            .drop_waiting
            .iter()
            .filter(|&&(k, key)| k < first && self.isam.contains(key))
            .map(|&(_, key)| key)
            .collect();
        if !stale.is_empty() {
            self.isam.condition(&stale)?;
        }
        for (k, pose) in poses {
            if !self.isam.contains(object_key(k)) {
                self.frozen[k] = Some(pose);
            }
        }
        let isam = &self.isam;
        self.drop_waiting.retain(|&(_, key)| isam.contains(key));
        Ok(())
    }

    /// The sensor pose to use at this step and its prior σ: the measurement, or the gate's
    /// prediction when the measurement is implausible (then `true`).
    pub(super) fn gated_sensor(&mut self, frame: &TrackerFrame) -> (Pose2, [f64; 3], bool) {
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

    /// Whether the contact force's friction μ is a variable of the graph.
    pub(super) fn friction_estimated(&self) -> bool {
        self.config.probe.is_some_and(|p| {
            p.force_direction_sigma.is_some()
                && p.force_friction > 0.0
                && p.force_friction_log_sigma > 0.0
        })
    }

    /// The estimate of the `N`-vector variable at `key`, when the solver holds one.
    fn vector_estimate<const N: usize>(&self, key: touchtrack_graph::Key) -> Option<[f64; N]> {
        let estimate = self.isam.estimate(key)?;
        <[f64; N]>::try_from(estimate.as_vector()?.as_slice()).ok()
    }

    /// The force friction's `ln(μ / μ₀)` at step `t` (`dt` after the last step): at the first
    /// step its prior, after it the random walk from the last.
    pub(super) fn add_friction_variable(
        &mut self,
        g: &mut FactorGraph,
        v: &mut Values,
        t: usize,
        dt: Option<f64>,
    ) -> Result<(), GraphError> {
        let Some(probe) = self.config.probe.filter(|_| self.friction_estimated()) else {
            return Ok(());
        };
        let walk = WalkedVariable {
            key: friction_key,
            last: &[self.last_friction_log],
            prior_sigma: &[probe.force_friction_log_sigma],
            walk_per_sqrt_second: &[FRICTION_WALK_PER_SQRT_SECOND],
        };
        walk.add(g, v, t, dt)
    }

    /// The physics variable of step `t` (`dt` after the last step), tied to the last one by
    /// the random walk (or, at the first step, to the configured physics by the prior).
    pub(super) fn add_physics_variable(
        &mut self,
        g: &mut FactorGraph,
        v: &mut Values,
        t: usize,
        dt: Option<f64>,
    ) -> Result<(), GraphError> {
        let Some(physics) = self.config.physics.filter(|_| self.config.probe.is_some()) else {
            return Ok(());
        };
        let [c, s] = [physics.centre_sigma, physics.log_c_sigma];
        let walk = WalkedVariable {
            key: physics_key,
            last: &self.last_physics,
            prior_sigma: &[c, c, s],
            walk_per_sqrt_second: &physics.walk_per_sqrt_second,
        };
        walk.add(g, v, t, dt)
    }

    /// The quasi-static factor between steps `t − 1` and `t` (at `time`), for the pusher the
    /// config names; `first_contact`: `t` is the first step of the gel's contact.
    pub(super) fn add_pushing_factor(
        &self,
        g: &mut FactorGraph,
        t: usize,
        time: f64,
        force: Option<Vector2>,
        first_contact: bool,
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
                    .with_friction(mu)
                    .with_normal_range(GEL_NORMAL_RANGE)
                    .with_gel_radius(GEL_RADIUS)
                    .with_first_contact(first_contact),
            ),
            (Some(probe), _) => {
                let f = ProbePushFactor::new(keys, c2, probe.contact, sdf, noise)?
                    .with_force(force)
                    .with_friction(probe.friction)
                    .with_centre(Vector2::from(probe.centre))
                    .with_support(self.support.clone());
                g.add(match self.config.physics {
                    Some(_) => f.with_physics(physics_key(t)),
                    None => f,
                })
            }
        };
        if let (Some(probe), Some(f)) = (self.config.probe, force) {
            if let Some(sigma) = probe.force_direction_sigma {
                let factor = ContactForceFactor::new(
                    [object_key(t), sensor_key(t)],
                    f,
                    Arc::clone(&self.sdf),
                    robust.apply(NoiseModel::isotropic(1, sigma)?),
                )?
                .with_dead_zone(probe.friction_cone)
                .with_slip_friction(probe.force_friction, [object_key(t - 1), sensor_key(t - 1)]);
                g.add(match self.friction_estimated() {
                    true => factor.with_friction_variable(friction_key(t)),
                    false => factor,
                });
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
        // 5. A changed flag re-weights the recent tactile factors (a cleared one only those
        //    that agreed with the physics).
        let (remove, readded) = self.reweight_tactile(touch.flagged)?;
        self.flagged = touch.flagged;
        let tactile_factors = touch.new.iter().filter(|f| f.added.is_some()).count();
        let first_tactile = g.len();
        for f in touch
            .new
            .iter()
            .filter_map(|f| f.added.as_ref())
            .chain(&readded)
        {
            g.add(f.clone());
        }
        // 6. The update.
        let start = Instant::now();
        let factors_seconds = ((start - entered).as_secs_f64() - shadow_seconds).max(0.0);
        let report = self.isam.update(&g, &v, &remove)?;
        let update_seconds = start.elapsed().as_secs_f64();
        self.remember_tactile(t, &report.factor_ids, first_tactile, touch.new);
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
    pub(super) fn add_step_variables(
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
        let dt = self.last_time.map(|last| (time - last).max(0.0));
        self.add_physics_variable(g, v, t, dt)?;
        self.add_friction_variable(g, v, t, dt)
    }

    /// Step 3: the motion since the last step — the pushing factor inside a contact episode
    /// (for the sliding gel from its first step, the push counted once the gel reached the
    /// object), at rest out of contact and at a probe's first step — and the episode
    /// bookkeeping.
    pub(super) fn add_motion_factor(
        &mut self,
        g: &mut FactorGraph,
        frame: &TrackerFrame,
        force: Option<Vector2>,
    ) -> Result<(), GraphError> {
        let t = self.t;
        // The first step of contact: the gel's push began inside it. The pushing factor leaves
        // the heading as free as on any pushing step, so a new episode's evidence can turn an
        // estimate that arrived with a heading error instead of bending the episode before
        // (docs/results.md, fifteenth session). A probe keeps the at-rest link.
        let first_push = self.config.push_on_first_contact
            && self.config.probe.is_none()
            && self.config.gel_friction.is_some()
            && self.episode_start.is_none();
        let in_episode = frame.contact
            && t > 0
            && (first_push || self.episode_start.is_some() && !frame.new_episode);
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
            return self.add_pushing_factor(g, t, frame.time, force, first_push);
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

    /// Step 7: the marginal covariance of step `t`'s object pose, calibrated (from the Bayes
    /// tree's root; `None` when the pose is not in it).
    pub(super) fn current_marginal(&self, t: usize) -> Option<[[f64; 3]; 3]> {
        self.isam
            .root_marginal_covariance(object_key(t))
            .filter(|m| m.nrows() == 3 && m.ncols() == 3)
            .map(|m| self.calibrated(&m))
    }

    /// Step 7: the object's (and physics') estimate read back, the step counted, the fixed
    /// lag's window slid. Returns the object's pose.
    pub(super) fn finish_step(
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
        if let Some(p) = self.vector_estimate(physics_key(t)) {
            self.last_physics = p;
        }
        if let Some([m]) = self.vector_estimate(friction_key(t)) {
            self.last_friction_log = m;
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

/// Steps the fixed lag drops at once: half the lag. A drop re-eliminates nothing, but it
/// frees every factor on the dropped steps (~1 µs each, ~40 per contact step), so a drop of
/// `B` steps costs `~40·B` µs on one step in `B`: at half the lag that is one step in 250 at
/// the default lag (below the p99's one in 100; 11–22 ms on a 9000-step oracle stream), and
/// the solver holds `L` to `1.5·L` steps.
pub(super) fn drop_block(lag: usize) -> usize {
    (lag / 2).max(1)
}

/// A slowly varying vector variable a step (the physics, the force friction): zero-mean prior
/// at the first step, a random walk from the last step's after it.
struct WalkedVariable<'a> {
    key: fn(usize) -> touchtrack_graph::Key,
    /// The last step's estimate: where the new variable starts.
    last: &'a [f64],
    prior_sigma: &'a [f64],
    walk_per_sqrt_second: &'a [f64],
}

impl WalkedVariable<'_> {
    /// Adds step `t`'s variable, `dt` seconds after the last step (`None`: no last step).
    fn add(
        &self,
        g: &mut FactorGraph,
        v: &mut Values,
        t: usize,
        dt: Option<f64>,
    ) -> Result<(), GraphError> {
        let vector = |x: &[f64]| Variable::Vector(touchtrack_graph::Vector::from_vec(x.to_vec()));
        let zeros = vec![0.0; self.last.len()];
        v.insert((self.key)(t), vector(self.last));
        if t == 0 {
            let noise = NoiseModel::diagonal(self.prior_sigma)?;
            g.add(PriorFactor::new((self.key)(0), vector(&zeros), noise)?);
            return Ok(());
        }
        let dt = dt.unwrap_or(0.0);
        // A floor keeps two samples at one time from pinning the walk.
        let sigma: Vec<f64> = self
            .walk_per_sqrt_second
            .iter()
            .map(|w| (w * dt.sqrt()).max(w * 1e-3))
            .collect();
        g.add(VectorBetweenFactor::new(
            (self.key)(t - 1),
            (self.key)(t),
            zeros,
            NoiseModel::diagonal(&sigma)?,
        )?);
        Ok(())
    }
}
