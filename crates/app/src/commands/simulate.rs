//! `touchtrack simulate`: seeded, parallel, deterministic dataset generation.

use anyhow::{bail, Result};
use clap::{Args, ValueEnum};
use std::path::PathBuf;
use touchtrack_data::SplitRule;
use touchtrack_geometry::ShapeKind;
use touchtrack_io::{OutputDir, Overwrite};
pub use touchtrack_sim::dataset::sequence_seed;
use touchtrack_sim::{write_dataset, DatasetSpec, WorldPreset};

/// Which shapes to simulate.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ShapeChoice {
    /// The paper's disc.
    Disc,
    /// The paper's rectangle.
    Rect,
    /// The paper's ellipse.
    Ellip,
    /// All three.
    All,
}

/// Arguments of `touchtrack simulate`.
#[derive(Args, Debug)]
pub struct SimulateArgs {
    /// Object shape(s).
    #[arg(long, value_enum, default_value = "all")]
    pub shape: ShapeChoice,
    /// Sequences per shape.
    #[arg(long, default_value_t = 10)]
    pub sequences: usize,
    /// Seed: the same seed gives byte-identical files.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output folder (created whole at the end; one subfolder per shape).
    #[arg(long)]
    pub out: PathBuf,
    /// Replace an existing output folder (never merged into).
    #[arg(long)]
    pub force: bool,
    /// Frames per sequence (30 Hz).
    #[arg(long, default_value_t = 450)]
    pub steps: usize,
    /// Stored image size WxH (native DIGIT is 240x320).
    #[arg(long, default_value = "64x64")]
    pub image_size: ImageSize,
    /// Physics substeps per frame (10 to 1000).
    #[arg(long, default_value_t = 10)]
    pub substeps: usize,
    /// Split rule TRAIN:VALIDATION:TEST of the paper layout's folders (per shape, by sequence
    /// index; the same default as `train` and `eval` use on the seq layout).
    #[arg(long, default_value = "2:1:1")]
    pub split_rule: String,
    /// The world the objects are pushed in: `ideal` is the estimator's own model (byte for
    /// byte the simulator before worlds existed), `realistic` and `hard` depart from it in
    /// pressure distribution, kinematics, gel compliance and shape (see docs/guide.md).
    #[arg(long, value_enum, default_value = "realistic")]
    pub world: WorldChoice,
    /// A world between ideal (0) and hard (1), instead of --world (realistic is 0.5).
    #[arg(long)]
    pub world_level: Option<f64>,
    /// Do not show a progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// World presets on the command line.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum WorldChoice {
    /// The estimator's own model.
    Ideal,
    /// Level 0.5 of every departure.
    Realistic,
    /// Level 1.
    Hard,
}

impl SimulateArgs {
    /// The world level of these arguments.
    pub fn level(&self) -> Result<f64> {
        match self.world_level {
            Some(l) if (0.0..=1.0).contains(&l) => Ok(l),
            Some(l) => bail!("--world-level {l} is out of range (0 = ideal to 1 = hard)"),
            None => Ok(match self.world {
                WorldChoice::Ideal => WorldPreset::Ideal,
                WorldChoice::Realistic => WorldPreset::Realistic,
                WorldChoice::Hard => WorldPreset::Hard,
            }
            .level()),
        }
    }
}

/// An image size `WxH` on the command line (8 to 2048 pixels each), parsed by clap.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ImageSize(pub u32, pub u32);

impl std::str::FromStr for ImageSize {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let (w, h) = s
            .split_once(['x', 'X'])
            .ok_or_else(|| format!("{s:?}: expected WxH, e.g. 64x64"))?;
        let w: u32 = w.trim().parse().map_err(|_| format!("{s:?}: bad width"))?;
        let h: u32 = h.trim().parse().map_err(|_| format!("{s:?}: bad height"))?;
        if !(8..=2048).contains(&w) || !(8..=2048).contains(&h) {
            return Err(format!(
                "{s:?}: width and height must be between 8 and 2048"
            ));
        }
        Ok(ImageSize(w, h))
    }
}

impl std::fmt::Display for ImageSize {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}x{}", self.0, self.1)
    }
}

/// Largest `--sequences` (per shape) and `--steps` accepted.
pub const MAX_SEQUENCES: usize = 100_000;
/// Largest `--steps` (about 9 h at 30 Hz).
pub const MAX_STEPS: usize = 1_000_000;
/// A sequence's frames are held in memory until written: at most this many image bytes.
const MAX_SEQUENCE_IMAGE_BYTES: u64 = 2 << 30;

/// Checks the counts before anything is allocated.
fn check_sizes(args: &SimulateArgs, size: (u32, u32)) -> Result<()> {
    anyhow::ensure!(
        (1..=MAX_SEQUENCES).contains(&args.sequences),
        "--sequences {} is out of range (1 to {MAX_SEQUENCES})",
        args.sequences
    );
    anyhow::ensure!(
        (60..=MAX_STEPS).contains(&args.steps),
        "--steps {} is out of range (60 to {MAX_STEPS}; the first 2 s are contact-free)",
        args.steps
    );
    anyhow::ensure!(
        (10..=1000).contains(&args.substeps),
        "--substeps {} is out of range (10 to 1000)",
        args.substeps
    );
    let bytes = args.steps as u64 * size.0 as u64 * size.1 as u64 * 3;
    anyhow::ensure!(
        bytes <= MAX_SEQUENCE_IMAGE_BYTES,
        "--steps {} at {}x{} needs {:.1} GiB of images per sequence in memory (at most {} GiB): \
         use fewer steps or smaller images",
        args.steps,
        size.0,
        size.1,
        bytes as f64 / (1u64 << 30) as f64,
        MAX_SEQUENCE_IMAGE_BYTES >> 30
    );
    Ok(())
}

/// Runs `simulate`.
pub fn run(args: &SimulateArgs) -> Result<()> {
    let size = (args.image_size.0, args.image_size.1);
    check_sizes(args, size)?;
    let rule =
        SplitRule::parse(&args.split_rule).map_err(|e| anyhow::anyhow!("--split-rule {e}"))?;
    let out = OutputDir::create(&args.out, Overwrite::from_force(args.force))?;
    let kinds: Vec<ShapeKind> = match args.shape {
        ShapeChoice::Disc => vec![ShapeKind::Disc],
        ShapeChoice::Rect => vec![ShapeKind::Rect],
        ShapeChoice::Ellip => vec![ShapeKind::Ellip],
        ShapeChoice::All => vec![ShapeKind::Disc, ShapeKind::Rect, ShapeKind::Ellip],
    };
    let spec = DatasetSpec {
        kinds,
        sequences: args.sequences,
        seed: args.seed,
        steps: args.steps,
        image_size: size,
        substeps: args.substeps,
        split_rule: rule,
        world_level: args.level()?,
    };
    let jobs = spec.kinds.len() * spec.sequences;
    let bar = crate::commands::progress_bar(jobs as u64, "simulate", args.quiet)?;
    bar.set_message("sequences");
    let start = std::time::Instant::now();
    // The manifest goes last and the folder moves into place whole, so an interrupted run
    // leaves no dataset at all, never a partial one.
    write_dataset(out.path(), &spec, &|| bar.inc(1))?;
    bar.finish_and_clear();
    let seconds = start.elapsed().as_secs_f64();
    let frames = jobs * args.steps;
    out.commit()?;
    if !args.quiet {
        println!(
            "simulated {} sequences × {} frames ({} frames) in {:.1} s ({:.0} frames/s) → {}",
            jobs,
            args.steps,
            frames,
            seconds,
            frames as f64 / seconds,
            args.out.display()
        );
    }
    Ok(())
}
