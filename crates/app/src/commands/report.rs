//! The evaluation report: a self-contained HTML page with the plots ([`super::plots`]) embedded,
//! from the typed metrics. Everything is written into a temporary folder that replaces the target only when
//! complete, so a failed run never leaves half a report.

use crate::commands::eval::{EvalMetrics, ScoredRecording, METRICS_DOC};
use crate::commands::plots::{
    error_over_time_plot, final_error_plot, frame_stages_plot, reliability_plot, runtime_plot,
    trajectory_plot,
};
use anyhow::{Context, Result};
use base64::Engine;
use std::path::Path;
use touchtrack_track::eval::{Mode, SequenceRun};

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// One table row per shape and mode: the final-step medians and IQRs.
fn metric_rows(metrics: &EvalMetrics) -> String {
    let mut rows = String::new();
    for (shape, modes) in &metrics.summary.shapes {
        for m in Mode::ALL {
            let Some(s) = modes.get(m.name()) else {
                continue;
            };
            rows.push_str(&format!(
                "<tr><td>{}</td><td>{}</td><td>{}</td><td>{:.2} <small>({:.2}–{:.2})</small></td><td>{:.2}</td><td>{:.2} <small>({:.2}–{:.2})</small></td><td>{:.2}</td><td>{:.2}</td></tr>\n",
                esc(shape), m.name(), s.sequences,
                s.rmse_trans_mm_median, s.rmse_trans_mm_iqr[0], s.rmse_trans_mm_iqr[1],
                s.rmse_trans_axis_mm_median,
                s.rmse_rot_deg_median, s.rmse_rot_deg_iqr[0], s.rmse_rot_deg_iqr[1],
                s.causal_trans_mm_median, s.causal_rot_deg_median,
            ));
        }
    }
    rows
}

/// Every plot as a figure with its PNG embedded.
fn figures(plots: &[(&str, &str, Vec<u8>)]) -> String {
    let mut figs = String::new();
    for (file, title, png) in plots {
        figs.push_str(&format!(
            "<figure><img alt=\"{}\" src=\"data:image/png;base64,{}\"><figcaption>{} <small>({})</small></figcaption></figure>\n",
            esc(title),
            base64::engine::general_purpose::STANDARD.encode(png),
            esc(title),
            esc(file)
        ));
    }
    figs
}

/// The HTML page: metrics table and every plot embedded as a data URI. A small script records
/// in `body[data-images]` how many images decoded, for headless checks.
fn html(metrics: &EvalMetrics, plots: &[(&str, &str, Vec<u8>)]) -> String {
    let (rows, figs) = (metric_rows(metrics), figures(plots));
    format!(
        r#"<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>touchtrack evaluation</title>
<style>
body {{ font-family: sans-serif; margin: 2em auto; max-width: 1100px; color: #222; }}
table {{ border-collapse: collapse; margin: 1em 0; }}
td, th {{ border: 1px solid #ccc; padding: 4px 8px; text-align: right; }}
td:nth-child(-n+2), th:nth-child(-n+2) {{ text-align: left; }}
figure {{ margin: 1.5em 0; }} img {{ max-width: 100%; border: 1px solid #eee; }}
small {{ color: #666; }}
</style></head>
<body data-images="pending">
<h1>touchtrack evaluation</h1>
<p>Data <code>{data}</code> ({layout} layout; {provenance}), model <code>{model}</code>, tactile factor <code>{tactile}</code>, gel contact {physics}, {seqs} sequences ({protocol}) of the <b>{split} split</b> (split rule {rule}; {overlap}).</p>
{warnings}<details><summary>Recordings scored</summary><p><small>{ids}</small></p></details>
<h2>Final-step errors (median, IQR over sequences)</h2>
<table>
<tr><th>shape</th><th>mode</th><th>sequences</th><th>smoothed trans (mm)</th><th>per-axis (mm)</th><th>smoothed rot (deg)</th><th>causal trans (mm)</th><th>causal rot (deg)</th></tr>
{rows}</table>
{flagged}<p>Update time: median {med:.3} ms, p99 {p99:.3} ms, max {max:.3} ms over {updates} updates.</p>
{frames}
<p><small>{doc}</small></p>
<h2>Plots</h2>
{figs}
<script>
window.addEventListener('load', function () {{
  var imgs = document.images, ok = 0;
  for (var i = 0; i < imgs.length; i++) if (imgs[i].complete && imgs[i].naturalWidth > 0) ok++;
  document.body.setAttribute('data-images', ok + '/' + imgs.length);
}});
</script>
</body></html>
"#,
        data = esc(&metrics.data),
        provenance = esc(&provenance_text(metrics)),
        warnings = metrics
            .warnings
            .iter()
            .map(|w| format!("<p><b>Warning:</b> {}</p>\n", esc(w)))
            .chain(metrics.failed.iter().map(|f| {
                format!(
                    "<p><b>Not tracked</b> (left out of the figures): <code>{}</code>: {}</p>\n",
                    esc(&f.id),
                    esc(&f.error)
                )
            }))
            .collect::<String>(),
        model = esc(metrics.model.as_deref().unwrap_or("none")),
        split = esc(metrics.split),
        layout = esc(metrics.to_json()["layout"].as_str().unwrap_or("")),
        protocol = esc(&metrics.protocol),
        rule = esc(&metrics.split_rule),
        overlap = if metrics.overlap_allowed {
            "<b>overlap with the model's training or calibration data allowed by --allow-overlap</b>"
        } else {
            "none of them was used to train or calibrate the model"
        },
        ids = esc(&recording_ids(metrics)),
        tactile = esc(&metrics.tactile_factor),
        physics = esc(&physics_text(metrics)),
        seqs = metrics.sequences,
        rows = rows,
        flagged = flagged_html(metrics) + &perception_html(metrics),
        frames = frame_timing_html(metrics),
        med = metrics.summary.runtime_ms_median,
        p99 = metrics.summary.runtime_ms_p99,
        max = metrics.summary.runtime_ms_max,
        updates = metrics.summary.updates,
        doc = esc(METRICS_DOC),
        figs = figs,
    )
}

/// The per-frame wall time, image to pose, all frames and contact frames, and by stage.
fn frame_timing_html(metrics: &EvalMetrics) -> String {
    let Some(all) = &metrics.frame_timing else {
        return String::new();
    };
    let row = |name: &str, f: &touchtrack_track::eval::FrameFigures| {
        let stage = |k: &str| f.stages_ms_contact.get(k).map_or(f64::NAN, |s| s[0]);
        format!(
            "<tr><td>{}</td><td>{}</td><td>{:.2} / {:.2} / {:.2}</td><td>{}</td><td>{:.2} / {:.2} / {:.2}</td><td>{:.3}</td><td>{:.3}</td><td>{:.3}</td><td>{:.3}</td><td>{:.3}</td><td>{:.3}</td></tr>\n",
            esc(name), f.timed_frames,
            f.frame_ms_median, f.frame_ms_p99, f.frame_ms_max,
            f.timed_contact_frames,
            f.frame_ms_contact_median, f.frame_ms_contact_p99, f.frame_ms_contact_max,
            stage("contact"), stage("features"), stage("factors"), stage("shadow"), stage("update"), stage("finish"),
        )
    };
    let mut rows = row("all", all);
    for (shape, f) in &metrics.frame_timing_by_shape {
        rows.push_str(&row(shape, f));
    }
    format!(
        "<h2>Per frame, image to pose (learnt mode, one thread)</h2>\n<table>\n<tr><th>shape</th><th>frames</th><th>all: median / p99 / max (ms)</th><th>contact frames</th><th>contact: median / p99 / max (ms)</th><th>contact detection</th><th>features</th><th>network + factors</th><th>consistency check</th><th>update</th><th>estimate</th></tr>\n{rows}</table>\n<p><small>Stage columns: median over contact frames (ms). {}</small></p>\n",
        esc(crate::commands::eval::FRAME_TIMING_DOC)
    )
}

/// The scored recordings as one line (composed ones with their parts).
fn recording_ids(metrics: &EvalMetrics) -> String {
    metrics
        .recordings
        .iter()
        .map(|r| match r {
            ScoredRecording::Recorded(id) => id.clone(),
            ScoredRecording::Composed { id, parts } => format!("{id} = {}", parts.join(" + ")),
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// Writes `metrics.json`, the plots and `report.html` into `dir` (replacing it atomically).
pub fn write_report(
    dir: &Path,
    overwrite: touchtrack_io::Overwrite,
    runs: &[SequenceRun],
    metrics: &EvalMetrics,
    extra: &dyn Fn(&Path) -> Result<()>,
) -> Result<()> {
    anyhow::ensure!(!runs.is_empty(), "nothing to report: no runs");
    let mut plots = vec![
        ("trajectories.png", "Trajectories: true outline every 50 steps (black), smoothed estimates per mode, sensor path (grey)", trajectory_plot(runs)?),
        ("error_over_time.png", "Smoothed error after each step, mean ± std over sequences", error_over_time_plot(runs)?),
        ("final_errors.png", "Final smoothed errors per sequence (box: IQR, line: median, whiskers: min–max, dots: sequences)", final_error_plot(runs)?),
        ("runtime.png", "Incremental update time per step", runtime_plot(runs)?),
    ];
    if !metrics.tactile_calibration.is_empty() {
        plots.push((
            "reliability.png",
            "Reliability of the tactile model's σ on the scored pairs: observed fraction of errors inside each central Gaussian interval vs the expected fraction, per shape (diagonal: perfect calibration)",
            reliability_plot(&metrics.tactile_calibration)?,
        ));
    }
    if let Some(all) = &metrics.frame_timing {
        plots.push((
            "frame_stages.png",
            "Per contact frame, image to pose (learnt mode, one thread): median ms of each stage, stacked, per shape",
            frame_stages_plot(all, &metrics.frame_timing_by_shape)?,
        ));
    }
    let page = html(metrics, &plots);
    crate::commands::write_dir(dir, overwrite, |tmp| {
        for (file, _, png) in &plots {
            std::fs::write(tmp.join(file), png).with_context(|| format!("writing {file}"))?;
        }
        std::fs::write(
            tmp.join("metrics.json"),
            serde_json::to_string_pretty(&metrics.to_json())?,
        )?;
        std::fs::write(tmp.join("report.html"), page)?;
        extra(tmp)
    })
}

/// The data's provenance in one line: world, generator, seed and the rest of the manifest.
fn provenance_text(metrics: &EvalMetrics) -> String {
    let p = &metrics.data_provenance;
    let mut parts: Vec<String> = Vec::new();
    if let Some(w) = p.get("world").and_then(|v| v.as_str()) {
        parts.push(format!("{w} world"));
    }
    for (k, v) in p {
        if k != "world" {
            let text = match v {
                serde_json::Value::String(s) => s.clone(),
                other => other.to_string(),
            };
            parts.push(format!("{k} {text}"));
        }
    }
    parts.join(", ")
}

/// The gel contact physics in words: the model, μ per shape, the robust loss.
fn physics_text(metrics: &EvalMetrics) -> String {
    let mu: Vec<String> = metrics
        .friction
        .iter()
        .map(|(shape, mu)| format!("{shape} {mu:.2}"))
        .collect();
    let model = match mu.is_empty() {
        true => format!("{:?}", metrics.physics).to_lowercase(),
        false => format!("sliding (μ {})", mu.join(", ")),
    };
    format!("{model}, robust loss {}", metrics.robust)
}

/// Where the contact class came from, and how perception compares with the labels.
fn perception_html(metrics: &EvalMetrics) -> String {
    let per_shape = crate::commands::eval::perception_checks_text(metrics);
    let source = match metrics.class_source {
        touchtrack_track::eval::ClassSource::Image => {
            "The contact class comes from the image (the model's classifier where validation chose one, else the shape's default class) and contact from the detector: ground-truth labels are used for scoring only"
        }
        touchtrack_track::eval::ClassSource::Labels => {
            "The contact class comes from the recordings' labels (ground truth, <code>--class labels</code>): a comparison, not what a robot has"
        }
    };
    format!(
        "<p>{source}. Against the labels: {}.</p>\n",
        esc(&per_shape.join("; "))
    )
}

/// Where the tactile check flagged the stream, as a paragraph (empty when nowhere).
fn flagged_html(metrics: &EvalMetrics) -> String {
    let parts = crate::commands::eval::flagged_streams(metrics);
    match parts.is_empty() {
        true => String::new(),
        false => format!(
            "<p>Tactile stream flagged as disagreeing with the physics (down-weighted), \
             sequences: {}</p>\n",
            esc(&parts.join("; "))
        ),
    }
}
