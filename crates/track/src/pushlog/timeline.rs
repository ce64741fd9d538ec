//! One timeline for a log's streams.
//!
//! The estimator steps at the **tip-pose clock**: the pusher's pose is what drives it, and
//! every other stream is brought onto those times —
//! - motion capture by geodesic interpolation on SE(2) (`a ∘ exp(s · log(a⁻¹ b))`) between the
//!   two rows around a tip time, but only when those rows are at most 1.5 motion-capture
//!   periods apart: a step inside a dropout has no ground truth and is left out of the scores,
//!   never filled in;
//! - force/torque linearly between the rows around a tip time (held at the ends);
//! - recorded contact flags by holding the last row at or before a tip time (off before the
//!   first).

use touchtrack_data::PushLog;
use touchtrack_geometry::Pose2;

/// The log's streams on the tip-pose clock.
#[derive(Clone, Debug, PartialEq)]
pub struct Timeline {
    /// Step times (s, on the log's clock).
    pub times: Vec<f64>,
    /// Tip pose per step.
    pub tip: Vec<Pose2>,
    /// Motion-capture pose per step (`None`: a dropout, or outside the stream).
    pub truth: Vec<Option<Pose2>>,
    /// Force/torque `[fx, fy, τz]` per step, when recorded.
    pub wrench: Option<Vec<[f64; 3]>>,
    /// Recorded contact flag per step, when given.
    pub recorded_contact: Option<Vec<bool>>,
    /// The motion-capture period the gap rule used (s): the median row spacing.
    pub mocap_period: f64,
}

/// Largest motion-capture spacing interpolated over, in median periods.
pub const MAX_GAP_PERIODS: f64 = 1.5;

/// Median spacing of a stream's times (0 with fewer than two rows).
pub fn median_period(times: &[f64]) -> f64 {
    let d: Vec<f64> = times.windows(2).map(|w| w[1] - w[0]).collect();
    if d.is_empty() {
        return 0.0;
    }
    crate::stats::quantile(&d, 0.5)
}

/// Index `i` with `times[i] ≤ t < times[i + 1]` (or the last index at or before `t`).
fn bracket(times: &[f64], t: f64) -> Option<usize> {
    let i = times.partition_point(|x| *x <= t);
    i.checked_sub(1)
}

/// The streams of `log` on its tip clock, from the first tip row at or after `from` on.
pub fn resample(log: &PushLog, from: f64) -> Timeline {
    let rows: Vec<&(f64, Pose2)> = log.tip.iter().filter(|(t, _)| *t >= from).collect();
    let times: Vec<f64> = rows.iter().map(|(t, _)| *t).collect();
    let tip = rows.iter().map(|(_, p)| *p).collect();
    let mocap_t: Vec<f64> = log.object_pose.iter().map(|(t, _)| *t).collect();
    let mocap_period = median_period(&mocap_t);
    let truth = times
        .iter()
        .map(|&t| {
            let i = bracket(&mocap_t, t)?;
            let (ta, a) = log.object_pose[i];
            if ta == t {
                return Some(a);
            }
            let (tb, b) = *log.object_pose.get(i + 1)?;
            if tb - ta > MAX_GAP_PERIODS * mocap_period {
                return None;
            }
            let s = (t - ta) / (tb - ta);
            Some(a.compose(&Pose2::exp(&(a.between(&b).log() * s))))
        })
        .collect();
    let wrench = (!log.wrench.is_empty()).then(|| {
        let wt: Vec<f64> = log.wrench.iter().map(|(t, _)| *t).collect();
        times
            .iter()
            .map(|&t| match bracket(&wt, t) {
                None => log.wrench[0].1,
                Some(i) if i + 1 >= wt.len() => log.wrench[i].1,
                Some(i) => {
                    let ((ta, a), (tb, b)) = (log.wrench[i], log.wrench[i + 1]);
                    let s = (t - ta) / (tb - ta);
                    [0, 1, 2].map(|c| a[c] + s * (b[c] - a[c]))
                }
            })
            .collect()
    });
    let recorded_contact = log.contact.as_ref().map(|c| {
        let ct: Vec<f64> = c.iter().map(|(t, _)| *t).collect();
        times
            .iter()
            .map(|&t| bracket(&ct, t).is_some_and(|i| c[i].1))
            .collect()
    });
    Timeline {
        times,
        tip,
        truth,
        wrench,
        recorded_contact,
        mocap_period,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use touchtrack_data::PushLogFormat;

    fn log() -> PushLog {
        PushLog {
            path: "x.json".into(),
            format: PushLogFormat::MitPush,
            object: None,
            probe_radius: None,
            tip: (0..20)
                .map(|k| (k as f64 * 0.004, Pose2::identity()))
                .collect(),
            // 100 Hz with a dropout between 0.03 and 0.07.
            object_pose: [0.0, 0.01, 0.02, 0.03, 0.07, 0.08]
                .iter()
                .map(|&t| (t, Pose2::new(0.0, 0.0, 10.0 * t)))
                .collect(),
            wrench: vec![(0.0, [0.0, 0.0, 0.0]), (0.04, [4.0, 0.0, 0.0])],
            contact: Some(vec![(0.01, true), (0.05, false)]),
        }
    }

    #[test]
    fn streams_come_onto_the_tip_clock_and_gaps_stay_empty() {
        let tl = resample(&log(), 0.0);
        assert_eq!(tl.times.len(), 20);
        assert!((tl.mocap_period - 0.01).abs() < 1e-12);
        // 0.012 s: between the 0.01 and 0.02 rows (a pure rotation: θ is linear).
        let p = tl.truth[3].unwrap();
        assert!(p.x.abs() < 1e-15 && (p.theta - 0.12).abs() < 1e-12);
        // 0.04 s lies in the dropout; 0.072 s after it again.
        assert_eq!(tl.truth[10], None);
        assert!(tl.truth[18].is_some());
        let w = tl.wrench.unwrap();
        assert!((w[5][0] - 2.0).abs() < 1e-12 && w[19][0] == 4.0);
        let c = tl.recorded_contact.unwrap();
        assert!(!c[0] && c[3] && !c[13]);
    }
}
