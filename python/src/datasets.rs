//! Datasets into numpy (`read_dataset`), simulated datasets and pushing logs to disk
//! (`simulate`, `read_push_log`).

use crate::err;
use numpy::{PyArray1, PyArray2, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;
use touchtrack_data::{ObjectDescription, OpenOptions, Recording, SplitRule};
use touchtrack_geometry::{ObjectOutline, OutlineBase, Pose2, ShapeKind};

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(read_dataset, m)?)?;
    m.add_function(wrap_pyfunction!(simulate, m)?)?;
    m.add_function(wrap_pyfunction!(read_push_log, m)?)?;
    m.add_function(wrap_pyfunction!(read_image, m)?)?;
    Ok(())
}

fn poses<'py>(py: Python<'py>, p: &[Pose2]) -> Bound<'py, PyArray2<f64>> {
    let rows: Vec<Vec<f64>> = p.iter().map(|p| vec![p.x, p.y, p.theta]).collect();
    PyArray2::from_vec2(py, &rows).unwrap_or_else(|_| PyArray2::zeros(py, [0, 3], false))
}

fn shape_dict<'py>(py: Python<'py>, spec: &ObjectDescription) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("shape", &spec.shape)?;
    d.set_item("size_m", spec.size_m)?;
    d.set_item("radius_m", spec.radius_m)?;
    d.set_item("axes_m", spec.axes_m)?;
    d.set_item("vertices_m", spec.vertices_m.clone())?;
    d.set_item("corner_radius_m", spec.corner_radius_m)?;
    // Drop the fields this shape does not have.
    for k in [
        "size_m",
        "radius_m",
        "axes_m",
        "vertices_m",
        "corner_radius_m",
    ] {
        if d.get_item(k)?.is_some_and(|v| v.is_none()) {
            d.del_item(k)?;
        }
    }
    Ok(d)
}

fn recording<'py>(py: Python<'py>, r: &Recording) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let n = r.len();
    d.set_item("id", &r.id)?;
    d.set_item("source", r.source.display().to_string())?;
    d.set_item("layout", format!("{:?}", r.layout).to_lowercase())?;
    d.set_item("split", r.split.name())?;
    let outline = ObjectOutline::sharp(OutlineBase::Shape(r.shape));
    d.set_item(
        "shape",
        shape_dict(py, &ObjectDescription::of_outline(&outline))?,
    )?;
    d.set_item("rate_hz", r.rate_hz)?;
    let times: Vec<f64> = (0..n).map(|t| t as f64 / r.rate_hz).collect();
    d.set_item("times", PyArray1::from_vec(py, times))?;
    d.set_item("object", poses(py, &r.object))?;
    d.set_item("sensor", poses(py, &r.sensor))?;
    d.set_item("sensor_measured", poses(py, &r.sensor_measured))?;
    d.set_item("contact", PyArray1::from_vec(py, r.contact.clone()))?;
    let episode: Vec<i64> = r
        .episode
        .iter()
        .map(|e| e.map_or(-1, |e| e as i64))
        .collect();
    d.set_item("episode", PyArray1::from_vec(py, episode))?;
    let images: Vec<String> = r.images.iter().map(|p| p.display().to_string()).collect();
    d.set_item("images", images)?;
    d.set_item("sdf", r.sdf.as_ref().map(|p| p.display().to_string()))?;
    d.set_item("sensor_noise", r.sensor_noise)?;
    Ok(d)
}

/// Reads a dataset folder (our `seq` layout or the paper's, detected; `layout` forces
/// `"seq"` or `"paper"`) into a list of dicts, one per recording: `id`, `source`, `layout`,
/// `split`, `shape` (an object dict), `rate_hz`, `times` `(N,)`, `object`, `sensor`,
/// `sensor_measured` `(N, 3)`, `contact` `(N,)` bool, `episode` `(N,)` (−1 out of contact),
/// `images` (paths), `sdf` (path or None), `sensor_noise`.
#[pyfunction]
#[pyo3(signature = (path, layout=None, split_rule="2:1:1"))]
fn read_dataset<'py>(
    py: Python<'py>,
    path: PathBuf,
    layout: Option<&str>,
    split_rule: &str,
) -> PyResult<Vec<Bound<'py, PyDict>>> {
    let layout = match layout {
        None => None,
        Some("seq") => Some(touchtrack_data::Layout::Seq),
        Some("paper") => Some(touchtrack_data::Layout::Paper),
        Some(other) => return Err(err(format!("layout {other:?}: seq or paper"))),
    };
    let opts = OpenOptions {
        layout,
        shape: None,
        contact_class: None,
        split_rule: SplitRule::parse(split_rule).map_err(|e| err(format!("split_rule {e}")))?,
    };
    let ds = py
        .allow_threads(|| touchtrack_data::open(&path, &opts))
        .map_err(err)?;
    ds.recordings.iter().map(|r| recording(py, r)).collect()
}

/// Simulates a dataset into `out` as `touchtrack simulate` does (both layouts; the same seed
/// gives the same bytes). `shapes` from `"disc"`, `"rect"`, `"ellip"`; `world` `"ideal"`,
/// `"realistic"` or `"hard"`; `force` replaces an existing folder.
#[pyfunction]
#[pyo3(signature = (out, shapes=vec!["disc".to_string(), "rect".to_string(), "ellip".to_string()], sequences=10, steps=450, image_size=(64, 64), seed=0, world="realistic", split_rule="2:1:1", substeps=10, force=false))]
#[allow(clippy::too_many_arguments)]
fn simulate(
    py: Python<'_>,
    out: PathBuf,
    shapes: Vec<String>,
    sequences: usize,
    steps: usize,
    image_size: (u32, u32),
    seed: u64,
    world: &str,
    split_rule: &str,
    substeps: usize,
    force: bool,
) -> PyResult<()> {
    let kinds = shapes
        .iter()
        .map(|s| match s.as_str() {
            "disc" => Ok(ShapeKind::Disc),
            "rect" | "rectangle" => Ok(ShapeKind::Rect),
            "ellip" | "ellipse" => Ok(ShapeKind::Ellip),
            other => Err(err(format!("shape {other:?}: disc, rect or ellip"))),
        })
        .collect::<PyResult<Vec<_>>>()?;
    let world_level = match world {
        "ideal" => 0.0,
        "realistic" => 0.5,
        "hard" => 1.0,
        other => return Err(err(format!("world {other:?}: ideal, realistic or hard"))),
    };
    if kinds.is_empty()
        || !(1..=10_000).contains(&sequences)
        || !(60..=100_000).contains(&steps)
        || !(10..=1000).contains(&substeps)
        || image_size.0 == 0
        || image_size.1 == 0
    {
        return Err(err(
            "need a shape, 1–10000 sequences, 60–100000 steps, 10–1000 substeps, a non-empty image size",
        ));
    }
    let spec = touchtrack_sim::DatasetSpec {
        kinds,
        sequences,
        seed,
        steps,
        image_size,
        substeps,
        split_rule: SplitRule::parse(split_rule).map_err(|e| err(format!("split_rule {e}")))?,
        world_level,
    };
    let overwrite = touchtrack_io::Overwrite::from_force(force);
    py.allow_threads(|| -> Result<(), String> {
        let dir = touchtrack_io::OutputDir::create(&out, overwrite).map_err(|e| e.to_string())?;
        touchtrack_sim::write_dataset(dir.path(), &spec, &|| {}).map_err(|e| e.to_string())?;
        dir.commit().map_err(|e| e.to_string())?;
        Ok(())
    })
    .map_err(err)
}

/// Reads a pushing log — MIT Push JSON, our push log, an MCAP recording or a ROS 1 bag — into
/// a dict of arrays: `format`, `object` (dict or None), `probe_radius_m`, `tip_pose` and
/// `object_pose` `(N, 4)` of `t, x, y, theta`, `ft_wrench` `(N, 4)` of `t, fx, fy, tau`,
/// `contact` `(N, 2)` or None, and `notes` (what reading a recording assumed). A recording's
/// streams are named by `topics` as `track-log --topics` takes them
/// (`"object=/vicon/block,tip=/tip,wrench=/ft"`, `tf:FRAME` for a frame on `/tf`); without
/// it, the topics `simulate-push --format mcap|bag` writes.
#[pyfunction]
#[pyo3(signature = (path, topics=None))]
fn read_push_log<'py>(
    py: Python<'py>,
    path: PathBuf,
    topics: Option<&str>,
) -> PyResult<Bound<'py, PyDict>> {
    let recording = path.extension().is_some_and(|x| x == "mcap" || x == "bag");
    let (log, notes) = if recording {
        let topics = match topics {
            Some(t) => touchtrack_ros::pushlog::Topics::parse(t).map_err(err)?,
            None => touchtrack_ros::pushlog::Topics::written(),
        };
        let read = py
            .allow_threads(|| touchtrack_ros::pushlog::read_push_log(&path, &topics))
            .map_err(err)?;
        (read.log, read.notes)
    } else {
        if topics.is_some() {
            return Err(err(format!(
                "{}: topics name the streams of an .mcap or .bag recording, not of a JSON log",
                path.display()
            )));
        }
        (
            touchtrack_data::read_push_log(&path).map_err(err)?,
            Vec::new(),
        )
    };
    let d = PyDict::new(py);
    d.set_item("notes", notes)?;
    let rows = |p: &[(f64, Pose2)]| -> Vec<Vec<f64>> {
        p.iter().map(|(t, p)| vec![*t, p.x, p.y, p.theta]).collect()
    };
    let arr = |r: Vec<Vec<f64>>, w: usize| {
        PyArray2::from_vec2(py, &r).unwrap_or_else(|_| PyArray2::zeros(py, [0, w], false))
    };
    d.set_item("format", log.format.name())?;
    d.set_item(
        "object",
        log.object.as_ref().map(|o| shape_dict(py, o)).transpose()?,
    )?;
    d.set_item("probe_radius_m", log.probe_radius)?;
    d.set_item("tip_pose", arr(rows(&log.tip), 4))?;
    d.set_item("object_pose", arr(rows(&log.object_pose), 4))?;
    let w: Vec<Vec<f64>> = log
        .wrench
        .iter()
        .map(|(t, w)| vec![*t, w[0], w[1], w[2]])
        .collect();
    d.set_item("ft_wrench", arr(w, 4))?;
    let c = log.contact.as_ref().map(|c| {
        arr(
            c.iter()
                .map(|(t, f)| vec![*t, f64::from(u8::from(*f))])
                .collect(),
            2,
        )
    });
    d.set_item("contact", c)?;
    Ok(d)
}

/// Reads a PNG (a tactile image) as an `(H, W, 3)` uint8 array.
#[pyfunction]
fn read_image<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, numpy::PyArray3<u8>>> {
    let img = touchtrack_data::read_png(&path).map_err(err)?;
    let (w, h) = img.dimensions();
    let flat = PyArray1::from_vec(py, img.into_raw());
    flat.reshape([h as usize, w as usize, 3])
}
