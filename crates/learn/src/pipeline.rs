//! Glue from a dataset to transform-network examples, shared by the training commands.

use crate::autoencoder::KeypointAutoencoder;
use crate::data::{transform_target, PairOptions, TactileDataset};
use crate::ellipse::ellipse_features;
use crate::transform::PairExample;
use crate::LearnError;
use rayon::prelude::*;

/// Where features come from.
pub enum FeatureSource<'a> {
    /// Engineered ellipse features.
    Ellipse,
    /// Keypoints of a trained auto-encoder.
    Keypoint(&'a KeypointAutoencoder),
}

/// Features of every sample of `data` (indexed like `data.samples`).
pub fn features(
    data: &TactileDataset,
    source: &FeatureSource,
) -> Result<Vec<Vec<f64>>, LearnError> {
    match source {
        FeatureSource::Ellipse => Ok((0..data.samples.len())
            .into_par_iter()
            .map(|i| {
                let s = &data.samples[i];
                ellipse_features(&s.image, &data.sequences[s.seq].detector.mean).to_vec()
            })
            .collect()),
        FeatureSource::Keypoint(net) => {
            let all: Vec<usize> = (0..data.samples.len()).collect();
            net.keypoints(data, &all)
        }
    }
}

/// Examples for all pairs of `subset` chosen by `pairs`; with `same_class`, only those whose
/// two images have one contact class (a pair that spans an edge → corner change relates two
/// different contact geometries; a class-conditioned tracker does not use such pairs either).
/// A class-free network gets every pair: no label decides anything.
pub fn examples(
    data: &TactileDataset,
    subset: &[usize],
    feats: &[Vec<f64>],
    pairs: &PairOptions,
    same_class: bool,
) -> Vec<PairExample> {
    data.pairs(subset, pairs)
        .into_iter()
        .filter(|&(i, j)| !same_class || data.samples[i].class == data.samples[j].class)
        .map(|(i, j)| PairExample {
            fi: feats[i].clone(),
            fj: feats[j].clone(),
            class: data.samples[i].class,
            target: transform_target(
                &data.samples[i].sensor_in_object,
                &data.samples[j].sensor_in_object,
            ),
            shared_image: j,
            episode: data.samples[j].seq * 1_000_000 + data.samples[j].episode,
        })
        .collect()
}
