//! `touchtrack bench pushing`: does fusion beat its own physics? Simulated pushes of six
//! objects in the realistic and hard worlds, F/T at a real sensor's noise, tracked as
//! `track-log` tracks them, every method scored against the simulator's *true* pose (not its
//! noisy motion capture).

use crate::commands::contact_bench::{bench_objects, first_tip_row};
use crate::commands::pushlog::LogEstimatorFlags;
use anyhow::Result;
use clap::Args;
use serde::Serialize;
use touchtrack_geometry::{Pose2, Vector2};
use touchtrack_sim::{simulate_push, PushSpec};
use touchtrack_track::eval::quantile;
use touchtrack_track::pushlog::{track_log, LogMethod};

/// Arguments of `touchtrack bench pushing`.
#[derive(Args, Debug)]
pub struct PushingBenchArgs {
    /// Pushes per shape and world (1–1000).
    #[arg(long, default_value_t = 8, value_parser = clap::value_parser!(u64).range(1..=1000))]
    pub pushes: u64,
    /// Seed of the first push (validation pushes 100–111 chose the log defaults; score others).
    #[arg(long, default_value_t = 9000)]
    pub seed: u64,
    /// The estimator's settings.
    #[command(flatten)]
    pub estimator: LogEstimatorFlags,
    /// Give the estimator the simulated world's true centre of friction and c (the ceiling
    /// of estimating them; never available on a real rig).
    #[arg(long)]
    pub true_limit_surface: bool,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// One push's errors (mm, degrees) per method, against the true pose.
struct PushScore {
    trans: [f64; 3],
    rot: [f64; 3],
    step_ms: (f64, f64),
    /// The world's pusher–object friction (the estimator is not told it).
    probe_mu: f64,
    /// The contact force's μ as the estimator ended with, when it estimates it.
    force_friction: Option<f64>,
}

/// Smoothed, causal and open loop, in that order.
const METHODS: [LogMethod; 3] = [LogMethod::Smoothed, LogMethod::Causal, LogMethod::OpenLoop];

fn rmse(est: &[Pose2], truth: &[Pose2]) -> (f64, f64) {
    let e = touchtrack_track::trajectory_error(est, truth);
    (e.trans_euclidean * 1e3, e.rot.to_degrees())
}

/// The centre of friction and c of a world's support points `[x, y, weight, μ]`: the
/// friction-weighted mean, and the mean distance from it (c = m_max / f_max).
fn true_limit_surface(support: &[[f64; 4]]) -> (Vector2, f64) {
    let total: f64 = support.iter().map(|s| s[2] * s[3]).sum::<f64>().max(1e-300);
    let centre = support.iter().fold(Vector2::zeros(), |a, s| {
        a + Vector2::new(s[0], s[1]) * (s[2] * s[3])
    }) / total;
    let c = support
        .iter()
        .map(|s| s[2] * s[3] * (Vector2::new(s[0], s[1]) - centre).norm())
        .sum::<f64>()
        / total;
    (centre, c)
}

fn score_push(
    spec: &PushSpec,
    seed: u64,
    flags: &LogEstimatorFlags,
    oracle: bool,
) -> Result<PushScore> {
    let sim = simulate_push(spec, seed);
    let mut opts = flags.options(spec.outline.clone(), spec.probe_radius)?;
    if oracle {
        let (centre, c) = true_limit_surface(&sim.world.support);
        opts.centre_of_friction = Some(centre);
        opts.limit_surface_c = Some(c);
    }
    let run = track_log(&sim.log, &opts)?;
    let truth = &sim.truth[first_tip_row(&sim, &run)..];
    let (mut trans, mut rot) = ([0.0; 3], [0.0; 3]);
    for (k, m) in METHODS.iter().enumerate() {
        let i = LogMethod::ALL
            .iter()
            .position(|x| x == m)
            .unwrap_or_default();
        (trans[k], rot[k]) = rmse(&run.trajectories[i], truth);
    }
    Ok(PushScore {
        trans,
        rot,
        step_ms: (run.median_update_ms, run.p99_update_ms),
        probe_mu: sim.world.probe_mu,
        force_friction: run.force_friction,
    })
}

/// Runs the benchmark.
pub fn run(a: &PushingBenchArgs) -> Result<()> {
    let mut rows = Vec::new();
    let mut pushes = Vec::new();
    let mut all: Vec<(String, PushScore)> = Vec::new();
    if !a.json {
        println!(
            "RMSE against the true pose, median over pushes: translation mm (smoothed / causal / open loop), rotation ° (same)"
        );
        println!("world      object        pushes | trans S / C / OL        | rot S / C / OL          | S<OL  S/C max");
    }
    for (world, level) in [("realistic", 0.5), ("hard", 1.0)] {
        for (name, outline) in bench_objects() {
            let mut spec = PushSpec::mit_push_like(outline, 0.00475);
            spec.level = level;
            spec.ft_sensor = Some([
                touchtrack_sim::push::REAL_FT_NOISE_N,
                touchtrack_sim::push::REAL_FT_DRIFT_N_PER_S,
            ]);
            let mut scores = Vec::new();
            for k in 0..a.pushes {
                match score_push(&spec, a.seed + k, &a.estimator, a.true_limit_surface) {
                    Ok(s) => {
                        if s.trans[0] > 1.1 * s.trans[1] || s.trans[0] >= s.trans[2] {
                            eprintln!(
                                "{world} {name} seed {}: translation smoothed {:.2} causal {:.2} open loop {:.2} mm",
                                a.seed + k, s.trans[0], s.trans[1], s.trans[2]
                            );
                        }
                        pushes.push(PushBenchPush {
                            world: world.to_string(),
                            object: name.to_string(),
                            seed: a.seed + k,
                            trans_mm: ByMethod::of(&s.trans),
                            rot_deg: ByMethod::of(&s.rot),
                            probe_mu: s.probe_mu,
                            force_friction_estimated: s.force_friction,
                        });
                        scores.push(s)
                    }
                    Err(e) => eprintln!("{world} {name} seed {}: {e:#}", a.seed + k),
                }
            }
            let col = |f: &dyn Fn(&PushScore) -> f64| scores.iter().map(f).collect::<Vec<_>>();
            let med = |f: &dyn Fn(&PushScore) -> f64| quantile(&col(f), 0.5);
            let beats = scores.iter().filter(|s| s.trans[0] < s.trans[2]).count();
            let worst_sc = col(&|s| s.trans[0] / s.trans[1].max(1e-9))
                .into_iter()
                .fold(0.0f64, f64::max);
            let t: Vec<f64> = (0..3).map(|m| med(&|s| s.trans[m])).collect();
            let r: Vec<f64> = (0..3).map(|m| med(&|s| s.rot[m])).collect();
            if !a.json {
                println!(
                    "{world:<10} {name:<13} {:>6} | {:>6.2} / {:>6.2} / {:>6.2} | {:>6.2} / {:>6.2} / {:>6.2} | {beats:>2}/{:<2} {worst_sc:.2}",
                    scores.len(), t[0], t[1], t[2], r[0], r[1], r[2], scores.len()
                );
            }
            rows.push(PushBenchRow {
                world: world.to_string(),
                object: name.to_string(),
                pushes: scores.len(),
                trans_mm_median: ByMethod::of(&t),
                rot_deg_median: ByMethod::of(&r),
                smoothed_beats_open_loop: beats,
                smoothed_over_causal_max: worst_sc,
            });
            all.extend(scores.into_iter().map(|s| (name.to_string(), s)));
        }
    }
    let summary = summarise(&all);
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&PushBenchReport {
                rows,
                pushes,
                summary
            })?
        );
    } else {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    }
    Ok(())
}

/// `bench pushing --json`: one row per world and object, and the summary over every push.
#[derive(Serialize)]
pub struct PushBenchReport {
    /// Per world and object.
    pub rows: Vec<PushBenchRow>,
    /// Every push scored, in the order run.
    pub pushes: Vec<PushBenchPush>,
    /// Over every push.
    pub summary: PushBenchSummary,
}

/// One world and object's medians over its pushes.
#[derive(Serialize)]
pub struct PushBenchRow {
    /// The world.
    pub world: String,
    /// The object.
    pub object: String,
    /// Pushes scored.
    pub pushes: usize,
    /// Median translation RMSE (mm).
    pub trans_mm_median: ByMethod,
    /// Median rotation RMSE (°).
    pub rot_deg_median: ByMethod,
    /// Pushes where smoothing beats the open-loop rollout in translation.
    pub smoothed_beats_open_loop: usize,
    /// The largest smoothed / causal translation RMSE.
    pub smoothed_over_causal_max: f64,
}

/// One push's figures.
#[derive(Serialize)]
pub struct PushBenchPush {
    /// The world.
    pub world: String,
    /// The object.
    pub object: String,
    /// Its seed (push k of `--seed S` has seed S + k).
    pub seed: u64,
    /// Translation RMSE (mm) against the true pose.
    pub trans_mm: ByMethod,
    /// Rotation RMSE (°).
    pub rot_deg: ByMethod,
    /// The world's pusher–object friction μ, which the estimator is not told.
    pub probe_mu: f64,
    /// The contact force's μ the estimator ended with (`--force-friction-sigma` above 0).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub force_friction_estimated: Option<f64>,
}

/// One figure per method.
#[derive(Serialize)]
pub struct ByMethod {
    /// Smoothed.
    pub smoothed: f64,
    /// Causal.
    pub causal: f64,
    /// The open-loop rollout.
    pub open_loop: f64,
}

impl ByMethod {
    fn of(v: &[f64]) -> Self {
        ByMethod {
            smoothed: v[0],
            causal: v[1],
            open_loop: v[2],
        }
    }
}

/// The acceptance figures over every push.
#[derive(Serialize)]
pub struct PushBenchSummary {
    /// Pushes scored.
    pub pushes: usize,
    /// Fraction where smoothing beats the open-loop rollout in translation.
    pub smoothed_beats_open_loop_fraction: f64,
    /// Median smoothed / open-loop translation RMSE.
    pub median_trans_ratio_smoothed_over_open_loop: f64,
    /// Median smoothed / open-loop rotation RMSE, discs left out (unobservable).
    pub median_rot_ratio_smoothed_over_open_loop_no_disc: f64,
    /// The largest smoothed / causal translation RMSE.
    pub smoothed_over_causal_max: f64,
    /// Pushes where smoothing is above 1.1× causal.
    pub pushes_smoothed_over_1_1_causal: usize,
    /// Median smoothed translation RMSE (mm).
    pub median_smoothed_trans_mm: f64,
    /// Median open-loop translation RMSE (mm).
    pub median_open_loop_trans_mm: f64,
    /// Median of the per-push median step times (ms).
    pub step_ms_median_of_medians: f64,
    /// Median of the per-push p99 step times (ms).
    pub step_ms_p99_median: f64,
}

fn summarise(all: &[(String, PushScore)]) -> PushBenchSummary {
    let n = all.len();
    let beats = all.iter().filter(|(_, s)| s.trans[0] < s.trans[2]).count();
    let ratio_t: Vec<f64> = all
        .iter()
        .map(|(_, s)| s.trans[0] / s.trans[2].max(1e-9))
        .collect();
    let ratio_r: Vec<f64> = all
        .iter()
        .filter(|(name, _)| name != "disc")
        .map(|(_, s)| s.rot[0] / s.rot[2].max(1e-9))
        .collect();
    let sc: Vec<f64> = all
        .iter()
        .map(|(_, s)| s.trans[0] / s.trans[1].max(1e-9))
        .collect();
    let over = sc.iter().filter(|r| **r > 1.1).count();
    let med_ms: Vec<f64> = all.iter().map(|(_, s)| s.step_ms.0).collect();
    let p99_ms: Vec<f64> = all.iter().map(|(_, s)| s.step_ms.1).collect();
    let median_of = |m: usize| {
        quantile(
            &all.iter().map(|(_, s)| s.trans[m]).collect::<Vec<_>>(),
            0.5,
        )
    };
    PushBenchSummary {
        pushes: n,
        smoothed_beats_open_loop_fraction: beats as f64 / n.max(1) as f64,
        median_trans_ratio_smoothed_over_open_loop: quantile(&ratio_t, 0.5),
        median_rot_ratio_smoothed_over_open_loop_no_disc: quantile(&ratio_r, 0.5),
        smoothed_over_causal_max: sc.iter().copied().fold(0.0f64, f64::max),
        pushes_smoothed_over_1_1_causal: over,
        median_smoothed_trans_mm: median_of(0),
        median_open_loop_trans_mm: median_of(2),
        step_ms_median_of_medians: quantile(&med_ms, 0.5),
        step_ms_p99_median: quantile(&p99_ms, 0.5),
    }
}
