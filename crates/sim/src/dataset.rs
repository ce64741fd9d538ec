//! On-disk formats (SPEC §4), read and written with validation.
//!
//! - **Paper image layout**: `<root>/<split>/episode_%04d/%04d.png` and
//!   `<root>/<split>/poses2d_episode_%04d.json` with keys `ee_poses2d__obj`,
//!   `obj_poses2d__world`, `ee_poses2d__world` (lists of `[x, y, yaw]`), one entry per image.
//! - **`seq` layout** (ours, whole sequences): `<root>/seq/seq_%04d/%04d.png` for every frame
//!   (contact or not) and `<root>/seq/seq_%04d.json` ([`SeqRecord`]): object pose truth, true and
//!   measured sensor poses, contact flag, episode id (−1 out of contact), class label, contact
//!   point, gel coordinate, shape and physics. The JSON is written last, so a sequence without
//!   it is incomplete and is not listed.
//! - **Graph-dataset JSON** ([`GraphDataset`]): the paper's estimator input.
//! - **Manifest** ([`Manifest`], `<root>/manifest.json`): written last, it lists every sequence
//!   and its frame count; [`read_seq_dataset`] reads a dataset only when it is complete.
//!
//! Every file is written to a temporary name and renamed, so no reader sees half a file.

use crate::trajectory::{ContactClass, Sequence};
use image::RgbImage;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use touchtrack_geometry::Shape;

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
    /// Contents are inconsistent (lengths, NaN, missing images …).
    #[error("{path}: {problem}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        problem: String,
    },
}

fn invalid(path: &Path, problem: impl Into<String>) -> DatasetError {
    DatasetError::Invalid {
        path: path.to_path_buf(),
        problem: problem.into(),
    }
}

/// Writes bytes atomically into a folder being built (an [`touchtrack_io::OutputDir`]'s
/// staging folder, where replacing is ours to do).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), DatasetError> {
    Ok(touchtrack_io::write_file(
        path,
        bytes,
        touchtrack_io::Overwrite::Replace,
    )?)
}

/// Writes a PNG atomically.
pub fn write_png(path: &Path, img: &RgbImage) -> Result<(), DatasetError> {
    let mut bytes = Vec::new();
    img.write_to(
        &mut std::io::Cursor::new(&mut bytes),
        image::ImageFormat::Png,
    )
    .map_err(|e| DatasetError::Image {
        path: path.to_path_buf(),
        problem: e.to_string(),
    })?;
    write_atomic(path, &bytes)
}

/// Reads a PNG as RGB.
pub fn read_png(path: &Path) -> Result<RgbImage, DatasetError> {
    let bytes = std::fs::read(path).map_err(|source| DatasetError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let img =
        image::load_from_memory_with_format(&bytes, image::ImageFormat::Png).map_err(|e| {
            DatasetError::Image {
                path: path.to_path_buf(),
                problem: format!("not a readable PNG: {e}"),
            }
        })?;
    Ok(img.to_rgb8())
}

fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), DatasetError> {
    let text = serde_json::to_string(value).map_err(|source| DatasetError::Json {
        path: path.to_path_buf(),
        source,
    })?;
    write_atomic(path, text.as_bytes())
}

fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T, DatasetError> {
    let text = std::fs::read_to_string(path).map_err(|source| DatasetError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    serde_json::from_str(&text).map_err(|source| DatasetError::Json {
        path: path.to_path_buf(),
        source,
    })
}

fn check_poses(
    path: &Path,
    name: &str,
    poses: &[[f64; 3]],
    len: usize,
) -> Result<(), DatasetError> {
    if poses.len() != len {
        return Err(invalid(
            path,
            format!("{name} has {} entries, expected {len}", poses.len()),
        ));
    }
    if let Some(i) = poses.iter().position(|p| p.iter().any(|v| !v.is_finite())) {
        return Err(invalid(path, format!("{name}[{i}] is not finite")));
    }
    Ok(())
}

fn pose3(p: &touchtrack_geometry::Pose2) -> [f64; 3] {
    [p.x, p.y, p.theta]
}

/// The poses file of one episode in the paper's layout.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[allow(non_snake_case)]
pub struct PaperPoses {
    /// Sensor pose in the object frame, `E = o⁻¹·e`.
    pub ee_poses2d__obj: Vec<[f64; 3]>,
    /// Object pose in the world.
    pub obj_poses2d__world: Vec<[f64; 3]>,
    /// Sensor pose in the world.
    pub ee_poses2d__world: Vec<[f64; 3]>,
}

impl PaperPoses {
    /// The poses of simulated `frames` (one episode's contact frames).
    pub fn from_frames(frames: &[&crate::trajectory::Frame]) -> PaperPoses {
        PaperPoses {
            ee_poses2d__obj: frames
                .iter()
                .map(|f| pose3(&f.object.between(&f.sensor)))
                .collect(),
            obj_poses2d__world: frames.iter().map(|f| pose3(&f.object)).collect(),
            ee_poses2d__world: frames.iter().map(|f| pose3(&f.sensor)).collect(),
        }
    }
}

/// One episode of the paper's layout: its images and poses.
#[derive(Clone, Debug)]
pub struct PaperEpisode {
    /// Episode index.
    pub index: usize,
    /// Image files in order.
    pub images: Vec<PathBuf>,
    /// Poses, one per image.
    pub poses: PaperPoses,
}

/// Writes one episode (`images[i]` with the i-th poses) into `<root>/<split>/`.
pub fn write_paper_episode(
    root: &Path,
    split: &str,
    index: usize,
    images: &[&RgbImage],
    poses: &PaperPoses,
) -> Result<(), DatasetError> {
    let dir = root.join(split).join(format!("episode_{index:04}"));
    for (i, img) in images.iter().enumerate() {
        write_png(&dir.join(format!("{i:04}.png")), img)?;
    }
    write_json(
        &root
            .join(split)
            .join(format!("poses2d_episode_{index:04}.json")),
        poses,
    )
}

/// Reads every episode of `<root>/<split>/`, checking that each poses file matches its images.
pub fn read_paper_split(root: &Path, split: &str) -> Result<Vec<PaperEpisode>, DatasetError> {
    let dir = root.join(split);
    let rd = std::fs::read_dir(&dir).map_err(|source| DatasetError::Io {
        path: dir.clone(),
        source,
    })?;
    let mut indices: Vec<usize> = Vec::new();
    for e in rd {
        let e = e.map_err(|source| DatasetError::Io {
            path: dir.clone(),
            source,
        })?;
        let name = e.file_name().to_string_lossy().into_owned();
        if let Some(n) = name
            .strip_prefix("poses2d_episode_")
            .and_then(|s| s.strip_suffix(".json"))
        {
            if let Ok(i) = n.parse() {
                indices.push(i);
            }
        }
    }
    indices.sort_unstable();
    let mut out = Vec::with_capacity(indices.len());
    for index in indices {
        let pf = dir.join(format!("poses2d_episode_{index:04}.json"));
        let poses: PaperPoses = read_json(&pf)?;
        let n = poses.obj_poses2d__world.len();
        check_poses(&pf, "obj_poses2d__world", &poses.obj_poses2d__world, n)?;
        check_poses(&pf, "ee_poses2d__world", &poses.ee_poses2d__world, n)?;
        check_poses(&pf, "ee_poses2d__obj", &poses.ee_poses2d__obj, n)?;
        let images: Vec<PathBuf> = (0..n)
            .map(|i| {
                dir.join(format!("episode_{index:04}"))
                    .join(format!("{i:04}.png"))
            })
            .collect();
        if let Some(missing) = images.iter().find(|p| !p.is_file()) {
            return Err(invalid(
                &pf,
                format!("image {} is missing", missing.display()),
            ));
        }
        out.push(PaperEpisode {
            index,
            images,
            poses,
        });
    }
    Ok(out)
}

/// Format tag of [`SeqRecord`].
pub const SEQ_FORMAT: &str = "touchtrack-seq-1";

/// One whole sequence in the `seq` layout (the JSON beside the frame folder).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[allow(non_snake_case)]
pub struct SeqRecord {
    /// Always [`SEQ_FORMAT`].
    pub format: String,
    /// Object outline.
    pub shape: Shape,
    /// Friction coefficient μ drawn for this sequence.
    pub mu: f64,
    /// Limit-surface ratio c drawn for this sequence (m).
    pub limit_surface_c: f64,
    /// Pushing speed (m/s).
    pub speed: f64,
    /// Frame rate (Hz).
    pub rate_hz: f64,
    /// Stored image size `[width, height]`.
    pub image_size: [u32; 2],
    /// Std of the measured sensor pose noise `[xy (m), θ (rad)]`.
    pub ee_noise: [f64; 2],
    /// Seed it was simulated from.
    pub seed: u64,
    /// Object pose truth per frame.
    pub obj_poses2d__world: Vec<[f64; 3]>,
    /// Sensor pose truth per frame.
    pub ee_poses2d__world: Vec<[f64; 3]>,
    /// Sensor pose as measured (noisy) per frame.
    pub ee_poses2d__world_measured: Vec<[f64; 3]>,
    /// 1 in contact, 0 not.
    pub contact_flag: Vec<u8>,
    /// Contact episode id, −1 out of contact.
    pub contact_episode: Vec<i64>,
    /// Class label of contact frames (null out of contact).
    pub class_label: Vec<Option<ContactClass>>,
    /// Contact point on the object (world), null out of contact.
    pub contact_point__world: Vec<Option<[f64; 2]>>,
    /// Contact location on the gel (m along the sensor's y axis), null out of contact.
    pub gel_u: Vec<Option<f64>>,
}

impl SeqRecord {
    /// The record of a simulated sequence.
    pub fn from_sequence(s: &Sequence) -> SeqRecord {
        let f = &s.frames;
        SeqRecord {
            format: SEQ_FORMAT.into(),
            shape: s.config.shape,
            mu: s.physics.mu,
            limit_surface_c: s.physics.c,
            speed: s.speed,
            rate_hz: s.config.rate_hz,
            image_size: [s.config.render.width, s.config.render.height],
            ee_noise: [s.config.ee_noise_xy, s.config.ee_noise_theta],
            seed: s.config.seed,
            obj_poses2d__world: f.iter().map(|x| pose3(&x.object)).collect(),
            ee_poses2d__world: f.iter().map(|x| pose3(&x.sensor)).collect(),
            ee_poses2d__world_measured: f.iter().map(|x| pose3(&x.sensor_measured)).collect(),
            contact_flag: f.iter().map(|x| x.contact as u8).collect(),
            contact_episode: f
                .iter()
                .map(|x| x.episode.map(|e| e as i64).unwrap_or(-1))
                .collect(),
            class_label: f.iter().map(|x| x.class).collect(),
            contact_point__world: f
                .iter()
                .map(|x| x.contact_point.map(|p| [p[0], p[1]]))
                .collect(),
            gel_u: f.iter().map(|x| x.gel_u).collect(),
        }
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        self.obj_poses2d__world.len()
    }

    /// True when there are no frames.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Checks internal consistency; `path` names the file in errors.
    pub fn validate(&self, path: &Path) -> Result<(), DatasetError> {
        if self.format != SEQ_FORMAT {
            return Err(invalid(
                path,
                format!("format is {:?}, expected {SEQ_FORMAT:?}", self.format),
            ));
        }
        let n = self.len();
        if n == 0 {
            return Err(invalid(path, "the sequence has no frames"));
        }
        if !self.shape.is_valid() {
            return Err(invalid(path, format!("invalid shape {:?}", self.shape)));
        }
        check_poses(path, "obj_poses2d__world", &self.obj_poses2d__world, n)?;
        check_poses(path, "ee_poses2d__world", &self.ee_poses2d__world, n)?;
        check_poses(
            path,
            "ee_poses2d__world_measured",
            &self.ee_poses2d__world_measured,
            n,
        )?;
        let lens = [
            ("contact_flag", self.contact_flag.len()),
            ("contact_episode", self.contact_episode.len()),
            ("class_label", self.class_label.len()),
            ("contact_point__world", self.contact_point__world.len()),
            ("gel_u", self.gel_u.len()),
        ];
        for (name, l) in lens {
            if l != n {
                return Err(invalid(
                    path,
                    format!("{name} has {l} entries, expected {n}"),
                ));
            }
        }
        for (name, v) in [
            ("mu", self.mu),
            ("limit_surface_c", self.limit_surface_c),
            ("speed", self.speed),
            ("rate_hz", self.rate_hz),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(invalid(
                    path,
                    format!("{name} is {v}: expected a finite value ≥ 0"),
                ));
            }
        }
        if self.rate_hz <= 0.0 {
            return Err(invalid(path, "rate_hz must be > 0"));
        }
        if self.image_size.contains(&0) {
            return Err(invalid(path, "image_size must be positive"));
        }
        for i in 0..n {
            let c = self.contact_flag[i];
            if c > 1 {
                return Err(invalid(
                    path,
                    format!("contact_flag[{i}] is {c}, expected 0 or 1"),
                ));
            }
            if (c == 1) != (self.contact_episode[i] >= 0) {
                return Err(invalid(
                    path,
                    format!("frame {i}: contact_flag and contact_episode disagree"),
                ));
            }
            if self.contact_point__world[i].is_some_and(|p| p.iter().any(|v| !v.is_finite())) {
                return Err(invalid(
                    path,
                    format!("contact_point__world[{i}] is not finite"),
                ));
            }
        }
        Ok(())
    }
}

/// A sequence found on disk.
#[derive(Clone, Debug)]
pub struct SeqOnDisk {
    /// The JSON file.
    pub json: PathBuf,
    /// The frames folder.
    pub frames_dir: PathBuf,
    /// Its record.
    pub record: SeqRecord,
}

impl SeqOnDisk {
    /// Path of frame `i`'s image.
    pub fn image_path(&self, i: usize) -> PathBuf {
        self.frames_dir.join(format!("{i:04}.png"))
    }

    /// Reads frame `i`'s image.
    pub fn image(&self, i: usize) -> Result<RgbImage, DatasetError> {
        read_png(&self.image_path(i))
    }
}

/// Writes a simulated sequence as `<root>/seq/seq_<index>/` + `<root>/seq/seq_<index>.json`.
pub fn write_seq(root: &Path, index: usize, s: &Sequence) -> Result<PathBuf, DatasetError> {
    let dir = root.join("seq").join(format!("seq_{index:04}"));
    for (i, f) in s.frames.iter().enumerate() {
        write_png(&dir.join(format!("{i:04}.png")), &f.image)?;
    }
    let json = root.join("seq").join(format!("seq_{index:04}.json"));
    write_json(&json, &SeqRecord::from_sequence(s))?;
    Ok(json)
}

/// Reads one sequence JSON and checks that every frame image exists.
pub fn read_seq(json: &Path) -> Result<SeqOnDisk, DatasetError> {
    let record: SeqRecord = read_json(json)?;
    record.validate(json)?;
    let stem = json
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let frames_dir = json.with_file_name(stem);
    let s = SeqOnDisk {
        json: json.to_path_buf(),
        frames_dir,
        record,
    };
    for i in 0..s.record.len() {
        let p = s.image_path(i);
        if !p.is_file() {
            return Err(invalid(
                json,
                format!("frame image {} is missing", p.display()),
            ));
        }
    }
    Ok(s)
}

/// Finds every `seq/seq_*.json` under `root` (recursively, sorted), without reading them.
pub fn find_seq_files(root: &Path) -> Result<Vec<PathBuf>, DatasetError> {
    let mut out = Vec::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(d) = stack.pop() {
        let rd = std::fs::read_dir(&d).map_err(|source| DatasetError::Io {
            path: d.clone(),
            source,
        })?;
        for e in rd {
            let e = e.map_err(|source| DatasetError::Io {
                path: d.clone(),
                source,
            })?;
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|x| x == "json")
                && p.parent()
                    .and_then(|q| q.file_name())
                    .is_some_and(|n| n == "seq")
                && p.file_name()
                    .is_some_and(|n| n.to_string_lossy().starts_with("seq_"))
            {
                out.push(p);
            }
        }
    }
    out.sort();
    Ok(out)
}

/// The paper's graph-dataset JSON (estimator input; Theseus' tactile example reads it too).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GraphDataset {
    /// Free-form parameters; the paper has at least `obj_radius`.
    pub params: serde_json::Map<String, serde_json::Value>,
    /// Object poses `[x, y, yaw]` per step.
    pub obj_poses_2d: Vec<[f64; 3]>,
    /// Sensor poses `[x, y, yaw]` per step.
    pub ee_poses_2d: Vec<[f64; 3]>,
    /// Image features per step.
    pub img_feats: Vec<Vec<f64>>,
    /// `[1]` in contact, `[0]` not.
    pub contact_flag: Vec<[i64; 1]>,
    /// `[k]` episode id per step.
    pub contact_episode: Vec<[i64; 1]>,
}

impl GraphDataset {
    /// Reads and validates.
    pub fn read(path: &Path) -> Result<GraphDataset, DatasetError> {
        let g: GraphDataset = read_json(path)?;
        g.validate(path)?;
        Ok(g)
    }

    /// Validates and writes atomically.
    pub fn write(&self, path: &Path) -> Result<(), DatasetError> {
        self.validate(path)?;
        write_json(path, self)
    }

    /// Checks lengths and finiteness.
    pub fn validate(&self, path: &Path) -> Result<(), DatasetError> {
        let n = self.obj_poses_2d.len();
        if n == 0 {
            return Err(invalid(path, "obj_poses_2d is empty"));
        }
        check_poses(path, "obj_poses_2d", &self.obj_poses_2d, n)?;
        check_poses(path, "ee_poses_2d", &self.ee_poses_2d, n)?;
        for (name, l) in [
            ("img_feats", self.img_feats.len()),
            ("contact_flag", self.contact_flag.len()),
            ("contact_episode", self.contact_episode.len()),
        ] {
            if l != n {
                return Err(invalid(
                    path,
                    format!("{name} has {l} entries, expected {n}"),
                ));
            }
        }
        if let Some(i) = self
            .img_feats
            .iter()
            .position(|f| f.iter().any(|v| !v.is_finite()))
        {
            return Err(invalid(path, format!("img_feats[{i}] is not finite")));
        }
        Ok(())
    }
}

/// File name of a dataset's manifest, at its root.
pub const MANIFEST: &str = "manifest.json";

/// Format tag of [`Manifest`].
pub const MANIFEST_FORMAT: &str = "touchtrack-dataset-1";

/// One sequence listed in a manifest.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ManifestEntry {
    /// The sequence JSON, relative to the dataset root, `/`-separated.
    pub path: String,
    /// Its number of frames (and of frame images).
    pub frames: usize,
}

/// A dataset's table of contents, written last: a folder without it, or whose files disagree
/// with it, is not a complete dataset.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// Always [`MANIFEST_FORMAT`].
    pub format: String,
    /// Every sequence of the dataset.
    pub sequences: Vec<ManifestEntry>,
    /// Free-form description (generator, seed, layouts …).
    #[serde(flatten)]
    pub info: serde_json::Map<String, serde_json::Value>,
}

impl Manifest {
    /// A manifest listing `sequences` (absolute or root-relative JSON paths) under `root`.
    pub fn new(
        root: &Path,
        sequences: &[(PathBuf, usize)],
        info: serde_json::Map<String, serde_json::Value>,
    ) -> Manifest {
        let mut entries: Vec<ManifestEntry> = sequences
            .iter()
            .map(|(p, frames)| ManifestEntry {
                path: relative_slash_path(p.strip_prefix(root).unwrap_or(p)),
                frames: *frames,
            })
            .collect();
        entries.sort_by(|a, b| a.path.cmp(&b.path));
        Manifest {
            format: MANIFEST_FORMAT.into(),
            sequences: entries,
            info,
        }
    }

    /// Writes `<root>/manifest.json` (pretty, atomically). Write it after everything else.
    pub fn write(&self, root: &Path) -> Result<(), DatasetError> {
        let path = root.join(MANIFEST);
        let text = serde_json::to_string_pretty(self).map_err(|source| DatasetError::Json {
            path: path.clone(),
            source,
        })?;
        write_atomic(&path, text.as_bytes())
    }

    /// Reads and checks a manifest file.
    pub fn read(path: &Path) -> Result<Manifest, DatasetError> {
        let m: Manifest = read_json(path)?;
        if m.format != MANIFEST_FORMAT {
            return Err(invalid(
                path,
                format!("format is {:?}, expected {MANIFEST_FORMAT:?}", m.format),
            ));
        }
        for e in &m.sequences {
            let p = Path::new(&e.path);
            if p.is_absolute() || p.components().any(|c| c == std::path::Component::ParentDir) {
                return Err(invalid(
                    path,
                    format!("sequence path {:?} leaves the dataset", e.path),
                ));
            }
        }
        Ok(m)
    }
}

fn relative_slash_path(p: &Path) -> String {
    p.components()
        .map(|c| c.as_os_str().to_string_lossy().into_owned())
        .collect::<Vec<_>>()
        .join("/")
}

/// The folder holding the manifest that covers `dir` (`dir` itself or an ancestor up to three
/// levels up, so `data/sim/disc` is read through `data/sim/manifest.json`).
fn find_manifest_root(dir: &Path) -> Option<PathBuf> {
    let abs = std::path::absolute(dir).ok()?;
    abs.ancestors()
        .take(4)
        .find(|d| d.join(MANIFEST).is_file())
        .map(Path::to_path_buf)
}

/// Reads every sequence of the dataset at or under `dir`, requiring a complete dataset: a
/// manifest (here or above), every sequence it lists present with its frame count and
/// images, and no sequence file it does not list. Sorted by path.
pub fn read_seq_dataset(dir: &Path) -> Result<Vec<SeqOnDisk>, DatasetError> {
    if !dir.is_dir() {
        return Err(invalid(dir, "not a folder"));
    }
    let root = find_manifest_root(dir).ok_or_else(|| {
        invalid(
            dir,
            format!(
                "no {MANIFEST} here or above: not a complete touchtrack dataset \
                 (`simulate` writes it last, so an interrupted run leaves none)"
            ),
        )
    })?;
    let manifest_path = root.join(MANIFEST);
    let manifest = Manifest::read(&manifest_path)?;
    let abs_dir = std::path::absolute(dir).map_err(|source| DatasetError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let listed: Vec<PathBuf> = manifest
        .sequences
        .iter()
        .map(|e| root.join(&e.path))
        .filter(|p| p.starts_with(&abs_dir))
        .collect();
    for found in find_seq_files(&abs_dir)? {
        if !listed.contains(&found) {
            return Err(invalid(
                &manifest_path,
                format!("{} is not listed in the manifest", found.display()),
            ));
        }
    }
    if listed.is_empty() {
        return Err(invalid(
            &manifest_path,
            format!("lists no sequence under {}", dir.display()),
        ));
    }
    let mut out = Vec::with_capacity(listed.len());
    for e in &manifest.sequences {
        let Ok(rel) = root
            .join(&e.path)
            .strip_prefix(&abs_dir)
            .map(Path::to_path_buf)
        else {
            continue;
        };
        // Spelled from `dir` as the user gave it, so messages name the paths they know.
        let path = dir.join(rel);
        if !path.is_file() {
            return Err(invalid(
                &manifest_path,
                format!("sequence {} is missing", path.display()),
            ));
        }
        let s = read_seq(&path)?;
        if s.record.len() != e.frames {
            return Err(invalid(
                &path,
                format!(
                    "has {} frames but the manifest says {}",
                    s.record.len(),
                    e.frames
                ),
            ));
        }
        out.push(s);
    }
    out.sort_by(|a, b| a.json.cmp(&b.json));
    Ok(out)
}
