//! Flags that say how to read `--data`: its layout, the object of a paper-layout recording and
//! the split rule; shared by `train`, `track` and `eval`.

use anyhow::{Context, Result};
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
}

impl Default for DataOptions {
    fn default() -> Self {
        DataOptions {
            layout: None,
            object_shape: None,
            size: None,
            contact_class: None,
            split_rule: SplitRule::default().label(),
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
        let ds = touchtrack_data::open(dir, &self.open_options()?)?;
        if !quiet {
            for n in &ds.notes {
                eprintln!("note: {n}");
            }
        }
        Ok(ds)
    }
}
