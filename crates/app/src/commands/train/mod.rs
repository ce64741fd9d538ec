//! `touchtrack train features | transform | table`.

mod features;
mod table;
mod torch;
mod transform;

pub use features::*;
pub use table::*;
pub use torch::*;
pub use transform::*;

use crate::commands::dataset::DataOptions;
use anyhow::Result;
use clap::{Args, Subcommand};
use std::path::Path;
use touchtrack_data::{Dataset, Split};
use touchtrack_learn::data::TactileDataset;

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
