//! `touchtrack bench force-contact`: the force contact detector's per-sample precision and
//! recall against the simulator's truth, on pushes at a real F/T sensor's noise.

use anyhow::Result;
use clap::Args;
use serde_json::json;
use touchtrack_geometry::{ObjectOutline, OutlineBase, Polygon, Shape, Vector2};
use touchtrack_sim::{simulate_push, PushSpec};
use touchtrack_track::pushlog::{
    contact_counts, precision_recall, resample, track_log, ContactCounts, ContactSignal,
    ForceContact, LogTrackOptions,
};

/// Arguments of `touchtrack bench force-contact`.
#[derive(Args, Debug)]
pub struct ForceContactArgs {
    /// Pushes per shape and world (1–1000).
    #[arg(long, default_value_t = 8, value_parser = clap::value_parser!(u64).range(1..=1000))]
    pub pushes: u64,
    /// Seed of the first push.
    #[arg(long, default_value_t = 5000)]
    pub seed: u64,
    /// F/T rate (Hz).
    #[arg(long, default_value_t = 100.0)]
    pub ft_rate_hz: f64,
    /// F/T noise σ (N); default: a real rig's.
    #[arg(long, default_value_t = touchtrack_sim::push::REAL_FT_NOISE_N)]
    pub ft_noise: f64,
    /// Largest F/T bias drift (N/s per axis); default: a real rig's.
    #[arg(long, default_value_t = touchtrack_sim::push::REAL_FT_DRIFT_N_PER_S)]
    pub ft_drift: f64,
    /// Boundary tolerance (s): a sample is right when the other signal agrees within it.
    #[arg(long, default_value_t = 0.025)]
    pub tolerance_s: f64,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// The objects of the pushing checks: MIT Push's square, a triangle, a hexagon, a rounded
/// rectangle, a disc and an ellipse.
pub fn bench_objects() -> Vec<(&'static str, ObjectOutline)> {
    let polygon = |v: Vec<(f64, f64)>| {
        let pts: Vec<Vector2> = v.into_iter().map(|(x, y)| Vector2::new(x, y)).collect();
        OutlineBase::Polygon(Polygon::new(&pts).expect("a convex polygon"))
    };
    let regular = |n: usize, r: f64| {
        polygon(
            (0..n)
                .map(|k| {
                    let a = std::f64::consts::TAU * k as f64 / n as f64;
                    (r * a.cos(), r * a.sin())
                })
                .collect(),
        )
    };
    vec![
        ("square", touchtrack_sim::push::mit_push_block()),
        ("triangle", ObjectOutline::sharp(regular(3, 0.07))),
        ("hexagon", ObjectOutline::sharp(regular(6, 0.06))),
        (
            "rounded-rect",
            ObjectOutline::rounded(
                OutlineBase::Shape(Shape::Rect {
                    width: 0.12,
                    height: 0.08,
                }),
                0.01,
            )
            .expect("a valid rounding"),
        ),
        (
            "disc",
            ObjectOutline::sharp(OutlineBase::Shape(Shape::Disc { radius: 0.05 })),
        ),
        (
            "ellipse",
            ObjectOutline::sharp(OutlineBase::Shape(Shape::Ellip {
                width: 0.12,
                height: 0.08,
            })),
        ),
    ]
}

/// The row of the simulated push's tip stream (and of its truth) where `run`'s timeline
/// starts: tracking starts at the first motion-capture pose.
pub fn first_tip_row(
    sim: &touchtrack_sim::SimulatedPush,
    run: &touchtrack_track::pushlog::LogRun,
) -> usize {
    let start = run
        .timeline
        .times
        .first()
        .copied()
        .unwrap_or(f64::NEG_INFINITY);
    sim.log
        .tip
        .iter()
        .position(|(t, _)| *t >= start)
        .unwrap_or(0)
}

/// The flags' ranges.
fn check_args(a: &ForceContactArgs) -> Result<()> {
    anyhow::ensure!(
        a.ft_rate_hz.is_finite() && (10.0..=10_000.0).contains(&a.ft_rate_hz),
        "--ft-rate-hz must be between 10 and 10000"
    );
    anyhow::ensure!(
        (0.0..=100.0).contains(&a.ft_noise) && (0.0..=100.0).contains(&a.ft_drift),
        "--ft-noise and --ft-drift must be between 0 and 100"
    );
    Ok(())
}

/// Runs the benchmark.
pub fn run(a: &ForceContactArgs) -> Result<()> {
    check_args(a)?;
    let mut rows = Vec::new();
    if !a.json {
        println!(
            "per-sample precision / recall, pooled over the pushes and the worst push (±{:.0} ms at the boundaries); F/T at {} Hz, noise σ {} N, bias drift up to {} N/s",
            a.tolerance_s * 1e3, a.ft_rate_hz, a.ft_noise, a.ft_drift
        );
        println!("world      object        pushes | --contact force: P pooled/min  R pooled/min | --contact filtered-force: P pooled/min  R pooled/min | peak N median");
    }
    for (world, level) in [("realistic", 0.5), ("hard", 1.0)] {
        for (name, outline) in bench_objects() {
            let mut spec = PushSpec::mit_push_like(outline, 0.00475);
            spec.level = level;
            spec.ft_rate_hz = a.ft_rate_hz;
            spec.ft_sensor = Some([a.ft_noise, a.ft_drift]);
            let (mut ps, mut rs, mut peaks) = (Vec::new(), Vec::new(), Vec::new());
            let (mut tps, mut trs) = (Vec::new(), Vec::new());
            let (mut pooled_force, mut pooled_tracked) =
                (ContactCounts::default(), ContactCounts::default());
            for k in 0..a.pushes {
                let sim = simulate_push(&spec, a.seed + k);
                let timeline = resample(&sim.log, f64::NEG_INFINITY);
                let wrench = timeline
                    .wrench
                    .as_ref()
                    .ok_or_else(|| anyhow::anyhow!("a simulated push without force"))?;
                let r = ForceContact::default()
                    .detect(&timeline.times, &timeline.tip, wrench)
                    .map_err(anyhow::Error::msg)?;
                let (p, rc) =
                    precision_recall(&timeline.times, &r.flags, &sim.touching, a.tolerance_s);
                ps.push(p);
                rs.push(rc);
                peaks.push(r.peak_n);
                pooled_force = pooled_force
                    + contact_counts(&timeline.times, &r.flags, &sim.touching, a.tolerance_s);
                // The filtered detector as track-log runs it: confirmed by geometry.
                let mut opts = LogTrackOptions::new(spec.outline.clone(), spec.probe_radius);
                opts.contact = ContactSignal::FilteredForce;
                let run = track_log(&sim.log, &opts)?;
                let first = first_tip_row(&sim, &run);
                let truth = &sim.touching[first..first + run.contact.len()];
                let (p, rc) =
                    precision_recall(&run.timeline.times, &run.contact, truth, a.tolerance_s);
                tps.push(p);
                trs.push(rc);
                pooled_tracked = pooled_tracked
                    + contact_counts(&run.timeline.times, &run.contact, truth, a.tolerance_s);
            }
            let q = |v: &[f64], f: f64| touchtrack_track::eval::quantile(v, f);
            let row = json!({
                "world": world, "object": name, "pushes": a.pushes,
                "precision_min": q(&ps, 0.0), "precision_median": q(&ps, 0.5),
                "recall_min": q(&rs, 0.0), "recall_median": q(&rs, 0.5),
                "peak_force_median_n": q(&peaks, 0.5),
                "tracked_precision_min": q(&tps, 0.0), "tracked_precision_median": q(&tps, 0.5),
                "tracked_recall_min": q(&trs, 0.0), "tracked_recall_median": q(&trs, 0.5),
                "pooled_precision": pooled_force.precision(), "pooled_recall": pooled_force.recall(),
                "tracked_pooled_precision": pooled_tracked.precision(),
                "tracked_pooled_recall": pooled_tracked.recall(),
            });
            if !a.json {
                println!(
                    "{world:<10} {name:<13} {:>6} | {:>13.3} / {:<5.3}  {:.3} / {:<5.3} | {:>29.3} / {:<5.3}  {:.3} / {:<5.3} | {:.2}",
                    a.pushes,
                    pooled_force.precision(),
                    q(&ps, 0.0),
                    pooled_force.recall(),
                    q(&rs, 0.0),
                    pooled_tracked.precision(),
                    q(&tps, 0.0),
                    pooled_tracked.recall(),
                    q(&trs, 0.0),
                    q(&peaks, 0.5)
                );
            }
            rows.push(row);
        }
    }
    if a.json {
        println!("{}", serde_json::to_string_pretty(&rows)?);
    }
    Ok(())
}
