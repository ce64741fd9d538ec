//! The solvers: `solve_g2o` (the CLI's `solve`), and GTSAM-shaped `ISAM2`,
//! `NonlinearFactorGraph` and `Values` over Pose2 priors and betweens.

use crate::{err, pose, tuple};
use numpy::PyArray2;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;
use touchtrack_graph::g2o::G2oGraph;
use touchtrack_graph::{
    BetweenFactor, FactorGraph, Isam2, Isam2Params, Key, NoiseModel, PriorFactor,
    Values as RustValues,
};

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(solve_g2o, m)?)?;
    m.add_function(wrap_pyfunction!(symbol, m)?)?;
    m.add_class::<NonlinearFactorGraph>()?;
    m.add_class::<Values>()?;
    m.add_class::<ISAM2>()?;
    Ok(())
}

/// GTSAM's symbol key: `symbol('x', 3)` is the integer key of `x3`.
#[pyfunction]
fn symbol(letter: char, index: u64) -> PyResult<u64> {
    if !letter.is_ascii_alphabetic() || index >= 1 << 56 {
        return Err(err(format!(
            "symbol({letter:?}, {index}): a letter and an index below 2^56"
        )));
    }
    Ok(Key::symbol(letter, index).0)
}

fn poses_array<'py>(py: Python<'py>, values: &RustValues) -> Bound<'py, PyArray2<f64>> {
    let rows: Vec<Vec<f64>> = values
        .iter()
        .filter_map(|(k, v)| v.as_pose2().map(|p| vec![k.0 as f64, p.x, p.y, p.theta]))
        .collect();
    PyArray2::from_vec2(py, &rows).unwrap_or_else(|_| PyArray2::zeros(py, [0, 4], false))
}

/// Optimises a 2D g2o pose graph as `touchtrack solve` does (a prior on the first pose, σ
/// 1e-6, fixes the gauge; errors are ½ Σ ‖r‖²_Σ). `method` is `"lm"`, `"gn"` or `"isam2"`
/// (the incremental replay, then `refine` convergence updates). Returns a dict with
/// `initial_error` (batch methods), `final_error`, `iterations`, `converged`, `solve_seconds`
/// and `poses`, an `(N, 4)` array of `id, x, y, theta`.
#[pyfunction]
#[pyo3(signature = (path, method="lm", max_iters=100, rel_tol=1e-5, abs_tol=1e-5, relin_threshold=0.01, relin_skip=1, wildfire=0.001, refine=10))]
#[allow(clippy::too_many_arguments)]
fn solve_g2o<'py>(
    py: Python<'py>,
    path: PathBuf,
    method: &str,
    max_iters: usize,
    rel_tol: f64,
    abs_tol: f64,
    relin_threshold: f64,
    relin_skip: usize,
    wildfire: f64,
    refine: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let g2o = G2oGraph::read(&path).map_err(err)?;
    let out = PyDict::new(py);
    out.set_item("file", path.display().to_string())?;
    out.set_item("method", method)?;
    out.set_item("poses_count", g2o.vertices.len())?;
    out.set_item("edges", g2o.edges.len())?;
    let values = match method {
        "lm" | "gn" => {
            // The command line's batch solve, with its options.
            let args = touchtrack_app::commands::solve::SolveArgs {
                method: clap::ValueEnum::from_str(method, true)
                    .map_err(|_| err(format!("method {method:?}: lm, gn or isam2")))?,
                max_iters,
                rel_tol,
                abs_tol,
                ..touchtrack_app::commands::solve::SolveArgs::new(&path)
            };
            let solved = py
                .allow_threads(|| touchtrack_app::commands::solve::batch_solve(&args))
                .map_err(|e| err(touchtrack_app::error_message(&e)))?;
            let result = solved.result;
            out.set_item("initial_error", result.initial_error)?;
            out.set_item("final_error", result.final_error)?;
            out.set_item("iterations", result.iterations.len())?;
            out.set_item("converged", result.converged)?;
            out.set_item("solve_seconds", result.solve_seconds)?;
            result.values
        }
        "isam2" => {
            if !(relin_threshold >= 0.0 && wildfire >= 0.0 && relin_skip >= 1) {
                return Err(err("relin_threshold and wildfire ≥ 0, relin_skip ≥ 1"));
            }
            let params = Isam2Params {
                relinearize_threshold: relin_threshold,
                relinearize_skip: relin_skip,
                wildfire_threshold: wildfire,
                ..Default::default()
            };
            let replay = py
                .allow_threads(|| {
                    touchtrack_graph::replay::replay_incremental(&g2o, params, refine)
                })
                .map_err(|e| err(format!("{}: {e}", path.display())))?;
            out.set_item("replay_error", replay.replay_error)?;
            out.set_item("final_error", replay.final_error)?;
            out.set_item("refine_updates", replay.refine_updates)?;
            out.set_item("steps", replay.step_seconds.len())?;
            out.set_item("solve_seconds", replay.total_seconds)?;
            replay.solver.calculate_estimate()
        }
        other => return Err(err(format!("method {other:?}: lm, gn or isam2"))),
    };
    out.set_item("poses", poses_array(py, &values))?;
    Ok(out)
}

fn noise(sigmas: (f64, f64, f64)) -> PyResult<NoiseModel> {
    NoiseModel::diagonal(&[sigmas.0, sigmas.1, sigmas.2]).map_err(err)
}

/// New factors for `ISAM2.update`: Pose2 priors and betweens (GTSAM's
/// `NonlinearFactorGraph` with `PriorFactorPose2` / `BetweenFactorPose2`).
#[pyclass(module = "touchtrack")]
#[derive(Default)]
pub struct NonlinearFactorGraph {
    graph: FactorGraph,
}

#[pymethods]
impl NonlinearFactorGraph {
    #[new]
    fn new() -> Self {
        Self::default()
    }

    /// A prior on `key` at `pose` `(x, y, theta)` with σ `sigmas` `(sx, sy, stheta)`.
    fn add_prior(
        &mut self,
        key: u64,
        pose_: (f64, f64, f64),
        sigmas: (f64, f64, f64),
    ) -> PyResult<()> {
        let f = PriorFactor::new(Key(key), pose(pose_, "prior")?, noise(sigmas)?).map_err(err)?;
        self.graph.add(f);
        Ok(())
    }

    /// A between factor `key1 → key2` measuring `pose` with σ `sigmas`.
    fn add_between(
        &mut self,
        key1: u64,
        key2: u64,
        pose_: (f64, f64, f64),
        sigmas: (f64, f64, f64),
    ) -> PyResult<()> {
        let f = BetweenFactor::new(
            Key(key1),
            Key(key2),
            pose(pose_, "between")?,
            noise(sigmas)?,
        )
        .map_err(err)?;
        self.graph.add(f);
        Ok(())
    }

    fn __len__(&self) -> usize {
        self.graph.len()
    }
}

/// Pose2 values by key (GTSAM's `Values`).
#[pyclass(module = "touchtrack")]
#[derive(Default, Clone)]
pub struct Values {
    values: RustValues,
}

#[pymethods]
impl Values {
    #[new]
    fn new() -> Self {
        Self::default()
    }

    /// Inserts `key` at `pose` `(x, y, theta)`.
    fn insert(&mut self, key: u64, pose_: (f64, f64, f64)) -> PyResult<()> {
        self.values.insert(Key(key), pose(pose_, "value")?);
        Ok(())
    }

    /// The pose of `key`.
    fn at(&self, key: u64) -> PyResult<(f64, f64, f64)> {
        self.values
            .pose2(Key(key))
            .map(|p| tuple(&p))
            .ok_or_else(|| err(format!("no Pose2 value for key {key}")))
    }

    /// The keys, ascending.
    fn keys(&self) -> Vec<u64> {
        self.values.keys().map(|k| k.0).collect()
    }

    /// An `(N, 4)` array of `key, x, y, theta`.
    fn to_array<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        poses_array(py, &self.values)
    }

    fn __len__(&self) -> usize {
        self.values.len()
    }

    fn __contains__(&self, key: u64) -> bool {
        self.values.get(Key(key)).is_some()
    }
}

/// The incremental solver (a Bayes tree, GTSAM's `ISAM2`): `update(new_factors, new_values)`
/// then `calculate_estimate()`.
#[pyclass(module = "touchtrack")]
pub struct ISAM2 {
    isam: Isam2,
}

#[pymethods]
impl ISAM2 {
    #[new]
    #[pyo3(signature = (relinearize_threshold=0.1, relinearize_skip=10, wildfire_threshold=0.001))]
    fn new(
        relinearize_threshold: f64,
        relinearize_skip: usize,
        wildfire_threshold: f64,
    ) -> PyResult<Self> {
        if !(relinearize_threshold >= 0.0 && wildfire_threshold >= 0.0 && relinearize_skip >= 1) {
            return Err(err(
                "relinearize_threshold and wildfire_threshold ≥ 0, relinearize_skip ≥ 1",
            ));
        }
        Ok(ISAM2 {
            isam: Isam2::new(Isam2Params {
                relinearize_threshold,
                relinearize_skip,
                wildfire_threshold,
                ..Default::default()
            }),
        })
    }

    /// Adds new factors and the initial values of new variables; returns the variables
    /// relinearised and re-eliminated, as a dict.
    fn update<'py>(
        &mut self,
        py: Python<'py>,
        new_factors: &NonlinearFactorGraph,
        new_values: &Values,
    ) -> PyResult<Bound<'py, PyDict>> {
        let isam = &mut self.isam;
        let (g, v) = (&new_factors.graph, &new_values.values);
        let report = py.allow_threads(|| isam.update(g, v, &[])).map_err(err)?;
        let d = PyDict::new(py);
        d.set_item("relinearized", report.relinearized_variables)?;
        d.set_item("reeliminated", report.reeliminated_variables)?;
        Ok(d)
    }

    /// The current estimate of every variable.
    fn calculate_estimate(&self) -> Values {
        Values {
            values: self.isam.calculate_estimate(),
        }
    }

    /// The current estimate as a dict `key → (x, y, theta)`.
    fn estimate(&self) -> std::collections::BTreeMap<u64, (f64, f64, f64)> {
        self.isam
            .calculate_estimate()
            .iter()
            .filter_map(|(k, v)| v.as_pose2().map(|p| (k.0, tuple(p))))
            .collect()
    }

    /// The total error ½ Σ ‖r‖²_Σ at the current estimate.
    fn error(&self) -> PyResult<f64> {
        self.isam.error().map_err(err)
    }
}
