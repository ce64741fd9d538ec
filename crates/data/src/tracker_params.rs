//! `tracker.json`: a fitted parameter set θ of the tracker, what it was fitted on, and how well.
//!
//! θ holds multipliers of the tracker's defaults rather than absolute σ's, so one file applies
//! to every shape (the quasi-static σ is per step or per second, c² comes from each shape's
//! outline, μ from each shape's friction fit). The file records the recordings it was fitted
//! and validated on by their episode fingerprints, so a report can refuse to score them.

use crate::files::{invalid, read_json};
use crate::splits::fingerprint;
use crate::{DatasetError, PushLog, Recording};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashSet};
use std::path::Path;

/// The `format` field of a `tracker.json`.
pub const TRACKER_PARAMS_FORMAT: &str = "touchtrack-tracker-params";
/// The version this build writes and reads.
pub const TRACKER_PARAMS_VERSION: u32 = 1;

/// Largest (and 1/smallest) multiplier a file may hold: a fit that leaves this range has
/// found a degenerate optimum, not a weight.
pub const MAX_MULTIPLIER: f64 = 1e4;

/// θ: multipliers (all positive, 1 = the default) of the tracker's weights and physics.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrackerParams {
    /// Quasi-static σ per residual row `[x, y, θ]`.
    pub quasi_static: [f64; 3],
    /// SDF (contact-on-surface) σ.
    pub sdf: f64,
    /// Contact-force direction σ (round probe with F/T).
    pub force_direction: f64,
    /// Tactile σ (the temperature; it multiplies the model's own calibrated σ).
    pub tactile: f64,
    /// σ of the gel-contact reading (it multiplies the readout's validated σ).
    #[serde(default = "one")]
    pub gel_contact: f64,
    /// Limit-surface ratio c² of each shape.
    pub limit_surface: f64,
    /// Pusher–object friction μ of the sliding contact.
    pub friction: f64,
    /// σ of the reported marginals per component `[x, y, θ]` (a recalibration: the
    /// estimate does not depend on it).
    #[serde(default = "unit3")]
    pub covariance: [f64; 3],
}

fn unit3() -> [f64; 3] {
    [1.0; 3]
}

fn one() -> f64 {
    1.0
}

impl Default for TrackerParams {
    fn default() -> Self {
        Self {
            quasi_static: [1.0; 3],
            sdf: 1.0,
            force_direction: 1.0,
            tactile: 1.0,
            gel_contact: 1.0,
            limit_surface: 1.0,
            friction: 1.0,
            covariance: [1.0; 3],
        }
    }
}

/// One parameter of θ, by name (for search spaces and tables).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Param {
    /// Quasi-static σ along x.
    QuasiStaticX,
    /// Quasi-static σ along y.
    QuasiStaticY,
    /// Quasi-static σ of the rotation row.
    QuasiStaticTheta,
    /// SDF σ.
    Sdf,
    /// Force-direction σ.
    ForceDirection,
    /// Tactile temperature.
    Tactile,
    /// Gel-contact σ.
    GelContact,
    /// Limit-surface c².
    LimitSurface,
    /// Friction μ.
    Friction,
}

impl Param {
    /// Every parameter, in file order.
    pub const ALL: [Param; 9] = [
        Param::QuasiStaticX,
        Param::QuasiStaticY,
        Param::QuasiStaticTheta,
        Param::Sdf,
        Param::ForceDirection,
        Param::Tactile,
        Param::GelContact,
        Param::LimitSurface,
        Param::Friction,
    ];

    /// Its name in tables.
    pub fn name(self) -> &'static str {
        match self {
            Param::QuasiStaticX => "quasi-static σ x",
            Param::QuasiStaticY => "quasi-static σ y",
            Param::QuasiStaticTheta => "quasi-static σ θ",
            Param::Sdf => "SDF σ",
            Param::ForceDirection => "force-direction σ",
            Param::Tactile => "tactile temperature",
            Param::GelContact => "gel-contact σ",
            Param::LimitSurface => "limit surface c²",
            Param::Friction => "friction μ",
        }
    }
}

impl TrackerParams {
    /// The multiplier of `p`.
    pub fn get(&self, p: Param) -> f64 {
        match p {
            Param::QuasiStaticX => self.quasi_static[0],
            Param::QuasiStaticY => self.quasi_static[1],
            Param::QuasiStaticTheta => self.quasi_static[2],
            Param::Sdf => self.sdf,
            Param::ForceDirection => self.force_direction,
            Param::Tactile => self.tactile,
            Param::GelContact => self.gel_contact,
            Param::LimitSurface => self.limit_surface,
            Param::Friction => self.friction,
        }
    }

    /// A mutable reference to the multiplier of `p`.
    pub fn get_mut(&mut self, p: Param) -> &mut f64 {
        match p {
            Param::QuasiStaticX => &mut self.quasi_static[0],
            Param::QuasiStaticY => &mut self.quasi_static[1],
            Param::QuasiStaticTheta => &mut self.quasi_static[2],
            Param::Sdf => &mut self.sdf,
            Param::ForceDirection => &mut self.force_direction,
            Param::Tactile => &mut self.tactile,
            Param::GelContact => &mut self.gel_contact,
            Param::LimitSurface => &mut self.limit_surface,
            Param::Friction => &mut self.friction,
        }
    }

    /// The first parameter that is not a positive multiplier within `1/MAX..MAX`.
    pub fn check(&self) -> Result<(), String> {
        for (k, v) in self.covariance.iter().enumerate() {
            if !(v.is_finite() && (1.0 / MAX_MULTIPLIER..=MAX_MULTIPLIER).contains(v)) {
                return Err(format!(
                    "covariance[{k}] multiplier is {v}: expected a number in [1e-4, 1e4]"
                ));
            }
        }
        for p in Param::ALL {
            let v = self.get(p);
            if !(v.is_finite() && (1.0 / MAX_MULTIPLIER..=MAX_MULTIPLIER).contains(&v)) {
                return Err(format!(
                    "{} multiplier is {v}: expected a number in [1e-4, 1e4]",
                    p.name()
                ));
            }
        }
        Ok(())
    }
}

/// What θ was fitted on.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FitData {
    /// `gel` (a dataset's splits) or `push-logs`.
    pub kind: String,
    /// The dataset folder or the log files, as given.
    pub source: Vec<String>,
    /// Recordings (ids or files) the search minimised its loss on.
    pub fitted_on: Vec<String>,
    /// Recordings it selected and stopped on.
    pub validated_on: Vec<String>,
    /// Episode fingerprints (hex) of both, for the overlap refusal.
    pub fingerprints: Vec<String>,
    /// The rig calibration the push logs were brought through before fitting, as given
    /// (`fit --calib`); θ fits logs tracked the same way.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub calibration: Option<String>,
}

/// One round of the search.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FitRound {
    /// The shape it fitted (`None`: every recording).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shape: Option<String>,
    /// θ after the round.
    pub params: TrackerParams,
    /// Loss on the fit recordings.
    pub fit_loss: f64,
    /// Loss on the validation recordings.
    pub validation_loss: f64,
}

/// A `tracker.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrackerParamsFile {
    /// [`TRACKER_PARAMS_FORMAT`].
    pub format: String,
    /// [`TRACKER_PARAMS_VERSION`].
    pub version: u32,
    /// θ for any shape `by_shape` does not name (and for push logs).
    pub params: TrackerParams,
    /// θ fitted per shape (by shape name: `disc`, `rect`, `ellip` …).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub by_shape: BTreeMap<String, TrackerParams>,
    /// The search method and objective, in words.
    pub method: String,
    /// What it was fitted on.
    pub data: FitData,
    /// Validation loss of the defaults (θ = 1).
    pub default_validation_loss: f64,
    /// Validation loss of θ.
    pub validation_loss: f64,
    /// The search's rounds.
    pub rounds: Vec<FitRound>,
    /// Wall time of the fit (s).
    pub seconds: f64,
}

impl TrackerParamsFile {
    /// Reads and checks a `tracker.json`.
    pub fn read(path: &Path) -> Result<TrackerParamsFile, DatasetError> {
        let f: TrackerParamsFile = read_json(path)?;
        if f.format != TRACKER_PARAMS_FORMAT {
            return Err(invalid(
                path,
                format!(
                    "format is {:?}, expected {TRACKER_PARAMS_FORMAT:?} (a file from `touchtrack fit`)",
                    f.format
                ),
            ));
        }
        if f.version != TRACKER_PARAMS_VERSION {
            return Err(invalid(
                path,
                format!(
                    "version {} — this build reads version {TRACKER_PARAMS_VERSION}: refit it",
                    f.version
                ),
            ));
        }
        f.params.check().map_err(|e| invalid(path, e))?;
        for (shape, p) in &f.by_shape {
            p.check()
                .map_err(|e| invalid(path, format!("by_shape.{shape}: {e}")))?;
        }
        Ok(f)
    }

    /// θ for the shape named `shape`.
    pub fn for_shape(&self, shape: &str) -> &TrackerParams {
        self.by_shape.get(shape).unwrap_or(&self.params)
    }

    /// Every θ the file holds, by shape name (`"*"`: any other shape).
    pub fn params_by_shape(&self) -> BTreeMap<String, TrackerParams> {
        let mut out = self.by_shape.clone();
        out.insert("*".into(), self.params.clone());
        out
    }

    /// Serialised, pretty.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).unwrap_or_default()
    }

    /// The recordings among `recordings` that share an episode with what θ was fitted or
    /// validated on.
    pub fn overlap<'a>(&self, recordings: &[&'a Recording]) -> Vec<&'a Recording> {
        let seen = self.seen();
        recordings
            .iter()
            .filter(|r| prints_of(r).iter().any(|p| seen.contains(p)))
            .copied()
            .collect()
    }

    /// Whether `log` is one θ was fitted or validated on.
    pub fn saw_log(&self, log: &PushLog) -> bool {
        self.seen().contains(&log_fingerprint(log))
    }

    fn seen(&self) -> HashSet<String> {
        self.data.fingerprints.iter().cloned().collect()
    }
}

/// The fingerprint (hex) of a push log: its motion-capture poses, wherever the file lives.
pub fn log_fingerprint(log: &PushLog) -> String {
    let poses: Vec<[f64; 3]> = log
        .object_pose
        .iter()
        .map(|(t, p)| [*t, p.x, p.y])
        .chain(log.object_pose.iter().map(|(_, p)| [p.theta, 0.0, 0.0]))
        .collect();
    format!("{:016x}", fingerprint(&poses))
}

/// A recording's fingerprints (hex): its contact episodes' and its whole object trajectory's
/// (a recording without contact has only the latter).
fn prints_of(r: &Recording) -> Vec<String> {
    let whole: Vec<[f64; 3]> = r.object.iter().map(|p| [p.x, p.y, p.theta]).collect();
    r.episode_fingerprints
        .iter()
        .copied()
        .chain([fingerprint(&whole)])
        .map(|p| format!("{p:016x}"))
        .collect()
}

/// The fingerprints (hex) of recordings: their contact episodes and whole trajectories.
pub fn recording_fingerprints(recordings: &[&Recording]) -> Vec<String> {
    let mut v: Vec<String> = recordings.iter().flat_map(|r| prints_of(r)).collect();
    v.sort();
    v.dedup();
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    fn file() -> TrackerParamsFile {
        TrackerParamsFile {
            format: TRACKER_PARAMS_FORMAT.into(),
            version: TRACKER_PARAMS_VERSION,
            params: TrackerParams {
                sdf: 0.5,
                ..Default::default()
            },
            by_shape: BTreeMap::new(),
            method: "test".into(),
            data: FitData::default(),
            default_validation_loss: 1.0,
            validation_loss: 0.5,
            rounds: Vec::new(),
            seconds: 0.0,
        }
    }

    #[test]
    fn round_trips_and_refuses_bad_files() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("tracker.json");
        std::fs::write(&p, file().to_json()).unwrap();
        assert_eq!(TrackerParamsFile::read(&p).unwrap(), file());
        for (edit, want) in [
            (r#""format": "touchtrack-tracker-params""#, "format"),
            (r#""sdf": 0.5"#, "SDF σ"),
            (r#""version": 1"#, "version"),
        ] {
            let bad = match want {
                "format" => r#""format": "other""#,
                "version" => r#""version": 9"#,
                _ => r#""sdf": -2.0"#,
            };
            std::fs::write(&p, file().to_json().replace(edit, bad)).unwrap();
            let e = TrackerParamsFile::read(&p).unwrap_err().to_string();
            assert!(e.contains(want) && e.contains("tracker.json"), "{e}");
        }
        std::fs::write(&p, "{\"format\": ").unwrap();
        assert!(TrackerParamsFile::read(&p).is_err());
    }

    #[test]
    fn get_and_get_mut_agree_for_every_param() {
        let mut t = TrackerParams::default();
        for (k, p) in Param::ALL.into_iter().enumerate() {
            *t.get_mut(p) = 2.0 + k as f64;
        }
        for (k, p) in Param::ALL.into_iter().enumerate() {
            assert_eq!(t.get(p), 2.0 + k as f64, "{}", p.name());
        }
        assert!(t.check().is_ok());
    }
}
