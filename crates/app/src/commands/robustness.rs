//! `touchtrack bench robustness`: how each tracking mode degrades as the simulated world
//! departs from the estimator's model — simulate at levels between ideal and hard, train once,
//! evaluate every mode at every level on two horizons, plot and tabulate.

use crate::commands::eval::{self, Protocol, RunOptions, Split};
use crate::commands::simulate::{self, SimulateArgs};
use crate::commands::train::{self, FeatureChoice, FeaturesArgs, TransformArgs};
use anyhow::{Context, Result};
use clap::Args;
use serde::Serialize;
use std::path::{Path, PathBuf};
use touchtrack_track::eval::{summarize, Mode};

/// Arguments of `touchtrack bench robustness`.
#[derive(Args, Debug)]
pub struct RobustnessArgs {
    /// World levels to evaluate at (0 = ideal, 0.5 = realistic, 1 = hard), comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "0,0.25,0.5,0.75,1")]
    pub levels: Vec<f64>,
    /// Sequences per shape of the training dataset (realistic world; split 2:1:1, its test
    /// part unused).
    #[arg(long, default_value_t = 8)]
    pub train_sequences: usize,
    /// Test sequences per shape and level on the short horizon.
    #[arg(long, default_value_t = 4)]
    pub sequences: usize,
    /// Frames of a short-horizon sequence (the paper's 15 s).
    #[arg(long, default_value_t = 450)]
    pub steps: usize,
    /// Test streams per shape and level on the long horizon (0 = none).
    #[arg(long, default_value_t = 1)]
    pub long_sequences: usize,
    /// Frames of a long-horizon stream (9000 = 5 min at 30 Hz).
    #[arg(long, default_value_t = 9000)]
    pub long_steps: usize,
    /// Tactile image size.
    #[arg(long, default_value = "64x64")]
    pub image_size: super::simulate::ImageSize,
    /// Auto-encoder epochs.
    #[arg(long, default_value_t = 6)]
    pub epochs: usize,
    /// Seed of every stage.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output folder: datasets, models, `robustness.json`, `robustness.png`.
    #[arg(long, default_value = "touchtrack-robustness")]
    pub out: PathBuf,
    /// Replace an existing output folder.
    #[arg(long)]
    pub force: bool,
    /// Keep the simulated test datasets (5-minute streams take ~200 MB each at 64×64).
    #[arg(long)]
    pub keep_data: bool,
    /// Print the table as JSON.
    #[arg(long)]
    pub json: bool,
}

/// One point of the sweep: a mode's final smoothed errors over the test sequences of one
/// shape at one level and horizon.
#[derive(Clone, Debug, Serialize)]
pub struct RobustnessPoint {
    /// `short` (the paper's 15 s) or `long`.
    pub horizon: String,
    /// Frames per sequence.
    pub steps: usize,
    /// World level.
    pub level: f64,
    /// Shape.
    pub shape: String,
    /// Mode.
    pub mode: String,
    /// Sequences.
    pub sequences: usize,
    /// Final smoothed Euclidean translation RMSE (mm): median, 25th and 75th percentiles.
    pub trans_mm: [f64; 3],
    /// Final smoothed rotation RMSE (deg): median, 25th and 75th percentiles.
    pub rot_deg: [f64; 3],
}

fn simulate_into(
    dir: &Path,
    args: &RobustnessArgs,
    level: f64,
    n: usize,
    steps: usize,
    seed: u64,
) -> Result<()> {
    simulate::run(&SimulateArgs {
        sequences: n,
        seed,
        steps,
        image_size: args.image_size,
        world_level: Some(level),
        quiet: true,
        ..SimulateArgs::new(dir)
    })
}

/// Trains the auto-encoder and the linear keypoint transform network on `data` (the demo's
/// models, every other setting at its default).
fn train_models(data: &Path, models: &Path, args: &RobustnessArgs) -> Result<PathBuf> {
    let (ae, tf) = (models.join("autoencoder"), models.join("learnt"));
    train::features_model(
        &FeaturesArgs {
            epochs: Some(args.epochs),
            seed: args.seed,
            json: true,
            ..FeaturesArgs::new(data, &ae)
        },
        true,
    )?;
    train::transform_model(
        &TransformArgs {
            seed: args.seed,
            json: true,
            feature_model: Some(ae.clone()),
            ..TransformArgs::new(data, FeatureChoice::Keypoint, &tf)
        },
        true,
    )?;
    Ok(tf)
}

/// Every mode on every sequence of `data` (a dataset simulated apart from the training one).
fn evaluate(
    data: &Path,
    model: &Path,
    fixed_lag: Option<usize>,
) -> Result<touchtrack_track::eval::EvalSummary> {
    let opts = RunOptions {
        protocol: Some(Protocol::Recorded),
        model: Some(model.to_path_buf()),
        split: Split::All,
        json: true,
        fixed_lag,
        ..RunOptions::new(data)
    };
    let (runs, _) = eval::run_modes(&opts, &Mode::ALL)?;
    Ok(summarize(&runs))
}

fn points(
    summary: &touchtrack_track::eval::EvalSummary,
    horizon: &str,
    steps: usize,
    level: f64,
) -> Vec<RobustnessPoint> {
    let mut out = Vec::new();
    for (shape, modes) in &summary.shapes {
        for (mode, m) in modes {
            out.push(RobustnessPoint {
                horizon: horizon.into(),
                steps,
                level,
                shape: shape.clone(),
                mode: mode.clone(),
                sequences: m.sequences,
                trans_mm: [
                    m.rmse_trans_mm_median,
                    m.rmse_trans_mm_iqr[0],
                    m.rmse_trans_mm_iqr[1],
                ],
                rot_deg: [
                    m.rmse_rot_deg_median,
                    m.rmse_rot_deg_iqr[0],
                    m.rmse_rot_deg_iqr[1],
                ],
            });
        }
    }
    out
}

/// Removes a test dataset once scored, unless asked to keep it.
fn discard(dir: &Path, args: &RobustnessArgs) -> Result<()> {
    if !args.keep_data {
        std::fs::remove_dir_all(dir).with_context(|| format!("removing {}", dir.display()))?;
    }
    Ok(())
}

/// Lag of the long-horizon streams: bounded per-step cost, several tactile windows deep.
const LONG_LAG: usize = 300;

/// Runs the sweep.
pub fn run(args: &RobustnessArgs) -> Result<()> {
    check_args(args)?;
    let out = touchtrack_io::OutputDir::create(
        &args.out,
        touchtrack_io::Overwrite::from_force(args.force),
    )?;
    let root = out.path();
    let say = |s: String| {
        if !args.json {
            eprintln!("{s}");
        }
    };
    let start = std::time::Instant::now();
    say(format!(
        "[train] realistic world, {} sequences per shape",
        args.train_sequences
    ));
    let train_data = root.join("train-data");
    simulate_into(&train_data, args, 0.5, args.train_sequences, 450, args.seed)?;
    let model = train_models(&train_data, &root.join("models"), args)?;
    let mut table = Vec::new();
    for (i, &level) in args.levels.iter().enumerate() {
        let dir = root.join(format!("level-{level:.2}"));
        let elapsed = start.elapsed().as_secs_f64();
        table.extend(level_points(&dir, args, &model, i, level, elapsed, &say)?);
    }
    let doc = serde_json::json!({
        "what": "final smoothed Euclidean translation RMSE (mm) and rotation RMSE (deg) per mode, shape, world level and horizon: median and IQR over the test sequences",
        "training": "one model (keypoint auto-encoder + linear transform network) trained and calibrated on a realistic-world dataset (level 0.5); every level's test sequences are simulated apart (other seeds)",
        "long_horizon": format!("fixed-lag smoothing over {LONG_LAG} steps"),
        "levels": args.levels, "seed": args.seed, "seconds": start.elapsed().as_secs_f64(),
        "table": table,
    });
    std::fs::write(
        root.join("robustness.json"),
        serde_json::to_string_pretty(&doc)?,
    )
    .context("writing robustness.json")?;
    std::fs::write(
        root.join("robustness.png"),
        crate::commands::plots::robustness_plot(&table)?,
    )
    .context("writing robustness.png")?;
    out.commit()?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&doc)?);
    } else {
        print_table(&table);
        println!(
            "→ {} ({:.0} s)",
            args.out.join("robustness.png").display(),
            start.elapsed().as_secs_f64()
        );
    }
    Ok(())
}

/// The flags' ranges.
fn check_args(args: &RobustnessArgs) -> Result<()> {
    anyhow::ensure!(!args.levels.is_empty(), "--levels is empty");
    for l in &args.levels {
        anyhow::ensure!(
            (0.0..=1.0).contains(l),
            "--levels: {l} is outside 0 (ideal) to 1 (hard)"
        );
    }
    anyhow::ensure!(
        args.train_sequences >= 4,
        "--train-sequences must be at least 4 (train, validation)"
    );
    anyhow::ensure!(args.sequences >= 1, "--sequences must be at least 1");
    Ok(())
}

/// Level `level` (the `i`-th): its short-horizon test sequences and, if asked, its long
/// ones, simulated into `dir`, evaluated with `model` and discarded unless kept.
fn level_points(
    dir: &Path,
    args: &RobustnessArgs,
    model: &Path,
    i: usize,
    level: f64,
    elapsed: f64,
    say: &dyn Fn(String),
) -> Result<Vec<RobustnessPoint>> {
    let mut points = Vec::new();
    say(format!(
        "[level {level:.2}] short horizon: {} × {} steps per shape ({:.0} s so far)",
        args.sequences, args.steps, elapsed
    ));
    let short = dir.join("short");
    simulate_into(
        &short,
        args,
        level,
        args.sequences,
        args.steps,
        args.seed + 1000 + i as u64,
    )?;
    points.extend(self::points(
        &evaluate(&short, model, None)?,
        "short",
        args.steps,
        level,
    ));
    discard(&short, args)?;
    if args.long_sequences > 0 {
        say(format!(
            "[level {level:.2}] long horizon: {} × {} steps per shape",
            args.long_sequences, args.long_steps
        ));
        let long = dir.join("long");
        simulate_into(
            &long,
            args,
            level,
            args.long_sequences,
            args.long_steps,
            args.seed + 2000 + i as u64,
        )?;
        points.extend(self::points(
            &evaluate(&long, model, Some(LONG_LAG))?,
            "long",
            args.long_steps,
            level,
        ));
        discard(&long, args)?;
    }
    Ok(points)
}

fn print_table(table: &[RobustnessPoint]) {
    println!(
        "{:<6} {:>6} {:<6} {:<11} {:>4} {:>22} {:>20}",
        "horizon",
        "level",
        "shape",
        "mode",
        "seqs",
        "trans mm median (IQR)",
        "rot deg median (IQR)"
    );
    for p in table {
        println!(
            "{:<7} {:>5.2} {:<6} {:<11} {:>4} {:>8.2} ({:>5.1}-{:>5.1}) {:>7.2} ({:>4.1}-{:>4.1})",
            p.horizon,
            p.level,
            p.shape,
            p.mode,
            p.sequences,
            p.trans_mm[0],
            p.trans_mm[1],
            p.trans_mm[2],
            p.rot_deg[0],
            p.rot_deg[1],
            p.rot_deg[2]
        );
    }
}
