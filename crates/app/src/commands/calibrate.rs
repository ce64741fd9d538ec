//! `touchtrack calibrate`: the rig's motion-capture frame, clock offset and marker offsets
//! from the contacts of a session's push logs (`touchtrack_track::rig`).

use crate::commands::pushlog::{log_files, object_key, read_log, ObjectFlags, RecordingFlags};
use anyhow::{Context, Result};
use clap::Args;
use std::path::PathBuf;
use touchtrack_track::rig::{calibrate, CalibrationLog};

/// Arguments of `touchtrack calibrate`.
#[derive(Args, Debug)]
pub struct CalibrateArgs {
    /// The session's logs (JSON or MCAP), or folders of them: the frame and clock offset are
    /// shared, the marker offset is per object.
    #[arg(required = true)]
    pub logs: Vec<PathBuf>,
    /// The calibration file to write (JSON; `--calib` of `track-log`).
    #[arg(long)]
    pub out: PathBuf,
    /// Replace an existing --out.
    #[arg(long)]
    pub force: bool,
    /// The object and probe (for logs that do not say).
    #[command(flatten)]
    pub object: ObjectFlags,
    /// Which streams of MCAP recordings and bags to read (as for `track-log`).
    #[command(flatten)]
    pub recording: RecordingFlags,
    /// Print the result as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Runs `touchtrack calibrate`.
pub fn run(args: &CalibrateArgs) -> Result<()> {
    args.object.spec()?;
    let files = log_files(&args.logs)?;
    let mut inputs: Vec<&std::path::Path> = files.iter().map(PathBuf::as_path).collect();
    inputs.extend(args.logs.iter().map(PathBuf::as_path));
    touchtrack_io::check_outside_inputs(&args.out, &inputs)?;
    let overwrite = touchtrack_io::Overwrite::from_force(args.force);
    touchtrack_io::check_target(&args.out, overwrite)?;
    let topics = args.recording.resolve()?;
    let mut warnings = Vec::new();
    let mut logs = Vec::new();
    for f in &files {
        let log = read_log(f, &topics, &mut warnings)?;
        let (outline, radius) = args.object.resolve(&log)?;
        let key = object_key(&log, &args.object)?;
        logs.push((log, outline, radius, key));
    }
    let inputs: Vec<CalibrationLog> = logs
        .iter()
        .map(|(log, outline, radius, key)| CalibrationLog {
            log,
            outline,
            object: key.clone(),
            probe_radius: *radius,
        })
        .collect();
    let fit = calibrate(&inputs).context("calibrating from the logs' contacts")?;
    let doc = CalibrationFile {
        format: CALIBRATION_FORMAT,
        calibration: &fit.calibration,
        sigma: &fit.sigma,
        samples: fit.samples,
        residual_mm: BeforeAfter::of(fit.residual_mm),
        median_abs_residual_mm: BeforeAfter::of(fit.median_abs_residual_mm),
        iterations: fit.iterations,
        logs: &files,
        warnings: &warnings,
    };
    touchtrack_io::write_file(
        &args.out,
        serde_json::to_string_pretty(&doc)?.as_bytes(),
        overwrite,
    )
    .with_context(|| format!("writing {}", args.out.display()))?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&doc)?);
    } else {
        let c = &fit.calibration;
        println!(
            "motion-capture frame in the robot's: x {:.3} mm, y {:.3} mm, θ {:.4}° (σ {:.3} mm, {:.3} mm, {:.4}°)",
            c.frame[0] * 1e3, c.frame[1] * 1e3, c.frame[2].to_degrees(),
            fit.sigma["frame x"] * 1e3, fit.sigma["frame y"] * 1e3, fit.sigma["frame θ"].to_degrees()
        );
        println!(
            "robot clock late by {:.2} ms (σ {:.2} ms)",
            c.time_offset_s * 1e3,
            fit.sigma["time offset"] * 1e3
        );
        for (o, m) in &c.markers {
            println!(
                "marker offset of {o}: x {:.3} mm, y {:.3} mm",
                m[0] * 1e3,
                m[1] * 1e3
            );
        }
        println!(
            "probe-to-outline residual over {} contact samples: RMS {:.3} → {:.3} mm, median |r| {:.3} → {:.3} mm; → {}",
            fit.samples, fit.residual_mm[0], fit.residual_mm[1],
            fit.median_abs_residual_mm[0], fit.median_abs_residual_mm[1], args.out.display()
        );
    }
    Ok(())
}

/// The format tag of `calibrate --out`.
pub const CALIBRATION_FORMAT: &str = "touchtrack-rig-calibration/1";

/// `calibrate --out`: the rig calibration (read back by `--calib` as a
/// [`touchtrack_track::rig::RigCalibration`]: `frame`, `time_offset_s`, `markers`) and how it
/// was fitted.
#[derive(serde::Serialize)]
pub struct CalibrationFile<'a> {
    /// [`CALIBRATION_FORMAT`].
    pub format: &'static str,
    /// The calibration: `frame`, `time_offset_s`, `markers`.
    #[serde(flatten)]
    pub calibration: &'a touchtrack_track::rig::RigCalibration,
    /// Posterior σ of each parameter.
    pub sigma: &'a std::collections::BTreeMap<String, f64>,
    /// Contact samples used.
    pub samples: usize,
    /// RMS residual before and after (mm).
    pub residual_mm: BeforeAfter,
    /// Median |residual| before and after (mm).
    pub median_abs_residual_mm: BeforeAfter,
    /// Levenberg–Marquardt iterations.
    pub iterations: usize,
    /// The logs it was fitted on.
    pub logs: &'a [std::path::PathBuf],
    /// What reading them assumed.
    pub warnings: &'a [String],
}

/// A figure before and after calibration.
#[derive(serde::Serialize)]
pub struct BeforeAfter {
    /// Without the calibration.
    pub before: f64,
    /// With it.
    pub after: f64,
}

impl BeforeAfter {
    fn of([before, after]: [f64; 2]) -> Self {
        BeforeAfter { before, after }
    }
}
