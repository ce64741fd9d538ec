//! Flags that say how to read `--data`: its layout, the object of a paper-layout recording and
//! the split rule; shared by `train`, `track` and `eval`.

use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use std::path::Path;
use touchtrack_data::{parse_shape, ContactClass, Dataset, Layout, OpenOptions, SplitRule};

/// Layout of a dataset folder.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum LayoutChoice {
    /// Ours: `<shape>/seq/seq_%04d.json` + frames.
    Seq,
    /// The paper's: `<root>/<split>/episode_%04d/` with `poses2d_episode_%04d.json` inside.
    Paper,
}

/// Shape names on the command line.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ShapeName {
    /// A disc (`--size RADIUS`).
    Disc,
    /// A rectangle (`--size WIDTHxHEIGHT`).
    #[value(alias = "rectangle")]
    Rect,
    /// An ellipse (`--size XxY`, full axes).
    #[value(alias = "ellipse")]
    Ellip,
}

/// How to read `--data`.
#[derive(Args, Debug, Clone)]
pub struct DataOptions {
    /// Layout of --data (default: seq when it holds seq/ sequences, else the paper's).
    #[arg(long, value_enum)]
    pub layout: Option<LayoutChoice>,
    /// The object of a paper-layout recording without object.json (overrides it).
    #[arg(long = "shape", value_enum, requires = "size")]
    pub object_shape: Option<ShapeName>,
    /// Its size in metres: disc RADIUS, rect WIDTHxHEIGHT, ellip XxY (full axes).
    #[arg(long, requires = "object_shape")]
    pub size: Option<String>,
    /// The contact class of every image of a paper-layout recording of one class (overrides
    /// object.json; the paper records rect edges and rect corners apart).
    #[arg(long, value_parser = ["disc", "rect-edges", "rect-corners", "ellip"])]
    pub contact_class: Option<String>,
    /// Split rule TRAIN:VALIDATION:TEST of seq-layout sequences (per shape, in file order; the
    /// paper layout's train/val/test folders decide there).
    #[arg(long, default_value = "2:1:1")]
    pub split_rule: String,
    /// When --data is a gel recording (`.bag`, `.mcap`) or a folder of them:
    /// `image=/topic,sensor=/topic,object=/topic[,contact=/topic]`, read as `import-gel` does
    /// (with --shape and --size) into a scratch folder removed when the command ends.
    #[arg(long)]
    pub topics: Option<String>,
}

impl Default for DataOptions {
    fn default() -> Self {
        DataOptions {
            layout: None,
            object_shape: None,
            size: None,
            contact_class: None,
            split_rule: SplitRule::default().label(),
            topics: None,
        }
    }
}

fn parse_pair(s: &str) -> Result<[f64; 2]> {
    let (a, b) = s
        .split_once(['x', 'X'])
        .with_context(|| format!("--size {s:?}: expected AxB in metres"))?;
    Ok([
        a.trim().parse().with_context(|| format!("--size {s:?}"))?,
        b.trim().parse().with_context(|| format!("--size {s:?}"))?,
    ])
}

/// The shape `--shape KIND --size SIZE` give.
pub fn shape_of(kind: ShapeName, size: &str) -> Result<touchtrack_geometry::Shape> {
    let shape = match kind {
        ShapeName::Disc => {
            let r: f64 = size
                .trim()
                .parse()
                .with_context(|| format!("--size {size:?}: a disc takes its radius"))?;
            parse_shape("disc", None, Some(r), None)
        }
        ShapeName::Rect => parse_shape("rect", Some(parse_pair(size)?), None, None),
        ShapeName::Ellip => parse_shape("ellip", None, None, Some(parse_pair(size)?)),
    };
    shape.map_err(|e| anyhow::anyhow!("--shape/--size: {e}"))
}

impl DataOptions {
    /// The split rule.
    pub fn rule(&self) -> Result<SplitRule> {
        SplitRule::parse(&self.split_rule).map_err(|e| anyhow::anyhow!("--split-rule {e}"))
    }

    /// The options of [`touchtrack_data::open`].
    pub fn open_options(&self) -> Result<OpenOptions> {
        let shape = match (self.object_shape, &self.size) {
            (Some(kind), Some(size)) => Some(shape_of(kind, size)?),
            _ => None,
        };
        Ok(OpenOptions {
            layout: self.layout.map(|l| match l {
                LayoutChoice::Seq => Layout::Seq,
                LayoutChoice::Paper => Layout::Paper,
            }),
            shape,
            contact_class: self.contact_class.as_deref().and_then(ContactClass::parse),
            split_rule: self.rule()?,
        })
    }

    /// Opens `dir`, printing what was derived (unless `quiet`).
    pub fn open(&self, dir: &Path, quiet: bool) -> Result<Dataset> {
        let ds = match recording_files(dir)? {
            Some(files) => self.open_recordings(dir, files)?,
            None => touchtrack_data::open(dir, &self.open_options()?)?,
        };
        if !quiet {
            for n in &ds.notes {
                eprintln!("note: {n}");
            }
        }
        Ok(ds)
    }
}

/// The gel recordings `--data` names, if it names recordings: a `.bag` or `.mcap` file, or a
/// folder holding such files and no dataset of ours (no `manifest.json`).
fn recording_files(dir: &Path) -> Result<Option<Vec<std::path::PathBuf>>> {
    let is_recording =
        |p: &Path| p.is_file() && p.extension().is_some_and(|x| x == "bag" || x == "mcap");
    if is_recording(dir) {
        return Ok(Some(vec![dir.to_path_buf()]));
    }
    if !dir.is_dir() || dir.join(touchtrack_data::MANIFEST).is_file() {
        return Ok(None);
    }
    let mut files: Vec<std::path::PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("listing {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| is_recording(p))
        .collect();
    files.sort();
    Ok((!files.is_empty()).then_some(files))
}

impl DataOptions {
    /// The recordings `files` imported (as `import-gel`) into a scratch folder that lives as
    /// long as the recordings read from it.
    fn open_recordings(&self, dir: &Path, files: Vec<std::path::PathBuf>) -> Result<Dataset> {
        let topics = self.topics.as_deref().with_context(|| {
            format!(
                "{}: a gel recording needs --topics image=/…,sensor=/…,object=/…[,contact=/…]",
                dir.display()
            )
        })?;
        let (Some(shape), Some(size)) = (self.object_shape, self.size.as_deref()) else {
            bail!(
                "{}: a gel recording needs --shape and --size",
                dir.display()
            );
        };
        static NEXT: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
        let n = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let scratch =
            std::env::temp_dir().join(format!("touchtrack-import-{}-{n}", std::process::id()));
        let args = crate::commands::import::ImportGelArgs {
            contact_class: self.contact_class.clone(),
            force: true,
            ..crate::commands::import::ImportGelArgs::new(files, topics, shape, size, &scratch)
        };
        let guard = std::sync::Arc::new(touchtrack_data::ScratchFolder(scratch.clone()));
        let imported = crate::commands::import::import(&args)?;
        let opts = OpenOptions {
            split_rule: self.rule()?,
            ..OpenOptions::default()
        };
        let mut ds = touchtrack_data::open(&scratch, &opts)?;
        for r in ds.recordings.iter_mut() {
            r.scratch = Some(std::sync::Arc::clone(&guard));
        }
        ds.notes.push(format!(
            "{} gel recording(s) of {} imported as import-gel does (into a scratch folder removed \
             when the command ends){}",
            imported.len(),
            dir.display(),
            imported
                .iter()
                .flat_map(|r| r
                    .notes
                    .iter()
                    .map(move |n| format!("; {}: {n}", r.file.display())))
                .collect::<String>()
        ));
        Ok(ds)
    }
}
