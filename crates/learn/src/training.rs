//! Training as library calls: the keypoint auto-encoder on a dataset's training split, and a
//! transform network trained on the training split and calibrated on the validation split,
//! each returning the model with a typed report. The command line only parses flags, shows
//! progress and prints.

use crate::autoencoder::{correlation, AutoencoderConfig, KeypointAutoencoder};
use crate::calibration::Calibration;
use crate::data::{PairOptions, TactileDataset};
use crate::pipeline::examples;
use crate::transform::{
    const_baseline_mse, const_baseline_paper_metric, feature_stats, FeatureType, PairExample,
    TransformConfig, TransformModel, TransformNet, Uncertainty,
};
use crate::LearnError;
use serde::Serialize;
use touchtrack_data::{ContactClass, Dataset, Provenance, Split};
use touchtrack_geometry::ShapeKind;

/// The auto-encoder's size.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AutoencoderPreset {
    /// Sized for 2 CPU cores: blocks `[1, 1, 1]`, width 8.
    Fast,
    /// The paper's: blocks `[2, 2, 2]`, width 24.
    Paper,
}

/// What an auto-encoder is trained with.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AutoencoderJob {
    /// Size preset.
    pub preset: AutoencoderPreset,
    /// Epochs (`None`: the preset's).
    pub epochs: Option<usize>,
    /// Keypoints.
    pub keypoints: usize,
    /// Weight of the concentration loss (`None`: the preset's).
    pub concentration: Option<f64>,
    /// Seed of the initialisation and the batches.
    pub seed: u64,
}

/// How an auto-encoder's training went (the `training` object of its report).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct AutoencoderReport {
    /// Training images.
    pub train_images: usize,
    /// Validation images.
    pub val_images: usize,
    /// Epochs run.
    pub epochs: usize,
    /// Mean loss per epoch.
    pub epoch_losses: Vec<f64>,
    /// Validation loss at the end.
    pub val_loss: f64,
    /// Wall time of training (s).
    pub train_seconds: f64,
    /// Wall time per epoch (s).
    pub seconds_per_epoch: f64,
    /// |correlation| of the keypoint's x with the gel contact location, where recorded.
    pub keypoint_gel_correlation: Option<f64>,
    /// Why the correlation is missing, if it is.
    pub keypoint_gel_correlation_note: &'static str,
    /// Recordings of the training split.
    pub trained_on: usize,
}

/// Trains the auto-encoder of `job` on the training split of `data` (from `ds`) and validates
/// it; `progress(done, total, epoch, loss)` follows every batch.
pub fn train_autoencoder(
    ds: &Dataset,
    data: &TactileDataset,
    job: &AutoencoderJob,
    progress: &mut dyn FnMut(usize, usize, usize, f64),
) -> Result<(KeypointAutoencoder, AutoencoderReport), LearnError> {
    let cfg = autoencoder_config(ds, data, job)?;
    let train = data.split(Split::Train, None);
    let val = data.split(Split::Validation, None);
    let mut net = KeypointAutoencoder::new(cfg.clone())?;
    let total = train.len().div_ceil(cfg.batch) * cfg.epochs;
    let mut done = 0;
    let start = std::time::Instant::now();
    let losses = net.train(data, &train, |e, _, _, l| {
        done += 1;
        progress(done, total, e, l);
    })?;
    let seconds = start.elapsed().as_secs_f64();
    let val_loss = net.evaluate(data, &val)?;
    // The learnt keypoint should follow the patch: correlate its x with the gel contact
    // location, where the data records it (simulated data does, recordings do not).
    let u: Option<Vec<f64>> = val.iter().map(|&i| data.samples[i].gel_u).collect();
    let corr = match u {
        Some(u) => {
            let kp = net.keypoints(data, &val)?;
            let kx: Vec<f64> = kp.iter().map(|k| k[0]).collect();
            Some(correlation(&kx, &u).abs())
        }
        None => None,
    };
    let report = AutoencoderReport {
        train_images: train.len(),
        val_images: val.len(),
        epochs: cfg.epochs,
        epoch_losses: losses,
        val_loss,
        train_seconds: seconds,
        seconds_per_epoch: seconds / cfg.epochs.max(1) as f64,
        keypoint_gel_correlation: corr,
        keypoint_gel_correlation_note: if corr.is_none() {
            "skipped: the data records no gel contact location (gel_u)"
        } else {
            ""
        },
        trained_on: ds.split(Split::Train).len(),
    };
    Ok((net, report))
}

/// The auto-encoder configuration of `job` for `data`'s image size.
fn autoencoder_config(
    ds: &Dataset,
    data: &TactileDataset,
    job: &AutoencoderJob,
) -> Result<AutoencoderConfig, LearnError> {
    let mut cfg = match job.preset {
        AutoencoderPreset::Fast => AutoencoderConfig::fast(),
        AutoencoderPreset::Paper => AutoencoderConfig::paper(),
    };
    cfg.input = data.size.0.min(data.size.1).min(64) as usize;
    cfg.input -= cfg.input % (1 << (cfg.blocks.len() - 1));
    cfg.keypoints = job.keypoints;
    cfg.seed = job.seed;
    if job.keypoints > 1 {
        cfg.separation_weight = 1.0;
    }
    if let Some(e) = job.epochs {
        cfg.epochs = e;
    }
    if let Some(w) = job.concentration {
        if !(w.is_finite() && w >= 0.0) {
            return Err(LearnError::Invalid("--concentration must be ≥ 0".into()));
        }
        cfg.concentration_weight = w;
    }
    cfg.provenance = Some(Provenance::new(
        &ds.split_rule,
        &ds.split(Split::Train),
        &[],
    ));
    Ok(cfg)
}

/// What one transform network is fitted with.
#[derive(Clone, Debug)]
pub struct TransformJob<'a> {
    /// Features of every sample of the dataset.
    pub feats: &'a [Vec<f64>],
    /// Their type.
    pub ft: FeatureType,
    /// Network type.
    pub model: TransformModel,
    /// Only this shape's samples (`None`: all).
    pub shape: Option<ShapeKind>,
    /// Epochs.
    pub epochs: usize,
    /// Seed.
    pub seed: u64,
    /// Loss weights of tx, ty, cos θ, sin θ.
    pub weights: [f64; 4],
    /// Which pairs train and validate.
    pub pairs: PairOptions,
    /// Give the network an uncertainty head (per-pair σ, β-NLL training).
    pub uncertainty: bool,
    /// Leave the one-hot class out of the input (the image alone decides).
    pub class_free: bool,
}

/// Training and validation pairs of one contact class.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct ClassPairs {
    /// The class.
    #[serde(skip)]
    pub class: &'static str,
    /// Training pairs.
    pub train: usize,
    /// Validation pairs.
    pub validation: usize,
}

/// One transform network's fit and its validation figures.
pub struct FittedTransform {
    /// The network, calibrated on the validation pairs.
    pub net: TransformNet,
    /// Validation MSE over `[tx, ty, cos θ, sin θ]`, on the pairs of the classes it trained
    /// on (a class with no training pair would make the headline its untrained outputs).
    pub val_mse: f64,
    /// The const baseline's validation MSE on the same pairs.
    pub const_mse: f64,
    /// Validation MSE over every validation pair, untrained classes included.
    pub val_mse_all_classes: f64,
    /// The paper's validation metric.
    pub paper_metric: f64,
    /// The const baseline's.
    pub const_paper_metric: f64,
    /// Pairs per contact class (one-hot order).
    pub pairs_by_class: Vec<ClassPairs>,
    /// Calibration of the σ it reports on the validation pairs, after calibration there (so
    /// in-sample for the temperature; the test split's is the honest one).
    pub calibration: Option<Calibration>,
}

impl FittedTransform {
    /// Classes with validation pairs but no training pair: the network's outputs there are
    /// untrained.
    pub fn untrained_classes(&self) -> Vec<&'static str> {
        self.pairs_by_class
            .iter()
            .filter(|c| c.train == 0 && c.validation > 0)
            .map(|c| c.class)
            .collect()
    }
}

/// Trains one transform network on the training split of `job.shape` (None = all) and
/// calibrates it on the validation split; `progress(epoch, loss)` follows every epoch.
pub fn fit_transform(
    data: &TactileDataset,
    job: &TransformJob,
    progress: &mut dyn FnMut(usize, f64),
) -> Result<FittedTransform, LearnError> {
    let train_idx = data.split(Split::Train, job.shape);
    let val_idx = data.split(Split::Validation, job.shape);
    let train = examples(data, &train_idx, job.feats, &job.pairs, !job.class_free);
    let val = examples(data, &val_idx, job.feats, &job.pairs, !job.class_free);
    if train.is_empty() || val.is_empty() {
        return Err(LearnError::Invalid(format!(
            "not enough pairs (train {}, validation {}, {}): simulate more or longer sequences (a pair needs a contact episode longer than the smallest k)",
            train.len(),
            val.len(),
            job.pairs.label()
        )));
    }
    let train_feats: Vec<Vec<f64>> = train_idx.iter().map(|&i| job.feats[i].clone()).collect();
    let (mean, std) = feature_stats(&train_feats);
    let mut cfg = TransformConfig::new(job.ft, job.model.clone(), mean, std);
    cfg.epochs = job.epochs;
    cfg.seed = job.seed;
    cfg.loss_weights = job.weights;
    cfg.pairs = Some(job.pairs);
    cfg.class_conditioned = !job.class_free;
    cfg.uncertainty = job.uncertainty.then(Uncertainty::new);
    let mut net = TransformNet::new(cfg)?;
    net.train(&train, progress)?;
    let trained: Vec<PairExample> = val
        .iter()
        .filter(|v| train.iter().any(|t| t.class == v.class))
        .cloned()
        .collect();
    let headline = if trained.is_empty() { &val } else { &trained };
    let val_mse = net.validation_mse(headline)?;
    let val_mse_all_classes = net.validation_mse(&val)?;
    let paper_metric = net.validation_paper_metric(&val)?;
    // The validation errors become the tactile factor's noise when tracking.
    net.calibrate(&val)?;
    net.config.class_from_image = fit_class_from_image(data, job.feats, &train_idx, &val_idx);
    net.config.gel_contact = fit_gel_contact(data, job.feats, &train_idx, &val_idx);
    let calibration = net.calibration(&val)?;
    Ok(FittedTransform {
        calibration,
        net,
        val_mse,
        const_mse: const_baseline_mse(&train, headline),
        val_mse_all_classes,
        paper_metric,
        const_paper_metric: const_baseline_paper_metric(&train, &val),
        pairs_by_class: pairs_by_class(&train, &val),
    })
}

/// The contact class from the image, fitted on the training split's contact frames and chosen
/// on the validation split's (see [`crate::class_from_image`]).
fn fit_class_from_image(
    data: &TactileDataset,
    feats: &[Vec<f64>],
    train_idx: &[usize],
    val_idx: &[usize],
) -> Option<crate::class_from_image::ImageClassifier> {
    let frames = |idx: &[usize]| -> Vec<crate::class_from_image::LabelledFrame> {
        idx.iter()
            .map(|&i| crate::class_from_image::LabelledFrame {
                features: &feats[i],
                shape: data.sequences[data.samples[i].seq].shape,
                class: data.samples[i].class,
            })
            .collect()
    };
    crate::class_from_image::ImageClassifier::fit(&frames(train_idx), &frames(val_idx))
}

/// The gel-contact readout, fitted on the training split's contact frames and calibrated on
/// the validation split's (see [`crate::gel_contact`]).
fn fit_gel_contact(
    data: &TactileDataset,
    feats: &[Vec<f64>],
    train_idx: &[usize],
    val_idx: &[usize],
) -> Option<crate::gel_contact::GelContactReadout> {
    let frames = |idx: &[usize]| -> Vec<crate::gel_contact::ReadoutFrame> {
        idx.iter()
            .filter_map(|&i| {
                let s = &data.samples[i];
                Some(crate::gel_contact::ReadoutFrame {
                    features: feats[i].clone(),
                    class: s.class,
                    target: s.normal_angle?,
                    episode: s.seq * 1_000_000 + s.episode,
                })
            })
            .collect()
    };
    crate::gel_contact::GelContactReadout::fit(&frames(train_idx), &frames(val_idx))
}

/// Pairs per contact class of `train` and `val`.
fn pairs_by_class(train: &[PairExample], val: &[PairExample]) -> Vec<ClassPairs> {
    ContactClass::ALL
        .iter()
        .map(|c| {
            let n = |v: &[PairExample]| v.iter().filter(|e| e.class == *c).count();
            ClassPairs {
                class: c.name(),
                train: n(train),
                validation: n(val),
            }
        })
        .collect()
}
