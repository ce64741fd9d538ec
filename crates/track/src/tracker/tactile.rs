//! The tactile factors of a step: measurements against the gate and the window, their
//! noise, and the check that flags a stream that disagrees with the physics.

use super::*;
use crate::factors::{
    object_key, sensor_key, SdfFactor, TactileMeasurement, TactileRelativeFactor,
};
use std::sync::Arc;
use touchtrack_geometry::Pose2;
use touchtrack_graph::{FactorGraph, FactorId, GraphError, Key, NoiseModel};

/// One step's tactile factors: the step and each factor as the check keeps it.
pub(super) type RecentTactile = (usize, Vec<RecentFactor>);

/// A recent tactile factor, as the consistency check keeps it to re-weight it.
pub(super) struct RecentFactor {
    /// Its id in the solver (`None`: left out, or being re-added this step).
    id: Option<FactorId>,
    /// The factor as last added (its own σ kept in it).
    factor: TactileRelativeFactor,
    /// Whether its rotation agreed with the physics' when it was measured (or could not be
    /// compared).
    agreed: bool,
    /// Re-added this step: its new id comes with the update's.
    readding: bool,
}

/// A new tactile factor of this step.
pub(super) struct NewTactile {
    /// At its own σ.
    own: TactileRelativeFactor,
    /// As added now, at the flag's weight (`None`: left out).
    pub(super) added: Option<TactileRelativeFactor>,
    /// Whether its rotation agreed with the physics' (or could not be compared).
    agreed: bool,
}

/// The noise of a tactile measurement with σ `sigma × inflation`.
pub(super) fn tactile_noise(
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

impl Tracker {
    /// The physics-only estimate of the sensor's rotation relative to the object from step
    /// `i` to step `t` (consistency check).
    pub(super) fn physics_relative_rotation(&self, i: usize, t: usize) -> Option<f64> {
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
    pub(super) fn reweighting_is_safe(&self) -> bool {
        let window = self.config.consistency.map_or(0, |c| c.window);
        self.config
            .fixed_lag_steps
            .is_none_or(|lag| lag > self.config.tactile_k.1 + window)
    }

    /// σ multiplier of the tactile factors for this flag.
    pub(super) fn tactile_inflation(&self, flagged: bool) -> f64 {
        match (flagged, self.config.consistency) {
            (true, Some(c)) => c.inflation,
            _ => 1.0,
        }
    }

    /// The tactile factor between steps `i` and `t` at its own σ, and as added now (σ ×
    /// `inflation`; `None`: left out).
    pub(super) fn tactile_factor(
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
    pub(super) fn remember_tactile(
        &mut self,
        t: usize,
        ids: &[FactorId],
        first: usize,
        added: Vec<NewTactile>,
    ) {
        let Some(check) = self.config.consistency else {
            return;
        };
        let mut ids = ids[first..].iter().copied();
        let mut fresh = Vec::with_capacity(added.len());
        for f in added {
            fresh.push(RecentFactor {
                id: f.added.and_then(|_| ids.next()),
                factor: f.own,
                agreed: f.agreed,
                readding: false,
            });
        }
        for (_, factors) in self.recent_tactile.iter_mut() {
            for f in factors.iter_mut().filter(|f| f.readding) {
                f.id = ids.next();
                f.readding = false;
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
    pub(super) fn flag_tactile(&mut self, disagreements: &[Option<f64>]) -> bool {
        let Some(check) = self.config.consistency else {
            return false;
        };
        let mut disagreements: Vec<f64> = disagreements.iter().flatten().copied().collect();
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

    /// Whether a tactile measurement between steps `i` and `t` is a gross outlier against the
    /// current estimate of step `i` and the prediction of step `t`.
    pub(super) fn tactile_outlier(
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

    /// Step 4: the SDF factor, the gel-contact reading, and the tactile measurements of this
    /// step's pairs within the episode — each against the gate, its rotation compared with the
    /// physics' — as factors at the weight the stream's flag gives.
    pub(super) fn add_contact_factors(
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
        self.add_gel_contact_factor(g, sensor, tactile)?;
        let mut touch = TouchFactors {
            flagged: self.flagged,
            ..Default::default()
        };
        let Some(start) = self.episode_start else {
            return Ok(touch);
        };
        let (measured, disagreements) =
            self.tactile_measurements(start, sensor, tactile, &mut touch.rejected);
        touch.flagged = self.flag_tactile(&disagreements);
        let inflation = self.tactile_inflation(touch.flagged);
        let threshold = self
            .config
            .consistency
            .map_or(f64::INFINITY, |c| c.threshold);
        for ((i, m, sigma), d) in measured.into_iter().zip(disagreements) {
            let (own, added) = self.tactile_factor(i, t, m, sigma, inflation)?;
            touch.new.push(NewTactile {
                own,
                added,
                agreed: d.is_none_or(|d| d <= threshold),
            });
        }
        Ok(touch)
    }

    /// Step 4: where the source reads the contact's place on the gel, its absolute
    /// [`crate::ContactNormalFactor`] — unless the surface's normal is ill-defined there or
    /// the reading is far from the object held at its last estimate
    /// ([`crate::ContactNormalFactor::admissible`]).
    fn add_gel_contact_factor(
        &self,
        g: &mut FactorGraph,
        sensor: &Pose2,
        tactile: &mut dyn TactileSource,
    ) -> Result<(), GraphError> {
        let t = self.t;
        let Some(contact) = tactile.gel_contact(t).filter(|_| self.config.gel_contact) else {
            return Ok(());
        };
        // The reading comes from the same images as the tactile stream: while the stream is
        // flagged it is down-weighted with it (left out at an infinite inflation).
        let inflation = self.tactile_inflation(self.flagged);
        if !inflation.is_finite() {
            return Ok(());
        }
        let sigma = contact.sigma * self.config.sigmas.gel_contact_scale * inflation;
        let noise = self.config.robust.apply(NoiseModel::isotropic(1, sigma)?);
        let factor = crate::ContactNormalFactor::new(t, contact, Arc::clone(&self.sdf), noise)?;
        let predicted = t.checked_sub(1).and_then(|k| self.object_estimate(k));
        if predicted.is_some_and(|o| factor.admissible(&o, sensor)) {
            g.add(factor);
        }
        Ok(())
    }

    /// Step 4: this step's tactile measurements `(i, measurement, σ)` for `i` in the tactile
    /// window since `start`, the gate's outliers counted in `rejected` and left out, and
    /// each one's rotation disagreement with the physics (`None`: no physics to compare).
    pub(super) fn tactile_measurements(
        &mut self,
        start: usize,
        sensor: &Pose2,
        tactile: &mut dyn TactileSource,
        rejected: &mut usize,
    ) -> (Vec<PairMeasurement>, Vec<Option<f64>>) {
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
            let theta = match m {
                TactileMeasurement::Rotation(th) => th,
                TactileMeasurement::Full(p) => p.theta,
            };
            disagreements.push(
                self.physics_relative_rotation(t - k, t)
                    .map(|phys| touchtrack_geometry::wrap_angle(theta - phys).abs()),
            );
            measured.push((t - k, m, sigma));
        }
        (measured, disagreements)
    }

    /// Step 5: when the stream's flag changed (and re-weighting is safe), the recent tactile
    /// factors to remove and to add back at the new weight: all of them down-weighted on a new
    /// flag (none at an infinite inflation), only those that agreed with the physics back at
    /// full weight when it clears — the measurements made while it disagreed stay
    /// down-weighted (all put back at once they can throw the track into another basin).
    pub(super) fn reweight_tactile(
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
            if !flagged {
                // Those that disagreed are settled: a new flag need not reach them.
                factors.retain(|f| f.agreed);
            }
            for f in factors.iter_mut() {
                remove.extend(f.id.take());
                let (m, sigma) = (f.factor.measured(), f.factor.sigma());
                let Some(noise) = tactile_noise(&m, sigma, inflation)? else {
                    continue;
                };
                let (i, j) = f.factor.steps();
                f.factor =
                    TactileRelativeFactor::new(i, j, m, robust.apply(noise))?.with_sigma(sigma);
                f.readding = true;
                readded.push(f.factor.clone());
            }
        }
        Ok((remove, readded))
    }
}

/// A tactile measurement of the pair `(i, this step)` and its σ.
pub(super) type PairMeasurement = (usize, TactileMeasurement, [f64; 3]);

/// The contact factors of one step: the new tactile factors (each at its own σ and as added
/// now), how many measurements the gate rejected, and the stream's flag.
#[derive(Default)]
pub(super) struct TouchFactors {
    pub(super) new: Vec<NewTactile>,
    pub(super) rejected: usize,
    pub(super) flagged: bool,
}
