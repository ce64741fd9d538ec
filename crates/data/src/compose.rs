//! Test sequences built from recorded episodes, as the paper builds its real-data test set
//! (docs/design.md §8): permutations of a few episodes of one object, re-anchored so the object pose is
//! continuous (each episode's poses moved rigidly so that it starts where the previous one
//! ended, the sensor pose re-expressed with it), cut to a fixed length; shorter ones skipped.

use crate::files::invalid;
use crate::paper::MeanStdImage;
use crate::recording::{ContactSource, Recording};
use crate::DatasetError;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use std::sync::Arc;
use touchtrack_geometry::Pose2;

/// First frames of a `seq` recording that calibrate its background (2 s at 30 Hz).
pub const BACKGROUND_FRAMES: usize = 60;

/// The contact-free background of a recording whose images decide contact: the statistics of
/// its contact-free frames among the first [`BACKGROUND_FRAMES`].
pub fn fit_background(rec: &Recording) -> Result<MeanStdImage, DatasetError> {
    let idx: Vec<usize> = (0..rec.len().min(BACKGROUND_FRAMES))
        .filter(|&i| !rec.contact[i])
        .collect();
    let images = idx
        .iter()
        .map(|&i| rec.image(i))
        .collect::<Result<Vec<_>, _>>()?;
    let refs: Vec<&image::RgbImage> = images.iter().collect();
    MeanStdImage::fit(&refs).map_err(|p| {
        invalid(
            &rec.source,
            format!("background from the contact-free frames of the first 2 s: {p}"),
        )
    })
}

/// The contact episodes of a recording with at least
/// [`MIN_EPISODE_IMAGES`](crate::paper::MIN_EPISODE_IMAGES) frames, each its own
/// [`ContactSource::Recorded`] recording (id `<id>#<episode>`), with the recording's
/// background.
pub fn episodes_of(rec: &Recording) -> Result<Vec<Recording>, DatasetError> {
    let fitted = match &rec.background {
        Some(_) => None,
        None => Some(Arc::new(fit_background(rec)?)),
    };
    let mut ids: Vec<usize> = rec.episode.iter().flatten().copied().collect();
    ids.sort_unstable();
    ids.dedup();
    let mut out = Vec::new();
    for e in &ids {
        let frames: Vec<usize> = (0..rec.len())
            .filter(|&i| rec.episode[i] == Some(*e) && rec.contact[i])
            .collect();
        // As the paper's loader does (and ours on its layout), short episodes are skipped.
        if frames.len() < crate::paper::MIN_EPISODE_IMAGES {
            continue;
        }
        let pick = |v: &[Pose2]| frames.iter().map(|&i| v[i]).collect::<Vec<_>>();
        let background = frames
            .iter()
            .map(|&i| match (&rec.background, &fitted) {
                (Some(b), _) => Arc::clone(&b[i]),
                (None, Some(f)) => Arc::clone(f),
                (None, None) => unreachable!("a background is fitted when none is stored"),
            })
            .collect();
        out.push(Recording {
            id: format!("{}#{e}", rec.id),
            source: rec.source.clone(),
            images: frames.iter().map(|&i| rec.images[i].clone()).collect(),
            object: pick(&rec.object),
            sensor: pick(&rec.sensor),
            sensor_measured: pick(&rec.sensor_measured),
            contact: vec![true; frames.len()],
            contact_source: ContactSource::Recorded,
            episode: vec![Some(*e); frames.len()],
            class: frames.iter().map(|&i| rec.class[i]).collect(),
            gel_u: rec
                .gel_u
                .as_ref()
                .map(|g| frames.iter().map(|&i| g[i]).collect()),
            background: Some(background),
            episode_fingerprints: vec![crate::splits::fingerprint(
                &frames
                    .iter()
                    .map(|&i| crate::files::pose3(&rec.object[i]))
                    .collect::<Vec<_>>(),
            )],
            ..rec.clone()
        });
    }
    Ok(out)
}

/// How [`compose`] builds sequences.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ComposeOptions {
    /// Episodes per sequence (the paper's 3).
    pub episodes: usize,
    /// Frames per sequence (the paper's 450); shorter permutations are skipped.
    pub steps: usize,
    /// Sequences per object at most.
    pub sequences: usize,
    /// Seed of the permutations.
    pub seed: u64,
}

impl Default for ComposeOptions {
    fn default() -> Self {
        ComposeOptions {
            episodes: 3,
            steps: 450,
            sequences: 50,
            seed: 0,
        }
    }
}

/// Sequences of `opts.episodes` distinct episodes of one object each (all of `episodes` must
/// be [`ContactSource::Recorded`] and share a shape), drawn at random with `opts.seed`, joined
/// with the object pose continuous and cut to `opts.steps` frames. Permutations too short to
/// fill `opts.steps` are skipped; at most `opts.sequences` are made (fewer when the episodes
/// do not allow more: a few thousand draws are tried).
pub fn compose(
    episodes: &[&Recording],
    opts: &ComposeOptions,
) -> Result<Vec<Recording>, DatasetError> {
    let Some(first) = episodes.first() else {
        return Ok(Vec::new());
    };
    if let Some(bad) = episodes
        .iter()
        .find(|e| e.contact_source != ContactSource::Recorded || e.shape != first.shape)
    {
        return Err(invalid(
            &bad.source,
            "only contact episodes of one object can be composed",
        ));
    }
    let k = opts.episodes.max(1);
    if episodes.len() < k {
        return Ok(Vec::new());
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(opts.seed);
    let mut order: Vec<usize> = (0..episodes.len()).collect();
    let mut seen = std::collections::HashSet::new();
    let mut out = Vec::new();
    for _ in 0..(opts.sequences * 50).max(1000) {
        if out.len() >= opts.sequences {
            break;
        }
        order.shuffle(&mut rng);
        let pick: Vec<usize> = order[..k].to_vec();
        if !seen.insert(pick.clone()) {
            continue;
        }
        let total: usize = pick.iter().map(|&i| episodes[i].len()).sum();
        if total < opts.steps {
            continue;
        }
        let parts: Vec<&Recording> = pick.iter().map(|&i| episodes[i]).collect();
        out.push(join(&parts, opts.steps, out.len()));
    }
    Ok(out)
}

/// Joins episodes end to end, each moved rigidly so its first object pose is the previous
/// episode's last; cut to `steps` frames.
fn join(parts: &[&Recording], steps: usize, index: usize) -> Recording {
    let kind = match parts[0].shape {
        touchtrack_geometry::Shape::Disc { .. } => "disc",
        touchtrack_geometry::Shape::Rect { .. } => "rect",
        touchtrack_geometry::Shape::Ellip { .. } => "ellip",
    };
    let mut r = Recording {
        id: format!("composed_{kind}_{index:04}"),
        parts: parts.iter().map(|p| p.id.clone()).collect(),
        images: Vec::new(),
        object: Vec::new(),
        sensor: Vec::new(),
        sensor_measured: Vec::new(),
        contact: Vec::new(),
        episode: Vec::new(),
        class: Vec::new(),
        gel_u: parts[0].gel_u.as_ref().map(|_| Vec::new()),
        background: Some(Vec::new()),
        episode_fingerprints: Vec::new(),
        ..parts[0].clone()
    };
    for (k, p) in parts.iter().enumerate() {
        let anchor = match r.object.last() {
            Some(last) => last.compose(&p.object[0].inverse()),
            None => Pose2::identity(),
        };
        let take = p.len().min(steps - r.images.len());
        let moved = |v: &[Pose2]| {
            v[..take]
                .iter()
                .map(|q| anchor.compose(q))
                .collect::<Vec<_>>()
        };
        r.object.extend(moved(&p.object));
        r.sensor.extend(moved(&p.sensor));
        r.sensor_measured.extend(moved(&p.sensor_measured));
        r.images.extend_from_slice(&p.images[..take]);
        r.contact.extend(std::iter::repeat_n(true, take));
        r.episode.extend(std::iter::repeat_n(Some(k), take));
        r.class.extend_from_slice(&p.class[..take]);
        if let (Some(g), Some(src)) = (r.gel_u.as_mut(), p.gel_u.as_ref()) {
            g.extend_from_slice(&src[..take]);
        }
        if let (Some(b), Some(src)) = (r.background.as_mut(), p.background.as_ref()) {
            b.extend(src[..take].iter().cloned());
        }
        r.episode_fingerprints.extend(&p.episode_fingerprints);
        if r.images.len() >= steps {
            break;
        }
    }
    r
}
