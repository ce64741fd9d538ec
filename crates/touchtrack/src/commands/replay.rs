//! `touchtrack solve --method isam2`: incremental replay of a g2o file.

use super::solve::{SolveArgs, PRIOR_SIGMA};
use anyhow::{Context, Result};
use serde_json::json;
use std::collections::BTreeMap;
use std::time::Instant;
use touchtrack_geometry::Pose2;
use touchtrack_graph::g2o::G2oGraph;
use touchtrack_graph::{
    BetweenFactor, FactorGraph, Isam2, Isam2Params, Key, NoiseModel, PriorFactor, Values,
};

/// Per-step timing summary (milliseconds).
pub struct StepStats {
    /// Median.
    pub median: f64,
    /// 99th percentile.
    pub p99: f64,
    /// Maximum.
    pub max: f64,
}

/// Median, p99 and max of per-step times in ms.
pub fn step_stats(ms: &[f64]) -> StepStats {
    let mut s = ms.to_vec();
    s.sort_by(f64::total_cmp);
    let at = |q: f64| s[((s.len() as f64 - 1.0) * q).round() as usize];
    StepStats {
        median: at(0.5),
        p99: at(0.99),
        max: *s.last().unwrap_or(&0.0),
    }
}

/// Replays the file step by step through the incremental solver.
pub fn run(args: &SolveArgs) -> Result<()> {
    anyhow::ensure!(
        args.relin_threshold >= 0.0 && args.wildfire >= 0.0 && args.relin_skip >= 1,
        "--relin-threshold and --wildfire must be non-negative, --relin-skip at least 1"
    );
    let g2o = G2oGraph::read(&args.file)?;
    let ids: Vec<u64> = g2o.vertices.keys().copied().collect();
    let first = *ids
        .first()
        .with_context(|| format!("{}: no vertices", args.file.display()))?;
    let mut edges_at: BTreeMap<u64, Vec<usize>> = BTreeMap::new();
    for (i, e) in g2o.edges.iter().enumerate() {
        edges_at.entry(e.from.max(e.to)).or_default().push(i);
    }
    let params = Isam2Params {
        relinearize_threshold: args.relin_threshold,
        relinearize_skip: args.relin_skip,
        wildfire_threshold: args.wildfire,
        ..Default::default()
    };
    let mut isam = Isam2::new(params);
    let mut step_ms = Vec::with_capacity(ids.len());
    let mut reeliminated = Vec::with_capacity(ids.len());
    let start = Instant::now();
    let mut prev: Option<(u64, Pose2)> = None;
    for &k in &ids {
        let mut graph = FactorGraph::new();
        let mut values = Values::new();
        let init = match prev {
            None => g2o.vertices[&k],
            Some((pk, pp)) => {
                // Previous estimate composed with the odometry edge (k−1, k) when there is one,
                // else with the file's own relative initial guess.
                let odo = edges_at.get(&k).and_then(|es| {
                    es.iter()
                        .map(|&i| &g2o.edges[i])
                        .find(|e| e.from == pk && e.to == k)
                        .map(|e| e.measured)
                });
                pp.compose(&odo.unwrap_or_else(|| g2o.vertices[&pk].between(&g2o.vertices[&k])))
            }
        };
        values.insert(Key(k), init);
        if k == first {
            graph.add(PriorFactor::new(
                Key(k),
                init,
                NoiseModel::isotropic(3, PRIOR_SIGMA)?,
            )?);
        }
        for &i in edges_at.get(&k).map(|v| v.as_slice()).unwrap_or(&[]) {
            let e = &g2o.edges[i];
            let noise = NoiseModel::from_information(&e.information)?;
            graph.add(BetweenFactor::new(
                Key(e.from),
                Key(e.to),
                e.measured,
                noise,
            )?);
        }
        let t = Instant::now();
        let report = isam
            .update(&graph, &values, &[])
            .with_context(|| format!("{}: step {k}", args.file.display()))?;
        // The full estimate after every step: maintained by the solver where it changed.
        let pk = isam.current_estimate().pose2(Key(k)).unwrap_or(init);
        step_ms.push(t.elapsed().as_secs_f64() * 1e3);
        reeliminated.push(report.reeliminated_variables);
        prev = Some((k, pk));
    }
    let replay_error = isam.error()?;
    // Convergence iterations at the end of the stream, as a user of an incremental solver
    // does before reading the final map.
    let t = Instant::now();
    let refine_updates = isam.refine(args.refine)?;
    let refine_seconds = t.elapsed().as_secs_f64();
    let estimate = isam.calculate_estimate();
    let total_seconds = start.elapsed().as_secs_f64();
    let final_error = isam.error()?;
    let held_back = isam.held_back();
    if let Some(out) = &args.out {
        g2o.write(out, Some(&estimate), super::solve::output_policy(args)?)?;
    }
    let stats = step_stats(&step_ms);
    let mean_reelim = reeliminated.iter().sum::<usize>() as f64 / reeliminated.len().max(1) as f64;
    if args.json {
        let doc = json!({
            "file": args.file.display().to_string(),
            "method": "isam2",
            "poses": g2o.vertices.len(),
            "edges": g2o.edges.len(),
            "factors": isam.num_factors(),
            "prior_sigma": PRIOR_SIGMA,
            "relin_threshold": args.relin_threshold,
            "relin_skip": args.relin_skip,
            "wildfire_threshold": args.wildfire,
            "final_error": final_error,
            "replay_error": replay_error,
            "refine_updates": refine_updates,
            "refine_seconds": refine_seconds,
            "steps": step_ms.len(),
            "step_ms_median": stats.median,
            "step_ms_p99": stats.p99,
            "step_ms_max": stats.max,
            "total_seconds": total_seconds,
            "mean_reeliminated_variables": mean_reelim,
            "held_back_at_end": held_back.iter().map(|k| k.to_string()).collect::<Vec<_>>(),
            "error_convention": "0.5 * sum ||r||^2_Sigma",
        });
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
                "held back     {} poses never constrained: {:?}",
                held_back.len(),
                held_back
            );
        }
    }
    Ok(())
}
