//! `touchtrack train features | transform | table`.

use crate::commands::progress_bar as bar;
use anyhow::{bail, Context, Result};
use clap::builder::TypedValueParser as _;
use clap::{Args, Subcommand, ValueEnum};
use indicatif::ProgressBar;
use serde_json::json;
use std::path::{Path, PathBuf};
use touchtrack_geometry::ShapeKind;
use touchtrack_learn::autoencoder::{correlation, AutoencoderConfig, KeypointAutoencoder};
use touchtrack_learn::data::TactileDataset;
use touchtrack_learn::model::TactileModel;
use touchtrack_learn::pipeline::{examples, features, FeatureSource};
use touchtrack_learn::transform::{
    const_baseline_mse, feature_stats, FeatureType, TransformConfig, TransformModel, TransformNet,
};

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
    /// Dataset folder (from `touchtrack simulate`).
    #[arg(long)]
    pub data: PathBuf,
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

/// Arguments of `touchtrack train transform`.
#[derive(Args, Debug)]
pub struct TransformArgs {
    /// Dataset folder.
    #[arg(long)]
    pub data: PathBuf,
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
    /// Loss weights of tx, ty, cos θ, sin θ (comma-separated).
    #[arg(long, default_value = "1,1,1,1")]
    pub loss_weights: String,
    /// Print one JSON object at the end.
    #[arg(long)]
    pub json: bool,
}

fn parse_weights(s: &str) -> Result<[f64; 4]> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("--loss-weights {s:?}: expected four numbers"))?;
    match v.as_slice() {
        [a, b, c, d]
            if v.iter().all(|w| w.is_finite() && *w >= 0.0) && v.iter().any(|w| *w > 0.0) =>
        {
            Ok([*a, *b, *c, *d])
        }
        _ => bail!("--loss-weights {s:?}: expected four non-negative numbers, not all zero"),
    }
}

/// Arguments of `touchtrack train table`.
#[derive(Args, Debug)]
pub struct TableArgs {
    /// Dataset folder.
    #[arg(long)]
    pub data: PathBuf,
    /// Auto-encoder model folder; trained first (fast preset) when absent.
    #[arg(long)]
    pub feature_model: Option<PathBuf>,
    /// Epochs of each transform network.
    #[arg(long, default_value_t = 40)]
    pub epochs: usize,
    /// Epochs of the auto-encoder when it is trained here.
    #[arg(long)]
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
    }
}

/// Trains the auto-encoder on the training split; returns it with its report.
fn fit_autoencoder(
    data: &TactileDataset,
    preset: Preset,
    epochs: Option<usize>,
    keypoints: usize,
    concentration: Option<f64>,
    seed: u64,
    quiet: bool,
) -> Result<(KeypointAutoencoder, serde_json::Value)> {
    let mut cfg = match preset {
        Preset::Fast => AutoencoderConfig::fast(),
        Preset::Paper => AutoencoderConfig::paper(),
    };
    cfg.input = data.size.0.min(data.size.1) as usize;
    cfg.input -= cfg.input % (1 << (cfg.blocks.len() - 1));
    cfg.keypoints = keypoints;
    cfg.seed = seed;
    if keypoints > 1 {
        cfg.separation_weight = 1.0;
    }
    if let Some(e) = epochs {
        cfg.epochs = e;
    }
    if let Some(w) = concentration {
        anyhow::ensure!(w.is_finite() && w >= 0.0, "--concentration must be ≥ 0");
        cfg.concentration_weight = w;
    }
    let train = data.split(false, None);
    let val = data.split(true, None);
    let mut net = KeypointAutoencoder::new(cfg.clone())?;
    let steps = train.len().div_ceil(cfg.batch) * cfg.epochs;
    let pb = bar(steps as u64, "auto-encoder", quiet)?;
    let start = std::time::Instant::now();
    let losses = net.train(data, &train, |e, _, _, l| {
        pb.inc(1);
        pb.set_message(format!("epoch {} loss {l:.5}", e + 1));
    })?;
    pb.finish_and_clear();
    let seconds = start.elapsed().as_secs_f64();
    let val_loss = net.evaluate(data, &val)?;
    // The learnt keypoint should follow the patch: correlate its x with the gel contact location.
    let kp = net.keypoints(data, &val)?;
    let kx: Vec<f64> = kp.iter().map(|k| k[0]).collect();
    let u: Vec<f64> = val.iter().map(|&i| data.samples[i].gel_u).collect();
    let corr = correlation(&kx, &u).abs();
    let report = json!({
        "train_images": train.len(), "val_images": val.len(), "epochs": cfg.epochs,
        "epoch_losses": losses, "val_loss": val_loss, "train_seconds": seconds,
        "seconds_per_epoch": seconds / cfg.epochs.max(1) as f64,
        "keypoint_gel_correlation": corr,
    });
    Ok((net, report))
}

fn contact_report(data: &TactileDataset) -> serde_json::Value {
    json!(data.contact_precision_recall().iter().map(|(k, p, r)| json!({"shape": format!("{k:?}").to_lowercase(), "precision": p, "recall": r})).collect::<Vec<_>>())
}

/// Trains and saves the auto-encoder of `a`; returns its report.
pub fn features_model(a: &FeaturesArgs, quiet: bool) -> Result<serde_json::Value> {
    anyhow::ensure!(
        (1..=64).contains(&a.keypoints),
        "--keypoints must be between 1 and 64"
    );
    let overwrite = crate::commands::prepare_output(&a.out, a.force, &[&a.data])?;
    let data = TactileDataset::load(&a.data, a.max_per_sequence)?;
    let (net, report) = fit_autoencoder(
        &data,
        a.preset,
        a.epochs,
        a.keypoints,
        a.concentration,
        a.seed,
        quiet,
    )?;
    let contact = contact_report(&data);
    net.save(
        &a.out,
        json!({"training": report, "contact_detection": contact, "data": a.data.display().to_string()}),
        overwrite,
    )?;
    Ok(
        json!({"model": a.out.display().to_string(), "training": report, "contact_detection": contact}),
    )
}

fn train_features(a: &FeaturesArgs) -> Result<()> {
    let doc = features_model(a, a.json)?;
    let report = &doc["training"];
    let contact = &doc["contact_detection"];
    if a.json {
        println!("{}", serde_json::to_string_pretty(&doc)?);
    } else {
        println!(
            "trained keypoint auto-encoder on {} images ({} validation) → {}",
            report["train_images"],
            report["val_images"],
            a.out.display()
        );
        println!(
            "validation loss {:.6}, {:.1} s per epoch",
            report["val_loss"].as_f64().unwrap_or(f64::NAN),
            report["seconds_per_epoch"].as_f64().unwrap_or(f64::NAN)
        );
        println!(
            "keypoint x vs true gel contact location: |correlation| = {:.4}",
            report["keypoint_gel_correlation"]
                .as_f64()
                .unwrap_or(f64::NAN)
        );
        for c in contact.as_array().into_iter().flatten() {
            println!(
                "contact detection {:<6} precision {:.3} recall {:.3}",
                c["shape"].as_str().unwrap_or(""),
                c["precision"].as_f64().unwrap_or(0.0),
                c["recall"].as_f64().unwrap_or(0.0)
            );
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

/// Trains one transform network on `shape` (None = all) and returns (net, val MSE, const MSE).
#[allow(clippy::too_many_arguments)]
fn fit_transform(
    data: &TactileDataset,
    feats: &[Vec<f64>],
    ft: FeatureType,
    model: ModelChoice,
    shape: Option<ShapeKind>,
    epochs: usize,
    seed: u64,
    weights: [f64; 4],
    pb: &ProgressBar,
) -> Result<(TransformNet, f64, f64)> {
    let train_idx = data.split(false, shape);
    let val_idx = data.split(true, shape);
    let train = examples(data, &train_idx, feats);
    let val = examples(data, &val_idx, feats);
    if train.is_empty() || val.is_empty() {
        bail!(
            "not enough pairs (train {}, validation {}): simulate more sequences",
            train.len(),
            val.len()
        );
    }
    let train_feats: Vec<Vec<f64>> = train_idx.iter().map(|&i| feats[i].clone()).collect();
    let (mean, std) = feature_stats(&train_feats);
    let mut cfg = TransformConfig::new(ft, model_of(model), mean, std);
    cfg.epochs = epochs;
    cfg.seed = seed;
    cfg.loss_weights = weights;
    let mut net = TransformNet::new(cfg)?;
    let what = format!(
        "{ft:?} {model:?} {}",
        shape
            .map(|k| format!("{k:?}"))
            .unwrap_or_else(|| "combined".into())
    )
    .to_lowercase();
    net.train(&train, |e, l| {
        pb.set_message(format!("{what}: epoch {}/{epochs} loss {l:.3e}", e + 1))
    })?;
    let mse = net.validation_mse(&val)?;
    // The validation errors become the tactile factor's noise when tracking.
    net.calibrate(&val)?;
    Ok((net, mse, const_baseline_mse(&train, &val)))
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
) -> Result<Vec<Vec<f64>>> {
    match f {
        FeatureChoice::Ellipse => Ok(features(data, &FeatureSource::Ellipse)?),
        FeatureChoice::Keypoint => {
            let dir = model.context(
                "--features keypoint needs --feature-model DIR (from `touchtrack train features`)",
            )?;
            let net = KeypointAutoencoder::load(dir)?;
            Ok(features(data, &FeatureSource::Keypoint(&net))?)
        }
    }
}

/// Trains and saves the transform network of `a`; returns its report.
pub fn transform_model(a: &TransformArgs, quiet: bool) -> Result<serde_json::Value> {
    anyhow::ensure!(
        a.features != FeatureChoice::Keypoint || a.feature_model.is_some(),
        "--features keypoint needs --feature-model DIR (from `touchtrack train features`)"
    );
    let mut inputs = vec![a.data.as_path()];
    inputs.extend(a.feature_model.as_deref());
    let overwrite = crate::commands::prepare_output(&a.out, a.force, &inputs)?;
    let weights = parse_weights(&a.loss_weights)?;
    let data = TactileDataset::load(&a.data, 0)?;
    let feats = load_features(&data, a.features, a.feature_model.as_deref())?;
    let pb = bar(1, "transform", quiet)?;
    let (net, mse, const_mse) = fit_transform(
        &data,
        &feats,
        feature_type(a.features),
        a.model,
        None,
        a.epochs,
        a.seed,
        weights,
        &pb,
    )?;
    pb.finish_and_clear();
    // Keypoint models carry their auto-encoder, so the folder alone is enough to track with.
    TactileModel::save_bundle(&net, a.feature_model.as_deref(), &a.out, overwrite)?;
    Ok(json!({
        "model": a.out.display().to_string(), "val_mse": mse, "const_val_mse": const_mse,
        "residual_sigma": net.config.residual_sigma, "const_residual_sigma": net.config.const_residual_sigma,
    }))
}

fn train_transform(a: &TransformArgs) -> Result<()> {
    let doc = transform_model(a, a.json)?;
    let (mse, const_mse) = (
        doc["val_mse"].as_f64().unwrap_or(f64::NAN),
        doc["const_val_mse"].as_f64().unwrap_or(f64::NAN),
    );
    if a.json {
        println!("{}", serde_json::to_string_pretty(&doc)?);
    } else {
        println!("validation MSE {mse:.3e} (const baseline {const_mse:.3e}; mean over [tx, ty, cos θ, sin θ] and both pair orders) → {}", a.out.display());
    }
    Ok(())
}

fn train_table(a: &TableArgs) -> Result<()> {
    let data = TactileDataset::load(&a.data, 0)?;
    let ae = match &a.feature_model {
        Some(dir) => KeypointAutoencoder::load(dir)?,
        None => {
            fit_autoencoder(
                &data,
                Preset::Fast,
                a.feature_epochs,
                1,
                None,
                a.seed,
                a.json,
            )?
            .0
        }
    };
    let eng = features(&data, &FeatureSource::Ellipse)?;
    let learnt = features(&data, &FeatureSource::Keypoint(&ae))?;
    let subsets: [(&str, Option<ShapeKind>); 4] = [
        ("disc", Some(ShapeKind::Disc)),
        ("rect", Some(ShapeKind::Rect)),
        ("ellip", Some(ShapeKind::Ellip)),
        ("combined", None),
    ];
    let methods = [
        ("linear, eng-feat", ModelChoice::Linear, false),
        ("linear, learnt-feat", ModelChoice::Linear, true),
        ("nonlinear, eng-feat", ModelChoice::Nonlinear, false),
        ("nonlinear, learnt-feat", ModelChoice::Nonlinear, true),
    ];
    let pb = bar((subsets.len() * methods.len()) as u64, "table", a.json)?;
    let mut rows: Vec<(String, Vec<f64>)> = vec![("const".into(), Vec::new())];
    rows.extend(methods.iter().map(|m| (m.0.to_string(), Vec::new())));
    for (_, shape) in subsets {
        let mut const_mse = f64::NAN;
        for (mi, (_, model, learned)) in methods.iter().enumerate() {
            let (f, ft) = if *learned {
                (&learnt, FeatureType::Keypoint)
            } else {
                (&eng, FeatureType::Ellipse)
            };
            let (_, mse, c) =
                fit_transform(&data, f, ft, *model, shape, a.epochs, a.seed, [1.0; 4], &pb)?;
            const_mse = c;
            rows[mi + 1].1.push(mse);
            pb.inc(1);
        }
        rows[0].1.push(const_mse);
    }
    pb.finish_and_clear();
    if a.json {
        let table: serde_json::Map<String, serde_json::Value> = rows
            .iter()
            .map(|(name, v)| {
                (
                    name.clone(),
                    json!(subsets
                        .iter()
                        .zip(v)
                        .map(|((s, _), m)| (s.to_string(), json!(m)))
                        .collect::<serde_json::Map<_, _>>()),
                )
            })
            .collect();
        println!(
            "{}",
            serde_json::to_string_pretty(
                &json!({"metric": "validation MSE of [tx, ty, cos θ, sin θ] of T_ij (tx, ty in m), mean over components and both pair orders, pairs k ∈ [10, 40]", "table": table})
            )?
        );
    } else {
        println!("Validation loss (MSE of [tx, ty, cos θ, sin θ] of T_ij, tx/ty in m; mean over components and both pair orders; pairs k ∈ [10, 40])");
        println!(
            "{:<24} {:>10} {:>10} {:>10} {:>10}",
            "method", "disc", "rect", "ellip", "combined"
        );
        for (name, v) in &rows {
            println!(
                "{:<24} {:>10.3e} {:>10.3e} {:>10.3e} {:>10.3e}",
                name, v[0], v[1], v[2], v[3]
            );
        }
    }
    Ok(())
}
