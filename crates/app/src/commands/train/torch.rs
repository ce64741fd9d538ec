//! `train export-torch` and `train import-torch`: the auto-encoder's weights to and from
//! PyTorch.

use anyhow::Result;
use clap::Args;
use serde_json::json;
use std::path::PathBuf;
use touchtrack_learn::autoencoder::KeypointAutoencoder;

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

pub(crate) fn export_torch(a: &ExportTorchArgs) -> Result<()> {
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

pub(crate) fn import_torch(a: &ImportTorchArgs) -> Result<()> {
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
