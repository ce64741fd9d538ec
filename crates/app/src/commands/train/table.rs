//! `train table`: the paper's Table I, every method on every subset.

use super::*;
use crate::commands::dataset::DataOptions;
use crate::commands::progress_bar as bar;
use anyhow::Result;
use clap::builder::TypedValueParser as _;
use clap::Args;
use serde_json::json;
use std::path::PathBuf;
use touchtrack_data::Split;
use touchtrack_geometry::ShapeKind;
use touchtrack_learn::autoencoder::KeypointAutoencoder;
use touchtrack_learn::data::PairOptions;
use touchtrack_learn::pipeline::{features, FeatureSource};
use touchtrack_learn::training::{
    AutoencoderJob, AutoencoderPreset, FittedTransform, TransformJob,
};
use touchtrack_learn::transform::FeatureType;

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

pub(crate) fn train_table(a: &TableArgs) -> Result<()> {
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
pub(crate) struct TableMethod {
    pub(crate) name: &'static str,
    pub(crate) model: ModelChoice,
    pub(crate) learnt: bool,
    pub(crate) nll: bool,
    pub(crate) class_free: bool,
}

pub(crate) const fn method(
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
pub(crate) const TABLE_METHODS: [TableMethod; 9] = {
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
pub(crate) const TABLE_SUBSETS: [(&str, Option<ShapeKind>); 4] = [
    ("disc", Some(ShapeKind::Disc)),
    ("rect", Some(ShapeKind::Rect)),
    ("ellip", Some(ShapeKind::Ellip)),
    ("combined", None),
];

/// Table I and its companions: per metric, a value per row (`const`, then
/// [`TABLE_METHODS`]) and subset ([`TABLE_SUBSETS`]); NaN where a subset lacks a split or a
/// row has no σ.
pub(crate) struct TableOne {
    /// Our MSE, the paper's metric, NLL, % within 1σ, % within 2σ.
    pub(crate) metrics: [TableMetric; 5],
}

/// One metric's title and values `[row][subset]`.
pub(crate) struct TableMetric {
    pub(crate) title: String,
    pub(crate) key: &'static str,
    pub(crate) table_key: &'static str,
    pub(crate) values: Vec<Vec<f64>>,
}

impl TableOne {
    pub(crate) fn new(pairs: PairOptions) -> Self {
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

    pub(crate) fn row_names() -> Vec<&'static str> {
        std::iter::once("const")
            .chain(TABLE_METHODS.iter().map(|m| m.name))
            .collect()
    }

    /// Method `mi`'s fit on subset `si` (and the const baseline's, which every fit scores).
    pub(crate) fn record(&mut self, mi: usize, si: usize, fit: &FittedTransform) {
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

    pub(crate) fn to_json(&self) -> serde_json::Value {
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

    pub(crate) fn print(&self) {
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
