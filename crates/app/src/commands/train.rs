//! `touchtrack train features | transform | table`.

use crate::commands::dataset::DataOptions;
use crate::commands::progress_bar as bar;
use anyhow::{Context, Result};
use clap::builder::TypedValueParser as _;
use clap::{Args, Subcommand, ValueEnum};
use indicatif::ProgressBar;
use serde::Serialize;
use serde_json::json;
use std::path::{Path, PathBuf};
use touchtrack_data::{Dataset, Provenance, Split};
use touchtrack_geometry::ShapeKind;
use touchtrack_learn::autoencoder::KeypointAutoencoder;
use touchtrack_learn::data::{PairOptions, TactileDataset};
use touchtrack_learn::model::TactileModel;
use touchtrack_learn::pipeline::{features, FeatureSource};
use touchtrack_learn::training::{
    train_autoencoder, AutoencoderJob, AutoencoderPreset, AutoencoderReport, FittedTransform,
    TransformJob,
};
use touchtrack_learn::transform::{FeatureType, TransformModel};

/// Arguments of `touchtrack train`.
#[derive(Args, Debug)]
pub struct TrainArgs {
    #[command(subcommand)]
    pub what: What,
}

/// What to train.
#[derive(Subcommand, Debug)]
pub enum What {
    /// The keypoint auto-encoder (learned features).
    Features(FeaturesArgs),
    /// A transform network on engineered or learned features.
    Transform(TransformArgs),
    /// Every model of the paper's Table I on disc, rect, ellip and combined; prints the table.
    Table(TableArgs),
    /// Writes an auto-encoder's weights under the PyTorch reference model's names
    /// (`bench/autoencoder_torch.py`), with a check input and its reconstruction.
    ExportTorch(ExportTorchArgs),
    /// Reads PyTorch-named auto-encoder weights into a model folder shaped like `--like`.
    ImportTorch(ImportTorchArgs),
}

/// Arguments of `touchtrack train export-torch`.
#[derive(Args, Debug)]
pub struct ExportTorchArgs {
    /// Auto-encoder folder (from `train features`).
    #[arg(long)]
    pub model: PathBuf,
    /// The safetensors file to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Replace an existing --out.
    #[arg(long)]
    pub force: bool,
}

/// Arguments of `touchtrack train import-torch`.
#[derive(Args, Debug)]
pub struct ImportTorchArgs {
    /// PyTorch-named safetensors weights.
    #[arg(long)]
    pub weights: PathBuf,
    /// An auto-encoder folder with the same configuration (its weights are replaced).
    #[arg(long)]
    pub like: PathBuf,
    /// The model folder to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Replace an existing --out.
    #[arg(long)]
    pub force: bool,
}

fn export_torch(a: &ExportTorchArgs) -> Result<()> {
    let overwrite = crate::commands::prepare_output(&a.out, a.force, &[&a.model])?;
    let net = KeypointAutoencoder::load(&a.model)?;
    let bytes = touchtrack_learn::torch_weights::export_torch(&net)?;
    touchtrack_io::write_file(&a.out, &bytes, overwrite)?;
    eprintln!(
        "wrote {} (PyTorch names, with check.input / check.output)",
        a.out.display()
    );
    Ok(())
}

fn import_torch(a: &ImportTorchArgs) -> Result<()> {
    let overwrite = crate::commands::prepare_output(&a.out, a.force, &[&a.weights, &a.like])?;
    let mut net = KeypointAutoencoder::load(&a.like)?;
    touchtrack_learn::torch_weights::import_torch(&mut net, &a.weights)?;
    net.save(
        &a.out,
        json!({"imported_from": a.weights.display().to_string()}),
        overwrite,
    )?;
    eprintln!("wrote {}", a.out.display());
    Ok(())
}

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
}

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

/// Arguments of `touchtrack train table`.
#[derive(Args, Debug)]
pub struct TableArgs {
    /// Dataset folder: ours or the paper's layout.
    #[arg(long)]
    pub data: PathBuf,
    #[command(flatten)]
    pub dataset: DataOptions,
    /// Training pairs (default: the paper's on paper-layout data, ours on seq data).
    #[arg(long, value_enum)]
    pub pairs: Option<PairChoice>,
    /// Auto-encoder model folder; trained first (fast preset) when absent.
    #[arg(long)]
    pub feature_model: Option<PathBuf>,
    /// Epochs of each transform network, 1 to 100000.
    #[arg(long, default_value_t = 40, value_parser = clap::value_parser!(u64).range(1..=100_000).map(|v| v as usize))]
    pub epochs: usize,
    /// Epochs of the auto-encoder when it is trained here, 1 to 10000.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=10_000).map(|v| v as usize))]
    pub feature_epochs: Option<usize>,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
}

/// Runs `train`.
pub fn run(args: &TrainArgs) -> Result<()> {
    match &args.what {
        What::Features(a) => train_features(a),
        What::Transform(a) => train_transform(a),
        What::Table(a) => train_table(a),
        What::ExportTorch(a) => export_torch(a),
        What::ImportTorch(a) => import_torch(a),
    }
}

/// Opens a dataset and loads its contact samples; refuses one without training and
/// validation recordings.
fn load_data(
    dir: &Path,
    opts: &DataOptions,
    max_per_sequence: usize,
    quiet: bool,
) -> Result<(Dataset, TactileDataset)> {
    let ds = opts.open(dir, quiet)?;
    let all: Vec<&touchtrack_data::Recording> = ds.recordings.iter().collect();
    let data = TactileDataset::load(&all, max_per_sequence)?;
    for split in [Split::Train, Split::Validation] {
        anyhow::ensure!(
            !data.split(split, None).is_empty(),
            "{}: no contact images in the {} split (split rule {}; simulate more sequences or \
             give a val/ folder)",
            dir.display(),
            split.name(),
            opts.split_rule
        );
    }
    Ok((ds, data))
}

/// The library's auto-encoder training with a progress bar; the report as JSON.
fn fit_autoencoder(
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

fn preset_of(p: Preset) -> AutoencoderPreset {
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

fn contact_report(data: &TactileDataset) -> ContactDetection {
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
struct FeaturesMeta<'a> {
    training: &'a AutoencoderReport,
    contact_detection: &'a ContactDetection,
    data: &'a Path,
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
        data: &a.data,
    };
    net.save(&a.out, serde_json::to_value(&meta)?, overwrite)?;
    Ok(FeaturesReport {
        model: a.out.clone(),
        training: report,
        contact_detection: contact,
    })
}

fn train_features(a: &FeaturesArgs) -> Result<()> {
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

fn model_of(m: ModelChoice) -> TransformModel {
    match m {
        ModelChoice::Linear => TransformModel::Linear,
        ModelChoice::Nonlinear => TransformModel::Nonlinear {
            hidden: vec![64, 64],
        },
    }
}

/// The library's transform training, its epochs on the progress bar `pb`.
fn fit_transform(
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

fn pair_options(choice: Option<PairChoice>, ds: &Dataset) -> PairOptions {
    match choice {
        Some(PairChoice::Paper) => PairOptions::PAPER,
        Some(PairChoice::Ours) => PairOptions::OURS,
        None => PairOptions::for_layout(ds.layout),
    }
}

fn feature_type(f: FeatureChoice) -> FeatureType {
    match f {
        FeatureChoice::Keypoint => FeatureType::Keypoint,
        FeatureChoice::Ellipse => FeatureType::Ellipse,
    }
}

fn load_features(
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
fn model_domain(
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
}

fn train_transform(a: &TransformArgs) -> Result<()> {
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

fn train_table(a: &TableArgs) -> Result<()> {
    // 1. The data, its engineered features and the auto-encoder's.
    let (ds, data) = load_data(&a.data, &a.dataset, 0, a.json)?;
    let ae = match &a.feature_model {
        Some(dir) => KeypointAutoencoder::load(dir)?,
        None => {
            let job = AutoencoderJob {
                preset: AutoencoderPreset::Fast,
                epochs: a.feature_epochs,
                keypoints: 1,
                concentration: None,
                seed: a.seed,
            };
            fit_autoencoder(&ds, &data, &job, a.json)?.0
        }
    };
    let pairs = pair_options(a.pairs, &ds);
    let eng = features(&data, &FeatureSource::Ellipse)?;
    let learnt = features(&data, &FeatureSource::Keypoint(&ae))?;
    // 2. Every method on every subset: fitted on the train split, scored on validation.
    let mut table = TableOne::new(pairs);
    let pb = bar(
        (TABLE_SUBSETS.len() * TABLE_METHODS.len()) as u64,
        "table",
        a.json,
    )?;
    for (si, (_, shape)) in TABLE_SUBSETS.iter().enumerate() {
        let present = [Split::Train, Split::Validation]
            .iter()
            .all(|sp| !data.split(*sp, *shape).is_empty());
        for (mi, m) in TABLE_METHODS.iter().enumerate() {
            pb.inc(1);
            if !present {
                continue;
            }
            let (feats, ft) = match m.learnt {
                true => (&learnt, FeatureType::Keypoint),
                false => (&eng, FeatureType::Ellipse),
            };
            let job = TransformJob {
                feats,
                ft,
                model: model_of(m.model),
                shape: *shape,
                epochs: a.epochs,
                seed: a.seed,
                weights: [1.0; 4],
                pairs,
                uncertainty: m.nll,
                class_free: m.class_free,
            };
            table.record(mi, si, &fit_transform(&data, &job, &pb)?);
        }
    }
    pb.finish_and_clear();
    // 3. The tables.
    match a.json {
        true => println!("{}", serde_json::to_string_pretty(&table.to_json())?),
        false => table.print(),
    }
    Ok(())
}

/// One row of the paper's Table I: the network, learnt (else engineered) features, β-NLL with
/// an uncertainty head, class-free.
struct TableMethod {
    name: &'static str,
    model: ModelChoice,
    learnt: bool,
    nll: bool,
    class_free: bool,
}

const fn method(
    name: &'static str,
    model: ModelChoice,
    learnt: bool,
    nll: bool,
    class_free: bool,
) -> TableMethod {
    TableMethod {
        name,
        model,
        learnt,
        nll,
        class_free,
    }
}

/// The rows after `const`.
const TABLE_METHODS: [TableMethod; 9] = {
    use ModelChoice::{Linear as Lin, Nonlinear as Non};
    [
        method("linear, eng-feat", Lin, false, false, false),
        method("linear, learnt-feat", Lin, true, false, false),
        method("nonlinear, eng-feat", Non, false, false, false),
        method("nonlinear, learnt-feat", Non, true, false, false),
        method("linear, eng-feat, β-NLL", Lin, false, true, false),
        method("linear, learnt, β-NLL", Lin, true, true, false),
        method("nonlinear, eng, β-NLL", Non, false, true, false),
        method("nonlinear, learnt, β-NLL", Non, true, true, false),
        method("nonlin, learnt, β-NLL, cf", Non, true, true, true),
    ]
};

/// The columns: each shape's recordings, and all of them.
const TABLE_SUBSETS: [(&str, Option<ShapeKind>); 4] = [
    ("disc", Some(ShapeKind::Disc)),
    ("rect", Some(ShapeKind::Rect)),
    ("ellip", Some(ShapeKind::Ellip)),
    ("combined", None),
];

/// Table I and its companions: per metric, a value per row (`const`, then
/// [`TABLE_METHODS`]) and subset ([`TABLE_SUBSETS`]); NaN where a subset lacks a split or a
/// row has no σ.
struct TableOne {
    /// Our MSE, the paper's metric, NLL, % within 1σ, % within 2σ.
    metrics: [TableMetric; 5],
}

/// One metric's title and values `[row][subset]`.
struct TableMetric {
    title: String,
    key: &'static str,
    table_key: &'static str,
    values: Vec<Vec<f64>>,
}

impl TableOne {
    fn new(pairs: PairOptions) -> Self {
        let rows = TABLE_METHODS.len() + 1;
        let metric = |title: String, key, table_key| TableMetric {
            title,
            key,
            table_key,
            values: vec![vec![f64::NAN; TABLE_SUBSETS.len()]; rows],
        };
        TableOne {
            metrics: [
                metric(format!("validation MSE of [tx, ty, cos θ, sin θ] of T_ij (tx, ty in m), mean over components and both pair orders, pairs {}", pairs.label()), "metric", "table"),
                metric("the paper's metric: 0.5 × mean (ŝ − sin θ)² over both pair orders (its Table I's loss)".to_string(), "paper_metric", "paper_table"),
                metric("Gaussian NLL of [tx, ty, θ] per pair (nats, m and rad), with the σ the model reports: its own per pair (β-NLL rows, after the validation temperature) or its validation RMS (MSE rows); in-sample for both".to_string(), "nll", "nll_table"),
                metric("% of validation errors within 1σ, mean over tx, ty, θ (Gaussian 68.3)".to_string(), "within_1sigma", "within_1sigma_table"),
                metric("% within 2σ (Gaussian 95.4)".to_string(), "within_2sigma", "within_2sigma_table"),
            ],
        }
    }

    fn row_names() -> Vec<&'static str> {
        std::iter::once("const")
            .chain(TABLE_METHODS.iter().map(|m| m.name))
            .collect()
    }

    /// Method `mi`'s fit on subset `si` (and the const baseline's, which every fit scores).
    fn record(&mut self, mi: usize, si: usize, fit: &FittedTransform) {
        let m = &mut self.metrics;
        m[0].values[mi + 1][si] = fit.val_mse;
        m[1].values[mi + 1][si] = fit.paper_metric;
        m[0].values[0][si] = fit.const_mse;
        m[1].values[0][si] = fit.const_paper_metric;
        if let Some(c) = &fit.calibration {
            let mean = |v: &[f64; 3]| 100.0 * v.iter().sum::<f64>() / 3.0;
            m[2].values[mi + 1][si] = c.nll;
            m[3].values[mi + 1][si] = mean(&c.within_1sigma);
            m[4].values[mi + 1][si] = mean(&c.within_2sigma);
        }
    }

    fn to_json(&self) -> serde_json::Value {
        let names = Self::row_names();
        let table_json = |t: &[Vec<f64>]| -> serde_json::Value {
            json!(names
                .iter()
                .zip(t)
                .map(|(name, v)| (
                    name.to_string(),
                    json!(TABLE_SUBSETS
                        .iter()
                        .zip(v)
                        .map(|((s, _), m)| (s.to_string(), json!(m)))
                        .collect::<serde_json::Map<_, _>>())
                ))
                .collect::<serde_json::Map<_, _>>())
        };
        let mut doc = serde_json::Map::new();
        for m in &self.metrics {
            doc.insert(m.key.into(), json!(m.title));
            doc.insert(m.table_key.into(), table_json(&m.values));
        }
        doc.insert(
            "splits".into(),
            json!("fitted on the train split, scored on the validation split"),
        );
        serde_json::Value::Object(doc)
    }

    fn print(&self) {
        let names = Self::row_names();
        for m in &self.metrics {
            println!("{}", m.title);
            println!(
                "{:<26} {:>10} {:>10} {:>10} {:>10}",
                "method", "disc", "rect", "ellip", "combined"
            );
            for (name, v) in names.iter().zip(&m.values) {
                println!(
                    "{:<26} {:>10.3e} {:>10.3e} {:>10.3e} {:>10.3e}",
                    name, v[0], v[1], v[2], v[3]
                );
            }
            println!();
        }
    }
}
