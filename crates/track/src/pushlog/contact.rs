//! When the probe touches the object: from the force signal, from the log's contact stream,
//! or (no force sensor) from geometry.
//!
//! From force: the bias is the median of the samples before the tip first moves (1 mm from
//! where it started), the noise σ their per-axis spread; contact switches on when the
//! in-plane force magnitude (bias removed) exceeds `max(min_on_n, on_sigmas · σ)` and off when
//! it falls below `off_fraction` of that (hysteresis); contacts shorter than `min_duration_s`
//! are dropped and breaks shorter than it bridged, so a chattering contact is one contact.

use serde::{Deserialize, Serialize};
use touchtrack_geometry::Pose2;

/// Where the contact flags come from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ContactSignal {
    /// The log's `contact` stream, else the force signal, else geometry.
    #[default]
    Auto,
    /// Thresholded force at the probe.
    Force,
    /// The log's contact stream.
    Recorded,
    /// The probe against the estimated object (causal: the estimate so far decides).
    Geometry,
}

/// Settings of contact from force.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ForceContact {
    /// Lowest on-threshold (N).
    pub min_on_n: f64,
    /// On-threshold in noise σ.
    pub on_sigmas: f64,
    /// Off-threshold as a fraction of the on-threshold.
    pub off_fraction: f64,
    /// Shortest contact, and longest break bridged (s).
    pub min_duration_s: f64,
    /// Fewest pre-push samples the bias needs.
    pub min_bias_samples: usize,
}

impl Default for ForceContact {
    fn default() -> Self {
        // MIT Push's F/T noise is a few hundredths of a newton and a push needs newtons; 25 ms
        // is six samples at 250 Hz.
        ForceContact {
            min_on_n: 0.25,
            on_sigmas: 8.0,
            off_fraction: 0.5,
            min_duration_s: 0.025,
            min_bias_samples: 5,
        }
    }
}

/// Contact flags from force, with the thresholds used.
#[derive(Clone, Debug, PartialEq)]
pub struct ForceContactResult {
    /// Flag per step.
    pub flags: Vec<bool>,
    /// Force bias removed `[fx, fy]` (N).
    pub bias: [f64; 2],
    /// On-threshold (N).
    pub on_n: f64,
    /// Largest bias-free force seen (N).
    pub peak_n: f64,
}

impl ForceContact {
    /// Flags per step from `wrench` at `times`, the tip poses telling when the push starts.
    pub fn detect(
        &self,
        times: &[f64],
        tip: &[Pose2],
        wrench: &[[f64; 3]],
    ) -> Result<ForceContactResult, String> {
        let start = tip.first().map(|p| p.translation()).unwrap_or_default();
        let moves = tip
            .iter()
            .position(|p| (p.translation() - start).norm() > 1e-3)
            .unwrap_or(tip.len());
        if moves < self.min_bias_samples {
            return Err(format!(
                "only {moves} samples before the tip moves, {} needed to remove the force \
                 bias (choose --contact recorded or geometry)",
                self.min_bias_samples
            ));
        }
        let median = |c: usize| {
            let v: Vec<f64> = wrench[..moves].iter().map(|w| w[c]).collect();
            crate::eval::quantile(&v, 0.5)
        };
        let bias = [median(0), median(1)];
        let sigma = (wrench[..moves]
            .iter()
            .map(|w| (w[0] - bias[0]).powi(2) + (w[1] - bias[1]).powi(2))
            .sum::<f64>()
            / (2.0 * moves as f64))
            .sqrt();
        let on_n = self.min_on_n.max(self.on_sigmas * sigma);
        let magnitude: Vec<f64> = wrench
            .iter()
            .map(|w| (w[0] - bias[0]).hypot(w[1] - bias[1]))
            .collect();
        let mut on = false;
        let mut flags: Vec<bool> = magnitude
            .iter()
            .map(|&f| {
                on = if on {
                    f >= self.off_fraction * on_n
                } else {
                    f > on_n
                };
                on
            })
            .collect();
        // Bridge short breaks first, then drop short contacts.
        fill_runs(&mut flags, times, false, self.min_duration_s);
        fill_runs(&mut flags, times, true, self.min_duration_s);
        Ok(ForceContactResult {
            flags,
            bias,
            on_n,
            peak_n: magnitude.iter().copied().fold(0.0, f64::max),
        })
    }
}

/// Flips runs of `value` shorter than `min_s`: every short contact, but only the breaks
/// between two contacts (the rest before the first and after the last stays).
fn fill_runs(flags: &mut [bool], times: &[f64], value: bool, min_s: f64) {
    let n = flags.len();
    let mut i = 0;
    while i < n {
        let mut j = i;
        while j < n && flags[j] == flags[i] {
            j += 1;
        }
        let interior = i > 0 && j < n;
        // A run lasts from its first sample to the next run's first.
        let lasts = times[j.min(n - 1)] - times[i];
        if flags[i] == value && (interior || value) && lasts < min_s {
            flags[i..j].iter_mut().for_each(|f| *f = !value);
        }
        i = j;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn force_contact_removes_bias_and_ignores_spikes() {
        let n = 300;
        let times: Vec<f64> = (0..n).map(|k| k as f64 * 0.004).collect();
        // Rest for 50 samples, then move.
        let tip: Vec<Pose2> = (0..n)
            .map(|k| Pose2::new(0.001 * (k as f64 - 50.0).max(0.0), 0.0, 0.0))
            .collect();
        let wrench: Vec<[f64; 3]> = (0..n)
            .map(|k| {
                let noise = 0.02 * ((k * 7919) % 13) as f64 / 13.0;
                let push = if (100..200).contains(&k) { 2.0 } else { 0.0 };
                // A 2-sample spike at 60 must not count as contact.
                let spike = if (60..62).contains(&k) { 3.0 } else { 0.0 };
                [0.7 + noise + push + spike, -0.3, 0.0]
            })
            .collect();
        let r = ForceContact::default()
            .detect(&times, &tip, &wrench)
            .unwrap();
        assert!((r.bias[0] - 0.71).abs() < 0.02 && (r.bias[1] + 0.3).abs() < 1e-12);
        let on: Vec<usize> = (0..n).filter(|&k| r.flags[k]).collect();
        assert_eq!((on[0], *on.last().unwrap(), on.len()), (100, 199, 100));
    }

    #[test]
    fn a_tip_that_moves_at_once_is_refused() {
        let times = [0.0, 0.004, 0.008];
        let tip = [0.0, 0.01, 0.02].map(|x| Pose2::new(x, 0.0, 0.0));
        let err = ForceContact::default()
            .detect(&times, &tip, &[[0.0; 3]; 3])
            .unwrap_err();
        assert!(err.contains("before the tip moves"), "{err}");
    }
}
