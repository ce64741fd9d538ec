//! Sample statistics the tracker, the push logs and the evaluation share.

/// Linear-interpolated quantile of a sample (NaN when empty).
pub fn quantile(values: &[f64], q: f64) -> f64 {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| !x.is_nan()).collect();
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let pos = q.clamp(0.0, 1.0) * (v.len() - 1) as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    v[lo] + (v[hi] - v[lo]) * (pos - lo as f64)
}

/// The Gaussian's coverage within 1σ and 2σ: the levels a calibrated marginal meets.
pub const GAUSSIAN_COVERAGE: [(f64, f64); 2] = [(1.0, 0.6827), (2.0, 0.9545)];

/// The factor `s` for every σ that brings the coverage of standardised errors closest to its
/// targets in the worst component and level: with `z[c]` the standardised errors `error / σ`
/// of component `c` (their magnitudes are taken, values that are not finite skipped) and
/// `levels` pairs `(k, target)`, σ's multiplied by `s` hold the fraction `#{|z| ≤ k·s} / n`
/// of a component's errors within `kσ`; `s` minimises the largest `|fraction − target|` over
/// a log grid from 1e-2 to 1e2 (the middle of the best run of grid points, since the
/// fractions are step functions). Heavy tails — errors that vary more between recordings
/// than a Gaussian allows — make the 1σ and 2σ levels disagree; one σ scale then splits the
/// difference instead of meeting 1σ and missing 2σ by far. `None` when a component has no
/// finite value.
pub fn minimax_coverage_scale(z: &[Vec<f64>], levels: &[(f64, f64)]) -> Option<f64> {
    let sorted: Vec<Vec<f64>> = z
        .iter()
        .map(|z| {
            let mut v: Vec<f64> = z
                .iter()
                .map(|x| x.abs())
                .filter(|x| x.is_finite())
                .collect();
            v.sort_by(f64::total_cmp);
            v
        })
        .collect();
    if sorted.is_empty() || sorted.iter().any(Vec::is_empty) || levels.is_empty() {
        return None;
    }
    let worst = |s: f64| {
        let mut w: f64 = 0.0;
        for v in &sorted {
            for &(k, target) in levels {
                let covered = v.partition_point(|&z| z <= k * s) as f64 / v.len() as f64;
                w = w.max((covered - target).abs());
            }
        }
        w
    };
    const POINTS: usize = 2001;
    let scale_at = |i: usize| 10f64.powf(-2.0 + 4.0 * i as f64 / (POINTS - 1) as f64);
    let values: Vec<f64> = (0..POINTS).map(|i| worst(scale_at(i))).collect();
    let best = values.iter().copied().fold(f64::INFINITY, f64::min);
    let first = values.iter().position(|&w| w == best)?;
    let run = values[first..].iter().take_while(|&&w| w == best).count();
    Some(scale_at(first + (run - 1) / 2))
}

#[cfg(test)]
mod tests {
    use super::{minimax_coverage_scale, quantile, GAUSSIAN_COVERAGE};

    /// Evenly spread quantiles of a standard Gaussian's |z| (by bisection on erf).
    fn half_normal(n: usize, sigma: f64) -> Vec<f64> {
        (0..n)
            .map(|i| {
                let p = (i as f64 + 0.5) / n as f64;
                let (mut lo, mut hi) = (0.0, 10.0);
                for _ in 0..60 {
                    let mid: f64 = 0.5 * (lo + hi);
                    if erf(mid / std::f64::consts::SQRT_2) < p {
                        lo = mid;
                    } else {
                        hi = mid;
                    }
                }
                sigma * 0.5 * (lo + hi)
            })
            .collect()
    }

    /// Abramowitz–Stegun 7.1.26 (|error| < 1.5e-7): enough for test quantiles.
    fn erf(x: f64) -> f64 {
        let t = 1.0 / (1.0 + 0.3275911 * x);
        let poly = t
            * (0.254829592
                + t * (-0.284496736 + t * (1.421413741 + t * (-1.453152027 + t * 1.061405429))));
        1.0 - poly * (-x * x).exp()
    }

    #[test]
    fn the_minimax_scale_of_gaussian_errors_is_their_sigma() {
        let z = vec![
            half_normal(4000, 2.0),
            half_normal(4000, 2.0),
            half_normal(4000, 2.0),
        ];
        let s = minimax_coverage_scale(&z, &GAUSSIAN_COVERAGE).unwrap();
        assert!((s / 2.0 - 1.0).abs() < 0.01, "{s}");
    }

    #[test]
    fn heavy_tails_split_the_difference_between_one_and_two_sigma() {
        // Half the errors at σ 1, half at σ 3: matching 1σ alone leaves 2σ far short.
        let mut mixed = half_normal(2000, 1.0);
        mixed.extend(half_normal(2000, 3.0));
        let z = vec![mixed];
        let s = minimax_coverage_scale(&z, &GAUSSIAN_COVERAGE).unwrap();
        let within_at =
            |k: f64, s: f64| z[0].iter().filter(|&&v| v <= k * s).count() as f64 / 4000.0;
        let one_sigma_only = quantile(&z[0], 0.6827);
        let (e1, e2) = (within_at(1.0, s) - 0.6827, within_at(2.0, s) - 0.9545);
        assert!((e1 + e2).abs() < 0.01, "deviations {e1} {e2} balance");
        assert!(
            (within_at(2.0, one_sigma_only) - 0.9545).abs() > e1.abs().max(e2.abs()),
            "the 1σ match misses 2σ by more than the minimax's worst level"
        );
    }

    #[test]
    fn the_minimax_scale_refuses_a_component_without_values() {
        assert!(minimax_coverage_scale(&[vec![1.0], vec![f64::NAN]], &GAUSSIAN_COVERAGE).is_none());
        assert!(minimax_coverage_scale(&[], &GAUSSIAN_COVERAGE).is_none());
    }

    #[test]
    fn quantiles_interpolate_and_skip_nan() {
        let v = [3.0, f64::NAN, 1.0, 2.0, 4.0];
        assert_eq!(quantile(&v, 0.5), 2.5);
        assert_eq!(quantile(&v, 0.0), 1.0);
        assert_eq!(quantile(&v, 1.0), 4.0);
        assert!(quantile(&[], 0.5).is_nan());
    }
}
