//! `simulate-push`: simulated pushes written in the MIT Push and push-log formats (and MCAP,
//! bags).

use super::*;
use crate::commands::{prepare_output, write_dir};
use anyhow::{bail, Context, Result};
use clap::builder::TypedValueParser;
use clap::{Args, ValueEnum};
use std::path::{Path, PathBuf};
use touchtrack_data::{write_push_log, ObjectDescription, PushLog, PushLogFormat};
use touchtrack_geometry::ObjectOutline;

/// World presets of simulated pushes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum PushWorldChoice {
    /// The estimator's own model.
    Ideal,
    /// Level 0.5.
    Realistic,
    /// Level 1.
    Hard,
}

/// Which formats `simulate-push` writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum LogFormatChoice {
    /// MIT Push JSON (`mit-push/push_%04d.json`; the object and probe are not in the file).
    MitPush,
    /// Our push log (`push-log/push_%04d.json` with the object, probe and streams).
    PushLog,
    /// Both.
    Both,
    /// MCAP recordings with ROS 2 messages (`mcap/push_%04d.mcap`: PoseStamped on
    /// `/object/pose` and `/tip/pose`, WrenchStamped on `/ft/wrench`); the object and probe
    /// are not in the file.
    Mcap,
    /// ROS 1 bags (`bag/push_%04d.bag`, uncompressed: the same topics and messages as MCAP).
    Bag,
    /// All four.
    All,
}

/// `touchtrack simulate-push`.
#[derive(Args, Debug)]
pub struct SimulatePushArgs {
    /// Output folder: `mit-push/` and/or `push-log/` with `push_%04d.json`, and `worlds.json`
    /// (what each push's world was, which the estimator is not told).
    #[arg(long)]
    pub out: PathBuf,
    /// Replace an existing --out.
    #[arg(long)]
    pub force: bool,
    /// The object and probe (default: MIT Push's 99 mm square block, a 4.75 mm probe).
    #[command(flatten)]
    pub object: ObjectFlags,
    /// Pushes to simulate (1–10000).
    #[arg(long, default_value_t = 8, value_parser = clap::value_parser!(u64).range(1..=10_000).map(|v| v as usize))]
    pub pushes: usize,
    /// Seed of the first push (push k uses seed + k).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// How far the world departs from the estimator's model.
    #[arg(long, value_enum, default_value = "realistic")]
    pub world: PushWorldChoice,
    /// Formats to write.
    #[arg(long, value_enum, default_value = "both")]
    pub format: LogFormatChoice,
    /// F/T noise σ (N). Default: a real rig's (0.25 N) in the realistic and hard worlds, the
    /// estimator's own 0.05 N in the ideal one.
    #[arg(long)]
    pub ft_noise: Option<f64>,
    /// Largest F/T bias drift (N/s per axis, uniform per push). Default: a real rig's (0.15
    /// N/s) in the realistic and hard worlds, none in the ideal one.
    #[arg(long)]
    pub ft_drift: Option<f64>,
    /// Record as a miscalibrated rig would: `X,Y,THETA,TAU,MX,MY` — the motion capture's frame
    /// off the robot's by (X, Y) m and THETA degrees, the robot's clock late by TAU s, the
    /// marker off the object's origin by (MX, MY) m (what `calibrate` should find).
    #[arg(long, allow_hyphen_values = true)]
    pub rig_error: Option<String>,
}

/// The `--rig-error` of `simulate-push`.
pub(crate) fn parse_rig_error(
    s: &str,
    object: &str,
) -> Result<touchtrack_track::rig::RigCalibration> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("--rig-error {s:?}: expected X,Y,THETA,TAU,MX,MY"))?;
    match v.as_slice() {
        [x, y, th, tau, mx, my] if v.iter().all(|x| x.is_finite()) && tau.abs() < 1.0 => {
            Ok(touchtrack_track::rig::RigCalibration {
                frame: [*x, *y, th.to_radians()],
                time_offset_s: *tau,
                markers: [(object.to_string(), [*mx, *my])].into(),
            })
        }
        _ => bail!(
            "--rig-error {s:?}: expected six finite numbers X,Y,THETA(°),TAU(s, |τ| < 1),MX,MY"
        ),
    }
}

/// Runs `simulate-push`.
pub fn run_simulate_push(args: &SimulatePushArgs) -> Result<()> {
    let overwrite = prepare_output(&args.out, args.force, &[])?;
    let outline = match args.object.spec()? {
        Some(s) => s.outline().map_err(|e| anyhow::anyhow!("--shape: {e}"))?,
        None => touchtrack_sim::push::mit_push_block(),
    };
    let radius = args.object.probe_radius.unwrap_or(0.00475);
    if !(radius.is_finite() && radius > 0.0 && radius < 0.5) {
        bail!(
            "--probe-radius {}: expected a radius in (0, 0.5) m",
            touchtrack_data::short_number(radius)
        );
    }
    let spec = push_spec(args, outline, radius)?;
    let mit = (PushLogFormat::MitPush, "mit-push");
    let ours = (PushLogFormat::PushLog, "push-log");
    let mcap = (PushLogFormat::Mcap, "mcap");
    let bag = (PushLogFormat::RosBag, "bag");
    let formats: &[(PushLogFormat, &str)] = match args.format {
        LogFormatChoice::MitPush => &[mit],
        LogFormatChoice::PushLog => &[ours],
        LogFormatChoice::Both => &[mit, ours],
        LogFormatChoice::Mcap => &[mcap],
        LogFormatChoice::Bag => &[bag],
        LogFormatChoice::All => &[mit, ours, mcap, bag],
    };
    let rig_error = args
        .rig_error
        .as_deref()
        .map(|s| parse_rig_error(s, "object"))
        .transpose()?;
    write_dir(&args.out, overwrite, |dir| {
        let mut worlds = Vec::new();
        for k in 0..args.pushes {
            let mut sim = touchtrack_sim::simulate_push(&spec, args.seed + k as u64);
            if let Some(e) = &rig_error {
                sim.log = e.unapply(&sim.log, "object");
            }
            write_push(dir, k, &sim.log, formats)?;
            worlds.push(serde_json::json!({
                "push": k,
                "seed": args.seed + k as u64,
                "rotation_deg": touchtrack_sim::push::total_rotation(&sim.truth).to_degrees(),
                "travel_m": touchtrack_sim::push::travel(&sim.truth),
                "world": sim.world,
            }));
        }
        let meta = serde_json::json!({
            "rig_error": rig_error,
            "object": ObjectDescription::of_outline(&spec.outline),
            "probe_radius_m": radius,
            "pushes": worlds,
        });
        touchtrack_data::write_atomic(
            &dir.join("worlds.json"),
            &serde_json::to_vec_pretty(&meta)?,
        )?;
        Ok(())
    })?;
    eprintln!(
        "wrote {} pushes to {} (worlds.json records what the estimator is not told)",
        args.pushes,
        args.out.display()
    );
    Ok(())
}

/// The simulated pushes' world: the F/T sensor at a real rig's noise and drift unless ideal
/// (or as the flags say), the world level.
pub(crate) fn push_spec(
    args: &SimulatePushArgs,
    outline: ObjectOutline,
    radius: f64,
) -> Result<touchtrack_sim::PushSpec> {
    let mut spec = touchtrack_sim::PushSpec::mit_push_like(outline, radius);
    let real = args.world != PushWorldChoice::Ideal;
    let (noise, drift) = match real {
        true => (
            touchtrack_sim::push::REAL_FT_NOISE_N,
            touchtrack_sim::push::REAL_FT_DRIFT_N_PER_S,
        ),
        false => (0.05, 0.0),
    };
    if real || args.ft_noise.is_some() || args.ft_drift.is_some() {
        let (noise, drift) = (
            args.ft_noise.unwrap_or(noise),
            args.ft_drift.unwrap_or(drift),
        );
        anyhow::ensure!(
            (0.0..=100.0).contains(&noise) && (0.0..=100.0).contains(&drift),
            "--ft-noise and --ft-drift must be between 0 and 100"
        );
        spec.ft_sensor = Some([noise, drift]);
    }
    spec.level = match args.world {
        PushWorldChoice::Ideal => 0.0,
        PushWorldChoice::Realistic => 0.5,
        PushWorldChoice::Hard => 1.0,
    };
    Ok(spec)
}

/// Push `k`'s log in every format asked, `push_KKKK.*` under each format's folder.
pub(crate) fn write_push(
    dir: &Path,
    k: usize,
    log: &PushLog,
    formats: &[(PushLogFormat, &str)],
) -> Result<()> {
    for (format, sub) in formats {
        let d = dir.join(sub);
        std::fs::create_dir_all(&d)?;
        match format {
            PushLogFormat::Mcap => {
                touchtrack_ros::pushlog::write_push_log(&d.join(format!("push_{k:04}.mcap")), log)?
            }
            PushLogFormat::RosBag => touchtrack_ros::pushlog::write_push_log_bag(
                &d.join(format!("push_{k:04}.bag")),
                log,
            )?,
            _ => write_push_log(&d.join(format!("push_{k:04}.json")), log, *format)?,
        }
    }
    Ok(())
}
