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
