//! Our `seq` layout: whole sequences, `<root>/seq/seq_%04d/%04d.png` for every frame (contact
//! or not) and `<root>/seq/seq_%04d.json` ([`SeqRecord`]): object pose truth, true and measured
//! sensor poses, contact flag, episode id (−1 out of contact), class label, contact point, gel
//! coordinate, shape and physics. The JSON is written last, so a sequence without it is
//! incomplete and is not listed.

use crate::files::{
    check_poses, invalid, io_error, read_json_hashed, read_png, write_json, write_png,
};
use crate::{ContactClass, DatasetError};
use image::RgbImage;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use touchtrack_geometry::Shape;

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
    /// The world the simulator pushed in, every sampled value (absent: the ideal world, the
    /// estimator's own model). No estimator reads it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub world: Option<serde_json::Value>,
}

impl SeqRecord {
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
    /// Checksum of the JSON bytes read (see [`crate::manifest::DatasetChecksums`]).
    pub checksum: String,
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

/// Writes a sequence as `<root>/seq/seq_<index>/%04d.png` (one image per frame) and, last,
/// `<root>/seq/seq_<index>.json`; returns the JSON's path.
pub fn write_seq(
    root: &Path,
    index: usize,
    record: &SeqRecord,
    images: &[&RgbImage],
) -> Result<PathBuf, DatasetError> {
    let json = root.join("seq").join(format!("seq_{index:04}.json"));
    record.validate(&json)?;
    if images.len() != record.len() {
        return Err(invalid(
            &json,
            format!("{} images for {} frames", images.len(), record.len()),
        ));
    }
    let dir = root.join("seq").join(format!("seq_{index:04}"));
    for (i, img) in images.iter().enumerate() {
        write_png(&dir.join(format!("{i:04}.png")), img)?;
    }
    write_json(&json, record)?;
    Ok(json)
}

/// Writes sequence `index`'s record under `root` (atomically) for a caller that wrote its
/// frames itself (`seq/seq_%04d/%04d.png`, one per frame), after checking them all there.
pub fn write_seq_record(
    root: &Path,
    index: usize,
    record: &SeqRecord,
) -> Result<PathBuf, DatasetError> {
    let json = root.join("seq").join(format!("seq_{index:04}.json"));
    record.validate(&json)?;
    let dir = root.join("seq").join(format!("seq_{index:04}"));
    if let Some(i) = (0..record.len()).find(|i| !dir.join(format!("{i:04}.png")).is_file()) {
        return Err(invalid(
            &json,
            format!("frame {i} has no image in {}", dir.display()),
        ));
    }
    write_json(&json, record)?;
    Ok(json)
}

/// Reads one sequence JSON and checks that every frame image exists.
pub fn read_seq(json: &Path) -> Result<SeqOnDisk, DatasetError> {
    let (record, checksum): (SeqRecord, String) = read_json_hashed(json)?;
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
        checksum,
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
        let rd = std::fs::read_dir(&d).map_err(io_error(&d))?;
        for e in rd {
            let e = e.map_err(io_error(&d))?;
            let p = e.path();
            // The type as listed: an entry that vanishes mid-walk (the dataset swapped by a
            // `--force` run) then fails its own listing, instead of reading as "no sequences"
            // and letting the layout be guessed wrong. Links are followed.
            let ft = e.file_type().map_err(io_error(&p))?;
            let is_dir = ft.is_dir() || (ft.is_symlink() && p.is_dir());
            if is_dir {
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

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A valid 3-frame record: contact at the last two frames, one episode.
    pub(crate) fn record() -> SeqRecord {
        let p = [0.0, 0.0, 0.0];
        SeqRecord {
            format: SEQ_FORMAT.into(),
            shape: Shape::PAPER_DISC,
            mu: 0.3,
            limit_surface_c: 0.06,
            speed: 0.02,
            rate_hz: 30.0,
            image_size: [4, 3],
            ee_noise: [1e-4, 1e-3],
            seed: 7,
            obj_poses2d__world: vec![p; 3],
            ee_poses2d__world: vec![[-0.1, 0.0, 0.0]; 3],
            ee_poses2d__world_measured: vec![[-0.1, 0.0, 0.0]; 3],
            contact_flag: vec![0, 1, 1],
            contact_episode: vec![-1, 0, 0],
            class_label: vec![None, Some(ContactClass::Disc), Some(ContactClass::Disc)],
            contact_point__world: vec![None, Some([-0.088, 0.0]), Some([-0.088, 0.0])],
            gel_u: vec![None, Some(0.0), Some(0.001)],
            world: None,
        }
    }

    fn image() -> RgbImage {
        RgbImage::from_pixel(4, 3, image::Rgb([10, 20, 30]))
    }

    #[test]
    fn a_sequence_round_trips_through_its_json_and_frame_folder() {
        let dir = tempfile::tempdir().unwrap();
        let r = record();
        let img = image();
        let json = write_seq(dir.path(), 2, &r, &[&img, &img, &img]).unwrap();
        assert_eq!(json, dir.path().join("seq/seq_0002.json"));
        let back = read_seq(&json).unwrap();
        assert_eq!(back.record, r);
        assert_eq!(back.image(1).unwrap(), img);
        assert_eq!(back.checksum.len(), 16);
        assert_eq!(find_seq_files(dir.path()).unwrap(), vec![json]);
    }

    #[test]
    fn inconsistent_records_are_refused_naming_the_field() {
        let path = Path::new("seq_0000.json");
        type Spoil = fn(&mut SeqRecord);
        let cases: [(&str, Spoil); 7] = [
            ("format", |r| r.format = "other".into()),
            ("no frames", |r| {
                r.obj_poses2d__world.clear();
            }),
            ("gel_u has 2 entries", |r| {
                r.gel_u.pop();
            }),
            ("contact_flag[1] is 2", |r| r.contact_flag[1] = 2),
            ("frame 0: contact_flag and contact_episode", |r| {
                r.contact_episode[0] = 0
            }),
            ("rate_hz", |r| r.rate_hz = f64::NAN),
            ("image_size", |r| r.image_size = [0, 3]),
        ];
        for (needle, spoil) in cases {
            let mut r = record();
            spoil(&mut r);
            let e = r.validate(path).unwrap_err().to_string();
            assert!(
                e.contains(needle) && e.contains("seq_0000.json"),
                "{needle}: {e}"
            );
        }
        assert!(record().validate(path).is_ok());
    }

    #[test]
    fn a_missing_frame_image_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let img = image();
        let json = write_seq(dir.path(), 0, &record(), &[&img, &img, &img]).unwrap();
        std::fs::remove_file(dir.path().join("seq/seq_0000/0001.png")).unwrap();
        let e = read_seq(&json).unwrap_err().to_string();
        assert!(e.contains("0001.png") && e.contains("missing"), "{e}");
        // And writing refuses images that do not match the frames.
        let e = write_seq(dir.path(), 1, &record(), &[&img]).unwrap_err();
        assert!(e.to_string().contains("1 images for 3 frames"), "{e}");
    }
}
