//! Contact detection from background statistics (docs/design.md §5).

use image::RgbImage;
use serde::{Deserialize, Serialize};
use touchtrack_data::MeanStdImage;

/// Per-pixel-channel mean and std of contact-free images, and a threshold on the fraction of
/// pixel-channels whose |z-score| exceeds [`ContactDetector::Z`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ContactDetector {
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Mean per pixel-channel (row-major, RGB interleaved).
    pub mean: Vec<f32>,
    /// Std per pixel-channel.
    pub std: Vec<f32>,
    /// Contact when the outlier fraction exceeds this.
    pub threshold: f64,
}

impl ContactDetector {
    /// The z-score that makes a pixel-channel an outlier.
    pub const Z: f32 = 4.0;

    /// Smallest std a pixel-channel is given.
    pub const STD_FLOOR: f32 = 1.5;

    /// Fits the statistics on contact-free images (at least two, all the same size).
    pub fn fit(images: &[&RgbImage], threshold: f64) -> Result<Self, crate::LearnError> {
        let bg = MeanStdImage::fit(images)
            .map_err(|e| crate::LearnError::Invalid(format!("contact detector: {e}")))?;
        Ok(Self::from_background(&bg, threshold))
    }

    /// The detector of a sensor whose background statistics are known (e.g. a recording's
    /// `mean_std_img.json`).
    pub fn from_background(bg: &MeanStdImage, threshold: f64) -> Self {
        // A floor on the std keeps saturated or very quiet pixels from firing on rounding.
        Self {
            width: bg.width,
            height: bg.height,
            mean: bg.mean.clone(),
            std: bg.std.iter().map(|s| s.max(Self::STD_FLOOR)).collect(),
            threshold,
        }
    }

    /// Fraction of pixel-channels with |z| > 4.
    pub fn outlier_fraction(&self, img: &RgbImage) -> f64 {
        let raw = img.as_raw();
        if raw.len() != self.mean.len() {
            return 1.0;
        }
        let out = raw
            .iter()
            .zip(&self.mean)
            .zip(&self.std)
            .filter(|((v, m), s)| ((**v as f32 - **m) / **s).abs() > Self::Z)
            .count();
        out as f64 / raw.len() as f64
    }

    /// Contact decision.
    pub fn is_contact(&self, img: &RgbImage) -> bool {
        self.outlier_fraction(img) > self.threshold
    }
}

/// Precision and recall of contact decisions against truth.
pub fn precision_recall(pred: &[bool], truth: &[bool]) -> (f64, f64) {
    let tp = pred.iter().zip(truth).filter(|(p, t)| **p && **t).count() as f64;
    let fp = pred.iter().zip(truth).filter(|(p, t)| **p && !**t).count() as f64;
    let fneg = pred.iter().zip(truth).filter(|(p, t)| !**p && **t).count() as f64;
    (
        if tp + fp > 0.0 { tp / (tp + fp) } else { 1.0 },
        if tp + fneg > 0.0 {
            tp / (tp + fneg)
        } else {
            1.0
        },
    )
}
