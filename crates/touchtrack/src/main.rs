//! The `touchtrack` command line: a thin layer over the workspace's library crates.

mod commands;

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
    Solve(commands::solve::SolveArgs),
    /// Run the main job on an embedded default and print a report.
    Demo(commands::demo::DemoArgs),
}

fn main() {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Solve(args) => commands::solve::run(&args),
        Command::Demo(args) => commands::demo::run(&args),
    };
    if let Err(e) = result {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}
