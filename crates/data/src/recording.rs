//! One recorded sequence of tactile images with poses, whatever layout it came from: what the
//! learning and tracking crates read. [`open`] finds the layout of a folder, reads it, assigns
//! splits and derives what a layout does not store (contact classes, backgrounds).

use crate::files::{invalid, pose_of};
use crate::manifest::{
    find_manifest_root, read_seq_dataset_checked, DatasetChecksums, Manifest, MANIFEST,
};
use crate::paper::{
    read_paper_split, MeanStdImage, ObjectFile, PaperEpisode, OBJECT_FILE, PAPER_RATE_HZ,
};
use crate::seq::SeqOnDisk;
use crate::splits::{fingerprint, Split, SplitRule, VALIDATION_EVERY};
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

fn open_seq(dir: &Path, opts: &OpenOptions) -> Result<Dataset, DatasetError> {
    let (seqs, checksums) = read_seq_dataset_checked(dir)?;
    // Per shape, in file order: the rule's cycle, stratified by the classes each shows.
    let mut by_shape: BTreeMap<touchtrack_geometry::ShapeKind, Vec<usize>> = BTreeMap::new();
    for (i, s) in seqs.iter().enumerate() {
        by_shape.entry(s.record.shape.kind()).or_default().push(i);
    }
    let mut splits = vec![Split::Train; seqs.len()];
    for members in by_shape.values() {
        let classes: Vec<_> = members
            .iter()
            .map(|&i| crate::splits::classes_shown(&seqs[i].record.class_label))
            .collect();
        for (&i, split) in members
            .iter()
            .zip(opts.split_rule.assign_stratified(&classes))
        {
            splits[i] = split;
        }
    }
    let recordings = seqs
        .iter()
        .zip(splits)
        .map(|(s, split)| {
            let sdf = s
                .json
                .parent()
                .and_then(Path::parent)
                .map(|d| d.join("sdf.json"))
                .filter(|f| f.is_file());
            Recording::from_seq_checked(s, relative_id(dir, &s.json), split, sdf, checksums.clone())
        })
        .collect();
    Ok(Dataset {
        layout: Layout::Seq,
        split_rule: opts.split_rule,
        recordings,
        notes: vec![format!(
            "seq layout: splits by the rule {} (train:validation:test, per shape in file order, \
             stratified so every contact class two sequences show trains and validates)",
            opts.split_rule.label()
        )],
    })
}

/// The object of one paper-layout root.
struct PaperObject {
    /// The object file read and its checksum, for the manifest check.
    checksums: Vec<(PathBuf, String)>,
    sensor_noise: Option<[f64; 2]>,
    shape: Shape,
    class: Option<ContactClass>,
    rate_hz: f64,
    sdf: Option<PathBuf>,
}

const SPLIT_FOLDERS: [(&str, Split); 4] = [
    ("train", Split::Train),
    ("val", Split::Validation),
    ("validation", Split::Validation),
    ("test", Split::Test),
];

fn is_paper_root(dir: &Path) -> bool {
    SPLIT_FOLDERS
        .iter()
        .any(|(name, _)| crate::paper::has_episodes(&dir.join(name)))
}

/// Paper roots at or under `dir` (two levels down at most), sorted.
fn paper_roots(dir: &Path) -> Result<Vec<PathBuf>, DatasetError> {
    if is_paper_root(dir) {
        return Ok(vec![dir.to_path_buf()]);
    }
    let mut out = Vec::new();
    let mut level = vec![dir.to_path_buf()];
    for _ in 0..2 {
        let mut next = Vec::new();
        for d in &level {
            for e in std::fs::read_dir(d).map_err(crate::files::io_error(d))? {
                let p = e.map_err(crate::files::io_error(d))?.path();
                if !p.is_dir() {
                    continue;
                }
                if is_paper_root(&p) {
                    out.push(p);
                } else {
                    next.push(p);
                }
            }
        }
        level = next;
    }
    out.sort();
    Ok(out)
}

fn paper_object(root: &Path, opts: &OpenOptions) -> Result<PaperObject, DatasetError> {
    let file = root.join(OBJECT_FILE);
    let (stored, checksums) = if file.is_file() {
        let (f, sum) = ObjectFile::read_hashed(&file)?;
        (Some(f), vec![(file.clone(), sum)])
    } else {
        (None, Vec::new())
    };
    let shape = match (opts.shape, &stored) {
        (Some(s), _) => s,
        (None, Some(f)) => f.shape().map_err(|p| invalid(&file, p))?,
        (None, None) => {
            return Err(invalid(
                root,
                format!(
                    "no {OBJECT_FILE} says what the object is: give --shape and --size \
                     (e.g. --shape rect --size 0.2363x0.1579)"
                ),
            ))
        }
    };
    let class = match (opts.contact_class, &stored) {
        (Some(c), _) => Some(c),
        (None, Some(f)) => f.contact_class().map_err(|p| invalid(&file, p))?,
        (None, None) => None,
    };
    if let Some(c) = class.filter(|c| !c.fits(&shape)) {
        return Err(invalid(
            root,
            format!(
                "contact class {} cannot occur on this object ({}): a disc has no corners",
                c.name(),
                shape.kind().name()
            ),
        ));
    }
    let sdf = Some(root.join("sdf.json")).filter(|p| p.is_file());
    Ok(PaperObject {
        checksums,
        sensor_noise: stored.as_ref().and_then(|f| f.sensor_noise),
        shape,
        class,
        rate_hz: stored.and_then(|f| f.rate_hz).unwrap_or(PAPER_RATE_HZ),
        sdf,
    })
}

fn open_paper(dir: &Path, opts: &OpenOptions) -> Result<Dataset, DatasetError> {
    let roots = paper_roots(dir)?;
    if roots.is_empty() {
        return Err(invalid(
            dir,
            "neither a seq dataset (seq/seq_*.json) nor the paper's layout \
             (<root>/{train,val,test}/episode_%04d/ with poses2d_episode_%04d.json)",
        ));
    }
    let mut out = Dataset {
        layout: Layout::Paper,
        split_rule: opts.split_rule,
        recordings: Vec::new(),
        notes: vec![
            "paper layout: every image is a contact frame (no contact-detector calibration needed)"
                .into(),
        ],
    };
    for root in roots {
        open_paper_root(dir, &root, opts, &mut out)?;
    }
    Ok(out)
}

fn open_paper_root(
    dir: &Path,
    root: &Path,
    opts: &OpenOptions,
    out: &mut Dataset,
) -> Result<(), DatasetError> {
    let object = paper_object(root, opts)?;
    let mut found: Vec<(Split, PaperEpisode)> = Vec::new();
    let mut skipped: Vec<PathBuf> = Vec::new();
    let has_validation = SPLIT_FOLDERS
        .iter()
        .any(|(n, s)| *s == Split::Validation && root.join(n).is_dir());
    for (name, split) in SPLIT_FOLDERS {
        if !root.join(name).is_dir() {
            continue;
        }
        let part = read_paper_split(root, name)?;
        for s in &part.skipped {
            out.notes.push(format!(
                "{}: skipped (fewer than {} images, as the paper's loader does)",
                s.display(),
                crate::paper::MIN_EPISODE_IMAGES
            ));
        }
        skipped.extend(part.skipped.iter().cloned());
        for (k, ep) in part.episodes.into_iter().enumerate() {
            let split = if split == Split::Train
                && !has_validation
                && k % VALIDATION_EVERY == VALIDATION_EVERY - 1
            {
                Split::Validation
            } else {
                split
            };
            found.push((split, ep));
        }
    }
    if !has_validation {
        out.notes.push(format!(
            "{}: no val/ folder, so every {VALIDATION_EVERY}th training episode validates",
            root.display()
        ));
    }
    let checksums = check_against_manifest(root, &found, &skipped)?;
    if let Some(c) = &checksums {
        for (_, ep) in &found {
            c.verify(&ep.poses_file, &ep.poses_checksum)?;
        }
        for (file, sum) in &object.checksums {
            c.verify(file, sum)?;
        }
    }
    let backgrounds = paper_backgrounds(root, &found, out, checksums.as_deref())?;
    for (split, ep) in &found {
        let bg = Arc::clone(&backgrounds[&ep.dir]);
        let id = relative_id(dir, &ep.dir);
        out.recordings.push(Recording::from_paper(
            ep,
            id,
            *split,
            &object,
            bg,
            checksums.clone(),
        ));
    }
    if object.class.is_none() && matches!(object.shape, Shape::Rect { .. }) {
        out.notes.push(format!(
            "{}: no contact_class, so rect contacts are classed by the corner-zone rule",
            root.display()
        ));
    }
    Ok(())
}

/// When a manifest covers `root` and lists paper episodes, every one must be here, whole, and
/// nothing else; episodes the loader skipped as too short (`skipped`, their folders) count as
/// here.
fn check_against_manifest(
    root: &Path,
    found: &[(Split, PaperEpisode)],
    skipped: &[PathBuf],
) -> Result<Option<Arc<DatasetChecksums>>, DatasetError> {
    let Some(mroot) = find_manifest_root(root) else {
        return Ok(None);
    };
    let path = mroot.join(MANIFEST);
    let manifest = Manifest::read(&path)?;
    if manifest.episodes.is_empty() {
        return Ok(None);
    }
    let checksums = DatasetChecksums::of(&mroot, &manifest);
    let abs_root = std::path::absolute(root).map_err(crate::files::io_error(root))?;
    let listed: BTreeMap<PathBuf, usize> = manifest
        .episodes
        .iter()
        .map(|e| (mroot.join(&e.path), e.frames))
        .filter(|(p, _)| p.starts_with(&abs_root))
        .collect();
    for (_, ep) in found {
        let abs = std::path::absolute(&ep.poses_file).map_err(crate::files::io_error(root))?;
        match listed.get(&abs) {
            None => {
                return Err(invalid(
                    &path,
                    format!("{} is not listed in the manifest", ep.poses_file.display()),
                ))
            }
            Some(n) if *n != ep.images.len() => {
                return Err(invalid(
                    &ep.poses_file,
                    format!("has {} images but the manifest says {n}", ep.images.len()),
                ))
            }
            Some(_) => {}
        }
    }
    if listed.len() > found.len() {
        let have: Vec<PathBuf> = found
            .iter()
            .filter_map(|(_, e)| std::path::absolute(&e.poses_file).ok())
            .collect();
        let short: Vec<PathBuf> = skipped
            .iter()
            .filter_map(|d| std::path::absolute(d).ok())
            .collect();
        let present = |p: &PathBuf| {
            have.contains(p) || p.parent().is_some_and(|d| short.iter().any(|s| s == d))
        };
        if let Some(missing) = listed.keys().find(|p| !present(p)) {
            return Err(invalid(
                &path,
                format!("episode {} is missing", missing.display()),
            ));
        }
    }
    Ok(checksums)
}

/// Most images the fallback background (per-pixel median) is taken over.
const MEDIAN_BACKGROUND_IMAGES: usize = 200;

/// Each episode's background: its `mean_std_img.json` (episode, split or root folder) or, when
/// the recording ships none, the per-pixel median of up to 200 of the root's images.
fn paper_backgrounds(
    root: &Path,
    found: &[(Split, PaperEpisode)],
    out: &mut Dataset,
    checksums: Option<&DatasetChecksums>,
) -> Result<BTreeMap<PathBuf, Arc<MeanStdImage>>, DatasetError> {
    let mut by_file: BTreeMap<PathBuf, Arc<MeanStdImage>> = BTreeMap::new();
    let mut result = BTreeMap::new();
    let mut fallback: Option<Arc<MeanStdImage>> = None;
    for (_, ep) in found {
        let bg = match MeanStdImage::find(&ep.dir, root) {
            Some(file) => match by_file.get(&file) {
                Some(b) => Arc::clone(b),
                None => {
                    let (b, sum) = MeanStdImage::read_hashed(&file)?;
                    if let Some(c) = checksums {
                        c.verify(&file, &sum)?;
                    }
                    let b = Arc::new(b);
                    by_file.insert(file, Arc::clone(&b));
                    b
                }
            },
            None => {
                if fallback.is_none() {
                    fallback = Some(Arc::new(median_background(root, found)?));
                    out.notes.push(format!(
                        "{}: no mean_std_img.json, so the background is the per-pixel median of \
                         up to {MEDIAN_BACKGROUND_IMAGES} of its images",
                        root.display()
                    ));
                }
                Arc::clone(
                    fallback
                        .as_ref()
                        .ok_or_else(|| invalid(root, "no background"))?,
                )
            }
        };
        result.insert(ep.dir.clone(), bg);
    }
    Ok(result)
}

fn median_background(
    root: &Path,
    found: &[(Split, PaperEpisode)],
) -> Result<MeanStdImage, DatasetError> {
    let all: Vec<&PathBuf> = found.iter().flat_map(|(_, e)| &e.images).collect();
    let take = all.len().min(MEDIAN_BACKGROUND_IMAGES);
    let images = (0..take)
        .map(|k| crate::files::read_png(all[k * all.len() / take]))
        .collect::<Result<Vec<_>, _>>()?;
    let refs: Vec<&image::RgbImage> = images.iter().collect();
    MeanStdImage::median(&refs).map_err(|p| invalid(root, p))
}
