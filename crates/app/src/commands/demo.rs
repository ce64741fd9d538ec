//! `touchtrack demo`: the main job on an embedded default — simulate a small dataset, train the
//! default tactile models, evaluate every tracking mode on the held-out sequences, write the
//! report and print the table.

use crate::commands::eval::{self, EvalArgs, RunOptions};
use crate::commands::fit::{self, FitArgs};
use crate::commands::simulate::{self, SimulateArgs, WorldChoice};
use crate::commands::train::{self, FeatureChoice, FeaturesArgs, TransformArgs};
use anyhow::Result;
use clap::builder::TypedValueParser;
use clap::Args;
use serde_json::json;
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
    /// Frames per sequence (30 Hz; 60 or more: the first 2 s are contact-free).
    #[arg(long, default_value_t = 450)]
    pub steps: usize,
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
    // 1. The dataset.
    say(format!(
        "[1/5] simulating {} sequences per shape ({} px) → {}",
        args.sequences,
        args.image_size,
        args.out.join("data").display()
    ));
    simulate::run(&SimulateArgs {
        sequences: args.sequences,
        steps: args.steps,
        seed: args.seed,
        image_size: args.image_size,
        world: args.world,
        quiet: true,
        ..SimulateArgs::new(&data)
    })?;
    let mut seconds = [start.elapsed().as_secs_f64(); 5];
    // 2–3. The tactile models.
    let (ae, tf) = train_models(args, &data, &models, &say, &start, &mut seconds)?;
    let tf_dir = models.join("learnt");
    // 4. The tracker's weights.
    say("[4/5] fitting the tracker's weights θ on the train and validation splits".into());
    let params = models.join("tracker.json");
    let theta = fit::fit(&FitArgs {
        json: true,
        final_data: Some(args.out.join("data")),
        model: Some(tf_dir.clone()),
        ..FitArgs::on_dataset(&data, &params)
    })?;
    seconds[3] = start.elapsed().as_secs_f64();
    // 5. Every mode on the test split, default θ (the report) and fitted θ.
    say("[5/5] tracking the test sequences (used neither for training nor for calibration) in every mode, with the default θ (the report) and the fitted θ".into());
    let (metrics, fitted) =
        evaluate_both(args, &data, &tf_dir, &params, &out.path().join("report"))?;
    out.commit()?;
    seconds[4] = start.elapsed().as_secs_f64();
    let report = args.out.join("report").join("report.html");
    let done = Done {
        seconds,
        ae,
        tf,
        theta,
        metrics,
        fitted,
    };
    match args.json {
        true => print_json(args, &report, &done),
        false => {
            print_text(args, &report, &done);
            Ok(())
        }
    }
}

/// What the demo made, for its printout; `seconds` are the elapsed times at the end of each
/// stage (simulate, auto-encoder, transform, fit, eval).
struct Done {
    seconds: [f64; 5],
    ae: train::FeaturesReport,
    tf: train::TransformReport,
    theta: touchtrack_data::TrackerParamsFile,
    metrics: eval::EvalMetrics,
    fitted: EvalSummary,
}

/// Steps 2–3: the keypoint auto-encoder and the transform network on its features; their
/// reports name where the models will be, not the staging folder they are built in.
fn train_models(
    args: &DemoArgs,
    data: &std::path::Path,
    models: &std::path::Path,
    say: &dyn Fn(String),
    start: &Instant,
    seconds: &mut [f64; 5],
) -> Result<(train::FeaturesReport, train::TransformReport)> {
    say("[2/5] training the keypoint auto-encoder (fast preset)".into());
    let ae_dir = models.join("autoencoder");
    let mut ae = train::features_model(
        &FeaturesArgs {
            epochs: Some(args.epochs),
            seed: args.seed,
            json: args.json,
            data_as_recorded: Some(args.out.join("data")),
            ..FeaturesArgs::new(data, &ae_dir)
        },
        args.json,
    )?;
    seconds[1] = start.elapsed().as_secs_f64();
    say("[3/5] training the transform network (linear, learnt features)".into());
    let tf_dir = models.join("learnt");
    let mut tf = train::transform_model(
        &TransformArgs {
            seed: args.seed,
            json: args.json,
            feature_model: Some(ae_dir.clone()),
            ..TransformArgs::new(data, FeatureChoice::Keypoint, &tf_dir)
        },
        args.json,
    )?;
    seconds[2] = start.elapsed().as_secs_f64();
    let final_models = args.out.join("models");
    ae.model = final_models.join("autoencoder");
    tf.model = final_models.join("learnt");
    Ok((ae, tf))
}

/// Step 5: every mode on the test split with the default θ (written as the report) and with
/// the fitted θ. The report is the defaults': with 2 validation sequences per shape a fitted θ
/// can still be worse on the test split (it was on the rectangle at seed 1), so it is shown
/// beside them, not instead.
fn evaluate_both(
    args: &DemoArgs,
    data: &std::path::Path,
    tf_dir: &std::path::Path,
    params: &std::path::Path,
    report: &std::path::Path,
) -> Result<(eval::EvalMetrics, EvalSummary)> {
    let run = |params: Option<PathBuf>| -> RunOptions {
        let fitted = params.is_some();
        RunOptions {
            seed: args.seed,
            model: Some(tf_dir.to_path_buf()),
            params,
            json: args.json,
            final_paths: Some(eval::FinalPaths {
                data: args.out.join("data"),
                model: Some(args.out.join("models").join("learnt")),
                params: fitted.then(|| args.out.join("models").join("tracker.json")),
            }),
            ..RunOptions::new(data)
        }
    };
    let metrics = eval::evaluate(
        &EvalArgs {
            run: run(None),
            modes: Vec::new(),
            out: report.to_path_buf(),
            mcap: false,
        },
        args.json,
    )?;
    let fitted_opts = RunOptions {
        skip_frame_timing: true,
        ..run(Some(params.to_path_buf()))
    };
    let (fitted_runs, _) = eval::run_modes(&fitted_opts, &touchtrack_track::eval::Mode::ALL)?;
    Ok((metrics, touchtrack_track::eval::summarize(&fitted_runs)))
}

/// `--json`: one document with every stage's report, the per-frame figures at its top level
/// too (as `eval --json` has them).
fn print_json(args: &DemoArgs, report: &std::path::Path, d: &Done) -> Result<()> {
    let s = d.seconds;
    let mut doc = json!({
        "out": args.out.display().to_string(),
        "report": report.display().to_string(),
        "seconds": {"simulate": s[0], "autoencoder": s[1] - s[0], "transform": s[2] - s[1], "fit": s[3] - s[2], "eval": s[4] - s[3], "total": s[4]},
        "autoencoder": d.ae, "transform": d.tf, "fit": d.theta, "eval": d.metrics.to_json(),
        "eval_fitted_params": d.fitted,
    });
    if let (Some(f), Some(obj)) = (&d.metrics.frame_timing, doc.as_object_mut()) {
        if let Ok(serde_json::Value::Object(m)) = serde_json::to_value(f) {
            obj.extend(m);
        }
        obj.insert(
            "frame_timing_by_shape".into(),
            serde_json::to_value(&d.metrics.frame_timing_by_shape)?,
        );
    }
    println!("{}", serde_json::to_string_pretty(&doc)?);
    Ok(())
}

/// The text report: the models' figures, the evaluation table, θ, default against fitted.
fn print_text(args: &DemoArgs, report: &std::path::Path, d: &Done) {
    println!(
        "keypoint vs true gel contact |correlation| {:.3}; transform validation MSE {:.3e} (const {:.3e})",
        d.ae.training.keypoint_gel_correlation.unwrap_or(f64::NAN),
        d.tf.val_mse,
        d.tf.const_val_mse
    );
    train::print_untrained(&d.tf);
    if let Some(r) = &d.tf.gel_contact {
        train::print_gel_contact(r);
    }
    eval::print_table(&d.metrics);
    fit::print_table(&d.theta, &args.out.join("models").join("tracker.json"));
    print_default_vs_fitted(&d.metrics.summary, &d.fitted);
    let s = d.seconds;
    println!(
        "done in {:.0} s (simulate {:.0} s, auto-encoder {:.0} s, transform {:.0} s, fit {:.0} s, eval {:.0} s); report → {}",
        s[4],
        s[0],
        s[1] - s[0],
        s[2] - s[1],
        s[3] - s[2],
        s[4] - s[3],
        report.display()
    );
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
