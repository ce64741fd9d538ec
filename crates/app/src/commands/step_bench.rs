//! `touchtrack bench contact-step`: where a contact step's update goes and how close it is to
//! the floor of its dense kernels, on the tracker itself (a simulated disc push, oracle mode:
//! the learnt mode's ~30 tactile factors per contact step, no network needed) and on the
//! pushing-graph proxy that `bench/gtsam_push_proxy.py` times in GTSAM (`bench/contact_step_vs_gtsam.sh`
//! runs both in one go). One thread.

use super::eval::{self, Protocol, RunOptions, Split};
use super::simulate::{self, ImageSize, ShapeChoice, SimulateArgs};
use anyhow::{Context, Result};
use clap::builder::TypedValueParser as _;
use clap::Args;
use serde::Serialize;
use std::path::PathBuf;
use std::time::Instant;
use touchtrack_graph::synthetic::push_proxy_step;
use touchtrack_graph::{Isam2, Isam2Params, Key, TopOrdering, UpdateProfile};
use touchtrack_track::eval::Mode;
use touchtrack_track::stats::quantile;

/// Arguments of `touchtrack bench contact-step`.
#[derive(Args, Debug)]
pub struct ContactStepArgs {
    /// Steps of the proxy graph and of the simulated push (the paper's 450 = 15 s at 30 Hz).
    #[arg(long, default_value_t = 450, value_parser = clap::value_parser!(u64).range(50..=200_000).map(|v| v as usize))]
    pub steps: usize,
    /// A dataset to track instead of the simulated disc push (`touchtrack simulate` layout).
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// Seed of the simulated push.
    #[arg(long, default_value_t = 8)]
    pub seed: u64,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// The profile of one graph's contact steps: medians over them (ms) and the floor.
#[derive(Clone, Debug, Serialize)]
pub struct ContactStepProfile {
    /// What was timed.
    pub graph: String,
    /// Steps, and of them contact steps.
    pub steps: usize,
    /// Contact steps.
    pub contact_steps: usize,
    /// Whole step (update + the estimate read back), median / p99 / max over all steps (ms).
    pub step_ms: [f64; 3],
    /// The update of contact steps: median and p99 (ms).
    pub contact_update_ms: [f64; 2],
    /// Medians over contact steps by phase (ms): gather, relinearize, symbolic, assemble,
    /// extend-add, factor, solve, estimate.
    pub phases_ms: [f64; 8],
    /// Fronts re-eliminated per contact step (median), the largest front (median of each
    /// step's largest), MFlop per contact step (median).
    pub fronts: f64,
    /// See `fronts`.
    pub largest_front: f64,
    /// Cached factors assembled per contact step (median).
    pub factors_assembled: f64,
    /// See `fronts`.
    pub mflop: f64,
    /// The floor (ms), median over contact steps: each step's dense work at the throughput
    /// measured, warm and alone, at its two largest fronts' own shapes (the rest of its flops
    /// at the largest's; smaller fronts run slower, so this is below what they could cost).
    pub floor_ms: f64,
    /// The floor with the kernel timed at a third frontal instead (its first definition; a
    /// partial factorisation runs faster than a whole one, so this floor is lower).
    pub floor_third_frontal_ms: f64,
    /// The largest front's frontal dimension (median).
    pub largest_front_frontal: f64,
    /// Throughput of the dense kernel at the median largest front and split (GFlop/s).
    pub kernel_gflops: f64,
    /// The contact update's median over the floor.
    pub over_floor: f64,
    /// Contact steps the solver's root-extension fast path took.
    pub extended_root_steps: usize,
}

const PHASES: [&str; 8] = [
    "gather",
    "relinearize",
    "symbolic",
    "assemble",
    "extend-add",
    "factor",
    "solve",
    "estimate",
];

fn phases(p: &UpdateProfile) -> [f64; 8] {
    [
        p.gather,
        p.relinearize,
        p.symbolic,
        p.assemble,
        p.extend_add,
        p.factor,
        p.solve,
        p.estimate,
    ]
}

/// The dense kernel's throughput by front shape, each shape timed once (warm, alone).
#[derive(Default)]
struct KernelTimes {
    gflops: std::collections::HashMap<(usize, usize), f64>,
}

impl KernelTimes {
    /// GFlop/s of partially eliminating an `n`-dimension front with `nf` frontal.
    fn gflops(&mut self, nf: usize, n: usize) -> f64 {
        let n = n.max(1);
        let nf = nf.clamp(1, n);
        // Median of 31 runs per shape: the steps' shapes are many (the window's size moves).
        *self.gflops.entry((nf, n)).or_insert_with(|| {
            let s = Isam2::dense_front_seconds(nf, n - nf, 31);
            UpdateProfile::flops_of_front(nf, n - nf) / s.max(1e-12) / 1e9
        })
    }

    /// One update's floor (s): its two largest fronts at their own throughput, the rest of
    /// its flops at the largest's.
    fn floor_s(&mut self, p: &UpdateProfile) -> f64 {
        if p.largest_front == 0 {
            return 0.0;
        }
        let mut rest = p.front_flops;
        let mut s = 0.0;
        for (n, nf) in [
            (p.largest_front, p.largest_front_frontal),
            (p.second_front, p.second_front_frontal),
        ] {
            if n > 0 && nf > 0 {
                let f = UpdateProfile::flops_of_front(nf, n - nf);
                rest -= f;
                s += f / (self.gflops(nf, n) * 1e9);
            }
        }
        let largest = self.gflops(p.largest_front_frontal, p.largest_front);
        s + rest.max(0.0) / (largest * 1e9)
    }
}

/// Medians and the floor over the contact steps' profiles.
fn profile_of(
    graph: &str,
    step_s: &[f64],
    contact: &[bool],
    profiles: &[UpdateProfile],
) -> ContactStepProfile {
    let ms: Vec<f64> = step_s.iter().map(|s| s * 1e3).collect();
    let touching: Vec<&UpdateProfile> = profiles
        .iter()
        .zip(contact)
        .filter(|(_, c)| **c)
        .map(|(p, _)| p)
        .collect();
    let median = |f: &dyn Fn(&UpdateProfile) -> f64| {
        quantile(&touching.iter().map(|p| f(p)).collect::<Vec<_>>(), 0.5)
    };
    let update: Vec<f64> = touching.iter().map(|p| p.total() * 1e3).collect();
    let mut phases_ms = [0.0; 8];
    for (i, v) in phases_ms.iter_mut().enumerate() {
        *v = median(&|p| phases(p)[i] * 1e3);
    }
    let flops = median(&|p| p.front_flops);
    let largest = median(&|p| p.largest_front as f64);
    let split = median(&|p| p.largest_front_frontal as f64);
    let mut kernel = KernelTimes::default();
    // Each step's floor: its two largest fronts at their own shapes' throughput (a whole
    // factorisation runs slower than a partial one, a thin one slower still), the rest at
    // the largest's.
    let floors: Vec<f64> = touching.iter().map(|p| kernel.floor_s(p)).collect();
    let floor_ms = quantile(&floors, 0.5) * 1e3;
    let n = largest.round().max(1.0) as usize;
    let gflops = kernel.gflops(split.round() as usize, n);
    // As the floor was first defined: every flop at a third-frontal front of the largest size.
    let floor_third_ms = flops / (kernel.gflops(n / 3, n) * 1e9) * 1e3;
    let contact_median = quantile(&update, 0.5);
    let extended_root_steps = touching.iter().filter(|p| p.extended_root).count();
    ContactStepProfile {
        graph: graph.to_string(),
        steps: step_s.len(),
        contact_steps: touching.len(),
        step_ms: [
            quantile(&ms, 0.5),
            quantile(&ms, 0.99),
            ms.iter().copied().fold(0.0, f64::max),
        ],
        contact_update_ms: [contact_median, quantile(&update, 0.99)],
        phases_ms,
        fronts: median(&|p| p.fronts as f64),
        factors_assembled: median(&|p| p.factors_assembled as f64),
        largest_front: largest,
        mflop: flops / 1e6,
        floor_ms,
        floor_third_frontal_ms: floor_third_ms,
        largest_front_frontal: split,
        kernel_gflops: gflops,
        over_floor: contact_median / floor_ms.max(1e-12),
        extended_root_steps,
    }
}

/// The proxy graph in our iSAM2 with the GTSAM script's parameters (β 0.1, every step) and
/// the top ordered by `ordering` (AMD as GTSAM's COLAMD; insertion as the tracker).
fn proxy(steps: usize, ordering: TopOrdering) -> Result<ContactStepProfile> {
    let mut isam = Isam2::new(Isam2Params {
        relinearize_threshold: 0.1,
        relinearize_skip: 1,
        ordering,
        ..Default::default()
    });
    let (mut step_s, mut contact, mut profiles) = (Vec::new(), Vec::new(), Vec::new());
    for t in 0..steps {
        let (g, v, c) = push_proxy_step(t)?;
        let start = Instant::now();
        let report = isam.update(&g, &v, &[])?;
        let pose = isam.estimate(Key::symbol('o', t as u64));
        step_s.push(start.elapsed().as_secs_f64());
        std::hint::black_box(pose);
        contact.push(c);
        profiles.push(report.profile);
    }
    let name = match ordering {
        TopOrdering::Amd => "proxy (ours, AMD)",
        TopOrdering::Insertion => "proxy (ours, insertion order)",
    };
    Ok(profile_of(name, &step_s, &contact, &profiles))
}

/// The tracker on a dataset (default: one simulated disc push), oracle mode, default settings
/// (`general_path`: every update by the general re-elimination, for comparison).
fn tracker(a: &ContactStepArgs, general_path: bool) -> Result<ContactStepProfile> {
    let scratch =
        std::env::temp_dir().join(format!("touchtrack-contact-step-{}", std::process::id()));
    let data = match &a.data {
        Some(d) => d.clone(),
        None => {
            let sim = SimulateArgs {
                shape: ShapeChoice::Disc,
                sequences: 1,
                steps: a.steps,
                image_size: ImageSize(32, 32),
                seed: a.seed,
                quiet: true,
                ..SimulateArgs::new(&scratch)
            };
            simulate::run(&sim).context("simulating the disc push")?;
            scratch.clone()
        }
    };
    let opts = RunOptions {
        protocol: Some(Protocol::Recorded),
        split: Split::All,
        json: true,
        general_path,
        ..RunOptions::new(data)
    };
    let runs = eval::run_modes(&opts, &[Mode::Oracle]);
    if a.data.is_none() {
        std::fs::remove_dir_all(&scratch).ok();
    }
    let (runs, _) = runs?;
    let (mut step_s, mut contact, mut profiles) = (Vec::new(), Vec::new(), Vec::new());
    for r in &runs {
        step_s.extend(r.update_ms.iter().map(|ms| ms / 1e3));
        contact.extend(r.contact.iter().copied());
        profiles.extend(r.update_profile.iter().copied());
    }
    let name = if general_path {
        "tracker (oracle, general path)"
    } else {
        "tracker (oracle)"
    };
    Ok(profile_of(name, &step_s, &contact, &profiles))
}

fn print(p: &ContactStepProfile) {
    println!(
        "{}: {} steps ({} in contact, {} of them on the root-extension path); step median {:.3} ms, p99 {:.3} ms, max {:.2} ms; contact update median {:.3} ms, p99 {:.3} ms",
        p.graph, p.steps, p.contact_steps, p.extended_root_steps, p.step_ms[0], p.step_ms[1], p.step_ms[2],
        p.contact_update_ms[0], p.contact_update_ms[1]
    );
    let phases: Vec<String> = PHASES
        .iter()
        .zip(p.phases_ms)
        .map(|(n, v)| format!("{n} {v:.3}"))
        .collect();
    println!("  phases, median ms: {}", phases.join(", "));
    println!(
        "  {:.0} fronts ({:.0} factors assembled), largest {:.0} ({:.0} frontal), {:.2} MFlop per contact step; kernel {:.2} GFlop/s at that front → floor {:.3} ms (at a third frontal {:.3}); update / floor {:.1}×",
        p.fronts, p.factors_assembled, p.largest_front, p.largest_front_frontal, p.mflop, p.kernel_gflops, p.floor_ms, p.floor_third_frontal_ms, p.over_floor
    );
}

/// Runs the benchmark on one thread.
pub fn run(a: &ContactStepArgs) -> Result<()> {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build()?;
    let profiles = pool.install(|| -> Result<_> {
        Ok([
            proxy(a.steps, TopOrdering::Amd)?,
            proxy(a.steps, TopOrdering::Insertion)?,
            tracker(a, false)?,
            tracker(a, true)?,
        ])
    })?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&profiles)?);
    } else {
        profiles.iter().for_each(print);
    }
    Ok(())
}
