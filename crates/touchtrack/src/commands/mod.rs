//! One module per subcommand.

pub mod bench;
pub mod demo;
pub mod eval;
pub mod inspect;
pub mod replay;
pub mod report;
pub mod simulate;
pub mod solve;
pub mod train;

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
