//! How honest a transform network's uncertainty is: per-pair errors against the σ it reports,
//! the fractions inside 1σ and 2σ (per component and as 3-D Mahalanobis ellipsoids), the
//! Gaussian negative log-likelihood, a reliability curve, and the two validated corrections the
//! tracker applies: a per-component temperature (the σ scale that makes validation coverage
//! Gaussian) and the correlation of the errors of pairs that share an image.

use serde::{Deserialize, Serialize};

/// Fraction of a 1-D Gaussian within ±1σ.
pub const GAUSSIAN_1SIGMA: f64 = 0.682_689_492_137_086;
/// Fraction of a 1-D Gaussian within ±2σ.
pub const GAUSSIAN_2SIGMA: f64 = 0.954_499_736_103_642;
/// Fractions of a 3-D standard Gaussian within Mahalanobis radius 1 and 2
/// (χ²₃ CDF at 1 and 4).
pub const GAUSSIAN_3D_ELLIPSOID: [f64; 2] = [0.198_748_043_098_799, 0.738_535_870_050_889];

/// Confidence levels of the reliability curve.
pub const RELIABILITY_LEVELS: [f64; 11] = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 0.99];

/// One pair's error `[tx, ty, θ]` (m, m, rad; angle wrapped) and the σ reported for it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PairError {
    /// Predicted minus true.
    pub error: [f64; 3],
    /// The σ the model reports (or assumes) for this pair.
    pub sigma: [f64; 3],
    /// Which image the pair shares with the other pairs of one tracker step (its later image).
    pub shared_image: usize,
    /// Which contact episode the pair lies in.
    pub episode: usize,
    /// Whether the pair is in its original order (i before j); the reversed order repeats it.
    pub forward: bool,
}

impl PairError {
    /// The whitened error `error / sigma`.
    pub fn z(&self) -> [f64; 3] {
        std::array::from_fn(|k| self.error[k] / self.sigma[k])
    }
}

/// Observed coverage at one confidence level.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReliabilityPoint {
    /// Expected fraction inside the central interval (a Gaussian's).
    pub expected: f64,
    /// Observed fraction per component `[tx, ty, θ]`.
    pub observed: [f64; 3],
}

/// The calibration of a set of pair errors.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    /// Pairs (both orders counted).
    pub pairs: usize,
    /// Fraction with |z| ≤ 1 per component (Gaussian: 68.3%).
    pub within_1sigma: [f64; 3],
    /// Fraction with |z| ≤ 2 per component (Gaussian: 95.4%).
    pub within_2sigma: [f64; 3],
    /// Fraction with Mahalanobis radius ≤ 1 and ≤ 2 in 3-D (Gaussian: 19.9%, 73.9%).
    pub within_ellipsoid: [f64; 2],
    /// Mean Gaussian negative log-likelihood per pair (nats; translations in m).
    pub nll: f64,
    /// Observed against expected coverage.
    pub reliability: Vec<ReliabilityPoint>,
    /// Median reported σ per component (m, m, rad).
    pub median_sigma: [f64; 3],
}

impl Calibration {
    /// The worst distance (percentage points) of the per-component 1σ/2σ fractions from the
    /// Gaussian's.
    pub fn worst_component_gap(&self) -> f64 {
        (0..3)
            .flat_map(|k| {
                [
                    (self.within_1sigma[k] - GAUSSIAN_1SIGMA).abs(),
                    (self.within_2sigma[k] - GAUSSIAN_2SIGMA).abs(),
                ]
            })
            .fold(0.0, f64::max)
            * 100.0
    }
}

/// Calibration of `errors`; `None` when there are none.
pub fn calibration(errors: &[PairError]) -> Option<Calibration> {
    if errors.is_empty() {
        return None;
    }
    let n = errors.len() as f64;
    let zs: Vec<[f64; 3]> = errors.iter().map(PairError::z).collect();
    let frac = |pred: &dyn Fn(&[f64; 3]) -> bool| zs.iter().filter(|z| pred(z)).count() as f64 / n;
    let per_component = |r: f64| std::array::from_fn(|k| frac(&|z: &[f64; 3]| z[k].abs() <= r));
    let radius2 = |z: &[f64; 3]| z.iter().map(|v| v * v).sum::<f64>();
    let half_ln_2pi = 0.5 * (2.0 * std::f64::consts::PI).ln();
    let nll = errors
        .iter()
        .zip(&zs)
        .map(|(e, z)| {
            (0..3)
                .map(|k| 0.5 * z[k] * z[k] + e.sigma[k].ln() + half_ln_2pi)
                .sum::<f64>()
        })
        .sum::<f64>()
        / n;
    let reliability = RELIABILITY_LEVELS
        .iter()
        .map(|&p| ReliabilityPoint {
            expected: p,
            observed: per_component(gaussian_interval(p)),
        })
        .collect();
    let median_sigma = std::array::from_fn(|k| {
        let mut v: Vec<f64> = errors.iter().map(|e| e.sigma[k]).collect();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    });
    Some(Calibration {
        median_sigma,
        pairs: errors.len(),
        within_1sigma: per_component(1.0),
        within_2sigma: per_component(2.0),
        within_ellipsoid: [frac(&|z| radius2(z) <= 1.0), frac(&|z| radius2(z) <= 4.0)],
        nll,
        reliability,
    })
}

/// The half-width, in σ, of the central interval holding a fraction `p` of a Gaussian.
pub fn gaussian_interval(p: f64) -> f64 {
    let (mut lo, mut hi) = (0.0, 10.0);
    for _ in 0..80 {
        let mid = 0.5 * (lo + hi);
        if libm::erf(mid / std::f64::consts::SQRT_2) < p {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// Per-component σ multipliers that make the coverage of `errors` Gaussian at 1σ: for each
/// component the 68.3% quantile of |z|, so that 68.3% of the errors fall within the scaled
/// 1σ. A quantile, not a mean of z², so a few gross errors cannot inflate every σ; a scale,
/// not a reshaping: a heavy-tailed error stays heavy-tailed at 2σ, and the report shows it.
pub fn fit_temperature(errors: &[PairError]) -> [f64; 3] {
    std::array::from_fn(|k| {
        let mut z: Vec<f64> = errors
            .iter()
            .map(|e| e.z()[k].abs())
            .filter(|z| z.is_finite())
            .collect();
        if z.is_empty() {
            return 1.0;
        }
        z.sort_by(f64::total_cmp);
        let at = ((z.len() as f64 * GAUSSIAN_1SIGMA).ceil() as usize).clamp(1, z.len()) - 1;
        z[at].max(1e-6)
    })
}

/// The mean correlation, per component, of the whitened errors of distinct forward pairs that
/// share their later image (the pairs one tracker step adds), clamped to [0, 1]:
/// ρ = Σ_g Σ_{a≠b} z_a z_b / Σ_g (n_g − 1) Σ_a z_a².
pub fn shared_image_correlation(errors: &[PairError]) -> [f64; 3] {
    let mut groups: std::collections::BTreeMap<usize, Vec<[f64; 3]>> = Default::default();
    for e in errors.iter().filter(|e| e.forward) {
        groups.entry(e.shared_image).or_default().push(e.z());
    }
    std::array::from_fn(|k| {
        let (mut cross, mut norm) = (0.0, 0.0);
        for g in groups.values().filter(|g| g.len() > 1) {
            let sum: f64 = g.iter().map(|z| z[k]).sum();
            let sq: f64 = g.iter().map(|z| z[k] * z[k]).sum();
            cross += sum * sum - sq;
            norm += (g.len() - 1) as f64 * sq;
        }
        if norm > 0.0 {
            (cross / norm).clamp(0.0, 1.0)
        } else {
            0.0
        }
    })
}

/// The design effect, per component, of the forward pairs of one contact episode: the variance
/// of the sum of their whitened errors over the sum of their variances,
/// D = Σ_e (Σ_{f∈e} z_f)² / Σ_e Σ_{f∈e} z_f², floored at 1. Independent errors give 1; a bias
/// shared by every pair of an episode gives the number of its pairs. Inflating each factor's
/// variance by D makes an episode's tactile factors, treated as independent, carry the
/// information its errors leave (the Kish design effect of clustered samples).
pub fn episode_design_effect(errors: &[PairError]) -> [f64; 3] {
    let mut groups: std::collections::BTreeMap<usize, [f64; 6]> = Default::default();
    for e in errors.iter().filter(|e| e.forward) {
        let z = e.z();
        let g = groups.entry(e.episode).or_default();
        for k in 0..3 {
            if z[k].is_finite() {
                g[k] += z[k];
                g[3 + k] += z[k] * z[k];
            }
        }
    }
    std::array::from_fn(|k| {
        let num: f64 = groups.values().map(|g| g[k] * g[k]).sum();
        let den: f64 = groups.values().map(|g| g[3 + k]).sum();
        if den > 0.0 {
            (num / den).max(1.0)
        } else {
            1.0
        }
    })
}

/// The variance inflation of `n` measurements with equal pairwise error correlation ρ that
/// makes them, treated as independent, carry the information they really carry:
/// `1 + (n − 1) ρ` (n when fully correlated, 1 when independent).
pub fn correlation_inflation(rho: f64, n: usize) -> f64 {
    1.0 + (n.max(1) - 1) as f64 * rho.clamp(0.0, 1.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
        use rand::Rng;
        // Box–Muller.
        let (u, v): (f64, f64) = (rng.random::<f64>().max(1e-300), rng.random());
        (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
    }

    fn errors(n: usize, sigma: f64, reported: f64, seed: u64) -> Vec<PairError> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|i| PairError {
                error: [0; 3].map(|_| sigma * gaussian(&mut rng)),
                sigma: [reported; 3],
                shared_image: i,
                episode: i,
                forward: true,
            })
            .collect()
    }

    #[test]
    fn gaussian_errors_with_their_true_sigma_are_calibrated() {
        let c = calibration(&errors(20_000, 0.01, 0.01, 1)).unwrap();
        assert!(c.worst_component_gap() < 1.5, "{c:?}");
        assert!((c.within_ellipsoid[0] - GAUSSIAN_3D_ELLIPSOID[0]).abs() < 0.015);
        assert!((c.within_ellipsoid[1] - GAUSSIAN_3D_ELLIPSOID[1]).abs() < 0.015);
        // NLL of a unit-variance Gaussian in σ units: 1.5 (1 + ln 2π) / ... per component.
        let expected = 3.0 * (0.5 + 0.01f64.ln() + 0.5 * (2.0 * std::f64::consts::PI).ln());
        assert!((c.nll - expected).abs() < 0.05, "{} vs {expected}", c.nll);
    }

    #[test]
    fn overconfident_sigma_is_seen_and_the_temperature_fixes_it() {
        let e = errors(20_000, 0.03, 0.01, 2);
        let c = calibration(&e).unwrap();
        assert!(c.within_1sigma.iter().all(|f| *f < 0.3), "{c:?}");
        let t = fit_temperature(&e);
        assert!(t.iter().all(|s| (s - 3.0).abs() < 0.15), "{t:?}");
    }

    #[test]
    fn interval_half_widths_are_the_gaussian_quantiles() {
        assert!((gaussian_interval(GAUSSIAN_1SIGMA) - 1.0).abs() < 1e-9);
        assert!((gaussian_interval(0.95) - 1.959_963_985).abs() < 1e-8);
    }

    #[test]
    fn shared_errors_are_correlated_and_independent_ones_are_not() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut shared = Vec::new();
        for g in 0..2000 {
            let common = gaussian(&mut rng);
            for _ in 0..5 {
                // Half the variance shared: ρ = 0.5.
                let e = (0.5f64.sqrt()) * common + 0.5f64.sqrt() * gaussian(&mut rng);
                shared.push(PairError {
                    error: [e; 3],
                    sigma: [1.0; 3],
                    shared_image: g,
                    episode: g,
                    forward: true,
                });
            }
        }
        let rho = shared_image_correlation(&shared);
        assert!(rho.iter().all(|r| (r - 0.5).abs() < 0.05), "{rho:?}");
        let independent = errors(10_000, 1.0, 1.0, 4)
            .into_iter()
            .enumerate()
            .map(|(i, mut e)| {
                e.shared_image = i / 5;
                e
            })
            .collect::<Vec<_>>();
        assert!(shared_image_correlation(&independent)
            .iter()
            .all(|r| *r < 0.05));
        // Five pairs per episode with ρ = 0.5: D = 1 + 4 × 0.5 = 3.
        let d = episode_design_effect(&shared);
        assert!(d.iter().all(|d| (d - 3.0).abs() < 0.2), "{d:?}");
        assert_eq!(correlation_inflation(1.0, 30), 30.0);
        assert_eq!(correlation_inflation(0.0, 30), 1.0);
    }
}
