//! Where tactile measurements come from: the [`TactileSource`] trait, its input frame and
//! the sources that need no network (none, a constant, the truth, a per-class σ).

use crate::factors::TactileMeasurement;
use touchtrack_geometry::Pose2;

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

    /// Where the contact of step `t` sits on the gel, read from its image, when the source
    /// reads it (an absolute [`crate::ContactNormalFactor`] then joins the step).
    fn gel_contact(&mut self, _t: usize) -> Option<crate::GelContact> {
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
    fn gel_contact(&mut self, t: usize) -> Option<crate::GelContact> {
        (**self).gel_contact(t)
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
    fn gel_contact(&mut self, t: usize) -> Option<crate::GelContact> {
        self.inner.gel_contact(t)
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
    /// The σ of every measurement (`None`: the config's, the paper's rotation-only σ).
    pub sigma: Option<[f64; 3]>,
    /// The exact gel-contact reading per step ([`crate::GelContact::truth`]; empty: none).
    pub gel_contact: Vec<Option<crate::GelContact>>,
}

impl TactileSource for OracleTactile {
    fn measure(&mut self, i: usize, j: usize) -> Option<TactileMeasurement> {
        let (ei, ej) = (self.sensor_in_object.get(i)?, self.sensor_in_object.get(j)?);
        Some(TactileMeasurement::Full(ei.between(ej)))
    }
    fn sigma(&self, _i: usize, _j: usize) -> Option<[f64; 3]> {
        self.sigma
    }
    fn gel_contact(&mut self, t: usize) -> Option<crate::GelContact> {
        self.gel_contact.get(t).copied().flatten()
    }
}
