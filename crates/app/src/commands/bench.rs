//! `touchtrack bench`: benchmarks that print figures (never asserted by tests).

use super::replay::step_stats;
use anyhow::Result;
use clap::{Args, Subcommand};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde_json::json;
use std::time::Instant;
use touchtrack_geometry::{Pose2, Vector3};
use touchtrack_graph::{
    BetweenFactor, FactorGraph, FixedLagSmoother, Isam2Params, Key, NoiseModel, PriorFactor, Values,
};

/// Arguments of `touchtrack bench`.
#[derive(Args, Debug)]
pub struct BenchArgs {
    #[command(subcommand)]
    pub which: Which,
}

/// Which benchmark.
#[derive(Subcommand, Debug)]
pub enum Which {
    /// Fixed-lag smoothing of an endless synthetic chain with loop closures inside the lag:
    /// per-step time and memory at 10³, 10⁴, 10⁵ … steps.
    FixedLag(FixedLagArgs),
    /// Frames per second of simulation + rendering (one thread, and all threads).
    Simulate(SimulateBenchArgs),
    /// Seconds of one auto-encoder training epoch (compare: bench/autoencoder_vs_pytorch.sh).
    Autoencoder(AutoencoderBenchArgs),
    /// Writes a seeded synthetic chain with local loop closures as a g2o file (the graphs of
    /// the iSAM2 scale curve, `bench/isam2_scale.sh`).
    Chain(ChainArgs),
    /// How every tracking mode degrades as the simulated world departs from the estimator's
    /// model: levels from ideal to hard, 15 s and 5 min horizons, a plot and a JSON table.
    Robustness(crate::commands::robustness::RobustnessArgs),
    /// Precision and recall of contact from force, per sample, against the simulator's truth,
    /// on pushes of six objects at a real F/T sensor's noise (realistic and hard worlds).
    ForceContact(crate::commands::contact_bench::ForceContactArgs),
    /// Does fusion beat its own physics: simulated pushes of six objects (realistic and hard
    /// worlds, F/T at real noise), smoothed, causal and open loop against the true pose.
    Pushing(crate::commands::push_bench::PushingBenchArgs),
    /// Where a contact step's update goes, phase by phase, and its floor (the dense kernels'
    /// flops at their measured throughput): the tracker and the pushing-graph proxy that
    /// `bench/contact_step_vs_gtsam.sh` also times in GTSAM.
    ContactStep(crate::commands::step_bench::ContactStepArgs),
}

/// Arguments of `touchtrack bench chain`.
#[derive(Args, Debug)]
pub struct ChainArgs {
    /// Poses (2 to 10 000 000).
    #[arg(long, default_value_t = 10_000)]
    pub poses: usize,
    /// Probability of a loop closure per pose.
    #[arg(long, default_value_t = 0.2)]
    pub loop_closure_probability: f64,
    /// Loop closures reach at most this many poses back.
    #[arg(long, default_value_t = 50)]
    pub max_loop_span: usize,
    /// Seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The g2o file to write.
    #[arg(long)]
    pub out: std::path::PathBuf,
    /// Replace an existing file.
    #[arg(long)]
    pub force: bool,
}

fn chain(a: &ChainArgs) -> Result<()> {
    anyhow::ensure!(
        (2..=10_000_000).contains(&a.poses),
        "--poses must be between 2 and 10000000"
    );
    anyhow::ensure!(
        (0.0..=1.0).contains(&a.loop_closure_probability) && a.max_loop_span >= 2,
        "--loop-closure-probability must be in [0, 1] and --max-loop-span ≥ 2"
    );
    let overwrite = crate::commands::prepare_output(&a.out, a.force, &[])?;
    let g = touchtrack_graph::synthetic::pose_graph(&touchtrack_graph::synthetic::PoseGraphSpec {
        poses: a.poses,
        loop_closure_probability: a.loop_closure_probability,
        max_loop_span: a.max_loop_span,
        seed: a.seed,
        ..Default::default()
    })?;
    let g2o = g.to_g2o();
    g2o.write(&a.out, None, overwrite)?;
    println!(
        "{} poses, {} edges → {}",
        g2o.vertices.len(),
        g2o.edges.len(),
        a.out.display()
    );
    Ok(())
}

/// Arguments of `touchtrack bench autoencoder`.
#[derive(Args, Debug)]
pub struct AutoencoderBenchArgs {
    /// Dataset folder (from `touchtrack simulate`).
    #[arg(long)]
    pub data: std::path::PathBuf,
    /// Use the paper's preset (default) or the fast one.
    #[arg(long)]
    pub fast: bool,
    /// Training images in the epoch.
    #[arg(long, default_value_t = 512)]
    pub images: usize,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

fn autoencoder_bench(a: &AutoencoderBenchArgs) -> Result<()> {
    use touchtrack_learn::autoencoder::{AutoencoderConfig, KeypointAutoencoder};
    use touchtrack_learn::data::TactileDataset;
    let ds = touchtrack_data::open(&a.data, &Default::default())?;
    let all: Vec<&touchtrack_data::Recording> = ds.recordings.iter().collect();
    let data = TactileDataset::load(&all, 0)?;
    let mut train = data.split(touchtrack_data::Split::Train, None);
    train.truncate(a.images);
    anyhow::ensure!(
        !train.is_empty(),
        "no training images in {}",
        a.data.display()
    );
    let mut cfg = if a.fast {
        AutoencoderConfig::fast()
    } else {
        AutoencoderConfig::paper()
    };
    cfg.input = data.size.0.min(data.size.1) as usize;
    cfg.epochs = 1;
    let mut net = KeypointAutoencoder::new(cfg.clone())?;
    let t = Instant::now();
    net.train(&data, &train, |_, _, _, _| {})?;
    let seconds = t.elapsed().as_secs_f64();
    if a.json {
        let doc = json!({"framework": "touchtrack (candle 0.9 CPU)", "preset": if a.fast { "fast" } else { "paper" }, "images": train.len(), "batch": cfg.batch,
                         "input": cfg.input, "threads": rayon::current_num_threads(), "epoch_seconds": seconds, "step_seconds": seconds / train.len().div_ceil(cfg.batch) as f64});
        println!("{doc}");
    } else {
        println!(
            "one epoch, {} images of {}×{}, batch {}: {seconds:.2} s",
            train.len(),
            cfg.input,
            cfg.input,
            cfg.batch
        );
    }
    Ok(())
}

/// Arguments of `touchtrack bench simulate`.
#[derive(Args, Debug)]
pub struct SimulateBenchArgs {
    /// Image sizes to measure (WxH, repeatable).
    #[arg(long, default_values = ["64x64", "240x320"])]
    pub image_size: Vec<super::simulate::ImageSize>,
    /// Sequences per shape and size.
    #[arg(long, default_value_t = 2)]
    pub sequences: usize,
}

fn simulate_bench(a: &SimulateBenchArgs) -> Result<()> {
    use rayon::prelude::*;
    use touchtrack_geometry::{Shape, ShapeKind};
    use touchtrack_sim::{simulate_sequence, SequenceConfig};
    println!(
        "{:>9} {:>8} {:>14} {:>14}",
        "size",
        "frames",
        "fps 1 thread",
        format!("fps {} threads", rayon::current_num_threads())
    );
    for size in &a.image_size {
        let super::simulate::ImageSize(w, h) = *size;
        let configs: Vec<SequenceConfig> = [ShapeKind::Disc, ShapeKind::Rect, ShapeKind::Ellip]
            .iter()
            .flat_map(|&k| (0..a.sequences).map(move |i| (k, i)))
            .map(|(k, i)| {
                let mut c =
                    SequenceConfig::new(Shape::paper(k), super::simulate::sequence_seed(99, k, i));
                c.render.width = w;
                c.render.height = h;
                c
            })
            .collect();
        let frames: usize = configs.iter().map(|c| c.steps).sum();
        let t = Instant::now();
        for c in &configs {
            std::hint::black_box(simulate_sequence(c).frames.len());
        }
        let one = frames as f64 / t.elapsed().as_secs_f64();
        let t = Instant::now();
        configs.par_iter().for_each(|c| {
            std::hint::black_box(simulate_sequence(c).frames.len());
        });
        let all = frames as f64 / t.elapsed().as_secs_f64();
        println!("{:>9} {:>8} {:>14.0} {:>14.0}", size, frames, one, all);
    }
    println!("(physics with 10 substeps per frame + rendering + pose noise; PNG encoding and disk excluded)");
    Ok(())
}

/// Arguments of `touchtrack bench fixed-lag`.
#[derive(Args, Debug)]
pub struct FixedLagArgs {
    /// Steps to run.
    #[arg(long, default_value_t = 100_000)]
    pub steps: usize,
    /// Window length in steps.
    #[arg(long, default_value_t = 100)]
    pub lag: usize,
    /// Probability of a loop closure (to a pose inside the window) per step.
    #[arg(long, default_value_t = 0.2)]
    pub loop_closure_probability: f64,
    /// Seed of the stream.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

/// Resident set size in MiB (Linux), if it can be read.
fn rss_mib() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/statm").ok()?;
    let pages: f64 = s.split_whitespace().nth(1)?.parse().ok()?;
    Some(pages * 4096.0 / (1024.0 * 1024.0))
}

/// Runs a benchmark.
pub fn run(args: &BenchArgs) -> Result<()> {
    match &args.which {
        Which::FixedLag(a) => fixed_lag(a),
        Which::Simulate(a) => simulate_bench(a),
        Which::Autoencoder(a) => autoencoder_bench(a),
        Which::Chain(a) => chain(a),
        Which::Robustness(a) => crate::commands::robustness::run(a),
        Which::Pushing(a) => crate::commands::push_bench::run(a),
        Which::ForceContact(a) => crate::commands::contact_bench::run(a),
        Which::ContactStep(a) => crate::commands::step_bench::run(a),
    }
}

/// σ of the endless chain's measurements: translation (m) and rotation (rad).
const CHAIN_SIGMA: (f64, f64) = (0.05, 0.01);

fn fixed_lag(a: &FixedLagArgs) -> Result<()> {
    anyhow::ensure!(
        a.lag >= 3 && a.steps >= 2,
        "--lag must be ≥ 3 and --steps ≥ 2"
    );
    anyhow::ensure!(
        (0.0..=1.0).contains(&a.loop_closure_probability),
        "--loop-closure-probability must be in [0, 1]"
    );
    let mut rng = ChaCha8Rng::seed_from_u64(a.seed);
    let (st, sr) = CHAIN_SIGMA;
    let noise = NoiseModel::diagonal(&[st, st, sr])?;
    let mut smoother = FixedLagSmoother::new(
        a.lag as f64,
        Isam2Params {
            relinearize_threshold: 0.01,
            relinearize_skip: 1,
            wildfire_threshold: 0.001,
            ..Default::default()
        },
    )?;
    let mut truth: std::collections::VecDeque<Pose2> = std::collections::VecDeque::new();
    let mut checkpoints = Vec::new();
    let mut next_checkpoint = 1000usize;
    let mut window_ms: Vec<f64> = Vec::with_capacity(1000);
    let mut last = Pose2::identity();
    let start = Instant::now();
    for k in 0..a.steps {
        let key = Key(k as u64);
        let (g, v, p) = chain_step(k, &last, &smoother, &truth, a, &mut rng, &noise)?;
        let t = Instant::now();
        smoother.update(&g, &v, &[(key, k as f64)])?;
        let _estimate = smoother.calculate_estimate();
        window_ms.push(t.elapsed().as_secs_f64() * 1e3);
        truth.push_back(p);
        if truth.len() > a.lag {
            truth.pop_front();
        }
        last = p;
        if k + 1 == next_checkpoint || k + 1 == a.steps {
            checkpoints.push(checkpoint(&smoother, k + 1, &window_ms, &start));
            window_ms.clear();
            next_checkpoint *= 10;
        }
    }
    print_fixed_lag(a, &checkpoints)
}

/// Step `k` of the endless chain: odometry from the last pose (a 0.3 rad turn one step in
/// ten), its initial value from the smoother's estimate, and with `a`'s probability a loop
/// closure to a pose inside the window. Returns the factors, the value and the true pose.
fn chain_step(
    k: usize,
    last: &Pose2,
    smoother: &FixedLagSmoother,
    truth: &std::collections::VecDeque<Pose2>,
    a: &FixedLagArgs,
    rng: &mut ChaCha8Rng,
    noise: &NoiseModel,
) -> Result<(FactorGraph, Values, Pose2)> {
    let (nt, nr) = (
        Normal::new(0.0, CHAIN_SIGMA.0)?,
        Normal::new(0.0, CHAIN_SIGMA.1)?,
    );
    let mut g = FactorGraph::new();
    let mut v = Values::new();
    let key = Key(k as u64);
    let turn = if rng.random::<f64>() < 0.1 { 0.3 } else { 0.0 };
    let p = if k == 0 {
        Pose2::identity()
    } else {
        last.compose(&Pose2::new(1.0, 0.0, turn))
    };
    if k == 0 {
        g.add(PriorFactor::new(key, p, NoiseModel::isotropic(3, 1e-3)?)?);
        v.insert(key, p);
    } else {
        let m = last.between(&p).retract(&Vector3::new(
            nt.sample(rng),
            nt.sample(rng),
            nr.sample(rng),
        ));
        g.add(BetweenFactor::new(
            Key(k as u64 - 1),
            key,
            m,
            noise.clone(),
        )?);
        let prev = smoother
            .estimate(Key(k as u64 - 1))
            .and_then(|x| x.as_pose2().copied())
            .unwrap_or(*last);
        v.insert(key, prev.compose(&m));
        let window = truth.len();
        if window >= 3 && rng.random::<f64>() < a.loop_closure_probability {
            // A loop closure to a pose still inside the window.
            let back = rng.random_range(2..window.min(a.lag - 1).max(3));
            let j = k - back;
            let pj = truth[window - back];
            let m = pj.between(&p).retract(&Vector3::new(
                nt.sample(rng),
                nt.sample(rng),
                nr.sample(rng),
            ));
            g.add(BetweenFactor::new(Key(j as u64), key, m, noise.clone())?);
        }
    }
    Ok((g, v, p))
}

/// The figures of a fixed-lag run after `steps` steps, over the steps since the last
/// checkpoint (step = update + estimate).
#[derive(serde::Serialize)]
pub struct FixedLagCheckpoint {
    /// Steps so far.
    pub steps: usize,
    /// Mean step (ms).
    pub step_ms_mean: f64,
    /// Median step (ms).
    pub step_ms_median: f64,
    /// 99th percentile step (ms).
    pub step_ms_p99: f64,
    /// Slowest step (ms).
    pub step_ms_max: f64,
    /// Resident memory (MiB), where the system says.
    pub rss_mib: Option<f64>,
    /// Variables in the solver.
    pub variables: usize,
    /// Factors in the solver.
    pub factors: usize,
    /// Cliques of its Bayes tree.
    pub cliques: usize,
    /// Allocated variable slots.
    pub slots_variables: usize,
    /// Allocated factor slots.
    pub slots_factors: usize,
    /// Allocated clique slots.
    pub slots_cliques: usize,
    /// Wall time so far (s).
    pub elapsed_seconds: f64,
}

fn checkpoint(
    smoother: &FixedLagSmoother,
    steps: usize,
    window_ms: &[f64],
    start: &Instant,
) -> FixedLagCheckpoint {
    let s = step_stats(window_ms);
    let (vs, fs, cs) = smoother.isam().capacity();
    FixedLagCheckpoint {
        steps,
        step_ms_mean: window_ms.iter().sum::<f64>() / window_ms.len() as f64,
        step_ms_median: s.median,
        step_ms_p99: s.p99,
        step_ms_max: s.max,
        rss_mib: rss_mib(),
        variables: smoother.isam().num_variables(),
        factors: smoother.isam().num_factors(),
        cliques: smoother.isam().num_cliques(),
        slots_variables: vs,
        slots_factors: fs,
        slots_cliques: cs,
        elapsed_seconds: start.elapsed().as_secs_f64(),
    }
}

/// The checkpoints as JSON or as a table.
fn print_fixed_lag(a: &FixedLagArgs, checkpoints: &[FixedLagCheckpoint]) -> Result<()> {
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(
                &json!({"lag": a.lag, "steps": a.steps, "seed": a.seed, "checkpoints": checkpoints})
            )?
        );
    } else {
        println!(
            "fixed-lag smoother: lag {} steps, loop closure probability {}, seed {}",
            a.lag, a.loop_closure_probability, a.seed
        );
        println!("(per-step figures over the steps since the previous checkpoint; step = update + estimate)");
        println!(
            "{:>9} {:>10} {:>10} {:>10} {:>10} {:>9} {:>7} {:>8} {:>22}",
            "steps",
            "mean ms",
            "median ms",
            "p99 ms",
            "max ms",
            "RSS MiB",
            "vars",
            "factors",
            "slots (var/fac/clq)"
        );
        for c in checkpoints {
            println!(
                "{:>9} {:>10.4} {:>10.4} {:>10.4} {:>10.4} {:>9.1} {:>7} {:>8} {:>22}",
                c.steps,
                c.step_ms_mean,
                c.step_ms_median,
                c.step_ms_p99,
                c.step_ms_max,
                c.rss_mib.unwrap_or(f64::NAN),
                c.variables,
                c.factors,
                format!(
                    "{}/{}/{}",
                    c.slots_variables, c.slots_factors, c.slots_cliques
                )
            );
        }
    }
    Ok(())
}
