//! A whole simulated dataset on disk: per shape, every sequence in the `seq` layout, its
//! contact episodes in the paper's layout (the folder of its split: the rule's cycle,
//! stratified so every contact class trains and validates), the object's SDF and
//! `object.json`, and the manifest last — written into a folder the caller then swaps in whole
//! (`touchtrack_io::OutputDir`), so no reader ever sees half a dataset.

use crate::record::{write_paper_episodes, write_sequence};
use crate::trajectory::{simulate_sequence, SequenceConfig};
use rayon::prelude::*;
use std::path::{Path, PathBuf};
use touchtrack_data::{DatasetError, Manifest, ObjectDescription, Split, SplitRule, OBJECT_FILE};
use touchtrack_geometry::{SdfGrid, Shape, ShapeKind};

/// What to simulate.
#[derive(Clone, Debug, PartialEq)]
pub struct DatasetSpec {
    /// Shapes (the paper's objects), one folder each.
    pub kinds: Vec<ShapeKind>,
    /// Sequences per shape.
    pub sequences: usize,
    /// Seed: the same seed gives byte-identical files.
    pub seed: u64,
    /// Frames per sequence (30 Hz).
    pub steps: usize,
    /// Stored image size `(width, height)`.
    pub image_size: (u32, u32),
    /// Physics substeps per frame.
    pub substeps: usize,
    /// Which paper-layout folder each sequence's episodes go to.
    pub split_rule: SplitRule,
    /// World level (0 ideal, 0.5 realistic, 1 hard).
    pub world_level: f64,
}

/// A dataset could not be written.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A dataset file.
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    /// The SDF grid.
    #[error(transparent)]
    Sdf(#[from] touchtrack_geometry::SdfError),
    /// A folder.
    #[error("{path}: {source}")]
    Io {
        /// The folder.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
}

/// Lower-case shape name (the dataset's folder).
pub fn shape_name(k: ShapeKind) -> &'static str {
    match k {
        ShapeKind::Disc => "disc",
        ShapeKind::Rect => "rect",
        ShapeKind::Ellip => "ellip",
    }
}

/// A per-sequence seed from the run seed, the shape and the index (SplitMix64 mixing).
pub fn sequence_seed(seed: u64, shape: ShapeKind, index: usize) -> u64 {
    let s = match shape {
        ShapeKind::Disc => 1u64,
        ShapeKind::Rect => 2,
        ShapeKind::Ellip => 3,
    };
    let mut z = seed ^ (s << 56) ^ (index as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// What one simulated sequence left on disk, for the manifest.
struct Written {
    kind: ShapeKind,
    sequence: (PathBuf, usize),
    /// Its paper-layout episodes, in [`UNSPLIT`] until the split is known.
    episodes: Vec<(PathBuf, usize)>,
    /// The contact classes it shows (what the split is stratified by).
    classes: std::collections::BTreeSet<touchtrack_data::ContactClass>,
}

/// Where a sequence's paper episodes wait (inside the staging folder) until every sequence
/// of the shape is simulated: the split, stratified by contact class, needs them all.
const UNSPLIT: &str = "unsplit";

/// The paper-layout folder of a split.
fn split_folder(split: Split) -> &'static str {
    match split {
        Split::Train => "train",
        Split::Validation => "val",
        Split::Test => "test",
    }
}

/// Simulates sequence `index` of `kind` and writes it (seq layout, and its contact episodes in
/// the paper's layout, in the folder of its split).
fn simulate_one(
    root: &Path,
    kind: ShapeKind,
    index: usize,
    spec: &DatasetSpec,
) -> Result<Written, SimError> {
    let mut config = SequenceConfig::new(Shape::paper(kind), sequence_seed(spec.seed, kind, index));
    config.steps = spec.steps;
    config.substeps = spec.substeps;
    config.render.width = spec.image_size.0;
    config.render.height = spec.image_size.1;
    config.world_level = spec.world_level;
    let seq = simulate_sequence(&config);
    let json = write_sequence(root, index, &seq)?;
    let episodes = write_paper_episodes(root, UNSPLIT, index, &seq)?;
    let labels: Vec<_> = seq.frames.iter().map(|f| f.class).collect();
    Ok(Written {
        kind,
        sequence: (json, seq.frames.len()),
        episodes,
        classes: touchtrack_data::classes_shown(&labels),
    })
}

/// Moves each shape's paper episodes from [`UNSPLIT`] into the folder of its split (the rule's
/// cycle stratified by contact class, as the seq layout's reader assigns them) and updates
/// their paths.
fn place_episodes(dir: &Path, spec: &DatasetSpec, written: &mut [Written]) -> Result<(), SimError> {
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| SimError::Io { path, source }
    };
    for &k in &spec.kinds {
        let members: Vec<usize> = (0..written.len())
            .filter(|&i| written[i].kind == k)
            .collect();
        let classes: Vec<_> = members
            .iter()
            .map(|&i| written[i].classes.clone())
            .collect();
        let splits = spec.split_rule.assign_stratified(&classes);
        let root = dir.join(shape_name(k));
        for (&i, split) in members.iter().zip(splits) {
            let folder = root.join(split_folder(split));
            std::fs::create_dir_all(&folder).map_err(io(&folder))?;
            for (json, _) in written[i].episodes.iter_mut() {
                let (Some(episode), Some(name)) = (json.parent(), json.file_name()) else {
                    continue;
                };
                let Some(episode_name) = episode.file_name() else {
                    continue;
                };
                let to = folder.join(episode_name);
                std::fs::rename(episode, &to).map_err(io(episode))?;
                *json = to.join(name);
            }
        }
        let unsplit = root.join(UNSPLIT);
        if unsplit.is_dir() {
            std::fs::remove_dir(&unsplit).map_err(io(&unsplit))?;
        }
    }
    Ok(())
}

/// Writes the dataset of `spec` into `dir` (a staging folder), in parallel, calling
/// `progress` after each sequence; the manifest goes last.
pub fn write_dataset(
    dir: &Path,
    spec: &DatasetSpec,
    progress: &(dyn Fn() + Sync),
) -> Result<(), SimError> {
    for &k in &spec.kinds {
        let root = dir.join(shape_name(k));
        std::fs::create_dir_all(&root).map_err(|source| SimError::Io {
            path: root.clone(),
            source,
        })?;
        SdfGrid::from_shape(&Shape::paper(k), 0.001, 0.03)?
            .write_json(&root.join("sdf.json"), touchtrack_io::Overwrite::Refuse)?;
        // The paper layout does not say what the object is; this small file does.
        ObjectDescription::of_shape(&Shape::paper(k), None).write(&root.join(OBJECT_FILE))?;
    }
    let jobs: Vec<(ShapeKind, usize)> = spec
        .kinds
        .iter()
        .flat_map(|&k| (0..spec.sequences).map(move |i| (k, i)))
        .collect();
    let mut written: Vec<Written> = jobs
        .par_iter()
        .map(|&(k, i)| {
            let r = simulate_one(&dir.join(shape_name(k)), k, i, spec);
            progress();
            r
        })
        .collect::<Result<_, _>>()?;
    place_episodes(dir, spec, &mut written)?;
    let info = serde_json::json!({
        "generator": format!("touchtrack {}", env!("CARGO_PKG_VERSION")),
        "shapes": spec.kinds.iter().map(|k| shape_name(*k)).collect::<Vec<_>>(),
        "sequences_per_shape": spec.sequences, "seed": spec.seed, "steps": spec.steps,
        "image_size": [spec.image_size.0, spec.image_size.1], "substeps": spec.substeps,
        "layouts": {"seq": "<shape>/seq/seq_%04d.json + <shape>/seq/seq_%04d/%04d.png",
                    "paper": "<shape>/{train,val,test}/episode_%04d/%04d.png + poses2d_episode_%04d.json + mean_std_img.json inside (episode = 4*sequence + k)",
                    "object": "<shape>/object.json", "sdf": "<shape>/sdf.json"},
        "split_rule": spec.split_rule.label(),
        "split_stratified_by_class": true,
        "world_level": spec.world_level,
    });
    let info = info.as_object().cloned().unwrap_or_default();
    let sequences: Vec<(PathBuf, usize)> = written.iter().map(|w| w.sequence.clone()).collect();
    let episodes: Vec<(PathBuf, usize)> = written
        .iter()
        .flat_map(|w| w.episodes.iter().cloned())
        .collect();
    Manifest::new(dir, &sequences, info)
        .with_episodes(dir, &episodes)
        .write(dir)?;
    Ok(())
}
