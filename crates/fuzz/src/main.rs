//! `touchtrack-fuzz`: fuzz the readers (`run`), or write the seed corpus (`seed-corpus`).
//!
//! ```text
//! touchtrack-fuzz run READER|all --minutes M [--seed S] [--corpus DIR] [--crashes DIR]
//! touchtrack-fuzz seed-corpus DIR
//! ```

use anyhow::{bail, Context, Result};
use std::path::PathBuf;
use std::time::Duration;
use touchtrack_fuzz::{fuzz, write_seed_corpus, Reader};

fn flag(args: &[String], name: &str) -> Option<String> {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1).cloned())
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let default_corpus = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("corpus");
    match args.first().map(String::as_str) {
        Some("seed-corpus") => {
            let dir = args.get(1).map(PathBuf::from).unwrap_or(default_corpus);
            write_seed_corpus(&dir)?;
            println!("seed corpus → {}", dir.display());
        }
        Some("run") => {
            let which = args.get(1).context("run READER|all")?;
            let readers: Vec<Reader> = if which == "all" {
                Reader::ALL.to_vec()
            } else {
                vec![Reader::parse(which).with_context(|| {
                    let names: Vec<&str> = Reader::ALL.iter().map(|r| r.name()).collect();
                    format!("unknown reader {which:?} ({})", names.join(", "))
                })?]
            };
            let minutes: f64 = flag(&args, "--minutes").unwrap_or("1".into()).parse()?;
            let seed: u64 = flag(&args, "--seed").unwrap_or("1".into()).parse()?;
            let corpus = flag(&args, "--corpus")
                .map(PathBuf::from)
                .unwrap_or(default_corpus);
            let crashes = flag(&args, "--crashes")
                .map(PathBuf::from)
                .unwrap_or_else(|| PathBuf::from("fuzz-crashes"));
            // Panics are findings, counted and saved; their messages would drown the output.
            std::panic::set_hook(Box::new(|_| {}));
            println!("reader               minutes   executions  crashes  hangs  slowest_s  peak_rss_mib");
            let mut found = 0;
            for r in readers {
                let s = fuzz(
                    r,
                    &corpus,
                    &crashes,
                    seed,
                    Duration::from_secs_f64(minutes * 60.0),
                    u64::MAX,
                )?;
                found += s.crashes + s.hangs;
                println!(
                    "{:<20} {:>7.1} {:>12} {:>8} {:>6} {:>10.3} {:>13.0}",
                    r.name(),
                    minutes,
                    s.executions,
                    s.crashes,
                    s.hangs,
                    s.slowest_seconds,
                    s.peak_rss_mib
                );
            }
            if found > 0 {
                bail!("{found} findings saved under {}", crashes.display());
            }
        }
        _ => bail!("usage: touchtrack-fuzz run READER|all --minutes M | seed-corpus [DIR]"),
    }
    Ok(())
}
