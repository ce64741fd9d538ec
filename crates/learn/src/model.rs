//! A trained tactile model as the tracker uses it: a feature extractor (engineered ellipse or a
//! keypoint auto-encoder) plus a transform network, stored as one self-contained folder.
//!
//! Layout: `DIR/config.json` + `DIR/model.safetensors` (the transform network) and, for keypoint
//! features, `DIR/features/` (the auto-encoder it was trained on).

use crate::autoencoder::KeypointAutoencoder;
use crate::data::normalize_image;
use crate::ellipse::ellipse_features;
use crate::transform::{FeatureType, TransformNet};
use crate::{checkpoint, LearnError};
use image::RgbImage;
use std::path::Path;
use touchtrack_data::ContactClass;
use touchtrack_geometry::Pose2;

/// Sub-folder of a tactile model holding its auto-encoder.
pub const FEATURES_DIR: &str = "features";

/// Turns a tactile image (and its sensor's contact-free background) into a feature vector.
pub enum FeatureExtractor {
    /// Engineered ellipse features.
    Ellipse,
    /// Keypoints of an auto-encoder.
    Keypoint(Box<KeypointAutoencoder>),
}

impl FeatureExtractor {
    /// The feature type.
    pub fn feature_type(&self) -> FeatureType {
        match self {
            FeatureExtractor::Ellipse => FeatureType::Ellipse,
            FeatureExtractor::Keypoint(_) => FeatureType::Keypoint,
        }
    }

    /// Features of `images` (all of one size), against the mean contact-free image
    /// `background` (row-major RGB).
    pub fn features(
        &self,
        images: &[&RgbImage],
        background: &[f32],
    ) -> Result<Vec<Vec<f64>>, LearnError> {
        if let Some(bad) = images
            .iter()
            .find(|i| (i.width() * i.height() * 3) as usize != background.len())
        {
            return Err(LearnError::Invalid(format!(
                "tactile image is {}×{}, but the background has {} values",
                bad.width(),
                bad.height(),
                background.len()
            )));
        }
        match self {
            FeatureExtractor::Ellipse => Ok(images
                .iter()
                .map(|i| ellipse_features(i, background).to_vec())
                .collect()),
            FeatureExtractor::Keypoint(net) => {
                let Some(first) = images.first() else {
                    return Ok(Vec::new());
                };
                let norm: Vec<Vec<f32>> = images
                    .iter()
                    .map(|i| normalize_image(i, background))
                    .collect();
                net.keypoints_of(&norm, first.dimensions())
            }
        }
    }
}

/// FNV-1a over a feature folder's config then weights bytes (16 hex digits).
pub fn features_checksum(dir: &Path) -> Result<String, LearnError> {
    let mut bytes = Vec::new();
    for f in [checkpoint::CONFIG, checkpoint::WEIGHTS] {
        let path = dir.join(f);
        let b = touchtrack_io::read_input_file(&path, 1 << 32).map_err(|e| LearnError::Model {
            path: path.clone(),
            problem: format!("cannot read: {e}"),
        })?;
        bytes.extend_from_slice(&(b.len() as u64).to_le_bytes());
        bytes.extend_from_slice(&b);
    }
    Ok(touchtrack_data::checksum(&bytes))
}

/// Refuses a `features/` folder other than the one the transform network was trained on.
fn check_features_checksum(fdir: &Path, expected: Option<&str>) -> Result<(), LearnError> {
    let Some(expected) = expected else {
        return Err(LearnError::Model {
            path: fdir.to_path_buf(),
            problem: "the transform network records no checksum of its auto-encoder (saved by \
                      an older touchtrack), so features/ cannot be checked: retrain the \
                      transform network"
                .into(),
        });
    };
    if features_checksum(fdir)? != expected {
        return Err(LearnError::Model {
            path: fdir.to_path_buf(),
            problem: "is not the auto-encoder this transform network was trained with \
                      (checksum mismatch): restore it or retrain the transform network"
                .into(),
        });
    }
    Ok(())
}

/// Feature extractor + transform network: from two tactile images to `T_ij`.
pub struct TactileModel {
    /// Image → features.
    pub features: FeatureExtractor,
    /// Features of two images ⊗ class → `T_ij`.
    pub transform: TransformNet,
}

impl TactileModel {
    /// Loads a model folder; `expect` checks the feature type.
    pub fn load(dir: &Path, expect: Option<FeatureType>) -> Result<Self, LearnError> {
        let transform = TransformNet::load(dir, expect)?;
        let features = match transform.config.feature_type {
            FeatureType::Ellipse => FeatureExtractor::Ellipse,
            FeatureType::Keypoint => {
                let fdir = dir.join(FEATURES_DIR);
                if !fdir.join(checkpoint::CONFIG).is_file() {
                    return Err(LearnError::Model {
                        path: fdir,
                        problem: "keypoint model without its auto-encoder (expected features/config.json)".into(),
                    });
                }
                check_features_checksum(&fdir, transform.config.features_fnv1a64.as_deref())?;
                let ae = KeypointAutoencoder::load(&fdir)?;
                if 2 * ae.config.keypoints != transform.config.feature_dim {
                    return Err(LearnError::Model {
                        path: fdir.join(checkpoint::CONFIG),
                        problem: format!(
                            "auto-encoder gives {} features, the transform network expects {}",
                            2 * ae.config.keypoints,
                            transform.config.feature_dim
                        ),
                    });
                }
                FeatureExtractor::Keypoint(Box::new(ae))
            }
        };
        Ok(Self {
            features,
            transform,
        })
    }

    /// Saves the transform network into `dir` and, for keypoint features, a copy of the
    /// auto-encoder folder `autoencoder_dir` into `dir/features`; the network's config must
    /// then carry that folder's [`features_checksum`] (set it before saving).
    pub fn save_bundle(
        transform: &TransformNet,
        autoencoder_dir: Option<&Path>,
        dir: &Path,
        overwrite: touchtrack_io::Overwrite,
    ) -> Result<(), LearnError> {
        checkpoint::save_folder(dir, overwrite, |d| {
            Self::fill_bundle(transform, autoencoder_dir, d)
        })
    }

    fn fill_bundle(
        transform: &TransformNet,
        autoencoder_dir: Option<&Path>,
        dir: &Path,
    ) -> Result<(), LearnError> {
        transform.save_into(dir)?;
        if transform.config.feature_type == FeatureType::Keypoint {
            let src = autoencoder_dir.ok_or_else(|| {
                LearnError::Invalid("a keypoint transform model needs its auto-encoder".into())
            })?;
            if transform.config.features_fnv1a64.as_deref() != Some(&features_checksum(src)?) {
                return Err(LearnError::Invalid(format!(
                    "the transform network's features_fnv1a64 is not the checksum of {}",
                    src.display()
                )));
            }
            let dst = dir.join(FEATURES_DIR);
            std::fs::create_dir_all(&dst).map_err(|e| LearnError::Model {
                path: dst.clone(),
                problem: e.to_string(),
            })?;
            for f in [checkpoint::CONFIG, checkpoint::WEIGHTS] {
                let bytes = std::fs::read(src.join(f)).map_err(|e| LearnError::Model {
                    path: src.join(f),
                    problem: format!("cannot read: {e}"),
                })?;
                touchtrack_data::write_atomic(&dst.join(f), &bytes)?;
            }
        }
        Ok(())
    }

    /// The predicted `T_ij` from the features of images i and j and the contact class.
    /// (cos, sin) become an angle as the model's config says (`atan2`, or the paper's `asin`).
    pub fn relative_pose(
        &self,
        fi: &[f64],
        fj: &[f64],
        class: ContactClass,
    ) -> Result<Pose2, LearnError> {
        let p = self.transform.predict(fi, fj, class)?;
        Ok(Pose2::new(p[0], p[1], self.transform.angle_of(&p)))
    }
}
