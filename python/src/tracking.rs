//! `Tracker` (poses, contact and your own relative poses in), `TouchTracker` (tactile images
//! in), `StepResult`.

use crate::{err, pose, tuple};
use numpy::{PyArray2, PyReadonlyArray3};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use std::collections::HashMap;
use std::sync::Arc;
use touchtrack_data::ObjectDescription;
use touchtrack_geometry::{ObjectOutline, OutlineBase, Pose2, SdfGrid, Shape, ShapeKind};
use touchtrack_track::{
    ContactModel, RobustLoss, RoundProbe, SignedDistance, StepResult as RustStep,
    TactileConsistency, TactileMeasurement, TactileSource, TouchFrame, Tracker as RustTracker,
    TrackerConfig, TrackerFrame,
};

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<StepResult>()?;
    m.add_class::<Tracker>()?;
    m.add_class::<TouchTracker>()?;
    Ok(())
}

/// What one step did.
#[pyclass(frozen, get_all, module = "touchtrack")]
#[derive(Clone, Debug)]
pub struct StepResult {
    /// Estimated object pose `(x, y, theta)` at this step.
    pub pose: (f64, f64, f64),
    /// Whether the step was in contact (detected on the image by `TouchTracker`).
    pub contact: bool,
    /// Tactile factors added at this step.
    pub tactile_factors: usize,
    /// Whether the measured sensor pose was implausible and the prediction stood in for it.
    pub rejected_sensor: bool,
    /// Tactile measurements rejected as gross outliers.
    pub rejected_tactile: usize,
    /// The tactile stream disagreed with the physics and was down-weighted at this step
    /// (`tactile_check_deg`).
    pub tactile_flagged: bool,
    /// Marginal covariance of the pose `[x, y, theta]` (3×3 nested lists, tangent space), or
    /// `None` when the solver cannot read it off the Bayes tree's root.
    pub covariance: Option<[[f64; 3]; 3]>,
    /// Wall time of the incremental update (s).
    pub update_seconds: f64,
    /// Variables relinearised by the update.
    pub relinearized: usize,
    /// Variables re-eliminated by the update.
    pub reeliminated: usize,
}

#[pymethods]
impl StepResult {
    fn __repr__(&self) -> String {
        let py_bool = |b: bool| if b { "True" } else { "False" };
        format!(
            "StepResult(pose=({:.6}, {:.6}, {:.6}), contact={}, tactile_factors={}, \
             rejected_sensor={}, update_seconds={:.2e})",
            self.pose.0,
            self.pose.1,
            self.pose.2,
            py_bool(self.contact),
            self.tactile_factors,
            py_bool(self.rejected_sensor),
            self.update_seconds
        )
    }
}

impl From<RustStep> for StepResult {
    fn from(s: RustStep) -> Self {
        StepResult {
            pose: tuple(&s.object),
            contact: s.contact,
            tactile_factors: s.tactile_factors,
            rejected_sensor: s.rejected_sensor,
            rejected_tactile: s.rejected_tactile,
            tactile_flagged: s.tactile_flagged,
            covariance: s.covariance,
            update_seconds: s.seconds,
            relinearized: s.relinearized,
            reeliminated: s.reeliminated,
        }
    }
}

/// The object from a paper shape name (`"disc"`, `"rect"`, `"ellip"`) or a description dict
/// (`{"shape": "rect", "size_m": [w, h]}`, `"disc"` + `radius_m`, `"ellip"` + `axes_m`,
/// `"polygon"` + `vertices_m`, optional `corner_radius_m`).
pub fn outline_of(shape: &Bound<'_, PyAny>) -> PyResult<ObjectOutline> {
    if let Ok(name) = shape.extract::<String>() {
        let kind = match name.as_str() {
            "disc" => ShapeKind::Disc,
            "rect" | "rectangle" => ShapeKind::Rect,
            "ellip" | "ellipse" => ShapeKind::Ellip,
            other => {
                return Err(err(format!(
                    "shape {other:?}: a paper shape name is disc, rect or ellip; give other \
                     objects as a dict, e.g. {{\"shape\": \"polygon\", \"vertices_m\": [...]}}"
                )))
            }
        };
        return Ok(ObjectOutline::sharp(OutlineBase::Shape(Shape::paper(kind))));
    }
    let dict = shape
        .downcast::<PyDict>()
        .map_err(|_| err("shape must be a name or a dict"))?;
    let get = |k: &str| dict.get_item(k).ok().flatten();
    let spec = ObjectDescription {
        shape: get("shape")
            .ok_or_else(|| err("the shape dict needs \"shape\""))?
            .extract()?,
        size_m: get("size_m").map(|v| v.extract()).transpose()?,
        radius_m: get("radius_m").map(|v| v.extract()).transpose()?,
        axes_m: get("axes_m").map(|v| v.extract()).transpose()?,
        vertices_m: get("vertices_m").map(|v| v.extract()).transpose()?,
        corner_radius_m: get("corner_radius_m").map(|v| v.extract()).transpose()?,
        ..ObjectDescription::default()
    };
    spec.outline().map_err(|e| err(format!("shape: {e}")))
}

/// The keyword arguments every tracker takes.
const CONFIG_KEYS: &[&str] = &[
    "params",
    "sensor_noise",
    "tactile_sigma",
    "quasi_static_sigma",
    "quasi_static_per_second",
    "sdf_sigma",
    "first_pose_sigma",
    "at_rest_sigma",
    "tactile_k",
    "full_tactile",
    "relinearize_threshold",
    "relinearize_skip",
    "gate",
    "fixed_lag_steps",
    "probe_radius",
    "contact_model",
    "force_direction_sigma",
    "force_friction",
    "force_friction_log_sigma",
    "friction",
    "gel_friction",
    "robust",
    "tactile_check_deg",
    "limit_surface",
    "c",
];

/// `limit_surface="exact"` (a probe's pushing factors on the exact limit surface of a uniform
/// pressure over `outline`, as `track-log` has them) or `"ellipsoid"` (the default).
fn limit_surface_of(
    outline: &ObjectOutline,
    cfg: &TrackerConfig,
    config: Option<&Bound<'_, PyDict>>,
) -> PyResult<Option<touchtrack_track::SupportLimitSurface>> {
    let Some(v) = config.and_then(|d| d.get_item("limit_surface").ok().flatten()) else {
        return Ok(None);
    };
    match v.extract::<String>()?.as_str() {
        "ellipsoid" => Ok(None),
        "exact" => match cfg.probe {
            Some(p)
                if touchtrack_track::pushlog::LimitSurfaceShape::Exact.applies_to(p.contact) =>
            {
                Ok(touchtrack_track::SupportLimitSurface::uniform(
                    outline,
                    touchtrack_track::pushlog::SUPPORT_GRID_CELLS,
                ))
            }
            _ => Err(err(
                "limit_surface=\"exact\" needs probe_radius and a contact_model other than sliding",
            )),
        },
        other => Err(err(format!("limit_surface {other:?}: exact or ellipsoid"))),
    }
}

/// The tracker settings from `**config` on top of the defaults for `c`.
fn config_of(c: f64, config: Option<&Bound<'_, PyDict>>) -> PyResult<TrackerConfig> {
    let mut cfg = TrackerConfig::new(c);
    let Some(d) = config else {
        return Ok(cfg);
    };
    for (k, _) in d.iter() {
        let k: String = k.extract()?;
        if !CONFIG_KEYS.contains(&k.as_str()) {
            return Err(err(format!(
                "unknown tracker setting {k:?} (one of {})",
                CONFIG_KEYS.join(", ")
            )));
        }
    }
    let get = |k: &str| d.get_item(k).ok().flatten();
    if let Some(v) = get("c") {
        let c: f64 = v.extract()?;
        cfg.c_squared = c * c;
    }
    if let Some(v) = get("probe_radius") {
        let model = match get("contact_model") {
            None => ContactModel::Frictionless,
            Some(m) => match m.extract::<String>()?.as_str() {
                "frictionless" => ContactModel::Frictionless,
                "sticking" => ContactModel::Sticking,
                "measured" => ContactModel::Measured,
                "sliding" => ContactModel::Sliding,
                other => {
                    return Err(err(format!(
                        "contact_model {other:?}: frictionless, sticking, measured or sliding"
                    )))
                }
            },
        };
        let probe = RoundProbe {
            radius: v.extract()?,
            contact: model,
            force_direction_sigma: get("force_direction_sigma")
                .map(|v| v.extract())
                .transpose()?,
            friction_cone: 0.0,
            force_friction: get("force_friction")
                .map(|v| v.extract())
                .transpose()?
                .unwrap_or(0.0),
            force_friction_log_sigma: get("force_friction_log_sigma")
                .map(|v| v.extract())
                .transpose()?
                .unwrap_or(0.0),
            friction: get("friction")
                .map(|v| v.extract())
                .transpose()?
                .unwrap_or(0.2),
            centre: [0.0; 2],
        };
        let c = cfg.c_squared.sqrt();
        cfg = TrackerConfig {
            c_squared: cfg.c_squared,
            ..TrackerConfig::for_probe(c, probe)
        };
    }
    if let Some(v) = get("sensor_noise") {
        cfg = cfg.with_sensor_noise(v.extract::<[f64; 2]>()?);
    }
    let s = &mut cfg.sigmas;
    if let Some(v) = get("tactile_sigma") {
        s.tactile = v.extract()?;
    }
    if let Some(v) = get("quasi_static_sigma") {
        s.quasi_static = v.extract()?;
    }
    if let Some(v) = get("quasi_static_per_second") {
        s.quasi_static_per_second = v.extract()?;
    }
    if let Some(v) = get("sdf_sigma") {
        s.sdf = v.extract()?;
    }
    if let Some(v) = get("first_pose_sigma") {
        s.first_pose = v.extract()?;
    }
    if let Some(v) = get("at_rest_sigma") {
        s.at_rest = v.extract()?;
    }
    if let Some(v) = get("tactile_k") {
        cfg.tactile_k = v.extract()?;
    }
    if let Some(v) = get("full_tactile") {
        cfg.full_tactile = v.extract()?;
    }
    if let Some(v) = get("relinearize_threshold") {
        cfg.relinearize_threshold = v.extract()?;
    }
    if let Some(v) = get("relinearize_skip") {
        cfg.relinearize_skip = v.extract()?;
    }
    if let Some(v) = get("gate") {
        if !v.extract::<bool>()? {
            cfg.gate = None;
        }
    }
    if let Some(v) = get("fixed_lag_steps") {
        cfg.fixed_lag_steps = v.extract()?;
    }
    if let Some(v) = get("gel_friction") {
        cfg.gel_friction = v.extract()?;
    }
    if let Some(v) = get("robust") {
        cfg.robust = match v.extract::<String>()?.as_str() {
            "none" => RobustLoss::None,
            "huber" => RobustLoss::HUBER,
            "cauchy" => RobustLoss::CAUCHY,
            other => return Err(err(format!("robust {other:?}: none, huber or cauchy"))),
        };
    }
    if let Some(v) = get("tactile_check_deg") {
        let deg: f64 = v.extract()?;
        if !(deg.is_finite() && (0.0..=180.0).contains(&deg)) {
            return Err(err(format!("tactile_check_deg {deg}: expected 0 to 180")));
        }
        cfg.consistency = (deg > 0.0).then(|| TactileConsistency {
            threshold: deg.to_radians(),
            ..Default::default()
        });
    }
    // θ from `touchtrack fit` multiplies whatever the other keys set.
    if let Some(v) = get("params") {
        let path: std::path::PathBuf = v.extract()?;
        let file =
            touchtrack_data::TrackerParamsFile::read(&path).map_err(|e| err(e.to_string()))?;
        touchtrack_track::params::apply(&file.params, &mut cfg);
    }
    Ok(cfg)
}

/// Relative poses given from Python for the step being added.
struct Provided {
    step: usize,
    by_step: HashMap<usize, (TactileMeasurement, Option<[f64; 3]>)>,
}

impl TactileSource for Provided {
    fn measure(&mut self, i: usize, j: usize) -> Option<TactileMeasurement> {
        (j == self.step)
            .then(|| self.by_step.get(&i).map(|m| m.0))
            .flatten()
    }
    fn sigma(&self, i: usize, j: usize) -> Option<[f64; 3]> {
        (j == self.step)
            .then(|| self.by_step.get(&i).and_then(|m| m.1))
            .flatten()
    }
}

fn provided(step: usize, rel: Option<&Bound<'_, PyList>>) -> PyResult<Provided> {
    let mut by_step = HashMap::new();
    for item in rel.into_iter().flat_map(|l| l.iter()) {
        // (i, theta) | (i, (x, y, theta)) | (i, measurement, (sx, sy, stheta)).
        let parts: Vec<Bound<'_, PyAny>> = item.try_iter()?.collect::<PyResult<_>>()?;
        let (i, m, sigma) = match parts.as_slice() {
            [i, m] => (i, m, None),
            [i, m, s] => (i, m, Some(s.extract::<[f64; 3]>()?)),
            _ => {
                return Err(err(
                    "relative_poses: each item is (i, theta), (i, (x, y, theta)) or \
                     (i, measurement, (sx, sy, stheta))",
                ))
            }
        };
        let i: usize = i.extract()?;
        if i >= step {
            return Err(err(format!(
                "relative_poses: step {i} is not before the step being added ({step})"
            )));
        }
        let m = match m.extract::<f64>() {
            Ok(theta) => TactileMeasurement::Rotation(theta),
            Err(_) => TactileMeasurement::Full(pose(m.extract()?, "relative pose")?),
        };
        by_step.insert(i, (m, sigma));
    }
    Ok(Provided { step, by_step })
}

fn trajectory_array<'py>(py: Python<'py>, poses: &[Pose2]) -> Bound<'py, PyArray2<f64>> {
    let rows: Vec<Vec<f64>> = poses.iter().map(|p| vec![p.x, p.y, p.theta]).collect();
    // Rows of three: always rectangular.
    PyArray2::from_vec2(py, &rows).unwrap_or_else(|_| PyArray2::zeros(py, [0, 3], false))
}

/// The online estimator of a pushed object's pose, for callers that bring their own contact
/// flags and relative poses (a tactile model of their own, or none).
///
/// `Tracker(shape, initial_pose, sdf=None, **config)`: `shape` is a paper shape name or an
/// object dict; `sdf` an optional SDF grid JSON (the paper's format) used in place of the exact
/// outline; `config` any of `sensor_noise=(xy, theta)`, `tactile_sigma=(sx, sy, stheta)`,
/// `quasi_static_sigma`, `quasi_static_per_second`, `sdf_sigma`, `first_pose_sigma`,
/// `at_rest_sigma`, `tactile_k=(kmin, kmax)`, `full_tactile`, `relinearize_threshold`,
/// `relinearize_skip`, `gate`, `fixed_lag_steps`, `probe_radius`, `contact_model`
/// (`frictionless`, `sticking`, `measured`, `sliding`), `force_direction_sigma`,
/// `force_friction` (Coulomb μ of the force direction's slip-signed lean; 0 or absent: none),
/// `force_friction_log_sigma` (estimate that μ with the poses, σ of `ln μ`'s prior; 0: fixed), `friction`
/// (μ of a sliding probe), `gel_friction` (μ of the gel's sliding contact; absent: sticking),
/// `robust` (`none`, `huber`, `cauchy`), `tactile_check_deg` (the tactile consistency check's
/// threshold; 0 or absent: off), `limit_surface` (`ellipsoid`, or `exact` for a probe: the
/// exact surface of a uniform pressure), `c`, `params` (a `tracker.json` from `touchtrack fit`: its θ
/// multiplies the rest; `fixed_lag_steps` is 500 unless given, `None` smooths everything).
#[pyclass(module = "touchtrack")]
pub struct Tracker {
    inner: RustTracker,
}

#[pymethods]
impl Tracker {
    #[new]
    #[pyo3(signature = (shape, initial_pose, sdf=None, **config))]
    fn new(
        shape: &Bound<'_, PyAny>,
        initial_pose: (f64, f64, f64),
        sdf: Option<std::path::PathBuf>,
        config: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let outline = outline_of(shape)?;
        let mut cfg = config_of(outline.limit_surface_ratio(), config)?;
        cfg.limit_surface = limit_surface_of(&outline, &cfg, config)?;
        let field: Arc<dyn SignedDistance> = match sdf {
            Some(path) => Arc::new(SdfGrid::read_json(&path).map_err(err)?),
            None => Arc::new(outline),
        };
        let inner =
            RustTracker::new(cfg, field, pose(initial_pose, "initial_pose")?).map_err(err)?;
        Ok(Tracker { inner })
    }

    /// Adds one frame: the measured sensor (pusher) pose, its time, whether it touches the
    /// object, and the relative poses `T_ij` measured from earlier steps `i` to this one:
    /// `[(i, theta), (i, (x, y, theta)), (i, (x, y, theta), (sx, sy, stheta)), …]`.
    /// `force` is the force on the object `(fx, fy)` (world) for a probe with measured
    /// physics. Returns the step's `StepResult`.
    #[pyo3(signature = (sensor_pose, time, contact, relative_poses=None, new_episode=false, force=None))]
    #[allow(clippy::too_many_arguments)] // Python keyword arguments
    fn step(
        &mut self,
        py: Python<'_>,
        sensor_pose: (f64, f64, f64),
        time: f64,
        contact: bool,
        relative_poses: Option<&Bound<'_, PyList>>,
        new_episode: bool,
        force: Option<(f64, f64)>,
    ) -> PyResult<StepResult> {
        let frame = TrackerFrame {
            sensor: Pose2::new(sensor_pose.0, sensor_pose.1, sensor_pose.2),
            contact,
            time,
            new_episode,
        };
        let mut source = provided(self.inner.steps(), relative_poses)?;
        let force = force.map(|f| touchtrack_geometry::Vector2::new(f.0, f.1));
        let inner = &mut self.inner;
        let step = py
            .allow_threads(|| inner.step_with_force(&frame, &mut source, force))
            .map_err(err)?;
        Ok(step.into())
    }

    /// The smoothed object trajectory so far, `(N, 3)`: `x, y, theta` per step.
    fn trajectory<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        trajectory_array(py, &self.inner.trajectory())
    }

    /// The batch reference: Levenberg-Marquardt to convergence on every factor so far, `(N, 3)`.
    fn batch_trajectory<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let inner = &self.inner;
        let poses = py.allow_threads(|| inner.batch_trajectory()).map_err(err)?;
        Ok(trajectory_array(py, &poses))
    }

    /// Steps added.
    #[getter]
    fn steps(&self) -> usize {
        self.inner.steps()
    }
}

/// Tracking from raw tactile frames with a trained model (`touchtrack train transform`):
/// contact detection on the image (calibrated on the first frames, which must not touch),
/// features, tactile factors and the incremental update.
///
/// `TouchTracker(shape, model_dir, initial_pose, **config)` with the same `config` keywords as
/// `Tracker`.
#[pyclass(module = "touchtrack")]
pub struct TouchTracker {
    inner: touchtrack_track::TouchTracker,
}

#[pymethods]
impl TouchTracker {
    #[new]
    #[pyo3(signature = (shape, model_dir, initial_pose, **config))]
    fn new(
        shape: &Bound<'_, PyAny>,
        model_dir: std::path::PathBuf,
        initial_pose: (f64, f64, f64),
        config: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let outline = outline_of(shape)?;
        let OutlineBase::Shape(shape) = outline.base() else {
            return Err(err(
                "TouchTracker tracks the paper's shapes (disc, rect, ellip)",
            ));
        };
        let cfg = config_of(shape.limit_surface_ratio(), config)?;
        let model = touchtrack_learn::model::TactileModel::load(&model_dir, None).map_err(err)?;
        let inner = touchtrack_track::TouchTracker::new(
            cfg,
            *shape,
            Arc::new(model),
            pose(initial_pose, "initial_pose")?,
        )
        .map_err(err)?;
        Ok(TouchTracker { inner })
    }

    /// Adds one frame: the tactile image `(H, W, 3)` uint8, the measured sensor pose, its
    /// time and optionally the contact class (`"disc"`, `"rect-edges"`, `"rect-corners"`,
    /// `"ellip"`).
    #[pyo3(signature = (image, sensor_pose, time, cls=None))]
    fn step(
        &mut self,
        py: Python<'_>,
        image: PyReadonlyArray3<'_, u8>,
        sensor_pose: (f64, f64, f64),
        time: f64,
        cls: Option<String>,
    ) -> PyResult<StepResult> {
        let a = image.as_array();
        let (h, w, ch) = a.dim();
        if ch != 3 || h == 0 || w == 0 {
            return Err(err(format!(
                "image: expected (H, W, 3) uint8, got {:?}",
                a.dim()
            )));
        }
        let raw: Vec<u8> = a.iter().copied().collect();
        let img = image::RgbImage::from_raw(w as u32, h as u32, raw)
            .ok_or_else(|| err("image: size does not match its data"))?;
        let class = cls
            .map(|c| {
                touchtrack_data::ContactClass::parse(&c).ok_or_else(|| {
                    err(format!(
                        "cls {c:?}: disc, rect-edges, rect-corners or ellip"
                    ))
                })
            })
            .transpose()?;
        let frame = TouchFrame {
            image: &img,
            sensor: Pose2::new(sensor_pose.0, sensor_pose.1, sensor_pose.2),
            time,
            class,
        };
        let inner = &mut self.inner;
        let step = py.allow_threads(|| inner.step(&frame)).map_err(err)?;
        Ok(step.into())
    }

    /// The smoothed object trajectory so far, `(N, 3)`.
    fn trajectory<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        trajectory_array(py, &self.inner.tracker().trajectory())
    }

    /// Steps added.
    #[getter]
    fn steps(&self) -> usize {
        self.inner.tracker().steps()
    }
}
