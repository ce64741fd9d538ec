//! Which recordings a run tracks under the protocol, and the guards on them: the
//! train/test overlap refusal, the model's domain, the dataset's provenance.

use super::*;
use anyhow::{bail, Result};
use serde_json::json;
use std::collections::BTreeMap;
use std::path::Path;
use touchtrack_data::TrackerParams;
use touchtrack_data::{ComposeOptions, ContactSource, Recording};
use touchtrack_geometry::ShapeKind;
use touchtrack_learn::calibration::Calibration;
use touchtrack_learn::model::TactileModel;
use touchtrack_track::eval::shape_name;
use touchtrack_track::eval::FrameFigures;

/// The recordings a run tracks and what they are.
pub struct Selection {
    /// The recordings, per shape in file order.
    pub recordings: Vec<Recording>,
    /// The dataset's layout.
    pub layout: touchtrack_data::Layout,
    /// The protocol used.
    pub protocol: Protocol,
    /// The tactile model's σ calibration on these recordings' pairs, per shape (filled by
    /// [`run_modes`] when the learnt mode ran).
    pub calibration: BTreeMap<String, Calibration>,
    /// What looked wrong but did not stop the run (a model used outside its training data).
    pub warnings: Vec<String>,
    /// Recordings that could not be tracked, left out of the figures.
    pub failed: Vec<FailedRecording>,
    /// The sliding contact's μ per shape (empty with sticking physics).
    pub friction: BTreeMap<String, f64>,
    /// Shapes whose μ fell back to [`DEFAULT_GEL_FRICTION`]: nothing to fit it on.
    pub friction_defaulted: Vec<String>,
    /// θ from `--params`, per shape name (`"*"`: any other shape; `None`: the defaults).
    pub params: Option<BTreeMap<String, TrackerParams>>,
    /// The learnt mode's per-frame wall time, all recordings timed and per shape (filled by
    /// [`run_modes`] when the learnt mode ran on recordings whose images decide contact).
    pub frame_timing: Option<(FrameFigures, BTreeMap<String, FrameFigures>)>,
    /// Inferred class and contact against the recordings', per shape (filled by
    /// [`run_modes`]).
    pub perception: BTreeMap<String, PerceptionCheck>,
}

/// The recordings of `opts.split` under `opts.protocol`, at most `opts.max_sequences` per
/// shape.
pub fn select_recordings(opts: &RunOptions) -> Result<Selection> {
    let ds = opts.dataset.open(&opts.data, opts.json)?;
    let protocol = opts.protocol.unwrap_or(match ds.layout {
        touchtrack_data::Layout::Seq => Protocol::Recorded,
        touchtrack_data::Layout::Paper => Protocol::Composed,
    });
    let chosen: Vec<&Recording> = ds
        .recordings
        .iter()
        .filter(|r| opts.split.admits(r.split))
        .collect();
    if chosen.is_empty() {
        bail!(
            "{}: no recordings in the {} split (split rule {}; a dataset needs at least {} \
             sequences per shape for every split to have one; or use --split all on a dataset \
             simulated apart from the training data)",
            opts.data.display(),
            opts.split.name(),
            ds.split_rule.label(),
            ds.split_rule.train + ds.split_rule.validation + ds.split_rule.test
        );
    }
    let recordings = match protocol {
        Protocol::Recorded => {
            if let Some(r) = chosen
                .iter()
                .find(|r| r.contact_source == ContactSource::Recorded)
            {
                bail!(
                    "{}: --protocol recorded needs whole sequences (seq layout); this is a \
                     paper-layout episode: use --protocol episodes or composed",
                    r.source.display()
                );
            }
            chosen.into_iter().cloned().collect()
        }
        Protocol::Episodes => episodes(&chosen)?,
        Protocol::Composed => composed(&chosen, opts)?,
    };
    let mut taken: BTreeMap<ShapeKind, usize> = BTreeMap::new();
    let recordings: Vec<Recording> = recordings
        .into_iter()
        .filter(|r| {
            let t = taken.entry(r.shape.kind()).or_default();
            *t += 1;
            opts.max_sequences == 0 || *t <= opts.max_sequences
        })
        .collect();
    if recordings.is_empty() {
        let why = match protocol {
            Protocol::Composed => format!(
                "composed sequences need 3 episodes of one object with {} frames together; try \
                 --compose-steps or --protocol episodes",
                opts.compose_steps
            ),
            _ => format!(
                "no contact episode has {} frames or more",
                touchtrack_data::paper::MIN_EPISODE_IMAGES
            ),
        };
        bail!(
            "{}: the {} split gives no sequence under --protocol {} ({why})",
            opts.data.display(),
            opts.split.name(),
            format!("{protocol:?}").to_lowercase()
        );
    }
    Ok(Selection {
        recordings,
        layout: ds.layout,
        protocol,
        calibration: BTreeMap::new(),
        warnings: Vec::new(),
        failed: Vec::new(),
        friction: BTreeMap::new(),
        friction_defaulted: Vec::new(),
        perception: BTreeMap::new(),
        params: None,
        frame_timing: None,
    })
}

/// Without `--friction`, fall back to this μ for a shape whose recordings do not tell μ
/// (no pushes, or none that slid): about the median of the tracking fits measured on three
/// datasets' train splits (0.4–1.5, docs/results.md).
pub const DEFAULT_GEL_FRICTION: f64 = 1.0;

/// The sliding contact's μ for each shape of `selection`: `--friction`, or fitted on the
/// recordings [`FrictionFit`] names (the train split, and the validation split unless it is
/// scored; never the test split): the μ whose tracks, given the true rotations, end closest
/// to the truth ([`touchtrack_track::friction::rotation_conditioned_error`]; the grid's last
/// μ is the sticking contact). The fit reads poses only, so the validation split, where the
/// network's σ is calibrated, lends its poses without its images. Gating the choice of
/// sliding on the validation split was tried and dropped: two validation recordings a shape
/// chose worse than the train split's fit did; pooling them with the train split is what
/// helps (docs/results.md).
///
/// A shape that falls back to [`DEFAULT_GEL_FRICTION`] is named in `selection`'s warnings
/// and its `friction_defaulted`, so the metrics do not claim a fit that did not happen.
pub(crate) fn friction_by_shape(
    opts: &RunOptions,
    selection: &mut Selection,
) -> Result<BTreeMap<ShapeKind, f64>> {
    use touchtrack_track::friction::{pick_tracking_friction, TRACKING_GRID};
    let shapes: std::collections::BTreeSet<ShapeKind> = selection
        .recordings
        .iter()
        .map(|r| r.shape.kind())
        .collect();
    if let Some(mu) = opts.friction {
        return Ok(shapes.into_iter().map(|k| (k, mu)).collect());
    }
    let ds = opts.dataset.open(&opts.data, true)?;
    let splits = match opts.friction_fit.splits(opts.split) {
        [one] => format!("{one} split has"),
        names => format!("{} splits have", names.join(" and ")),
    };
    let mut out = BTreeMap::new();
    for kind in shapes {
        let pool: Vec<&Recording> = ds
            .recordings
            .iter()
            .filter(|r| opts.friction_fit.uses(r.split, opts.split) && r.shape.kind() == kind)
            .collect();
        let mu = match pick_tracking_friction(&errors_at(&pool, &TRACKING_GRID)?) {
            Some(mu) => mu,
            None => {
                let name = shape_name(kind);
                let w = format!(
                    "the {splits} no pushes of the {name} that tell μ (none, or none that slid): μ = {DEFAULT_GEL_FRICTION}"
                );
                eprintln!("warning: {w}");
                selection.warnings.push(w);
                selection.friction_defaulted.push(name.to_string());
                DEFAULT_GEL_FRICTION
            }
        };
        out.insert(kind, mu);
    }
    Ok(out)
}

/// [`touchtrack_track::friction::rotation_conditioned_error`] of every recording at every μ
/// (`[μ][recording]`), the μ in parallel, each pair computed once per process (`demo` fits
/// θ and then evaluates twice on one train split: the same 100-odd tracks three times).
fn errors_at(recordings: &[&Recording], grid: &[f64]) -> Result<Vec<Vec<f64>>> {
    use rayon::prelude::*;
    use touchtrack_track::friction::rotation_conditioned_error;
    let keys: Vec<u64> = recordings.iter().map(|r| recording_key(r)).collect();
    Ok(grid
        .par_iter()
        .map(|&mu| {
            recordings
                .iter()
                .zip(&keys)
                .map(|(r, &key)| {
                    let key = (key, mu.to_bits());
                    if let Some(e) = friction_errors().get(&key) {
                        return Ok(*e);
                    }
                    let e = rotation_conditioned_error(r, mu)?;
                    let mut memo = friction_errors();
                    if memo.len() >= MEMO_ENTRIES {
                        memo.clear();
                    }
                    memo.insert(key, e);
                    Ok(e)
                })
                .collect::<std::result::Result<Vec<f64>, touchtrack_track::TrackError>>()
        })
        .collect::<std::result::Result<Vec<_>, _>>()?)
}

/// Tracks remembered at most (a few datasets' train splits over the grid).
const MEMO_ENTRIES: usize = 4096;

/// The remembered errors by (recording, μ).
fn friction_errors() -> std::sync::MutexGuard<'static, std::collections::HashMap<(u64, u64), f64>> {
    static MEMO: std::sync::OnceLock<std::sync::Mutex<std::collections::HashMap<(u64, u64), f64>>> =
        std::sync::OnceLock::new();
    MEMO.get_or_init(Default::default)
        .lock()
        .unwrap_or_else(|e| e.into_inner())
}

/// A hash of everything a rotation-conditioned track reads from `r`: where it came from, its
/// object, its poses, contact, classes and gel contact, its rate and noise.
fn recording_key(r: &Recording) -> u64 {
    use std::hash::{Hash, Hasher};
    let mut h = std::collections::hash_map::DefaultHasher::new();
    r.source.hash(&mut h);
    r.sdf.hash(&mut h);
    format!("{:?}", r.shape).hash(&mut h);
    r.rate_hz.to_bits().hash(&mut h);
    for p in r.object.iter().chain(&r.sensor).chain(&r.sensor_measured) {
        for v in [p.x, p.y, p.theta] {
            v.to_bits().hash(&mut h);
        }
    }
    r.contact.hash(&mut h);
    r.episode.hash(&mut h);
    format!("{:?}", r.class).hash(&mut h);
    if let Some(u) = &r.gel_u {
        for v in u {
            v.map(f64::to_bits).hash(&mut h);
        }
    }
    r.sensor_noise.map(|n| n.map(f64::to_bits)).hash(&mut h);
    h.finish()
}

/// Every contact episode of `chosen`, each on its own.
pub(crate) fn episodes(chosen: &[&Recording]) -> Result<Vec<Recording>> {
    let mut out = Vec::new();
    for r in chosen {
        match r.contact_source {
            ContactSource::Recorded => out.push((*r).clone()),
            ContactSource::Detect => out.extend(touchtrack_data::episodes_of(r)?),
        }
    }
    Ok(out)
}

/// The paper's composed test sequences from the episodes of `chosen`, per object.
pub(crate) fn composed(chosen: &[&Recording], opts: &RunOptions) -> Result<Vec<Recording>> {
    let eps = episodes(chosen)?;
    let mut groups: Vec<Vec<&Recording>> = Vec::new();
    for e in &eps {
        match groups.iter_mut().find(|g| g[0].shape == e.shape) {
            Some(g) => g.push(e),
            None => groups.push(vec![e]),
        }
    }
    let mut out = Vec::new();
    for g in groups {
        let c = ComposeOptions {
            episodes: 3,
            steps: opts.compose_steps,
            sequences: opts.compose_sequences,
            seed: opts.seed,
        };
        out.extend(touchtrack_data::compose(&g, &c)?);
    }
    Ok(out)
}

/// Refuses recordings the model was trained or calibrated on, unless allowed.
pub(crate) fn check_overlap(
    model: &TactileModel,
    recordings: &[Recording],
    opts: &RunOptions,
) -> Result<()> {
    let Some(p) = &model.transform.config.provenance else {
        if opts.allow_overlap {
            return Ok(());
        }
        bail!(
            "the model records no training provenance (trained before touchtrack recorded it), \
             so it cannot be checked against the test data: retrain it, or pass --allow-overlap"
        );
    };
    let refs: Vec<&Recording> = recordings.iter().collect();
    let seen = p.overlap(&refs);
    if seen.is_empty() || opts.allow_overlap {
        return Ok(());
    }
    let names: Vec<&str> = seen.iter().take(5).map(|r| r.id.as_str()).collect();
    bail!(
        "the model was trained or calibrated on {} of the {} recordings to report on ({}{}): \
         a report must not score data the model has seen. Use --split test (split rule {}), \
         a dataset simulated apart, or --allow-overlap to do it anyway",
        seen.len(),
        recordings.len(),
        names.join(", "),
        if seen.len() > 5 { ", …" } else { "" },
        p.split_rule
    )
}

/// Checks the recordings against what the model was trained on: another image size, a
/// shape or a contact class the model never trained on is warned about (its tactile factors
/// are then extrapolation), as is a model that does not record its domain.
pub(crate) fn domain_warnings(
    model: &TactileModel,
    recordings: &[Recording],
) -> Result<Vec<String>> {
    let Some(d) = &model.transform.config.domain else {
        return Ok(vec![
            "the tactile model does not record what it was trained on (saved by an older \
             touchtrack), so its use on these recordings cannot be checked"
                .into(),
        ]);
    };
    let mut shapes = std::collections::BTreeSet::new();
    let mut classes = std::collections::BTreeSet::new();
    let mut sizes = std::collections::BTreeSet::new();
    let mut backgrounds: Vec<(String, f32)> = Vec::new();
    for r in recordings {
        if let Some(i) = r.images.first() {
            let (w, h) = image::image_dimensions(i)
                .map_err(|e| anyhow::anyhow!("{}: not a readable image: {e}", i.display()))?;
            if [w, h] != d.image_size {
                sizes.insert(format!("{w}×{h}"));
            }
        }
        if let Some(want) = d.background_rgb {
            let have = touchtrack_learn::data::background_rgb(r)?;
            let off = (0..3)
                .map(|c| (have[c] - want[c]).abs())
                .fold(0.0, f32::max);
            if off > touchtrack_learn::transform::BACKGROUND_TOLERANCE {
                backgrounds.push((r.id.clone(), off));
            }
        }
        let kind = r.shape.kind().name();
        if !d.shapes.iter().any(|s| s == kind) {
            shapes.insert(kind);
        }
        for c in r.class.iter().flatten() {
            if !d.classes.iter().any(|k| k == c.name()) {
                classes.insert(c.name());
            }
        }
    }
    let mut out = Vec::new();
    let list =
        |v: &std::collections::BTreeSet<&str>| v.iter().copied().collect::<Vec<_>>().join(", ");
    if !shapes.is_empty() {
        out.push(format!(
            "the tactile model was trained on {} only, not on {}: its tactile factors there are \
             extrapolation",
            d.shapes.join(", "),
            list(&shapes)
        ));
    }
    if !sizes.is_empty() {
        out.push(format!(
            "tactile images are {}, the model was trained on {}×{}: features come from images \
             resampled to the network's input, which the model never saw at this size",
            sizes.iter().cloned().collect::<Vec<_>>().join(", "),
            d.image_size[0],
            d.image_size[1]
        ));
    }
    if let (Some((worst, off)), Some(want)) = (
        backgrounds.iter().max_by(|a, b| a.1.total_cmp(&b.1)),
        d.background_rgb,
    ) {
        out.push(format!(
            "{} of {} recordings have a contact-free background more than {} grey levels from \
             the training sensor's (mean RGB {:.0}, {:.0}, {:.0}; worst {worst}, {off:.0} off): \
             another gel or lighting, which the model never saw",
            backgrounds.len(),
            recordings.len(),
            touchtrack_learn::transform::BACKGROUND_TOLERANCE,
            want[0],
            want[1],
            want[2]
        ));
    }
    if !classes.is_empty() {
        out.push(format!(
            "the tactile model had no training pairs of contact class {} (trained: {}): its \
             factors for those contacts are extrapolation",
            list(&classes),
            d.classes.join(", ")
        ));
    }
    Ok(out)
}

/// The dataset's provenance as its manifest states it (generator, seed, world), for reports.
pub fn data_provenance(data: &Path) -> serde_json::Map<String, serde_json::Value> {
    let manifest = touchtrack_data::manifest::find_manifest_root(data).and_then(|root| {
        touchtrack_data::Manifest::read(&root.join(touchtrack_data::MANIFEST)).ok()
    });
    let Some(m) = manifest else {
        let mut out = serde_json::Map::new();
        out.insert(
            "note".into(),
            json!("no manifest.json: a recording, not a touchtrack simulation; its world is the real one"),
        );
        return out;
    };
    let mut info = m.info.clone();
    if let Some(level) = info.get("world_level").and_then(|v| v.as_f64()) {
        let name = match level {
            0.0 => "ideal".to_string(),
            0.5 => "realistic".to_string(),
            1.0 => "hard".to_string(),
            l => format!("level {l}"),
        };
        info.insert("world".into(), json!(name));
    }
    info.remove("layouts");
    info
}
