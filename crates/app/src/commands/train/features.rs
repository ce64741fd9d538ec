//! `train features`: the keypoint auto-encoder and its report.

use super::*;
use crate::commands::dataset::DataOptions;
use crate::commands::progress_bar as bar;
use anyhow::Result;
use clap::builder::TypedValueParser as _;
use clap::{Args, ValueEnum};
use serde::Serialize;
use std::path::{Path, PathBuf};
use touchtrack_data::Dataset;
use touchtrack_learn::autoencoder::KeypointAutoencoder;
use touchtrack_learn::data::TactileDataset;
use touchtrack_learn::training::{
    train_autoencoder, AutoencoderJob, AutoencoderPreset, AutoencoderReport,
};

/// Auto-encoder presets.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Preset {
    /// Sized for 2 CPU cores: blocks [1,1,1], width 8.
    Fast,
    /// The paper's: blocks [2,2,2], width 24.
    Paper,
}

/// Arguments of `touchtrack train features`.
#[derive(Args, Debug)]
pub struct FeaturesArgs {
    /// Dataset folder: ours (from `touchtrack simulate`) or the paper's layout.
    #[arg(long)]
    pub data: PathBuf,
    #[command(flatten)]
    pub dataset: DataOptions,
    /// Model folder to write (complete or not at all).
    #[arg(long)]
    pub out: PathBuf,
    /// Replace an existing model folder.
    #[arg(long)]
    pub force: bool,
    /// Architecture preset.
    #[arg(long, value_enum, default_value = "fast")]
    pub preset: Preset,
    /// Epochs, 1 to 10000 (default: the preset's).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=10_000).map(|v| v as usize))]
    pub epochs: Option<usize>,
    /// Keypoints K.
    #[arg(long, default_value_t = 1)]
    pub keypoints: usize,
    /// At most this many contact images per sequence (0 = all).
    #[arg(long, default_value_t = 0)]
    pub max_per_sequence: usize,
    /// Weight of the concentration (sparsity) loss on the keypoint maps (default: the preset's).
    #[arg(long)]
    pub concentration: Option<f64>,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Print one JSON object at the end.
    #[arg(long)]
    pub json: bool,
    /// The dataset path the model's report records, when `data` is a staging folder that
    /// will be renamed (the demo's); `data` otherwise.
    #[arg(skip)]
    pub data_as_recorded: Option<PathBuf>,
}

/// The library's auto-encoder training with a progress bar; the report as JSON.
pub(crate) fn fit_autoencoder(
    ds: &Dataset,
    data: &TactileDataset,
    job: &AutoencoderJob,
    quiet: bool,
) -> Result<(KeypointAutoencoder, AutoencoderReport)> {
    let pb = bar(0, "auto-encoder", quiet)?;
    let (net, report) = train_autoencoder(ds, data, job, &mut |done, total, e, l| {
        pb.set_length(total as u64);
        pb.set_position(done as u64);
        pb.set_message(format!("epoch {} loss {l:.5}", e + 1));
    })?;
    pb.finish_and_clear();
    Ok((net, report))
}

pub(crate) fn preset_of(p: Preset) -> AutoencoderPreset {
    match p {
        Preset::Fast => AutoencoderPreset::Fast,
        Preset::Paper => AutoencoderPreset::Paper,
    }
}

/// The contact detector's precision and recall on one shape's images.
#[derive(Clone, Debug, Serialize)]
pub struct ContactPrecisionRecall {
    /// The shape.
    pub shape: String,
    /// Precision.
    pub precision: f64,
    /// Recall.
    pub recall: f64,
}

/// The contact detector's figures, or why there are none.
#[derive(Clone, Debug, Serialize)]
#[serde(untagged)]
pub enum ContactDetection {
    /// Per shape.
    Measured(Vec<ContactPrecisionRecall>),
    /// Why it was not measured.
    NotMeasured(&'static str),
}

pub(crate) fn contact_report(data: &TactileDataset) -> ContactDetection {
    let rows = data.contact_precision_recall();
    if rows.is_empty() {
        return ContactDetection::NotMeasured("not measured: every image of this dataset is a recorded contact frame (no contact-detector calibration needed)");
    }
    ContactDetection::Measured(
        rows.iter()
            .map(|(k, p, r)| ContactPrecisionRecall {
                shape: format!("{k:?}").to_lowercase(),
                precision: *p,
                recall: *r,
            })
            .collect(),
    )
}

/// What `train features` made: the model folder, how training went, the contact detector.
#[derive(Clone, Debug, Serialize)]
pub struct FeaturesReport {
    /// The model folder.
    pub model: PathBuf,
    /// The auto-encoder's training.
    pub training: AutoencoderReport,
    /// The contact detector on the dataset.
    pub contact_detection: ContactDetection,
}

/// The report stored beside an auto-encoder's weights.
#[derive(Serialize)]
pub(crate) struct FeaturesMeta<'a> {
    pub(crate) training: &'a AutoencoderReport,
    pub(crate) contact_detection: &'a ContactDetection,
    pub(crate) data: &'a Path,
}

/// Trains and saves the auto-encoder of `a`; returns its report.
pub fn features_model(a: &FeaturesArgs, quiet: bool) -> Result<FeaturesReport> {
    anyhow::ensure!(
        (1..=64).contains(&a.keypoints),
        "--keypoints must be between 1 and 64"
    );
    let overwrite = crate::commands::prepare_output(&a.out, a.force, &[&a.data])?;
    let (ds, data) = load_data(&a.data, &a.dataset, a.max_per_sequence, quiet)?;
    let job = AutoencoderJob {
        preset: preset_of(a.preset),
        epochs: a.epochs,
        keypoints: a.keypoints,
        concentration: a.concentration,
        seed: a.seed,
    };
    let (net, report) = fit_autoencoder(&ds, &data, &job, quiet)?;
    let contact = contact_report(&data);
    let meta = FeaturesMeta {
        training: &report,
        contact_detection: &contact,
        data: a.data_as_recorded.as_deref().unwrap_or(&a.data),
    };
    net.save(&a.out, serde_json::to_value(&meta)?, overwrite)?;
    Ok(FeaturesReport {
        model: a.out.clone(),
        training: report,
        contact_detection: contact,
    })
}

pub(crate) fn train_features(a: &FeaturesArgs) -> Result<()> {
    let doc = features_model(a, a.json)?;
    let report = &doc.training;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&doc)?);
        return Ok(());
    }
    println!(
        "trained keypoint auto-encoder on {} images ({} validation) → {}",
        report.train_images,
        report.val_images,
        a.out.display()
    );
    println!(
        "validation loss {:.6}, {:.1} s per epoch",
        report.val_loss, report.seconds_per_epoch
    );
    match report.keypoint_gel_correlation {
        Some(c) => println!("keypoint x vs true gel contact location: |correlation| = {c:.4}"),
        None => {
            println!("keypoint x vs true gel contact location: skipped (the data records no gel_u)")
        }
    }
    match &doc.contact_detection {
        ContactDetection::NotMeasured(note) => println!("contact detection {note}"),
        ContactDetection::Measured(rows) => {
            for c in rows {
                println!(
                    "contact detection {:<6} precision {:.3} recall {:.3}",
                    c.shape, c.precision, c.recall
                );
            }
        }
    }
    Ok(())
}
