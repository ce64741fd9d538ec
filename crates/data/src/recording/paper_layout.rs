//! Opening a folder in the paper's layout: its roots and split folders, `object.json`, the
//! manifest check and the per-root background images.

use super::{relative_id, Dataset, Layout, OpenOptions, Recording};
use crate::files::invalid;
use crate::manifest::{find_manifest_root, DatasetChecksums, Manifest, MANIFEST};
use crate::paper::{read_paper_split, MeanStdImage, PaperEpisode, PAPER_RATE_HZ};
use crate::splits::{Split, VALIDATION_EVERY};
use crate::{ContactClass, DatasetError, ObjectDescription, OBJECT_FILE};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use touchtrack_geometry::Shape;

/// The object of one paper-layout root.
pub(super) struct PaperObject {
    /// The object file read and its checksum, for the manifest check.
    pub(super) checksums: Vec<(PathBuf, String)>,
    pub(super) sensor_noise: Option<[f64; 2]>,
    pub(super) shape: Shape,
    pub(super) class: Option<ContactClass>,
    pub(super) rate_hz: f64,
    pub(super) sdf: Option<PathBuf>,
}

const SPLIT_FOLDERS: [(&str, Split); 4] = [
    ("train", Split::Train),
    ("val", Split::Validation),
    ("validation", Split::Validation),
    ("test", Split::Test),
];

pub(super) fn is_paper_root(dir: &Path) -> bool {
    SPLIT_FOLDERS
        .iter()
        .any(|(name, _)| crate::paper::has_episodes(&dir.join(name)))
}

/// Paper roots at or under `dir` (two levels down at most), sorted.
pub(super) fn paper_roots(dir: &Path) -> Result<Vec<PathBuf>, DatasetError> {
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

pub(super) fn paper_object(root: &Path, opts: &OpenOptions) -> Result<PaperObject, DatasetError> {
    let file = root.join(OBJECT_FILE);
    let (stored, checksums) = if file.is_file() {
        let (f, sum) = ObjectDescription::read_hashed(&file)?;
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

pub(super) fn open_paper(dir: &Path, opts: &OpenOptions) -> Result<Dataset, DatasetError> {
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

pub(super) fn open_paper_root(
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
pub(super) fn check_against_manifest(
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
pub(super) fn paper_backgrounds(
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

pub(super) fn median_background(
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
