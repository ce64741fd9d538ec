//! `train transform`: a transform network on engineered or learnt features, and its report.

use super::*;
use crate::commands::dataset::DataOptions;
use crate::commands::progress_bar as bar;
use anyhow::{Context, Result};
use clap::builder::TypedValueParser as _;
use clap::{Args, ValueEnum};
use indicatif::ProgressBar;
use serde::Serialize;
use std::path::{Path, PathBuf};
use touchtrack_data::{Dataset, Provenance, Split};
use touchtrack_learn::autoencoder::KeypointAutoencoder;
use touchtrack_learn::data::{PairOptions, TactileDataset};
use touchtrack_learn::model::TactileModel;
use touchtrack_learn::pipeline::{features, FeatureSource};
use touchtrack_learn::training::{FittedTransform, TransformJob};
use touchtrack_learn::transform::{FeatureType, TransformModel};

/// Network type of a transform model.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ModelChoice {
    /// One linear layer.
    Linear,
    /// Two hidden ReLU layers of 64.
    Nonlinear,
}

/// Feature type choice.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum FeatureChoice {
    /// Learned keypoints (needs --feature-model).
    Keypoint,
    /// Engineered ellipse features.
    Ellipse,
}

/// Which pairs of an episode train the network.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum PairChoice {
    /// The paper's loader: k ∈ [10, 50], 2 frames skipped at each episode end.
    Paper,
    /// Ours: k ∈ [10, 40] (the tracker's window), no skip.
    Ours,
}

/// How the measured rotation is read from `[ĉ, ŝ]`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum AngleChoice {
    /// θ = atan2(ŝ, ĉ) (ours).
    Atan2,
    /// θ = asin(ŝ) (the paper's estimator, for its sin-only nets).
    Asin,
}

/// Arguments of `touchtrack train transform`.
#[derive(Args, Debug)]
pub struct TransformArgs {
    /// Dataset folder: ours or the paper's layout.
    #[arg(long)]
    pub data: PathBuf,
    #[command(flatten)]
    pub dataset: DataOptions,
    /// Training pairs (default: the paper's on paper-layout data, ours on seq data).
    #[arg(long, value_enum)]
    pub pairs: Option<PairChoice>,
    /// How the tracker reads the rotation from the network's output.
    #[arg(long, value_enum, default_value = "atan2")]
    pub angle: AngleChoice,
    /// Features.
    #[arg(long, value_enum)]
    pub features: FeatureChoice,
    /// Network type.
    #[arg(long, value_enum, default_value = "linear")]
    pub model: ModelChoice,
    /// Auto-encoder model folder (for keypoint features).
    #[arg(long)]
    pub feature_model: Option<PathBuf>,
    /// Model folder to write (complete or not at all).
    #[arg(long)]
    pub out: PathBuf,
    /// Replace an existing model folder.
    #[arg(long)]
    pub force: bool,
    /// Epochs, 1 to 100000.
    #[arg(long, default_value_t = 40, value_parser = clap::value_parser!(u64).range(1..=100_000).map(|v| v as usize))]
    pub epochs: usize,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Loss weights of tx, ty, cos θ, sin θ (comma-separated; with `--loss beta-nll` only
    /// those of cos θ, sin θ count).
    #[arg(long, default_value = "1,1,1,1")]
    pub loss_weights: LossWeights,
    /// Training loss: `beta-nll` gives the network an uncertainty head (a σ per pair), `mse`
    /// is the paper's.
    #[arg(long, value_enum, default_value = "beta-nll")]
    pub loss: LossChoice,
    /// Leave the contact class out of the input: the image alone decides.
    #[arg(long)]
    pub class_free: bool,
    /// Print one JSON object at the end.
    #[arg(long)]
    pub json: bool,
}

/// The transform network's training loss.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum LossChoice {
    /// Weighted MSE of `[tx, ty, cos θ, sin θ]` (the paper's); σ from validation RMS.
    Mse,
    /// β-NLL (β = 0.5) of `[tx, ty, θ]` with a predicted log-variance per pair.
    BetaNll,
}

/// `--loss-weights` of tx, ty, cos θ, sin θ: four non-negative numbers, not all zero.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LossWeights(pub [f64; 4]);

impl std::str::FromStr for LossWeights {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let v: Vec<f64> = s
            .split(',')
            .map(|x| x.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|_| format!("{s:?}: expected four numbers"))?;
        match v.as_slice() {
            [a, b, c, d]
                if v.iter().all(|w| w.is_finite() && *w >= 0.0) && v.iter().any(|w| *w > 0.0) =>
            {
                Ok(LossWeights([*a, *b, *c, *d]))
            }
            _ => Err(format!(
                "{s:?}: expected four non-negative numbers, not all zero"
            )),
        }
    }
}

pub(crate) fn model_of(m: ModelChoice) -> TransformModel {
    match m {
        ModelChoice::Linear => TransformModel::Linear,
        ModelChoice::Nonlinear => TransformModel::Nonlinear {
            hidden: vec![64, 64],
        },
    }
}

/// The library's transform training, its epochs on the progress bar `pb`.
pub(crate) fn fit_transform(
    data: &TactileDataset,
    job: &TransformJob,
    pb: &ProgressBar,
) -> Result<FittedTransform> {
    let what = format!(
        "{:?} {} {}",
        job.ft,
        match job.model {
            TransformModel::Linear => "linear",
            TransformModel::Nonlinear { .. } => "nonlinear",
        },
        job.shape
            .map(|k| format!("{k:?}"))
            .unwrap_or_else(|| "combined".into())
    )
    .to_lowercase();
    let epochs = job.epochs;
    Ok(touchtrack_learn::training::fit_transform(
        data,
        job,
        &mut |e, l| pb.set_message(format!("{what}: epoch {}/{epochs} loss {l:.3e}", e + 1)),
    )?)
}

pub(crate) fn pair_options(choice: Option<PairChoice>, ds: &Dataset) -> PairOptions {
    match choice {
        Some(PairChoice::Paper) => PairOptions::PAPER,
        Some(PairChoice::Ours) => PairOptions::OURS,
        None => PairOptions::for_layout(ds.layout),
    }
}

pub(crate) fn feature_type(f: FeatureChoice) -> FeatureType {
    match f {
        FeatureChoice::Keypoint => FeatureType::Keypoint,
        FeatureChoice::Ellipse => FeatureType::Ellipse,
    }
}

pub(crate) fn load_features(
    data: &TactileDataset,
    f: FeatureChoice,
    model: Option<&Path>,
) -> Result<(Vec<Vec<f64>>, Option<Provenance>)> {
    match f {
        FeatureChoice::Ellipse => Ok((features(data, &FeatureSource::Ellipse)?, None)),
        FeatureChoice::Keypoint => {
            let dir = model.context(
                "--features keypoint needs --feature-model DIR (from `touchtrack train features`)",
            )?;
            let net = KeypointAutoencoder::load(dir)?;
            let provenance = net.config.provenance.clone();
            Ok((features(data, &FeatureSource::Keypoint(&net))?, provenance))
        }
    }
}

/// What a transform network was trained on: the training split's shapes, the classes with
/// training pairs, the image size.
pub(crate) fn model_domain(
    ds: &touchtrack_data::Dataset,
    data: &TactileDataset,
    fit: &touchtrack_learn::training::FittedTransform,
) -> Result<touchtrack_learn::transform::ModelDomain> {
    let mut shapes: Vec<String> = ds
        .split(Split::Train)
        .iter()
        .map(|r| r.shape.kind().name().to_string())
        .collect();
    shapes.sort();
    shapes.dedup();
    let train = ds.split(Split::Train);
    let mut rgb = [0f32; 3];
    for r in &train {
        let c = touchtrack_learn::data::background_rgb(r)?;
        for k in 0..3 {
            rgb[k] += c[k] / train.len() as f32;
        }
    }
    Ok(touchtrack_learn::transform::ModelDomain {
        shapes,
        classes: fit
            .pairs_by_class
            .iter()
            .filter(|c| c.train > 0)
            .map(|c| c.class.to_string())
            .collect(),
        image_size: [data.size.0, data.size.1],
        background_rgb: (!train.is_empty()).then_some(rgb),
    })
}

/// Trains and saves the transform network of `a`; returns its report.
pub fn transform_model(a: &TransformArgs, quiet: bool) -> Result<TransformReport> {
    anyhow::ensure!(
        a.features != FeatureChoice::Keypoint || a.feature_model.is_some(),
        "--features keypoint needs --feature-model DIR (from `touchtrack train features`)"
    );
    anyhow::ensure!(
        a.features == FeatureChoice::Keypoint || a.feature_model.is_none(),
        "--feature-model is for --features keypoint; ellipse features use no model (drop \
         --feature-model, or pass --features keypoint)"
    );
    let mut inputs = vec![a.data.as_path()];
    inputs.extend(a.feature_model.as_deref());
    let overwrite = crate::commands::prepare_output(&a.out, a.force, &inputs)?;
    let weights = a.loss_weights.0;
    let (ds, data) = load_data(&a.data, &a.dataset, 0, quiet)?;
    let (feats, ae_provenance) = load_features(&data, a.features, a.feature_model.as_deref())?;
    let pairs = pair_options(a.pairs, &ds);
    let pb = bar(1, "transform", quiet)?;
    let job = TransformJob {
        feats: &feats,
        ft: feature_type(a.features),
        model: model_of(a.model),
        shape: None,
        epochs: a.epochs,
        seed: a.seed,
        weights,
        pairs,
        uncertainty: a.loss == LossChoice::BetaNll,
        class_free: a.class_free,
    };
    let mut fit = fit_transform(&data, &job, &pb)?;
    pb.finish_and_clear();
    fit.net.config.angle_from_sin = a.angle == AngleChoice::Asin;
    let mut provenance = Provenance::new(
        &ds.split_rule,
        &ds.split(Split::Train),
        &ds.split(Split::Validation),
    );
    if let Some(p) = &ae_provenance {
        provenance.merge(p);
    }
    let trained_on = provenance.trained_on.len();
    let calibrated_on = provenance.calibrated_on.len();
    fit.net.config.provenance = Some(provenance);
    fit.net.config.domain = Some(model_domain(&ds, &data, &fit)?);
    if let Some(dir) = a.feature_model.as_deref() {
        fit.net.config.features_fnv1a64 = Some(touchtrack_learn::model::features_checksum(dir)?);
    }
    // Keypoint models carry their auto-encoder, so the folder alone is enough to track with.
    TactileModel::save_bundle(&fit.net, a.feature_model.as_deref(), &a.out, overwrite)?;
    let c = &fit.net.config;
    Ok(TransformReport {
        model: a.out.clone(),
        val_mse: fit.val_mse,
        const_val_mse: fit.const_mse,
        val_mse_all_classes: fit.val_mse_all_classes,
        val_mse_covers: "the validation pairs of the classes with training pairs (val_mse_all_classes: every pair)",
        paper_metric: fit.paper_metric,
        const_paper_metric: fit.const_paper_metric,
        pairs: pairs.label(),
        layout: ds.layout,
        pairs_by_class: fit
            .pairs_by_class
            .iter()
            .map(|c| (c.class.to_string(), *c))
            .collect(),
        untrained_classes: fit.untrained_classes(),
        trained_on_recordings: trained_on,
        calibrated_on_recordings: calibrated_on,
        residual_sigma: c.residual_sigma,
        const_residual_sigma: c.const_residual_sigma,
        loss: format!("{:?}", a.loss).to_lowercase(),
        class_conditioned: c.class_conditioned,
        uncertainty: c.uncertainty.clone(),
        validation_calibration: fit.calibration.clone(),
        gel_contact: c.gel_contact.clone(),
    })
}

/// What `train transform` made: the model folder and its validation figures.
#[derive(Clone, Debug, Serialize)]
pub struct TransformReport {
    /// The model folder.
    pub model: PathBuf,
    /// Validation MSE over `[tx, ty, cos θ, sin θ]` on the classes with training pairs.
    pub val_mse: f64,
    /// The const baseline's on the same pairs.
    pub const_val_mse: f64,
    /// Validation MSE over every pair, untrained classes included.
    pub val_mse_all_classes: f64,
    /// What `val_mse` covers.
    pub val_mse_covers: &'static str,
    /// The paper's validation metric.
    pub paper_metric: f64,
    /// The const baseline's.
    pub const_paper_metric: f64,
    /// Which pairs trained and validated.
    pub pairs: String,
    /// The dataset's layout.
    pub layout: touchtrack_data::Layout,
    /// Training and validation pairs per class.
    pub pairs_by_class: std::collections::BTreeMap<String, touchtrack_learn::training::ClassPairs>,
    /// Classes with validation pairs but no training pair.
    pub untrained_classes: Vec<&'static str>,
    /// Recordings trained on.
    pub trained_on_recordings: usize,
    /// Recordings calibrated on.
    pub calibrated_on_recordings: usize,
    /// The network's validation residual σ of `[tx, ty, θ]`.
    pub residual_sigma: Option<[f64; 3]>,
    /// The const baseline's.
    pub const_residual_sigma: Option<[f64; 3]>,
    /// The training loss.
    pub loss: String,
    /// Whether the class is in the input.
    pub class_conditioned: bool,
    /// The uncertainty head, when it has one.
    pub uncertainty: Option<touchtrack_learn::transform::Uncertainty>,
    /// The σ calibration on the validation pairs.
    pub validation_calibration: Option<touchtrack_learn::calibration::Calibration>,
    /// The gel-contact readout (`null`: none fitted).
    pub gel_contact: Option<touchtrack_learn::gel_contact::GelContactReadout>,
}

pub(crate) fn train_transform(a: &TransformArgs) -> Result<()> {
    let doc = transform_model(a, a.json)?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&doc)?);
        return Ok(());
    }
    println!("validation MSE {:.3e} (const baseline {:.3e}; mean over [tx, ty, cos θ, sin θ] and both pair orders) → {}", doc.val_mse, doc.const_val_mse, a.out.display());
    println!(
        "paper's metric (0.5 × mean Δsin θ² over both orders) {:.3e} (const {:.3e}); pairs {}; trained on {} recordings, calibrated on {} others",
        doc.paper_metric,
        doc.const_paper_metric,
        doc.pairs,
        doc.trained_on_recordings,
        doc.calibrated_on_recordings
    );
    if let Some(r) = &doc.gel_contact {
        print_gel_contact(r);
    }
    print_untrained(&doc);
    Ok(())
}

/// Says which classes have validation pairs but no training pairs: their outputs are untrained
/// and dominate the validation MSE. Tracking gives them no tactile factors with an MSE network
/// (their validation error does not beat `const`'s) and factors with their validated, large σ
/// with a β-NLL one.
pub fn print_untrained(doc: &TransformReport) {
    for c in &doc.untrained_classes {
        let validation = doc.pairs_by_class.get(*c).map_or(0, |p| p.validation);
        println!(
            "note: {c} has no training pairs but {validation} validation pairs: its outputs are untrained, left out of the validation MSE (all classes: {:.3e}; {})",
            doc.val_mse_all_classes,
            if doc.uncertainty.is_some() {
                "its σ is scaled on validation, so its tactile factors weigh little"
            } else {
                "tracking gives it no tactile factors"
            }
        );
    }
}

/// One line per class of the gel-contact readout: its validation σ and design effect.
pub fn print_gel_contact(r: &touchtrack_learn::gel_contact::GelContactReadout) {
    let classes: Vec<String> = touchtrack_data::ContactClass::ALL
        .iter()
        .filter_map(|c| {
            let k = r.classes.get(c.index())?.as_ref()?;
            Some(format!(
                "{} {:.2}° (design effect {:.0}, {} frames)",
                c.name(),
                k.sigma.to_degrees(),
                k.design_effect,
                k.validation_frames
            ))
        })
        .collect();
    println!(
        "gel-contact readout, validation σ of the surface normal's angle to the sensor: {}",
        classes.join(", ")
    );
}
