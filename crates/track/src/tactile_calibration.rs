//! How honest a tactile model's σ is on the recordings being scored: the pairs the tracker
//! measures (within one detected contact episode, the model's training offsets), their true
//! relative sensor pose from the ground truth, and the calibration per shape
//! ([`touchtrack_learn::calibration`]).

use crate::eval::{shape_name, Perceived};
use std::collections::BTreeMap;
use touchtrack_data::Recording;
use touchtrack_learn::calibration::{calibration, Calibration, PairError};
use touchtrack_learn::data::{transform_target, PairOptions};
use touchtrack_learn::model::TactileModel;
use touchtrack_learn::transform::PairExample;

/// The pairs `(i, j)` of `rec` the model would measure, with their true `T_ij`: both frames
/// have features, every frame between them is in contact, `j − i` is one of the offsets the
/// model was trained on, and (for a class-conditioned model) both frames have one class.
pub fn scored_pairs(
    rec: &Recording,
    perceived: &Perceived,
    model: &TactileModel,
) -> Vec<PairExample> {
    let c = &model.transform.config;
    let opts = c.pairs.unwrap_or(PairOptions::OURS);
    let n = rec.len().min(perceived.features.len());
    // Start of the contact run each frame is in.
    let mut run_start = vec![usize::MAX; n];
    for t in 0..n {
        if perceived.contact[t] {
            run_start[t] = if t > 0 && perceived.contact[t - 1] {
                run_start[t - 1]
            } else {
                t
            };
        }
    }
    let truth: Vec<_> = rec
        .object
        .iter()
        .zip(&rec.sensor)
        .map(|(o, e)| o.between(e))
        .collect();
    let mut out = Vec::new();
    for j in 0..n {
        let Some(fj) = perceived.features[j].as_ref() else {
            continue;
        };
        for k in opts.k_min..=opts.k_max.min(j) {
            let i = j - k;
            let Some(fi) = perceived.features[i].as_ref() else {
                continue;
            };
            let same_class = perceived.classes[i] == perceived.classes[j];
            if run_start[j] > i || (c.class_conditioned && !same_class) {
                continue;
            }
            out.push(PairExample {
                fi: fi.clone(),
                fj: fj.clone(),
                class: perceived.classes[i],
                target: transform_target(&truth[i], &truth[j]),
                shared_image: j,
                episode: run_start[j],
            });
        }
    }
    out
}

/// The calibration of the model's σ per shape name, per contact class name (`class:NAME`)
/// and over everything (`"all"`), over both orders of every scored pair of `recs`.
pub fn calibration_by_shape(
    recs: &[Recording],
    perceived: &[Perceived],
    model: &TactileModel,
) -> Result<BTreeMap<String, Calibration>, crate::TrackError> {
    let mut errors: BTreeMap<String, Vec<PairError>> = BTreeMap::new();
    for (rec, p) in recs.iter().zip(perceived) {
        let pairs = scored_pairs(rec, p, model);
        let e = model.transform.pair_errors(&pairs)?;
        // Both orders: the forward pairs, then the same pairs reversed.
        for (err, pair) in e.iter().zip(pairs.iter().chain(&pairs)) {
            errors
                .entry(format!("class:{}", pair.class.name()))
                .or_default()
                .push(*err);
        }
        errors
            .entry(shape_name(rec.shape.kind()).to_string())
            .or_default()
            .extend(&e);
        errors.entry("all".to_string()).or_default().extend(e);
    }
    Ok(errors
        .into_iter()
        .filter_map(|(k, e)| calibration(&e).map(|c| (k, c)))
        .collect())
}
