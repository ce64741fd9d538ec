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
/// The model-folder format this build reads and writes.
pub const FORMAT_VERSION: u64 = 1;
/// Key of the integrity record inside a saved config.
const CHECKSUM: &str = "checksum";

/// FNV-1a (64 bit): a fast fingerprint to detect edits, not an adversarial hash.
fn fnv1a64(bytes: &[u8]) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    format!("{h:016x}")
}

/// The fingerprints of a config (without its checksum record) and of the weights bytes.
fn fingerprints(config: &serde_json::Value, weights: &[u8]) -> serde_json::Value {
    let mut bare = config.clone();
    if let Some(o) = bare.as_object_mut() {
        o.remove(CHECKSUM);
    }
    // serde_json's maps are sorted, so the text is canonical.
    serde_json::json!({
        "config_fnv1a64": fnv1a64(bare.to_string().as_bytes()),
        "weights_fnv1a64": fnv1a64(weights),
    })
}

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
    let weights_path = dir.join(WEIGHTS);
    varmap.save(&weights_path)?;
    let weights = std::fs::read(&weights_path).map_err(|e| LearnError::Model {
        path: weights_path.clone(),
        problem: e.to_string(),
    })?;
    // Rewritten through our writer: the serialiser's own file is private (0600), every
    // other output is an ordinary 0644 file.
    touchtrack_data::write_atomic(&weights_path, &weights)?;
    let mut config = config.clone();
    let stamp = fingerprints(&config, &weights);
    if let Some(o) = config.as_object_mut() {
        o.insert(CHECKSUM.into(), stamp);
    }
    let text =
        serde_json::to_string_pretty(&config).map_err(|e| LearnError::Invalid(e.to_string()))?;
    touchtrack_data::write_atomic(&dir.join(CONFIG), text.as_bytes())?;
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
    let config: serde_json::Value = serde_json::from_str(&text).map_err(|e| LearnError::Model {
        path: path.clone(),
        problem: format!("invalid JSON: {e}"),
    })?;
    let bad = |problem: String| LearnError::Model {
        path: path.clone(),
        problem,
    };
    match config.get("format_version").and_then(|v| v.as_u64()) {
        Some(FORMAT_VERSION) => {}
        Some(v) => {
            return Err(bad(format!(
                "format_version {v} is not supported (this build reads {FORMAT_VERSION})"
            )))
        }
        None => return Err(bad("format_version is missing or not a number".into())),
    }
    verify_checksum(dir, &config).map_err(bad)?;
    Ok(config)
}

/// Compares a saved config's checksum record (when it has one; models converted by other
/// tools may not) with the files, so a hand-edited config or weights file is refused.
fn verify_checksum(dir: &Path, config: &serde_json::Value) -> Result<(), String> {
    let Some(saved) = config.get(CHECKSUM) else {
        return Ok(());
    };
    let Ok(weights) = std::fs::read(dir.join(WEIGHTS)) else {
        // Missing or unreadable weights are reported by `load_weights`, naming the file.
        return Ok(());
    };
    let now = fingerprints(config, &weights);
    for (part, file) in [("config_fnv1a64", CONFIG), ("weights_fnv1a64", WEIGHTS)] {
        if saved.get(part) != now.get(part) {
            return Err(format!(
                "{file} was changed after the model was saved (checksum mismatch); \
                 restore it or retrain"
            ));
        }
    }
    Ok(())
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
        let t = t.to_dtype(candle_core::DType::F32)?;
        let bad_values = t
            .flatten_all()?
            .to_vec1::<f32>()?
            .iter()
            .filter(|v| !v.is_finite())
            .count();
        if bad_values > 0 {
            return Err(LearnError::Model {
                path: path.clone(),
                problem: format!("tensor {name:?} has {bad_values} NaN or infinite values"),
            });
        }
        var.set(&t)?;
    }
    if let Some(extra) = tensors.keys().find(|k| !data.contains_key(*k)) {
        return Err(LearnError::Model {
            path,
            problem: format!("tensor {extra:?} is not part of the configured architecture"),
        });
    }
    Ok(())
}
