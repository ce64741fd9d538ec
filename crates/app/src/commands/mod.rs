//! One module per subcommand.

pub mod bench;
pub mod calibrate;
pub mod configs;
pub mod contact_bench;
pub mod dataset;
pub mod demo;
pub mod eval;
pub mod fit;
pub mod import;
pub mod inspect;
pub mod plots;
pub mod push_bench;
pub mod pushlog;
pub mod replay;
pub mod report;
pub mod robustness;
pub mod simulate;
pub mod solve;
pub mod step_bench;
pub mod train;

/// Checks an output path before any work is done: it must not be, contain or lie inside an
/// input, and an existing one is replaced only with `--force` (links, FIFOs and devices never).
pub fn prepare_output(
    out: &std::path::Path,
    force: bool,
    inputs: &[&std::path::Path],
) -> anyhow::Result<touchtrack_io::Overwrite> {
    // A sub-folder of a dataset (`data/sim/disc`) is read through the manifest above it, so
    // the whole dataset is the input.
    let roots: Vec<std::path::PathBuf> = inputs
        .iter()
        .filter(|p| p.is_dir())
        .filter_map(|p| touchtrack_data::manifest::find_manifest_root(p))
        .collect();
    let mut all: Vec<&std::path::Path> = inputs.to_vec();
    all.extend(roots.iter().map(|p| p.as_path()));
    touchtrack_io::check_outside_inputs(out, &all)?;
    touchtrack_io::recover_interrupted_swap(out)?;
    let overwrite = touchtrack_io::Overwrite::from_force(force);
    touchtrack_io::check_target(out, overwrite)?;
    Ok(overwrite)
}

/// Builds the folder `dir` by `fill` in a staging sibling and swaps it in whole.
pub fn write_dir(
    dir: &std::path::Path,
    overwrite: touchtrack_io::Overwrite,
    fill: impl FnOnce(&std::path::Path) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    let out = touchtrack_io::OutputDir::create(dir, overwrite)?;
    fill(out.path())?;
    out.commit()?;
    Ok(())
}

/// A progress bar with the running message (hidden when `quiet`).
pub fn progress_bar(len: u64, prefix: &str, quiet: bool) -> anyhow::Result<indicatif::ProgressBar> {
    let b = if quiet {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new(len)
    };
    b.set_style(
        indicatif::ProgressStyle::with_template(
            "{prefix} [{bar:30}] {pos}/{len} {msg} ({elapsed}, eta {eta})",
        )?
        .progress_chars("=> "),
    );
    b.set_prefix(prefix.to_string());
    Ok(b)
}

/// The arguments of a subcommand parsed from `args` as its command line would be (every other
/// flag at its default): for callers that hold flags as text. Code builds configurations with
/// the constructors of [`configs`] instead.
pub fn args_with<T: clap::Args>(
    args: impl IntoIterator<Item = impl Into<std::ffi::OsString>>,
) -> anyhow::Result<T> {
    #[derive(clap::Parser)]
    struct Wrap<T: clap::Args> {
        #[command(flatten)]
        inner: T,
    }
    let argv = std::iter::once(std::ffi::OsString::from("touchtrack"))
        .chain(args.into_iter().map(Into::into));
    Ok(<Wrap<T> as clap::Parser>::try_parse_from(argv)?.inner)
}
