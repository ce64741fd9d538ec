//! One recorded sequence of tactile images with poses, whatever layout it came from: what the
//! learning and tracking crates read. [`open`] finds the layout of a folder, reads it, assigns
//! splits and derives what a layout does not store (contact classes, backgrounds).

mod paper_layout;
mod seq_layout;

use paper_layout::{open_paper, PaperObject};
use seq_layout::open_seq;

use crate::files::{invalid, pose_of};
use crate::manifest::{find_manifest_root, DatasetChecksums, Manifest, MANIFEST};
use crate::paper::{MeanStdImage, PaperEpisode};
use crate::seq::SeqOnDisk;
use crate::splits::{fingerprint, Split, SplitRule};
use crate::{ContactClass, DatasetError};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use touchtrack_geometry::{Pose2, Shape, Vector2};

/// Which on-disk layout a dataset uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Layout {
    /// Ours: whole sequences with contact flags, episodes and class labels.
    Seq,
    /// The paper's: contact episodes only.
    Paper,
}

/// Who decides which frames are in contact.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ContactSource {
    /// The images: a contact detector calibrated on the first frames (contact-free).
    Detect,
    /// The recording: every frame it holds is a contact frame (the paper's layout), so no
    /// detector calibration is needed.
    Recorded,
}

/// One recorded sequence: images and poses per frame.
#[derive(Clone, Debug)]
pub struct Recording {
    /// Name, unique in its dataset (its path from the dataset folder, without extension).
    pub id: String,
    /// The file it was read from (for messages).
    pub source: PathBuf,
    /// Its layout.
    pub layout: Layout,
    /// The split it belongs to.
    pub split: Split,
    /// The object.
    pub shape: Shape,
    /// Frame rate (Hz).
    pub rate_hz: f64,
    /// One image per frame.
    pub images: Vec<PathBuf>,
    /// Object pose truth per frame.
    pub object: Vec<Pose2>,
    /// Sensor pose truth per frame.
    pub sensor: Vec<Pose2>,
    /// Sensor pose as the robot measured it (the estimator's input).
    pub sensor_measured: Vec<Pose2>,
    /// Contact per frame as recorded (the truth for [`ContactSource::Detect`]).
    pub contact: Vec<bool>,
    /// Who decides contact when tracking.
    pub contact_source: ContactSource,
    /// Contact episode per frame (`None` out of contact).
    pub episode: Vec<Option<usize>>,
    /// Contact class per frame (recorded, from the dataset's object file, or derived).
    pub class: Vec<Option<ContactClass>>,
    /// Truth contact location on the gel (m), where a simulator recorded it.
    pub gel_u: Option<Vec<Option<f64>>>,
    /// Contact-free background per frame ([`ContactSource::Recorded`] recordings); `None`:
    /// fitted on the recording's own first frames.
    pub background: Option<Vec<Arc<MeanStdImage>>>,
    /// The object's SDF file, when the dataset ships one.
    pub sdf: Option<PathBuf>,
    /// Fingerprints of its contact episodes (see [`fingerprint`]).
    pub episode_fingerprints: Vec<u64>,
    /// The recordings it was composed of (empty for a recording read from disk).
    pub parts: Vec<String>,
    /// The stated noise (std) of the measured sensor poses `[xy (m), θ (rad)]`, when the data
    /// says: nominal, what the estimator's priors use.
    pub sensor_noise: Option<[f64; 2]>,
    /// The checksums of its dataset's manifest, which every image read is verified against.
    pub checksums: Option<Arc<DatasetChecksums>>,
    /// The scratch folder its frames live in, when it was imported for one command (a bag or
    /// MCAP given as `--data`): removed once the last recording read from it is dropped.
    pub scratch: Option<Arc<ScratchFolder>>,
}

/// A folder that lives as long as the recordings read from it hold it: removed when the last
/// is dropped.
#[derive(Debug)]
pub struct ScratchFolder(pub PathBuf);

impl Drop for ScratchFolder {
    fn drop(&mut self) {
        // Best effort: a scratch folder left behind is in the system's temporary folder.
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

impl Recording {
    /// Number of frames.
    pub fn len(&self) -> usize {
        self.images.len()
    }

    /// True when it has no frames.
    pub fn is_empty(&self) -> bool {
        self.images.is_empty()
    }

    /// Reads frame `i`'s image.
    pub fn image(&self, i: usize) -> Result<image::RgbImage, DatasetError> {
        let path = self.images.get(i).ok_or_else(|| {
            invalid(
                &self.source,
                format!("frame {i} is past the end ({})", self.len()),
            )
        })?;
        let bytes = crate::files::read_png_bytes(path)?;
        if let Some(c) = &self.checksums {
            c.verify(path, &crate::files::checksum(&bytes))?;
        }
        crate::files::decode_png(path, &bytes)
    }

    /// A short name (the last part of the id).
    pub fn name(&self) -> String {
        self.id.rsplit('/').next().unwrap_or(&self.id).to_string()
    }

    /// A recording of our `seq` layout.
    pub fn from_seq(s: &SeqOnDisk, id: String, split: Split, sdf: Option<PathBuf>) -> Recording {
        Recording::from_seq_checked(s, id, split, sdf, None)
    }

    /// [`Recording::from_seq`] whose images are verified against `checksums`.
    pub fn from_seq_checked(
        s: &SeqOnDisk,
        id: String,
        split: Split,
        sdf: Option<PathBuf>,
        checksums: Option<Arc<DatasetChecksums>>,
    ) -> Recording {
        let r = &s.record;
        let poses = |v: &[[f64; 3]]| v.iter().map(pose_of).collect::<Vec<_>>();
        let episode: Vec<Option<usize>> = r
            .contact_episode
            .iter()
            .map(|e| usize::try_from(*e).ok())
            .collect();
        Recording {
            id,
            source: s.json.clone(),
            layout: Layout::Seq,
            split,
            shape: r.shape,
            rate_hz: r.rate_hz,
            images: (0..r.len()).map(|i| s.image_path(i)).collect(),
            object: poses(&r.obj_poses2d__world),
            sensor: poses(&r.ee_poses2d__world),
            sensor_measured: poses(&r.ee_poses2d__world_measured),
            contact: r.contact_flag.iter().map(|c| *c == 1).collect(),
            contact_source: ContactSource::Detect,
            episode_fingerprints: episode_fingerprints(&r.obj_poses2d__world, &episode),
            episode,
            class: r.class_label.clone(),
            gel_u: Some(r.gel_u.clone()),
            background: None,
            sdf,
            parts: Vec::new(),
            sensor_noise: Some(r.ee_noise),
            checksums,
            scratch: None,
        }
    }

    /// A recording of one paper-layout episode.
    fn from_paper(
        ep: &PaperEpisode,
        id: String,
        split: Split,
        object: &PaperObject,
        background: Arc<MeanStdImage>,
        checksums: Option<Arc<DatasetChecksums>>,
    ) -> Recording {
        let p = &ep.poses;
        let n = p.len();
        let class = |e: &[f64; 3]| {
            object.class.unwrap_or_else(|| {
                // The corner-zone rule on the surface point nearest the sensor.
                let q = Vector2::new(e[0], e[1]);
                let (d, g) = object.shape.sdf_with_gradient(&q);
                ContactClass::of_contact(&object.shape, &(q - g * d))
            })
        };
        Recording {
            id,
            source: ep.poses_file.clone(),
            layout: Layout::Paper,
            split,
            shape: object.shape,
            rate_hz: object.rate_hz,
            images: ep.images.clone(),
            object: p.obj_poses2d__world.iter().map(pose_of).collect(),
            sensor: p.ee_poses2d__world.iter().map(pose_of).collect(),
            sensor_measured: p.ee_poses2d__world.iter().map(pose_of).collect(),
            contact: vec![true; n],
            contact_source: ContactSource::Recorded,
            episode: vec![Some(ep.index); n],
            class: p.ee_poses2d__obj.iter().map(|e| Some(class(e))).collect(),
            gel_u: None,
            background: Some(vec![background; n]),
            sdf: object.sdf.clone(),
            episode_fingerprints: vec![fingerprint(&p.obj_poses2d__world)],
            parts: Vec::new(),
            sensor_noise: object.sensor_noise,
            checksums,
            scratch: None,
        }
    }
}

/// Fingerprints of each contact episode's object poses.
fn episode_fingerprints(object: &[[f64; 3]], episode: &[Option<usize>]) -> Vec<u64> {
    let mut by: BTreeMap<usize, Vec<[f64; 3]>> = BTreeMap::new();
    for (o, e) in object.iter().zip(episode) {
        if let Some(e) = e {
            by.entry(*e).or_default().push(*o);
        }
    }
    by.values().map(|v| fingerprint(v)).collect()
}

/// What [`open`] needs beyond the folder.
#[derive(Clone, Debug, Default)]
pub struct OpenOptions {
    /// Force a layout (default: `seq` when the folder holds `seq/` sequences, else the paper's).
    pub layout: Option<Layout>,
    /// The object, overriding a paper dataset's `object.json`.
    pub shape: Option<Shape>,
    /// The contact class of every image, overriding `object.json`.
    pub contact_class: Option<ContactClass>,
    /// How `seq` sequences are divided into splits.
    pub split_rule: SplitRule,
}

/// A dataset as read by [`open`].
#[derive(Clone, Debug)]
pub struct Dataset {
    /// Its layout.
    pub layout: Layout,
    /// Every recording, by id.
    pub recordings: Vec<Recording>,
    /// What was derived or skipped, for the user.
    pub notes: Vec<String>,
    /// The rule `seq` sequences were divided by.
    pub split_rule: SplitRule,
}

impl Dataset {
    /// The recordings of one split.
    pub fn split(&self, split: Split) -> Vec<&Recording> {
        self.recordings
            .iter()
            .filter(|r| r.split == split)
            .collect()
    }
}

/// How often [`open`] reads a dataset again that changed while it was read.
const OPEN_ATTEMPTS: usize = 3;

/// Reads the dataset at `dir` in either layout. A dataset whose files stop matching its
/// manifest's checksums while it is read (another run replacing it) is read again from its
/// new manifest, up to three times, so the result is always one dataset, never a mix.
pub fn open(dir: &Path, opts: &OpenOptions) -> Result<Dataset, DatasetError> {
    let mut attempt = 1;
    loop {
        match open_once(dir, opts) {
            Err(DatasetError::Changed { .. }) if attempt < OPEN_ATTEMPTS => attempt += 1,
            other => return other,
        }
    }
}

fn open_once(dir: &Path, opts: &OpenOptions) -> Result<Dataset, DatasetError> {
    if !dir.is_dir() {
        return Err(invalid(dir, "not a folder"));
    }
    let layout = match opts.layout {
        Some(l) => l,
        None if manifest_lists_sequences(dir) || has_seq_files(dir)? => Layout::Seq,
        None => Layout::Paper,
    };
    match layout {
        Layout::Seq => open_seq(dir, opts),
        Layout::Paper => open_paper(dir, opts),
    }
}

/// Whether a manifest covering `dir` lists `seq` sequences under it: the layout its writer
/// recorded, which a folder scan racing a replacement cannot get wrong.
fn manifest_lists_sequences(dir: &Path) -> bool {
    let (Some(root), Ok(abs)) = (find_manifest_root(dir), std::path::absolute(dir)) else {
        return false;
    };
    Manifest::read(&root.join(MANIFEST)).is_ok_and(|m| {
        m.sequences
            .iter()
            .any(|e| root.join(&e.path).starts_with(&abs))
    })
}

fn has_seq_files(dir: &Path) -> Result<bool, DatasetError> {
    Ok(!crate::seq::find_seq_files(dir)?.is_empty())
}

fn relative_id(dir: &Path, file: &Path) -> String {
    let rel = file.strip_prefix(dir).unwrap_or(file).with_extension("");
    rel.components()
        .map(|c| c.as_os_str().to_string_lossy().into_owned())
        .collect::<Vec<_>>()
        .join("/")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_episode_is_fingerprinted_by_its_own_poses_alone() {
        let poses = [
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.1],
            [2.0, 0.5, 0.2],
            [3.0, 1.0, 0.3],
        ];
        let episode = [None, Some(0), Some(1), Some(1)];
        let prints = episode_fingerprints(&poses, &episode);
        // The overlap guard matches an episode recorded in either layout: the paper layout
        // fingerprints an episode's file, which holds its poses only.
        assert_eq!(
            prints,
            vec![fingerprint(&poses[1..2]), fingerprint(&poses[2..4])]
        );
        assert_ne!(prints[0], prints[1]);
        assert!(episode_fingerprints(&poses, &[None; 4]).is_empty());
    }

    #[test]
    fn recording_ids_are_relative_slash_paths_without_extension() {
        let dir = Path::new("/data/set");
        let id = relative_id(dir, &dir.join("disc").join("seq").join("seq_0003.json"));
        assert_eq!(id, "disc/seq/seq_0003");
        assert_eq!(
            relative_id(dir, Path::new("elsewhere/x.json")),
            "elsewhere/x"
        );
    }
}
