//! `track-log`'s flags: the object and probe, the recording's topics, the estimator.

use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use std::path::PathBuf;
use touchtrack_data::{ObjectDescription, PushLog};
use touchtrack_geometry::{ObjectOutline, Pose2};
use touchtrack_track::pushlog::{ContactSignal, LogTrackOptions};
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

/// The pushed object and the probe, from the command line (default: none given, the log's own).
#[derive(Args, Debug, Clone, Default)]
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
    pub fn spec(&self) -> Result<Option<ObjectDescription>> {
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
        let spec = match shape {
            ObjectShape::Disc => ObjectDescription::disc(
                size()?
                    .trim()
                    .parse()
                    .context("--size: a disc takes its radius")?,
            ),
            ObjectShape::Rect => {
                let [w, h] = pair(size()?)?;
                ObjectDescription::rect(w, h)
            }
            ObjectShape::Ellip => {
                let [x, y] = pair(size()?)?;
                ObjectDescription::ellipse(x, y)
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
                ObjectDescription::polygon(v.chunks(2).map(|c| [c[0], c[1]]).collect())
            }
        };
        let spec = ObjectDescription {
            corner_radius_m: self.corner_radius,
            ..spec
        };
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
    /// The measured force's direction drives the limit surface (frictionless where no force
    /// is measured).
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
#[derive(Args, Debug, Clone, Default)]
pub struct RecordingFlags {
    /// Which topics are which stream: `object=/topic,tip=/topic[,wrench=/topic][,contact=/topic]`
    /// (PoseStamped, TransformStamped or PoseWithCovarianceStamped poses, WrenchStamped,
    /// std_msgs/Bool). Default: the topics `simulate-push --format mcap` writes.
    #[arg(long)]
    pub topics: Option<String>,
    /// A mapping file (JSON) for recordings whose messages are not standard: per stream the
    /// topic and where its values are (docs/guide.md: *Robot recordings*).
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
    /// The pushing physics the estimator assumes (`measured`: the force sensor's direction
    /// where there is one, else `frictionless`).
    #[arg(long, value_enum, default_value = "measured")]
    pub physics: PhysicsChoice,
    /// σ of the contact-force direction factor (rad); 0 turns it off.
    #[arg(long, allow_negative_numbers = true, default_value_t = touchtrack_track::pushlog::DEFAULT_FORCE_DIRECTION_SIGMA)]
    pub force_direction_sigma: f64,
    /// Friction-cone half-angle of the force direction factor (rad): a force within it of the
    /// normal costs nothing.
    #[arg(long, allow_negative_numbers = true, default_value_t = 0.0)]
    pub friction_cone: f64,
    /// Coulomb μ of the force direction factor: the force leans `atan μ` off the normal
    /// towards the probe's slip while it slides; 0: along the normal.
    #[arg(long, allow_negative_numbers = true, default_value_t = touchtrack_track::pushlog::DEFAULT_FORCE_FRICTION)]
    pub force_friction: f64,
    /// Estimate that μ per log with the poses: σ of `ln μ`'s prior about `--force-friction`
    /// (0: μ fixed).
    #[arg(long, allow_negative_numbers = true, default_value_t = touchtrack_track::pushlog::DEFAULT_FORCE_FRICTION_LOG_SIGMA)]
    pub force_friction_sigma: f64,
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
    /// The limit surface: a uniform pressure's, exact or its ellipsoid, at the centroid and
    /// the shape's c; or with its centre of friction and c estimated with the poses
    /// (docs/guide.md: *Pushing logs*).
    #[arg(long, value_enum, default_value = "estimated-exact")]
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
    /// The exact surface of a uniform pressure over the footprint (a grid of supports), fixed.
    Exact,
    /// Its ellipsoid (the paper's), fixed.
    #[value(alias = "uniform")]
    Ellipsoid,
    /// The ellipsoid with its centre of friction and c slowly varying variables of the graph.
    Estimated,
    /// The exact surface with its centre of friction and c slowly varying variables.
    EstimatedExact,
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
pub(crate) const MAX_LOGS: usize = 100_000;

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

pub(crate) fn parse_pose(s: &str) -> Result<Pose2> {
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
    pub(crate) fn options(&self, outline: ObjectOutline, radius: f64) -> Result<LogTrackOptions> {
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
        if !(self.force_friction.is_finite() && (0.0..=2.0).contains(&self.force_friction)) {
            bail!(
                "--force-friction {}: expected μ in [0, 2]",
                self.force_friction
            );
        }
        o.force_friction = self.force_friction;
        if !(self.force_friction_sigma.is_finite()
            && (0.0..=5.0).contains(&self.force_friction_sigma))
        {
            bail!(
                "--force-friction-sigma {}: expected a σ of ln μ in [0, 5]",
                self.force_friction_sigma
            );
        }
        o.force_friction_log_sigma = self.force_friction_sigma;
        o.robust = self.robust.loss();
        if !(self.quasi_static_sigma.is_finite() && self.quasi_static_sigma > 0.0) {
            bail!(
                "--quasi-static-sigma {}: expected a positive number (m/s)",
                self.quasi_static_sigma
            );
        }
        o.quasi_static_per_second = self.quasi_static_sigma;
        use touchtrack_track::pushlog::LimitSurfaceShape;
        (o.limit_surface_shape, o.estimate_limit_surface) = match self.limit_surface {
            LimitSurfaceChoice::Exact => (LimitSurfaceShape::Exact, false),
            LimitSurfaceChoice::Ellipsoid => (LimitSurfaceShape::Ellipsoid, false),
            LimitSurfaceChoice::Estimated => (LimitSurfaceShape::Ellipsoid, true),
            LimitSurfaceChoice::EstimatedExact => (LimitSurfaceShape::Exact, true),
        };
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
