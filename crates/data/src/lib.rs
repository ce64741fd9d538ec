//! Every on-disk dataset format of touchtrack, and the vocabulary they share.
//!
//! This crate owns the files, not what made them: no physics, no rendering, no network. The
//! simulator writes through it; learning and tracking read through it, so a user's recording
//! in the paper's layout needs nothing else. It holds our `seq` layout ([`seq`]: whole
//! sequences with contact flags, episodes and class labels), the paper's image layout
//! ([`paper`]: `<root>/<split>/episode_%04d/` with the poses JSON inside, the older
//! beside-the-folder placement read too, `mean_std_img.json` backgrounds and our small
//! `object.json`), the paper's graph-dataset JSON ([`graph_dataset`], flat lists written,
//! nested read), manifests ([`manifest`]), the layout-independent [`Recording`] with
//! [`open`] that detects a folder's layout, the train / validation / test [`splits`] and the
//! [`Provenance`] a model records, the paper's test sequences composed from recorded
//! episodes ([`mod@compose`]), and pushing logs ([`pushlog`]: MIT Push JSON and our own, with
//! polygon objects and a round probe). SDF grids keep their JSON format in `touchtrack-geometry`
//! (`SdfGrid::read_json`), since the estimator's SDF factor reads it without a dataset.
//! Every file is written to a temporary name and renamed, so no reader sees half a file.
//!
//! ```
//! use touchtrack_data::{read_push_log, write_push_log, PushLog, PushLogFormat};
//! use touchtrack_geometry::Pose2;
//! let log = PushLog {
//!     path: Default::default(),
//!     format: PushLogFormat::MitPush,
//!     object: None,
//!     probe_radius: None,
//!     tip: vec![(0.0, Pose2::new(-0.1, 0.0, 0.0)), (0.004, Pose2::new(-0.0996, 0.0, 0.0))],
//!     object_pose: vec![(0.0, Pose2::identity())],
//!     wrench: vec![],
//!     contact: None,
//! };
//! let path = std::env::temp_dir().join(format!("touchtrack-data-doc-{}.json", std::process::id()));
//! write_push_log(&path, &log, PushLogFormat::MitPush)?;
//! assert_eq!(read_push_log(&path)?.tip, log.tip);
//! # std::fs::remove_file(&path).ok();
//! # Ok::<(), touchtrack_data::DatasetError>(())
//! ```

#![warn(missing_docs)]

pub mod class;
pub mod compose;
mod files;
pub mod graph_dataset;
pub mod manifest;
pub mod object;
pub mod paper;
pub mod pushlog;
pub mod recording;
pub mod seq;
pub mod splits;
pub mod tracker_params;

use std::path::PathBuf;

pub use class::{ContactClass, CORNER_ZONE};
pub use compose::{compose, episodes_of, fit_background, ComposeOptions};
pub use files::{
    checksum, decode_png, pose3, pose_of, read_png, read_png_bytes, short_number, write_atomic,
    write_png, MAX_ANGLE_RAD, MAX_JSON_BYTES, MAX_PNG_BYTES, MAX_POSITION_M,
};
pub use graph_dataset::GraphDataset;
pub use manifest::{
    read_seq_dataset, read_seq_dataset_checked, DatasetChecksums, Manifest, ManifestEntry,
    MANIFEST, MANIFEST_FORMAT,
};
pub use object::{parse_shape, ObjectDescription, OBJECT_FILE};
pub use paper::{
    read_paper_split, write_paper_episode, MeanStdImage, PaperEpisode, PaperPoses, PaperSplit,
    MEAN_STD_IMG,
};
pub use pushlog::{
    check_push_log_streams, check_setup, pose_at, read_push_log, write_push_log, PushLog,
    PushLogFormat, StampedPose,
};
pub use recording::{open, ContactSource, Dataset, Layout, OpenOptions, Recording, ScratchFolder};
pub use seq::{
    find_seq_files, read_seq, write_seq, write_seq_record, SeqOnDisk, SeqRecord, SEQ_FORMAT,
};
pub use splits::{classes_shown, fingerprint, Provenance, Split, SplitRule};
pub use tracker_params::{Param, TrackerParams, TrackerParamsFile};

/// A dataset file is missing, unreadable or inconsistent.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// IO failure.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// Malformed JSON.
    #[error("{path}: invalid JSON: {source}")]
    Json {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: serde_json::Error,
    },
    /// An image cannot be read or written.
    #[error("{path}: {problem}")]
    Image {
        /// The file.
        path: PathBuf,
        /// The cause.
        problem: String,
    },
    /// An output cannot be written safely.
    #[error(transparent)]
    Output(#[from] touchtrack_io::OutputError),
    /// A file differs from the checksum its dataset's manifest records.
    #[error(
        "{path} differs from the checksum in {manifest}: the file changed after the dataset \
         was written — replaced by another run while this one read it (read it again once that \
         run has finished), corrupted, or edited (on purpose: delete the manifest's \
         \"checksums\" entry)"
    )]
    Changed {
        /// The file.
        path: PathBuf,
        /// The manifest.
        manifest: PathBuf,
    },
    /// Contents are inconsistent (lengths, NaN, missing images …).
    #[error("{path}: {problem}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        problem: String,
    },
}
