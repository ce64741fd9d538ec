//! `touchtrack inspect`: dataset summary, contact sheet and trajectory plots.

use crate::commands::plots::outline;
use anyhow::Result;
use clap::Args;
use image::{Rgb, RgbImage};
use serde_json::json;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use touchtrack_data::{read_seq_dataset_checked, write_png, DatasetChecksums, SeqOnDisk};
use touchtrack_geometry::Pose2;

/// Arguments of `touchtrack inspect`.
#[derive(Args, Debug)]
pub struct InspectArgs {
    /// Dataset folder (as written by `touchtrack simulate`).
    pub dir: PathBuf,
    /// Folder for the PNGs (default: DIR-inspect, beside the dataset).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Replace an existing output folder.
    #[arg(long)]
    pub force: bool,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

/// `DIR-inspect` beside the dataset folder `dir`.
fn default_out(dir: &Path) -> PathBuf {
    let name = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "dataset".into());
    dir.with_file_name(format!("{name}-inspect"))
}

/// Runs `inspect`.
pub fn run(args: &InspectArgs) -> Result<()> {
    let out_dir = args.out.clone().unwrap_or_else(|| default_out(&args.dir));
    let overwrite = crate::commands::prepare_output(&out_dir, args.force, &[&args.dir])?;
    let (seqs, checksums) = read_seq_dataset_checked(&args.dir)?;
    check_frames(&args.dir, &seqs, checksums.as_deref())?;
    let mut frames = 0usize;
    let mut contact = 0usize;
    let mut episodes_hist: BTreeMap<usize, usize> = BTreeMap::new();
    let mut class_hist: BTreeMap<String, usize> = BTreeMap::new();
    let mut shape_hist: BTreeMap<String, usize> = BTreeMap::new();
    for s in &seqs {
        let r = &s.record;
        frames += r.len();
        contact += r.contact_flag.iter().filter(|&&c| c == 1).count();
        let mut eps: Vec<i64> = r
            .contact_episode
            .iter()
            .copied()
            .filter(|&e| e >= 0)
            .collect();
        eps.sort_unstable();
        eps.dedup();
        *episodes_hist.entry(eps.len()).or_default() += 1;
        for c in r.class_label.iter().flatten() {
            *class_hist.entry(c.name().to_string()).or_default() += 1;
        }
        *shape_hist
            .entry(r.shape.kind().name().to_string())
            .or_default() += 1;
    }
    let sheet = out_dir.join("contact_sheet.png");
    let traj = out_dir.join("trajectories.png");
    crate::commands::write_dir(&out_dir, overwrite, |tmp| {
        write_png(&tmp.join("contact_sheet.png"), &contact_sheet(&seqs)?)?;
        write_png(&tmp.join("trajectories.png"), &trajectory_plot(&seqs))?;
        Ok(())
    })?;
    let fraction = contact as f64 / frames.max(1) as f64;
    if args.json {
        let doc = json!({
            "dir": args.dir.display().to_string(),
            "sequences": seqs.len(), "frames": frames, "contact_frames": contact,
            "contact_fraction": fraction,
            "episodes_per_sequence": episodes_hist.iter().map(|(k, v)| (k.to_string(), *v)).collect::<BTreeMap<_, _>>(),
            "class_histogram": class_hist, "shapes": shape_hist,
            "contact_sheet": sheet.display().to_string(), "trajectory_plot": traj.display().to_string(),
        });
        println!("{}", serde_json::to_string_pretty(&doc)?);
    } else {
        println!("dataset        {}", args.dir.display());
        println!(
            "sequences      {} ({})",
            seqs.len(),
            shape_hist
                .iter()
                .map(|(k, v)| format!("{k} {v}"))
                .collect::<Vec<_>>()
                .join(", ")
        );
        println!(
            "frames         {frames} ({contact} in contact, {:.1}%)",
            100.0 * fraction
        );
        println!(
            "episodes/seq   {}",
            episodes_hist
                .iter()
                .map(|(k, v)| format!("{k}: {v} sequences"))
                .collect::<Vec<_>>()
                .join(", ")
        );
        println!(
            "classes        {}",
            class_hist
                .iter()
                .map(|(k, v)| format!("{k} {v}"))
                .collect::<Vec<_>>()
                .join(", ")
        );
        println!("wrote          {} and {}", sheet.display(), traj.display());
    }
    Ok(())
}

/// Every frame image must lie inside the dataset (a link to a file elsewhere is refused),
/// match the manifest's checksum and decode as a PNG of the recorded size: a healthy dataset
/// is one that every reader can read whole.
fn check_frames(
    dir: &Path,
    seqs: &[SeqOnDisk],
    checksums: Option<&DatasetChecksums>,
) -> Result<()> {
    let root = touchtrack_data::manifest::find_manifest_root(dir)
        .unwrap_or_else(|| dir.to_path_buf())
        .canonicalize()?;
    for s in seqs {
        for i in 0..s.record.len() {
            let p = s.image_path(i);
            let real = p
                .canonicalize()
                .map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?;
            if !real.starts_with(&root) {
                anyhow::bail!(
                    "{}: leads to {}, outside the dataset {} (a link to another file)",
                    p.display(),
                    real.display(),
                    root.display()
                );
            }
            let bytes = touchtrack_data::read_png_bytes(&p)?;
            if let Some(c) = checksums {
                c.verify(&p, &touchtrack_data::checksum(&bytes))?;
            }
            let img = touchtrack_data::decode_png(&p, &bytes)?;
            let [w, h] = s.record.image_size;
            if img.dimensions() != (w, h) {
                anyhow::bail!(
                    "{}: is {}×{}, the sequence says {w}×{h}",
                    p.display(),
                    img.width(),
                    img.height()
                );
            }
        }
    }
    Ok(())
}

/// Up to 48 contact images, sampled evenly, tiled 8 per row.
fn contact_sheet(seqs: &[SeqOnDisk]) -> Result<RgbImage> {
    let mut picks: Vec<(usize, usize)> = Vec::new();
    for (si, s) in seqs.iter().enumerate() {
        let idx: Vec<usize> = (0..s.record.len())
            .filter(|&i| s.record.contact_flag[i] == 1)
            .collect();
        let per = (48 / seqs.len()).clamp(1, 8);
        for j in 0..per.min(idx.len()) {
            picks.push((si, idx[j * idx.len() / per.min(idx.len())]));
        }
    }
    picks.truncate(48);
    let [w, h] = seqs[0].record.image_size;
    let cols = 8u32;
    let rows = (picks.len() as u32).div_ceil(cols).max(1);
    let pad = 2;
    let mut sheet = RgbImage::from_pixel(
        cols * (w + pad) + pad,
        rows * (h + pad) + pad,
        Rgb([30, 30, 30]),
    );
    for (n, (si, fi)) in picks.iter().enumerate() {
        let img = seqs[*si].image(*fi)?;
        let (x0, y0) = (
            pad + (n as u32 % cols) * (w + pad),
            pad + (n as u32 / cols) * (h + pad),
        );
        for (x, y, p) in img.enumerate_pixels() {
            if x < w && y < h {
                sheet.put_pixel(x0 + x, y0 + y, *p);
            }
        }
    }
    Ok(sheet)
}

fn draw_line(img: &mut RgbImage, a: (f64, f64), b: (f64, f64), color: Rgb<u8>) {
    let n = ((b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil() as usize).max(1);
    for i in 0..=n {
        let t = i as f64 / n as f64;
        let (x, y) = (a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t);
        if x >= 0.0 && y >= 0.0 && (x as u32) < img.width() && (y as u32) < img.height() {
            img.put_pixel(x as u32, y as u32, color);
        }
    }
}

/// One panel per sequence (up to 6): object outline every 30 frames (grey→blue over time),
/// object centre path (blue), sensor path (red, bright in contact).
fn trajectory_plot(seqs: &[SeqOnDisk]) -> RgbImage {
    let panel = 320u32;
    let shown: Vec<&SeqOnDisk> = seqs.iter().take(6).collect();
    let cols = shown.len().min(3) as u32;
    let rows = (shown.len() as u32).div_ceil(3);
    let mut img = RgbImage::from_pixel(cols * panel, rows * panel, Rgb([255, 255, 255]));
    for (n, s) in shown.iter().enumerate() {
        let r = &s.record;
        let (ox, oy) = ((n as u32 % 3) * panel, (n as u32 / 3) * panel);
        let pts: Vec<[f64; 3]> = r
            .obj_poses2d__world
            .iter()
            .chain(&r.ee_poses2d__world)
            .copied()
            .collect();
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for p in &pts {
            for i in 0..2 {
                lo[i] = lo[i].min(p[i]);
                hi[i] = hi[i].max(p[i]);
            }
        }
        let ext = r.shape.half_extents().norm();
        let span = (hi[0] - lo[0]).max(hi[1] - lo[1]) + 2.0 * ext + 0.02;
        let (cx, cy) = (0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]));
        let scale = (panel as f64 - 10.0) / span;
        let to_px = |x: f64, y: f64| {
            (
                ox as f64 + panel as f64 / 2.0 + (x - cx) * scale,
                oy as f64 + panel as f64 / 2.0 - (y - cy) * scale,
            )
        };
        let ol = outline(&r.shape);
        let total = r.len().max(1);
        for f in (0..r.len()).step_by(30) {
            let p = r.obj_poses2d__world[f];
            let pose = Pose2::new(p[0], p[1], p[2]);
            let t = f as f64 / total as f64;
            let color = Rgb([
                (200.0 * (1.0 - t)) as u8,
                (200.0 * (1.0 - t)) as u8,
                (120.0 + 135.0 * t) as u8,
            ]);
            for w in ol.windows(2) {
                let (a, b) = (pose.transform_from(&w[0]), pose.transform_from(&w[1]));
                draw_line(&mut img, to_px(a[0], a[1]), to_px(b[0], b[1]), color);
            }
        }
        for f in 1..r.len() {
            let (a, b) = (r.obj_poses2d__world[f - 1], r.obj_poses2d__world[f]);
            draw_line(
                &mut img,
                to_px(a[0], a[1]),
                to_px(b[0], b[1]),
                Rgb([0, 60, 220]),
            );
            let (a, b) = (r.ee_poses2d__world[f - 1], r.ee_poses2d__world[f]);
            let c = if r.contact_flag[f] == 1 {
                Rgb([230, 0, 0])
            } else {
                Rgb([240, 170, 170])
            };
            draw_line(&mut img, to_px(a[0], a[1]), to_px(b[0], b[1]), c);
        }
        for x in 0..panel {
            img.put_pixel(ox + x, oy, Rgb([180, 180, 180]));
        }
        for y in 0..panel {
            img.put_pixel(ox, oy + y, Rgb([180, 180, 180]));
        }
    }
    img
}
