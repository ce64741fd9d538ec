//! `touchtrack solve --method isam2`: incremental replay of a g2o file.

use super::solve::{SolveArgs, PRIOR_SIGMA};
use anyhow::{Context, Result};
use touchtrack_graph::g2o::G2oGraph;
use touchtrack_graph::Isam2Params;

/// `solve --method isam2 --json`: the replay of a g2o file through iSAM2.
#[derive(serde::Serialize)]
pub struct ReplayReport<'a> {
    /// The g2o file.
    pub file: &'a std::path::Path,
    /// Always `isam2`.
    pub method: &'static str,
    /// Poses in the file.
    pub poses: usize,
    /// Edges in the file.
    pub edges: usize,
    /// Factors in the solver at the end.
    pub factors: usize,
    /// σ of the prior on the first pose.
    pub prior_sigma: f64,
    /// Relinearisation threshold.
    pub relin_threshold: f64,
    /// Relinearise every this many steps.
    pub relin_skip: usize,
    /// Wildfire threshold.
    pub wildfire_threshold: f64,
    /// Error after the convergence updates.
    pub final_error: f64,
    /// Error after the last step of the replay.
    pub replay_error: f64,
    /// Convergence updates run.
    pub refine_updates: usize,
    /// Their wall time (s).
    pub refine_seconds: f64,
    /// Steps replayed.
    pub steps: usize,
    /// Median step (update + full estimate, ms).
    pub step_ms_median: f64,
    /// 99th percentile step (ms).
    pub step_ms_p99: f64,
    /// Slowest step (ms).
    pub step_ms_max: f64,
    /// Wall time of everything (s).
    pub total_seconds: f64,
    /// Variables re-eliminated per step, on average.
    pub mean_reeliminated_variables: f64,
    /// Poses nothing constrained at the end.
    pub held_back_at_end: Vec<String>,
    /// What `*_error` means.
    pub error_convention: &'static str,
}

/// Per-step timing summary (milliseconds).
pub struct StepStats {
    /// Median.
    pub median: f64,
    /// 99th percentile.
    pub p99: f64,
    /// Maximum.
    pub max: f64,
}

/// Median, p99 and max of per-step times in ms (the one quantile definition,
/// [`touchtrack_track::eval::quantile`]: linear interpolation between order statistics; NaN
/// for no steps).
pub fn step_stats(ms: &[f64]) -> StepStats {
    let at = |q: f64| touchtrack_track::eval::quantile(ms, q);
    StepStats {
        median: at(0.5),
        p99: at(0.99),
        max: at(1.0),
    }
}

/// Replays the file step by step through the incremental solver.
pub fn run(args: &SolveArgs) -> Result<()> {
    anyhow::ensure!(
        args.relin_threshold >= 0.0 && args.wildfire >= 0.0 && args.relin_skip >= 1,
        "--relin-threshold and --wildfire must be non-negative, --relin-skip at least 1"
    );
    let g2o = G2oGraph::read(&args.file)?;
    let params = Isam2Params {
        relinearize_threshold: args.relin_threshold,
        relinearize_skip: args.relin_skip,
        wildfire_threshold: args.wildfire,
        ..Default::default()
    };
    let replay = touchtrack_graph::replay::replay_incremental(&g2o, params, args.refine)
        .with_context(|| format!("{}", args.file.display()))?;
    let isam = &replay.solver;
    let estimate = isam.calculate_estimate();
    let step_ms: Vec<f64> = replay.step_seconds.iter().map(|s| s * 1e3).collect();
    let reeliminated = &replay.reeliminated;
    let (replay_error, final_error) = (replay.replay_error, replay.final_error);
    let (refine_updates, refine_seconds) = (replay.refine_updates, replay.refine_seconds);
    let total_seconds = replay.total_seconds;
    let held_back = isam.held_back();
    if let Some(out) = &args.out {
        g2o.write(out, Some(&estimate), super::solve::output_policy(args)?)?;
    }
    let stats = step_stats(&step_ms);
    let mean_reelim = reeliminated.iter().sum::<usize>() as f64 / reeliminated.len().max(1) as f64;
    if args.json {
        let doc = ReplayReport {
            file: &args.file,
            method: "isam2",
            poses: g2o.vertices.len(),
            edges: g2o.edges.len(),
            factors: isam.num_factors(),
            prior_sigma: PRIOR_SIGMA,
            relin_threshold: args.relin_threshold,
            relin_skip: args.relin_skip,
            wildfire_threshold: args.wildfire,
            final_error,
            replay_error,
            refine_updates,
            refine_seconds,
            steps: step_ms.len(),
            step_ms_median: stats.median,
            step_ms_p99: stats.p99,
            step_ms_max: stats.max,
            total_seconds,
            mean_reeliminated_variables: mean_reelim,
            held_back_at_end: held_back.iter().map(|k| k.to_string()).collect(),
            error_convention: "0.5 * sum ||r||^2_Sigma",
        };
        println!("{}", serde_json::to_string_pretty(&doc)?);
    } else {
        println!("file          {}", args.file.display());
        println!(
            "graph         {} poses, {} edges, + prior on the first pose (σ {PRIOR_SIGMA:e})",
            g2o.vertices.len(),
            g2o.edges.len()
        );
        println!(
            "method        isam2 replay (relin threshold {}, skip {}, wildfire {})",
            args.relin_threshold, args.relin_skip, args.wildfire
        );
        println!("replay error  {replay_error:.6}  (½ Σ ‖r‖²_Σ, after the last step)");
        println!("final error   {final_error:.6}  (after {refine_updates} convergence updates, {refine_seconds:.3} s)");
        println!("steps         {}", step_ms.len());
        println!(
            "step time     median {:.3} ms, p99 {:.3} ms, max {:.3} ms (update + full estimate)",
            stats.median, stats.p99, stats.max
        );
        println!("re-eliminated {mean_reelim:.1} variables per step on average");
        println!("total time    {total_seconds:.3} s");
        if !held_back.is_empty() {
            println!(
                "held back     {} poses never constrained: {}",
                held_back.len(),
                held_back
                    .iter()
                    .map(|k| k.to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            );
        }
    }
    Ok(())
}
