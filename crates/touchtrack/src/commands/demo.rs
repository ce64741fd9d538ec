//! `touchtrack demo`: the main job on an embedded default.
//!
//! Until the tactile pipeline lands this demonstrates the solver stack on a pose graph the
//! binary generates itself (seeded): a noisy random walk with loop closures, solved by
//! Gauss-Newton and Levenberg-Marquardt, compared against the ground truth.

use anyhow::Result;
use clap::Args;
use serde_json::json;
use touchtrack_graph::synthetic::{pose_graph, PoseGraphSpec};
use touchtrack_graph::{GaussNewton, LevenbergMarquardt, Optimizer, Values};

/// Arguments of `touchtrack demo`.
#[derive(Args, Debug)]
pub struct DemoArgs {
    /// Number of poses of the generated graph.
    #[arg(long, default_value_t = 2000)]
    pub poses: usize,
    /// Seed of the generator.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

fn rmse(est: &Values, truth: &Values) -> (f64, f64) {
    let (mut st, mut sr, mut n) = (0.0, 0.0, 0.0);
    for (k, t) in truth.iter() {
        let (Some(t), Some(e)) = (t.as_pose2(), est.pose2(k)) else {
            continue;
        };
        let d = t.between(&e);
        st += d.x * d.x + d.y * d.y;
        sr += d.theta * d.theta;
        n += 1.0;
    }
    ((st / n).sqrt(), (sr / n).sqrt())
}

/// Runs the demo.
pub fn run(args: &DemoArgs) -> Result<()> {
    anyhow::ensure!(args.poses >= 3, "--poses must be at least 3");
    let problem = pose_graph(&PoseGraphSpec {
        poses: args.poses,
        seed: args.seed,
        ..Default::default()
    })?;
    let gn = GaussNewton::default().optimize(&problem.graph, &problem.initial)?;
    let lm = LevenbergMarquardt::default().optimize(&problem.graph, &problem.initial)?;
    let (t0, r0) = rmse(&problem.initial, &problem.truth);
    let (tg, rg) = rmse(&gn.values, &problem.truth);
    let (tl, rl) = rmse(&lm.values, &problem.truth);
    if args.json {
        let row = |name: &str, err: f64, it: usize, s: f64, t: f64, r: f64| {
            json!({"method": name, "final_error": err, "iterations": it, "solve_seconds": s,
                   "rmse_translation_m": t, "rmse_rotation_rad": r})
        };
        let doc = json!({
            "poses": args.poses, "factors": problem.graph.len(), "seed": args.seed,
            "initial_error": gn.initial_error,
            "results": [
                row("dead-reckoning", gn.initial_error, 0, 0.0, t0, r0),
                row("gauss-newton", gn.final_error, gn.iterations.len(), gn.solve_seconds, tg, rg),
                row("levenberg-marquardt", lm.final_error, lm.iterations.len(), lm.solve_seconds, tl, rl),
            ]
        });
        println!("{}", serde_json::to_string_pretty(&doc)?);
    } else {
        println!(
            "touchtrack demo: synthetic pose graph, {} poses, {} factors, seed {}",
            args.poses,
            problem.graph.len(),
            args.seed
        );
        println!(
            "{:<22} {:>14} {:>6} {:>10} {:>12} {:>12}",
            "method", "error", "iters", "time (s)", "RMSE xy (m)", "RMSE θ (rad)"
        );
        println!(
            "{:<22} {:>14.4} {:>6} {:>10} {:>12.4} {:>12.5}",
            "dead reckoning", gn.initial_error, 0, "-", t0, r0
        );
        println!(
            "{:<22} {:>14.4} {:>6} {:>10.4} {:>12.4} {:>12.5}",
            "Gauss-Newton",
            gn.final_error,
            gn.iterations.len(),
            gn.solve_seconds,
            tg,
            rg
        );
        println!(
            "{:<22} {:>14.4} {:>6} {:>10.4} {:>12.4} {:>12.5}",
            "Levenberg-Marquardt",
            lm.final_error,
            lm.iterations.len(),
            lm.solve_seconds,
            tl,
            rl
        );
    }
    Ok(())
}
