//! The application layer's pipelines (`touchtrack-app`), as the command line runs them: train
//! the tactile models, evaluate every mode under the protocol and write the report. Each call
//! takes the same flags as its subcommand, by keyword, with the same defaults; results come
//! back as the dictionaries `--json` prints.

use crate::err;
use pyo3::prelude::*;
use std::ffi::OsString;
use std::path::PathBuf;
use touchtrack_app::commands::{args_with, eval, train};

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(train_features, m)?)?;
    m.add_function(wrap_pyfunction!(train_transform, m)?)?;
    m.add_function(wrap_pyfunction!(evaluate, m)?)?;
    Ok(())
}

/// A pipeline's error, its causes on one line, as the command line prints it.
fn app_err(e: anyhow::Error) -> PyErr {
    err(touchtrack_app::error_message(&e))
}

/// `serde_json` value → the Python object `json.loads` makes of it.
fn to_python(py: Python<'_>, v: &serde_json::Value) -> PyResult<PyObject> {
    let text = serde_json::to_string(v).map_err(err)?;
    Ok(py.import("json")?.call_method1("loads", (text,))?.unbind())
}

/// Flags: `--name value` for each given value, `--name` for each true switch.
fn flags(values: &[(&str, Option<String>)], switches: &[(&str, bool)]) -> Vec<OsString> {
    let mut argv = Vec::new();
    for (name, v) in values {
        if let Some(v) = v {
            argv.push(OsString::from(format!("--{name}")));
            argv.push(OsString::from(v));
        }
    }
    for (name, on) in switches {
        if *on {
            argv.push(OsString::from(format!("--{name}")));
        }
    }
    argv
}

fn path(p: &std::path::Path) -> Option<String> {
    Some(p.display().to_string())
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
    let argv = flags(
        &[
            ("data", path(&data)),
            ("out", path(&out)),
            ("epochs", epochs.map(|e| e.to_string())),
            ("preset", preset),
            ("keypoints", keypoints.map(|k| k.to_string())),
            ("seed", Some(seed.to_string())),
        ],
        &[("force", force)],
    );
    let args: train::FeaturesArgs = args_with(argv).map_err(app_err)?;
    let report = py
        .allow_threads(|| train::features_model(&args, true))
        .map_err(app_err)?;
    to_python(py, &report)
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
    let argv = flags(
        &[
            ("data", path(&data)),
            ("out", path(&out)),
            ("features", Some(features.to_string())),
            ("feature-model", feature_model.as_deref().and_then(path)),
            ("model", model),
            ("epochs", epochs.map(|e| e.to_string())),
            ("seed", Some(seed.to_string())),
        ],
        &[("class-free", class_free), ("force", force)],
    );
    let args: train::TransformArgs = args_with(argv).map_err(app_err)?;
    let report = py
        .allow_threads(|| train::transform_model(&args, true))
        .map_err(app_err)?;
    to_python(py, &report)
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
    let argv = flags(
        &[
            ("data", path(&data)),
            ("out", path(&out)),
            ("model", model.as_deref().and_then(path)),
            ("modes", modes.map(|m| m.join(","))),
            ("split", Some(split.to_string())),
            ("params", params.as_deref().and_then(path)),
            ("max-sequences", Some(max_sequences.to_string())),
            ("seed", Some(seed.to_string())),
        ],
        &[("force", force), ("json", true)],
    );
    let args: eval::EvalArgs = args_with(argv).map_err(app_err)?;
    let metrics = py
        .allow_threads(|| eval::evaluate(&args, true))
        .map_err(app_err)?;
    to_python(py, &metrics.to_json())
}
