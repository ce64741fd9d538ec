//! Calibrating a pushing rig from contact: where the motion capture's frame sits in the
//! robot's (`frame`, planar), how late the robot's clock runs against the motion capture's
//! (`time_offset_s`), and where each object's frame sits in its marker's (`markers`,
//! translation) — fitted from the one thing contact guarantees: while the force says the probe
//! pushes, the probe centre lies at the probe's radius from the object's outline.
//!
//! With `m(t)` the motion-captured marker pose, the object's pose in the robot frame is
//! `o(t) = T ∘ m(t) ∘ M` and the probe at motion-capture time `t` is the tip row stamped
//! `t + τ`. Each contact sample gives `sdf(o(t)⁻¹ · q(t + τ)) − r = 0`; Levenberg–Marquardt
//! with a Huber loss (1 mm) on every sample of every log fits `(T, τ, M…)`, `T` and `τ`
//! shared by the session's logs and `M` per object. The marker's rotation is not separable
//! from the frame's (only their sum turns the object), so markers are translations. A
//! parameter the data does not pin down (its posterior σ above [`LIMITS`]) is refused by
//! name rather than returned.

use crate::pushlog::{resample, ForceContact};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use touchtrack_data::PushLog;
use touchtrack_geometry::{ObjectOutline, Pose2, Vector2};

/// What the calibration fits.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RigCalibration {
    /// The motion capture's frame in the robot's `[x, y, θ]` (m, rad).
    pub frame: [f64; 3],
    /// How late the robot's streams (tip, force, contact) are stamped against the motion
    /// capture (s): a tip row stamped `t` was at motion-capture time `t − τ`.
    pub time_offset_s: f64,
    /// Per object (its description): the object's frame origin in its marker's frame `[x, y]` (m).
    pub markers: BTreeMap<String, [f64; 2]>,
}

/// One log to calibrate on: the log, its object's outline and key, the probe radius.
pub struct CalibrationLog<'a> {
    /// The log.
    pub log: &'a PushLog,
    /// The object.
    pub outline: &'a ObjectOutline,
    /// The object's key in [`RigCalibration::markers`].
    pub object: String,
    /// Probe radius (m).
    pub probe_radius: f64,
}

/// Largest posterior σ a fitted parameter may have: frame x, y (m), θ (rad), time offset (s),
/// marker x, y (m).
pub const LIMITS: [f64; 4] = [0.5e-3, 0.1f64 * std::f64::consts::PI / 180.0, 2e-3, 0.5e-3];

/// Contact samples keep this far (s) from the contact's ends: the force's onset and release
/// are uncertain by tens of milliseconds, and an unknown clock offset moves them.
pub const CONTACT_MARGIN_S: f64 = 0.06;

/// The fit and how well it explains the contacts.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CalibrationFit {
    /// The fitted calibration.
    pub calibration: RigCalibration,
    /// Posterior σ of each parameter, by name.
    pub sigma: BTreeMap<String, f64>,
    /// Contact samples used.
    pub samples: usize,
    /// RMS of `sdf − r` over the samples before (no calibration) and after (mm).
    pub residual_mm: [f64; 2],
    /// Median |sdf − r| before and after (mm).
    pub median_abs_residual_mm: [f64; 2],
    /// Levenberg–Marquardt iterations.
    pub iterations: usize,
}

/// Why a calibration could not be fitted.
#[derive(Debug, thiserror::Error)]
pub enum CalibrationError {
    /// Too few contact samples.
    #[error("{0}")]
    TooFewSamples(String),
    /// A parameter the contacts do not constrain.
    #[error("the contacts do not constrain {name}: its posterior σ is {sigma}, above {limit} (push in more directions, rotate the object, or fix it)")]
    Unconstrained {
        /// The parameter.
        name: String,
        /// Its σ, with units.
        sigma: String,
        /// The limit, with units.
        limit: String,
    },
}

impl RigCalibration {
    /// The motion capture's frame in the robot's, and `object`'s frame in its marker's.
    fn frame_and_marker(&self, object: &str) -> (Pose2, Pose2) {
        let [x, y, th] = self.frame;
        let mk = self.markers.get(object).copied().unwrap_or([0.0; 2]);
        (Pose2::new(x, y, th), Pose2::new(mk[0], mk[1], 0.0))
    }

    /// The robot-frame object pose of marker pose `m` of `object`.
    pub fn object_pose(&self, m: &Pose2, object: &str) -> Pose2 {
        let (frame, marker) = self.frame_and_marker(object);
        frame.compose(m).compose(&marker)
    }

    /// `log` with the calibration applied: object poses in the robot frame, the robot's
    /// streams on the motion capture's clock.
    pub fn apply(&self, log: &PushLog, object: &str) -> PushLog {
        let (frame, marker) = self.frame_and_marker(object);
        rig_transformed(log, &frame, &marker, -self.time_offset_s)
    }

    /// `log` as a rig miscalibrated by `self` would record it (the inverse of
    /// [`RigCalibration::apply`]): marker poses in the motion capture's frame, the robot's
    /// streams stamped late by the time offset. For simulated sessions with a known error.
    pub fn unapply(&self, log: &PushLog, object: &str) -> PushLog {
        let (frame, marker) = self.frame_and_marker(object);
        rig_transformed(log, &frame.inverse(), &marker.inverse(), self.time_offset_s)
    }
}

/// `log` with its motion-capture poses `p` as `left ∘ p ∘ right` and the robot's streams
/// (tip, force, contact) shifted by `shift` seconds.
fn rig_transformed(log: &PushLog, left: &Pose2, right: &Pose2, shift: f64) -> PushLog {
    let mut out = log.clone();
    for (_, p) in out.object_pose.iter_mut() {
        *p = left.compose(p).compose(right);
    }
    let robot_times = out
        .tip
        .iter_mut()
        .map(|(t, _)| t)
        .chain(out.wrench.iter_mut().map(|(t, _)| t))
        .chain(out.contact.iter_mut().flatten().map(|(t, _)| t));
    for t in robot_times {
        *t += shift;
    }
    out
}

/// One contact sample: a motion-capture row in a contact.
struct Sample {
    log: usize,
    marker: Pose2,
    time: f64,
}

/// Tip translation at time `t` (linear between rows; `None` outside the stream).
fn tip_at(log: &PushLog, t: f64) -> Option<Vector2> {
    let i = log.tip.partition_point(|(s, _)| *s <= t).checked_sub(1)?;
    let (ta, a) = log.tip[i];
    let (tb, b) = *log.tip.get(i + 1)?;
    let s = ((t - ta) / (tb - ta).max(1e-12)).clamp(0.0, 1.0);
    Some(a.translation() + (b.translation() - a.translation()) * s)
}

/// The contact intervals of a log on its own clock, `margin` inside each end.
fn contact_intervals(log: &PushLog, margin: f64) -> Vec<(f64, f64)> {
    let tl = resample(log, f64::NEG_INFINITY);
    let flags = match (&tl.recorded_contact, &tl.wrench) {
        (Some(c), _) => c.clone(),
        (None, Some(w)) => match ForceContact::filtered().detect(&tl.times, &tl.tip, w) {
            Ok(r) => r.flags,
            Err(_) => return Vec::new(),
        },
        _ => return Vec::new(),
    };
    let mut out = Vec::new();
    let mut start = None;
    for (k, &f) in flags.iter().enumerate() {
        match (f, start) {
            (true, None) => start = Some(tl.times[k]),
            (false, Some(s)) => {
                out.push((s, tl.times[k - 1]));
                start = None;
            }
            _ => {}
        }
    }
    if let (Some(s), Some(&e)) = (start, tl.times.last()) {
        out.push((s, e));
    }
    out.into_iter()
        .map(|(a, b)| (a + margin, b - margin))
        .filter(|(a, b)| b > a)
        .collect()
}

/// Parameter vector `[Tx, Ty, Tθ, τ, (Mx, My) per object]`.
fn unpack(p: &[f64], objects: &[String]) -> RigCalibration {
    RigCalibration {
        frame: [p[0], p[1], p[2]],
        time_offset_s: p[3],
        markers: objects
            .iter()
            .enumerate()
            .map(|(k, o)| (o.clone(), [p[4 + 2 * k], p[5 + 2 * k]]))
            .collect(),
    }
}

struct Problem<'a> {
    logs: &'a [CalibrationLog<'a>],
    samples: Vec<Sample>,
    objects: Vec<String>,
}

impl Problem<'_> {
    fn residuals(&self, p: &[f64]) -> Vec<f64> {
        let c = unpack(p, &self.objects);
        self.samples
            .iter()
            .map(|s| {
                let l = &self.logs[s.log];
                let o = c.object_pose(&s.marker, &l.object);
                match tip_at(l.log, s.time + c.time_offset_s) {
                    Some(q) => l.outline.sdf(&o.transform_to(&q)) - l.probe_radius,
                    None => 0.0,
                }
            })
            .collect()
    }
}

const HUBER_M: f64 = 1e-3;

fn huber_weights(r: &[f64]) -> Vec<f64> {
    r.iter()
        .map(|x| {
            if x.abs() <= HUBER_M {
                1.0
            } else {
                HUBER_M / x.abs()
            }
        })
        .collect()
}

fn rms(r: &[f64]) -> f64 {
    (r.iter().map(|x| x * x).sum::<f64>() / r.len().max(1) as f64).sqrt()
}

fn median_abs(r: &[f64]) -> f64 {
    crate::stats::quantile(&r.iter().map(|x| x.abs()).collect::<Vec<_>>(), 0.5)
}

/// Fits the calibration of a session's `logs`.
pub fn calibrate(logs: &[CalibrationLog]) -> Result<CalibrationFit, CalibrationError> {
    let mut objects: Vec<String> = logs.iter().map(|l| l.object.clone()).collect();
    objects.sort();
    objects.dedup();
    let mut samples = Vec::new();
    for (k, l) in logs.iter().enumerate() {
        let intervals = contact_intervals(l.log, CONTACT_MARGIN_S);
        for (t, m) in &l.log.object_pose {
            if intervals.iter().any(|(a, b)| t >= a && t <= b) {
                samples.push(Sample {
                    log: k,
                    marker: *m,
                    time: *t,
                });
            }
        }
    }
    let n_params = 4 + 2 * objects.len();
    if samples.len() < 10 * n_params {
        return Err(CalibrationError::TooFewSamples(format!(
            "{} contact samples (motion-capture rows at least {:.0} ms inside a contact) for \
             {n_params} parameters: at least {} are needed",
            samples.len(),
            CONTACT_MARGIN_S * 1e3,
            10 * n_params
        )));
    }
    let problem = Problem {
        logs,
        samples,
        objects: objects.clone(),
    };
    let (p, iterations, info) = levenberg_marquardt(&problem, n_params);
    let before = problem.residuals(&vec![0.0; n_params]);
    let after = problem.residuals(&p);
    // Posterior covariance s²·H⁻¹ with the Huber-weighted residual variance.
    let w = huber_weights(&after);
    let dof = (after.len() - n_params).max(1) as f64;
    let s2 = after.iter().zip(&w).map(|(r, w)| w * r * r).sum::<f64>() / dof;
    let cov = invert(&info).unwrap_or_else(|| vec![vec![f64::INFINITY; n_params]; n_params]);
    let sigma_of = |i: usize| (s2 * cov[i][i]).max(0.0).sqrt();
    let mut names = vec![
        ("frame x".to_string(), 0, LIMITS[0], "m"),
        ("frame y".to_string(), 1, LIMITS[0], "m"),
        ("frame θ".to_string(), 2, LIMITS[1], "rad"),
        ("time offset".to_string(), 3, LIMITS[2], "s"),
    ];
    for (k, o) in objects.iter().enumerate() {
        names.push((format!("marker x of {o}"), 4 + 2 * k, LIMITS[3], "m"));
        names.push((format!("marker y of {o}"), 5 + 2 * k, LIMITS[3], "m"));
    }
    let mut sigma = BTreeMap::new();
    for (name, i, limit, unit) in &names {
        let s = sigma_of(*i);
        if s.is_nan() || s > *limit {
            return Err(CalibrationError::Unconstrained {
                name: name.clone(),
                sigma: format!("{s:.3e} {unit}"),
                limit: format!("{limit:.3e} {unit}"),
            });
        }
        sigma.insert(name.clone(), s);
    }
    Ok(CalibrationFit {
        calibration: unpack(&p, &objects),
        sigma,
        samples: after.len(),
        residual_mm: [rms(&before) * 1e3, rms(&after) * 1e3],
        median_abs_residual_mm: [median_abs(&before) * 1e3, median_abs(&after) * 1e3],
        iterations,
    })
}

/// Central-difference Jacobian of the residuals (scaled steps per parameter kind).
fn jacobian(problem: &Problem, p: &[f64]) -> Vec<Vec<f64>> {
    let n = p.len();
    let steps: Vec<f64> = (0..n)
        .map(|i| match i {
            2 => 1e-6,
            3 => 1e-5,
            _ => 1e-6,
        })
        .collect();
    let cols: Vec<Vec<f64>> = (0..n)
        .map(|i| {
            let (mut a, mut b) = (p.to_vec(), p.to_vec());
            a[i] += steps[i];
            b[i] -= steps[i];
            let (ra, rb) = (problem.residuals(&a), problem.residuals(&b));
            ra.iter()
                .zip(&rb)
                .map(|(x, y)| (x - y) / (2.0 * steps[i]))
                .collect()
        })
        .collect();
    cols
}

/// Weighted normal equations `(JᵀWJ, JᵀWr)` from the Jacobian's columns.
fn normal_equations(cols: &[Vec<f64>], r: &[f64], w: &[f64]) -> (Vec<Vec<f64>>, Vec<f64>) {
    let n = cols.len();
    let mut h = vec![vec![0.0; n]; n];
    let mut g = vec![0.0; n];
    for i in 0..n {
        for j in 0..=i {
            let v: f64 = (0..r.len()).map(|k| w[k] * cols[i][k] * cols[j][k]).sum();
            h[i][j] = v;
            h[j][i] = v;
        }
        g[i] = (0..r.len()).map(|k| w[k] * cols[i][k] * r[k]).sum();
    }
    (h, g)
}

fn robust_cost(r: &[f64]) -> f64 {
    r.iter()
        .map(|x| {
            let a = x.abs();
            if a <= HUBER_M {
                0.5 * x * x
            } else {
                HUBER_M * (a - 0.5 * HUBER_M)
            }
        })
        .sum()
}

/// Levenberg–Marquardt from zero with Huber reweighting; the parameters, the iterations and
/// the final information matrix `JᵀWJ`.
fn levenberg_marquardt(problem: &Problem, n: usize) -> (Vec<f64>, usize, Vec<Vec<f64>>) {
    let mut p = vec![0.0; n];
    let mut r = problem.residuals(&p);
    let mut cost = robust_cost(&r);
    let mut lambda = 1e-3;
    let mut iterations = 0;
    for _ in 0..100 {
        iterations += 1;
        let cols = jacobian(problem, &p);
        let w = huber_weights(&r);
        let (h, g) = normal_equations(&cols, &r, &w);
        let mut improved = false;
        for _ in 0..10 {
            let mut a = h.clone();
            for (i, row) in a.iter_mut().enumerate() {
                row[i] += lambda * h[i][i].max(1e-12);
            }
            let Some(step) = solve(&a, &g) else {
                lambda *= 10.0;
                continue;
            };
            let trial: Vec<f64> = p.iter().zip(&step).map(|(x, d)| x - d).collect();
            let tr = problem.residuals(&trial);
            let tc = robust_cost(&tr);
            if tc < cost {
                let done =
                    (cost - tc) < 1e-12 * cost.max(1e-300) || step.iter().all(|d| d.abs() < 1e-10);
                p = trial;
                r = tr;
                cost = tc;
                lambda = (lambda / 10.0).max(1e-9);
                improved = true;
                if done {
                    let (h, _) = normal_equations(&jacobian(problem, &p), &r, &huber_weights(&r));
                    return (p, iterations, h);
                }
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    let (h, _) = normal_equations(&jacobian(problem, &p), &r, &huber_weights(&r));
    (p, iterations, h)
}

/// Solves `a·x = b` by Gaussian elimination with partial pivoting (`None` if singular).
fn solve(a: &[Vec<f64>], b: &[f64]) -> Option<Vec<f64>> {
    let n = b.len();
    let mut m: Vec<Vec<f64>> = a
        .iter()
        .zip(b)
        .map(|(row, &v)| {
            let mut r = row.clone();
            r.push(v);
            r
        })
        .collect();
    for c in 0..n {
        let piv = (c..n).max_by(|&i, &j| m[i][c].abs().total_cmp(&m[j][c].abs()))?;
        if m[piv][c].abs() < 1e-300 {
            return None;
        }
        m.swap(c, piv);
        let pivot_row = m[c].clone();
        for (r, row) in m.iter_mut().enumerate() {
            if r != c {
                let f = row[c] / pivot_row[c];
                for (x, p) in row.iter_mut().zip(&pivot_row).skip(c) {
                    *x -= f * p;
                }
            }
        }
    }
    Some((0..n).map(|i| m[i][n] / m[i][i]).collect())
}

/// The inverse of a small symmetric matrix (`None` if singular).
fn invert(a: &[Vec<f64>]) -> Option<Vec<Vec<f64>>> {
    let n = a.len();
    let cols: Option<Vec<Vec<f64>>> = (0..n)
        .map(|j| {
            let e: Vec<f64> = (0..n).map(|i| (i == j) as u8 as f64).collect();
            solve(a, &e)
        })
        .collect();
    let cols = cols?;
    Some(
        (0..n)
            .map(|i| (0..n).map(|j| cols[j][i]).collect())
            .collect(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use touchtrack_sim::{simulate_push, PushSpec};

    /// Simulated pushes of the MIT Push block in the realistic world, as a rig whose motion
    /// capture is off by `truth` would record them.
    fn session(truth: &RigCalibration, pushes: u64, seed: u64) -> Vec<PushLog> {
        let mut spec = PushSpec::mit_push_like(touchtrack_sim::push::mit_push_block(), 0.00475);
        spec.ft_sensor = Some([
            touchtrack_sim::push::REAL_FT_NOISE_N,
            touchtrack_sim::push::REAL_FT_DRIFT_N_PER_S,
        ]);
        (0..pushes)
            .map(|k| truth.unapply(&simulate_push(&spec, seed + k).log, "block"))
            .collect()
    }

    fn fit(logs: &[PushLog]) -> Result<CalibrationFit, CalibrationError> {
        let outline = touchtrack_sim::push::mit_push_block();
        let inputs: Vec<CalibrationLog> = logs
            .iter()
            .map(|log| CalibrationLog {
                log,
                outline: &outline,
                object: "block".into(),
                probe_radius: 0.00475,
            })
            .collect();
        calibrate(&inputs)
    }

    #[test]
    fn an_injected_offset_is_recovered_from_contact() {
        let truth = RigCalibration {
            frame: [0.005, -0.003, 1f64.to_radians()],
            time_offset_s: 0.015,
            markers: [("block".to_string(), [0.004, -0.002])].into(),
        };
        let logs = session(&truth, 8, 300);
        let f = fit(&logs).unwrap();
        let c = &f.calibration;
        let mm = |a: f64, b: f64| (a - b).abs() * 1e3;
        assert!(
            mm(c.frame[0], truth.frame[0]) < 0.5 && mm(c.frame[1], truth.frame[1]) < 0.5,
            "{f:?}"
        );
        assert!(
            (c.frame[2] - truth.frame[2]).abs().to_degrees() < 0.1,
            "{f:?}"
        );
        assert!(
            (c.time_offset_s - truth.time_offset_s).abs() < 2e-3,
            "{f:?}"
        );
        let (m, t) = (c.markers["block"], truth.markers["block"]);
        assert!(mm(m[0], t[0]) < 0.5 && mm(m[1], t[1]) < 0.5, "{f:?}");
        assert!(f.residual_mm[1] < 0.5 * f.residual_mm[0], "{f:?}");
        // Applied, the motion capture is back in the robot frame and on its clock.
        let fixed = c.apply(&logs[0], "block");
        let raw = simulate_push(
            &{
                let mut s =
                    PushSpec::mit_push_like(touchtrack_sim::push::mit_push_block(), 0.00475);
                s.ft_sensor = Some([
                    touchtrack_sim::push::REAL_FT_NOISE_N,
                    touchtrack_sim::push::REAL_FT_DRIFT_N_PER_S,
                ]);
                s
            },
            300,
        )
        .log;
        let (a, b) = (fixed.object_pose[50].1, raw.object_pose[50].1);
        assert!((a.x - b.x).abs() < 1e-3 && (a.theta - b.theta).abs() < 0.01);
    }

    #[test]
    fn one_push_along_one_face_leaves_a_parameter_unconstrained() {
        let truth = RigCalibration {
            markers: [("block".to_string(), [0.0, 0.0])].into(),
            ..RigCalibration::default()
        };
        let logs = session(&truth, 1, 300);
        let err = fit(&logs).unwrap_err().to_string();
        assert!(
            err.contains("do not constrain") || err.contains("contact samples"),
            "{err}"
        );
    }
}
