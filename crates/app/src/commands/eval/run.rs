//! Running the modes: each recording prepared once (θ, friction, calibration), every mode
//! tracked in parallel, failures kept apart from the scored, the perception checks.

use super::*;
use crate::commands::progress_bar;
use anyhow::{bail, Context, Result};
use rayon::prelude::*;
use std::collections::BTreeMap;
use std::sync::Arc;
use touchtrack_data::Recording;
use touchtrack_data::{TrackerParams, TrackerParamsFile};
use touchtrack_geometry::ShapeKind;
use touchtrack_learn::model::TactileModel;
use touchtrack_track::eval::{
    perceive, run_sequence_tracker, shape_name, ClassSource, Mode, SequenceRun, TactileSigma,
};
use touchtrack_track::eval::{FrameFigures, FrameTimes, Marginals};
use touchtrack_track::tactile_calibration::calibration_by_shape;
use touchtrack_track::TrackerConfig;

/// The tracker settings `eval` and `track` apply to every recording (on top of the
/// defaults), and θ from `--params`.
#[derive(Clone, Debug)]
pub(crate) struct TrackSettings {
    pub(crate) sensor_noise: Option<Vec<f64>>,
    pub(crate) tactile: TactileFactor,
    pub(crate) relin_threshold: f64,
    pub(crate) relin_skip: usize,
    pub(crate) fixed_lag: Option<usize>,
    pub(crate) friction: BTreeMap<ShapeKind, f64>,
    pub(crate) robust: touchtrack_track::RobustLoss,
    pub(crate) gel_contact: bool,
    pub(crate) first_contact_push: bool,
    pub(crate) consistency: Option<touchtrack_track::TactileConsistency>,
    pub(crate) extend_root: bool,
}

impl TrackSettings {
    pub(crate) fn configure(&self, c: &mut TrackerConfig, r: &Recording, params: &TrackerParams) {
        if let Some(n) = &self.sensor_noise {
            c.sigmas.ee_prior = [n[0], n[0], n[1]];
        }
        c.relinearize_threshold = self.relin_threshold;
        c.relinearize_skip = self.relin_skip;
        c.fixed_lag_steps = self.fixed_lag;
        c.gel_friction = self.friction.get(&r.shape.kind()).copied();
        c.robust = self.robust;
        c.gel_contact = self.gel_contact;
        c.push_on_first_contact = self.first_contact_push;
        c.consistency = self.consistency;
        c.extend_root = self.extend_root;
        touchtrack_track::params::apply(params, c);
    }
}

/// A selection of recordings perceived once, ready to be tracked in any mode with any θ.
pub struct Prepared {
    /// The tactile model (`--model`).
    pub model: Option<Arc<TactileModel>>,
    /// The recordings.
    pub selection: Selection,
    /// Each recording's perception (or why it failed).
    pub perceived: Vec<std::result::Result<touchtrack_track::eval::Perceived, String>>,
    pub(crate) sigma: TactileSigma,
    pub(crate) settings: TrackSettings,
}

/// Loads the model, selects the recordings and perceives each once.
pub fn prepare(opts: &RunOptions, modes: &[Mode]) -> Result<Prepared> {
    opts.validate()?;
    let model = match &opts.model {
        Some(dir) => Some(Arc::new(TactileModel::load(dir, None).with_context(
            || format!("loading the tactile model {}", dir.display()),
        )?)),
        None => None,
    };
    if let Some(m) = modes.iter().find(|m| m.needs_model()) {
        if model.is_none() {
            bail!(
                "mode {} needs --model DIR (from `touchtrack train transform`)",
                m.name()
            );
        }
    }
    let mut selection = select_recordings(opts)?;
    if let Some(m) = model
        .as_deref()
        .filter(|_| modes.iter().any(|m| m.needs_model()))
    {
        check_overlap(m, &selection.recordings, opts)?;
    }
    if let Some(m) = model.as_deref() {
        selection.warnings = domain_warnings(m, &selection.recordings)?;
        for w in &selection.warnings {
            eprintln!("warning: {w}");
        }
    }
    let seqs = &selection.recordings;
    let pb = progress_bar(seqs.len() as u64, "perceive", opts.json)?;
    // The const mode needs the class per frame too, and the class comes from the image.
    let use_model = modes.iter().any(|m| m.needs_model());
    let class_source = ClassSource::from(opts.class_source);
    let perceived: Vec<std::result::Result<_, String>> = seqs
        .par_iter()
        .map(|s| {
            let model = if use_model { model.as_deref() } else { None };
            let p = perceive(s, model, class_source);
            pb.inc(1);
            p.map_err(|e| e.to_string())
        })
        .collect();
    pb.finish_and_clear();
    let friction = match opts.physics {
        GelPhysics::Sticking => BTreeMap::new(),
        GelPhysics::Sliding => friction_by_shape(opts, &mut selection)?,
    };
    selection.friction = friction
        .iter()
        .map(|(k, mu)| (shape_name(*k).to_string(), *mu))
        .collect();
    let settings = TrackSettings {
        sensor_noise: opts.sensor_noise.clone(),
        tactile: opts.tactile,
        relin_threshold: opts.relin_threshold,
        relin_skip: opts.relin_skip,
        fixed_lag: opts.effective_fixed_lag(),
        extend_root: !opts.general_path,
        friction,
        robust: opts.robust.loss(),
        gel_contact: opts.gel_contact,
        first_contact_push: opts.first_contact_push,
        consistency: (opts.tactile_check_deg > 0.0).then(|| touchtrack_track::TactileConsistency {
            threshold: opts.tactile_check_deg.to_radians(),
            inflation: opts.tactile_check_inflation,
            ..Default::default()
        }),
    };
    let learned_sigma = model
        .as_deref()
        .is_some_and(|m| m.transform.config.uncertainty.is_some());
    let learned = TactileSigma::Learned {
        pairs_per_step: DEFAULT_TACTILE_WINDOW.1 - DEFAULT_TACTILE_WINDOW.0,
    };
    let sigma = match opts.tactile_sigma {
        SigmaChoice::Auto if learned_sigma => learned,
        SigmaChoice::Learned => learned,
        SigmaChoice::Auto | SigmaChoice::Model => TactileSigma::Model(opts.sigma_scale),
        SigmaChoice::Paper => TactileSigma::Paper,
    };
    anyhow::ensure!(
        !matches!(sigma, TactileSigma::Learned { .. })
            || opts.sigma_scale == touchtrack_track::DEFAULT_SIGMA_SCALE,
        "--sigma-scale {} scales the per-class σ of `--tactile-sigma model`, but this model \
         reports its own σ per pair (its uncertainty head, `--tactile-sigma auto` / `learned`): \
         pass `--tactile-sigma model` to use the scale, or scale the learnt σ with the tactile \
         temperature of a fitted θ (`--params`)",
        opts.sigma_scale
    );
    Ok(Prepared {
        model,
        selection,
        perceived,
        sigma,
        settings,
    })
}

impl Prepared {
    /// Tracks every perceived recording (of `subset`, or all) in every mode with θ (per
    /// recording: `params` picks it, e.g. by shape), in parallel, scoring the marginals or
    /// not; per job the recording's index and the run (or its error), in recording-then-mode
    /// order.
    pub fn track(
        &self,
        modes: &[Mode],
        params: &(dyn Fn(&Recording) -> TrackerParams + Sync),
        subset: Option<&[usize]>,
        marginals: Marginals,
        pb: &indicatif::ProgressBar,
    ) -> Vec<(usize, std::result::Result<SequenceRun, String>)> {
        let seqs = &self.selection.recordings;
        let jobs: Vec<(usize, Mode)> = (0..seqs.len())
            .filter(|&i| self.perceived[i].is_ok() && subset.is_none_or(|s| s.contains(&i)))
            .flat_map(|i| modes.iter().map(move |m| (i, *m)))
            .collect();
        jobs.par_iter()
            .map(|&(i, m)| {
                let r = self
                    .run_one(i, m, &params(&seqs[i]), marginals)
                    .map(|(run, _)| run);
                pb.inc(1);
                pb.set_message(format!("{} {}", seqs[i].id, m.name()));
                (i, r)
            })
            .collect()
    }

    /// Tracks the recordings in `subset` in `mode` with θ and differentiates each run's
    /// converged log-RMSE loss with respect to θ's noise multipliers
    /// ([`touchtrack_track::params::log_rmse_sensitivity`]).
    pub fn sensitivities(
        &self,
        mode: Mode,
        params: &TrackerParams,
        subset: &[usize],
    ) -> Vec<std::result::Result<touchtrack_track::params::NoiseSensitivity, String>> {
        let seqs = &self.selection.recordings;
        let jobs: Vec<usize> = subset.iter().copied().filter(|&i| i < seqs.len()).collect();
        jobs.par_iter()
            .map(|&i| {
                // The sensitivity reads the estimate only.
                let (run, tracker) = self.run_one(i, mode, params, Marginals::Skip)?;
                touchtrack_track::params::log_rmse_sensitivity(&tracker, &run.truth)
                    .map_err(|e| format!("{}: sensitivity: {e}", seqs[i].id))
            })
            .collect()
    }

    /// Recording `i` tracked in `mode` with θ (its marginals scored or not), and the tracker
    /// after its last step.
    fn run_one(
        &self,
        i: usize,
        mode: Mode,
        params: &TrackerParams,
        marginals: Marginals,
    ) -> std::result::Result<(SequenceRun, touchtrack_track::Tracker), String> {
        let configure = |c: &mut TrackerConfig, r: &Recording| {
            self.settings.configure(c, r, params);
            c.full_tactile = self.settings.tactile.full_for(mode);
        };
        let p = self.perceived[i].as_ref().map_err(Clone::clone)?;
        let r = &self.selection.recordings[i];
        run_sequence_tracker(
            r,
            p,
            mode,
            self.model.as_ref(),
            self.sigma,
            &configure,
            marginals,
        )
        .map_err(|e| format!("mode {}: {e}", mode.name()))
    }

    /// The learnt mode's per-frame wall time on the recordings `indices` whose images decide
    /// contact: each tracked once more, online through `TouchTracker`, one at a time on one
    /// thread (rayon and the network's kernels confined to it), so nothing else runs while a
    /// frame is timed. `None` without a model or such recordings.
    pub fn time_frames(
        &self,
        params: &(dyn Fn(&Recording) -> TrackerParams + Sync),
        indices: &[usize],
        quiet: bool,
    ) -> Result<Option<(FrameFigures, BTreeMap<String, FrameFigures>)>> {
        let Some(model) = &self.model else {
            return Ok(None);
        };
        let seqs = &self.selection.recordings;
        let timed: Vec<usize> = indices
            .iter()
            .copied()
            .filter(|&i| seqs[i].background.is_none())
            .collect();
        if timed.is_empty() {
            return Ok(None);
        }
        let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build()?;
        let pb = progress_bar(timed.len() as u64, "time frames", quiet)?;
        let mut by_shape: BTreeMap<String, Vec<FrameTimes>> = BTreeMap::new();
        for &i in &timed {
            let r = &seqs[i];
            let mut config = touchtrack_track::eval::tracker_config(r);
            self.settings.configure(&mut config, r, &params(r));
            config.full_tactile = self.settings.tactile.full_for(Mode::Learnt);
            let times = pool
                .install(|| touchtrack_track::eval::time_frames(r, model, self.sigma, config))
                .with_context(|| format!("timing the frames of {}", r.id))?;
            by_shape
                .entry(shape_name(r.shape.kind()).to_string())
                .or_default()
                .push(times);
            pb.inc(1);
        }
        pb.finish_and_clear();
        let all: Vec<&FrameTimes> = by_shape.values().flatten().collect();
        let figures = by_shape
            .iter()
            .map(|(k, v)| (k.clone(), FrameFigures::of(&v.iter().collect::<Vec<_>>())))
            .collect();
        Ok(Some((FrameFigures::of(&all), figures)))
    }

    /// Jobs one [`Prepared::track`] runs.
    pub fn jobs(&self, modes: &[Mode]) -> usize {
        self.perceived.iter().filter(|p| p.is_ok()).count() * modes.len()
    }
}

/// θ from `--params` (`None` without it), refused when it was fitted on a recording to be
/// scored, unless `--allow-overlap`.
pub(crate) fn load_params(
    opts: &RunOptions,
    recordings: &[Recording],
) -> Result<Option<TrackerParamsFile>> {
    let Some(path) = &opts.params else {
        return Ok(None);
    };
    let file = TrackerParamsFile::read(path)?;
    if file.data.kind != "gel" {
        eprintln!(
            "warning: {}: θ was fitted on {}, not gel recordings; its multipliers are applied \
             to every shape",
            path.display(),
            file.data.kind
        );
    }
    let refs: Vec<&Recording> = recordings.iter().collect();
    let seen = file.overlap(&refs);
    if !seen.is_empty() && !opts.allow_overlap {
        let names: Vec<&str> = seen.iter().take(5).map(|r| r.id.as_str()).collect();
        bail!(
            "{}: θ was fitted or validated on {} of the {} recordings to report on ({}{}): \
             score another split or dataset, or pass --allow-overlap",
            path.display(),
            seen.len(),
            recordings.len(),
            names.join(", "),
            if seen.len() > 5 { ", …" } else { "" }
        );
    }
    Ok(Some(file))
}

/// Loads the model, perceives every sequence once and runs each mode on each.
pub fn run_modes(opts: &RunOptions, modes: &[Mode]) -> Result<(Vec<SequenceRun>, Selection)> {
    let prepared = prepare(opts, modes)?;
    let file = load_params(opts, &prepared.selection.recordings)?;
    let params = |r: &Recording| match &file {
        Some(f) => f.for_shape(shape_name(r.shape.kind())).clone(),
        None => TrackerParams::default(),
    };
    let pb = progress_bar(prepared.jobs(modes) as u64, "track", opts.json)?;
    let results = prepared.track(modes, &params, None, Marginals::Score, &pb);
    let fitted = file.as_ref().map(|f| f.params_by_shape());
    pb.finish_and_clear();
    let tracked: Vec<usize> = results
        .iter()
        .filter(|(_, r)| r.is_ok())
        .map(|(i, _)| *i)
        .collect();
    let timing = match modes.contains(&Mode::Learnt) && !opts.skip_frame_timing {
        true => prepared.time_frames(&params, &tracked, opts.json)?,
        false => None,
    };
    let Prepared {
        model,
        mut selection,
        perceived,
        ..
    } = prepared;
    let (runs, perceived) = keep_scored(&mut selection, perceived, results)?;
    selection.perception = perception_checks(&selection.recordings, &perceived);
    selection.frame_timing = timing;
    selection.params = fitted;
    if let (Some(m), true) = (model.as_deref(), modes.contains(&Mode::Learnt)) {
        selection.calibration = calibration_by_shape(&selection.recordings, &perceived, m)?;
    }
    Ok((runs, selection))
}

/// One recording that could not be tracked, and why.
#[derive(Clone, Debug, serde::Serialize)]
pub struct FailedRecording {
    /// Its id.
    pub id: String,
    /// Its file.
    pub file: String,
    /// The error.
    pub error: String,
}

/// Keeps the recordings every mode tracked (a recording scored in some modes only would skew
/// the comparison between them) and moves the others, with their error, to
/// `selection.failed`; refuses when none is left.
pub(crate) fn keep_scored(
    selection: &mut Selection,
    perceived: Vec<Result<touchtrack_track::eval::Perceived, String>>,
    results: Vec<(usize, Result<SequenceRun, String>)>,
) -> Result<(Vec<SequenceRun>, Vec<touchtrack_track::eval::Perceived>)> {
    let mut error: BTreeMap<usize, String> = BTreeMap::new();
    for (i, p) in perceived.iter().enumerate() {
        if let Err(e) = p {
            error.insert(i, e.clone());
        }
    }
    for (i, r) in &results {
        if let Err(e) = r {
            error.entry(*i).or_insert_with(|| e.clone());
        }
    }
    let recordings = std::mem::take(&mut selection.recordings);
    if error.len() == recordings.len() {
        let list: Vec<String> = error.values().take(5).cloned().collect();
        bail!(
            "none of the {} recordings could be tracked: {}",
            recordings.len(),
            list.join("; ")
        );
    }
    for (i, e) in &error {
        eprintln!(
            "error: {}: {e} (left out of the figures)",
            recordings[*i].id
        );
    }
    let mut kept_perceived = Vec::new();
    for (i, (rec, p)) in recordings.into_iter().zip(perceived).enumerate() {
        match (error.get(&i), p) {
            (None, Ok(p)) => {
                selection.recordings.push(rec);
                kept_perceived.push(p);
            }
            (e, _) => selection.failed.push(FailedRecording {
                id: rec.id.clone(),
                file: rec.source.display().to_string(),
                error: e.cloned().unwrap_or_default(),
            }),
        }
    }
    let runs = results
        .into_iter()
        .filter(|(i, _)| !error.contains_key(i))
        .filter_map(|(_, r)| r.ok())
        .collect();
    Ok((runs, kept_perceived))
}

/// What perception inferred against what the recordings say, per shape: scores only.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct PerceptionCheck {
    /// Contact frames whose class was inferred where a label exists.
    pub class_frames: usize,
    /// The share of them whose inferred class is the label.
    pub class_agreement: f64,
    /// Frames.
    pub frames: usize,
    /// The share whose detected contact differs from the recording's contact flag.
    pub contact_disagreement: f64,
}

/// [`PerceptionCheck`] per shape of the kept recordings.
pub(crate) fn perception_checks(
    recordings: &[Recording],
    perceived: &[touchtrack_track::eval::Perceived],
) -> BTreeMap<String, PerceptionCheck> {
    let mut sums: BTreeMap<String, [usize; 4]> = BTreeMap::new();
    for (r, p) in recordings.iter().zip(perceived) {
        let e = sums
            .entry(shape_name(r.shape.kind()).to_string())
            .or_default();
        e[0] += p.class_checked[0];
        e[1] += p.class_checked[1];
        e[2] += r.len();
        e[3] += p.contact_disagreements;
    }
    let share = |a: usize, b: usize| if b == 0 { 0.0 } else { a as f64 / b as f64 };
    sums.into_iter()
        .map(|(k, [n, agree, frames, differ])| {
            let check = PerceptionCheck {
                class_frames: n,
                class_agreement: share(agree, n),
                frames,
                contact_disagreement: share(differ, frames),
            };
            (k, check)
        })
        .collect()
}
