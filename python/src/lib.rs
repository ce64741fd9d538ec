//! Python bindings of touchtrack (module `touchtrack._touchtrack`, re-exported by the
//! `touchtrack` package): the trackers, the solvers and the datasets, numpy in and out, and the
//! application layer's pipelines (train, evaluate and report) as the command line runs them.
//!
//! Every error of the libraries becomes a `touchtrack.TouchtrackError` with the same message;
//! nothing here unwraps what a caller passes. Solves, tracking steps and simulation run with the
//! GIL released.

mod datasets;
mod pipelines;
mod solvers;
mod tracking;

use pyo3::create_exception;
use pyo3::prelude::*;
use touchtrack_geometry::Pose2;

create_exception!(
    _touchtrack,
    TouchtrackError,
    pyo3::exceptions::PyException,
    "An error of touchtrack (bad input, a file that cannot be read or written, a solver failure)."
);

/// The library error as a Python exception, same message.
pub(crate) fn err(e: impl std::fmt::Display) -> PyErr {
    TouchtrackError::new_err(e.to_string())
}

/// A pose from `(x, y, theta)`, refusing non-finite values.
pub(crate) fn pose(p: (f64, f64, f64), what: &str) -> PyResult<Pose2> {
    let pose = Pose2::new(p.0, p.1, p.2);
    if !pose.is_finite() {
        return Err(err(format!("{what} {p:?} is not finite")));
    }
    Ok(pose)
}

/// `(x, y, theta)` of a pose.
pub(crate) fn tuple(p: &Pose2) -> (f64, f64, f64) {
    (p.x, p.y, p.theta)
}

#[pymodule]
fn _touchtrack(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("TouchtrackError", m.py().get_type::<TouchtrackError>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    tracking::register(m)?;
    solvers::register(m)?;
    datasets::register(m)?;
    pipelines::register(m)?;
    Ok(())
}
