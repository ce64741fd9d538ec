//! When the probe touches the object: from the force signal, from the log's contact stream,
//! or (no force sensor) from geometry.
//!
//! From force: the bias is the median of the samples before the tip first moves (1 mm from
//! where it started), the noise σ their per-axis spread; contact switches on when the
//! in-plane force magnitude (bias removed) exceeds `max(min_on_n, on_sigmas · σ)` and off when
//! it falls below `off_fraction` of that (hysteresis); contacts shorter than `min_duration_s`
//! are dropped and breaks shorter than it bridged, so a chattering contact is one contact.
//!
//! [`ForceContact::filtered`] is for a real F/T sensor's noise (σ ≈ 0.25 N, as large as a
//! light push's force over six): the force is averaged over 40 ms before thresholding, the
//! bias follows the averaged force while even a lower threshold is off (it drifts), a
//! backward pass from the bias of the final rest cuts the drift tail of the last contact,
//! and the tracker confirms each contact by the probe's distance to the estimated object.
//! [`precision_recall`] scores any of them against a simulator's truth.

use serde::{Deserialize, Serialize};
use touchtrack_geometry::Pose2;

/// Where the contact flags come from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ContactSignal {
    /// The log's `contact` stream, else the filtered force ([`Self::FilteredForce`]), else
    /// geometry.
    #[default]
    Auto,
    /// Thresholded force at the probe (raw samples, the bias of the first rest).
    Force,
    /// The force averaged and its drifting bias followed ([`ForceContact::filtered`]),
    /// confirmed by the probe's distance to the estimated object: for a real F/T sensor's
    /// noise.
    FilteredForce,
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
    /// Width of the centred moving average the force is smoothed with before thresholding
    /// (s): a real F/T sensor's noise (σ ≈ 0.25 N) is as large as a light push's force
    /// divided by six, so single samples cannot be thresholded.
    pub smooth_s: f64,
    /// Time constant (s) with which the bias follows the smoothed force while out of
    /// contact: F/T bias drifts.
    pub bias_tau_s: f64,
    /// The lower on-threshold in noise σ that counts where the probe is at the estimated
    /// surface ([`ForceContactResult::near_flags`]): geometry vouches for a light push.
    pub near_sigmas: f64,
    /// Cut the drift tail of the last contact with a backward pass from the bias at the end
    /// (when the tip rests there).
    pub trim_tail: bool,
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
            smooth_s: 0.0,
            bias_tau_s: 0.0,
            near_sigmas: 8.0,
            trim_tail: false,
        }
    }
}

impl ForceContact {
    /// The detector for a real F/T sensor's noise (σ ≈ 0.25 N, drifting bias): the force
    /// averaged over 40 ms, on above 6σ of that (3.5σ where the probe is at the estimated
    /// surface), the bias followed out of contact (1 s) and the last contact's drift tail cut
    /// by a backward pass; contacts under 50 ms (longer than the average) dropped.
    pub fn filtered() -> ForceContact {
        ForceContact {
            on_sigmas: 6.0,
            min_duration_s: 0.05,
            smooth_s: 0.04,
            bias_tau_s: 1.0,
            near_sigmas: 3.5,
            trim_tail: true,
            ..ForceContact::default()
        }
    }
}

/// Contact flags from force, with the thresholds used.
#[derive(Clone, Debug, PartialEq)]
pub struct ForceContactResult {
    /// Flag per step.
    pub flags: Vec<bool>,
    /// Flag per step at the lower threshold `near_sigmas · σ`, for steps where the probe is
    /// at the estimated surface.
    pub near_flags: Vec<bool>,
    /// The lower on-threshold (N).
    pub near_on_n: f64,
    /// The smoothed bias-free force per step in noise σ of the smoothed signal.
    pub sigmas: Vec<f64>,
    /// The smoothed force per step with the (followed) bias removed `[fx, fy]` (N).
    pub force: Vec<[f64; 2]>,
    /// Noise σ of the smoothed force, per axis (N).
    pub sigma_n: f64,
    /// The raw force's bias (median before the tip moves) and the raw on-threshold
    /// `max(min_on_n, 8σ)` of unsmoothed samples: what the force factors and the open-loop
    /// baseline use, unchanged by the contact detector's smoothing.
    pub raw_bias: [f64; 2],
    /// See [`ForceContactResult::raw_bias`] (N).
    pub raw_on_n: f64,
    /// The bias drift taken out before smoothing (the filtered detector, when the tip rests
    /// before and after the push).
    pub drift: Option<BiasDrift>,
    /// Force bias removed `[fx, fy]` (N).
    pub bias: [f64; 2],
    /// On-threshold (N).
    pub on_n: f64,
    /// Largest bias-free force seen (N).
    pub peak_n: f64,
}

/// A force sensor's bias drift over a log, taken from the two rests: the tip still before
/// the push and still after it (the force is the bias alone there). A real F/T sensor drifts
/// by tenths of a newton over a push (warming up), as much as a light push's force divided by
/// ten: held at its first value, the bias tilts every later force and holds a contact on
/// after the probe has left.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BiasDrift {
    /// Time (s) at which the line below is the start rest's bias.
    pub origin_s: f64,
    /// Drift rate `[fx, fy]` (N/s).
    pub rate: [f64; 2],
}

impl BiasDrift {
    /// The drift of `wrench` at `times` between the rest before the tip moves and the rest
    /// after it stops, each at least `min_samples` long; `None` when either is shorter or
    /// they are less than a second apart (a slope over less would be mostly noise).
    pub fn between_rests(
        times: &[f64],
        tip: &[Pose2],
        wrench: &[[f64; 3]],
        min_samples: usize,
    ) -> Option<BiasDrift> {
        let rest = |order: &mut dyn Iterator<Item = &Pose2>| {
            let mut order = order.peekable();
            let first = order.peek()?.translation();
            Some(
                order
                    .take_while(|p| (p.translation() - first).norm() <= 1e-3)
                    .count(),
            )
        };
        let (before, after) = (rest(&mut tip.iter())?, rest(&mut tip.iter().rev())?);
        let n = times.len().min(wrench.len());
        if before < min_samples || after < min_samples || before + after >= n {
            return None;
        }
        let median = |range: std::ops::Range<usize>, c: usize| {
            let v: Vec<f64> = wrench[range].iter().map(|w| w[c]).collect();
            crate::stats::quantile(&v, 0.5)
        };
        let (t0, t1) = (times[before / 2], times[n - 1 - after / 2]);
        if t1 - t0 < 1.0 {
            return None;
        }
        let rate = [0, 1].map(|c| (median(n - after..n, c) - median(0..before, c)) / (t1 - t0));
        Some(BiasDrift { origin_s: t0, rate })
    }

    /// `wrench` with the drift since `origin_s` taken out (torque untouched).
    pub fn remove(&self, times: &[f64], wrench: &[[f64; 3]]) -> Vec<[f64; 3]> {
        times
            .iter()
            .zip(wrench)
            .map(|(t, w)| {
                let dt = t - self.origin_s;
                [w[0] - self.rate[0] * dt, w[1] - self.rate[1] * dt, w[2]]
            })
            .collect()
    }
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
        let raw: Vec<[f64; 2]> = wrench[..moves].iter().map(|w| [w[0], w[1]]).collect();
        let (raw_bias, raw_sigma) = rest_statistics(&raw);
        // The filtered detector takes the drift out first, where the two rests tell it.
        let drift = self
            .trim_tail
            .then(|| BiasDrift::between_rests(times, tip, wrench, self.min_bias_samples))
            .flatten();
        let detrended = drift.map(|d| d.remove(times, wrench));
        let smoothed = moving_average(times, detrended.as_deref().unwrap_or(wrench), self.smooth_s);
        // The noise of the smoothed signal, which is what is thresholded.
        let (bias, sigma) = rest_statistics(&smoothed[..moves]);
        let on_n = self.min_on_n.max(self.on_sigmas * sigma);
        let near_on_n = self.min_on_n.max(self.near_sigmas * sigma).min(on_n);
        // The lower threshold turns off well above the noise (a 2-D magnitude exceeds 3σ in
        // 1% of samples), or noise would hold it on after the push.
        let near_off_n = (self.off_fraction * near_on_n)
            .max(3.0 * sigma)
            .min(near_on_n);
        let thresholds = ([on_n, self.off_fraction * on_n], [near_on_n, near_off_n]);
        let (mut flags, mut near_flags, magnitude, force) =
            self.hysteresis(times, &smoothed, bias, thresholds.0, thresholds.1);
        // The bias drifts during a long contact, where it cannot be followed, so the forward
        // pass may stay on after the push. When the tip rests at the end, the same detector
        // run backwards from the bias there finds where the last contact really ends, and
        // the forward flags after it are cut.
        let trim = self
            .trim_tail
            .then(|| self.backward_pass(times, tip, &smoothed, thresholds))
            .flatten();
        if let Some(last) = trim {
            for f in [&mut flags, &mut near_flags] {
                f.iter_mut().skip(last + 1).for_each(|x| *x = false);
            }
        }
        // Bridge short breaks first, then drop short contacts.
        for f in [&mut flags, &mut near_flags] {
            fill_runs(f, times, false, self.min_duration_s);
            fill_runs(f, times, true, self.min_duration_s);
        }
        Ok(ForceContactResult {
            sigmas: magnitude.iter().map(|f| f / sigma.max(1e-12)).collect(),
            force,
            sigma_n: sigma,
            raw_bias,
            raw_on_n: self.min_on_n.max(RAW_ON_SIGMAS * raw_sigma),
            drift,
            flags,
            near_flags,
            near_on_n,
            bias,
            on_n,
            peak_n: magnitude.iter().copied().fold(0.0, f64::max),
        })
    }
}

impl ForceContact {
    /// The last step in contact by the detector run from the end backwards, when the tip
    /// rests there long enough to take the bias (`None` otherwise, or with no contact seen).
    fn backward_pass(
        &self,
        times: &[f64],
        tip: &[Pose2],
        smoothed: &[[f64; 2]],
        (strict, near): ([f64; 2], [f64; 2]),
    ) -> Option<usize> {
        let end = tip.last()?.translation();
        let rests = tip
            .iter()
            .rev()
            .position(|p| (p.translation() - end).norm() > 1e-3)
            .unwrap_or(tip.len());
        if rests < self.min_bias_samples {
            return None;
        }
        let (end_bias, _) = rest_statistics(&smoothed[smoothed.len() - rests..]);
        let rev_times: Vec<f64> = times.iter().rev().map(|t| -t).collect();
        let rev: Vec<[f64; 2]> = smoothed.iter().rev().copied().collect();
        let (_, back_near, _, _) = self.hysteresis(&rev_times, &rev, end_bias, strict, near);
        // The first contact seen going backwards is the last one going forwards.
        let from_end = back_near.iter().position(|f| *f)?;
        Some(times.len() - 1 - from_end)
    }

    /// Contact flags with hysteresis at two thresholds (`[on, off]` each: the strict one and
    /// the lower one), and the bias-free magnitudes. The bias follows the smoothed force
    /// only while even the lower threshold is off: a weak contact must not become the bias.
    fn hysteresis(
        &self,
        times: &[f64],
        smoothed: &[[f64; 2]],
        mut bias: [f64; 2],
        strict: [f64; 2],
        near: [f64; 2],
    ) -> (Vec<bool>, Vec<bool>, Vec<f64>, Vec<[f64; 2]>) {
        let (mut on, mut near_on) = (false, false);
        let mut magnitude = Vec::with_capacity(smoothed.len());
        let mut force = Vec::with_capacity(smoothed.len());
        let (mut flags, mut near_flags) = (Vec::new(), Vec::new());
        for (k, w) in smoothed.iter().enumerate() {
            let f = (w[0] - bias[0]).hypot(w[1] - bias[1]);
            force.push([w[0] - bias[0], w[1] - bias[1]]);
            on = if on { f >= strict[1] } else { f > strict[0] };
            near_on = if near_on { f >= near[1] } else { f > near[0] };
            // Out of contact the force is the bias: follow its drift.
            if !near_on && k > 0 && self.bias_tau_s > 0.0 {
                let a = ((times[k] - times[k - 1]) / self.bias_tau_s).clamp(0.0, 1.0);
                bias[0] += a * (w[0] - bias[0]);
                bias[1] += a * (w[1] - bias[1]);
            }
            magnitude.push(f);
            flags.push(on);
            near_flags.push(near_on);
        }
        (flags, near_flags, magnitude, force)
    }
}

/// The per-axis median (the bias) and the per-axis RMS spread about it (the noise σ) of
/// in-plane force samples taken at rest.
fn rest_statistics(samples: &[[f64; 2]]) -> ([f64; 2], f64) {
    let median = |c: usize| {
        let v: Vec<f64> = samples.iter().map(|w| w[c]).collect();
        crate::stats::quantile(&v, 0.5)
    };
    let bias = [median(0), median(1)];
    let spread = samples
        .iter()
        .map(|w| (w[0] - bias[0]).powi(2) + (w[1] - bias[1]).powi(2))
        .sum::<f64>()
        / (2.0 * samples.len().max(1) as f64);
    (bias, spread.sqrt())
}

/// The centred moving average of the in-plane force over `width_s` (at least one sample).
fn moving_average(times: &[f64], wrench: &[[f64; 3]], width_s: f64) -> Vec<[f64; 2]> {
    let mut prefix = vec![[0.0f64; 2]; wrench.len() + 1];
    for (k, w) in wrench.iter().enumerate() {
        prefix[k + 1] = [prefix[k][0] + w[0], prefix[k][1] + w[1]];
    }
    (0..wrench.len())
        .map(|k| {
            let lo = times.partition_point(|t| *t < times[k] - 0.5 * width_s);
            let hi = times
                .partition_point(|t| *t <= times[k] + 0.5 * width_s)
                .max(lo + 1);
            let n = (hi - lo) as f64;
            [
                (prefix[hi][0] - prefix[lo][0]) / n,
                (prefix[hi][1] - prefix[lo][1]) / n,
            ]
        })
        .collect()
}

/// The raw force's on-threshold in noise σ (see [`ForceContactResult::raw_on_n`]).
pub const RAW_ON_SIGMAS: f64 = 8.0;

/// Per-sample precision and recall of `predicted` against `truth`, both at `times`: a
/// predicted contact sample is right when the truth is in contact within `tolerance_s` of it,
/// and a true contact sample is found when the prediction is in contact within `tolerance_s`
/// (contact boundaries are uncertain by that much). 1 where there is nothing to count.
pub fn precision_recall(
    times: &[f64],
    predicted: &[bool],
    truth: &[bool],
    tolerance_s: f64,
) -> (f64, f64) {
    let c = contact_counts(times, predicted, truth, tolerance_s);
    (c.precision(), c.recall())
}

/// The sample counts behind [`precision_recall`], to pool over many logs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ContactCounts {
    /// Predicted contact samples with the truth in contact within the tolerance.
    pub right: usize,
    /// Predicted contact samples.
    pub predicted: usize,
    /// True contact samples with a predicted contact within the tolerance.
    pub found: usize,
    /// True contact samples.
    pub truth: usize,
}

impl ContactCounts {
    /// right / predicted (1 with none predicted).
    pub fn precision(&self) -> f64 {
        if self.predicted == 0 {
            1.0
        } else {
            self.right as f64 / self.predicted as f64
        }
    }

    /// found / truth (1 with no true contact).
    pub fn recall(&self) -> f64 {
        if self.truth == 0 {
            1.0
        } else {
            self.found as f64 / self.truth as f64
        }
    }
}

impl std::ops::Add for ContactCounts {
    type Output = ContactCounts;

    /// The counts of both, pooled.
    fn add(self, o: ContactCounts) -> ContactCounts {
        ContactCounts {
            right: self.right + o.right,
            predicted: self.predicted + o.predicted,
            found: self.found + o.found,
            truth: self.truth + o.truth,
        }
    }
}

/// The counts of [`precision_recall`].
pub fn contact_counts(
    times: &[f64],
    predicted: &[bool],
    truth: &[bool],
    tolerance_s: f64,
) -> ContactCounts {
    // Prefix counts, so "any contact within ±tolerance" is a difference of two of them.
    let prefix = |flags: &[bool]| {
        let mut c = Vec::with_capacity(flags.len() + 1);
        c.push(0usize);
        for f in flags {
            c.push(c.last().copied().unwrap_or(0) + usize::from(*f));
        }
        c
    };
    let (pp, pt) = (prefix(predicted), prefix(truth));
    let near = |counts: &[usize], i: usize| {
        let lo = times.partition_point(|t| *t < times[i] - tolerance_s);
        let hi = times.partition_point(|t| *t <= times[i] + tolerance_s);
        counts[hi] > counts[lo]
    };
    let count = |of: &[bool], counts: &[usize]| {
        let idx: Vec<usize> = (0..times.len()).filter(|&i| of[i]).collect();
        (idx.iter().filter(|&&i| near(counts, i)).count(), idx.len())
    };
    let (right, predicted) = count(predicted, &pt);
    let (found, truth) = count(truth, &pp);
    ContactCounts {
        right,
        predicted,
        found,
        truth,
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
    fn precision_and_recall_allow_the_boundary_tolerance() {
        let times: Vec<f64> = (0..100).map(|k| k as f64 * 0.01).collect();
        let truth: Vec<bool> = (0..100).map(|k| (20..60).contains(&k)).collect();
        // Two samples late at each end: within ±25 ms, so perfect.
        let late: Vec<bool> = (0..100).map(|k| (22..62).contains(&k)).collect();
        assert_eq!(precision_recall(&times, &late, &truth, 0.025), (1.0, 1.0));
        // A false contact of 10 samples far away and a missed half.
        let bad: Vec<bool> = (0..100)
            .map(|k| (20..40).contains(&k) || (80..90).contains(&k))
            .collect();
        let (p, r) = precision_recall(&times, &bad, &truth, 0.025);
        assert!((p - 20.0 / 30.0).abs() < 1e-12, "{p}");
        assert!((r - 22.0 / 40.0).abs() < 1e-12, "{r}");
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

    /// A push at 250 Hz: the tip rests 0.3 s, moves 2 s (in contact 0.2–0.9 s of that, a
    /// light 1 N push; then the probe has slid off the object and moves on), rests 0.2 s; the
    /// bias drifts by `drift` N/s, the noise is ±0.25 N.
    fn drifting_push(drift: [f64; 2]) -> (Vec<f64>, Vec<Pose2>, Vec<[f64; 3]>, Vec<bool>) {
        let n = 625;
        let times: Vec<f64> = (0..n).map(|k| k as f64 * 0.004).collect();
        let tip = times
            .iter()
            .map(|t| Pose2::new(0.1 * (t - 0.3).clamp(0.0, 2.0), 0.0, 0.0))
            .collect();
        let contact: Vec<bool> = times.iter().map(|t| (0.5..1.2).contains(t)).collect();
        let wrench = times
            .iter()
            .zip(&contact)
            .enumerate()
            .map(|(k, (t, c))| {
                // Deterministic noise, uniform in ±0.25 N per axis.
                let u = |m: usize| ((k * m) % 101) as f64 / 50.0 - 1.0;
                let push = if *c { 1.0 } else { 0.0 };
                [
                    0.3 + drift[0] * t + push + 0.25 * u(7919),
                    -0.2 + drift[1] * t + 0.25 * u(104_729),
                    0.0,
                ]
            })
            .collect();
        (times, tip, wrench, contact)
    }

    #[test]
    fn the_drift_between_the_rests_is_recovered() {
        let (times, tip, wrench, _) = drifting_push([0.15, -0.1]);
        let d = BiasDrift::between_rests(&times, &tip, &wrench, 5).unwrap();
        assert!(
            (d.rate[0] - 0.15).abs() < 0.03 && (d.rate[1] + 0.1).abs() < 0.03,
            "{d:?}"
        );
        let flat = d.remove(&times, &wrench);
        // Out of contact, the drift taken out leaves the first rest's bias.
        assert!((flat[620][0] - 0.3).abs() < 0.3 && (flat[620][1] + 0.2).abs() < 0.3);
        // No rest after the push (the log ends moving): nothing to fit a line to.
        let cut = 560;
        assert!(BiasDrift::between_rests(&times[..cut], &tip[..cut], &wrench[..cut], 5).is_none());
    }

    #[test]
    fn a_drifting_bias_does_not_hold_the_contact_on_after_the_push() {
        let (times, tip, wrench, truth) = drifting_push([0.15, 0.15]);
        let r = ForceContact::filtered()
            .detect(&times, &tip, &wrench)
            .unwrap();
        assert!(r.drift.is_some());
        let (p, rec) = precision_recall(&times, &r.near_flags, &truth, 0.025);
        assert!(p >= 0.97 && rec >= 0.95, "precision {p} recall {rec}");
        // The contact ends within 50 ms of the truth (1.2 s).
        let last = r.near_flags.iter().rposition(|f| *f).unwrap();
        assert!(
            (times[last] - 1.2).abs() < 0.05,
            "ends at {} s",
            times[last]
        );
        // After it, the force reads as noise: the weak-force hold of a contact the estimate
        // says goes on (2σ, `HOLD_SIGMAS`) is not fed by the drift.
        let after: Vec<f64> = (0..times.len())
            .filter(|&k| times[k] > 1.25 && times[k] < 2.3)
            .map(|k| r.sigmas[k])
            .collect();
        let held = after.iter().filter(|s| **s >= 2.0).count() as f64 / after.len() as f64;
        assert!(held < 0.2, "{held} of the samples after the push read ≥ 2σ");
    }
}
