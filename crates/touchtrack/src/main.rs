//! The `touchtrack` command line: parses the flags and dispatches to the application layer
//! (`touchtrack-app`), which does the work.

use touchtrack_app::commands;

use clap::{Parser, Subcommand};

/// Track the pose of a pushed object from touch alone: factor graphs, incremental solving and
/// learned tactile models.
#[derive(Parser)]
#[command(name = "touchtrack", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Optimise a 2D g2o pose graph (VERTEX_SE2 / EDGE_SE2).
    ///
    /// A prior is added on the first pose (the smallest vertex id) at its initial value, with
    /// σ = 1e-6 on each of x, y, θ, to fix the gauge (as a GTSAM user would). Files without
    /// VERTEX_SE2 lines are initialised by chaining the odometry edges (i, i+1). Errors are
    /// reported in GTSAM's convention, ½ Σ ‖r‖²_Σ, the prior included.
    Solve(commands::solve::SolveArgs),
    /// Simulate pushing sequences with tactile images (paper layout + `seq` layout).
    Simulate(commands::simulate::SimulateArgs),
    /// Import gel recordings from ROS 1 bags or MCAP files (tactile image, sensor and object
    /// pose topics) as a dataset that `train`, `eval` and `track` read.
    ImportGel(commands::import::ImportGelArgs),
    /// Summarise a simulated or recorded dataset; writes a contact sheet and trajectory plots.
    Inspect(commands::inspect::InspectArgs),
    /// Train tactile models: the keypoint auto-encoder, transform networks, the loss table.
    Train(commands::train::TrainArgs),
    /// Track simulated sequences in one mode; writes the estimates and a summary.
    Track(commands::eval::TrackArgs),
    /// Evaluate tracking modes on held-out sequences; writes an HTML report with plots.
    Eval(commands::eval::EvalArgs),
    /// Track recorded pushes (MIT Push JSON or push logs) from the pusher's motion and contact,
    /// scored against their motion capture beside two baselines.
    TrackLog(commands::pushlog::TrackLogArgs),
    /// Simulate pushes by a round probe, written as MIT Push JSON and as push logs.
    SimulatePush(commands::pushlog::SimulatePushArgs),
    /// Calibrate a pushing rig from its logs' contacts: the motion capture's frame in the
    /// robot's, the clock offset between them and each object's marker offset.
    Calibrate(commands::calibrate::CalibrateArgs),
    /// Fit the tracker's weights θ (σ's, c², μ, tactile temperature) on recordings with ground
    /// truth: a gel dataset's train/validation splits or push logs; writes `tracker.json`.
    Fit(commands::fit::FitArgs),
    /// Run the main job on an embedded default and print a report.
    Demo(commands::demo::DemoArgs),
    /// Benchmarks that print figures.
    Bench(commands::bench::BenchArgs),
}

fn main() {
    let cli = Cli::parse();
    let ok = |r: anyhow::Result<()>| r.map(|()| 0);
    let result = match cli.command {
        Command::Solve(args) => ok(commands::solve::run(&args)),
        Command::Fit(args) => ok(commands::fit::run(&args)),
        Command::Calibrate(args) => ok(commands::calibrate::run(&args)),
        Command::Demo(args) => ok(commands::demo::run(&args)),
        Command::Simulate(args) => ok(commands::simulate::run(&args)),
        Command::Train(args) => ok(commands::train::run(&args)),
        Command::Inspect(args) => ok(commands::inspect::run(&args)),
        Command::ImportGel(args) => ok(commands::import::run(&args)),
        Command::Bench(args) => ok(commands::bench::run(&args)),
        Command::Track(args) => commands::eval::run_track(&args),
        Command::Eval(args) => commands::eval::run_eval(&args),
        Command::TrackLog(args) => commands::pushlog::run_track_log(&args),
        Command::SimulatePush(args) => ok(commands::pushlog::run_simulate_push(&args)),
    };
    match result {
        Ok(0) => {}
        Ok(status) => std::process::exit(status),
        Err(e) => {
            eprintln!("error: {}", touchtrack_app::error_message(&e));
            std::process::exit(1);
        }
    }
}
