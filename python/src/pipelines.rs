//! The application layer's pipelines (`touchtrack-app`), as the command line runs them: train
//! the tactile models, evaluate every mode under the protocol and write the report. Each call
//! takes its subcommand's flags by keyword and builds the same configuration (the library's
//! `new` constructors hold the defaults); results come back as the dictionaries `--json`
//! prints.

use crate::err;
use pyo3::prelude::*;
use std::path::PathBuf;
use touchtrack_app::commands::{dataset, eval, fit as fitting, import, pushlog, train};

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(train_features, m)?)?;
    m.add_function(wrap_pyfunction!(train_transform, m)?)?;
    m.add_function(wrap_pyfunction!(evaluate, m)?)?;
    m.add_function(wrap_pyfunction!(fit, m)?)?;
    m.add_function(wrap_pyfunction!(track_log, m)?)?;
    m.add_function(wrap_pyfunction!(import_gel, m)?)?;
    Ok(())
}

/// A pipeline's error, its causes on one line, as the command line prints it.
fn app_err(e: anyhow::Error) -> PyErr {
    err(touchtrack_app::error_message(&e))
}

/// A report as JSON → the Python object `json.loads` makes of it.
fn to_python(py: Python<'_>, text: serde_json::Result<String>) -> PyResult<PyObject> {
    let text = text.map_err(err)?;
    Ok(py.import("json")?.call_method1("loads", (text,))?.unbind())
}

/// A choice given by name, as the command line spells it (`"beta-nll"`, `"no-tactile"`).
fn choice<T: clap::ValueEnum>(what: &str, name: &str) -> PyResult<T> {
    T::from_str(name, true).map_err(|_| {
        let names: Vec<String> = T::value_variants()
            .iter()
            .filter_map(|v| v.to_possible_value().map(|p| p.get_name().to_string()))
            .collect();
        err(format!(
            "{what} {name:?}: expected one of {}",
            names.join(", ")
        ))
    })
}

/// Trains the keypoint auto-encoder on `data`'s train split (validated on its validation
/// split) into `out`, as `touchtrack train features`; returns its report.
#[pyfunction]
#[pyo3(signature = (data, out, *, epochs=None, preset=None, keypoints=None, seed=1, force=false))]
#[allow(clippy::too_many_arguments)]
fn train_features(
    py: Python<'_>,
    data: PathBuf,
    out: PathBuf,
    epochs: Option<usize>,
    preset: Option<String>,
    keypoints: Option<usize>,
    seed: u64,
    force: bool,
) -> PyResult<PyObject> {
    let args = train::FeaturesArgs {
        epochs,
        preset: match preset {
            Some(p) => choice("preset", &p)?,
            None => train::Preset::Fast,
        },
        keypoints: keypoints.unwrap_or(1),
        seed,
        force,
        json: true,
        ..train::FeaturesArgs::new(data, out)
    };
    let report = py
        .allow_threads(|| train::features_model(&args, true))
        .map_err(app_err)?;
    to_python(py, serde_json::to_string(&report))
}

/// Trains a transform network on `data` into `out`, as `touchtrack train transform`:
/// `features` `"keypoint"` (with `feature_model`, the auto-encoder folder) or `"ellipse"`;
/// returns its report (validation figures, the class-from-image classifier's).
#[pyfunction]
#[pyo3(signature = (data, out, *, features="keypoint", feature_model=None, model=None, epochs=None, seed=1, class_free=false, force=false))]
#[allow(clippy::too_many_arguments)]
fn train_transform(
    py: Python<'_>,
    data: PathBuf,
    out: PathBuf,
    features: &str,
    feature_model: Option<PathBuf>,
    model: Option<String>,
    epochs: Option<usize>,
    seed: u64,
    class_free: bool,
    force: bool,
) -> PyResult<PyObject> {
    let defaults = train::TransformArgs::new(data, choice("features", features)?, out);
    let args = train::TransformArgs {
        feature_model,
        model: match model {
            Some(m) => choice("model", &m)?,
            None => defaults.model,
        },
        epochs: epochs.unwrap_or(defaults.epochs),
        seed,
        class_free,
        force,
        json: true,
        ..defaults
    };
    let report = py
        .allow_threads(|| train::transform_model(&args, true))
        .map_err(app_err)?;
    to_python(py, serde_json::to_string(&report))
}

/// Evaluates tracking modes on `data`'s `split` with `model` and writes the HTML report, the
/// plots and `metrics.json` into `out`, as `touchtrack eval`; returns the metrics. `modes`
/// from `"no-tactile"`, `"const"`, `"learnt"`, `"oracle"` (default: all); `params` a fitted
/// `tracker.json`.
#[pyfunction]
#[pyo3(signature = (data, out, *, model=None, modes=None, split="test", params=None, max_sequences=0, seed=0, force=false))]
#[allow(clippy::too_many_arguments)]
fn evaluate(
    py: Python<'_>,
    data: PathBuf,
    out: PathBuf,
    model: Option<PathBuf>,
    modes: Option<Vec<String>>,
    split: &str,
    params: Option<PathBuf>,
    max_sequences: usize,
    seed: u64,
    force: bool,
) -> PyResult<PyObject> {
    let modes = modes
        .unwrap_or_default()
        .iter()
        .map(|m| choice("mode", m))
        .collect::<PyResult<Vec<eval::ModeName>>>()?;
    let defaults = eval::EvalArgs::new(data, out);
    let args = eval::EvalArgs {
        modes,
        run: eval::RunOptions {
            model,
            params,
            split: choice("split", split)?,
            max_sequences,
            seed,
            force,
            json: true,
            ..defaults.run
        },
        ..defaults
    };
    let metrics = py
        .allow_threads(|| eval::evaluate(&args, true))
        .map_err(app_err)?;
    to_python(py, serde_json::to_string(&metrics.to_json()))
}

/// Fits the tracker's weights θ and writes them to `out` (`tracker.json`), as `touchtrack fit`;
/// returns the file's contents. Either a gel dataset (`data`: its train split fits the physics,
/// its validation split selects; `model` adds the tactile temperature) or push logs with motion
/// capture (`logs`: files or folders, the last ⌈n/4⌉ validating unless `validation` names
/// them; `calib` a rig calibration applied first; `shape`, `size` and `probe_radius` where a
/// recording does not say what was pushed; `topics` or a `mapping` file as for `track-log`).
/// `shape`, `size` and `topics` also read gel recordings (`data="run.mcap"`) as `evaluate`
/// does. A keyword of the other kind of input is refused by name.
#[pyfunction]
#[pyo3(signature = (out, *, data=None, model=None, logs=None, validation=None, calib=None, shape=None, size=None, probe_radius=None, topics=None, mapping=None, max_rounds=None, max_sequences=0, force=false))]
#[allow(clippy::too_many_arguments)]
fn fit(
    py: Python<'_>,
    out: PathBuf,
    data: Option<PathBuf>,
    model: Option<PathBuf>,
    logs: Option<Vec<PathBuf>>,
    validation: Option<Vec<PathBuf>>,
    calib: Option<PathBuf>,
    shape: Option<String>,
    size: Option<String>,
    probe_radius: Option<f64>,
    topics: Option<String>,
    mapping: Option<PathBuf>,
    max_rounds: Option<usize>,
    max_sequences: usize,
    force: bool,
) -> PyResult<PyObject> {
    let defaults = match (data, logs) {
        (Some(d), None) => fitting::FitArgs::on_dataset(d, out),
        (None, Some(l)) if !l.is_empty() => fitting::FitArgs::on_logs(l, out),
        _ => {
            return Err(err(
                "fit: give one of data= (a gel dataset) and logs= (push logs)",
            ))
        }
    };
    let args = fitting::FitArgs {
        model,
        validation: validation.unwrap_or_default(),
        calib,
        object: object_flags(shape, size, probe_radius)?,
        recording: pushlog::RecordingFlags { topics, mapping },
        max_rounds: max_rounds.unwrap_or(defaults.max_rounds),
        max_sequences,
        force,
        json: true,
        ..defaults
    };
    let file = py.allow_threads(|| fitting::fit(&args)).map_err(app_err)?;
    to_python(py, Ok(file.to_json()))
}

/// Tracks recorded pushes (push-log or MIT Push JSON, MCAP recordings, ROS 1 bags; files or
/// folders) against their motion capture beside the open-loop and glued baselines, and writes
/// `out` as `touchtrack track-log` does; returns `summary.json`'s contents (`n_scored`,
/// `n_failed`, one entry per log with its `metrics` or `error`, the per-method summary). Only
/// a batch in which no log could be tracked is an error. `params` a fitted `tracker.json`
/// (refused on its own logs unless `allow_overlap`), `calib` a rig calibration; `contact` and
/// `physics` as the flags take them; `topics` or a `mapping` file for MCAP and bags.
#[pyfunction]
#[pyo3(signature = (logs, out, *, params=None, allow_overlap=false, calib=None, contact=None, physics=None, shape=None, size=None, probe_radius=None, topics=None, mapping=None, mcap=false, force=false))]
#[allow(clippy::too_many_arguments)]
fn track_log(
    py: Python<'_>,
    logs: Vec<PathBuf>,
    out: PathBuf,
    params: Option<PathBuf>,
    allow_overlap: bool,
    calib: Option<PathBuf>,
    contact: Option<String>,
    physics: Option<String>,
    shape: Option<String>,
    size: Option<String>,
    probe_radius: Option<f64>,
    topics: Option<String>,
    mapping: Option<PathBuf>,
    mcap: bool,
    force: bool,
) -> PyResult<PyObject> {
    let defaults = pushlog::TrackLogArgs::new(logs, out);
    let args = pushlog::TrackLogArgs {
        calib,
        mcap,
        force,
        recording: pushlog::RecordingFlags { topics, mapping },
        object: object_flags(shape, size, probe_radius)?,
        estimator: pushlog::LogEstimatorFlags {
            params,
            allow_overlap,
            contact: match contact {
                Some(c) => choice("contact", &c)?,
                None => defaults.estimator.contact,
            },
            physics: match physics {
                Some(p) => choice("physics", &p)?,
                None => defaults.estimator.physics,
            },
            ..defaults.estimator.clone()
        },
        ..defaults
    };
    let batch = py
        .allow_threads(|| pushlog::track_logs(&args))
        .map_err(app_err)?;
    to_python(py, serde_json::to_string(&batch.json))
}

/// The object and probe flags from keywords.
fn object_flags(
    shape: Option<String>,
    size: Option<String>,
    probe_radius: Option<f64>,
) -> PyResult<pushlog::ObjectFlags> {
    Ok(pushlog::ObjectFlags {
        shape: shape.map(|s| choice("shape", &s)).transpose()?,
        size,
        probe_radius,
        ..Default::default()
    })
}

/// Imports gel recordings (ROS 1 bags or MCAP files) as a seq-layout dataset at `out`, as
/// `touchtrack import-gel`: `topics` `"image=/a,sensor=/b,object=/c[,contact=/d]"`, the
/// object's `shape` (`"disc"`, `"rect"`, `"ellip"`) and `size` (`"0.088"`, `"0.2x0.1"`);
/// returns one dict per recording (frames, contact frames, episodes, rate, notes).
#[pyfunction]
#[pyo3(signature = (recordings, out, *, topics, shape, size, contact_class=None, force=false))]
#[allow(clippy::too_many_arguments)]
fn import_gel(
    py: Python<'_>,
    recordings: Vec<PathBuf>,
    out: PathBuf,
    topics: &str,
    shape: &str,
    size: &str,
    contact_class: Option<String>,
    force: bool,
) -> PyResult<PyObject> {
    let shape: dataset::ShapeName = choice("shape", shape)?;
    let args = import::ImportGelArgs {
        contact_class,
        force,
        ..import::ImportGelArgs::new(recordings, topics, shape, size, out)
    };
    let report = py
        .allow_threads(|| import::import(&args))
        .map_err(app_err)?;
    to_python(py, serde_json::to_string(&report))
}
