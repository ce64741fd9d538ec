//! `touchtrack import-gel`: gel recordings in ROS 1 bags or MCAP files (a tactile image topic,
//! the sensor's pose, the object's motion capture, optionally a contact flag) → a dataset in
//! our seq layout, one sequence per recording, that `train`, `eval` and `track` read with the
//! same split, provenance and overlap rules as every other dataset.
//!
//! Per recording: the images are streamed to PNG files as they are read (memory bounded by one
//! image), put in stamp order, and the poses interpolated at their stamps; frames outside the
//! pose streams are left out (said). Contact comes from the recorded flag, else from the same
//! image detector the tracker uses (fitted on the recording's first 2 s, which must be
//! contact-free), episodes are its contact runs and the contact class comes from the geometry
//! (the surface point nearest the sensor) unless `--contact-class` says.

use crate::commands::dataset::{shape_of, ShapeName};
use crate::commands::write_dir;
use anyhow::{bail, Context, Result};
use clap::Args;
use image::RgbImage;
use serde::Serialize;
use std::path::{Path, PathBuf};
use touchtrack_data::{
    write_png, write_seq_record, ContactClass, Manifest, SeqRecord, StampedPose, SEQ_FORMAT,
};
use touchtrack_geometry::{Pose2, Shape, Vector2};
use touchtrack_ros::gel::{read_gel_recording, GelTopics, TactileImage};

/// Arguments of `touchtrack import-gel`.
#[derive(Args, Debug)]
pub struct ImportGelArgs {
    /// Recordings (`.bag` ROS 1 bags, else MCAP), one sequence each, in this order (the split
    /// rule divides them in file order).
    #[arg(required = true)]
    pub recordings: Vec<PathBuf>,
    /// `image=/topic,sensor=/topic,object=/topic[,contact=/topic]`: the tactile images
    /// (`sensor_msgs/Image` or `CompressedImage` PNG), the sensor's and the object's poses
    /// (`PoseStamped`, `TransformStamped`, `PoseWithCovarianceStamped`, or `tf:FRAME` for a
    /// frame on /tf) and a `std_msgs/Bool` contact flag.
    #[arg(long)]
    pub topics: String,
    /// The object.
    #[arg(long, value_enum)]
    pub shape: ShapeName,
    /// Its size in metres: disc RADIUS, rect WIDTHxHEIGHT, ellip XxY (full axes).
    #[arg(long)]
    pub size: String,
    /// The contact class of every image (default: from the geometry, frame by frame).
    #[arg(long, value_parser = ["disc", "rect-edges", "rect-corners", "ellip"])]
    pub contact_class: Option<String>,
    /// Stated noise (std) of the sensor poses, `XY,THETA` (m, rad): the kinematic prior's σ.
    #[arg(long, value_delimiter = ',', value_name = "XY,THETA", default_values_t = [1e-5, 1e-5])]
    pub sensor_noise: Vec<f64>,
    /// Without a contact topic: the image detector's threshold (fraction of pixel-channels more
    /// than 4σ from the contact-free background).
    #[arg(long, default_value_t = 0.01)]
    pub contact_threshold: f64,
    /// Output dataset folder (built whole, moved into place at the end).
    #[arg(long)]
    pub out: PathBuf,
    /// Replace an existing output folder.
    #[arg(long)]
    pub force: bool,
    /// Print one JSON object at the end.
    #[arg(long)]
    pub json: bool,
}

/// What one recording became.
#[derive(Clone, Debug, Serialize)]
pub struct ImportedRecording {
    /// The recording.
    pub file: PathBuf,
    /// Its sequence in the dataset.
    pub sequence: PathBuf,
    /// Frames kept.
    pub frames: usize,
    /// Frames in contact.
    pub contact_frames: usize,
    /// Contact episodes.
    pub episodes: usize,
    /// The image rate (Hz, median over the kept frames).
    pub rate_hz: f64,
    /// Where contact came from.
    pub contact_source: &'static str,
    /// What reading assumed or left out.
    pub notes: Vec<String>,
}

/// Runs `import-gel`.
pub fn run(args: &ImportGelArgs) -> Result<()> {
    let imported = import(args)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&imported)?);
        return Ok(());
    }
    for r in &imported {
        println!(
            "{} → {}: {} frames at {:.1} Hz, {} in contact ({}), {} episodes",
            r.file.display(),
            r.sequence.display(),
            r.frames,
            r.rate_hz,
            r.contact_frames,
            r.contact_source,
            r.episodes
        );
        for n in &r.notes {
            println!("  note: {n}");
        }
    }
    println!("dataset → {}", args.out.display());
    Ok(())
}

/// Imports every recording of `args` into `args.out`; what each became.
pub fn import(args: &ImportGelArgs) -> Result<Vec<ImportedRecording>> {
    let topics = GelTopics::parse(&args.topics).map_err(anyhow::Error::msg)?;
    let shape = shape_of(args.shape, &args.size)?;
    let class = args.contact_class.as_deref().and_then(ContactClass::parse);
    if let Some(c) = class.filter(|c| !c.fits(&shape)) {
        bail!("--contact-class {} cannot occur on this shape", c.name());
    }
    let noise = match args.sensor_noise.as_slice() {
        [xy, th] if xy.is_finite() && th.is_finite() && *xy > 0.0 && *th > 0.0 => [*xy, *th],
        _ => bail!("--sensor-noise takes two positive numbers XY,THETA"),
    };
    let inputs: Vec<&Path> = args.recordings.iter().map(PathBuf::as_path).collect();
    let overwrite = crate::commands::prepare_output(&args.out, args.force, &inputs)?;
    let opts = Options {
        topics: &topics,
        shape,
        class,
        noise,
        threshold: args.contact_threshold,
    };
    let mut imported = Vec::new();
    write_dir(&args.out, overwrite, |dir| {
        let root = dir.join(shape_folder(&shape));
        let mut listed = Vec::new();
        for (k, file) in args.recordings.iter().enumerate() {
            let (json, r) = import_one(file, &root, k, &opts)
                .with_context(|| format!("importing {}", file.display()))?;
            listed.push((json.clone(), r.frames));
            imported.push(ImportedRecording {
                sequence: json.strip_prefix(dir).unwrap_or(&json).to_path_buf(),
                ..r
            });
        }
        let mut info = serde_json::Map::new();
        info.insert("generator".into(), "touchtrack import-gel".into());
        info.insert("world".into(), "real (recorded)".into());
        let files: Vec<String> = args
            .recordings
            .iter()
            .map(|p| p.display().to_string())
            .collect();
        info.insert("recordings".into(), files.into());
        Manifest::new(dir, &listed, info).write(dir)?;
        Ok(())
    })?;
    Ok(imported)
}

fn shape_folder(shape: &Shape) -> &'static str {
    match shape {
        Shape::Disc { .. } => "disc",
        Shape::Rect { .. } => "rect",
        Shape::Ellip { .. } => "ellip",
    }
}

/// What every recording is imported with.
struct Options<'a> {
    topics: &'a GelTopics,
    shape: Shape,
    class: Option<ContactClass>,
    noise: [f64; 2],
    threshold: f64,
}

/// Imports recording `file` as sequence `index` under `root`.
fn import_one(
    file: &Path,
    root: &Path,
    index: usize,
    opts: &Options,
) -> Result<(PathBuf, ImportedRecording)> {
    // 1. The images, to PNG files in arrival order, each with its stamp.
    let frames_dir = root.join("seq").join(format!("seq_{index:04}"));
    let (stamps, size, streams) = read_images(file, &frames_dir, opts.topics)?;
    let mut notes = streams.notes.clone();
    // 2. Stamp order; frames the pose streams do not cover are left out.
    let frames = kept_frames(&stamps, &streams.sensor, &streams.object, &mut notes);
    if frames.len() < 2 {
        bail!(
            "{} of {} images fall within the pose streams' time span",
            frames.len(),
            stamps.len()
        );
    }
    place_frames(&frames_dir, &frames, stamps.len())?;
    let times: Vec<f64> = frames.iter().map(|&i| stamps[i]).collect();
    let sensor: Vec<Pose2> = times
        .iter()
        .map(|&t| interpolate(&streams.sensor, t))
        .collect();
    let object: Vec<Pose2> = times
        .iter()
        .map(|&t| interpolate(&streams.object, t))
        .collect();
    // 3. Contact, episodes and classes.
    let (contact, source) = match &streams.contact {
        Some(flags) => (
            times.iter().map(|&t| flag_at(flags, t)).collect(),
            "recorded",
        ),
        None => (
            detect_contact(&frames_dir, &times, opts.threshold)?,
            "image detector",
        ),
    };
    let episode = episodes(&contact);
    let class: Vec<Option<ContactClass>> = (0..times.len())
        .map(|i| contact[i].then(|| class_at(opts, &object[i], &sensor[i])))
        .collect();
    // 4. The record.
    let rate_hz = median_rate(&times);
    let record = SeqRecord {
        contact_flag: contact.iter().map(|&c| c as u8).collect(),
        contact_episode: episode.clone(),
        class_label: class,
        ..seq_record(opts, file, rate_hz, size, &object, &sensor)
    };
    let json = write_seq_record(root, index, &record)?;
    let report = ImportedRecording {
        file: file.to_path_buf(),
        sequence: json.clone(),
        frames: times.len(),
        contact_frames: contact.iter().filter(|c| **c).count(),
        episodes: episode
            .iter()
            .filter(|&&e| e >= 0)
            .max()
            .map_or(0, |&e| e as usize + 1),
        rate_hz,
        contact_source: source,
        notes,
    };
    Ok((json, report))
}

/// Streams the recording's images to PNG files in arrival order; their stamps, their size and
/// the pose streams.
fn read_images(
    file: &Path,
    frames_dir: &Path,
    topics: &GelTopics,
) -> Result<(Vec<f64>, (u32, u32), touchtrack_ros::gel::GelStreams)> {
    std::fs::create_dir_all(frames_dir)?;
    let mut stamps: Vec<f64> = Vec::new();
    let mut size: Option<(u32, u32)> = None;
    let mut each = |t: f64, img: TactileImage| -> Result<(), String> {
        let rgb = to_rgb(&img).map_err(|e| format!("image {}: {e}", stamps.len()))?;
        match size {
            None => size = Some(rgb.dimensions()),
            Some(s) if s != rgb.dimensions() => {
                return Err(format!(
                    "image {} is {}×{}, the first was {}×{}",
                    stamps.len(),
                    rgb.width(),
                    rgb.height(),
                    s.0,
                    s.1
                ))
            }
            Some(_) => {}
        }
        write_png(&arrival_path(frames_dir, stamps.len()), &rgb).map_err(|e| e.to_string())?;
        stamps.push(t);
        Ok(())
    };
    let streams = read_gel_recording(file, topics, &mut each)?;
    Ok((stamps, size.unwrap_or((0, 0)), streams))
}

/// A sequence record of the frames' poses, every contact field empty.
fn seq_record(
    opts: &Options,
    file: &Path,
    rate_hz: f64,
    (w, h): (u32, u32),
    object: &[Pose2],
    sensor: &[Pose2],
) -> SeqRecord {
    let pose3 = |p: &Pose2| [p.x, p.y, p.theta];
    let n = object.len();
    SeqRecord {
        format: SEQ_FORMAT.into(),
        shape: opts.shape,
        mu: 0.0,
        limit_surface_c: 0.0,
        speed: 0.0,
        rate_hz,
        image_size: [w, h],
        ee_noise: opts.noise,
        seed: 0,
        obj_poses2d__world: object.iter().map(pose3).collect(),
        ee_poses2d__world: sensor.iter().map(pose3).collect(),
        ee_poses2d__world_measured: sensor.iter().map(pose3).collect(),
        contact_flag: vec![0; n],
        contact_episode: vec![-1; n],
        class_label: vec![None; n],
        contact_point__world: vec![None; n],
        gel_u: vec![None; n],
        world: Some(serde_json::json!({
            "recorded": file.display().to_string(),
            "note": "imported: mu, limit_surface_c, speed and seed are not known (0)",
        })),
    }
}

fn arrival_path(dir: &Path, k: usize) -> PathBuf {
    dir.join(format!("arrival_{k:06}.png"))
}

/// The arrival indices of the frames kept, in stamp order: those within both pose streams.
fn kept_frames(
    stamps: &[f64],
    sensor: &[StampedPose],
    object: &[StampedPose],
    notes: &mut Vec<String>,
) -> Vec<usize> {
    let span = |s: &[StampedPose]| {
        (
            s.first().map_or(f64::INFINITY, |p| p.0),
            s.last().map_or(f64::NEG_INFINITY, |p| p.0),
        )
    };
    let (a0, a1) = span(sensor);
    let (b0, b1) = span(object);
    let (lo, hi) = (a0.max(b0), a1.min(b1));
    let mut order: Vec<usize> = (0..stamps.len()).collect();
    order.sort_by(|&i, &j| stamps[i].total_cmp(&stamps[j]).then(i.cmp(&j)));
    let kept: Vec<usize> = order
        .into_iter()
        .filter(|&i| stamps[i] >= lo && stamps[i] <= hi)
        .collect();
    if kept.len() < stamps.len() {
        notes.push(format!(
            "{} of {} images lie outside the pose streams' common time span and are left out",
            stamps.len() - kept.len(),
            stamps.len()
        ));
    }
    kept
}

/// Renames the kept arrival files to the seq layout's `%04d.png` (stamp order) and deletes
/// the others.
fn place_frames(dir: &Path, kept: &[usize], arrived: usize) -> Result<()> {
    let mut keep = vec![false; arrived];
    for (i, &k) in kept.iter().enumerate() {
        keep[k] = true;
        std::fs::rename(arrival_path(dir, k), dir.join(format!("{i:04}.png")))?;
    }
    for (k, _) in keep.iter().enumerate().filter(|(_, kept)| !**kept) {
        std::fs::remove_file(arrival_path(dir, k))?;
    }
    Ok(())
}

fn interpolate(stream: &[StampedPose], t: f64) -> Pose2 {
    touchtrack_data::pose_at(stream, t).unwrap_or_else(Pose2::identity)
}

/// The flag nearest in time to `t` (stamps of one instant written by two streams may differ
/// in their last bit).
fn flag_at(flags: &[(f64, bool)], t: f64) -> bool {
    let k = flags.partition_point(|f| f.0 <= t);
    let before = k.checked_sub(1).map(|i| flags[i]);
    match (before, flags.get(k)) {
        (Some(a), Some(b)) => match (t - a.0) <= (b.0 - t) {
            true => a.1,
            false => b.1,
        },
        (Some(a), None) => a.1,
        (None, Some(b)) => b.1,
        (None, None) => false,
    }
}

/// Contact from the images: the detector fitted on the first 2 s (contact-free).
fn detect_contact(dir: &Path, times: &[f64], threshold: f64) -> Result<Vec<bool>> {
    let read = |i: usize| touchtrack_data::read_png(&dir.join(format!("{i:04}.png")));
    let calm = times.partition_point(|&t| t < times[0] + 2.0).max(2);
    let background: Vec<RgbImage> = (0..calm.min(times.len()))
        .map(read)
        .collect::<Result<_, _>>()?;
    let refs: Vec<&RgbImage> = background.iter().collect();
    let detector = touchtrack_learn::contact::ContactDetector::fit(&refs, threshold)?;
    (0..times.len())
        .map(|i| Ok(detector.is_contact(&read(i)?)))
        .collect()
}

/// Episode ids of the contact runs (−1 out of contact).
fn episodes(contact: &[bool]) -> Vec<i64> {
    let mut next = 0i64;
    let mut out = Vec::with_capacity(contact.len());
    for (i, &c) in contact.iter().enumerate() {
        if c && i > 0 && !contact[i - 1] {
            next += 1;
        }
        out.push(if c { next } else { -1 });
    }
    // Ids from 0: the first run is 0 whether or not the recording starts in contact.
    let first = out.iter().copied().find(|&e| e >= 0).unwrap_or(0);
    out.iter()
        .map(|&e| if e >= 0 { e - first } else { -1 })
        .collect()
}

/// The contact class at one frame: the flag's, or the corner-zone rule on the surface point
/// nearest the sensor.
fn class_at(opts: &Options, object: &Pose2, sensor: &Pose2) -> ContactClass {
    opts.class.unwrap_or_else(|| {
        let rel = object.inverse().compose(sensor);
        let q = Vector2::new(rel.x, rel.y);
        let (d, g) = opts.shape.sdf_with_gradient(&q);
        ContactClass::of_contact(&opts.shape, &(q - g * d))
    })
}

fn median_rate(times: &[f64]) -> f64 {
    let mut dt: Vec<f64> = times
        .windows(2)
        .map(|w| w[1] - w[0])
        .filter(|d| *d > 0.0)
        .collect();
    dt.sort_by(f64::total_cmp);
    match dt.get(dt.len() / 2) {
        Some(d) => 1.0 / d,
        None => 30.0,
    }
}

/// An image message as RGB.
fn to_rgb(img: &TactileImage) -> Result<RgbImage, String> {
    match img {
        TactileImage::Compressed { format, data } => {
            let is_png = data.starts_with(b"\x89PNG");
            if !is_png {
                return Err(format!(
                    "a {format:?} compressed image: only PNG is read (lossy JPEG would corrupt \
                     the gel's contrast; record PNG or raw images)"
                ));
            }
            touchtrack_data::decode_png(Path::new("(message)"), data).map_err(|e| e.to_string())
        }
        TactileImage::Raw {
            width,
            height,
            encoding,
            step,
            data,
        } => raw_to_rgb(*width, *height, encoding, *step, data),
    }
}

fn raw_to_rgb(w: u32, h: u32, encoding: &str, step: u32, data: &[u8]) -> Result<RgbImage, String> {
    let (channels, order): (usize, [usize; 3]) = match encoding {
        "rgb8" | "8UC3" => (3, [0, 1, 2]),
        "bgr8" => (3, [2, 1, 0]),
        "rgba8" | "8UC4" => (4, [0, 1, 2]),
        "bgra8" => (4, [2, 1, 0]),
        "mono8" | "8UC1" => (1, [0, 0, 0]),
        other => {
            return Err(format!(
                "encoding {other:?} is not read (rgb8, bgr8, rgba8, bgra8, mono8)"
            ))
        }
    };
    let row = w as usize * channels;
    if (step as usize) < row || data.len() < step as usize * h as usize {
        return Err(format!(
            "{w}×{h} {encoding} needs {} bytes with step {step}, the message has {}",
            step as usize * h as usize,
            data.len()
        ));
    }
    Ok(RgbImage::from_fn(w, h, |x, y| {
        let at = y as usize * step as usize + x as usize * channels;
        image::Rgb(order.map(|c| data[at + c]))
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn episodes_are_the_contact_runs_from_zero() {
        let c = [true, true, false, false, true, false, true, true];
        assert_eq!(episodes(&c), vec![0, 0, -1, -1, 1, -1, 2, 2]);
        let c = [false, true, true, false, true];
        assert_eq!(episodes(&c), vec![-1, 0, 0, -1, 1]);
        assert_eq!(episodes(&[false, false]), vec![-1, -1]);
    }

    #[test]
    fn raw_images_of_every_byte_order_read_as_rgb() {
        let bgr = [3u8, 2, 1, 6, 5, 4, 0, 0];
        let img = raw_to_rgb(2, 1, "bgr8", 8, &bgr).expect("bgr8 with row padding");
        assert_eq!(img.get_pixel(0, 0).0, [1, 2, 3]);
        assert_eq!(img.get_pixel(1, 0).0, [4, 5, 6]);
        let mono = raw_to_rgb(1, 1, "mono8", 1, &[9]).expect("mono8");
        assert_eq!(mono.get_pixel(0, 0).0, [9, 9, 9]);
        assert!(raw_to_rgb(2, 2, "rgb8", 6, &[0; 6])
            .unwrap_err()
            .contains("needs 12"));
        assert!(raw_to_rgb(1, 1, "yuv422", 2, &[0; 2])
            .unwrap_err()
            .contains("not read"));
        let jpeg = TactileImage::Compressed {
            format: "jpeg".into(),
            data: vec![0xFF, 0xD8],
        };
        assert!(to_rgb(&jpeg).unwrap_err().contains("only PNG"));
    }

    #[test]
    fn a_frame_takes_the_nearest_flag() {
        let f = [(1.0, false), (2.0, true), (3.0, false)];
        assert!(!flag_at(&f, 0.5));
        assert!(!flag_at(&f, 1.4));
        assert!(flag_at(&f, 1.6) && flag_at(&f, 2.0 - 1e-12) && flag_at(&f, 2.4));
        assert!(!flag_at(&f, 2.6) && !flag_at(&f, 3.5));
    }
}
