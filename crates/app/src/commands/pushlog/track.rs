//! `track-log`: every log tracked that can be, each failure reported with its error.

use super::*;
use crate::commands::{prepare_output, progress_bar, write_dir};
use anyhow::{bail, Context, Result};
use std::path::{Path, PathBuf};
use touchtrack_data::{read_push_log, PushLog};
use touchtrack_track::pushlog::{summarise, track_log, LogRun, LogTrackOptions};

/// One log of a batch: tracked, or the reason it could not be.
pub(crate) struct LogOutcome {
    pub(crate) file: PathBuf,
    pub(crate) name: String,
    pub(crate) warnings: Vec<String>,
    pub(crate) result: std::result::Result<(PushLog, LogTrackOptions, LogRun), String>,
}

/// Reads one log: JSON (MIT Push or push log), or an MCAP recording or ROS bag by `topics`;
/// what the recording reader assumed goes to `warnings`.
pub fn read_log(
    file: &Path,
    topics: &touchtrack_ros::pushlog::Topics,
    warnings: &mut Vec<String>,
) -> Result<PushLog> {
    if file.extension().is_none_or(|x| x != "mcap" && x != "bag") {
        return Ok(read_push_log(file)?);
    }
    let read = touchtrack_ros::pushlog::read_push_log(file, topics)?;
    warnings.extend(read.notes);
    Ok(read.log)
}

/// The key of an object in a rig calibration's markers: its description as JSON.
pub fn object_key(log: &PushLog, flags: &ObjectFlags) -> Result<String> {
    let spec = match (flags.spec()?, &log.object) {
        (Some(s), _) => s,
        (None, Some(s)) => s.clone(),
        (None, None) => bail!("{}: no object given", log.path.display()),
    };
    Ok(serde_json::to_string(&spec)?)
}

/// Reads a rig calibration (`touchtrack calibrate`'s output).
pub fn read_calibration(path: &Path) -> Result<touchtrack_track::rig::RigCalibration> {
    serde_json::from_slice(
        &std::fs::read(path).with_context(|| format!("reading {}", path.display()))?,
    )
    .with_context(|| {
        format!(
            "{}: not a rig calibration (from `touchtrack calibrate`)",
            path.display()
        )
    })
}

/// `log` brought into the robot's frame and onto its clock by the calibration `calib` (read
/// from `path`); an object the calibration has no marker offset for is a warning.
fn calibrated(
    log: PushLog,
    (path, calib): (&Path, &touchtrack_track::rig::RigCalibration),
    object: &ObjectFlags,
    warnings: &mut Vec<String>,
) -> Result<PushLog> {
    let key = object_key(&log, object)?;
    if !calib.markers.contains_key(&key) {
        warnings.push(format!(
            "{}: {} has no marker offset for this object: the frame and clock are applied, the marker taken as the object's origin",
            log.path.display(),
            path.display()
        ));
    }
    Ok(calib.apply(&log, &key))
}

/// `log` (read from `file`) made ready to track, as `track-log` and `fit --logs` both do:
/// its object and probe resolved, the calibration `calib` applied, the setup checked (its
/// warnings added to `warnings`).
pub fn ready_log(
    log: PushLog,
    file: &Path,
    object: &ObjectFlags,
    calib: Option<(&Path, &touchtrack_track::rig::RigCalibration)>,
    warnings: &mut Vec<String>,
) -> Result<(PushLog, touchtrack_geometry::ObjectOutline, f64)> {
    let (outline, radius) = object.resolve(&log)?;
    let log = match calib {
        Some(c) => calibrated(log, c, object, warnings)?,
        None => log,
    };
    let found = touchtrack_data::check_setup(&log, &outline, radius)
        .map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))?;
    warnings.extend(found);
    Ok((log, outline, radius))
}

/// Reads, checks and tracks one log; its setup warnings are collected in `warnings`.
pub(crate) fn track_one(
    args: &TrackLogArgs,
    topics: &touchtrack_ros::pushlog::Topics,
    file: &Path,
    warnings: &mut Vec<String>,
) -> Result<(PushLog, LogTrackOptions, LogRun)> {
    let log = read_log(file, topics, warnings)?;
    if let Some(p) = &args.estimator.params {
        let theta = touchtrack_data::TrackerParamsFile::read(p)?;
        if let (Some(c), None) = (&theta.data.calibration, &args.calib) {
            warnings.push(format!(
                "θ ({}) was fitted on logs calibrated by {c}, this one is tracked without --calib",
                p.display()
            ));
        }
        if !args.estimator.allow_overlap && theta.saw_log(&log) {
            bail!(
                "{}: θ ({}) was fitted or validated on this log: track another, or pass --allow-overlap",
                file.display(),
                p.display()
            );
        }
    }
    let calib = match &args.calib {
        Some(path) => Some((path.as_path(), read_calibration(path)?)),
        None => None,
    };
    let calib = calib.as_ref().map(|(p, c)| (*p, c));
    let (log, outline, radius) = ready_log(log, file, &args.object, calib, warnings)?;
    let opts = args.options(outline, radius)?;
    let run = track_log(&log, &opts)?;
    Ok((log, opts, run))
}

/// Exit status of a batch in which some logs failed (0: all tracked; none tracked is an
/// error, status 1).
pub const SOME_FAILED: i32 = 2;

/// What a `track-log` batch gave (written to `--out`): `--json`'s summary, the table, and how
/// many logs could not be tracked.
pub struct TrackLogBatch {
    /// `summary.json`'s contents: `n_scored`, `n_failed`, one entry per log, the summary.
    pub json: serde_json::Value,
    /// The table `track-log` prints.
    pub table: String,
    /// Logs that could not be tracked (each entry of `json` says why).
    pub n_failed: usize,
}

/// Runs `track-log`: every log it can, each failure reported beside the others. Returns the
/// exit status.
pub fn run_track_log(args: &TrackLogArgs) -> Result<i32> {
    let batch = track_logs(args)?;
    // With --json, stdout is the JSON alone and the table goes to stderr.
    if args.json {
        eprint!("{}", batch.table);
        println!("{}", serde_json::to_string_pretty(&batch.json)?);
    } else {
        print!("{}", batch.table);
    }
    eprintln!("wrote {}", args.out.display());
    Ok(if batch.n_failed > 0 { SOME_FAILED } else { 0 })
}

/// Tracks every log of `args` it can and writes `--out`; an error only when none could be
/// tracked (or the flags or the output are wrong).
pub fn track_logs(args: &TrackLogArgs) -> Result<TrackLogBatch> {
    // Flags are checked once, before any log is read.
    args.object.spec()?;
    let files = log_files(&args.logs)?;
    let mut inputs: Vec<&Path> = files.iter().map(|p| p.as_path()).collect();
    inputs.extend(args.logs.iter().map(|p| p.as_path()));
    let overwrite = prepare_output(&args.out, args.force, &inputs)?;
    let stems: Vec<String> = files
        .iter()
        .map(|f| {
            f.file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default()
        })
        .collect();
    // A log called `summary.json.json` must not take the summary's name.
    let names = touchtrack_io::unique_output_names(&stems, false, &[""], &["summary.json"]);
    let topics = args.recording.resolve()?;
    let bar = progress_bar(files.len() as u64, "track-log", args.quiet)?;
    let mut outcomes = Vec::with_capacity(files.len());
    for (file, name) in files.iter().zip(names) {
        bar.set_message(file.display().to_string());
        let mut warnings = Vec::new();
        let result =
            track_one(args, &topics, file, &mut warnings).map_err(|e| crate::error_message(&e));
        bar.suspend(|| {
            for w in &warnings {
                eprintln!("warning: {}: {w}", file.display());
            }
            if let Err(e) = &result {
                eprintln!("error: {e}");
            }
        });
        outcomes.push(LogOutcome {
            file: file.clone(),
            name,
            warnings,
            result,
        });
        bar.inc(1);
    }
    bar.finish_and_clear();
    let runs: Vec<LogRun> = outcomes
        .iter()
        .filter_map(|o| o.result.as_ref().ok())
        .map(|r| r.2.clone())
        .collect();
    if runs.is_empty() {
        bail!(
            "none of the {} logs could be tracked (each error is above); nothing written",
            outcomes.len()
        );
    }
    let n_failed = outcomes.len() - runs.len();
    let summary = summarise(&runs);
    write_dir(&args.out, overwrite, |dir| {
        write_outcomes(dir, &outcomes, &summary, args.mcap)
    })?;
    Ok(TrackLogBatch {
        json: serde_json::to_value(batch_json(&outcomes, &summary))?,
        table: summary_text(&outcomes, &summary),
        n_failed,
    })
}
