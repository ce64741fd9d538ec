//! From tactile images to what the tracker needs: the contact decision (the contact detector,
//! calibrated on the sensor's first frames) and learnt tactile measurements.

use crate::factors::TactileMeasurement;
use crate::tracker::{StepResult, TactileSource, Tracker, TrackerConfig, TrackerFrame};
use crate::TrackError;
use image::RgbImage;
use std::sync::Arc;
use std::time::Instant;
use touchtrack_data::ContactClass;
use touchtrack_geometry::{Pose2, Shape};
use touchtrack_learn::calibration::correlation_inflation;
use touchtrack_learn::contact::ContactDetector;
use touchtrack_learn::data::{default_contact_threshold, BACKGROUND_FRAMES};
use touchtrack_learn::model::TactileModel;

/// The contact class a shape's contacts get when no label comes with the frame.
pub fn default_class(shape: &Shape) -> ContactClass {
    match shape {
        Shape::Disc { .. } => ContactClass::Disc,
        Shape::Rect { .. } => ContactClass::RectEdges,
        Shape::Ellip { .. } => ContactClass::Ellip,
    }
}

/// The contact detector of one sensor: the first `calibration_frames` images (the sensor must
/// not touch anything then) give the background statistics; after that each image is
/// classified.
#[derive(Clone, Debug)]
pub struct ContactPerception {
    calibration_frames: usize,
    threshold: f64,
    pending: Vec<RgbImage>,
    detector: Option<ContactDetector>,
}

impl ContactPerception {
    /// Calibrates on the first `calibration_frames` (≥ 2) images; contact when the outlier
    /// fraction exceeds `threshold`.
    pub fn new(calibration_frames: usize, threshold: f64) -> Self {
        Self {
            calibration_frames: calibration_frames.max(2),
            threshold,
            pending: Vec::new(),
            detector: None,
        }
    }

    /// The defaults for `shape`: 2 s at 30 Hz of calibration, the per-class threshold.
    pub fn for_shape(shape: &Shape) -> Self {
        Self::new(BACKGROUND_FRAMES, default_contact_threshold(shape.kind()))
    }

    /// The fitted detector (after calibration).
    pub fn detector(&self) -> Option<&ContactDetector> {
        self.detector.as_ref()
    }

    /// Whether `image` shows contact (always false during calibration).
    pub fn observe(&mut self, image: &RgbImage) -> Result<bool, TrackError> {
        let expected = match (&self.detector, self.pending.first()) {
            (Some(d), _) => Some((d.width, d.height)),
            (None, Some(first)) => Some(first.dimensions()),
            (None, None) => None,
        };
        if let Some((w, h)) = expected.filter(|e| *e != image.dimensions()) {
            return Err(TrackError::Invalid(format!(
                "tactile image is {}×{}, the sensor's first images were {w}×{h}",
                image.width(),
                image.height(),
            )));
        }
        if let Some(d) = &self.detector {
            return Ok(d.is_contact(image));
        }
        self.pending.push(image.clone());
        if self.pending.len() >= self.calibration_frames {
            let refs: Vec<&RgbImage> = self.pending.iter().collect();
            self.detector = Some(ContactDetector::fit(&refs, self.threshold)?);
            self.pending = Vec::new();
        }
        Ok(false)
    }
}

/// √30: the default scale of a model's validation error as the tactile σ. The ~30 pairs of one
/// step (k ∈ [10, 40)) share that step's image, so their errors are correlated; √30 makes them
/// count as one measurement when fully correlated.
pub const DEFAULT_SIGMA_SCALE: f64 = 5.477225575051661;

/// A validation error as a tactile σ: times `scale`, floored so that a near-perfect validation
/// fit does not become a hard constraint.
pub(crate) fn scale_sigma(sigma: [f64; 3], scale: f64) -> [f64; 3] {
    sigma.map(|v| (v * scale).max(1e-4))
}

/// The σ of learnt (and const) tactile factors.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TactileSigma {
    /// The tracker config's (the paper's `[1, 1, 1e-5]` by default).
    Paper,
    /// The model's RMS error on its validation pairs per contact class (recorded at training
    /// time) times this scale; classes where the network does not beat the constant prediction
    /// by 2× in rotation are dropped.
    Model(f64),
    /// The network's own σ for each pair (its uncertainty head, with the validation
    /// temperature), its variance inflated by the validated episode design effect of its class
    /// (how much the errors of one contact episode's pairs are shared), or, for a model
    /// without one, by `1 + (n − 1) ρ` for the n pairs of one step that share an image, ρ
    /// their validated error correlation. No class is dropped.
    Learned {
        /// Pairs one step adds (the tracker's tactile window `k_max − k_min`).
        pairs_per_step: usize,
    },
}

impl Default for TactileSigma {
    fn default() -> Self {
        TactileSigma::Model(DEFAULT_SIGMA_SCALE)
    }
}

impl TactileSigma {
    /// The default for `model`: its own σ when it has an uncertainty head, its validation
    /// error × √30 otherwise.
    pub fn default_for(model: &TactileModel) -> Self {
        if model.transform.config.uncertainty.is_some() {
            let (kmin, kmax) = crate::tracker::DEFAULT_TACTILE_WINDOW;
            TactileSigma::Learned {
                pairs_per_step: kmax - kmin,
            }
        } else {
            TactileSigma::default()
        }
    }
}

/// Tactile measurements from a trained model: features per step (pushed as frames arrive), the
/// network's `T_ij` on request, with the model's σ (per class, or per pair).
pub struct LearntTactile {
    model: Arc<TactileModel>,
    features: Vec<Option<Vec<f64>>>,
    classes: Vec<ContactClass>,
    failures: usize,
    /// σ per class index (`None`: the tracker config's).
    sigma_by_class: Vec<Option<[f64; 3]>>,
    /// Classes the network cannot measure.
    skip_class: Vec<bool>,
    /// Multipliers of the network's per-pair σ per class index (`None`: the per-class σ
    /// policy).
    pair_sigma_scale: Option<Vec<[f64; 3]>>,
    /// The σ of the last measurement, `(i, j, σ)`.
    last_sigma: Option<(usize, usize, [f64; 3])>,
}

impl LearntTactile {
    /// An empty history, with the model's default σ ([`TactileSigma::default_for`]).
    pub fn new(model: Arc<TactileModel>) -> Self {
        let sigma = TactileSigma::default_for(&model);
        Self::with_sigma(model, sigma)
    }

    /// An empty history with the given σ policy. [`TactileSigma::Learned`] on a model without
    /// an uncertainty head falls back to the default per-class policy.
    pub fn with_sigma(model: Arc<TactileModel>, sigma: TactileSigma) -> Self {
        let c = &model.transform.config;
        let classes = ContactClass::ALL.len();
        let mut pair_sigma_scale = None;
        let (sigma_by_class, skip_class) = match (sigma, &c.uncertainty) {
            (TactileSigma::Paper, _) => (vec![None; classes], vec![false; classes]),
            (TactileSigma::Learned { pairs_per_step }, Some(u)) => {
                let rho = u.shared_image_correlation.unwrap_or([1.0; 3]);
                let shared = rho.map(|r| correlation_inflation(r, pairs_per_step));
                let overall = u.design_effect.unwrap_or(shared);
                pair_sigma_scale = Some(
                    (0..classes)
                        .map(|k| {
                            let d = u.design_effect_by_class.get(k).copied().flatten();
                            let d = if c.class_conditioned { d } else { None };
                            d.unwrap_or(overall).map(f64::sqrt)
                        })
                        .collect(),
                );
                (vec![None; classes], vec![false; classes])
            }
            (TactileSigma::Model(scale), _) => per_class_sigma(c, scale),
            (TactileSigma::Learned { .. }, None) => per_class_sigma(c, DEFAULT_SIGMA_SCALE),
        };
        Self {
            model,
            features: Vec::new(),
            classes: Vec::new(),
            failures: 0,
            sigma_by_class,
            skip_class,
            pair_sigma_scale,
            last_sigma: None,
        }
    }
    /// Records step `t = len()`'s features (`None` out of contact) and contact class.
    pub fn push(&mut self, features: Option<Vec<f64>>, class: ContactClass) {
        self.features.push(features);
        self.classes.push(class);
    }

    /// Steps recorded.
    pub fn len(&self) -> usize {
        self.features.len()
    }

    /// Whether nothing was recorded.
    pub fn is_empty(&self) -> bool {
        self.features.is_empty()
    }

    /// Predictions that failed inside the network (no factor was added for them).
    pub fn failures(&self) -> usize {
        self.failures
    }
}

/// The per-class σ policy ([`TactileSigma::Model`]): σ and the classes to skip.
fn per_class_sigma(
    c: &touchtrack_learn::transform::TransformConfig,
    scale: f64,
) -> (Vec<Option<[f64; 3]>>, Vec<bool>) {
    let scaled = |s| scale_sigma(s, scale);
    let classes = ContactClass::ALL.len();
    let sigma = (0..classes)
        .map(|k| {
            c.residual_sigma_by_class
                .get(k)
                .copied()
                .flatten()
                .or(c.residual_sigma)
                .map(scaled)
        })
        .collect();
    // A class where the network does not beat the constant prediction by 2× in rotation
    // carries no tactile information (rect corners: the patch barely changes as the sensor
    // pivots about a vertex); its factors would mislead.
    let skip = (0..classes)
        .map(|k| {
            match (
                c.residual_sigma_by_class.get(k).copied().flatten(),
                c.const_residual_sigma_by_class.get(k).copied().flatten(),
            ) {
                (Some(n), Some(k)) => n[2] > 0.5 * k[2],
                _ => false,
            }
        })
        .collect();
    (sigma, skip)
}

impl TactileSource for LearntTactile {
    fn measure(&mut self, i: usize, j: usize) -> Option<TactileMeasurement> {
        let fi = self.features.get(i)?.as_ref()?;
        let fj = self.features.get(j)?.as_ref()?;
        let net = &self.model.transform;
        // A class-conditioned network relates two images of one contact class (as it was
        // trained); a class-free one any two.
        let (ci, cj) = (self.classes[i], self.classes[j]);
        if net.config.class_conditioned && (ci != cj || self.skip_class[ci.index()]) {
            return None;
        }
        self.last_sigma = None;
        match net.predict_with_sigma(fi, fj, ci) {
            Ok(p) => {
                let pose = Pose2::new(p.mean[0], p.mean[1], net.angle_of(&p.mean));
                if !pose.is_finite() {
                    self.failures += 1;
                    return None;
                }
                if let (Some(s), Some(scale)) = (p.sigma, &self.pair_sigma_scale) {
                    let scale = scale[ci.index()];
                    self.last_sigma = Some((i, j, std::array::from_fn(|k| s[k] * scale[k])));
                }
                Some(TactileMeasurement::Full(pose))
            }
            Err(_) => {
                self.failures += 1;
                None
            }
        }
    }

    fn gel_contact(&mut self, t: usize) -> Option<crate::GelContact> {
        let readout = self.model.transform.config.gel_contact.as_ref()?;
        let features = self.features.get(t)?.as_ref()?;
        let (angle, sigma, design_effect) = readout.read(features, *self.classes.get(t)?)?;
        // Its validation σ, the variance inflated by the episode's shared error (as a pair's).
        Some(crate::GelContact {
            point: [0.0, 0.0],
            normal_angle: angle,
            sigma: sigma * design_effect.sqrt(),
        })
    }

    fn sigma(&self, i: usize, j: usize) -> Option<[f64; 3]> {
        match self.last_sigma {
            Some((a, b, s)) if (a, b) == (i, j) => Some(s),
            _ => self.sigma_by_class[self.classes.get(i)?.index()],
        }
    }
}

/// One frame of the streaming API: the tactile image, the measured sensor pose, a timestamp,
/// and optionally the contact class (else the model's class from the image, else the shape's
/// default class).
#[derive(Clone, Copy, Debug)]
pub struct TouchFrame<'a> {
    /// Tactile image.
    pub image: &'a RgbImage,
    /// Measured sensor pose (robot kinematics).
    pub sensor: Pose2,
    /// Timestamp (s).
    pub time: f64,
    /// Contact class, when known.
    pub class: Option<ContactClass>,
}

/// Wall time of one [`TouchTracker::step`] (s), from the call with the image to the pose.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FrameTiming {
    /// The contact detector on the image.
    pub contact: f64,
    /// The feature encoder on the image (contact frames).
    pub features: f64,
    /// The tracker's step by stage: the transform network on the step's pairs and the factors
    /// (`factors`), the consistency check, the solver update, the estimate.
    pub tracker: crate::tracker::StepStages,
    /// The whole call.
    pub total: f64,
}

/// Tracking from raw frames with a learnt tactile model: contact detection on the image,
/// features, tactile factors, and the incremental update — what a robot program calls.
pub struct TouchTracker {
    tracker: Tracker,
    contact: ContactPerception,
    tactile: LearntTactile,
    class: ContactClass,
    shape: touchtrack_geometry::ShapeKind,
}

impl TouchTracker {
    /// A tracker for `shape`, using `model` (with its default σ, [`TactileSigma::default_for`]),
    /// starting at `initial_object`. The first [`BACKGROUND_FRAMES`] frames calibrate the
    /// contact detector; the sensor must not touch the object then.
    pub fn new(
        config: TrackerConfig,
        shape: Shape,
        model: Arc<TactileModel>,
        initial_object: Pose2,
    ) -> Result<Self, TrackError> {
        if !shape.is_valid() {
            return Err(TrackError::Invalid(format!("invalid shape {shape:?}")));
        }
        Ok(Self {
            tracker: Tracker::new(config, Arc::new(shape), initial_object)?,
            contact: ContactPerception::for_shape(&shape),
            tactile: LearntTactile::new(model),
            class: default_class(&shape),
            shape: shape.kind(),
        })
    }

    /// The underlying tracker (trajectory, solver).
    pub fn tracker(&self) -> &Tracker {
        &self.tracker
    }

    /// Adds one frame; returns the estimate of the current object pose.
    pub fn step(&mut self, frame: &TouchFrame) -> Result<StepResult, TrackError> {
        Ok(self.step_timed(frame)?.0)
    }

    /// The tactile σ policy of the learnt factors (the default: [`TactileSigma::default_for`]).
    pub fn with_tactile_sigma(mut self, sigma: TactileSigma) -> Self {
        self.tactile = LearntTactile::with_sigma(Arc::clone(&self.tactile.model), sigma);
        self
    }

    /// [`TouchTracker::step`], with where its wall time went: the image to the pose, every
    /// stage a robot's loop runs.
    pub fn step_timed(
        &mut self,
        frame: &TouchFrame,
    ) -> Result<(StepResult, FrameTiming), TrackError> {
        let entered = Instant::now();
        let tracker_frame = TrackerFrame {
            sensor: frame.sensor,
            contact: false,
            time: frame.time,
            new_episode: false,
        };
        // Reject a bad frame before the detector or the feature history change.
        self.tracker.check_frame(&tracker_frame)?;
        let contact = self.contact.observe(frame.image)?;
        let detected = Instant::now();
        let features = match (contact, self.contact.detector()) {
            (true, Some(d)) => Some(
                self.tactile
                    .model
                    .features
                    .features(&[frame.image], &d.mean)?
                    .remove(0),
            ),
            _ => None,
        };
        // The class given, else the image's (the model's classifier), else the shape's.
        let classifier = self
            .tactile
            .model
            .transform
            .config
            .class_from_image
            .as_ref();
        let class = match (frame.class, classifier, &features) {
            (Some(c), _, _) => c,
            (None, Some(c), Some(f)) => c.predict(f, self.shape),
            _ => self.class,
        };
        self.tactile.push(features, class);
        let featured = Instant::now();
        let step = self.tracker.step(
            &TrackerFrame {
                contact,
                ..tracker_frame
            },
            &mut self.tactile,
        )?;
        let timing = FrameTiming {
            contact: (detected - entered).as_secs_f64(),
            features: (featured - detected).as_secs_f64(),
            tracker: step.stages,
            total: entered.elapsed().as_secs_f64(),
        };
        Ok((step, timing))
    }
}
