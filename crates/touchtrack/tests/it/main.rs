//! The `touchtrack` binary's integration tests, one test binary: each module is one concern's
//! tests (they were one binary each; linked once, and scheduled together on the test
//! threads, the suite builds and runs faster).

mod common;

mod calibrate;
mod cli;
mod datasets;
mod docs;
mod fusion;
mod gel_import;
mod learned_weights;
mod mcap;
mod pushing_logs;
mod safe_outputs;
mod second_sweep;
mod worlds;
