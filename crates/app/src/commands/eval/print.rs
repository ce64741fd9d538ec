//! The run's tables and notes as the terminal shows them.

use super::*;
use touchtrack_track::eval::{ClassSource, Mode};

/// Prints the calibration of the model's σ per shape.
pub(crate) fn print_calibration(metrics: &EvalMetrics) {
    if metrics.tactile_calibration.is_empty() {
        return;
    }
    println!(
        "tactile σ calibration on the {} pairs ([tx, ty, θ]; Gaussian: 68.3 / 95.4 per component, 19.9 / 73.9 in 3-D)",
        metrics.split
    );
    let pct = |v: &[f64]| {
        v.iter()
            .map(|x| format!("{:.1}", 100.0 * x))
            .collect::<Vec<_>>()
            .join(" ")
    };
    for (shape, c) in &metrics.tactile_calibration {
        println!(
            "{shape:<18} pairs {:>6}  within 1σ {:<16} within 2σ {:<16} 3-D ellipsoids {:<10} NLL {:>7.2}  median σ {:.2} mm {:.2} mm {:.2}°",
            c.pairs,
            pct(&c.within_1sigma),
            pct(&c.within_2sigma),
            pct(&c.within_ellipsoid),
            c.nll,
            1e3 * c.median_sigma[0],
            1e3 * c.median_sigma[1],
            c.median_sigma[2].to_degrees()
        );
    }
    // +y of the sensor runs along a flat edge it presses on: sliding there leaves the image
    // unchanged, so the learnt σ along the edge should dwarf the σ across it.
    if let Some(c) = metrics.tactile_calibration.get("class:rect-edges") {
        println!(
            "rect edges: median σ along the edge (ty) / across it (tx) = {:.1}",
            c.median_sigma[1] / c.median_sigma[0]
        );
    }
}

/// Prints the table of an evaluation's metrics.
pub fn print_table(metrics: &EvalMetrics) {
    println!(
        "{:<6} {:<11} {:>4} {:>16} {:>16} {:>14} {:>12} {:>12}",
        "shape",
        "mode",
        "seqs",
        "trans mm (IQR)",
        "axis mm",
        "rot deg (IQR)",
        "causal mm",
        "causal deg"
    );
    let summary = &metrics.summary;
    for (shape, modes) in &summary.shapes {
        for m in Mode::ALL {
            let Some(s) = modes.get(m.name()) else {
                continue;
            };
            println!(
                "{:<6} {:<11} {:>4} {:>6.2} ({:>4.1}-{:>4.1}) {:>16.2} {:>5.2} ({:.1}-{:.1}) {:>12.2} {:>12.2}",
                shape,
                m.name(),
                s.sequences,
                s.rmse_trans_mm_median,
                s.rmse_trans_mm_iqr[0],
                s.rmse_trans_mm_iqr[1],
                s.rmse_trans_axis_mm_median,
                s.rmse_rot_deg_median,
                s.rmse_rot_deg_iqr[0],
                s.rmse_rot_deg_iqr[1],
                s.causal_trans_mm_median,
                s.causal_rot_deg_median,
            );
        }
    }
    let alone = if metrics.frame_timing.is_some() {
        "; one thread alone: the 'update' stage below"
    } else {
        ""
    };
    println!(
        "solver time per step, all modes (run in parallel where there are threads): median {:.3} ms, p99 {:.3} ms, max {:.3} ms over {} updates (in contact: median {:.3} ms, p99 {:.3} ms{alone})",
        summary.runtime_ms_median,
        summary.runtime_ms_p99,
        summary.runtime_ms_max,
        summary.updates,
        summary.runtime_ms_contact_median,
        summary.runtime_ms_contact_p99,
    );
    if let Some(f) = &metrics.frame_timing {
        println!(
            "per frame, image to pose (learnt, one thread): median {:.2} ms, p99 {:.2} ms, max {:.2} ms over {} frames; in contact median {:.2} ms, p99 {:.2} ms, max {:.2} ms ({} frames)",
            f.frame_ms_median, f.frame_ms_p99, f.frame_ms_max, f.timed_frames,
            f.frame_ms_contact_median, f.frame_ms_contact_p99, f.frame_ms_contact_max, f.timed_contact_frames,
        );
        let stages: Vec<String> = f
            .stages_ms_contact
            .iter()
            .map(|(k, [m, p])| format!("{k} {m:.3}/{p:.3}"))
            .collect();
        println!(
            "  in contact by stage, median/p99 ms: {}",
            stages.join(", ")
        );
    }
    print_perception(metrics);
    let flagged = flagged_streams(metrics);
    if !flagged.is_empty() {
        println!(
            "tactile stream flagged as disagreeing with the physics (down-weighted) in: {}",
            flagged.join(", ")
        );
    }
    print_calibration(metrics);
}

/// How perception compares with the labels, a phrase per shape.
pub fn perception_checks_text(metrics: &EvalMetrics) -> Vec<String> {
    metrics
        .perception_check
        .iter()
        .map(|(k, c)| {
            let class = match c.class_frames {
                0 => String::new(),
                n => format!(
                    "class right on {:.1}% of {n} frames, ",
                    100.0 * c.class_agreement
                ),
            };
            let contact = 100.0 * c.contact_disagreement;
            format!("{k}: {class}detected contact differs on {contact:.1}%")
        })
        .collect()
}

/// Prints how perception compares with the labels, per shape.
pub(crate) fn print_perception(metrics: &EvalMetrics) {
    let checks = perception_checks_text(metrics);
    if !checks.is_empty() {
        let source = match metrics.class_source {
            ClassSource::Image => "class from the image",
            ClassSource::Labels => "class from the labels",
        };
        println!(
            "perception against the labels ({source}; labels only score): {}",
            checks.join("; ")
        );
    }
}

/// Where the tactile check flagged the stream: `shape mode n/m (k steps each)` per shape and
/// mode with a flagged sequence.
pub fn flagged_streams(metrics: &EvalMetrics) -> Vec<String> {
    let mut out = Vec::new();
    for (shape, modes) in &metrics.summary.shapes {
        for (mode, s) in modes
            .iter()
            .filter(|(_, s)| s.tactile_flagged_sequences > 0)
        {
            out.push(format!(
                "{shape} {mode} {}/{} ({:.0} steps each)",
                s.tactile_flagged_sequences, s.sequences, s.tactile_flagged_steps_mean
            ));
        }
    }
    out
}
