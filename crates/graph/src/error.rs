//! Errors of the graph crate.

use crate::Key;
use std::path::PathBuf;

/// Everything that can go wrong building or solving a factor graph.
#[derive(Debug, thiserror::Error)]
pub enum GraphError {
    /// An output cannot be written safely.
    #[error(transparent)]
    Output(#[from] touchtrack_io::OutputError),
    /// A factor refers to a key that has no value.
    #[error("factor {factor} refers to variable {key}, which has no value")]
    MissingVariable {
        /// Index of the factor in its graph.
        factor: usize,
        /// The missing key.
        key: Key,
    },
    /// A value exists that no factor constrains.
    #[error("variable {key} is not touched by any factor, so it is undetermined")]
    UnconstrainedVariable {
        /// The key.
        key: Key,
    },
    /// A factor got a variable of the wrong kind or size.
    #[error("variable {key}: expected {expected}")]
    WrongVariable {
        /// The key.
        key: Key,
        /// What was expected.
        expected: String,
    },
    /// The linear system is singular: some direction is unconstrained.
    #[error(
        "indeterminate linear system near variable {key}: the graph does not constrain it \
         (free gauge? a graph of relative factors needs a prior)"
    )]
    IndeterminateSystem {
        /// A variable in the unconstrained part.
        key: Key,
    },
    /// A connected part of the graph has only relative factors.
    #[error(
        "free gauge: the part of the graph containing variable {key} ({size} variables) has no \
         prior or other absolute factor, so its position is undetermined; add a prior"
    )]
    FreeGauge {
        /// A variable in that part.
        key: Key,
        /// How many variables the part has.
        size: usize,
    },
    /// A value or a residual is NaN or infinite.
    #[error("non-finite number: {what}")]
    NonFinite {
        /// Where.
        what: String,
    },
    /// An input or setting the caller gave cannot be used.
    #[error("{0}")]
    InvalidInput(String),
    /// A noise model cannot be built.
    #[error("invalid noise model: {0}")]
    InvalidNoise(String),
    /// The graph has no factors.
    #[error("the factor graph is empty")]
    EmptyGraph,
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A g2o file is malformed.
    #[error("{path}:{line}: {problem}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        problem: String,
    },
    /// A g2o file is consistent line by line but not as a whole.
    #[error("{path}: {problem}")]
    InvalidFile {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        problem: String,
    },
    /// The sparse linear algebra failed for a reason other than a singular matrix.
    #[error("linear algebra failure: {0}")]
    LinearAlgebra(String),
}
