//! `touchtrack fit`: learns the tracker's weights θ (`tracker.json`) on recordings with
//! ground truth, by [`touchtrack_track::params::pattern_search`] with the tracker in the loop,
//! the noise σ's by [`touchtrack_track::params::gradient_descent`] on implicit derivatives
//! (`--method implicit`, the default for the log-rmse objective).

use crate::commands::configs::named_flags;
use crate::commands::dataset::{DataOptions, LayoutChoice, ShapeName};
use crate::commands::eval::{prepare, FrictionFit, GelPhysics, Prepared, RunOptions, Split};
use crate::commands::progress_bar;
use crate::commands::pushlog::{
    log_files, read_calibration, read_log, ready_log, LogEstimatorFlags, ObjectFlags, ObjectShape,
    RecordingFlags,
};
use anyhow::{bail, Context, Result};
use clap::Args;
use rayon::prelude::*;
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::time::Instant;
use touchtrack_data::tracker_params::FitRound;
use touchtrack_data::tracker_params::{
    log_fingerprint, recording_fingerprints, FitData, TRACKER_PARAMS_FORMAT, TRACKER_PARAMS_VERSION,
};
use touchtrack_data::{Param, PushLog, TrackerParams, TrackerParamsFile};
use touchtrack_track::eval::{shape_name, Marginals, Mode};
use touchtrack_track::params::{
    descend_then_search, log_loss, pattern_search, sequence_loss, FitObjective, NoiseSensitivity,
    SearchOutcome, SearchSettings,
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
    #[arg(long, value_enum, default_value = "sliding")]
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
    /// The objects of the logs and the probe; `--shape` and `--size` also name the object
    /// of gel recordings read directly (`--data run.mcap`, with `--topics`), as for `eval`.
    #[command(flatten)]
    pub object: ObjectFlags,
    /// Layout of a gel dataset (default: seq when it holds seq/ sequences, else the
    /// paper's), as for `eval`.
    #[arg(long, value_enum)]
    pub layout: Option<LayoutChoice>,
    /// The contact class of every image of a paper-layout gel recording of one class, as for
    /// `eval`.
    #[arg(long, value_parser = ["disc", "rect-edges", "rect-corners", "ellip"])]
    pub contact_class: Option<String>,
    /// Split rule TRAIN:VALIDATION:TEST of a seq-layout gel dataset (per shape, in file
    /// order): `eval` must then be given the same rule.
    #[arg(long, default_value = "2:1:1")]
    pub split_rule: String,
    /// The estimator on the logs (θ multiplies its σ's, c² and μ).
    #[command(flatten)]
    pub estimator: LogEstimatorFlags,
    /// Which streams of MCAP recordings and bags to read (as for `track-log`).
    #[command(flatten)]
    pub recording: RecordingFlags,
    /// A rig calibration (`touchtrack calibrate`) applied to every log before fitting, as
    /// `track-log --calib` applies it before tracking.
    #[arg(long, requires = "logs")]
    pub calib: Option<PathBuf>,
    /// What the search minimises.
    #[arg(long, value_enum, default_value = "log-rmse")]
    pub objective: ObjectiveChoice,
    /// How the physics and geometry σ's are fitted (c² and μ are searched either way).
    #[arg(long, value_enum, default_value = "auto")]
    pub method: FitMethod,
    /// Rescale the reported marginals per component x, y, θ, each by its own scale for 1σ
    /// and 2σ coverage of the errors the posterior scale is chosen on (the validation
    /// split's, and the train split's the network has not seen), after the shape's one scale.
    /// `false` keeps the one scale. On by default: since the gel-contact reading the errors
    /// of x and y and of θ no longer share a scale (a disc's position under-covered while
    /// its heading is over-covered, in sample too), and on two held-out protocols per-
    /// component scales covered as well or better (docs/guide.md, *Per-component scales*).
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    pub recalibrate_marginals: bool,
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
    /// Where the dataset will be once the caller's output is in place (`demo` fits in a
    /// staging folder): the path the file names.
    #[arg(skip)]
    pub final_data: Option<PathBuf>,
}

/// `--method`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum FitMethod {
    /// `implicit` for the log-rmse objective, `search` for nll: `implicit` ended lower on
    /// two of three gel validation splits and on the mean, and on both push-log validation
    /// sets (docs/guide.md, `touchtrack fit`).
    Auto,
    /// Compass search with the tracker in the loop (every parameter tried up and down).
    Search,
    /// Gradient descent on the σ's, the gradient by implicit differentiation of each
    /// recording's converged graph (one tracking pass per step for all σ's; log-rmse only),
    /// then the compass search on c² and μ.
    Implicit,
}

impl FitMethod {
    /// The method `auto` stands for with these arguments.
    fn resolve(self, args: &FitArgs) -> FitMethod {
        match self {
            FitMethod::Auto if args.objective == ObjectiveChoice::LogRmse => FitMethod::Implicit,
            FitMethod::Auto => FitMethod::Search,
            m => m,
        }
    }
}

/// `active` fitted from the defaults by the method `args` names: the compass search on
/// `fit_loss`, or (implicit) the σ's by the descent on `sensitivity` and the constants by
/// the search after it; `validation_loss` selects and stops either.
fn fit_from_defaults(
    args: &FitArgs,
    active: &[Param],
    settings: &SearchSettings,
    sensitivity: &mut dyn FnMut(&TrackerParams) -> Result<NoiseSensitivity>,
    fit_loss: &mut dyn FnMut(&TrackerParams) -> Result<f64>,
    validation_loss: &mut dyn FnMut(&TrackerParams) -> Result<f64>,
) -> Result<SearchOutcome> {
    let start = TrackerParams::default();
    match args.method.resolve(args) {
        FitMethod::Search | FitMethod::Auto => {
            pattern_search(&start, active, settings, fit_loss, validation_loss)
        }
        FitMethod::Implicit => descend_then_search(
            &start,
            active,
            settings,
            sensitivity,
            fit_loss,
            validation_loss,
        ),
    }
}

/// What `tracker.json`'s method says of `--method implicit` (nothing for the search).
fn implicit_note(args: &FitArgs) -> &'static str {
    match args.method.resolve(args) {
        FitMethod::Implicit => {
            " (the σ's by normalised gradient descent, the gradient by implicit differentiation \
             of each recording's converged graph; then c² and μ by the search)"
        }
        FitMethod::Search | FitMethod::Auto => "",
    }
}

/// `--objective`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ObjectiveChoice {
    /// Mean ln(translation RMSE in mm + rotation RMSE in degrees) of the smoothed trajectories.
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
    check_input_flags(args)?;
    if args.method.resolve(args) == FitMethod::Implicit
        && args.objective != ObjectiveChoice::LogRmse
    {
        bail!(
            "--method implicit differentiates the log-rmse objective; --objective nll is fitted \
             by --method search"
        );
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
/// A flag of the other kind of input (gel dataset or push logs) is refused by name, not
/// ignored.
fn check_input_flags(args: &FitArgs) -> Result<()> {
    let gel = [
        (args.model.is_some(), "--model"),
        (args.layout.is_some(), "--layout"),
        (args.contact_class.is_some(), "--contact-class"),
        (
            args.split_rule != touchtrack_data::SplitRule::default().label(),
            "--split-rule",
        ),
    ];
    let logs = [
        (!args.validation.is_empty(), "--validation"),
        (args.calib.is_some(), "--calib"),
        (args.recording.mapping.is_some(), "--mapping"),
        (args.object.vertices.is_some(), "--vertices"),
        (args.object.probe_radius.is_some(), "--probe-radius"),
    ];
    let (wrong, given, wanted) = match args.data {
        Some(_) => {
            let mut wrong = named_flags(&logs);
            // The gel fit tracks as `eval` does: the push-log estimator's flags do not reach it.
            wrong.extend(args.estimator.given());
            (wrong, "a gel dataset (--data)", "push logs (--logs)")
        }
        None => (
            named_flags(&gel),
            "push logs (--logs)",
            "a gel dataset (--data)",
        ),
    };
    match wrong.first() {
        Some(flag) => bail!("{flag} is for {wanted}; this fit is on {given}"),
        None => Ok(()),
    }
}

/// The dataset flags of a gel fit, as `eval` takes them: `--topics`, `--shape` and `--size`
/// name a recording read directly.
fn dataset_options(args: &FitArgs) -> Result<DataOptions> {
    let object_shape = match args.object.shape {
        None => None,
        Some(ObjectShape::Disc) => Some(ShapeName::Disc),
        Some(ObjectShape::Rect) => Some(ShapeName::Rect),
        Some(ObjectShape::Ellip) => Some(ShapeName::Ellip),
        Some(ObjectShape::Polygon) => {
            bail!("gel recordings are of a disc, rect or ellip, not a polygon")
        }
    };
    if object_shape.is_some() != args.object.size.is_some() {
        bail!("--shape and --size go together");
    }
    Ok(DataOptions {
        layout: args.layout,
        object_shape,
        size: args.object.size.clone(),
        contact_class: args.contact_class.clone(),
        split_rule: args.split_rule.clone(),
        topics: args.recording.topics.clone(),
    })
}

fn gel_options(args: &FitArgs, data: &Path, split: Split, with_model: bool) -> Result<RunOptions> {
    Ok(RunOptions {
        dataset: dataset_options(args)?,
        split,
        max_sequences: args.max_sequences,
        json: true,
        // The network never trained on the validation split; its σ was calibrated there,
        // which θ's temperature multiplies (the cross-fitting).
        allow_overlap: true,
        physics: args.gel_physics,
        model: args.model.clone().filter(|_| with_model),
        // The μ that `eval` on the test split will use, on both of the fit's splits.
        friction_fit: FrictionFit::TrainAndValidation,
        ..RunOptions::new(data)
    })
}

/// θ per recording.
type ParamsOf<'a> = &'a (dyn Fn(&touchtrack_data::Recording) -> TrackerParams + Sync);

/// Tracks `prepared`'s recordings in `subset` in `mode`, each with the θ `params` gives it,
/// their marginals scored or not.
fn track_subset(
    prepared: &Prepared,
    mode: Mode,
    subset: &[usize],
    params: ParamsOf,
    marginals: Marginals,
) -> Vec<std::result::Result<touchtrack_track::eval::SequenceRun, String>> {
    prepared
        .track(
            &[mode],
            params,
            Some(subset),
            marginals,
            &indicatif::ProgressBar::hidden(),
        )
        .into_iter()
        .map(|(_, r)| r)
        .collect()
}

/// The loss of each recording in `subset` (infinite where one failed).
fn per_recording_loss(
    prepared: &Prepared,
    mode: Mode,
    subset: &[usize],
    objective: FitObjective,
    params: ParamsOf,
) -> Vec<f64> {
    // Only the NLL reads the marginals.
    let marginals = match objective {
        FitObjective::Nll => Marginals::Score,
        FitObjective::LogRmse => Marginals::Skip,
    };
    track_subset(prepared, mode, subset, params, marginals)
        .into_iter()
        .map(|r| r.map_or(f64::INFINITY, |r| sequence_loss(&[r], objective)))
        .collect()
}

/// The mean loss of the recordings in `subset` (infinite when one failed or none ran).
fn gel_loss(
    prepared: &Prepared,
    mode: Mode,
    subset: &[usize],
    objective: FitObjective,
    params: ParamsOf,
    pb: &indicatif::ProgressBar,
) -> f64 {
    let losses = per_recording_loss(prepared, mode, subset, objective, params);
    pb.inc(1);
    if losses.is_empty() || losses.iter().any(|l| !l.is_finite()) {
        return f64::INFINITY;
    }
    mean(&losses)
}

/// The mean loss and gradient of the recordings' sensitivities: an infinite loss when one
/// failed or none ran, so the descent does not step there (as the search's loss is infinite
/// then too, and θ stays where it started).
fn mean_sensitivity(runs: Vec<std::result::Result<NoiseSensitivity, String>>) -> NoiseSensitivity {
    let n = runs.len() as f64;
    let mut out = NoiseSensitivity {
        loss: if runs.is_empty() { f64::INFINITY } else { 0.0 },
        gradient: [0.0; 6],
    };
    for r in runs {
        let Ok(s) = r else {
            out.loss = f64::INFINITY;
            continue;
        };
        out.loss += s.loss / n;
        for (g, d) in out.gradient.iter_mut().zip(s.gradient) {
            *g += d / n;
        }
    }
    out
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

/// The indices of `prepared`'s recordings of the shape named `shape`.
fn of_shape(prepared: &Prepared, shape: &str) -> Vec<usize> {
    (0..prepared.selection.recordings.len())
        .filter(|&i| shape_name(prepared.selection.recordings[i].shape.kind()) == shape)
        .collect()
}

/// What one shape's fit found.
struct ShapeFit {
    theta: TrackerParams,
    rounds: Vec<FitRound>,
    posterior_scale: Option<f64>,
}

/// Fits θ for one shape: its train recordings `train_idx`, validation `val_idx`; the
/// posterior's scale on the recordings of `coverage` (the validation split's, and the train
/// split's that the network neither trained nor calibrated on).
fn fit_gel_shape(
    args: &FitArgs,
    settings: &SearchSettings,
    (train, train_idx): (&Prepared, &[usize]),
    (validation, val_idx): (&Prepared, &[usize]),
    coverage: &[Pool],
    pb: &indicatif::ProgressBar,
) -> Result<ShapeFit> {
    let objective = args.objective.objective();
    // 1. Physics and geometry on the train split, without tactile factors.
    let mut active = PHYSICS.to_vec();
    if args.gel_physics == GelPhysics::Sliding {
        active.push(Param::Friction);
    }
    let no_tactile = |p: &Prepared, idx: &[usize], t: &TrackerParams| {
        Ok::<f64, anyhow::Error>(gel_loss(
            p,
            Mode::NoTactile,
            idx,
            objective,
            &|_| t.clone(),
            pb,
        ))
    };
    let physics = fit_from_defaults(
        args,
        &active,
        settings,
        &mut |t| {
            pb.inc(1);
            Ok(mean_sensitivity(train.sensitivities(
                Mode::NoTactile,
                t,
                train_idx,
            )))
        },
        &mut |t| no_tactile(train, train_idx, t),
        &mut |t| no_tactile(validation, val_idx, t),
    )?;
    let mut theta = physics.best.clone();
    let mut rounds = physics.rounds;
    // 2. The tactile temperature and the gel-contact σ, cross-fitted on the halves of the
    //    validation split.
    let mode = if args.model.is_some() {
        Mode::Learnt
    } else {
        Mode::NoTactile
    };
    if args.model.is_some() {
        let (tactile, more) =
            cross_fit_tactile_sigmas(&theta, settings, validation, val_idx, objective, pb)?;
        if let Some([t, g]) = tactile {
            theta.tactile = t;
            theta.gel_contact = g;
        }
        rounds.extend(more);
    }
    // 3. The posterior's scale s, chosen on `coverage` (the validation split, and the train
    //    split's recordings the network has not seen: more sequences, as the errors vary
    //    more between sequences than within one) so that the standardised errors' coverage
    //    within 1σ and 2σ is closest to the Gaussian's in the worst component and level.
    //    On every object factor's σ it would scale every marginal by s if the kinematic
    //    prior pinned the sensor poses; it does not quite (its σ is finite), so
    //    there it moves the estimate too — by ×0.06–8 a long way (the demo's rect: 5.5 →
    //    7.8 mm on test). It goes on the σ's only where that validates better in the shape's
    //    mode, else on the reported marginals alone, where it cannot move the estimate.
    let scale = posterior_scale(coverage, mode, &theta);
    if let Some(s) = scale {
        let mut scaled = theta.clone();
        for v in scaled.quasi_static.iter_mut() {
            *v *= s;
        }
        scaled.sdf *= s;
        scaled.tactile *= s;
        scaled.gel_contact *= s;
        scaled.force_direction *= s;
        let loss =
            |t: &TrackerParams| gel_loss(validation, mode, val_idx, objective, &|_| t.clone(), pb);
        theta = match loss(&scaled) < loss(&theta) {
            true => scaled,
            false => TrackerParams {
                covariance: [s; 3],
                ..theta
            },
        };
        // 4. What one s cannot do per component (unless told not to), a recalibration of the
        //    reported marginals (the estimate does not depend on it).
        if args.recalibrate_marginals {
            let unit = TrackerParams {
                covariance: [1.0; 3],
                ..theta.clone()
            };
            if let Some(q) = component_scales(coverage, mode, &unit) {
                theta.covariance = q;
            }
        }
    }
    Ok(ShapeFit {
        theta,
        rounds,
        posterior_scale: scale,
    })
}

/// Step 2 of a shape's fit: the tactile temperature and the gel-contact σ by the search on
/// each half of the validation split, selected on the other half (learnt mode); their
/// geometric means `[temperature, gel-contact σ]` (none when the split has no two halves), and
/// the search's rounds.
fn cross_fit_tactile_sigmas(
    theta: &TrackerParams,
    settings: &SearchSettings,
    validation: &Prepared,
    val_idx: &[usize],
    objective: FitObjective,
    pb: &indicatif::ProgressBar,
) -> Result<(Option<[f64; 2]>, Vec<FitRound>)> {
    let mut rounds = Vec::new();
    let halves: [Vec<usize>; 2] = [
        val_idx.iter().copied().step_by(2).collect(),
        val_idx.iter().copied().skip(1).step_by(2).collect(),
    ];
    let mut ln = Vec::new();
    for k in 0..2 {
        let (fit, check) = (&halves[k], &halves[1 - k]);
        if fit.is_empty() || check.is_empty() {
            continue;
        }
        let learnt = |subset: &[usize], t: &TrackerParams| {
            Ok::<f64, anyhow::Error>(gel_loss(
                validation,
                Mode::Learnt,
                subset,
                objective,
                &|_| t.clone(),
                pb,
            ))
        };
        let out: SearchOutcome = pattern_search(
            theta,
            &[Param::Tactile, Param::GelContact],
            settings,
            &mut |t| learnt(fit, t),
            &mut |t| learnt(check, t),
        )?;
        ln.push([out.best.tactile.ln(), out.best.gel_contact.ln()]);
        rounds.extend(out.rounds);
    }
    let mean = |k: usize| (ln.iter().map(|l| l[k]).sum::<f64>() / ln.len() as f64).exp();
    let tactile = (!ln.is_empty()).then(|| [mean(0), mean(1)]);
    Ok((tactile, rounds))
}

/// The train split prepared with the model, and the indices of its recordings the network
/// neither trained nor calibrated on (by its provenance), when there are any: a model
/// trained on another dataset leaves the whole split to measure the posterior on. `None`
/// without a model, or when it saw every one (as `demo`'s model has).
fn unseen_train_split(
    args: &FitArgs,
    data: &Path,
    train: &Prepared,
    validation: &Prepared,
    modes: &[Mode],
) -> Result<Option<(Prepared, Vec<usize>)>> {
    let Some(provenance) = validation
        .model
        .as_ref()
        .and_then(|m| m.transform.config.provenance.as_ref())
    else {
        return Ok(None);
    };
    let refs: Vec<&touchtrack_data::Recording> = train.selection.recordings.iter().collect();
    let seen: BTreeSet<&str> = provenance
        .overlap(&refs)
        .iter()
        .map(|r| r.id.as_str())
        .collect();
    if seen.len() == refs.len() {
        return Ok(None);
    }
    let prepared = prepare(&gel_options(args, data, Split::Train, true)?, modes)?;
    let unseen = (0..prepared.selection.recordings.len())
        .filter(|&i| !seen.contains(prepared.selection.recordings[i].id.as_str()))
        .collect();
    Ok(Some((prepared, unseen)))
}

/// The physics and geometry multipliers every fit searches.
const PHYSICS: [Param; 5] = [
    Param::QuasiStaticX,
    Param::QuasiStaticY,
    Param::QuasiStaticTheta,
    Param::Sdf,
    Param::LimitSurface,
];

fn fit_gel(args: &FitArgs, data: &Path, settings: &SearchSettings) -> Result<TrackerParamsFile> {
    let objective = args.objective.objective();
    let mut modes = vec![Mode::NoTactile];
    if args.model.is_some() {
        modes.push(Mode::Learnt);
    }
    let train = prepare(
        &gel_options(args, data, Split::Train, false)?,
        &[Mode::NoTactile],
    )?;
    let validation = prepare(&gel_options(args, data, Split::Validation, true)?, &modes)?;
    let unseen_train = unseen_train_split(args, data, &train, &validation, &modes)?;
    let shapes: BTreeSet<&str> = train
        .selection
        .recordings
        .iter()
        .map(|r| shape_name(r.shape.kind()))
        .collect();
    let per_shape_evals = settings.max_rounds * (PHYSICS.len() + 1) * 2 * 2;
    let pb = progress_bar((shapes.len() * per_shape_evals) as u64, "fit", args.json)?;
    let mut by_shape = BTreeMap::new();
    let mut rounds = Vec::new();
    let mut scales = Vec::new();
    let mut kept = Vec::new();
    for shape in &shapes {
        pb.set_message(shape.to_string());
        let (ti, vi) = (of_shape(&train, shape), of_shape(&validation, shape));
        if vi.is_empty() {
            eprintln!(
                "warning: no validation recordings of the {shape}: its θ stays at the defaults"
            );
            continue;
        }
        let unseen: Vec<usize> = unseen_train
            .as_ref()
            .map(|(p, idx)| {
                let of_it = of_shape(p, shape);
                idx.iter().copied().filter(|i| of_it.contains(i)).collect()
            })
            .unwrap_or_default();
        let mut coverage: Vec<Pool> = vec![(&validation, &vi)];
        if let Some((p, _)) = &unseen_train {
            coverage.push((p, &unseen));
        }
        let f = fit_gel_shape(
            args,
            settings,
            (&train, &ti),
            (&validation, &vi),
            &coverage,
            &pb,
        )?;
        rounds.extend(f.rounds.into_iter().map(|mut r| {
            r.shape = Some(shape.to_string());
            r
        }));
        let mode = *modes.last().unwrap_or(&Mode::NoTactile);
        match beats_defaults(&validation, &vi, mode, objective, &f.theta) {
            Ok(()) => {
                scales.push(format!("{shape} {:.3}", f.posterior_scale.unwrap_or(1.0)));
                by_shape.insert(shape.to_string(), f.theta);
            }
            Err(why) => {
                // The estimate stays the defaults'; what they report is still calibrated, by
                // the same scale on the reported marginals alone.
                let mut defaults = TrackerParams::default();
                let scale = match args.recalibrate_marginals {
                    true => component_scales(&coverage, mode, &defaults),
                    false => posterior_scale(&coverage, mode, &defaults).map(|s| [s; 3]),
                };
                if let Some(q) = scale {
                    defaults.covariance = q;
                    scales.push(format!("{shape} {:.3} (reported σ only)", q[0]));
                }
                kept.push(format!("{shape} ({why})"));
                by_shape.insert(shape.to_string(), defaults);
            }
        }
        pb.inc(2);
    }
    // Any other shape: the geometric mean of the shapes'.
    let params = geometric_mean(&by_shape);
    // The validation score of the defaults and of θ, in the mode the model serves.
    let mode = *modes.last().unwrap_or(&Mode::NoTactile);
    let all: Vec<usize> = (0..validation.selection.recordings.len()).collect();
    let default_loss = gel_loss(
        &validation,
        mode,
        &all,
        objective,
        &|_| TrackerParams::default(),
        &pb,
    );
    let fitted = |r: &touchtrack_data::Recording| {
        by_shape
            .get(shape_name(r.shape.kind()))
            .unwrap_or(&params)
            .clone()
    };
    let loss = gel_loss(&validation, mode, &all, objective, &fitted, &pb);
    pb.finish_and_clear();
    let also = unseen_train.as_ref().map_or(0, |(_, idx)| idx.len());
    let method = gel_method(args, objective, &scales, &kept, also);
    Ok(TrackerParamsFile {
        format: TRACKER_PARAMS_FORMAT.into(),
        version: TRACKER_PARAMS_VERSION,
        params,
        by_shape,
        method,
        data: gel_fit_data(args, data, &train, &validation),
        default_validation_loss: default_loss,
        validation_loss: loss,
        rounds,
        seconds: 0.0,
    })
}

/// What a gel fit did, in words: the search, the stages, the marginal scales `scales`, the
/// shapes that `kept` the defaults, and `also`: how many train recordings the network had
/// not seen joined the validation split in the posterior's coverage.
fn gel_method(
    args: &FitArgs,
    objective: FitObjective,
    scales: &[String],
    kept: &[String],
    also: usize,
) -> String {
    let mut active = names(&PHYSICS);
    if args.gel_physics == GelPhysics::Sliding {
        active.push_str(", friction μ");
    }
    let how = implicit_note(args);
    let mut method = format!(
        "per shape, compass search in log space with the tracker in the loop; loss: {}. \
         Physics and geometry ({active}) on the train split without tactile factors{how}, \
         selected on the validation split",
        objective.describe()
    );
    if args.model.is_some() {
        method.push_str(
            "; the tactile temperature by the same search on each half of the validation split, \
             selected on the other half (learnt mode), their geometric mean",
        );
    }
    let pool = match also {
        0 => "validation split's errors".to_string(),
        n => format!(
            "validation split's errors and those of the {n} train recordings the network \
             neither trained nor calibrated on"
        ),
    };
    method.push_str(&format!(
        "; then every object factor's σ × s so that the smoothed poses' marginals cover the \
         {pool} within 1σ and 2σ as close to the Gaussian's 68.3% and 95.4% as one s allows, \
         in the worst component and level (s: {})",
        scales.join(", ")
    ));
    if args.recalibrate_marginals {
        method.push_str(
            "; then the reported marginals' σ rescaled per component, each by its own \
             scale for 1σ and 2σ coverage of the same errors",
        );
    }
    if !kept.is_empty() {
        method.push_str(&format!(
            "; θ did not beat the defaults on the validation split of {}, which keep them",
            kept.join(", ")
        ));
    }
    method
}

/// Whether `theta` beats the defaults on a shape's validation recordings `vi` in the mode
/// it serves — on average and on most of them, so one lucky recording of a small split does
/// not decide (the fit's stages select on other losses: no-tactile, halves, coverage); else
/// why not.
fn beats_defaults(
    validation: &Prepared,
    vi: &[usize],
    mode: Mode,
    objective: FitObjective,
    theta: &TrackerParams,
) -> std::result::Result<(), String> {
    let default = per_recording_loss(validation, mode, vi, objective, &|_| {
        TrackerParams::default()
    });
    let fitted = per_recording_loss(validation, mode, vi, objective, &|_| theta.clone());
    let (d, t) = (mean(&default), mean(&fitted));
    let wins = default.iter().zip(&fitted).filter(|(d, f)| f < d).count();
    match t < d && 2 * wins > default.len() {
        true => Ok(()),
        false => Err(format!(
            "{t:.3} against the defaults' {d:.3}, better on {wins} of {}",
            default.len()
        )),
    }
}

/// θ per parameter: the geometric mean of the shapes' (the defaults where there are none),
/// the reported σ's too (a shape that kept the defaults carries its posterior scale there).
fn geometric_mean(by_shape: &BTreeMap<String, TrackerParams>) -> TrackerParams {
    let mean_of = |value: &dyn Fn(&TrackerParams) -> f64| -> Option<f64> {
        let ln: Vec<f64> = by_shape.values().map(|t| value(t).ln()).collect();
        (!ln.is_empty()).then(|| (ln.iter().sum::<f64>() / ln.len() as f64).exp())
    };
    let mut params = TrackerParams::default();
    for p in Param::ALL {
        if let Some(m) = mean_of(&|t| t.get(p)) {
            *params.get_mut(p) = m;
        }
    }
    for c in 0..3 {
        if let Some(m) = mean_of(&|t| t.covariance[c]) {
            params.covariance[c] = m;
        }
    }
    params
}

/// The recordings a gel fit was fitted and validated on, and their fingerprints.
fn gel_fit_data(args: &FitArgs, data: &Path, train: &Prepared, validation: &Prepared) -> FitData {
    let train_refs: Vec<_> = train.selection.recordings.iter().collect();
    let val_refs: Vec<_> = validation.selection.recordings.iter().collect();
    let mut fingerprints = recording_fingerprints(&train_refs);
    fingerprints.extend(recording_fingerprints(&val_refs));
    fingerprints.sort();
    fingerprints.dedup();
    FitData {
        kind: "gel".into(),
        source: vec![args
            .final_data
            .as_deref()
            .unwrap_or(data)
            .display()
            .to_string()],
        fitted_on: train_refs.iter().map(|r| r.id.clone()).collect(),
        validated_on: val_refs.iter().map(|r| r.id.clone()).collect(),
        fingerprints,
        calibration: None,
    }
}

/// The one scale of the σ's that brings the smoothed marginals' coverage of `subset`'s errors
/// within 1σ and 2σ closest to the Gaussian's, in the worst component and level.
fn posterior_scale(pools: &[Pool], mode: Mode, theta: &TrackerParams) -> Option<f64> {
    let z = standardised_errors(pools, mode, theta);
    touchtrack_track::stats::minimax_coverage_scale(&z, &touchtrack_track::stats::GAUSSIAN_COVERAGE)
}

/// Recordings of one prepared split, by index: what the posterior's coverage is measured on.
type Pool<'a> = (&'a Prepared, &'a [usize]);

/// Per component `[x, y, θ]`, the standardised errors `error / σ` of the smoothed poses of
/// every pool's runs ([`touchtrack_track::stats::minimax_coverage_scale`] takes their
/// magnitudes and skips what is not finite).
fn standardised_errors(pools: &[Pool], mode: Mode, theta: &TrackerParams) -> Vec<Vec<f64>> {
    let runs: Vec<_> = pools
        .iter()
        .flat_map(|(prepared, subset)| {
            track_subset(prepared, mode, subset, &|_| theta.clone(), Marginals::Score)
        })
        .filter_map(Result::ok)
        .collect();
    (0..3)
        .map(|c| {
            runs.iter()
                .flat_map(|r| r.smoothed_z.iter().flatten().map(move |z| z[c]))
                .collect()
        })
        .collect()
}

/// Per component `[x, y, θ]`, the reported σ's own minimax scale ([`posterior_scale`] for
/// each component alone).
fn component_scales(pools: &[Pool], mode: Mode, theta: &TrackerParams) -> Option<[f64; 3]> {
    let z = standardised_errors(pools, mode, theta);
    let mut q = [1.0; 3];
    for (q, z) in q.iter_mut().zip(z) {
        *q = touchtrack_track::stats::minimax_coverage_scale(
            &[z],
            &touchtrack_track::stats::GAUSSIAN_COVERAGE,
        )?;
    }
    Some(q)
}

/// One log ready to track.
struct LogJob {
    log: PushLog,
    opts: LogTrackOptions,
    /// The log's fingerprint as recorded (before any calibration), which `track-log`'s
    /// overlap check compares.
    fingerprint: String,
}

/// Reads the logs `files` as `track-log` does (JSON, MCAP or bags; calibrated by `--calib`;
/// the setup checked), each setup warning printed.
fn read_logs(args: &FitArgs, files: &[PathBuf]) -> Result<Vec<LogJob>> {
    let topics = args.recording.resolve()?;
    let calib = match &args.calib {
        Some(p) => Some((p.as_path(), read_calibration(p)?)),
        None => None,
    };
    files
        .iter()
        .map(|f| {
            let mut warnings = Vec::new();
            let log = read_log(f, &topics, &mut warnings)?;
            let fingerprint = log_fingerprint(&log);
            let calib = calib.as_ref().map(|(p, c)| (*p, c));
            let (log, outline, radius) = ready_log(log, f, &args.object, calib, &mut warnings)?;
            for w in &warnings {
                eprintln!("warning: {}: {w}", f.display());
            }
            let opts = args.estimator.options(outline, radius)?;
            Ok(LogJob {
                log,
                opts,
                fingerprint,
            })
        })
        .collect()
}

/// Each job's loss and its derivative with respect to θ's noise multipliers.
fn logs_sensitivity(
    jobs: &[LogJob],
    theta: &TrackerParams,
) -> Vec<std::result::Result<NoiseSensitivity, String>> {
    jobs.par_iter()
        .map(|j| {
            let mut opts = j.opts.clone();
            opts.params = theta.clone();
            touchtrack_track::pushlog::log_sensitivity(&j.log, &opts)
                .map(|(_, s)| s)
                .map_err(|e| e.to_string())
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
    let slip_friction = fit[0].opts.force_friction > 0.0 && active.contains(&Param::ForceDirection);
    if fit[0].opts.contact_model == touchtrack_track::ContactModel::Sliding || slip_friction {
        active.push(Param::Friction);
    }
    let pb = progress_bar(
        (settings.max_rounds * active.len() * 2 + 2) as u64,
        "fit",
        args.json,
    )?;
    let out = fit_from_defaults(
        args,
        &active,
        settings,
        &mut |t| {
            pb.inc(1);
            Ok(mean_sensitivity(logs_sensitivity(&fit, t)))
        },
        &mut |t| Ok(logs_loss(&fit, t, &pb)),
        &mut |t| Ok(logs_loss(&validation, t, &pb)),
    )?;
    pb.finish_and_clear();
    let mut fingerprints: Vec<String> = fit
        .iter()
        .chain(&validation)
        .map(|j| j.fingerprint.clone())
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
        by_shape: BTreeMap::new(),
        method: format!(
            "compass search in log space, the tracker in the loop{}; loss: {} ({}), on the fit \
             logs, selected on the validation logs",
            implicit_note(args),
            FitObjective::LogRmse.describe(),
            names(&active)
        ),
        data: FitData {
            kind: "push-logs".into(),
            source: shown(&args.logs),
            fitted_on: shown(&fit_files),
            validated_on: shown(&val_files),
            fingerprints,
            calibration: args.calib.as_ref().map(|p| p.display().to_string()),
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

/// Prints θ beside the defaults (per shape where fitted per shape) and the validation losses.
pub fn print_table(file: &TrackerParamsFile, out: &Path) {
    println!(
        "θ fitted on {} ({} recordings, {} validating) in {:.0} s (multipliers of the defaults):",
        file.data.kind,
        file.data.fitted_on.len(),
        file.data.validated_on.len(),
        file.seconds
    );
    let columns: Vec<(&str, &TrackerParams)> = file
        .by_shape
        .iter()
        .map(|(k, v)| (k.as_str(), v))
        .chain([("other", &file.params)])
        .collect();
    let mut head = format!("{:<22} {:>8}", "parameter", "default");
    for (name, _) in &columns {
        head.push_str(&format!(" {name:>8}"));
    }
    println!("{head}");
    for p in Param::ALL {
        let mut row = format!("{:<22} {:>8}", p.name(), "1");
        for (_, t) in &columns {
            row.push_str(&format!(" {:>8.3}", t.get(p)));
        }
        println!("{row}");
    }
    for (k, axis) in ["x", "y", "θ"].iter().enumerate() {
        let mut row = format!("{:<22} {:>8}", format!("reported σ {axis}"), "1");
        for (_, t) in &columns {
            row.push_str(&format!(" {:>8.3}", t.covariance[k]));
        }
        println!("{row}");
    }
    println!(
        "validation loss: default {:.4}, fitted {:.4} ({} search rounds; θ kept where validation was best)",
        file.default_validation_loss,
        file.validation_loss,
        file.rounds.len()
    );
    println!("wrote {}", out.display());
}
