//! The constant baseline the network is compared with.

use super::*;

/// The mean target over both orders of each pair.
pub fn mean_target(train: &[PairExample]) -> [f64; 4] {
    let all: Vec<[f32; 4]> = train
        .iter()
        .flat_map(|e| [e.target, e.reversed().target])
        .collect();
    let n = all.len().max(1) as f64;
    std::array::from_fn(|c| all.iter().map(|t| t[c] as f64).sum::<f64>() / n)
}

/// Validation MSE of the `const` baseline: always predict the mean training target.
pub fn const_baseline_mse(train: &[PairExample], val: &[PairExample]) -> f64 {
    let mean = mean_target(train);
    let vals: Vec<[f32; 4]> = val
        .iter()
        .flat_map(|e| [e.target, e.reversed().target])
        .collect();
    vals.iter()
        .map(|t| (0..4).map(|c| (t[c] as f64 - mean[c]).powi(2)).sum::<f64>())
        .sum::<f64>()
        / (4.0 * vals.len().max(1) as f64)
}

/// The paper's validation metric of the `const` baseline: 0.5 × mean (s̄ − sin θ)² over both
/// orders of `val`, s̄ the mean training target's sine (see
/// [`TransformNet::validation_paper_metric`]).
pub fn const_baseline_paper_metric(train: &[PairExample], val: &[PairExample]) -> f64 {
    let mean = mean_target(train);
    let sum: f64 = val
        .iter()
        .flat_map(|e| [e.target[3], e.reversed().target[3]])
        .map(|s| (mean[3] - s as f64).powi(2))
        .sum();
    0.5 * sum / (2 * val.len()).max(1) as f64
}
