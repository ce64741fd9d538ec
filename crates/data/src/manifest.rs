//! The manifest: a dataset's table of contents, written last, so a folder without it (or whose
//! files disagree with it) is not a complete dataset; and the reader of complete `seq` datasets.

use crate::files::{checksum, invalid, io_error, read_json, write_atomic};
use crate::seq::{find_seq_files, read_seq, SeqOnDisk};
use crate::DatasetError;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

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
    /// Every sequence of the dataset (`seq` layout).
    pub sequences: Vec<ManifestEntry>,
    /// Every episode of the dataset's paper layout (its poses JSON), when it has one.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub episodes: Vec<ManifestEntry>,
    /// FNV-1a checksum (16 hex digits) of every other file of the dataset, by path from the
    /// root: readers verify each file they read against it, so a dataset replaced while it is
    /// read (`simulate --force`) gives an error, never old poses with new images.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub checksums: BTreeMap<String, String>,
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
        Manifest {
            format: MANIFEST_FORMAT.into(),
            sequences: entries(root, sequences),
            episodes: Vec::new(),
            checksums: BTreeMap::new(),
            info,
        }
    }

    /// Also lists the paper-layout episodes (poses JSON paths and image counts).
    pub fn with_episodes(mut self, root: &Path, episodes: &[(PathBuf, usize)]) -> Manifest {
        self.episodes = entries(root, episodes);
        self
    }

    /// Writes `<root>/manifest.json` (pretty, atomically), with the checksum of every other
    /// file under `root`. Write it after everything else.
    pub fn write(&self, root: &Path) -> Result<(), DatasetError> {
        let path = root.join(MANIFEST);
        let mut this = self.clone();
        this.checksums = checksum_tree(root)?;
        let text = serde_json::to_string_pretty(&this).map_err(|source| DatasetError::Json {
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
        for list in [&m.sequences, &m.episodes] {
            let mut seen = std::collections::HashSet::new();
            for e in list {
                let p = Path::new(&e.path);
                if p.is_absolute() || p.components().any(|c| c == std::path::Component::ParentDir) {
                    return Err(invalid(
                        path,
                        format!("sequence path {:?} leaves the dataset", e.path),
                    ));
                }
                let normal: PathBuf = p
                    .components()
                    .filter(|c| *c != std::path::Component::CurDir)
                    .collect();
                if !seen.insert(normal) {
                    return Err(invalid(
                        path,
                        format!(
                            "lists {:?} twice: each recording must be listed once (a repeated \
                             one would be scored twice, or land in two splits)",
                            e.path
                        ),
                    ));
                }
            }
        }
        if let Some((k, v)) = m
            .checksums
            .iter()
            .find(|(_, v)| v.len() != 16 || !v.bytes().all(|b| b.is_ascii_hexdigit()))
        {
            return Err(invalid(
                path,
                format!("checksum of {k:?} is {v:?}, not 16 hex digits"),
            ));
        }
        Ok(m)
    }
}

/// The checksum of every regular file under `root` but the manifest, by `/`-separated path.
fn checksum_tree(root: &Path) -> Result<BTreeMap<String, String>, DatasetError> {
    let mut out = BTreeMap::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).map_err(io_error(&d))? {
            let e = e.map_err(io_error(&d))?;
            let ft = e.file_type().map_err(io_error(&d))?;
            let p = e.path();
            if ft.is_dir() {
                stack.push(p);
            } else if ft.is_file() && p != root.join(MANIFEST) {
                let bytes = std::fs::read(&p).map_err(io_error(&p))?;
                let rel = p.strip_prefix(root).unwrap_or(&p);
                out.insert(relative_slash_path(rel), checksum(&bytes));
            }
        }
    }
    Ok(out)
}

/// The checksums of one manifest, to verify files against as they are read: a file whose
/// bytes differ, or that the manifest does not know, was changed or replaced after the
/// manifest was written — typically a `--force` run replacing the dataset under the reader.
#[derive(Clone, Debug)]
pub struct DatasetChecksums {
    root: PathBuf,
    manifest: PathBuf,
    files: BTreeMap<String, String>,
}

impl DatasetChecksums {
    /// The checksums `manifest` (read from `root`) records; `None` when it records none (a
    /// dataset written before checksums, or by another tool).
    pub fn of(root: &Path, manifest: &Manifest) -> Option<std::sync::Arc<DatasetChecksums>> {
        if manifest.checksums.is_empty() {
            return None;
        }
        Some(std::sync::Arc::new(DatasetChecksums {
            root: std::path::absolute(root).unwrap_or_else(|_| root.to_path_buf()),
            manifest: root.join(MANIFEST),
            files: manifest.checksums.clone(),
        }))
    }

    /// Checks that `sum` is what the manifest records for `path`.
    pub fn verify(&self, path: &Path, sum: &str) -> Result<(), DatasetError> {
        let abs = std::path::absolute(path).map_err(io_error(path))?;
        let rel = abs
            .strip_prefix(&self.root)
            .map(relative_slash_path)
            .map_err(|_| invalid(path, "is outside the dataset its manifest describes"))?;
        match self.files.get(&rel) {
            Some(want) if want == sum => Ok(()),
            Some(_) => Err(DatasetError::Changed {
                path: path.to_path_buf(),
                manifest: self.manifest.clone(),
            }),
            None => Err(invalid(
                path,
                format!("is not listed in {}'s checksums", self.manifest.display()),
            )),
        }
    }
}

fn entries(root: &Path, files: &[(PathBuf, usize)]) -> Vec<ManifestEntry> {
    let mut out: Vec<ManifestEntry> = files
        .iter()
        .map(|(p, frames)| ManifestEntry {
            path: relative_slash_path(p.strip_prefix(root).unwrap_or(p)),
            frames: *frames,
        })
        .collect();
    out.sort_by(|a, b| a.path.cmp(&b.path));
    out
}

fn relative_slash_path(p: &Path) -> String {
    p.components()
        .map(|c| c.as_os_str().to_string_lossy().into_owned())
        .collect::<Vec<_>>()
        .join("/")
}

/// The folder holding the manifest that covers `dir` (`dir` itself or an ancestor up to three
/// levels up, so `data/sim/disc` is read through `data/sim/manifest.json`).
pub fn find_manifest_root(dir: &Path) -> Option<PathBuf> {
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
    Ok(read_seq_dataset_checked(dir)?.0)
}

/// [`read_seq_dataset`], with the manifest's checksums (every sequence JSON already verified
/// against them; the images are verified as they are read).
pub fn read_seq_dataset_checked(
    dir: &Path,
) -> Result<(Vec<SeqOnDisk>, Option<std::sync::Arc<DatasetChecksums>>), DatasetError> {
    if !dir.is_dir() {
        return Err(invalid(dir, "not a folder"));
    }
    let root = find_manifest_root(dir).ok_or_else(|| {
        let why = if find_seq_files(dir).is_ok_and(|f| !f.is_empty()) {
            format!(
                "no {MANIFEST} here or above: not a complete touchtrack dataset (`simulate` \
                 writes it last, so an interrupted run leaves none)"
            )
        } else {
            "no touchtrack seq dataset here (no <shape>/seq/seq_*.json and no manifest.json); \
             a recording in the paper's layout is read by `train`, `eval` and `track`"
                .to_string()
        };
        invalid(dir, why)
    })?;
    let manifest_path = root.join(MANIFEST);
    let manifest = Manifest::read(&manifest_path)?;
    let checksums = DatasetChecksums::of(&root, &manifest);
    let abs_dir = std::path::absolute(dir).map_err(io_error(dir))?;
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
        if let Some(c) = &checksums {
            c.verify(&path, &s.checksum)?;
        }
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
    Ok((out, checksums))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn seq_dataset(root: &Path) -> PathBuf {
        let img = image::RgbImage::from_pixel(4, 3, image::Rgb([1, 2, 3]));
        let r = crate::seq::tests::record();
        let json = crate::seq::write_seq(&root.join("disc"), 0, &r, &[&img, &img, &img]).unwrap();
        let info = serde_json::json!({"generator": "test"})
            .as_object()
            .cloned()
            .unwrap();
        Manifest::new(root, &[(json.clone(), 3)], info)
            .write(root)
            .unwrap();
        json
    }

    #[test]
    fn a_complete_dataset_reads_through_its_manifest_with_every_file_checksummed() {
        let dir = tempfile::tempdir().unwrap();
        let json = seq_dataset(dir.path());
        let m = Manifest::read(&dir.path().join(MANIFEST)).unwrap();
        assert_eq!(m.sequences[0].path, "disc/seq/seq_0000.json");
        assert_eq!(m.info["generator"], "test");
        // The JSON and the three frames, the manifest itself not.
        assert_eq!(m.checksums.len(), 4, "{:?}", m.checksums.keys());
        let (seqs, sums) = read_seq_dataset_checked(dir.path()).unwrap();
        assert_eq!(seqs.len(), 1);
        let sums = sums.expect("checksums");
        let bytes = std::fs::read(&json).unwrap();
        assert!(sums.verify(&json, &checksum(&bytes)).is_ok());
        assert!(matches!(
            sums.verify(&json, "0000000000000000"),
            Err(DatasetError::Changed { .. })
        ));
        // A sub-folder reads through the manifest above it.
        assert_eq!(read_seq_dataset(&dir.path().join("disc")).unwrap().len(), 1);
    }

    #[test]
    fn a_sequence_the_manifest_does_not_list_or_no_manifest_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        seq_dataset(dir.path());
        let img = image::RgbImage::from_pixel(4, 3, image::Rgb([1, 2, 3]));
        let r = crate::seq::tests::record();
        crate::seq::write_seq(&dir.path().join("disc"), 1, &r, &[&img, &img, &img]).unwrap();
        let e = read_seq_dataset(dir.path()).unwrap_err().to_string();
        assert!(
            e.contains("seq_0001.json") && e.contains("not listed"),
            "{e}"
        );
        std::fs::remove_file(dir.path().join(MANIFEST)).unwrap();
        let e = read_seq_dataset(dir.path()).unwrap_err().to_string();
        assert!(e.contains("no manifest.json"), "{e}");
    }

    #[test]
    fn a_manifest_that_leaves_the_dataset_or_lists_twice_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(MANIFEST);
        let write = |sequences: serde_json::Value| {
            let m = serde_json::json!({"format": MANIFEST_FORMAT, "sequences": sequences});
            std::fs::write(&path, m.to_string()).unwrap();
        };
        write(serde_json::json!([{"path": "../elsewhere/seq_0000.json", "frames": 3}]));
        let e = Manifest::read(&path).unwrap_err().to_string();
        assert!(e.contains("leaves the dataset"), "{e}");
        write(serde_json::json!([
            {"path": "disc/seq/seq_0000.json", "frames": 3},
            {"path": "./disc/seq/seq_0000.json", "frames": 3}
        ]));
        let e = Manifest::read(&path).unwrap_err().to_string();
        assert!(e.contains("twice"), "{e}");
        std::fs::write(&path, r#"{"format": "other", "sequences": []}"#).unwrap();
        assert!(Manifest::read(&path)
            .unwrap_err()
            .to_string()
            .contains("format"));
    }
}
