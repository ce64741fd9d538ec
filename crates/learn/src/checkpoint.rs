//! Checkpoints: `model.safetensors` + `config.json` in a model folder, with seeded init.

use crate::LearnError;
use candle_core::{Device, Tensor};
use candle_nn::VarMap;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::Path;

/// Weights file name inside a model folder.
pub const WEIGHTS: &str = "model.safetensors";
/// Config file name inside a model folder.
pub const CONFIG: &str = "config.json";

/// Re-initialises every variable from a seeded generator (candle's CPU RNG cannot be seeded):
/// weights (rank ≥ 2) uniform in `±√(6 / fan_in)` (He, for ReLU), biases zero. Variables are
/// visited in name order, so the same seed gives the same network.
pub fn seeded_init(varmap: &VarMap, seed: u64) -> Result<(), LearnError> {
    let data = varmap
        .data()
        .lock()
        .map_err(|_| LearnError::Invalid("variable map lock poisoned".into()))?;
    let mut names: Vec<&String> = data.keys().collect();
    names.sort();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    for name in names {
        let var = &data[name];
        let dims = var.dims().to_vec();
        let n: usize = dims.iter().product();
        let values: Vec<f32> = if dims.len() >= 2 {
            let fan_in: usize = dims[1..].iter().product();
            let bound = (6.0 / fan_in as f64).sqrt() as f32;
            (0..n).map(|_| rng.random_range(-bound..bound)).collect()
        } else {
            vec![0.0; n]
        };
        var.set(&Tensor::from_vec(values, dims.as_slice(), &Device::Cpu)?)?;
    }
    Ok(())
}

/// Adam (no weight decay) over every variable of `varmap`.
pub fn adam(varmap: &VarMap, learning_rate: f64) -> Result<candle_nn::AdamW, LearnError> {
    let params = candle_nn::ParamsAdamW {
        lr: learning_rate,
        weight_decay: 0.0,
        ..Default::default()
    };
    Ok(<candle_nn::AdamW as candle_nn::Optimizer>::new(
        varmap.all_vars(),
        params,
    )?)
}

/// Writes the config (pretty JSON) and the weights into `dir`, a folder being built (see
/// [`save_folder`] for the complete-or-absent model folder).
pub fn save_into(
    dir: &Path,
    config: &serde_json::Value,
    varmap: &VarMap,
) -> Result<(), LearnError> {
    std::fs::create_dir_all(dir).map_err(|e| LearnError::Model {
        path: dir.to_path_buf(),
        problem: e.to_string(),
    })?;
    varmap.save(dir.join(WEIGHTS))?;
    let text =
        serde_json::to_string_pretty(config).map_err(|e| LearnError::Invalid(e.to_string()))?;
    touchtrack_sim::dataset::write_atomic(&dir.join(CONFIG), text.as_bytes())?;
    Ok(())
}

/// Builds the model folder `dir` by `fill` in a staging folder and swaps it in whole, so a
/// model folder is complete or absent, and an existing one survives a failed save.
pub fn save_folder(
    dir: &Path,
    overwrite: touchtrack_io::Overwrite,
    fill: impl FnOnce(&Path) -> Result<(), LearnError>,
) -> Result<(), LearnError> {
    let out = touchtrack_io::OutputDir::create(dir, overwrite)?;
    fill(out.path())?;
    out.commit()?;
    Ok(())
}

/// Reads a model folder's config.
pub fn read_config(dir: &Path) -> Result<serde_json::Value, LearnError> {
    let path = dir.join(CONFIG);
    let text = std::fs::read_to_string(&path).map_err(|e| LearnError::Model {
        path: path.clone(),
        problem: format!("cannot read the model config: {e}"),
    })?;
    serde_json::from_str(&text).map_err(|e| LearnError::Model {
        path,
        problem: format!("invalid JSON: {e}"),
    })
}

/// Loads the weights into `varmap`, which must hold exactly the same names and shapes.
pub fn load_weights(dir: &Path, varmap: &VarMap) -> Result<(), LearnError> {
    let path = dir.join(WEIGHTS);
    if !path.is_file() {
        return Err(LearnError::Model {
            path,
            problem: "weights file is missing".into(),
        });
    }
    let tensors =
        candle_core::safetensors::load(&path, &Device::Cpu).map_err(|e| LearnError::Model {
            path: path.clone(),
            problem: format!("not a readable safetensors file: {e}"),
        })?;
    let data = varmap
        .data()
        .lock()
        .map_err(|_| LearnError::Invalid("variable map lock poisoned".into()))?;
    for (name, var) in data.iter() {
        let t = tensors.get(name).ok_or_else(|| LearnError::Model {
            path: path.clone(),
            problem: format!("tensor {name:?} required by the config is missing"),
        })?;
        if t.dims() != var.dims() {
            return Err(LearnError::Model {
                path: path.clone(),
                problem: format!(
                    "tensor {name:?} has shape {:?} but the config needs {:?}",
                    t.dims(),
                    var.dims()
                ),
            });
        }
        var.set(&t.to_dtype(candle_core::DType::F32)?)?;
    }
    if let Some(extra) = tensors.keys().find(|k| !data.contains_key(*k)) {
        return Err(LearnError::Model {
            path,
            problem: format!("tensor {extra:?} is not part of the configured architecture"),
        });
    }
    Ok(())
}
