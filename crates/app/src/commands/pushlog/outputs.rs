//! What `track-log` writes per log and for the batch: estimates, CSV, MCAP, the summary.

use super::*;
use anyhow::Result;
use serde::Serialize;
use std::path::Path;
use touchtrack_data::PushLog;
use touchtrack_track::pushlog::{LogMethod, LogRun};

/// A tracked log's estimate for viewers (`touchtrack_ros::viewer`).
pub(crate) fn write_estimate_mcap(path: &Path, run: &LogRun) -> Result<()> {
    let pick = |m: LogMethod| {
        let k = LogMethod::ALL.iter().position(|x| *x == m).unwrap_or(0);
        &run.trajectories[k]
    };
    let covariance: Vec<Option<[[f64; 3]; 3]>> = run
        .smoothed_covariance
        .iter()
        .map(|c| c.map(|m| std::array::from_fn(|r| std::array::from_fn(|k| m[(r, k)]))))
        .collect();
    touchtrack_ros::viewer::write_tracked(
        path,
        &touchtrack_ros::viewer::TrackedLog {
            times: &run.timeline.times,
            estimates: vec![touchtrack_ros::viewer::Estimate {
                name: "",
                smoothed: pick(LogMethod::Smoothed),
                smoothed_covariance: &covariance,
                causal: pick(LogMethod::Causal),
            }],
            truth: &run.timeline.truth,
            probe: &run.timeline.tip,
            contact: &run.contact,
            images: &[],
        },
    )?;
    Ok(())
}

/// Per tracked log `<name>/{trajectory.csv,metrics.json,overlay.png}`, and `summary.json`.
pub(crate) fn write_outcomes(
    dir: &Path,
    outcomes: &[LogOutcome],
    summary: &[touchtrack_track::pushlog::MethodSummary],
    mcap: bool,
) -> Result<()> {
    for o in outcomes {
        let Ok((log, opts, run)) = &o.result else {
            continue;
        };
        let sub = dir.join(&o.name);
        std::fs::create_dir_all(&sub)?;
        touchtrack_data::write_atomic(&sub.join("trajectory.csv"), trajectory_csv(run).as_bytes())?;
        touchtrack_data::write_atomic(
            &sub.join("metrics.json"),
            &serde_json::to_vec_pretty(&run_json(log, run))?,
        )?;
        let png = crate::commands::plots::push_overlay_plot(&opts.outline, run, &o.name)?;
        touchtrack_data::write_atomic(&sub.join("overlay.png"), &png)?;
        if mcap {
            write_estimate_mcap(&sub.join("estimate.mcap"), run)?;
        }
    }
    touchtrack_data::write_atomic(
        &dir.join("summary.json"),
        &serde_json::to_vec_pretty(&batch_json(outcomes, summary))?,
    )?;
    Ok(())
}

/// `summary.json` (and `--json`): `n_scored`, `n_failed`, one entry per input in order
/// (`file`, `name` — its folder under `--out` —, `warnings`, and `metrics` or `error`),
/// and the per-method medians over the scored logs.
#[derive(Serialize)]
pub struct BatchSummary<'a> {
    /// Logs tracked and scored.
    pub n_scored: usize,
    /// Logs that could not be tracked.
    pub n_failed: usize,
    /// One entry per input, in order.
    pub logs: Vec<LogEntry<'a>>,
    /// Per-method medians over the scored logs.
    pub summary: &'a [touchtrack_track::pushlog::MethodSummary],
}

/// One input of a batch: its file, its folder under `--out`, and its metrics or error.
#[derive(Serialize)]
pub struct LogEntry<'a> {
    /// The input file.
    pub file: &'a Path,
    /// Its folder under `--out`.
    pub name: &'a str,
    /// What the reader assumed.
    pub warnings: &'a [String],
    /// Its metrics, when tracked.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub metrics: Option<RunMetrics<'a>>,
    /// Why it was not, when not.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<&'a str>,
}

/// One tracked log's `metrics.json`: what was tracked and every method's errors.
#[derive(Serialize)]
pub struct RunMetrics<'a> {
    /// The log's format.
    pub format: &'static str,
    /// Steps tracked.
    pub steps: usize,
    /// Steps in contact.
    pub contact_steps: usize,
    /// Steps with motion capture to score against.
    pub scored_steps: usize,
    /// The tracked rate (Hz).
    pub rate_hz: f64,
    /// Median iSAM2 update (ms).
    pub median_update_ms: f64,
    /// Where contact came from.
    pub contact_source: &'a str,
    /// The pushing physics.
    pub physics: &'a str,
    /// The initial pose `[x, y, θ]`.
    pub initial_pose: [f64; 3],
    /// The estimated limit surface, when estimated.
    pub limit_surface: Option<LimitSurfaceEstimate>,
    /// The contact force's friction μ as estimated, when estimated (`--force-friction-sigma`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub force_friction: Option<f64>,
    /// Every method's errors, by name.
    pub methods: std::collections::BTreeMap<&'static str, touchtrack_track::pushlog::LogMetrics>,
}

/// The limit surface as estimated in the graph.
#[derive(Serialize)]
pub struct LimitSurfaceEstimate {
    /// The centre of friction in the object frame (m).
    pub centre_of_friction_m: [f64; 2],
    /// The limit surface's c (m).
    pub c_m: f64,
}

pub(crate) fn batch_json<'a>(
    outcomes: &'a [LogOutcome],
    summary: &'a [touchtrack_track::pushlog::MethodSummary],
) -> BatchSummary<'a> {
    let n_scored = outcomes.iter().filter(|o| o.result.is_ok()).count();
    let logs = outcomes
        .iter()
        .map(|o| LogEntry {
            file: &o.file,
            name: &o.name,
            warnings: &o.warnings,
            metrics: o
                .result
                .as_ref()
                .ok()
                .map(|(log, _, run)| run_json(log, run)),
            error: o.result.as_ref().err().map(String::as_str),
        })
        .collect();
    BatchSummary {
        n_scored,
        n_failed: outcomes.len() - n_scored,
        logs,
        summary,
    }
}

pub(crate) fn run_json<'a>(log: &PushLog, run: &'a LogRun) -> RunMetrics<'a> {
    RunMetrics {
        format: log.format.name(),
        steps: run.contact.len(),
        contact_steps: run.contact.iter().filter(|c| **c).count(),
        scored_steps: run.scored_steps,
        rate_hz: run.rate_hz,
        median_update_ms: run.median_update_ms,
        contact_source: &run.contact_source,
        physics: &run.physics,
        initial_pose: [run.initial.x, run.initial.y, run.initial.theta],
        limit_surface: run.limit_surface.map(|(centre, c)| LimitSurfaceEstimate {
            centre_of_friction_m: centre,
            c_m: c,
        }),
        force_friction: run.force_friction,
        methods: LogMethod::ALL
            .iter()
            .zip(&run.metrics)
            .map(|(m, x)| (m.name(), *x))
            .collect(),
    }
}

pub(crate) fn trajectory_csv(run: &LogRun) -> String {
    let mut s = String::from("t,tip_x,tip_y,contact,truth_x,truth_y,truth_theta");
    for m in LogMethod::ALL {
        let n = m.name().replace('-', "_");
        s.push_str(&format!(",{n}_x,{n}_y,{n}_theta"));
    }
    // The smoothed pose's marginal σ in its own frame (along the object's axes, rotation).
    s.push_str(",smoothed_sigma_x,smoothed_sigma_y,smoothed_sigma_theta");
    s.push('\n');
    let t0 = run.timeline.times.first().copied().unwrap_or(0.0);
    for k in 0..run.contact.len() {
        let tip = run.timeline.tip[k];
        s.push_str(&format!(
            "{:.6},{:.6},{:.6},{}",
            run.timeline.times[k] - t0,
            tip.x,
            tip.y,
            u8::from(run.contact[k])
        ));
        match run.timeline.truth[k] {
            Some(p) => s.push_str(&format!(",{:.6},{:.6},{:.6}", p.x, p.y, p.theta)),
            None => s.push_str(",,,"),
        }
        for t in &run.trajectories {
            s.push_str(&format!(",{:.6},{:.6},{:.6}", t[k].x, t[k].y, t[k].theta));
        }
        match run.smoothed_covariance.get(k).copied().flatten() {
            Some(c) => s.push_str(&format!(
                ",{:.3e},{:.3e},{:.3e}",
                c[(0, 0)].max(0.0).sqrt(),
                c[(1, 1)].max(0.0).sqrt(),
                c[(2, 2)].max(0.0).sqrt()
            )),
            None => s.push_str(",,,"),
        }
        s.push('\n');
    }
    s
}

pub(crate) fn summary_text(
    outcomes: &[LogOutcome],
    summary: &[touchtrack_track::pushlog::MethodSummary],
) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    for o in outcomes {
        let name = &o.name;
        let (log, run) = match &o.result {
            Ok((log, _, run)) => (log, run),
            Err(e) => {
                let _ = writeln!(s, "{name}: FAILED: {e}");
                continue;
            }
        };
        let _ = writeln!(
            s,
            "{name} ({}, {} steps at {:.0} Hz, {} in contact, {} scored, {:.3} ms/step median)",
            log.format.name(),
            run.contact.len(),
            run.rate_hz,
            run.contact.iter().filter(|c| **c).count(),
            run.scored_steps,
            run.median_update_ms
        );
        let _ = writeln!(s, "  {}\n  {}", run.contact_source, run.physics);
        for w in &o.warnings {
            let _ = writeln!(s, "  warning: {w}");
        }
        for (m, x) in LogMethod::ALL.iter().zip(&run.metrics) {
            let _ = writeln!(
                s,
                "  {:<9} RMSE {:7.2} mm {:6.2}°   final {:7.2} mm {:6.2}°",
                m.name(),
                x.trans_rmse_mm,
                x.rot_rmse_deg,
                x.final_trans_mm,
                x.final_rot_deg
            );
        }
    }
    let scored = outcomes.iter().filter(|o| o.result.is_ok()).count();
    let failed = outcomes.len() - scored;
    let _ = writeln!(
        s,
        "summary over {scored} logs{} (median; translation Euclidean):",
        if failed > 0 {
            format!(", {failed} failed")
        } else {
            String::new()
        }
    );
    let _ = writeln!(s, "  method     RMSE mm  RMSE °   final mm  final °");
    for m in summary {
        let _ = writeln!(
            s,
            "  {:<9} {:8.2} {:7.2} {:9.2} {:8.2}",
            m.method.name(),
            m.median_trans_rmse_mm,
            m.median_rot_rmse_deg,
            m.median_final_trans_mm,
            m.median_final_rot_deg
        );
    }
    s
}
