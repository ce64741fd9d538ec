//! From recordings (either layout) to learning samples and training pairs.

use crate::contact::ContactDetector;
use crate::LearnError;
use image::RgbImage;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::Path;
use touchtrack_data::{
    ContactClass, ContactSource, Dataset, Layout, OpenOptions, Recording, Split,
};
use touchtrack_geometry::{Pose2, ShapeKind};

pub use touchtrack_data::compose::BACKGROUND_FRAMES;

/// Contact threshold on the outlier fraction, per class (docs/design.md §5: 1% disc, 10% rect/ellip in
/// the paper's data; ours are calibrated on the simulator's images).
pub fn default_contact_threshold(shape: ShapeKind) -> f64 {
    match shape {
        ShapeKind::Disc => 0.01,
        ShapeKind::Rect | ShapeKind::Ellip => 0.01,
    }
}

/// One contact frame.
#[derive(Clone, Debug)]
pub struct Sample {
    /// Sequence index in the dataset.
    pub seq: usize,
    /// Frame index in the sequence.
    pub frame: usize,
    /// Episode id.
    pub episode: usize,
    /// Contact class.
    pub class: ContactClass,
    /// The image.
    pub image: RgbImage,
    /// Truth: contact location on the gel (m), where the data records it (simulated).
    pub gel_u: Option<f64>,
    /// Truth: sensor pose in the object frame, `E = o⁻¹·e`.
    pub sensor_in_object: Pose2,
    /// Truth: the gel-contact readout's target ([`crate::gel_contact::normal_angle_target`];
    /// a recording's SDF grid, where it has one, agrees with its shape).
    pub normal_angle: Option<f64>,
}

/// One recording's part of a dataset.
#[derive(Clone, Debug)]
pub struct SequenceInfo {
    /// The file it came from.
    pub path: std::path::PathBuf,
    /// Its id in the dataset.
    pub id: String,
    /// Its shape.
    pub shape: ShapeKind,
    /// Background statistics (from its first frames, or the recording's `mean_std_img.json`).
    pub detector: ContactDetector,
    /// The split it belongs to.
    pub split: Split,
    /// Detector decisions per frame (precision / recall), where the images decide contact.
    pub detected: Option<Vec<bool>>,
    /// Truth contact flag per frame.
    pub truth: Vec<bool>,
}

/// Which pairs of one episode train the transform network.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct PairOptions {
    /// Smallest offset `k = j − i`.
    pub k_min: usize,
    /// Largest offset.
    pub k_max: usize,
    /// Frames skipped at each end of an episode.
    pub skip_ends: usize,
}

impl PairOptions {
    /// The paper's loader: k ∈ [10, 50], 2 frames skipped at each end of an episode (the
    /// default for paper-layout data).
    pub const PAPER: PairOptions = PairOptions {
        k_min: 10,
        k_max: 50,
        skip_ends: 2,
    };
    /// Ours: k ∈ [10, 40] (the tracker's window), no frame skipped (the default for `seq` data).
    pub const OURS: PairOptions = PairOptions {
        k_min: 10,
        k_max: 40,
        skip_ends: 0,
    };

    /// The default for a layout.
    pub fn for_layout(layout: Layout) -> PairOptions {
        match layout {
            Layout::Paper => PairOptions::PAPER,
            Layout::Seq => PairOptions::OURS,
        }
    }

    /// `k ∈ [min, max], skip N`, for reports.
    pub fn label(&self) -> String {
        format!(
            "k ∈ [{}, {}], {} frames skipped at each episode end",
            self.k_min, self.k_max, self.skip_ends
        )
    }
}

/// Contact samples of a dataset.
#[derive(Clone, Debug)]
pub struct TactileDataset {
    /// Image width and height.
    pub size: (u32, u32),
    /// Per recording.
    pub sequences: Vec<SequenceInfo>,
    /// Contact frames (truth contact flag).
    pub samples: Vec<Sample>,
}

/// The mean colour `[r, g, b]` (0–255) of a recording's contact-free background: its stored
/// one, or one fitted on its first contact-free frames. A tactile model records its training
/// data's, so that a sensor with another gel or lighting is noticed.
pub fn background_rgb(r: &Recording) -> Result<[f32; 3], LearnError> {
    let bg = match r.background.as_ref().and_then(|b| b.first()) {
        Some(b) => (**b).clone(),
        None => touchtrack_data::fit_background(r)?,
    };
    let mut sum = [0f64; 3];
    for px in bg.mean.chunks_exact(3) {
        for c in 0..3 {
            sum[c] += px[c] as f64;
        }
    }
    let n = (bg.mean.len() / 3).max(1) as f64;
    Ok(sum.map(|v| (v / n) as f32))
}

/// The contact detector of a recording: its stored background, or one fitted on its first
/// contact-free frames.
fn detector_of(r: &Recording) -> Result<ContactDetector, LearnError> {
    let threshold = default_contact_threshold(r.shape.kind());
    let bg = match r.background.as_ref().and_then(|b| b.first()) {
        Some(b) => (**b).clone(),
        None => touchtrack_data::fit_background(r)?,
    };
    Ok(ContactDetector::from_background(&bg, threshold))
}

impl TactileDataset {
    /// Opens the dataset at `dir` (either layout) and loads it.
    pub fn open(
        dir: &Path,
        opts: &OpenOptions,
        max_per_sequence: usize,
    ) -> Result<(Dataset, Self), LearnError> {
        let ds = touchtrack_data::open(dir, opts)?;
        let all: Vec<&Recording> = ds.recordings.iter().collect();
        let data = Self::load(&all, max_per_sequence)?;
        Ok((ds, data))
    }

    /// Loads `recordings`, keeping at most `max_per_sequence` contact frames of each (evenly
    /// spaced; 0 = all). Images must all have one size.
    pub fn load(recordings: &[&Recording], max_per_sequence: usize) -> Result<Self, LearnError> {
        if recordings.is_empty() {
            return Err(LearnError::Invalid("the dataset has no recordings".into()));
        }
        let loaded: Vec<(SequenceInfo, Vec<Sample>)> = recordings
            .par_iter()
            .enumerate()
            .map(|(si, r)| load_one(si, r, max_per_sequence))
            .collect::<Result<_, _>>()?;
        let size = (loaded[0].0.detector.width, loaded[0].0.detector.height);
        if let Some((info, _)) = loaded
            .iter()
            .find(|(i, _)| (i.detector.width, i.detector.height) != size)
        {
            return Err(LearnError::Invalid(format!(
                "{}: image size differs from the rest of the dataset",
                info.path.display()
            )));
        }
        let mut sequences = Vec::new();
        let mut samples = Vec::new();
        for (i, s) in loaded {
            sequences.push(i);
            samples.extend(s);
        }
        Ok(Self {
            size,
            sequences,
            samples,
        })
    }

    /// Indices of samples of one split, optionally one shape only.
    pub fn split(&self, split: Split, shape: Option<ShapeKind>) -> Vec<usize> {
        (0..self.samples.len())
            .filter(|&i| {
                let s = &self.sequences[self.samples[i].seq];
                s.split == split && shape.is_none_or(|k| s.shape == k)
            })
            .collect()
    }

    /// Background-subtracted image of sample `i` as CHW floats (÷ 32).
    pub fn normalized_image(&self, i: usize) -> Vec<f32> {
        let s = &self.samples[i];
        normalize_image(&s.image, &self.sequences[s.seq].detector.mean)
    }

    /// Training pairs `(i, j)` (sample indices, i before j) inside one episode with
    /// `k = frame_j − frame_i ∈ [k_min, k_max]`, among `subset`, without the episode's first
    /// and last `skip_ends` frames.
    pub fn pairs(&self, subset: &[usize], opts: &PairOptions) -> Vec<(usize, usize)> {
        let (k_min, k_max) = (opts.k_min, opts.k_max);
        let mut by_episode: std::collections::BTreeMap<(usize, usize), Vec<usize>> =
            Default::default();
        for &i in subset {
            let s = &self.samples[i];
            by_episode.entry((s.seq, s.episode)).or_default().push(i);
        }
        let mut out = Vec::new();
        for idx in by_episode.values() {
            let skip = opts.skip_ends.min(idx.len() / 2);
            let idx = &idx[skip..idx.len() - skip];
            for (a, &i) in idx.iter().enumerate() {
                for &j in &idx[a + 1..] {
                    let k = self.samples[j].frame - self.samples[i].frame;
                    if k > k_max {
                        break;
                    }
                    if k >= k_min {
                        out.push((i, j));
                    }
                }
            }
        }
        out
    }

    /// Contact detector precision and recall over every frame, per shape (recordings whose
    /// images decide contact only; the paper's layout records contact).
    pub fn contact_precision_recall(&self) -> Vec<(ShapeKind, f64, f64)> {
        let mut out = Vec::new();
        for k in [ShapeKind::Disc, ShapeKind::Rect, ShapeKind::Ellip] {
            let (mut p, mut t) = (Vec::new(), Vec::new());
            for s in self.sequences.iter().filter(|s| s.shape == k) {
                if let Some(d) = &s.detected {
                    p.extend(d);
                    t.extend(&s.truth);
                }
            }
            if !t.is_empty() {
                let (pr, rc) = crate::contact::precision_recall(&p, &t);
                out.push((k, pr, rc));
            }
        }
        out
    }
}

/// One recording's samples and detector.
fn load_one(
    si: usize,
    r: &Recording,
    max_per_sequence: usize,
) -> Result<(SequenceInfo, Vec<Sample>), LearnError> {
    let detector = detector_of(r)?;
    let contact: Vec<usize> = (0..r.len()).filter(|&i| r.contact[i]).collect();
    let keep: Vec<usize> = if max_per_sequence == 0 || contact.len() <= max_per_sequence {
        contact.clone()
    } else {
        (0..max_per_sequence)
            .map(|k| contact[k * contact.len() / max_per_sequence])
            .collect()
    };
    let detect = r.contact_source == ContactSource::Detect;
    let mut detected = Vec::with_capacity(if detect { r.len() } else { 0 });
    let mut samples = Vec::new();
    let mut keep_iter = keep.iter().peekable();
    for i in 0..r.len() {
        let wanted = keep_iter.peek() == Some(&&i);
        if !detect && !wanted {
            continue;
        }
        let img = r.image(i)?;
        if img.dimensions() != (detector.width, detector.height) {
            return Err(LearnError::Invalid(format!(
                "{}: frame {i} is {:?}, but its background is {}×{}",
                r.images[i].display(),
                img.dimensions(),
                detector.width,
                detector.height
            )));
        }
        if detect {
            detected.push(detector.is_contact(&img));
        }
        if wanted {
            keep_iter.next();
            let class = r.class[i].ok_or_else(|| {
                LearnError::Invalid(format!(
                    "{}: contact frame {i} has no class label",
                    r.source.display()
                ))
            })?;
            samples.push(Sample {
                seq: si,
                frame: i,
                episode: r.episode[i].unwrap_or(0),
                class,
                image: img,
                gel_u: r.gel_u.as_ref().and_then(|g| g[i]),
                sensor_in_object: r.object[i].between(&r.sensor[i]),
                normal_angle: crate::gel_contact::normal_angle_target(
                    &r.shape,
                    &r.object[i].between(&r.sensor[i]),
                ),
            });
        }
    }
    let info = SequenceInfo {
        path: r.source.clone(),
        id: r.id.clone(),
        shape: r.shape.kind(),
        detector,
        split: r.split,
        detected: detect.then_some(detected),
        truth: r.contact.clone(),
    };
    Ok((info, samples))
}

/// An image minus the mean contact-free image `background` (row-major RGB), as CHW floats ÷ 32:
/// the input normalisation of the auto-encoder.
pub fn normalize_image(image: &RgbImage, background: &[f32]) -> Vec<f32> {
    let (w, h) = (image.width() as usize, image.height() as usize);
    let raw = image.as_raw();
    let mut out = vec![0f32; 3 * w * h];
    for p in 0..(w * h).min(background.len() / 3) {
        for c in 0..3 {
            out[c * w * h + p] = (raw[3 * p + c] as f32 - background[3 * p + c]) / 32.0;
        }
    }
    out
}

/// `T_ij = E_i⁻¹·E_j` as the network's target `[tx, ty, cos θ, sin θ]`.
pub fn transform_target(ei: &Pose2, ej: &Pose2) -> [f32; 4] {
    let t = ei.between(ej);
    [
        t.x as f32,
        t.y as f32,
        t.theta.cos() as f32,
        t.theta.sin() as f32,
    ]
}
