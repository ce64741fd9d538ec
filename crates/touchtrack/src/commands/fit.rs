//! `touchtrack fit`: learns the tracker's weights θ (`tracker.json`) on recordings with
//! ground truth, by [`touchtrack_track::params::pattern_search`] with the tracker in the loop.

use crate::commands::eval::{prepare, GelPhysics, Prepared, RunOptions};
use crate::commands::pushlog::{log_files, LogEstimatorFlags, ObjectFlags};
use crate::commands::{args_with, progress_bar};
use anyhow::{bail, Context, Result};
use clap::Args;
use rayon::prelude::*;
use std::path::{Path, PathBuf};
use std::time::Instant;
use touchtrack_data::tracker_params::{
    log_fingerprint, recording_fingerprints, FitData, TRACKER_PARAMS_FORMAT, TRACKER_PARAMS_VERSION,
};
use touchtrack_data::{read_push_log, Param, PushLog, TrackerParams, TrackerParamsFile};
use touchtrack_track::eval::Mode;
use touchtrack_track::params::{
    log_loss, pattern_search, sequence_loss, FitObjective, SearchOutcome, SearchSettings,
};
use touchtrack_track::pushlog::{track_log, LogTrackOptions};

/// Arguments of `touchtrack fit`.
#[derive(Args, Debug)]
pub struct FitArgs {
    /// A gel dataset: its train split fits the physics and geometry weights (no tactile
    /// factors), its validation split selects and stops; with `--model`, the tactile
    /// temperature is cross-fitted on the two halves of the validation split.
    #[arg(long, conflicts_with = "logs", required_unless_present = "logs")]
    pub data: Option<PathBuf>,
    /// The tactile model whose temperature to fit (gel datasets).
    #[arg(long, requires = "data")]
    pub model: Option<PathBuf>,
    /// The gel pusher's contact physics the fitted tracker will run with.
    #[arg(long, value_enum, default_value = "sticking")]
    pub gel_physics: GelPhysics,
    /// At most this many recordings per shape and split (0 = all).
    #[arg(long, default_value_t = 0)]
    pub max_sequences: usize,
    /// Push logs with motion capture (files or folders): the last ⌈n/4⌉ in command-line
    /// order validate, unless `--validation` names the validation logs.
    #[arg(long, num_args = 1..)]
    pub logs: Vec<PathBuf>,
    /// Validation push logs.
    #[arg(long, num_args = 1.., requires = "logs")]
    pub validation: Vec<PathBuf>,
    /// The objects of the logs and the probe.
    #[command(flatten)]
    pub object: ObjectFlags,
    /// The estimator on the logs (θ multiplies its σ's, c² and μ).
    #[command(flatten)]
    pub estimator: LogEstimatorFlags,
    /// What the search minimises.
    #[arg(long, value_enum, default_value = "log-rmse")]
    pub objective: ObjectiveChoice,
    /// Most search rounds.
    #[arg(long, default_value_t = SearchSettings::default().max_rounds)]
    pub max_rounds: usize,
    /// Where to write θ (`tracker.json`).
    #[arg(long)]
    pub out: PathBuf,
    /// Replace an existing `--out`.
    #[arg(long)]
    pub force: bool,
    /// Print the file as JSON instead of the table.
    #[arg(long)]
    pub json: bool,
}

/// `--objective`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ObjectiveChoice {
    /// Mean ln(translation RMSE) + ln(rotation RMSE) of the smoothed trajectories.
    LogRmse,
    /// Mean negative log-likelihood of the truth under the smoothed marginals (gel only).
    Nll,
}

impl ObjectiveChoice {
    fn objective(self) -> FitObjective {
        match self {
            ObjectiveChoice::LogRmse => FitObjective::LogRmse,
            ObjectiveChoice::Nll => FitObjective::Nll,
        }
    }
}

/// Runs `fit`.
pub fn run(args: &FitArgs) -> Result<()> {
    let file = fit(args)?;
    if args.json {
        println!("{}", file.to_json());
    } else {
        print_table(&file, &args.out);
    }
    Ok(())
}

/// Fits θ as `args` say and writes `args.out`; the file written.
pub fn fit(args: &FitArgs) -> Result<TrackerParamsFile> {
    let mut inputs: Vec<&Path> = args.logs.iter().map(PathBuf::as_path).collect();
    inputs.extend(args.validation.iter().map(PathBuf::as_path));
    inputs.extend(args.data.as_deref());
    inputs.extend(args.model.as_deref());
    touchtrack_io::check_outside_inputs(&args.out, &inputs)?;
    let overwrite = touchtrack_io::Overwrite::from_force(args.force);
    touchtrack_io::check_target(&args.out, overwrite)?;
    if args.estimator.params.is_some() {
        bail!("fit starts from the defaults: --params is for the trackers, not for fit");
    }
    let start = Instant::now();
    let settings = SearchSettings {
        max_rounds: args.max_rounds,
        ..Default::default()
    };
    let mut file = match &args.data {
        Some(data) => fit_gel(args, data, &settings)?,
        None => fit_logs(args, &settings)?,
    };
    file.seconds = start.elapsed().as_secs_f64();
    touchtrack_io::write_file(&args.out, file.to_json().as_bytes(), overwrite)
        .with_context(|| format!("writing {}", args.out.display()))?;
    Ok(file)
}

/// Options of `eval` on `split` of the gel dataset, every other flag at its default.
fn gel_options(args: &FitArgs, data: &Path, split: &str) -> Result<RunOptions> {
    let mut argv: Vec<String> = vec![
        "--data".into(),
        data.display().to_string(),
        "--split".into(),
        split.into(),
        "--max-sequences".into(),
        args.max_sequences.to_string(),
        "--json".into(),
        // The network never trained on the validation split; its σ was calibrated there,
        // which θ's temperature multiplies (the cross-fitting).
        "--allow-overlap".into(),
    ];
    if args.gel_physics == GelPhysics::Sliding {
        argv.extend(["--physics".into(), "sliding".into()]);
    }
    if let Some(m) = &args.model {
        argv.extend(["--model".into(), m.display().to_string()]);
    }
    args_with::<RunOptions>(argv)
}

/// The loss of `prepared`'s recordings (those in `subset`, or all) in `mode` with θ.
fn gel_loss(
    prepared: &Prepared,
    mode: Mode,
    subset: Option<&[usize]>,
    objective: FitObjective,
    theta: &TrackerParams,
    pb: &indicatif::ProgressBar,
) -> f64 {
    let runs: Vec<_> = prepared
        .track(&[mode], theta, &indicatif::ProgressBar::hidden())
        .into_iter()
        .filter(|(i, _)| subset.is_none_or(|s| s.contains(i)))
        .map(|(_, r)| r.ok())
        .collect();
    pb.inc(1);
    match runs.into_iter().collect::<Option<Vec<_>>>() {
        Some(runs) if !runs.is_empty() => sequence_loss(&runs, objective),
        _ => f64::INFINITY,
    }
}

fn fit_gel(args: &FitArgs, data: &Path, settings: &SearchSettings) -> Result<TrackerParamsFile> {
    let objective = args.objective.objective();
    let mut modes = vec![Mode::NoTactile];
    if args.model.is_some() {
        modes.push(Mode::Learnt);
    }
    let train = prepare(&gel_options(args, data, "train")?, &[Mode::NoTactile])?;
    let validation = prepare(&gel_options(args, data, "validation")?, &modes)?;
    let pb = progress_bar(0, "fit", args.json)?;
    pb.set_message("physics and geometry");
    // 1. Physics and geometry on the train split, without tactile factors.
    let mut active = vec![
        Param::QuasiStaticX,
        Param::QuasiStaticY,
        Param::QuasiStaticTheta,
        Param::Sdf,
        Param::LimitSurface,
    ];
    if args.gel_physics == GelPhysics::Sliding {
        active.push(Param::Friction);
    }
    pb.set_length((settings.max_rounds * active.len() * 2 + 2) as u64);
    let no_tactile = |p: &Prepared, theta: &TrackerParams| {
        Ok::<f64, anyhow::Error>(gel_loss(p, Mode::NoTactile, None, objective, theta, &pb))
    };
    let physics = pattern_search(
        &TrackerParams::default(),
        &active,
        settings,
        &mut |t| no_tactile(&train, t),
        &mut |t| no_tactile(&validation, t),
    )?;
    let mut theta = physics.best.clone();
    let mut rounds = physics.rounds.clone();
    let mut method = format!(
        "compass search in log space, the tracker in the loop; loss: {}. Physics and \
         geometry ({}) on the train split without tactile factors, selected on the validation \
         split",
        objective.describe(),
        names(&active)
    );
    // 2. The tactile temperature, cross-fitted on the halves of the validation split.
    if args.model.is_some() {
        pb.set_message("tactile temperature");
        let n = validation.selection.recordings.len();
        let halves: [Vec<usize>; 2] = [(0..n).step_by(2).collect(), (1..n).step_by(2).collect()];
        let mut temperatures = Vec::new();
        for k in 0..2 {
            let (fit, check) = (&halves[k], &halves[1 - k]);
            if fit.is_empty() || check.is_empty() {
                continue;
            }
            let learnt = |subset: &[usize], t: &TrackerParams| {
                Ok::<f64, anyhow::Error>(gel_loss(
                    &validation,
                    Mode::Learnt,
                    Some(subset),
                    objective,
                    t,
                    &pb,
                ))
            };
            let out: SearchOutcome = pattern_search(
                &theta,
                &[Param::Tactile],
                settings,
                &mut |t| learnt(fit, t),
                &mut |t| learnt(check, t),
            )?;
            temperatures.push(out.best.tactile);
            rounds.extend(out.rounds);
        }
        if !temperatures.is_empty() {
            let ln: f64 =
                temperatures.iter().map(|t| t.ln()).sum::<f64>() / temperatures.len() as f64;
            theta.tactile = ln.exp();
        }
        method.push_str(
            "; the tactile temperature by the same search on each half of the validation split, \
             selected on the other half (learnt mode), their geometric mean",
        );
    }
    // 3. The posterior's scale: the MAP depends (almost) only on the ratios of the object
    //    factors' σ's — the kinematic prior pins the sensor poses — so scaling all of them by
    //    one s leaves the estimate and scales every marginal σ by s. s is chosen on the
    //    validation split so that 68.3% of the standardised errors fall within 1σ.
    let mode = *modes.last().unwrap_or(&Mode::NoTactile);
    if let Some(s) = posterior_scale(&validation, mode, &theta) {
        for v in theta.quasi_static.iter_mut() {
            *v *= s;
        }
        theta.sdf *= s;
        theta.tactile *= s;
        theta.force_direction *= s;
        method.push_str(&format!(
            "; then every object factor's σ × {s:.3}, so that the smoothed poses' 1σ \
             marginals cover 68.3% of the validation split's errors"
        ));
    }
    // 4. The validation score of the defaults and of θ, in the mode the model serves.
    let default_loss = gel_loss(
        &validation,
        mode,
        None,
        objective,
        &TrackerParams::default(),
        &pb,
    );
    let loss = gel_loss(&validation, mode, None, objective, &theta, &pb);
    pb.finish_and_clear();
    let train_refs: Vec<_> = train.selection.recordings.iter().collect();
    let val_refs: Vec<_> = validation.selection.recordings.iter().collect();
    let mut fingerprints = recording_fingerprints(&train_refs);
    fingerprints.extend(recording_fingerprints(&val_refs));
    fingerprints.sort();
    fingerprints.dedup();
    Ok(TrackerParamsFile {
        format: TRACKER_PARAMS_FORMAT.into(),
        version: TRACKER_PARAMS_VERSION,
        params: theta,
        method,
        data: FitData {
            kind: "gel".into(),
            source: vec![data.display().to_string()],
            fitted_on: train_refs.iter().map(|r| r.id.clone()).collect(),
            validated_on: val_refs.iter().map(|r| r.id.clone()).collect(),
            fingerprints,
        },
        default_validation_loss: default_loss,
        validation_loss: loss,
        rounds,
        seconds: 0.0,
    })
}

/// The σ multiplier that makes 68.3% of the validation runs' standardised smoothed errors
/// fall within 1σ (geometric mean over the components x, y, θ).
fn posterior_scale(prepared: &Prepared, mode: Mode, theta: &TrackerParams) -> Option<f64> {
    let runs: Vec<_> = prepared
        .track(&[mode], theta, &indicatif::ProgressBar::hidden())
        .into_iter()
        .filter_map(|(_, r)| r.ok())
        .collect();
    let mut ln = 0.0;
    for c in 0..3 {
        let z: Vec<f64> = runs
            .iter()
            .flat_map(|r| r.smoothed_z.iter().flatten().map(move |z| z[c].abs()))
            .filter(|z| z.is_finite())
            .collect();
        let q = touchtrack_track::eval::quantile(&z, 0.683);
        if !(q.is_finite() && q > 0.0) {
            return None;
        }
        ln += q.ln() / 3.0;
    }
    Some(ln.exp().clamp(1e-2, 1e2))
}

/// One log ready to track.
struct LogJob {
    log: PushLog,
    opts: LogTrackOptions,
}

fn read_logs(args: &FitArgs, files: &[PathBuf]) -> Result<Vec<LogJob>> {
    files
        .iter()
        .map(|f| {
            let log = read_push_log(f)?;
            let (outline, radius) = args.object.resolve(&log)?;
            let opts = args.estimator.options(outline, radius)?;
            Ok(LogJob { log, opts })
        })
        .collect()
}

/// The loss of `jobs` with θ (infinite when one cannot be tracked).
fn logs_loss(jobs: &[LogJob], theta: &TrackerParams, pb: &indicatif::ProgressBar) -> f64 {
    let runs: Option<Vec<_>> = jobs
        .par_iter()
        .map(|j| {
            let mut opts = j.opts.clone();
            opts.params = theta.clone();
            track_log(&j.log, &opts).ok()
        })
        .collect();
    pb.inc(1);
    runs.map_or(f64::INFINITY, |r| log_loss(&r))
}

fn fit_logs(args: &FitArgs, settings: &SearchSettings) -> Result<TrackerParamsFile> {
    if args.objective == ObjectiveChoice::Nll {
        bail!("--objective nll needs gel recordings (--data): push-log runs keep no marginals");
    }
    let files = log_files(&args.logs)?;
    let (fit_files, val_files) = if args.validation.is_empty() {
        if files.len() < 2 {
            bail!("fit --logs needs at least 2 logs (one to fit on, one to validate on)");
        }
        let held = files.len().div_ceil(4);
        let (a, b) = files.split_at(files.len() - held);
        (a.to_vec(), b.to_vec())
    } else {
        (files, log_files(&args.validation)?)
    };
    let fit = read_logs(args, &fit_files)?;
    let validation = read_logs(args, &val_files)?;
    for (jobs, what) in [(&fit, "fit"), (&validation, "validation")] {
        for j in jobs.iter() {
            track_log(&j.log, &j.opts).with_context(|| {
                format!("{} log {} cannot be tracked", what, j.log.path.display())
            })?;
        }
    }
    let mut active = vec![
        Param::QuasiStaticX,
        Param::QuasiStaticY,
        Param::QuasiStaticTheta,
        Param::Sdf,
        Param::LimitSurface,
    ];
    if fit
        .iter()
        .any(|j| j.opts.force_direction_sigma.is_some() && !j.log.wrench.is_empty())
    {
        active.push(Param::ForceDirection);
    }
    if fit[0].opts.contact_model == touchtrack_track::ContactModel::Sliding {
        active.push(Param::Friction);
    }
    let pb = progress_bar(
        (settings.max_rounds * active.len() * 2 + 2) as u64,
        "fit",
        args.json,
    )?;
    let out = pattern_search(
        &TrackerParams::default(),
        &active,
        settings,
        &mut |t| Ok::<f64, anyhow::Error>(logs_loss(&fit, t, &pb)),
        &mut |t| Ok::<f64, anyhow::Error>(logs_loss(&validation, t, &pb)),
    )?;
    pb.finish_and_clear();
    let mut fingerprints: Vec<String> = fit
        .iter()
        .chain(&validation)
        .map(|j| log_fingerprint(&j.log))
        .collect();
    fingerprints.sort();
    fingerprints.dedup();
    let shown = |v: &[PathBuf]| {
        v.iter()
            .map(|p| p.display().to_string())
            .collect::<Vec<_>>()
    };
    Ok(TrackerParamsFile {
        format: TRACKER_PARAMS_FORMAT.into(),
        version: TRACKER_PARAMS_VERSION,
        params: out.best,
        method: format!(
            "compass search in log space, the tracker in the loop; loss: {} ({}), on the fit \
             logs, selected on the validation logs",
            FitObjective::LogRmse.describe(),
            names(&active)
        ),
        data: FitData {
            kind: "push-logs".into(),
            source: shown(&args.logs),
            fitted_on: shown(&fit_files),
            validated_on: shown(&val_files),
            fingerprints,
        },
        default_validation_loss: out.start_validation_loss,
        validation_loss: out.validation_loss,
        rounds: out.rounds,
        seconds: 0.0,
    })
}

fn names(active: &[Param]) -> String {
    active
        .iter()
        .map(|p| p.name())
        .collect::<Vec<_>>()
        .join(", ")
}

/// Prints θ beside the defaults and the validation losses.
pub fn print_table(file: &TrackerParamsFile, out: &Path) {
    println!(
        "θ fitted on {} ({} recordings, {} validating) in {:.0} s:",
        file.data.kind,
        file.data.fitted_on.len(),
        file.data.validated_on.len(),
        file.seconds
    );
    println!("{:<22} {:>8} {:>10}", "parameter", "default", "fitted ×");
    for p in Param::ALL {
        println!("{:<22} {:>8} {:>10.3}", p.name(), "1", file.params.get(p));
    }
    println!(
        "validation loss: default {:.4}, fitted {:.4} ({} rounds moved θ)",
        file.default_validation_loss,
        file.validation_loss,
        file.rounds.len()
    );
    println!("wrote {}", out.display());
}
