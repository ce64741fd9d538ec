//! From `seq` datasets to learning samples and training pairs.

use crate::contact::ContactDetector;
use crate::LearnError;
use image::RgbImage;
use rayon::prelude::*;
use std::path::Path;
use touchtrack_geometry::{Pose2, ShapeKind};
use touchtrack_sim::dataset::read_seq_dataset;
use touchtrack_sim::ContactClass;

/// Frames at the start of a sequence used for background statistics (2 s at 30 Hz).
pub const BACKGROUND_FRAMES: usize = 60;

/// Contact threshold on the outlier fraction, per class (SPEC §5: 1% disc, 10% rect/ellip in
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
    /// Truth: contact location on the gel (m).
    pub gel_u: f64,
    /// Truth: sensor pose in the object frame, `E = o⁻¹·e`.
    pub sensor_in_object: Pose2,
}

/// One sequence's part of a dataset.
#[derive(Clone, Debug)]
pub struct SequenceInfo {
    /// The JSON it came from.
    pub path: std::path::PathBuf,
    /// Its shape.
    pub shape: ShapeKind,
    /// Background statistics from its first frames.
    pub detector: ContactDetector,
    /// Validation sequences are the odd ones (as `simulate` splits them).
    pub validation: bool,
    /// Detector decisions and truth for every frame (precision / recall).
    pub detected: Vec<bool>,
    /// Truth contact flag per frame.
    pub truth: Vec<bool>,
}

/// Contact samples of a dataset folder.
#[derive(Clone, Debug)]
pub struct TactileDataset {
    /// Image width and height.
    pub size: (u32, u32),
    /// Per sequence.
    pub sequences: Vec<SequenceInfo>,
    /// Contact frames (truth contact flag).
    pub samples: Vec<Sample>,
}

impl TactileDataset {
    /// Loads every sequence under `dir`, keeping at most `max_per_sequence` contact frames of
    /// each (evenly spaced; 0 = all). Images must all have one size.
    pub fn load(dir: &Path, max_per_sequence: usize) -> Result<Self, LearnError> {
        let seqs = read_seq_dataset(dir)?;
        let loaded: Vec<(SequenceInfo, Vec<Sample>)> = seqs
            .par_iter()
            .enumerate()
            .map(|(si, s)| -> Result<_, LearnError> {
                let f = &s.json;
                let r = &s.record;
                let bg_idx: Vec<usize> = (0..r.len().min(BACKGROUND_FRAMES))
                    .filter(|&i| r.contact_flag[i] == 0)
                    .collect();
                if bg_idx.len() < 2 {
                    return Err(LearnError::Invalid(format!(
                        "{}: fewer than 2 contact-free frames in the first 2 s",
                        f.display()
                    )));
                }
                let bg: Vec<RgbImage> = bg_idx
                    .iter()
                    .map(|&i| s.image(i))
                    .collect::<Result<_, _>>()?;
                let refs: Vec<&RgbImage> = bg.iter().collect();
                let detector =
                    ContactDetector::fit(&refs, default_contact_threshold(r.shape.kind()))?;
                let mut detected = Vec::with_capacity(r.len());
                let mut samples = Vec::new();
                let contact: Vec<usize> =
                    (0..r.len()).filter(|&i| r.contact_flag[i] == 1).collect();
                let keep: Vec<usize> = if max_per_sequence == 0 || contact.len() <= max_per_sequence
                {
                    contact.clone()
                } else {
                    (0..max_per_sequence)
                        .map(|k| contact[k * contact.len() / max_per_sequence])
                        .collect()
                };
                let mut keep_iter = keep.iter().peekable();
                for i in 0..r.len() {
                    let img = s.image(i)?;
                    if img.dimensions() != (r.image_size[0], r.image_size[1]) {
                        return Err(LearnError::Invalid(format!(
                            "{}: frame {i} is {:?}, expected {:?}",
                            s.image_path(i).display(),
                            img.dimensions(),
                            r.image_size
                        )));
                    }
                    detected.push(detector.is_contact(&img));
                    if keep_iter.peek() == Some(&&i) {
                        keep_iter.next();
                        let (o, e) = (r.obj_poses2d__world[i], r.ee_poses2d__world[i]);
                        let (o, e) = (Pose2::new(o[0], o[1], o[2]), Pose2::new(e[0], e[1], e[2]));
                        let class = r.class_label[i].ok_or_else(|| {
                            LearnError::Invalid(format!(
                                "{}: contact frame {i} has no class label",
                                f.display()
                            ))
                        })?;
                        samples.push(Sample {
                            seq: si,
                            frame: i,
                            episode: r.contact_episode[i] as usize,
                            class,
                            image: img,
                            gel_u: r.gel_u[i].unwrap_or(0.0),
                            sensor_in_object: o.between(&e),
                        });
                    }
                }
                let info = SequenceInfo {
                    path: f.clone(),
                    shape: r.shape.kind(),
                    detector,
                    validation: si % 2 == 1,
                    detected,
                    truth: r.contact_flag.iter().map(|c| *c == 1).collect(),
                };
                Ok((info, samples))
            })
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
        // Validation = odd sequence index within each shape.
        let mut count: std::collections::HashMap<ShapeKind, usize> = Default::default();
        for s in sequences.iter_mut() {
            let c = count.entry(s.shape).or_default();
            s.validation = *c % 2 == 1;
            *c += 1;
        }
        Ok(Self {
            size,
            sequences,
            samples,
        })
    }

    /// Indices of samples of training (or validation) sequences, optionally one shape only.
    pub fn split(&self, validation: bool, shape: Option<ShapeKind>) -> Vec<usize> {
        (0..self.samples.len())
            .filter(|&i| {
                let s = &self.sequences[self.samples[i].seq];
                s.validation == validation && shape.is_none_or(|k| s.shape == k)
            })
            .collect()
    }

    /// Background-subtracted image of sample `i` as CHW floats (÷ 32).
    pub fn normalized_image(&self, i: usize) -> Vec<f32> {
        let s = &self.samples[i];
        normalize_image(&s.image, &self.sequences[s.seq].detector.mean)
    }

    /// Training pairs `(i, j)` (sample indices, i before j) inside one episode with
    /// `k = frame_j − frame_i ∈ [k_min, k_max]`, among `subset`.
    pub fn pairs(&self, subset: &[usize], k_min: usize, k_max: usize) -> Vec<(usize, usize)> {
        let mut by_episode: std::collections::BTreeMap<(usize, usize), Vec<usize>> =
            Default::default();
        for &i in subset {
            let s = &self.samples[i];
            by_episode.entry((s.seq, s.episode)).or_default().push(i);
        }
        let mut out = Vec::new();
        for idx in by_episode.values() {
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

    /// Contact detector precision and recall over every frame, per shape.
    pub fn contact_precision_recall(&self) -> Vec<(ShapeKind, f64, f64)> {
        let mut out = Vec::new();
        for k in [ShapeKind::Disc, ShapeKind::Rect, ShapeKind::Ellip] {
            let (mut p, mut t) = (Vec::new(), Vec::new());
            for s in self.sequences.iter().filter(|s| s.shape == k) {
                p.extend(&s.detected);
                t.extend(&s.truth);
            }
            if !t.is_empty() {
                let (pr, rc) = crate::contact::precision_recall(&p, &t);
                out.push((k, pr, rc));
            }
        }
        out
    }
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
