//! Evaluation on simulated sequences (docs/design.md §8): every tracking mode on the same sequences, the
//! paper's smoothed error and the causal error at every step, per-update runtimes, and the
//! per-shape, per-mode summary.

pub use crate::object_sdf::object_sdf;
use crate::perception::{
    scale_sigma, ContactPerception, FrameTiming, LearntTactile, TouchFrame, TouchTracker,
};
use crate::tracker::{
    trajectory_error, ClassSigma, ConstTactile, NoTactile, OracleTactile, TactileSource, Tracker,
    TrackerConfig, TrackerFrame, TrajectoryError,
};
use crate::{GelContact, TactileMeasurement, TrackError};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::sync::Arc;
use touchtrack_data::{ContactClass, ContactSource, MeanStdImage, Recording};
use touchtrack_geometry::{wrap_angle, Pose2, Shape, ShapeKind};
use touchtrack_learn::model::TactileModel;

/// Where the tactile factors come from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Mode {
    /// No tactile factors (physics, geometry and kinematics only).
    NoTactile,
    /// The mean training target for every pair.
    Const,
    /// The trained network.
    Learnt,
    /// The true relative sensor pose.
    Oracle,
}

impl Mode {
    /// Every mode, in report order.
    pub const ALL: [Mode; 4] = [Mode::NoTactile, Mode::Const, Mode::Learnt, Mode::Oracle];

    /// Its name in files and on the command line.
    pub fn name(&self) -> &'static str {
        match self {
            Mode::NoTactile => "no-tactile",
            Mode::Const => "const",
            Mode::Learnt => "learnt",
            Mode::Oracle => "oracle",
        }
    }

    /// Parses a name.
    pub fn parse(s: &str) -> Option<Mode> {
        Mode::ALL.into_iter().find(|m| m.name() == s)
    }

    /// Whether the mode needs a trained model.
    pub fn needs_model(&self) -> bool {
        matches!(self, Mode::Const | Mode::Learnt)
    }
}

pub use crate::perception::TactileSigma;

/// What the sensor images of one sequence say: detected contact, features of contact frames,
/// contact classes. Shared by every mode.
#[derive(Clone, Debug)]
pub struct Perceived {
    /// Contact detector decision per frame.
    pub contact: Vec<bool>,
    /// Features of frames with detected contact (`None` elsewhere, or without a model).
    pub features: Vec<Option<Vec<f64>>>,
    /// Contact class per frame: from the image (see [`ClassSource`]), else the shape's
    /// default; the recorded label only with [`ClassSource::Labels`].
    pub classes: Vec<ContactClass>,
    /// Frames whose class was inferred where the recording has a label: how many, and how many
    /// of them agree with it (the labels score, they do not decide).
    pub class_checked: [usize; 2],
    /// Frames whose detected contact differs from the recording's (its truth where simulated).
    pub contact_disagreements: usize,
}

impl Perceived {
    /// Perception as the recording states it: its contact flags, no features, the shape's
    /// default class (for modes that read no image).
    pub fn as_recorded(rec: &Recording) -> Self {
        let n = rec.len();
        Perceived {
            contact: rec.contact.clone(),
            features: vec![None; n],
            classes: vec![ContactClass::default_for(&rec.shape); n],
            class_checked: [0, 0],
            contact_disagreements: 0,
        }
    }
}

/// Where a frame's contact class comes from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ClassSource {
    /// The image: the model's classifier where validation chose one (the shape's default
    /// class otherwise) — what a robot has.
    #[default]
    Image,
    /// The recording's labels (ground truth): the comparison.
    Labels,
}

/// What the sensor images of a recording say. Where the images decide contact, the contact
/// detector runs, calibrated on the first frames as [`ContactPerception`] does online; a
/// recording of contact episodes (the paper's layout) is in contact at every frame and its
/// features use its stored background. With a model, the features of every contact frame.
pub fn perceive(
    rec: &Recording,
    model: Option<&TactileModel>,
    class_source: ClassSource,
) -> Result<Perceived, TrackError> {
    if rec.is_empty() {
        return Err(TrackError::Invalid(format!(
            "{}: the recording has no frames",
            rec.source.display()
        )));
    }
    let (contact, features) = match &rec.background {
        Some(bg) => (vec![true; rec.len()], recorded_features(rec, bg, model)?),
        None => detected_features(rec, model)?,
    };
    let fallback = ContactClass::default_for(&rec.shape);
    let classifier = model.and_then(|m| m.transform.config.class_from_image.as_ref());
    let classes: Vec<ContactClass> = match class_source {
        ClassSource::Labels => rec.class.iter().map(|c| c.unwrap_or(fallback)).collect(),
        ClassSource::Image => features
            .iter()
            .map(|f| match (classifier, f) {
                (Some(c), Some(f)) => c.predict(f, rec.shape.kind()),
                _ => fallback,
            })
            .collect(),
    };
    let mut class_checked = [0, 0];
    for ((c, label), f) in classes.iter().zip(&rec.class).zip(&features) {
        if let (Some(label), Some(_), ClassSource::Image) = (label, f, class_source) {
            class_checked[0] += 1;
            class_checked[1] += (c == label) as usize;
        }
    }
    let contact_disagreements = contact
        .iter()
        .zip(&rec.contact)
        .filter(|(a, b)| a != b)
        .count();
    Ok(Perceived {
        contact,
        features,
        classes,
        class_checked,
        contact_disagreements,
    })
}

fn image_error(rec: &Recording, i: usize) -> impl FnOnce(TrackError) -> TrackError + '_ {
    move |e| TrackError::Invalid(format!("{}: {e}", rec.images[i].display()))
}

/// Per-frame features (`None` where there are none).
type Features = Vec<Option<Vec<f64>>>;

/// Contact by the detector; features of the frames it says are in contact.
fn detected_features(
    rec: &Recording,
    model: Option<&TactileModel>,
) -> Result<(Vec<bool>, Features), TrackError> {
    let mut detector = ContactPerception::for_shape(&rec.shape);
    let mut contact = Vec::with_capacity(rec.len());
    let mut images = Vec::new();
    for i in 0..rec.len() {
        let img = rec.image(i)?;
        let c = detector.observe(&img).map_err(image_error(rec, i))?;
        contact.push(c);
        if c {
            images.push((i, img));
        }
    }
    let mut features = vec![None; rec.len()];
    if let (Some(m), Some(d)) = (model, detector.detector()) {
        let refs: Vec<&image::RgbImage> = images.iter().map(|(_, i)| i).collect();
        for ((i, _), f) in images.iter().zip(m.features.features(&refs, &d.mean)?) {
            features[*i] = Some(f);
        }
    }
    Ok((contact, features))
}

/// Features of every frame against its recorded background.
fn recorded_features(
    rec: &Recording,
    backgrounds: &[Arc<MeanStdImage>],
    model: Option<&TactileModel>,
) -> Result<Features, TrackError> {
    let Some(m) = model else {
        return Ok(vec![None; rec.len()]);
    };
    let mut out = Vec::with_capacity(rec.len());
    // One batch per run of frames sharing a background (one per episode), so the network sees
    // batches as it does on the seq layout.
    let mut start = 0;
    while start < rec.len() {
        let bg = &backgrounds[start];
        let end = (start..rec.len())
            .find(|&i| !Arc::ptr_eq(&backgrounds[i], bg))
            .unwrap_or(rec.len());
        let images = (start..end)
            .map(|i| rec.image(i))
            .collect::<Result<Vec<_>, _>>()?;
        if let Some((k, img)) = images
            .iter()
            .enumerate()
            .find(|(_, img)| img.dimensions() != (bg.width, bg.height))
        {
            return Err(TrackError::Invalid(format!(
                "{}: the image is {}×{} but its background is {}×{}",
                rec.images[start + k].display(),
                img.width(),
                img.height(),
                bg.width,
                bg.height
            )));
        }
        let refs: Vec<&image::RgbImage> = images.iter().collect();
        out.extend(m.features.features(&refs, &bg.mean)?.into_iter().map(Some));
        start = end;
    }
    Ok(out)
}

/// One mode on one sequence.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SequenceRun {
    /// Sequence name (file stem).
    pub name: String,
    /// Recording id in its dataset.
    pub id: String,
    /// Shape.
    pub shape: ShapeKind,
    /// The shape's dimensions (for drawing).
    pub geometry: Shape,
    /// Mode.
    pub mode: Mode,
    /// True object poses.
    pub truth: Vec<Pose2>,
    /// Measured sensor poses.
    pub sensor: Vec<Pose2>,
    /// Smoothed estimate after the last step.
    pub estimate: Vec<Pose2>,
    /// Causal estimate: the pose of step t as estimated at step t.
    pub causal: Vec<Pose2>,
    /// Smoothed error after each step t (RMSE over 0..=t of the estimate held after step t).
    pub smoothed_error: Vec<TrajectoryError>,
    /// Causal error at each step: `[translation (m), |rotation| (rad)]`.
    pub causal_error: Vec<[f64; 2]>,
    /// Wall time of each incremental update (ms).
    pub update_ms: Vec<f64>,
    /// Variables relinearised / re-eliminated by each update.
    pub solver_work: Vec<[usize; 2]>,
    /// Each update's phases and dense work (the contact-step profile; not serialised).
    #[serde(skip)]
    pub update_profile: Vec<touchtrack_graph::UpdateProfile>,
    /// Detected contact per step.
    pub contact: Vec<bool>,
    /// Tactile factors added.
    pub tactile_factors: usize,
    /// Per step, whether the tactile stream disagreed with the physics at it (and was
    /// down-weighted).
    #[serde(default)]
    pub tactile_flagged: Vec<bool>,
    /// Per step, the causal error in the estimate's tangent space divided by the marginal σ
    /// of each component `[x, y, θ]` (`None` where the solver gave no covariance).
    pub causal_z: Vec<Option<[f64; 3]>>,
    /// The same for the smoothed trajectory after the last step, against every pose's
    /// marginal ([`Tracker::smoothed_covariances`]).
    pub smoothed_z: Vec<Option<[f64; 3]>>,
    /// Mean over the smoothed poses of the negative log-likelihood of the truth under each
    /// pose's 1-D marginals `[x, y, θ]` (summed over the components; `None` without them).
    #[serde(default)]
    pub smoothed_nll: Option<f64>,
    /// Every smoothed object pose's marginal covariance (tangent space `[x, y, θ]`) after the
    /// last step, from the Bayes tree (`None` where the solver gave none).
    #[serde(default)]
    pub smoothed_covariance: Vec<Option<[[f64; 3]; 3]>>,
}

impl SequenceRun {
    /// Steps at which the tactile stream was flagged.
    pub fn tactile_flagged_steps(&self) -> usize {
        self.tactile_flagged.iter().filter(|&&f| f).count()
    }

    /// Final smoothed error (the paper's metric).
    pub fn final_smoothed(&self) -> TrajectoryError {
        self.smoothed_error.last().copied().unwrap_or_default()
    }

    /// RMSE over the sequence of the causal errors.
    pub fn causal_rmse(&self) -> TrajectoryError {
        trajectory_error(&self.causal, &self.truth)
    }
}

struct Counting<'a> {
    inner: &'a mut dyn TactileSource,
    count: usize,
}

impl TactileSource for Counting<'_> {
    fn measure(&mut self, i: usize, j: usize) -> Option<TactileMeasurement> {
        let m = self.inner.measure(i, j);
        self.count += m.is_some() as usize;
        m
    }
    fn sigma(&self, i: usize, j: usize) -> Option<[f64; 3]> {
        self.inner.sigma(i, j)
    }
    fn gel_contact(&mut self, t: usize) -> Option<crate::GelContact> {
        self.inner.gel_contact(t)
    }
}

/// Tracks one sequence in one mode. `model` is needed by `const` (its mean training target) and
/// `learnt`; `configure` may adjust the default tracker settings.
pub fn run_sequence(
    seq: &Recording,
    perceived: &Perceived,
    mode: Mode,
    model: Option<&Arc<TactileModel>>,
    tactile_sigma: TactileSigma,
    configure: &dyn Fn(&mut TrackerConfig, &Recording),
) -> Result<SequenceRun, TrackError> {
    run_sequence_tracker(
        seq,
        perceived,
        mode,
        model,
        tactile_sigma,
        configure,
        Marginals::Score,
    )
    .map(|(run, _)| run)
}

/// Whether a run computes and scores the smoothed trajectory's marginal covariances (one
/// pass over the Bayes tree at the end: what a fit's inner loop, which reads only the
/// estimate, does not need).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Marginals {
    /// Computed, standardised against the truth ([`SequenceRun::smoothed_z`]).
    Score,
    /// Left out: the run's covariances and standardised errors are empty.
    Skip,
}

/// [`run_sequence`], and the tracker as it stands after the last step (its graph, for what
/// is computed from the whole run: `params::log_rmse_sensitivity`).
pub fn run_sequence_tracker(
    seq: &Recording,
    perceived: &Perceived,
    mode: Mode,
    model: Option<&Arc<TactileModel>>,
    tactile_sigma: TactileSigma,
    configure: &dyn Fn(&mut TrackerConfig, &Recording),
    marginals: Marginals,
) -> Result<(SequenceRun, Tracker), TrackError> {
    // 1. Perception must cover the recording.
    let n = seq.len();
    if n == 0 || perceived.contact.len() != n || perceived.classes.len() != n {
        return Err(TrackError::Invalid(format!(
            "{}: {} frames, but perception covers {}",
            seq.source.display(),
            n,
            perceived.contact.len()
        )));
    }
    // 2. The mode's tactile source and the tracker's settings.
    let mut config = tracker_config(seq);
    let sdf = object_sdf(seq)?;
    let mut source = tactile_source(seq, perceived, mode, model, tactile_sigma, sdf.as_ref())?;
    if mode == Mode::Const {
        source = const_sigma_policy(source, &mut config, perceived, model, tactile_sigma);
    }
    configure(&mut config, seq);
    // 3. Online, step by step, scored as it goes.
    let mut tracker = Tracker::new(config, sdf, seq.object[0])?;
    let mut counting = Counting {
        inner: source.as_mut(),
        count: 0,
    };
    let mut out = SequenceRun::empty(seq, perceived, mode);
    let smoothed_every = n.div_ceil(SMOOTHED_ERROR_SAMPLES).max(1);
    for t in 0..n {
        let frame = TrackerFrame {
            sensor: seq.sensor_measured[t],
            contact: perceived.contact[t],
            time: t as f64 / seq.rate_hz,
            new_episode: new_episode(seq, t),
        };
        let step = tracker
            .step(&frame, &mut counting)
            .map_err(|e| TrackError::Invalid(format!("{}: step {t}: {e}", seq.source.display())))?;
        out.record_step(&step, t);
        // The whole smoothed trajectory is O(t) to read: on long streams it is scored every
        // `smoothed_every` steps (and at the last), the value held in between.
        if t % smoothed_every == 0 || t + 1 == n {
            let est = tracker.trajectory();
            out.smoothed_error
                .push(trajectory_error(&est, &out.truth[..=t]));
            if t + 1 == n {
                out.estimate = est;
            }
        } else {
            let last = out.smoothed_error.last().copied().unwrap_or_default();
            out.smoothed_error.push(last);
        }
    }
    // 4. The smoothed trajectory's marginals, standardised against the truth.
    out.tactile_factors = counting.count;
    if marginals == Marginals::Score {
        out.score_smoothed(tracker.smoothed_covariances());
    }
    Ok((out, tracker))
}

/// The tactile measurements of `mode`: none, the truth's, the mean training target's, or the
/// network's on the perceived features.
fn tactile_source(
    r: &Recording,
    perceived: &Perceived,
    mode: Mode,
    model: Option<&Arc<TactileModel>>,
    tactile_sigma: TactileSigma,
    sdf: &dyn crate::factors::SignedDistance,
) -> Result<Box<dyn TactileSource>, TrackError> {
    let need = |what: &str| {
        TrackError::Invalid(format!(
            "mode {} needs a trained model ({what})",
            mode.name()
        ))
    };
    Ok(match mode {
        Mode::NoTactile => Box::new(NoTactile),
        Mode::Oracle => {
            let sensor_in_object: Vec<Pose2> = r
                .object
                .iter()
                .zip(&r.sensor)
                .map(|(o, e)| o.between(e))
                .collect();
            let gel_contact = sensor_in_object
                .iter()
                .zip(&perceived.contact)
                .map(|(s, &c)| {
                    c.then(|| GelContact::truth(sdf, s, ORACLE_GEL_SIGMA))
                        .flatten()
                })
                .collect();
            Box::new(OracleTactile {
                sensor_in_object,
                sigma: oracle_sigma(tactile_sigma),
                gel_contact,
            })
        }
        Mode::Const => {
            let m = model.ok_or_else(|| need("its mean training target"))?;
            let t = m
                .transform
                .config
                .mean_target
                .ok_or_else(|| need("the model has no mean training target; retrain it"))?;
            Box::new(ConstTactile(TactileMeasurement::Full(Pose2::new(
                t[0],
                t[1],
                t[3].atan2(t[2]),
            ))))
        }
        Mode::Learnt => {
            let m = model.ok_or_else(|| need("the network"))?;
            let mut l = LearntTactile::with_sigma(Arc::clone(m), tactile_sigma);
            for (f, c) in perceived.features.iter().zip(&perceived.classes) {
                l.push(f.clone(), *c);
            }
            Box::new(l)
        }
    })
}

/// σ of the oracle's gel-contact reading (rad): the truth's, at 0.06°.
pub const ORACLE_GEL_SIGMA: f64 = 1e-3;

/// The oracle gets the σ policy of the network it stands in for: under the paper's σ the
/// config's (rotation only), otherwise its own validation error — none — floored as a
/// network's is, so a perfect measurement is not treated as worse than a learnt one.
fn oracle_sigma(tactile_sigma: TactileSigma) -> Option<[f64; 3]> {
    match tactile_sigma {
        TactileSigma::Paper => None,
        TactileSigma::Model(scale) => Some(scale_sigma([0.0; 3], scale)),
        TactileSigma::Learned { .. } => Some(scale_sigma([0.0; 3], 1.0)),
    }
}

/// The const baseline gets the same σ policy as the network: its own validation errors, per
/// class, at the policy's scale (none under the paper's σ).
fn const_sigma_policy(
    source: Box<dyn TactileSource>,
    config: &mut TrackerConfig,
    perceived: &Perceived,
    model: Option<&Arc<TactileModel>>,
    tactile_sigma: TactileSigma,
) -> Box<dyn TactileSource> {
    let const_scale = match tactile_sigma {
        TactileSigma::Model(scale) => Some(scale),
        // The const baseline has no per-pair σ: it gets the default per-class policy.
        TactileSigma::Learned { .. } => Some(crate::perception::DEFAULT_SIGMA_SCALE),
        TactileSigma::Paper => None,
    };
    let (Some(scale), Some(m)) = (const_scale, model) else {
        return source;
    };
    let c = &m.transform.config;
    let scaled = |s| scale_sigma(s, scale);
    if let Some(s) = c.const_residual_sigma {
        config.sigmas.tactile = scaled(s);
    }
    Box::new(ClassSigma {
        inner: source,
        class_of_step: perceived.classes.iter().map(|c| c.index()).collect(),
        sigma_by_class: c
            .const_residual_sigma_by_class
            .iter()
            .map(|s| s.map(scaled))
            .collect(),
    })
}

impl SequenceRun {
    /// A run of `mode` on `seq` before its first step.
    fn empty(seq: &Recording, perceived: &Perceived, mode: Mode) -> Self {
        let n = seq.len();
        SequenceRun {
            name: seq.name(),
            id: seq.id.clone(),
            shape: seq.shape.kind(),
            geometry: seq.shape,
            mode,
            truth: seq.object.clone(),
            sensor: seq.sensor_measured.clone(),
            estimate: Vec::new(),
            causal: Vec::with_capacity(n),
            smoothed_error: Vec::with_capacity(n),
            causal_error: Vec::with_capacity(n),
            update_ms: Vec::with_capacity(n),
            solver_work: Vec::with_capacity(n),
            update_profile: Vec::with_capacity(n),
            contact: perceived.contact.clone(),
            tactile_factors: 0,
            tactile_flagged: Vec::with_capacity(n),
            causal_z: Vec::with_capacity(n),
            smoothed_z: Vec::new(),
            smoothed_nll: None,
            smoothed_covariance: Vec::new(),
        }
    }

    /// Step `t`'s online estimate, its error against the truth, and the solver's figures.
    fn record_step(&mut self, step: &crate::tracker::StepResult, t: usize) {
        let truth = self.truth[t];
        self.update_ms.push(step.seconds * 1e3);
        self.tactile_flagged.push(step.tactile_flagged);
        self.causal_z.push(
            step.covariance
                .map(|c| standardised(&step.object, &truth, &c)),
        );
        self.solver_work
            .push([step.relinearized, step.reeliminated]);
        self.update_profile.push(step.update_profile);
        self.causal.push(step.object);
        self.causal_error.push([
            ((step.object.x - truth.x).powi(2) + (step.object.y - truth.y).powi(2)).sqrt(),
            wrap_angle(step.object.theta - truth.theta).abs(),
        ]);
    }

    /// The smoothed trajectory's marginals, standardised against the truth, and their NLL.
    fn score_smoothed(&mut self, covariances: Vec<Option<[[f64; 3]; 3]>>) {
        self.smoothed_z = self
            .estimate
            .iter()
            .zip(&self.truth)
            .zip(&covariances)
            .map(|((e, t), c)| c.map(|c| standardised(e, t, &c)))
            .collect();
        self.smoothed_nll = mean_nll(&self.smoothed_z, &covariances);
        self.smoothed_covariance = covariances;
    }
}

/// Whether step `t` starts a new contact episode, from what a robot has: on a recording of
/// contact frames only (the paper's layout) its own episode boundaries; otherwise never
/// given — the tracker starts an episode where the detected contact resumes after a break.
fn new_episode(r: &Recording, t: usize) -> bool {
    match r.contact_source {
        ContactSource::Recorded => {
            t > 0 && r.episode[t].is_some() && r.episode[t] != r.episode[t - 1]
        }
        ContactSource::Detect => false,
    }
}

/// The tracker's settings for `rec` before any mode's: c from its shape, the kinematic
/// prior as tight as the data says its poses are, never tighter.
pub fn tracker_config(rec: &Recording) -> TrackerConfig {
    let config = TrackerConfig::new(rec.shape.limit_surface_ratio());
    match rec.sensor_noise {
        Some(noise) => config.with_sensor_noise(noise),
        None => config,
    }
}

/// One recording tracked online, frame by frame, as a robot's loop runs it: each image, its
/// sensor pose and time handed to [`TouchTracker::step_timed`] (contact detection, features,
/// the transform network, factors, gating, update, estimate), every stage timed.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct FrameTimes {
    /// Per frame: whether the detector said contact.
    pub contact: Vec<bool>,
    /// Per frame: where the time went (s).
    pub timing: Vec<FrameTiming>,
}

/// Times every frame of `rec` through a [`TouchTracker`] with `model` and `config`, images
/// decoded beforehand (a robot receives them in memory). The class is not given: the tracker
/// uses the shape's, as it would online. Needs a recording whose images decide contact (the
/// `seq` layout: the detector calibrates on its first frames).
pub fn time_frames(
    rec: &Recording,
    model: &Arc<TactileModel>,
    sigma: TactileSigma,
    config: TrackerConfig,
) -> Result<FrameTimes, TrackError> {
    if rec.background.is_some() || rec.is_empty() {
        return Err(TrackError::Invalid(format!(
            "{}: per-frame timing needs a whole recording whose images decide contact",
            rec.source.display()
        )));
    }
    let images = (0..rec.len())
        .map(|i| rec.image(i))
        .collect::<Result<Vec<_>, _>>()?;
    let mut tracker = TouchTracker::new(config, rec.shape, Arc::clone(model), rec.object[0])?
        .with_tactile_sigma(sigma);
    let mut out = FrameTimes::default();
    for (t, image) in images.iter().enumerate() {
        let frame = TouchFrame {
            image,
            sensor: rec.sensor_measured[t],
            time: t as f64 / rec.rate_hz,
            class: None,
        };
        let (step, timing) = tracker
            .step_timed(&frame)
            .map_err(|e| TrackError::Invalid(format!("{}: step {t}: {e}", rec.source.display())))?;
        out.contact.push(step.contact);
        out.timing.push(timing);
    }
    Ok(out)
}

/// One stage's seconds of a frame.
type Stage = dyn Fn(&FrameTiming) -> f64;

/// Per-frame wall time (ms) over frames, all and in contact, and by stage.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FrameFigures {
    /// Frames timed.
    pub timed_frames: usize,
    /// Of them in (detected) contact.
    pub timed_contact_frames: usize,
    /// Image to pose, median over every frame (ms).
    pub frame_ms_median: f64,
    /// Its 99th percentile.
    pub frame_ms_p99: f64,
    /// Its maximum.
    pub frame_ms_max: f64,
    /// Image to pose over contact frames, median (ms).
    pub frame_ms_contact_median: f64,
    /// Its 99th percentile.
    pub frame_ms_contact_p99: f64,
    /// Its maximum.
    pub frame_ms_contact_max: f64,
    /// The solver update alone over contact frames, median (ms).
    pub update_ms_contact_median: f64,
    /// Its 99th percentile.
    pub update_ms_contact_p99: f64,
    /// Per stage (`contact`, `features`, `factors`, `shadow`, `update`, `finish`): median and
    /// p99 over contact frames (ms).
    pub stages_ms_contact: BTreeMap<String, [f64; 2]>,
}

impl FrameFigures {
    /// The figures of `runs`.
    pub fn of(runs: &[&FrameTimes]) -> FrameFigures {
        let all: Vec<&FrameTiming> = runs.iter().flat_map(|r| &r.timing).collect();
        let contact: Vec<&FrameTiming> = runs
            .iter()
            .flat_map(|r| r.timing.iter().zip(&r.contact))
            .filter(|(_, c)| **c)
            .map(|(t, _)| t)
            .collect();
        let ms = |v: &[&FrameTiming], f: &dyn Fn(&FrameTiming) -> f64| -> Vec<f64> {
            v.iter().map(|t| f(t) * 1e3).collect()
        };
        let max = |v: &[f64]| v.iter().copied().fold(f64::NAN, f64::max);
        let total = ms(&all, &|t| t.total);
        let total_contact = ms(&contact, &|t| t.total);
        let update_contact = ms(&contact, &|t| t.tracker.update);
        let stages: [(&str, &Stage); 6] = [
            ("contact", &|t| t.contact),
            ("features", &|t| t.features),
            ("factors", &|t| t.tracker.factors),
            ("shadow", &|t| t.tracker.shadow),
            ("update", &|t| t.tracker.update),
            ("finish", &|t| t.tracker.finish),
        ];
        FrameFigures {
            timed_frames: all.len(),
            timed_contact_frames: contact.len(),
            frame_ms_median: quantile(&total, 0.5),
            frame_ms_p99: quantile(&total, 0.99),
            frame_ms_max: max(&total),
            frame_ms_contact_median: quantile(&total_contact, 0.5),
            frame_ms_contact_p99: quantile(&total_contact, 0.99),
            frame_ms_contact_max: max(&total_contact),
            update_ms_contact_median: quantile(&update_contact, 0.5),
            update_ms_contact_p99: quantile(&update_contact, 0.99),
            stages_ms_contact: stages
                .iter()
                .map(|(name, f)| {
                    let v = ms(&contact, *f);
                    (name.to_string(), [quantile(&v, 0.5), quantile(&v, 0.99)])
                })
                .collect(),
        }
    }
}

/// The smoothed error is scored at about this many steps of a sequence (every step up to
/// this length), the final step always.
pub const SMOOTHED_ERROR_SAMPLES: usize = 2000;

/// Median and interquartile range.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Spread {
    /// Median.
    pub median: f64,
    /// 25th percentile.
    pub q25: f64,
    /// 75th percentile.
    pub q75: f64,
}

pub use crate::stats::quantile;

impl Spread {
    /// Of a sample.
    pub fn of(values: &[f64]) -> Self {
        Self {
            median: quantile(values, 0.5),
            q25: quantile(values, 0.25),
            q75: quantile(values, 0.75),
        }
    }
}

/// Final-step figures of one shape and mode over its sequences (mm and degrees).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ModeSummary {
    /// Sequences.
    pub sequences: usize,
    /// Smoothed Euclidean translation RMSE (mm), median.
    pub rmse_trans_mm_median: f64,
    /// Its interquartile range.
    pub rmse_trans_mm_iqr: [f64; 2],
    /// The paper's per-axis smoothed translation RMSE (mm), median.
    pub rmse_trans_axis_mm_median: f64,
    /// Its interquartile range.
    pub rmse_trans_axis_mm_iqr: [f64; 2],
    /// Smoothed rotation RMSE (degrees), median.
    pub rmse_rot_deg_median: f64,
    /// Its interquartile range.
    pub rmse_rot_deg_iqr: [f64; 2],
    /// Causal Euclidean translation RMSE (mm), median.
    pub causal_trans_mm_median: f64,
    /// Causal rotation RMSE (degrees), median.
    pub causal_rot_deg_median: f64,
    /// Mean tactile factors per sequence.
    pub tactile_factors_mean: f64,
    /// Sequences in which the tactile stream was flagged (disagreeing with the physics).
    #[serde(default)]
    pub tactile_flagged_sequences: usize,
    /// Mean steps per sequence at which it was flagged and down-weighted.
    #[serde(default)]
    pub tactile_flagged_steps_mean: f64,
    /// Fraction of causal poses (all steps of all sequences) whose error lies within 1σ of
    /// the solver's marginal, per component `[x, y, θ]` (Gaussian: 0.683).
    #[serde(default)]
    pub causal_within_1sigma: [f64; 3],
    /// The same within 2σ (Gaussian: 0.954).
    #[serde(default)]
    pub causal_within_2sigma: [f64; 3],
    /// Fraction of smoothed poses (the trajectory after the last step) within 1σ of their
    /// marginal, per component.
    #[serde(default)]
    pub smoothed_within_1sigma: [f64; 3],
    /// The same within 2σ.
    #[serde(default)]
    pub smoothed_within_2sigma: [f64; 3],
}

/// The error of `estimate` against `truth` in the estimate's tangent space, per component in
/// units of the marginal σ of `covariance`.
fn standardised(estimate: &Pose2, truth: &Pose2, covariance: &[[f64; 3]; 3]) -> [f64; 3] {
    let e = estimate.local(truth);
    std::array::from_fn(|k| e[k] / covariance[k][k].max(f64::MIN_POSITIVE).sqrt())
}

/// Mean over poses of `Σ_c ½ z_c² + ln σ_c` (the 1-D Gaussian NLL up to a constant).
fn mean_nll(zs: &[Option<[f64; 3]>], covariances: &[Option<[[f64; 3]; 3]>]) -> Option<f64> {
    let per: Vec<f64> = zs
        .iter()
        .zip(covariances)
        .filter_map(|(z, c)| {
            let (z, c) = (z.as_ref()?, c.as_ref()?);
            Some(
                (0..3)
                    .map(|k| 0.5 * z[k] * z[k] + 0.5 * c[k][k].max(f64::MIN_POSITIVE).ln())
                    .sum::<f64>(),
            )
        })
        .collect();
    (!per.is_empty()).then(|| per.iter().sum::<f64>() / per.len() as f64)
}

/// The standardised errors a coverage is taken over.
type Standardised = fn(&SequenceRun) -> &[Option<[f64; 3]>];

/// Fraction of the standardised errors `zs` of `runs` within `k` σ, per component.
fn coverage(runs: &[&SequenceRun], k: f64, zs: Standardised) -> [f64; 3] {
    let zs: Vec<[f64; 3]> = runs
        .iter()
        .flat_map(|r| zs(r).iter().flatten().copied())
        .collect();
    std::array::from_fn(|c| {
        let inside = zs.iter().filter(|z| z[c].abs() <= k).count();
        inside as f64 / zs.len().max(1) as f64
    })
}

/// The summary of an evaluation.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct EvalSummary {
    /// Per shape name, per mode name.
    pub shapes: BTreeMap<String, BTreeMap<String, ModeSummary>>,
    /// Update time over every step of every run (ms), median.
    pub runtime_ms_median: f64,
    /// 99th percentile.
    pub runtime_ms_p99: f64,
    /// Maximum.
    pub runtime_ms_max: f64,
    /// Updates timed.
    pub updates: usize,
    /// Update time over the steps in (detected) contact only (ms), median.
    pub runtime_ms_contact_median: f64,
    /// Its 99th percentile.
    pub runtime_ms_contact_p99: f64,
    /// Every run's own figures, in run order: which recordings make a median.
    #[serde(default)]
    pub per_recording: Vec<RecordingScore>,
}

/// One recording's figures in one mode (the runs behind [`ModeSummary`]'s medians).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct RecordingScore {
    /// Recording id in its dataset.
    pub id: String,
    /// Shape name.
    pub shape: String,
    /// Mode name.
    pub mode: String,
    /// Smoothed Euclidean translation RMSE (mm).
    pub rmse_trans_mm: f64,
    /// Smoothed rotation RMSE (°).
    pub rmse_rot_deg: f64,
    /// Causal Euclidean translation RMSE (mm).
    pub causal_trans_mm: f64,
    /// Causal rotation RMSE (°).
    pub causal_rot_deg: f64,
}

impl RecordingScore {
    fn of(r: &SequenceRun) -> RecordingScore {
        let (f, c) = (r.final_smoothed(), r.causal_rmse());
        RecordingScore {
            id: r.id.clone(),
            shape: shape_name(r.shape).to_string(),
            mode: r.mode.name().to_string(),
            rmse_trans_mm: f.trans_euclidean * 1e3,
            rmse_rot_deg: f.rot.to_degrees(),
            causal_trans_mm: c.trans_euclidean * 1e3,
            causal_rot_deg: c.rot.to_degrees(),
        }
    }
}

/// Lower-case shape name.
pub fn shape_name(k: ShapeKind) -> &'static str {
    match k {
        ShapeKind::Disc => "disc",
        ShapeKind::Rect => "rect",
        ShapeKind::Ellip => "ellip",
    }
}

/// Summarises runs per shape and mode.
pub fn summarize(runs: &[SequenceRun]) -> EvalSummary {
    let mut groups: BTreeMap<(String, Mode), Vec<&SequenceRun>> = BTreeMap::new();
    for r in runs {
        groups
            .entry((shape_name(r.shape).to_string(), r.mode))
            .or_default()
            .push(r);
    }
    let mut shapes: BTreeMap<String, BTreeMap<String, ModeSummary>> = BTreeMap::new();
    for ((shape, mode), rs) in groups {
        let f: Vec<TrajectoryError> = rs.iter().map(|r| r.final_smoothed()).collect();
        let c: Vec<TrajectoryError> = rs.iter().map(|r| r.causal_rmse()).collect();
        let mm = |v: Vec<f64>| Spread::of(&v.iter().map(|x| x * 1e3).collect::<Vec<_>>());
        let deg = |v: Vec<f64>| Spread::of(&v.iter().map(|x| x.to_degrees()).collect::<Vec<_>>());
        let te = mm(f.iter().map(|e| e.trans_euclidean).collect());
        let ta = mm(f.iter().map(|e| e.trans_per_axis).collect());
        let ro = deg(f.iter().map(|e| e.rot).collect());
        shapes.entry(shape).or_default().insert(
            mode.name().to_string(),
            ModeSummary {
                sequences: rs.len(),
                rmse_trans_mm_median: te.median,
                rmse_trans_mm_iqr: [te.q25, te.q75],
                rmse_trans_axis_mm_median: ta.median,
                rmse_trans_axis_mm_iqr: [ta.q25, ta.q75],
                rmse_rot_deg_median: ro.median,
                rmse_rot_deg_iqr: [ro.q25, ro.q75],
                causal_trans_mm_median: mm(c.iter().map(|e| e.trans_euclidean).collect()).median,
                causal_rot_deg_median: deg(c.iter().map(|e| e.rot).collect()).median,
                tactile_factors_mean: rs.iter().map(|r| r.tactile_factors as f64).sum::<f64>()
                    / rs.len() as f64,
                causal_within_1sigma: coverage(&rs, 1.0, |r| &r.causal_z[..]),
                causal_within_2sigma: coverage(&rs, 2.0, |r| &r.causal_z[..]),
                smoothed_within_1sigma: coverage(&rs, 1.0, |r| &r.smoothed_z[..]),
                smoothed_within_2sigma: coverage(&rs, 2.0, |r| &r.smoothed_z[..]),
                tactile_flagged_sequences: rs
                    .iter()
                    .filter(|r| r.tactile_flagged_steps() > 0)
                    .count(),
                tactile_flagged_steps_mean: rs
                    .iter()
                    .map(|r| r.tactile_flagged_steps() as f64)
                    .sum::<f64>()
                    / rs.len() as f64,
            },
        );
    }
    let times: Vec<f64> = runs
        .iter()
        .flat_map(|r| r.update_ms.iter().copied())
        .collect();
    let contact: Vec<f64> = runs
        .iter()
        .flat_map(|r| {
            r.update_ms
                .iter()
                .zip(&r.contact)
                .filter(|(_, c)| **c)
                .map(|(t, _)| *t)
        })
        .collect();
    EvalSummary {
        runtime_ms_contact_median: quantile(&contact, 0.5),
        runtime_ms_contact_p99: quantile(&contact, 0.99),
        shapes,
        runtime_ms_median: quantile(&times, 0.5),
        runtime_ms_p99: quantile(&times, 0.99),
        runtime_ms_max: times.iter().copied().fold(f64::NAN, f64::max),
        updates: times.len(),
        per_recording: runs.iter().map(RecordingScore::of).collect(),
    }
}
