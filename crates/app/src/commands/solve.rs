//! `touchtrack solve`: batch optimisation of g2o pose graphs.

use anyhow::{Context, Result};
use clap::{Args, ValueEnum};
use serde::Serialize;
use std::path::{Path, PathBuf};
use touchtrack_graph::g2o::G2oGraph;
use touchtrack_graph::{
    GaussNewton, GaussNewtonParams, LevenbergMarquardt, LevenbergMarquardtParams,
    OptimizationResult, Optimizer,
};

/// Which optimiser to run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Method {
    /// Gauss-Newton.
    Gn,
    /// Levenberg-Marquardt.
    Lm,
    /// Incremental (iSAM2-class) replay: pose k arrives with every edge whose larger index is k.
    Isam2,
}

/// Arguments of `touchtrack solve`.
#[derive(Args, Debug)]
pub struct SolveArgs {
    /// The g2o file.
    pub file: PathBuf,
    /// Optimiser.
    #[arg(long, value_enum, default_value = "lm")]
    pub method: Method,
    /// Iteration limit.
    #[arg(long, default_value_t = 100)]
    pub max_iters: usize,
    /// Stop when the error decreases by less than this fraction.
    #[arg(long, default_value_t = 1e-5)]
    pub rel_tol: f64,
    /// Stop when the error decreases by less than this amount.
    #[arg(long, default_value_t = 1e-5)]
    pub abs_tol: f64,
    /// iSAM2: relinearise a variable when its step exceeds this (∞-norm).
    #[arg(long, default_value_t = 0.01)]
    pub relin_threshold: f64,
    /// iSAM2: check for relinearisation every this many steps.
    #[arg(long, default_value_t = 1)]
    pub relin_skip: usize,
    /// iSAM2: wildfire threshold of the partial back-substitution.
    #[arg(long, default_value_t = 0.001)]
    pub wildfire: f64,
    /// iSAM2: convergence updates after the last step (0 to skip).
    #[arg(long, default_value_t = 10)]
    pub refine: usize,
    /// Write the optimised graph here (g2o; written whole, atomically).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Replace an existing `--out` file.
    #[arg(long)]
    pub force: bool,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

/// σ of the gauge prior on the first pose.
pub const PRIOR_SIGMA: f64 = touchtrack_graph::replay::GAUGE_PRIOR_SIGMA;

/// Reads a g2o file and builds the graph with the gauge prior on the first pose.
pub fn load_with_prior(
    file: &std::path::Path,
) -> Result<(
    G2oGraph,
    touchtrack_graph::FactorGraph,
    touchtrack_graph::Values,
)> {
    let g2o = G2oGraph::read(file)?;
    let (graph, values) = g2o
        .to_factor_graph_with_gauge_prior()
        .with_context(|| format!("{}", file.display()))?;
    Ok((g2o, graph, values))
}

/// Checks `--out` before solving (never the input, never a link or device; `--force` to
/// replace a file).
pub fn output_policy(args: &SolveArgs) -> Result<touchtrack_io::Overwrite> {
    match &args.out {
        Some(out) => crate::commands::prepare_output(out, args.force, &[&args.file]),
        None => Ok(touchtrack_io::Overwrite::Refuse),
    }
}

/// A batch solve of a g2o file: the graph read, its factor count (the gauge prior included)
/// and the optimiser's result.
pub struct BatchSolve {
    /// The file's graph.
    pub g2o: G2oGraph,
    /// Factors solved (edges and the gauge prior).
    pub factors: usize,
    /// The optimiser's result.
    pub result: OptimizationResult,
}

/// Gauss-Newton or Levenberg-Marquardt (`args.method`; `isam2` replays instead, see
/// [`super::replay`]) on `args.file` with the gauge prior, at `args`' limits.
pub fn batch_solve(args: &SolveArgs) -> Result<BatchSolve> {
    if !(args.rel_tol >= 0.0 && args.abs_tol >= 0.0) {
        anyhow::bail!("--rel-tol and --abs-tol must be non-negative");
    }
    let (g2o, graph, values) = load_with_prior(&args.file)?;
    let result: OptimizationResult = match args.method {
        Method::Gn => GaussNewton::new(GaussNewtonParams {
            max_iterations: args.max_iters,
            relative_tolerance: args.rel_tol,
            absolute_tolerance: args.abs_tol,
        })
        .optimize(&graph, &values),
        Method::Lm | Method::Isam2 => LevenbergMarquardt::new(LevenbergMarquardtParams {
            max_iterations: args.max_iters,
            relative_tolerance: args.rel_tol,
            absolute_tolerance: args.abs_tol,
            ..Default::default()
        })
        .optimize(&graph, &values),
    }
    .with_context(|| format!("solving {}", args.file.display()))?;
    Ok(BatchSolve {
        g2o,
        factors: graph.len(),
        result,
    })
}

/// Runs `solve`.
pub fn run(args: &SolveArgs) -> Result<()> {
    if !(args.rel_tol >= 0.0 && args.abs_tol >= 0.0) {
        anyhow::bail!("--rel-tol and --abs-tol must be non-negative");
    }
    let overwrite = output_policy(args)?;
    if args.method == Method::Isam2 {
        return super::replay::run(args);
    }
    let BatchSolve {
        g2o,
        factors,
        result,
    } = batch_solve(args)?;
    if let Some(out) = &args.out {
        g2o.write(out, Some(&result.values), overwrite)?;
    }
    let method = match args.method {
        Method::Gn => "gn",
        Method::Lm => "lm",
        Method::Isam2 => "isam2",
    };
    match args.json {
        true => println!(
            "{}",
            serde_json::to_string_pretty(&solve_json(args, &g2o, factors, &result, method))?
        ),
        false => print_solve(args, &g2o, &result, method),
    }
    Ok(())
}

/// The `--json` document of a batch solve.
#[derive(Serialize)]
pub struct SolveReport<'a> {
    /// The g2o file.
    pub file: &'a Path,
    /// The method.
    pub method: &'a str,
    /// Poses in the file.
    pub poses: usize,
    /// Edges in the file.
    pub edges: usize,
    /// Factors solved (edges and the gauge prior).
    pub factors: usize,
    /// σ of the prior on the first pose.
    pub prior_sigma: f64,
    /// Whether the initial values were chained from the odometry.
    pub chained_initialisation: bool,
    /// Lines of the file that were not poses or edges.
    pub skipped_lines: usize,
    /// Error at the initial values.
    pub initial_error: f64,
    /// Error at the solution.
    pub final_error: f64,
    /// Iterations run.
    pub iterations: usize,
    /// Whether it converged.
    pub converged: bool,
    /// Wall time of the solve (s).
    pub solve_seconds: f64,
    /// What `*_error` means.
    pub error_convention: &'static str,
    /// Every iteration.
    pub iteration_log: Vec<IterationRow>,
}

/// One iteration of a batch solve.
#[derive(Serialize)]
pub struct IterationRow {
    /// 1-based iteration number.
    pub iteration: usize,
    /// Error after it.
    pub error: f64,
    /// LM damping of the accepted step.
    pub lambda: f64,
    /// Linear solves tried.
    pub solves: usize,
    /// Wall time (s).
    pub seconds: f64,
}

fn solve_json<'a>(
    args: &'a SolveArgs,
    g2o: &G2oGraph,
    factors: usize,
    result: &OptimizationResult,
    method: &'a str,
) -> SolveReport<'a> {
    SolveReport {
        file: &args.file,
        method,
        poses: g2o.vertices.len(),
        edges: g2o.edges.len(),
        factors,
        prior_sigma: PRIOR_SIGMA,
        chained_initialisation: g2o.chained,
        skipped_lines: g2o.skipped_lines(),
        initial_error: result.initial_error,
        final_error: result.final_error,
        iterations: result.iterations.len(),
        converged: result.converged,
        solve_seconds: result.solve_seconds,
        error_convention: "0.5 * sum ||r||^2_Sigma",
        iteration_log: result
            .iterations
            .iter()
            .map(|i| IterationRow {
                iteration: i.iteration,
                error: i.error,
                lambda: i.lambda,
                solves: i.solves,
                seconds: i.seconds,
            })
            .collect(),
    }
}

/// The text report of a batch solve.
fn print_solve(args: &SolveArgs, g2o: &G2oGraph, result: &OptimizationResult, method: &str) {
    println!("file          {}", args.file.display());
    println!(
        "graph         {} poses, {} edges{}, + prior on the first pose (σ {PRIOR_SIGMA:e})",
        g2o.vertices.len(),
        g2o.edges.len(),
        if g2o.chained {
            " (initialised by chaining odometry)"
        } else {
            ""
        }
    );
    if g2o.skipped_lines() > 0 {
        let tags: Vec<String> = g2o
            .skipped
            .iter()
            .map(|(t, n)| format!("{t} ×{n}"))
            .collect();
        println!(
            "skipped       {} lines with other tags: {}",
            g2o.skipped_lines(),
            tags.join(", ")
        );
    }
    println!("method        {method}");
    for i in &result.iterations {
        println!(
            "  iter {:>3}  error {:<14.6}  λ {:<8.1e}  solves {}  {:.1} ms",
            i.iteration,
            i.error,
            i.lambda,
            i.solves,
            i.seconds * 1e3
        );
    }
    println!("initial error {:.6}  (½ Σ ‖r‖²_Σ)", result.initial_error);
    println!("final error   {:.6}", result.final_error);
    println!(
        "iterations    {} ({})",
        result.iterations.len(),
        if result.converged {
            "converged"
        } else {
            "iteration limit"
        }
    );
    println!("solve time    {:.4} s", result.solve_seconds);
    if let Some(out) = &args.out {
        println!("wrote         {}", out.display());
    }
}
