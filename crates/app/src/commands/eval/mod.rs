//! `touchtrack track` and `touchtrack eval`: tracking modes on simulated sequences, metrics,
//! and the report.

mod estimate_file;
mod metrics;
mod options;
mod print;
mod run;
mod selection;

pub use estimate_file::{EstimateFile, EstimateIndex, EstimateStep};
pub use metrics::*;
pub use options::*;
pub use print::*;
pub use run::*;
pub use selection::*;

use crate::commands::report;
use anyhow::Result;
use std::path::Path;
use touchtrack_data::Recording;
use touchtrack_track::eval::{Mode, SequenceRun};
use touchtrack_track::DEFAULT_TACTILE_WINDOW;

/// Runs `touchtrack track`.
pub fn run_track(args: &TrackArgs) -> Result<i32> {
    let mode = [Mode::from(args.mode)];
    args.run.validate()?;
    let overwrite = args.run.prepare_output(&args.out)?;
    let (runs, selection) = run_modes(&args.run, &mode)?;
    let metrics = metrics_json(&runs, &selection, &args.run);
    // One file per recording, named by its path in the dataset (ids are unique there; the
    // names are made safe and distinct again, so no two estimates can share a file).
    let ids: Vec<String> = runs.iter().map(|r| r.id.clone()).collect();
    let files: Vec<String> =
        touchtrack_io::unique_output_names(&ids, true, &[".json", ".mcap"], &["summary.json"])
            .into_iter()
            .map(|n| format!("{n}.json"))
            .collect();
    crate::commands::write_dir(&args.out, overwrite, |dir| {
        for (r, file) in runs.iter().zip(&files) {
            let doc = EstimateFile::of(r);
            let path = dir.join(file);
            if let Some(parent) = path.parent() {
                std::fs::create_dir_all(parent)?;
            }
            std::fs::write(&path, serde_json::to_string_pretty(&doc)?)?;
            if args.mcap {
                write_sequence_mcap(&path.with_extension("mcap"), &[r], &selection.recordings)?;
            }
        }
        let mut summary = metrics.to_json();
        let estimates: Vec<EstimateIndex> = runs
            .iter()
            .zip(&files)
            .map(|(r, f)| EstimateIndex { id: &r.id, file: f })
            .collect();
        summary["estimates"] = serde_json::to_value(estimates)?;
        std::fs::write(
            dir.join("summary.json"),
            serde_json::to_string_pretty(&summary)?,
        )?;
        Ok(())
    })?;
    if args.run.json {
        println!("{}", serde_json::to_string_pretty(&metrics.to_json())?);
    } else {
        print_table(&metrics);
        println!("estimates → {}", args.out.display());
    }
    Ok(exit_status(&metrics))
}

/// One recording's runs (one per mode; a single run's channels unprefixed) for viewers
/// (`touchtrack_ros::viewer`), its tactile images from its recording.
fn write_sequence_mcap(path: &Path, runs: &[&SequenceRun], recordings: &[Recording]) -> Result<()> {
    let Some(first) = runs.first() else {
        return Ok(());
    };
    let rec = recordings.iter().find(|x| x.id == first.id);
    let rate = rec.map_or(30.0, |x| x.rate_hz);
    let times: Vec<f64> = (0..first.truth.len()).map(|t| t as f64 / rate).collect();
    let truth: Vec<Option<touchtrack_geometry::Pose2>> =
        first.truth.iter().copied().map(Some).collect();
    let single = runs.len() == 1;
    touchtrack_ros::viewer::write_tracked(
        path,
        &touchtrack_ros::viewer::TrackedLog {
            times: &times,
            estimates: runs
                .iter()
                .map(|r| touchtrack_ros::viewer::Estimate {
                    name: if single { "" } else { r.mode.name() },
                    smoothed: &r.estimate,
                    smoothed_covariance: &r.smoothed_covariance,
                    causal: &r.causal,
                })
                .collect(),
            truth: &truth,
            probe: &first.sensor,
            contact: &first.contact,
            images: rec.map_or(&[][..], |x| &x.images[..]),
        },
    )?;
    Ok(())
}

/// 0 when every recording was scored, 2 when some could not be tracked (they are listed in
/// `failed`; all failing is an error, status 1).
pub fn exit_status(metrics: &EvalMetrics) -> i32 {
    if metrics.n_failed > 0 {
        eprintln!(
            "{} of {} recordings could not be tracked (listed under \"failed\"); the figures \
             are over the other {}",
            metrics.n_failed,
            metrics.n_failed + metrics.n_scored,
            metrics.n_scored
        );
        crate::commands::pushlog::SOME_FAILED
    } else {
        0
    }
}

/// Evaluates and writes the report; returns the metrics.
pub fn evaluate(args: &EvalArgs, quiet: bool) -> Result<EvalMetrics> {
    let modes = match modes_of(&args.modes) {
        m if !m.is_empty() => m,
        _ if args.run.model.is_some() => Mode::ALL.to_vec(),
        _ => vec![Mode::NoTactile, Mode::Oracle],
    };
    args.run.validate()?;
    let overwrite = args.run.prepare_output(&args.out)?;
    let opts = RunOptions {
        json: quiet,
        ..args.run.clone()
    };
    let (runs, selection) = run_modes(&opts, &modes)?;
    let metrics = metrics_json(&runs, &selection, &args.run);
    let mcaps = |dir: &Path| -> Result<()> {
        if !args.mcap {
            return Ok(());
        }
        let ids: Vec<String> = selection.recordings.iter().map(|r| r.id.clone()).collect();
        // Flat names, safe and distinct (ids are paths in the dataset).
        let names = touchtrack_io::unique_names(&ids, false);
        std::fs::create_dir_all(dir.join("mcap"))?;
        for (id, name) in ids.iter().zip(&names) {
            let of_it: Vec<&SequenceRun> = runs.iter().filter(|r| &r.id == id).collect();
            let file = dir.join("mcap").join(format!("{name}.mcap"));
            write_sequence_mcap(&file, &of_it, &selection.recordings)?;
        }
        Ok(())
    };
    report::write_report(&args.out, overwrite, &runs, &metrics, &mcaps)?;
    Ok(metrics)
}

/// Runs `touchtrack eval`; returns the exit status ([`exit_status`]).
pub fn run_eval(args: &EvalArgs) -> Result<i32> {
    let metrics = evaluate(args, args.run.json)?;
    if args.run.json {
        println!("{}", serde_json::to_string_pretty(&metrics.to_json())?);
    } else {
        print_table(&metrics);
        println!("report → {}", args.out.join("report.html").display());
    }
    Ok(exit_status(&metrics))
}
