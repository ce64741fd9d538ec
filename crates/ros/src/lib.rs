//! Robot recordings in and out, in pure Rust (no C build): the MCAP container
//! ([`mcap`]: records read one at a time, so memory stays bounded by the largest record, not
//! the file) and ROS 1 bags ([`bag`], the same way), ROS message definitions as MCAP schemas
//! and bag connections carry them ([`msg`]: the definition text with its dependencies), the
//! CDR and ROS 1 encodings of their messages ([`cdr`]: any message decoded from its
//! definition into a [`msg::Value`] tree, none hard-coded), push logs read from the standard
//! messages of named topics ([`pushlog`]), gel recordings (tactile images and poses,
//! [`gel`]) and estimates written back as standard messages
//! for Foxglove and Rerun ([`viewer`]).
//!
//! Written by hand: the crates that read MCAP pull in a derive framework and C compression
//! libraries by default, and none decodes ROS messages from their definitions. Compressed
//! chunks (MCAP's zstd and lz4, a bag's bz2 and lz4) are inflated by pure-Rust crates
//! ([`compression`]); a corrupt one is refused naming the file and the offset.

#![warn(missing_docs)]

pub mod bag;
pub mod cdr;
pub mod compression;
pub mod gel;
pub mod mcap;
pub mod msg;
pub mod pushlog;
pub mod viewer;

use std::path::PathBuf;

/// Errors reading or writing robot recordings.
#[derive(Debug, thiserror::Error)]
pub enum RosError {
    /// The file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The file is not what it should be, at a byte offset.
    #[error("{path}: at byte {offset}: {problem}")]
    Malformed {
        /// The file.
        path: PathBuf,
        /// Where.
        offset: u64,
        /// What is wrong.
        problem: String,
    },
    /// An output could not be written (or would replace a file).
    #[error(transparent)]
    Output(#[from] touchtrack_io::OutputError),
    /// A message definition or a message that cannot be decoded.
    #[error("{0}")]
    Message(String),
    /// What the recording holds does not make a push log.
    #[error("{path}: {problem}")]
    Content {
        /// The file.
        path: PathBuf,
        /// What is missing or wrong.
        problem: String,
    },
}
