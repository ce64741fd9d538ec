//! `touchtrack demo`: the main job on an embedded default — simulate a small dataset, train the
//! default tactile models, evaluate every tracking mode on the held-out sequences, write the
//! report and print the table.

use crate::commands::args_with;
use crate::commands::eval::{self, EvalArgs, RunOptions};
use crate::commands::fit::{self, FitArgs};
use crate::commands::simulate::{self, SimulateArgs, WorldChoice};
use crate::commands::train::{self, FeaturesArgs, TransformArgs};
use anyhow::Result;
use clap::builder::TypedValueParser;
use clap::Args;
use serde_json::json;
use std::ffi::OsStr;
use std::path::PathBuf;
use std::time::Instant;
use touchtrack_track::eval::EvalSummary;

/// Arguments of `touchtrack demo`.
#[derive(Args, Debug)]
pub struct DemoArgs {
    /// Output folder: `data/`, `models/`, `report/` (built whole, moved into place at the end).
    #[arg(long, default_value = "touchtrack-demo")]
    pub out: PathBuf,
    /// Replace an existing output folder.
    #[arg(long)]
    pub force: bool,
    /// Sequences per shape, divided 2:1:1 into train, validation (calibration) and test in
    /// file order (at least 4).
    #[arg(long, default_value_t = 8)]
    pub sequences: usize,
    /// Tactile image size WxH.
    #[arg(long, default_value = "64x64")]
    pub image_size: super::simulate::ImageSize,
    /// Auto-encoder epochs, 1 to 10000.
    #[arg(long, default_value_t = 6, value_parser = clap::value_parser!(u64).range(1..=10_000).map(|v| v as usize))]
    pub epochs: usize,
    /// The world the sequences are simulated in.
    #[arg(long, value_enum, default_value = "realistic")]
    pub world: WorldChoice,
    /// Seed of every stage.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

/// Runs the demo.
pub fn run(args: &DemoArgs) -> Result<()> {
    anyhow::ensure!(
        args.sequences >= 4,
        "--sequences must be at least 4 (2 to train on, 1 to calibrate on, 1 to test on)"
    );
    let start = Instant::now();
    let out = touchtrack_io::OutputDir::create(
        &args.out,
        touchtrack_io::Overwrite::from_force(args.force),
    )?;
    let data = out.path().join("data");
    let models = out.path().join("models");
    let say = |s: String| {
        if !args.json {
            eprintln!("{s}");
        }
    };
    say(format!(
        "[1/5] simulating {} sequences per shape ({} px) → {}",
        args.sequences,
        args.image_size,
        args.out.join("data").display()
    ));
    simulate::run(&SimulateArgs {
        sequences: args.sequences,
        seed: args.seed,
        image_size: args.image_size,
        world: args.world,
        quiet: true,
        ..args_with([OsStr::new("--out"), data.as_os_str()])?
    })?;
    let t_sim = start.elapsed().as_secs_f64();
    say("[2/5] training the keypoint auto-encoder (fast preset)".into());
    let ae_dir = models.join("autoencoder");
    let ae = train::features_model(
        &FeaturesArgs {
            epochs: Some(args.epochs),
            seed: args.seed,
            json: args.json,
            ..args_with([
                OsStr::new("--data"),
                data.as_os_str(),
                OsStr::new("--out"),
                ae_dir.as_os_str(),
            ])?
        },
        args.json,
    )?;
    let t_ae = start.elapsed().as_secs_f64();
    say("[3/5] training the transform network (linear, learnt features)".into());
    let tf_dir = models.join("learnt");
    let tf = train::transform_model(
        &TransformArgs {
            seed: args.seed,
            json: args.json,
            ..args_with([
                OsStr::new("--data"),
                data.as_os_str(),
                OsStr::new("--features"),
                OsStr::new("keypoint"),
                OsStr::new("--feature-model"),
                ae_dir.as_os_str(),
                OsStr::new("--out"),
                tf_dir.as_os_str(),
            ])?
        },
        args.json,
    )?;
    let t_tf = start.elapsed().as_secs_f64();
    // The reports name where the model will be, not the staging folder it is built in.
    let (mut ae, mut tf) = (ae, tf);
    ae["model"] = json!(args
        .out
        .join("models")
        .join("autoencoder")
        .display()
        .to_string());
    tf["model"] = json!(args.out.join("models").join("learnt").display().to_string());
    say("[4/5] fitting the tracker's weights θ on the train and validation splits".into());
    let params = models.join("tracker.json");
    let theta = fit::fit(&FitArgs {
        json: true,
        final_data: Some(args.out.join("data")),
        ..args_with([
            OsStr::new("--data"),
            data.as_os_str(),
            OsStr::new("--model"),
            tf_dir.as_os_str(),
            OsStr::new("--out"),
            params.as_os_str(),
        ])?
    })?;
    let t_fit = start.elapsed().as_secs_f64();
    say("[5/5] tracking the test sequences (used neither for training nor for calibration) in every mode, with the default θ (the report) and the fitted θ".into());
    let report = out.path().join("report");
    let run = |params: Option<PathBuf>| -> Result<RunOptions> {
        let fitted = params.is_some();
        Ok(RunOptions {
            seed: args.seed,
            model: Some(tf_dir.clone()),
            params,
            json: args.json,
            final_paths: Some(eval::FinalPaths {
                data: args.out.join("data"),
                model: Some(args.out.join("models").join("learnt")),
                params: fitted.then(|| args.out.join("models").join("tracker.json")),
            }),
            ..args_with([OsStr::new("--data"), data.as_os_str()])?
        })
    };
    // The report is the defaults': with 2 validation sequences per shape a fitted θ can
    // still be worse on the test split (it was on the rectangle at seed 1), so it is shown
    // beside them, not instead.
    let metrics = eval::evaluate(
        &EvalArgs {
            run: run(None)?,
            modes: Vec::new(),
            out: report.clone(),
            mcap: false,
        },
        args.json,
    )?;
    let modes = touchtrack_track::eval::Mode::ALL;
    let fitted_opts = RunOptions {
        skip_frame_timing: true,
        ..run(Some(params.clone()))?
    };
    let (fitted_runs, _) = eval::run_modes(&fitted_opts, &modes)?;
    let fitted_summary = touchtrack_track::eval::summarize(&fitted_runs);
    out.commit()?;
    let report = args.out.join("report");
    let total = start.elapsed().as_secs_f64();
    if args.json {
        let mut doc = json!({
            "out": args.out.display().to_string(),
            "report": report.join("report.html").display().to_string(),
            "seconds": {"simulate": t_sim, "autoencoder": t_ae - t_sim, "transform": t_tf - t_ae, "fit": t_fit - t_tf, "eval": total - t_fit, "total": total},
            "autoencoder": ae, "transform": tf, "fit": theta, "eval": metrics.to_json(),
            "eval_fitted_params": fitted_summary,
        });
        // The per-frame figures at the top level too, as `eval --json` has them.
        if let (Some(f), Some(obj)) = (&metrics.frame_timing, doc.as_object_mut()) {
            if let Ok(serde_json::Value::Object(m)) = serde_json::to_value(f) {
                obj.extend(m);
            }
            obj.insert(
                "frame_timing_by_shape".into(),
                serde_json::to_value(&metrics.frame_timing_by_shape)?,
            );
        }
        println!("{}", serde_json::to_string_pretty(&doc)?);
    } else {
        println!(
            "keypoint vs true gel contact |correlation| {:.3}; transform validation MSE {:.3e} (const {:.3e})",
            ae["training"]["keypoint_gel_correlation"].as_f64().unwrap_or(f64::NAN),
            tf["val_mse"].as_f64().unwrap_or(f64::NAN),
            tf["const_val_mse"].as_f64().unwrap_or(f64::NAN)
        );
        train::print_untrained(&tf);
        eval::print_table(&metrics);
        fit::print_table(&theta, &args.out.join("models").join("tracker.json"));
        print_default_vs_fitted(&metrics.summary, &fitted_summary);
        println!(
            "done in {total:.0} s (simulate {t_sim:.0} s, auto-encoder {:.0} s, transform {:.0} s, fit {:.0} s, eval {:.0} s); report → {}",
            t_ae - t_sim,
            t_tf - t_ae,
            t_fit - t_tf,
            total - t_fit,
            report.join("report.html").display()
        );
    }
    Ok(())
}

/// Smoothed translation / rotation RMSE medians per shape and mode, default θ against fitted.
fn print_default_vs_fitted(default: &EvalSummary, fitted: &EvalSummary) {
    println!("test split, smoothed RMSE median (mm / deg): default θ → fitted θ");
    for (shape, modes) in &fitted.shapes {
        for (mode, f) in modes {
            let Some(d) = default.shapes.get(shape).and_then(|m| m.get(mode)) else {
                continue;
            };
            println!(
                "  {shape:<6} {mode:<11} {:>6.2} / {:>5.2}  →  {:>6.2} / {:>5.2}",
                d.rmse_trans_mm_median,
                d.rmse_rot_deg_median,
                f.rmse_trans_mm_median,
                f.rmse_rot_deg_median
            );
        }
    }
}
