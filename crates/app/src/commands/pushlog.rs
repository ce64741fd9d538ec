//! `track-log` (track recorded pushes against their motion capture) and `simulate-push` (write
//! simulated pushes in the MIT Push and push-log formats).

use crate::commands::{prepare_output, progress_bar, write_dir};
use anyhow::{bail, Context, Result};
use clap::builder::TypedValueParser;
use clap::{Args, ValueEnum};
use std::path::{Path, PathBuf};
use touchtrack_data::{read_push_log, write_push_log, ObjectSpec, PushLog, PushLogFormat};
use touchtrack_geometry::{ObjectOutline, Pose2};
use touchtrack_track::pushlog::{
    summarise, track_log, ContactSignal, LogMethod, LogRun, LogTrackOptions,
};
use touchtrack_track::{ContactModel, RobustLoss};

/// Shape names of a pushed object.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ObjectShape {
    /// A disc (`--size RADIUS`).
    Disc,
    /// A rectangle (`--size WIDTHxHEIGHT`).
    #[value(alias = "rectangle")]
    Rect,
    /// An ellipse (`--size XxY`, full axes).
    #[value(alias = "ellipse")]
    Ellip,
    /// A convex polygon (`--vertices x1,y1,x2,y2,…`).
    Polygon,
}

/// The pushed object and the probe, from the command line.
#[derive(Args, Debug, Clone)]
pub struct ObjectFlags {
    /// The object (overrides the log's; MIT Push logs name it only in the file name).
    #[arg(long, value_enum)]
    pub shape: Option<ObjectShape>,
    /// Its size in metres: disc RADIUS, rect WIDTHxHEIGHT, ellip XxY (full axes).
    #[arg(long)]
    pub size: Option<String>,
    /// A polygon's vertices in metres, object frame: x1,y1,x2,y2,… (either winding).
    #[arg(long, allow_hyphen_values = true)]
    pub vertices: Option<String>,
    /// Corner rounding radius (m; rectangles and polygons).
    #[arg(long, allow_negative_numbers = true)]
    pub corner_radius: Option<f64>,
    /// The pusher's probe radius (m; overrides the log's).
    #[arg(long, allow_negative_numbers = true)]
    pub probe_radius: Option<f64>,
}

impl ObjectFlags {
    /// The object spec the flags give, if any.
    pub fn spec(&self) -> Result<Option<ObjectSpec>> {
        let Some(shape) = self.shape else {
            if self.size.is_some() || self.vertices.is_some() {
                bail!("--size and --vertices need --shape");
            }
            return Ok(None);
        };
        let pair = |s: &str| -> Result<[f64; 2]> {
            let (a, b) = s
                .split_once(['x', 'X'])
                .with_context(|| format!("--size {s:?}: expected AxB in metres"))?;
            Ok([a.trim().parse()?, b.trim().parse()?])
        };
        let size = || self.size.as_deref().context("this --shape needs --size");
        let mut spec = ObjectSpec {
            shape: String::new(),
            size_m: None,
            radius_m: None,
            axes_m: None,
            vertices_m: None,
            corner_radius_m: self.corner_radius,
        };
        match shape {
            ObjectShape::Disc => {
                spec.shape = "disc".into();
                spec.radius_m = Some(
                    size()?
                        .trim()
                        .parse()
                        .context("--size: a disc takes its radius")?,
                );
            }
            ObjectShape::Rect => {
                spec.shape = "rect".into();
                spec.size_m = Some(pair(size()?)?);
            }
            ObjectShape::Ellip => {
                spec.shape = "ellip".into();
                spec.axes_m = Some(pair(size()?)?);
            }
            ObjectShape::Polygon => {
                let text = self
                    .vertices
                    .as_deref()
                    .context("--shape polygon needs --vertices")?;
                let v: Vec<f64> = text
                    .split(',')
                    .map(|x| x.trim().parse::<f64>())
                    .collect::<Result<_, _>>()
                    .with_context(|| format!("--vertices {text:?}: expected numbers"))?;
                if !v.len().is_multiple_of(2) {
                    bail!("--vertices: {} numbers is not a list of x,y pairs", v.len());
                }
                spec.shape = "polygon".into();
                spec.vertices_m = Some(v.chunks(2).map(|c| [c[0], c[1]]).collect());
            }
        }
        spec.outline()
            .map_err(|e| anyhow::anyhow!("--shape: {e}"))?;
        Ok(Some(spec))
    }

    /// The outline and probe radius for `log`: the flags', else the log's.
    /// The object outline and probe radius for `log`, from the flags or the log.
    pub fn resolve(&self, log: &PushLog) -> Result<(ObjectOutline, f64)> {
        let spec = match (self.spec()?, &log.object) {
            (Some(s), _) => s,
            (None, Some(s)) => s.clone(),
            (None, None) => bail!(
                "{}: a {} log does not say what was pushed: give --shape with --size or \
                 --vertices",
                log.path.display(),
                log.format.name()
            ),
        };
        let outline = spec
            .outline()
            .map_err(|e| anyhow::anyhow!("{}: object: {e}", log.path.display()))?;
        let radius = self.probe_radius.or(log.probe_radius).with_context(|| {
            format!(
                "{}: a {} log does not give the probe: pass --probe-radius (m)",
                log.path.display(),
                log.format.name()
            )
        })?;
        if !(radius.is_finite() && radius >= 0.0) {
            bail!(
                "--probe-radius {}: expected a radius ≥ 0 in metres",
                touchtrack_data::short_number(radius)
            );
        }
        Ok((outline, radius))
    }
}

/// Contact signal names.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ContactChoice {
    /// The log's contact stream, else the filtered force (`filtered-force`), else geometry.
    Auto,
    /// Thresholded force at the probe (bias removed, hysteresis, minimum duration).
    Force,
    /// The force averaged over 40 ms, its drifting bias followed, confirmed by the probe's
    /// distance to the estimated object: for a real F/T sensor's noise (σ ≈ 0.25 N).
    FilteredForce,
    /// The log's `contact` stream.
    Recorded,
    /// The probe against the estimated object.
    Geometry,
}

/// Contact physics names.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum PhysicsChoice {
    /// Force along the normal, free sliding (no friction known).
    Frictionless,
    /// The contact point moves with the probe (the paper's factor).
    Sticking,
    /// The measured force's direction drives the limit surface.
    Measured,
    /// Coulomb friction μ (`--friction`): sticks inside the motion cone, slides along its
    /// edge outside.
    Sliding,
}

/// `touchtrack track-log`.
#[derive(Args, Debug)]
pub struct TrackLogArgs {
    /// Log files (MIT Push JSON, push-log JSON, MCAP recordings or ROS 1 bags), or folders of them.
    #[arg(required = true)]
    pub logs: Vec<PathBuf>,
    /// Output folder: per log trajectory.csv, metrics.json, overlay.png (and estimate.mcap
    /// with --mcap); summary.json.
    #[arg(long)]
    pub out: PathBuf,
    /// Which streams of MCAP recordings and bags to read.
    #[command(flatten)]
    pub recording: RecordingFlags,
    /// Also write each log's estimate as `<name>/estimate.mcap` (ROS 2 messages for Foxglove
    /// or Rerun: smoothed pose with covariance, causal pose, motion capture, probe, contact).
    #[arg(long)]
    pub mcap: bool,
    /// A rig calibration (`touchtrack calibrate`): the motion capture brought into the robot's
    /// frame and the robot's streams onto the motion capture's clock before tracking.
    #[arg(long)]
    pub calib: Option<PathBuf>,
    /// Print the summary as JSON on stdout.
    #[arg(long)]
    pub json: bool,
    /// Replace an existing --out.
    #[arg(long)]
    pub force: bool,
    /// The object and probe.
    #[command(flatten)]
    pub object: ObjectFlags,
    /// The estimator's settings.
    #[command(flatten)]
    pub estimator: LogEstimatorFlags,
    /// Start from this object pose X,Y,THETA (m, m, rad) instead of the first motion-capture
    /// pose (tracking then starts at the first tip row).
    #[arg(long, allow_hyphen_values = true)]
    pub initial_pose: Option<String>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// Which streams of an MCAP recording or a ROS bag are which (shared by `track-log` and
/// `calibrate`).
#[derive(Args, Debug, Clone)]
pub struct RecordingFlags {
    /// Which topics are which stream: `object=/topic,tip=/topic[,wrench=/topic][,contact=/topic]`
    /// (PoseStamped, TransformStamped or PoseWithCovarianceStamped poses, WrenchStamped,
    /// std_msgs/Bool). Default: the topics `simulate-push --format mcap` writes.
    #[arg(long)]
    pub topics: Option<String>,
    /// A mapping file (JSON) for recordings whose messages are not standard: per stream the
    /// topic and where its values are (README: *Robot recordings*).
    #[arg(long)]
    pub mapping: Option<PathBuf>,
}

impl RecordingFlags {
    /// The topics to read (the mapping file read once for every log).
    pub fn resolve(&self) -> Result<touchtrack_ros::pushlog::Topics> {
        use touchtrack_ros::pushlog::{Mapping, Topics};
        Ok(match (&self.topics, &self.mapping) {
            (Some(_), Some(_)) => bail!("give --topics or --mapping, not both"),
            (Some(t), None) => Topics::parse(t).map_err(anyhow::Error::msg)?,
            (None, Some(m)) => Mapping::read(m)?.topics(),
            (None, None) => Topics::written(),
        })
    }
}

/// The estimator's settings on a log (shared by `track-log` and `bench pushing`).
#[derive(Args, Debug, Clone)]
pub struct LogEstimatorFlags {
    /// Where contact comes from.
    #[arg(long, value_enum, default_value = "auto")]
    pub contact: ContactChoice,
    /// The pushing physics the estimator assumes.
    #[arg(long, value_enum, default_value = "frictionless")]
    pub physics: PhysicsChoice,
    /// σ of the contact-force direction factor (rad); 0 turns it off.
    #[arg(long, allow_negative_numbers = true, default_value_t = touchtrack_track::pushlog::DEFAULT_FORCE_DIRECTION_SIGMA)]
    pub force_direction_sigma: f64,
    /// Friction-cone half-angle of the force direction factor (rad): a force within it of the
    /// normal costs nothing.
    #[arg(long, allow_negative_numbers = true, default_value_t = 0.0)]
    pub friction_cone: f64,
    /// σ of the SDF factor (m).
    #[arg(long, allow_negative_numbers = true, default_value_t = touchtrack_track::pushlog::DEFAULT_SDF_SIGMA)]
    pub sdf_sigma: f64,
    /// Pusher–object friction μ of `--physics sliding`.
    #[arg(long, allow_negative_numbers = true, default_value_t = touchtrack_track::pushlog::DEFAULT_PROBE_FRICTION)]
    pub friction: f64,
    /// Robust loss on the pushing, SDF and force-direction factors.
    #[arg(long, value_enum, default_value = "none")]
    pub robust: RobustChoice,
    /// Incremental solver: relinearise a variable when its update exceeds this (m or rad).
    #[arg(long)]
    pub relin_threshold: Option<f64>,
    /// σ of the quasi-static residual per second (m/s).
    #[arg(long, default_value_t = touchtrack_track::pushlog::DEFAULT_QS_PER_SECOND)]
    pub quasi_static_sigma: f64,
    /// The limit surface: fixed at the centroid and the shape's c (uniform pressure), or
    /// its centre of friction and c estimated with the poses (README: *Pushing physics*).
    #[arg(long, value_enum, default_value = "uniform")]
    pub limit_surface: LimitSurfaceChoice,
    /// Fitted weights θ (`tracker.json` from `touchtrack fit --logs`), multiplying the σ's,
    /// c² and μ above. Refused on a log θ was fitted on, unless --allow-overlap.
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// Track logs θ was fitted or validated on.
    #[arg(long)]
    pub allow_overlap: bool,
}

/// Limit-surface names.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum LimitSurfaceChoice {
    /// A slowly varying variable of the graph, from the shape's under uniform pressure.
    Estimated,
    /// The shape's under uniform pressure, fixed.
    Uniform,
}

/// Robust loss names.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum RobustChoice {
    /// Least squares.
    None,
    /// Huber at 1.345 σ.
    Huber,
    /// Cauchy at 2.385 σ.
    Cauchy,
}

impl RobustChoice {
    /// The loss.
    pub fn loss(self) -> RobustLoss {
        match self {
            RobustChoice::None => RobustLoss::None,
            RobustChoice::Huber => RobustLoss::HUBER,
            RobustChoice::Cauchy => RobustLoss::CAUCHY,
        }
    }
}

/// Most logs one `track-log` run takes.
const MAX_LOGS: usize = 100_000;

/// The logs named by `inputs` (files, and the `.json`, `.mcap` and `.bag` files of folders,
/// sorted).
pub fn log_files(inputs: &[PathBuf]) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for p in inputs {
        if p.is_dir() {
            let mut found: Vec<PathBuf> = std::fs::read_dir(p)
                .with_context(|| format!("{}", p.display()))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|f| {
                    f.extension()
                        .is_some_and(|x| x == "json" || x == "mcap" || x == "bag")
                        && f.is_file()
                })
                .collect();
            if found.is_empty() {
                bail!(
                    "{}: no .json, .mcap or .bag logs in this folder",
                    p.display()
                );
            }
            found.sort();
            out.extend(found);
        } else {
            out.push(p.clone());
        }
        if out.len() > MAX_LOGS {
            bail!("more than {MAX_LOGS} logs: run them in batches");
        }
    }
    Ok(out)
}

fn parse_pose(s: &str) -> Result<Pose2> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("--initial-pose {s:?}: expected X,Y,THETA"))?;
    match v.as_slice() {
        [x, y, t] if v.iter().all(|x| x.is_finite()) => Ok(Pose2::new(*x, *y, *t)),
        _ => bail!("--initial-pose {s:?}: expected three finite numbers X,Y,THETA"),
    }
}

impl TrackLogArgs {
    fn options(&self, outline: ObjectOutline, radius: f64) -> Result<LogTrackOptions> {
        let mut o = self.estimator.options(outline, radius)?;
        o.initial_pose = self.initial_pose.as_deref().map(parse_pose).transpose()?;
        Ok(o)
    }
}

impl LogEstimatorFlags {
    /// The tracking options for `outline` pushed by a probe of `radius`.
    pub fn options(&self, outline: ObjectOutline, radius: f64) -> Result<LogTrackOptions> {
        let mut o = LogTrackOptions::new(outline, radius);
        o.contact = match self.contact {
            ContactChoice::Auto => ContactSignal::Auto,
            ContactChoice::Force => ContactSignal::Force,
            ContactChoice::FilteredForce => ContactSignal::FilteredForce,
            ContactChoice::Recorded => ContactSignal::Recorded,
            ContactChoice::Geometry => ContactSignal::Geometry,
        };
        o.contact_model = match self.physics {
            PhysicsChoice::Frictionless => ContactModel::Frictionless,
            PhysicsChoice::Sticking => ContactModel::Sticking,
            PhysicsChoice::Measured => ContactModel::Measured,
            PhysicsChoice::Sliding => ContactModel::Sliding,
        };
        if !(self.friction.is_finite() && (0.0..=10.0).contains(&self.friction)) {
            bail!("--friction {}: expected μ in [0, 10]", self.friction);
        }
        o.friction = self.friction;
        o.robust = self.robust.loss();
        if !(self.quasi_static_sigma.is_finite() && self.quasi_static_sigma > 0.0) {
            bail!(
                "--quasi-static-sigma {}: expected a positive number (m/s)",
                self.quasi_static_sigma
            );
        }
        o.quasi_static_per_second = self.quasi_static_sigma;
        o.estimate_limit_surface = self.limit_surface == LimitSurfaceChoice::Estimated;
        if let Some(t) = self.relin_threshold {
            if !(t.is_finite() && t >= 0.0) {
                bail!("--relin-threshold {t}: expected a finite number ≥ 0");
            }
            o.relinearize_threshold = t;
        }
        let positive = |v: f64| v.is_finite() && v > 0.0;
        if !(positive(self.sdf_sigma)
            && (self.force_direction_sigma == 0.0 || positive(self.force_direction_sigma)))
        {
            bail!("--sdf-sigma and --force-direction-sigma must be positive (0 turns the force direction off)");
        }
        o.sdf_sigma = self.sdf_sigma;
        if !(self.friction_cone.is_finite() && (0.0..1.5).contains(&self.friction_cone)) {
            bail!(
                "--friction-cone {}: expected an angle in [0, 1.5) rad",
                self.friction_cone
            );
        }
        o.friction_cone = self.friction_cone;
        o.force_direction_sigma =
            (self.force_direction_sigma > 0.0).then_some(self.force_direction_sigma);
        if let Some(p) = &self.params {
            let file = touchtrack_data::TrackerParamsFile::read(p)?;
            if file.data.kind != "push-logs" {
                eprintln!(
                    "warning: {}: θ was fitted on {} recordings, not push logs; its multipliers \
                     for other shapes are used",
                    p.display(),
                    file.data.kind
                );
            }
            o.params = file.params;
        }
        Ok(o)
    }
}

/// One log of a batch: tracked, or the reason it could not be.
struct LogOutcome {
    file: PathBuf,
    name: String,
    warnings: Vec<String>,
    result: std::result::Result<(PushLog, LogTrackOptions, LogRun), String>,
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

/// Reads, checks and tracks one log; its setup warnings are collected in `warnings`.
fn track_one(
    args: &TrackLogArgs,
    topics: &touchtrack_ros::pushlog::Topics,
    file: &Path,
    warnings: &mut Vec<String>,
) -> Result<(PushLog, LogTrackOptions, LogRun)> {
    let log = read_log(file, topics, warnings)?;
    if let Some(p) = &args.estimator.params {
        if !args.estimator.allow_overlap
            && touchtrack_data::TrackerParamsFile::read(p)?.saw_log(&log)
        {
            bail!(
                "{}: θ ({}) was fitted or validated on this log: track another, or pass --allow-overlap",
                file.display(),
                p.display()
            );
        }
    }
    let (outline, radius) = args.object.resolve(&log)?;
    let log = match &args.calib {
        Some(path) => {
            let calib: touchtrack_track::rig::RigCalibration = serde_json::from_slice(
                &std::fs::read(path).with_context(|| format!("reading {}", path.display()))?,
            )
            .with_context(|| {
                format!(
                    "{}: not a rig calibration (from `touchtrack calibrate`)",
                    path.display()
                )
            })?;
            let key = object_key(&log, &args.object)?;
            if !calib.markers.contains_key(&key) {
                warnings.push(format!(
                    "{}: {} has no marker offset for this object: the frame and clock are applied, the marker taken as the object's origin",
                    log.path.display(),
                    path.display()
                ));
            }
            calib.apply(&log, &key)
        }
        None => log,
    };
    let found = touchtrack_data::check_setup(&log, &outline, radius)
        .map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))?;
    warnings.extend(found);
    let opts = args.options(outline, radius)?;
    let run = track_log(&log, &opts)?;
    Ok((log, opts, run))
}

/// Exit status of a batch in which some logs failed (0: all tracked; none tracked is an
/// error, status 1).
pub const SOME_FAILED: i32 = 2;

/// Runs `track-log`: every log it can, each failure reported beside the others. Returns the
/// exit status.
pub fn run_track_log(args: &TrackLogArgs) -> Result<i32> {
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
    let table = summary_text(&outcomes, &summary);
    // With --json, stdout is the JSON alone and the table goes to stderr.
    if args.json {
        eprint!("{table}");
        let json = batch_json(&outcomes, &summary);
        println!("{}", serde_json::to_string_pretty(&json)?);
    } else {
        print!("{table}");
    }
    eprintln!("wrote {}", args.out.display());
    Ok(if n_failed > 0 { SOME_FAILED } else { 0 })
}

/// A tracked log's estimate for viewers (`touchtrack_ros::viewer`).
fn write_estimate_mcap(path: &Path, run: &LogRun) -> Result<()> {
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
fn write_outcomes(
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
fn batch_json(
    outcomes: &[LogOutcome],
    summary: &[touchtrack_track::pushlog::MethodSummary],
) -> serde_json::Value {
    let n_scored = outcomes.iter().filter(|o| o.result.is_ok()).count();
    let logs: Vec<serde_json::Value> = outcomes
        .iter()
        .map(|o| {
            let mut e = serde_json::json!({
                "file": o.file, "name": o.name, "warnings": o.warnings,
            });
            match &o.result {
                Ok((log, _, run)) => e["metrics"] = run_json(log, run),
                Err(msg) => e["error"] = serde_json::json!(msg),
            }
            e
        })
        .collect();
    serde_json::json!({
        "n_scored": n_scored,
        "n_failed": outcomes.len() - n_scored,
        "logs": logs,
        "summary": summary,
    })
}

fn run_json(log: &PushLog, run: &LogRun) -> serde_json::Value {
    let methods: serde_json::Map<String, serde_json::Value> = LogMethod::ALL
        .iter()
        .zip(&run.metrics)
        .map(|(m, x)| (m.name().to_string(), serde_json::json!(x)))
        .collect();
    serde_json::json!({
        "format": log.format.name(),
        "steps": run.contact.len(),
        "contact_steps": run.contact.iter().filter(|c| **c).count(),
        "scored_steps": run.scored_steps,
        "rate_hz": run.rate_hz,
        "median_update_ms": run.median_update_ms,
        "contact_source": run.contact_source,
        "physics": run.physics,
        "initial_pose": [run.initial.x, run.initial.y, run.initial.theta],
        "limit_surface": run.limit_surface.map(|(centre, c)| {
            serde_json::json!({"centre_of_friction_m": centre, "c_m": c})
        }),
        "methods": methods,
    })
}

fn trajectory_csv(run: &LogRun) -> String {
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

fn summary_text(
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

/// World presets of simulated pushes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum PushWorldChoice {
    /// The estimator's own model.
    Ideal,
    /// Level 0.5.
    Realistic,
    /// Level 1.
    Hard,
}

/// Which formats `simulate-push` writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum LogFormatChoice {
    /// MIT Push JSON (`mit-push/push_%04d.json`; the object and probe are not in the file).
    MitPush,
    /// Our push log (`push-log/push_%04d.json` with the object, probe and streams).
    PushLog,
    /// Both.
    Both,
    /// MCAP recordings with ROS 2 messages (`mcap/push_%04d.mcap`: PoseStamped on
    /// `/object/pose` and `/tip/pose`, WrenchStamped on `/ft/wrench`); the object and probe
    /// are not in the file.
    Mcap,
    /// ROS 1 bags (`bag/push_%04d.bag`, uncompressed: the same topics and messages as MCAP).
    Bag,
    /// All four.
    All,
}

/// `touchtrack simulate-push`.
#[derive(Args, Debug)]
pub struct SimulatePushArgs {
    /// Output folder: `mit-push/` and/or `push-log/` with `push_%04d.json`, and `worlds.json`
    /// (what each push's world was, which the estimator is not told).
    #[arg(long)]
    pub out: PathBuf,
    /// Replace an existing --out.
    #[arg(long)]
    pub force: bool,
    /// The object and probe (default: MIT Push's 99 mm square block, a 4.75 mm probe).
    #[command(flatten)]
    pub object: ObjectFlags,
    /// Pushes to simulate (1–10000).
    #[arg(long, default_value_t = 8, value_parser = clap::value_parser!(u64).range(1..=10_000).map(|v| v as usize))]
    pub pushes: usize,
    /// Seed of the first push (push k uses seed + k).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// How far the world departs from the estimator's model.
    #[arg(long, value_enum, default_value = "realistic")]
    pub world: PushWorldChoice,
    /// Formats to write.
    #[arg(long, value_enum, default_value = "both")]
    pub format: LogFormatChoice,
    /// F/T noise σ (N). Default: a real rig's (0.25 N) in the realistic and hard worlds, the
    /// estimator's own 0.05 N in the ideal one.
    #[arg(long)]
    pub ft_noise: Option<f64>,
    /// Largest F/T bias drift (N/s per axis, uniform per push). Default: a real rig's (0.15
    /// N/s) in the realistic and hard worlds, none in the ideal one.
    #[arg(long)]
    pub ft_drift: Option<f64>,
    /// Record as a miscalibrated rig would: `X,Y,THETA,TAU,MX,MY` — the motion capture's frame
    /// off the robot's by (X, Y) m and THETA degrees, the robot's clock late by TAU s, the
    /// marker off the object's origin by (MX, MY) m (what `calibrate` should find).
    #[arg(long, allow_hyphen_values = true)]
    pub rig_error: Option<String>,
}

/// The `--rig-error` of `simulate-push`.
fn parse_rig_error(s: &str, object: &str) -> Result<touchtrack_track::rig::RigCalibration> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("--rig-error {s:?}: expected X,Y,THETA,TAU,MX,MY"))?;
    match v.as_slice() {
        [x, y, th, tau, mx, my] if v.iter().all(|x| x.is_finite()) && tau.abs() < 1.0 => {
            Ok(touchtrack_track::rig::RigCalibration {
                frame: [*x, *y, th.to_radians()],
                time_offset_s: *tau,
                markers: [(object.to_string(), [*mx, *my])].into(),
            })
        }
        _ => bail!(
            "--rig-error {s:?}: expected six finite numbers X,Y,THETA(°),TAU(s, |τ| < 1),MX,MY"
        ),
    }
}

/// Runs `simulate-push`.
pub fn run_simulate_push(args: &SimulatePushArgs) -> Result<()> {
    let overwrite = prepare_output(&args.out, args.force, &[])?;
    let outline = match args.object.spec()? {
        Some(s) => s.outline().map_err(|e| anyhow::anyhow!("--shape: {e}"))?,
        None => touchtrack_sim::push::mit_push_block(),
    };
    let radius = args.object.probe_radius.unwrap_or(0.00475);
    if !(radius.is_finite() && radius > 0.0 && radius < 0.5) {
        bail!(
            "--probe-radius {}: expected a radius in (0, 0.5) m",
            touchtrack_data::short_number(radius)
        );
    }
    let spec = push_spec(args, outline, radius)?;
    let mit = (PushLogFormat::MitPush, "mit-push");
    let ours = (PushLogFormat::PushLog, "push-log");
    let mcap = (PushLogFormat::Mcap, "mcap");
    let bag = (PushLogFormat::RosBag, "bag");
    let formats: &[(PushLogFormat, &str)] = match args.format {
        LogFormatChoice::MitPush => &[mit],
        LogFormatChoice::PushLog => &[ours],
        LogFormatChoice::Both => &[mit, ours],
        LogFormatChoice::Mcap => &[mcap],
        LogFormatChoice::Bag => &[bag],
        LogFormatChoice::All => &[mit, ours, mcap, bag],
    };
    let rig_error = args
        .rig_error
        .as_deref()
        .map(|s| parse_rig_error(s, "object"))
        .transpose()?;
    write_dir(&args.out, overwrite, |dir| {
        let mut worlds = Vec::new();
        for k in 0..args.pushes {
            let mut sim = touchtrack_sim::simulate_push(&spec, args.seed + k as u64);
            if let Some(e) = &rig_error {
                sim.log = e.unapply(&sim.log, "object");
            }
            write_push(dir, k, &sim.log, formats)?;
            worlds.push(serde_json::json!({
                "push": k,
                "seed": args.seed + k as u64,
                "rotation_deg": touchtrack_sim::push::total_rotation(&sim.truth).to_degrees(),
                "travel_m": touchtrack_sim::push::travel(&sim.truth),
                "world": sim.world,
            }));
        }
        let meta = serde_json::json!({
            "rig_error": rig_error,
            "object": ObjectSpec::of_outline(&spec.outline),
            "probe_radius_m": radius,
            "pushes": worlds,
        });
        touchtrack_data::write_atomic(
            &dir.join("worlds.json"),
            &serde_json::to_vec_pretty(&meta)?,
        )?;
        Ok(())
    })?;
    eprintln!(
        "wrote {} pushes to {} (worlds.json records what the estimator is not told)",
        args.pushes,
        args.out.display()
    );
    Ok(())
}

/// The simulated pushes' world: the F/T sensor at a real rig's noise and drift unless ideal
/// (or as the flags say), the world level.
fn push_spec(
    args: &SimulatePushArgs,
    outline: ObjectOutline,
    radius: f64,
) -> Result<touchtrack_sim::PushSpec> {
    let mut spec = touchtrack_sim::PushSpec::mit_push_like(outline, radius);
    let real = args.world != PushWorldChoice::Ideal;
    let (noise, drift) = match real {
        true => (
            touchtrack_sim::push::REAL_FT_NOISE_N,
            touchtrack_sim::push::REAL_FT_DRIFT_N_PER_S,
        ),
        false => (0.05, 0.0),
    };
    if real || args.ft_noise.is_some() || args.ft_drift.is_some() {
        let (noise, drift) = (
            args.ft_noise.unwrap_or(noise),
            args.ft_drift.unwrap_or(drift),
        );
        anyhow::ensure!(
            (0.0..=100.0).contains(&noise) && (0.0..=100.0).contains(&drift),
            "--ft-noise and --ft-drift must be between 0 and 100"
        );
        spec.ft_sensor = Some([noise, drift]);
    }
    spec.level = match args.world {
        PushWorldChoice::Ideal => 0.0,
        PushWorldChoice::Realistic => 0.5,
        PushWorldChoice::Hard => 1.0,
    };
    Ok(spec)
}

/// Push `k`'s log in every format asked, `push_KKKK.*` under each format's folder.
fn write_push(
    dir: &Path,
    k: usize,
    log: &PushLog,
    formats: &[(PushLogFormat, &str)],
) -> Result<()> {
    for (format, sub) in formats {
        let d = dir.join(sub);
        std::fs::create_dir_all(&d)?;
        match format {
            PushLogFormat::Mcap => {
                touchtrack_ros::pushlog::write_push_log(&d.join(format!("push_{k:04}.mcap")), log)?
            }
            PushLogFormat::RosBag => touchtrack_ros::pushlog::write_push_log_bag(
                &d.join(format!("push_{k:04}.bag")),
                log,
            )?,
            _ => write_push_log(&d.join(format!("push_{k:04}.json")), log, *format)?,
        }
    }
    Ok(())
}
