//! The paper's image layout, as its own writer and loader have it
//! (psodhi/tactile-pushing `DigitImageTFDatasetWriter.py`, `DigitImageTfPairsDataset.py`):
//! `<root>/<split>/episode_%04d/%04d.png` and, inside the same episode folder,
//! `poses2d_episode_%04d.json` with `ee_poses2d__obj`, `obj_poses2d__world` and
//! `ee_poses2d__world` (one `[x, y, yaw]` per image; every image is a contact frame).
//! Earlier touchtrack versions wrote the JSON beside the episode folder: both are read, the
//! paper's is written. Beside it, two small files of ours and the recording's own:
//! - `mean_std_img.json` (`mean_img`, `std_img`: H×W×3, 0–255): the contact-free background of
//!   the sensor, looked up in the episode folder, then the split folder, then the root;
//! - `object.json` ([`ObjectDescription`](crate::ObjectDescription)) at the root: the object's shape and size and, where the
//!   recording says, the contact class (the paper records rect edges and rect corners as two
//!   datasets).

use crate::files::{
    check_poses, invalid, io_error, pose3, read_json_hashed, write_json, write_png,
};
use crate::DatasetError;
use image::RgbImage;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use touchtrack_geometry::Pose2;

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
    /// The poses file of an episode's object and sensor poses (world frame).
    pub fn from_world(object: &[Pose2], sensor: &[Pose2]) -> PaperPoses {
        PaperPoses {
            ee_poses2d__obj: object
                .iter()
                .zip(sensor)
                .map(|(o, e)| pose3(&o.between(e)))
                .collect(),
            obj_poses2d__world: object.iter().map(pose3).collect(),
            ee_poses2d__world: sensor.iter().map(pose3).collect(),
        }
    }

    /// Images (and poses) of the episode.
    pub fn len(&self) -> usize {
        self.obj_poses2d__world.len()
    }

    /// True when the episode has no frames.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn validate(&self, path: &Path) -> Result<(), DatasetError> {
        let n = self.len();
        check_poses(path, "obj_poses2d__world", &self.obj_poses2d__world, n)?;
        check_poses(path, "ee_poses2d__world", &self.ee_poses2d__world, n)?;
        check_poses(path, "ee_poses2d__obj", &self.ee_poses2d__obj, n)
    }
}

/// The paper's loader skips episodes with fewer images than this.
pub const MIN_EPISODE_IMAGES: usize = 5;

/// One episode of the paper's layout: its images and poses.
#[derive(Clone, Debug)]
pub struct PaperEpisode {
    /// Episode index (from the folder name).
    pub index: usize,
    /// The episode folder.
    pub dir: PathBuf,
    /// Its poses JSON (inside the folder, or beside it in the older layout).
    pub poses_file: PathBuf,
    /// Image files in order.
    pub images: Vec<PathBuf>,
    /// Poses, one per image.
    pub poses: PaperPoses,
    /// Checksum of the poses JSON bytes read.
    pub poses_checksum: String,
}

/// The episodes of one split folder.
#[derive(Clone, Debug, Default)]
pub struct PaperSplit {
    /// Episodes with at least [`MIN_EPISODE_IMAGES`] images, by index.
    pub episodes: Vec<PaperEpisode>,
    /// Episodes skipped for having fewer images (as the paper's loader does).
    pub skipped: Vec<PathBuf>,
}

fn episode_file_name(index: usize) -> String {
    format!("poses2d_episode_{index:04}.json")
}

/// Writes one episode (`images[i]` with the i-th poses) as the paper's writer does:
/// `<root>/<split>/episode_%04d/%04d.png` and the poses JSON inside that folder, last.
/// Returns the poses JSON's path.
pub fn write_paper_episode(
    root: &Path,
    split: &str,
    index: usize,
    images: &[&RgbImage],
    poses: &PaperPoses,
) -> Result<PathBuf, DatasetError> {
    let dir = root.join(split).join(format!("episode_{index:04}"));
    let json = dir.join(episode_file_name(index));
    poses.validate(&json)?;
    if images.len() != poses.len() {
        return Err(invalid(
            &json,
            format!("{} images for {} poses", images.len(), poses.len()),
        ));
    }
    for (i, img) in images.iter().enumerate() {
        write_png(&dir.join(format!("{i:04}.png")), img)?;
    }
    write_json(&json, poses)?;
    Ok(json)
}

/// True when `dir` holds at least one `episode_*` folder.
pub fn has_episodes(dir: &Path) -> bool {
    episode_dirs(dir).is_ok_and(|v| !v.is_empty())
}

fn episode_dirs(dir: &Path) -> Result<Vec<(usize, PathBuf)>, DatasetError> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).map_err(io_error(dir))? {
        let e = e.map_err(io_error(dir))?;
        let name = e.file_name().to_string_lossy().into_owned();
        let Some(index) = name
            .strip_prefix("episode_")
            .and_then(|n| n.parse::<usize>().ok())
        else {
            continue;
        };
        if e.path().is_dir() {
            out.push((index, e.path()));
        }
    }
    out.sort();
    Ok(out)
}

/// Reads every episode of `<root>/<split>/` (the folders `episode_*`, as the paper's loader
/// globs them), the poses JSON inside each folder or, in the older layout, beside it; checks
/// that each poses file matches its images.
pub fn read_paper_split(root: &Path, split: &str) -> Result<PaperSplit, DatasetError> {
    let dir = root.join(split);
    let mut out = PaperSplit::default();
    for (index, ep_dir) in episode_dirs(&dir)? {
        let inside = ep_dir.join(episode_file_name(index));
        let beside = dir.join(episode_file_name(index));
        let poses_file = if inside.is_file() {
            inside
        } else if beside.is_file() {
            beside
        } else {
            return Err(invalid(
                &ep_dir,
                format!(
                    "no {} in the episode folder (nor beside it)",
                    episode_file_name(index)
                ),
            ));
        };
        let (poses, poses_checksum): (PaperPoses, String) = read_json_hashed(&poses_file)?;
        poses.validate(&poses_file)?;
        let n = poses.len();
        let images: Vec<PathBuf> = (0..n).map(|i| ep_dir.join(format!("{i:04}.png"))).collect();
        if let Some(missing) = images.iter().find(|p| !p.is_file()) {
            return Err(invalid(
                &poses_file,
                format!("image {} is missing", missing.display()),
            ));
        }
        let extra = ep_dir.join(format!("{n:04}.png"));
        if extra.is_file() {
            return Err(invalid(
                &poses_file,
                format!(
                    "has {n} poses but the folder has more images ({} exists)",
                    extra.display()
                ),
            ));
        }
        if n < MIN_EPISODE_IMAGES {
            out.skipped.push(ep_dir);
            continue;
        }
        out.episodes.push(PaperEpisode {
            index,
            dir: ep_dir,
            poses_file,
            images,
            poses,
            poses_checksum,
        });
    }
    Ok(out)
}

/// File name of the background statistics of a recording.
pub const MEAN_STD_IMG: &str = "mean_std_img.json";

/// Per-pixel-channel mean and std of a sensor's contact-free images (0–255 scale).
#[derive(Clone, Debug, PartialEq)]
pub struct MeanStdImage {
    /// Width.
    pub width: u32,
    /// Height.
    pub height: u32,
    /// Mean per pixel-channel, row-major RGB interleaved.
    pub mean: Vec<f32>,
    /// Std per pixel-channel, row-major RGB interleaved.
    pub std: Vec<f32>,
}

#[derive(Serialize, Deserialize)]
struct MeanStdFile {
    mean_img: Vec<Vec<[f32; 3]>>,
    std_img: Vec<Vec<[f32; 3]>>,
}

impl MeanStdImage {
    /// The statistics of `images` (at least two, one size).
    pub fn fit(images: &[&RgbImage]) -> Result<MeanStdImage, String> {
        let Some(first) = images.first().filter(|_| images.len() >= 2) else {
            return Err("need at least two contact-free images".into());
        };
        let (w, h) = first.dimensions();
        if images.iter().any(|i| i.dimensions() != (w, h)) {
            return Err("contact-free images differ in size".into());
        }
        let n = (w * h * 3) as usize;
        let (mut sum, mut sq) = (vec![0f64; n], vec![0f64; n]);
        for img in images {
            for (k, v) in img.as_raw().iter().enumerate() {
                let v = *v as f64;
                sum[k] += v;
                sq[k] += v * v;
            }
        }
        let m = images.len() as f64;
        Ok(MeanStdImage {
            width: w,
            height: h,
            mean: sum.iter().map(|s| (s / m) as f32).collect(),
            std: sum
                .iter()
                .zip(&sq)
                .map(|(s, q)| (q / m - (s / m).powi(2)).max(0.0).sqrt() as f32)
                .collect(),
        })
    }

    /// The per-pixel-channel median of `images` (one size), with a zero std: the fallback
    /// background of a recording that ships none.
    pub fn median(images: &[&RgbImage]) -> Result<MeanStdImage, String> {
        let Some(first) = images.first() else {
            return Err("no images".into());
        };
        let (w, h) = first.dimensions();
        if images.iter().any(|i| i.dimensions() != (w, h)) {
            return Err("images differ in size".into());
        }
        let n = (w * h * 3) as usize;
        let mut column = Vec::with_capacity(images.len());
        let mean = (0..n)
            .map(|k| {
                column.clear();
                column.extend(images.iter().map(|i| i.as_raw()[k]));
                column.sort_unstable();
                column[column.len() / 2] as f32
            })
            .collect();
        Ok(MeanStdImage {
            width: w,
            height: h,
            mean,
            std: vec![0.0; n],
        })
    }

    /// Reads a `mean_std_img.json`.
    pub fn read(path: &Path) -> Result<MeanStdImage, DatasetError> {
        Ok(MeanStdImage::read_hashed(path)?.0)
    }

    /// [`MeanStdImage::read`] and the checksum of the bytes read.
    pub fn read_hashed(path: &Path) -> Result<(MeanStdImage, String), DatasetError> {
        let (f, sum): (MeanStdFile, String) = read_json_hashed(path)?;
        Ok((MeanStdImage::from_file(path, f)?, sum))
    }

    fn from_file(path: &Path, f: MeanStdFile) -> Result<MeanStdImage, DatasetError> {
        let grid =
            |name: &str, g: &[Vec<[f32; 3]>]| -> Result<(u32, u32, Vec<f32>), DatasetError> {
                let h = g.len();
                let w = g.first().map_or(0, Vec::len);
                if h == 0 || w == 0 || h > 8192 || w > 8192 {
                    return Err(invalid(path, format!("{name} is {h}×{w}: expected H×W×3")));
                }
                if let Some(r) = g.iter().position(|row| row.len() != w) {
                    return Err(invalid(
                        path,
                        format!("{name} row {r} has {} pixels, expected {w}", g[r].len()),
                    ));
                }
                let flat: Vec<f32> = g.iter().flatten().flatten().copied().collect();
                if flat.iter().any(|v| !v.is_finite() || *v < 0.0) {
                    return Err(invalid(
                        path,
                        format!("{name} holds a value that is not finite and ≥ 0"),
                    ));
                }
                Ok((w as u32, h as u32, flat))
            };
        let (w, h, mean) = grid("mean_img", &f.mean_img)?;
        let (sw, sh, std) = grid("std_img", &f.std_img)?;
        if (sw, sh) != (w, h) {
            return Err(invalid(
                path,
                format!("mean_img is {h}×{w} but std_img is {sh}×{sw}"),
            ));
        }
        Ok(MeanStdImage {
            width: w,
            height: h,
            mean,
            std,
        })
    }

    /// Writes a `mean_std_img.json` (atomically).
    pub fn write(&self, path: &Path) -> Result<(), DatasetError> {
        let rows = |v: &[f32]| -> Vec<Vec<[f32; 3]>> {
            v.chunks(3 * self.width as usize)
                .map(|row| row.chunks(3).map(|p| [p[0], p[1], p[2]]).collect())
                .collect()
        };
        write_json(
            path,
            &MeanStdFile {
                mean_img: rows(&self.mean),
                std_img: rows(&self.std),
            },
        )
    }

    /// The `mean_std_img.json` that covers `episode_dir`: in it, beside it, or at `root`.
    pub fn find(episode_dir: &Path, root: &Path) -> Option<PathBuf> {
        let mut dirs = vec![episode_dir.to_path_buf()];
        dirs.extend(episode_dir.parent().map(Path::to_path_buf));
        dirs.push(root.to_path_buf());
        dirs.into_iter()
            .map(|d| d.join(MEAN_STD_IMG))
            .find(|p| p.is_file())
    }
}

/// The image rate of the paper's recordings (Hz).
pub const PAPER_RATE_HZ: f64 = 30.0;
