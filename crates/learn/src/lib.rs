//! Tactile learning: from pairs of tactile images to the sensor's relative pose (docs/design.md §5).
//!
//! This crate owns the first stage of the paper: [`contact`] detection from per-sensor
//! background statistics; [`ellipse`] engineered features (background subtraction, Otsu
//! threshold, largest connected region, direct least-squares ellipse fit); the keypoint
//! [`autoencoder`] (ResNet-style encoder, spatial soft-argmax keypoints, Gaussian-blob bottleneck,
//! convolutional decoder); the [`transform`] networks (features of two images ⊗ one-hot class,
//! or class-free → `[tx, ty, cos θ, sin θ]`, optionally with a β-NLL-trained log-variance of
//! `[tx, ty, θ]` per pair); [`calibration`] (coverage, NLL, reliability, the validated temperature
//! and episode design effect of that σ); the [`gel_contact`] readout (one frame's features →
//! the angle between the sensor and the surface normal it touches, an absolute reading beside
//! the relative poses); the [`data`] pipeline (sequences → samples → training pairs); and
//! checkpoints as safetensors plus a JSON config ([`checkpoint`]); and the [`model`] bundle the
//! tracker loads (feature extractor + transform network in one folder); [`training`] runs both
//! trainings as library calls with typed reports, and [`torch_weights`] moves auto-encoder
//! weights to and from the repository's PyTorch reference model. Networks run on `candle`
//! (CPU) with our own fused ops where candle's are slow ([`conv`]: im2col convolution, in place for stride 1,
//! add-ReLU, 2× upsampling) and glibc told to keep freed buffers ([`allocator`]); weights are
//! initialised from our own seeded generator so training is reproducible.
//! The contact detector, Otsu, region growing and the ellipse fit are hand-written (small and
//! exact); tensors, autograd and Adam are candle's.
//!
//! ```
//! use image::RgbImage;
//! use touchtrack_learn::contact::ContactDetector;
//! // Background statistics from contact-free frames, then a decision per frame.
//! let quiet: Vec<RgbImage> = (0..4u8).map(|k| RgbImage::from_pixel(8, 8, image::Rgb([100 + k % 2, 120, 90]))).collect();
//! let refs: Vec<&RgbImage> = quiet.iter().collect();
//! let detector = ContactDetector::fit(&refs, 0.02)?;
//! assert!(!detector.is_contact(&quiet[0]));
//! let pressed = RgbImage::from_pixel(8, 8, image::Rgb([200, 60, 30]));
//! assert!(detector.is_contact(&pressed));
//! # Ok::<(), touchtrack_learn::LearnError>(())
//! ```

#![warn(missing_docs)]

pub mod allocator;
pub mod autoencoder;
pub mod calibration;
pub mod checkpoint;
pub mod class_from_image;
pub mod contact;
pub mod conv;
pub mod data;
pub mod ellipse;
pub mod gel_contact;
pub mod model;
pub mod pipeline;
pub mod torch_weights;
pub mod training;
pub mod transform;

/// Errors of the learning crate.
#[derive(Debug, thiserror::Error)]
pub enum LearnError {
    /// A dataset problem.
    #[error(transparent)]
    Dataset(#[from] touchtrack_data::DatasetError),
    /// An output cannot be written safely.
    #[error(transparent)]
    Output(#[from] touchtrack_io::OutputError),
    /// A tensor / network failure.
    #[error("network: {0}")]
    Candle(#[from] candle_core::Error),
    /// A model folder or file is missing, unreadable or inconsistent.
    #[error("{path}: {problem}")]
    Model {
        /// The file.
        path: std::path::PathBuf,
        /// What is wrong.
        problem: String,
    },
    /// Input that cannot be used.
    #[error("{0}")]
    Invalid(String),
}
