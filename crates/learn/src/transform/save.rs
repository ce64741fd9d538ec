//! Saving and loading a network (`model.safetensors` + `config.json`).

use super::*;
use crate::checkpoint;
use crate::LearnError;
use std::path::Path;

impl TransformNet {
    /// Saves to a model folder, whole or not at all.
    pub fn save(&self, dir: &Path, overwrite: touchtrack_io::Overwrite) -> Result<(), LearnError> {
        checkpoint::save_folder(dir, overwrite, |d| self.save_into(d))
    }

    /// Writes the config and weights into `dir`, a folder being built.
    pub fn save_into(&self, dir: &Path) -> Result<(), LearnError> {
        let config =
            serde_json::json!({ "kind": "transform", "format_version": 1, "config": self.config });
        checkpoint::save_into(dir, &config, &self.varmap)
    }

    /// Loads from a model folder, checking the feature type when one is expected.
    pub fn load(dir: &Path, expect: Option<FeatureType>) -> Result<Self, LearnError> {
        let cfg = checkpoint::read_config(dir)?;
        let path = dir.join(checkpoint::CONFIG);
        if cfg.get("kind").and_then(|k| k.as_str()) != Some("transform") {
            return Err(LearnError::Model {
                path,
                problem: format!("not a transform network (kind {:?})", cfg.get("kind")),
            });
        }
        let config: TransformConfig =
            serde_json::from_value(cfg["config"].clone()).map_err(|e| LearnError::Model {
                path: path.clone(),
                problem: format!("bad config: {e}"),
            })?;
        config.validate().map_err(|problem| LearnError::Model {
            path: path.clone(),
            problem: format!("config.{problem}"),
        })?;
        if let Some(t) = expect {
            if t != config.feature_type {
                return Err(LearnError::Model {
                    path,
                    problem: format!(
                        "model is for {:?} features, but {t:?} features were asked for",
                        config.feature_type
                    ),
                });
            }
        }
        let net = Self::new(config)?;
        checkpoint::load_weights(dir, &net.varmap)?;
        Ok(net)
    }
}
