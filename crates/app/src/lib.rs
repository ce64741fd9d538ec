//! touchtrack's application layer: every pipeline the `touchtrack` command line runs, as a
//! library that Python binds too — simulating gel and pushing datasets, training the tactile
//! models, fitting the tracker's weights, tracking and evaluating under the protocol
//! (recording selection, the train/test overlap guard, the modes, the paper's Table I), the
//! HTML report and its plots, calibration, and the benchmarks. One module per subcommand in
//! [`commands`]; each takes its arguments as a typed struct — the CLI's flags, built in code
//! by the `new` constructors of [`commands::configs`] (every default in one place, checked
//! against the flags') and struct update — and does the work, so the binary only parses and
//! dispatches. Everything below it is in the library crates: geometry, graph,
//! data, sim, learn, track, ros, io.

pub mod commands;

/// The error and its causes on one line, each cause once: library errors often show their
/// source in their own message already, and `{:#}` would print it again.
pub fn error_message(e: &anyhow::Error) -> String {
    let mut message = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if message.contains(&text) {
            continue;
        }
        if !message.is_empty() {
            message.push_str(": ");
        }
        message.push_str(&text);
    }
    message
}
