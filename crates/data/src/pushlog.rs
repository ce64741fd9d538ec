//! Pushing logs: the pusher's pose, the object's motion capture, optionally the force/torque
//! at the pusher and a contact stream, each a list of timestamped rows on its own clock.
//!
//! Two formats are read, and written (the simulator's round trip):
//! - **MIT Push** (Yu et al. 2016): `{"tip_pose": [[t, x, y, θ], …], "object_pose": [[t, x, y,
//!   θ], …], "ft_wrench": [[t, fx, fy, τz], …]}` — unix seconds, metres, radians, newtons. The
//!   object, the probe and the surface are named only in the file name, so they come from the
//!   caller.
//! - **touchtrack push log**: the same streams plus `"object"` (`{"shape": "rect", "size_m":
//!   [w, h]}`, `{"shape": "disc", "radius_m": r}`, `{"shape": "ellip", "axes_m": [a, b]}` or
//!   `{"shape": "polygon", "vertices_m": [[x, y], …]}`, each with an optional
//!   `"corner_radius_m"`), `"probe_radius_m"`, an optional `"ft_wrench"` and an optional
//!   `"contact": [[t, 0|1], …]`; times in seconds from any origin.
//!
//! A file with an `"object"` key is a push log, otherwise MIT Push. Motion-capture dropouts
//! are simply missing `object_pose` rows. Python's `json.dump` writes `NaN` and `Infinity`,
//! which are not JSON: they are read as non-finite values so the error names the stream and row.

use crate::files::{
    input_error, invalid, non_finite_to_null, short_number, write_atomic, MAX_JSON_BYTES,
};
use crate::{DatasetError, ObjectDescription};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::path::{Path, PathBuf};
use touchtrack_geometry::{ObjectOutline, Pose2};

/// Which format a log file is in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PushLogFormat {
    /// The MIT Push dataset's JSON.
    MitPush,
    /// touchtrack's own pushing-log JSON.
    PushLog,
    /// An MCAP recording's topics (read by `touchtrack-ros`; the object and probe come from
    /// the caller, as for MIT Push).
    Mcap,
    /// A ROS 1 bag's topics (read by `touchtrack-ros`, as MCAP).
    RosBag,
}

impl PushLogFormat {
    /// The name used on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            PushLogFormat::MitPush => "mit-push",
            PushLogFormat::PushLog => "push-log",
            PushLogFormat::Mcap => "mcap",
            PushLogFormat::RosBag => "ros1-bag",
        }
    }
}

/// One timestamped planar pose.
pub type StampedPose = (f64, Pose2);

/// The pose of a stamp-ordered stream at `t`: interpolated between the rows around it (the
/// angle along the short way), the first or last row outside them; `None` when empty.
pub fn pose_at(stream: &[StampedPose], t: f64) -> Option<Pose2> {
    let k = stream.partition_point(|p| p.0 <= t);
    match (k.checked_sub(1).map(|i| &stream[i]), stream.get(k)) {
        (Some(a), Some(b)) if b.0 > a.0 => {
            let s = (t - a.0) / (b.0 - a.0);
            let dth = touchtrack_geometry::wrap_angle(b.1.theta - a.1.theta);
            Some(Pose2::new(
                a.1.x + s * (b.1.x - a.1.x),
                a.1.y + s * (b.1.y - a.1.y),
                touchtrack_geometry::wrap_angle(a.1.theta + s * dth),
            ))
        }
        (Some(a), _) => Some(a.1),
        (None, b) => b.map(|b| b.1),
    }
}

/// A pushing log as recorded: every stream on its own timeline.
#[derive(Clone, Debug, PartialEq)]
pub struct PushLog {
    /// The file it was read from.
    pub path: PathBuf,
    /// Its format.
    pub format: PushLogFormat,
    /// The object, when the file names it.
    pub object: Option<ObjectDescription>,
    /// The probe radius (m), when the file gives it.
    pub probe_radius: Option<f64>,
    /// The pusher tip pose (world).
    pub tip: Vec<StampedPose>,
    /// The object pose from motion capture (world); dropouts are missing rows.
    pub object_pose: Vec<StampedPose>,
    /// Force/torque at the probe `[fx, fy, τz]` (empty when not recorded).
    pub wrench: Vec<(f64, [f64; 3])>,
    /// Recorded contact flags, when given.
    pub contact: Option<Vec<(f64, bool)>>,
}

/// The stream names, as the files spell them.
pub const TIP_POSE: &str = "tip_pose";
/// Motion capture of the object.
pub const OBJECT_POSE: &str = "object_pose";
/// Force/torque at the probe.
pub const FT_WRENCH: &str = "ft_wrench";
/// Contact flags.
pub const CONTACT: &str = "contact";

/// Reads a log in either format (detected from its keys).
pub fn read_push_log(path: &Path) -> Result<PushLog, DatasetError> {
    let text = touchtrack_io::read_input_text(path, MAX_JSON_BYTES).map_err(input_error)?;
    let text = text.strip_prefix('\u{feff}').unwrap_or(&text);
    let value: Value =
        serde_json::from_str(&non_finite_to_null(text)).map_err(|source| DatasetError::Json {
            path: path.to_path_buf(),
            source,
        })?;
    let Value::Object(map) = &value else {
        return Err(invalid(
            path,
            "expected a JSON object with tip_pose and object_pose",
        ));
    };
    let format = if map.contains_key("object") {
        PushLogFormat::PushLog
    } else {
        PushLogFormat::MitPush
    };
    let (object, probe_radius) = match format {
        PushLogFormat::PushLog => {
            let (object, r) = object_and_probe(path, map)?;
            (Some(object), Some(r))
        }
        _ => (None, None),
    };
    let rows =
        |name: &str, width: usize, required: bool| -> Result<Vec<(f64, Vec<f64>)>, DatasetError> {
            match map.get(name) {
                None if !required => Ok(Vec::new()),
                None => Err(invalid(path, format!("has no \"{name}\" stream"))),
                Some(v) => stream_rows(v, width)
                    .map_err(|p| invalid(path, format!("stream \"{name}\": {p}"))),
            }
        };
    let pose = |r: Vec<(f64, Vec<f64>)>| -> Vec<StampedPose> {
        r.into_iter()
            .map(|(t, v)| (t, Pose2::new(v[0], v[1], v[2])))
            .collect()
    };
    let tip = pose(rows(TIP_POSE, 4, true)?);
    let object_pose = pose(rows(OBJECT_POSE, 4, true)?);
    let wrench: Vec<(f64, [f64; 3])> = rows(FT_WRENCH, 4, false)?
        .into_iter()
        .map(|(t, v)| (t, [v[0], v[1], v[2]]))
        .collect();
    let contact = match map.contains_key(CONTACT) {
        true => Some(contact_flags(path, rows(CONTACT, 2, true)?)?),
        false => None,
    };
    for (name, len) in [(TIP_POSE, tip.len()), (OBJECT_POSE, object_pose.len())] {
        if len == 0 {
            return Err(invalid(path, format!("stream \"{name}\" is empty")));
        }
    }
    if map.contains_key(FT_WRENCH) && wrench.is_empty() {
        return Err(invalid(
            path,
            "stream \"ft_wrench\" is empty (leave it out when there is no force sensor)",
        ));
    }
    check_streams(&tip, &object_pose, &wrench).map_err(|p| invalid(path, p))?;
    Ok(PushLog {
        path: path.to_path_buf(),
        format,
        object,
        probe_radius,
        tip,
        object_pose,
        wrench,
        contact,
    })
}

/// A push log's object and probe radius.
fn object_and_probe(
    path: &Path,
    map: &serde_json::Map<String, Value>,
) -> Result<(ObjectDescription, f64), DatasetError> {
    let object: ObjectDescription = serde_json::from_value(map["object"].clone())
        .map_err(|e| invalid(path, format!("\"object\": {e}")))?;
    object
        .outline()
        .map_err(|e| invalid(path, format!("\"object\": {e}")))?;
    if let Some(field) = object.gel_only_field() {
        return Err(invalid(
            path,
            format!("\"object\": {field} belongs to a gel dataset's object.json, not a push log"),
        ));
    }
    let r = map
        .get("probe_radius_m")
        .ok_or_else(|| invalid(path, "a push log needs \"probe_radius_m\""))?
        .as_f64()
        .filter(|r| r.is_finite() && *r >= 0.0)
        .ok_or_else(|| invalid(path, "\"probe_radius_m\" must be a number ≥ 0"))?;
    Ok((object, r))
}

/// The contact stream's rows as flags (each 0 or 1).
fn contact_flags(
    path: &Path,
    rows: Vec<(f64, Vec<f64>)>,
) -> Result<Vec<(f64, bool)>, DatasetError> {
    if let Some(k) = rows.iter().position(|(_, v)| v[0] != 0.0 && v[0] != 1.0) {
        return Err(invalid(
            path,
            format!(
                "stream \"contact\": row {k}: the flag must be 0 or 1, got {}",
                rows[k].1[0]
            ),
        ));
    }
    Ok(rows.into_iter().map(|(t, v)| (t, v[0] == 1.0)).collect())
}

/// The checks [`read_push_log`] makes on a log's streams, for logs read from other
/// containers: both pose streams non-empty, and magnitudes, rates and jumps a tabletop push
/// can have (the problem names the stream and row).
pub fn check_push_log_streams(log: &PushLog) -> Result<(), String> {
    for (name, len) in [
        (TIP_POSE, log.tip.len()),
        (OBJECT_POSE, log.object_pose.len()),
    ] {
        if len == 0 {
            return Err(format!("stream \"{name}\" is empty"));
        }
    }
    check_streams(&log.tip, &log.object_pose, &log.wrench)
}

/// The rows of one stream: arrays of `width` finite numbers, times strictly increasing.
/// Largest |x|, |y| of a pose row (m): a pushing rig spans metres.
pub const MAX_LOG_POSITION_M: f64 = 100.0;
/// Largest |f| of a force row (N) and |τ| (N·m): far beyond any F/T sensor that pushes blocks.
pub const MAX_LOG_FORCE_N: f64 = 1e4;
/// Fastest a pusher or object may move between two rows (m/s).
pub const MAX_LOG_SPEED_M_S: f64 = 10.0;
/// Longest median time step of the tip stream (s): slower means times are not in seconds.
pub const MAX_LOG_PERIOD_S: f64 = 0.5;
/// Shortest median time step of any stream (s): faster than 100 kHz means another unit.
pub const MIN_LOG_PERIOD_S: f64 = 1e-5;

/// Refuses streams whose magnitudes, rates or jumps cannot be a tabletop push in metres,
/// radians, newtons and seconds, saying which row and what looks wrong.
fn check_streams(
    tip: &[StampedPose],
    object: &[StampedPose],
    wrench: &[(f64, [f64; 3])],
) -> Result<(), String> {
    for (name, poses) in [(TIP_POSE, tip), (OBJECT_POSE, object)] {
        let is_tip = name == TIP_POSE;
        if let Some(k) = poses
            .iter()
            .position(|(_, p)| p.x.abs() > MAX_LOG_POSITION_M || p.y.abs() > MAX_LOG_POSITION_M)
        {
            let p = poses[k].1;
            return Err(format!(
                "stream \"{name}\": row {k} is at ({}, {}) m, beyond {MAX_LOG_POSITION_M} m: a \
                 corrupt row, or positions not in metres",
                short_number(p.x),
                short_number(p.y)
            ));
        }
        let times: Vec<f64> = poses.iter().map(|r| r.0).collect();
        check_period(name, &times, is_tip)?;
        // Motion capture may glitch for a frame (a swapped marker); the robot's own
        // kinematics may not.
        for k in (1..poses.len()).filter(|_| is_tip) {
            let (t0, a) = poses[k - 1];
            let (t1, b) = poses[k];
            let speed = (b.translation() - a.translation()).norm() / (t1 - t0);
            if speed > MAX_LOG_SPEED_M_S {
                return Err(format!(
                    "stream \"{name}\": row {k} moves {} m in {} s ({} m/s, more than \
                     {MAX_LOG_SPEED_M_S} m/s): a corrupt row, or times not in seconds",
                    short_number((b.translation() - a.translation()).norm()),
                    short_number(t1 - t0),
                    short_number(speed)
                ));
            }
        }
    }
    if let Some(k) = wrench.iter().position(|(_, w)| {
        w[0].abs() > MAX_LOG_FORCE_N || w[1].abs() > MAX_LOG_FORCE_N || w[2].abs() > MAX_LOG_FORCE_N
    }) {
        let w = wrench[k].1;
        return Err(format!(
            "stream \"{FT_WRENCH}\": row {k} is ({}, {}, {}), beyond {MAX_LOG_FORCE_N} N: a \
             corrupt row, or force not in newtons",
            short_number(w[0]),
            short_number(w[1]),
            short_number(w[2])
        ));
    }
    if !wrench.is_empty() {
        let times: Vec<f64> = wrench.iter().map(|r| r.0).collect();
        check_period(FT_WRENCH, &times, false)?;
    }
    Ok(())
}

/// The median step of `times` must be a plausible sensor period in seconds.
fn check_period(name: &str, times: &[f64], is_tip: bool) -> Result<(), String> {
    if times.len() < 2 {
        return Ok(());
    }
    let mut steps: Vec<f64> = times.windows(2).map(|w| w[1] - w[0]).collect();
    steps.sort_by(f64::total_cmp);
    let median = steps[steps.len() / 2];
    let unit_hint = if (1.0..=1000.0).contains(&median) {
        " (timestamps in milliseconds?)"
    } else if median > 1000.0 {
        " (timestamps in micro- or nanoseconds?)"
    } else {
        ""
    };
    if is_tip && median > MAX_LOG_PERIOD_S {
        return Err(format!(
            "stream \"{name}\": the median time step is {} s ({} Hz), longer than \
             {MAX_LOG_PERIOD_S} s: times must be in seconds{unit_hint}",
            short_number(median),
            short_number(1.0 / median)
        ));
    }
    if median < MIN_LOG_PERIOD_S {
        return Err(format!(
            "stream \"{name}\": the median time step is {} s, faster than 100 kHz: times \
             must be in seconds",
            short_number(median)
        ));
    }
    Ok(())
}

fn stream_rows(v: &Value, width: usize) -> Result<Vec<(f64, Vec<f64>)>, String> {
    let Value::Array(rows) = v else {
        return Err("expected a list of rows".into());
    };
    let mut out: Vec<(f64, Vec<f64>)> = Vec::with_capacity(rows.len());
    for (k, row) in rows.iter().enumerate() {
        let Value::Array(cells) = row else {
            return Err(format!("row {k} is not a list"));
        };
        if cells.len() != width {
            return Err(format!(
                "row {k} has {} values, expected {width} (t and {} more)",
                cells.len(),
                width - 1
            ));
        }
        let mut values = Vec::with_capacity(width);
        for (c, cell) in cells.iter().enumerate() {
            match cell {
                Value::Number(n) => match n.as_f64().filter(|x| x.is_finite()) {
                    Some(x) => values.push(x),
                    None => return Err(format!("row {k}, column {c}: {n} is not a finite number")),
                },
                Value::Null => {
                    return Err(format!(
                        "row {k}, column {c} is not finite (NaN, Infinity or null)"
                    ))
                }
                other => return Err(format!("row {k}, column {c}: {other} is not a number")),
            }
        }
        let t = values[0];
        if let Some((prev, _)) = out.last() {
            if t <= *prev {
                let what = if t == *prev { "duplicate" } else { "unsorted" };
                return Err(format!(
                    "row {k}: time {} is not after row {}'s {} ({what} timestamps)",
                    short_number(t),
                    k - 1,
                    short_number(*prev)
                ));
            }
        }
        out.push((t, values[1..].to_vec()));
    }
    Ok(out)
}

/// `NaN`, `Infinity` and `-Infinity` tokens outside strings replaced by `null`.
/// Largest distance from the centroid to the outline (m) an object may have.
pub const MAX_OBJECT_RADIUS_M: f64 = 2.0;
/// Smallest distance from the centroid to the outline (m) an object may have.
pub const MIN_OBJECT_INRADIUS_M: f64 = 5e-4;

/// What [`check_setup`] found that is odd but trackable (each also printed by the caller).
pub type SetupWarnings = Vec<String>;

/// Checks the object, the probe and the log against each other before tracking: the object
/// must be table-sized ([`MIN_OBJECT_INRADIUS_M`] to [`MAX_OBJECT_RADIUS_M`] from its
/// centroid to its outline), its frame's origin must lie within its circumscribed circle
/// (vertices given in the motion-capture marker's frame), and the probe no larger than the
/// object (refused). The probe's distance to the motion-captured outline is then checked:
/// a probe that never comes within max(20 mm, half the object's radius) of the outline, or
/// that sinks deeper than half its inradius into it, is warned about (a wrong size, unit or
/// frame, or a motion-capture offset).
pub fn check_setup(
    log: &PushLog,
    outline: &ObjectOutline,
    probe_radius: f64,
) -> Result<SetupWarnings, String> {
    let mm = |v: f64| short_number((v * 1e3 * 10.0).round() / 10.0);
    let centroid = outline.centroid();
    let boundary = outline.boundary(256);
    let radius = boundary
        .iter()
        .map(|p| (p - centroid).norm())
        .fold(0.0, f64::max);
    let inradius = -outline.sdf(&centroid);
    if radius.is_nan() || radius > MAX_OBJECT_RADIUS_M {
        return Err(format!(
            "the object reaches {} m from its centroid, more than {MAX_OBJECT_RADIUS_M} m: \
             sizes must be in metres",
            short_number(radius)
        ));
    }
    if inradius.is_nan() || inradius < MIN_OBJECT_INRADIUS_M {
        return Err(format!(
            "the object is {} mm from its centroid to its nearest side, less than {} mm: \
             sizes must be in metres (a zero or tiny axis?)",
            short_number(inradius.max(0.0) * 1e3),
            MIN_OBJECT_INRADIUS_M * 1e3
        ));
    }
    if centroid.norm() > radius {
        return Err(format!(
            "the object's centroid is {} mm from its frame's origin, farther than the object \
             reaches ({} mm): the vertices must be in the object's (motion-capture) frame",
            mm(centroid.norm()),
            mm(radius)
        ));
    }
    if probe_radius > radius {
        return Err(format!(
            "the probe radius {} mm is larger than the object ({} mm from its centroid to its \
             farthest point): probe radius in metres?",
            mm(probe_radius),
            mm(radius)
        ));
    }
    Ok(probe_distance_warnings(
        log,
        outline,
        probe_radius,
        radius,
        inradius,
    ))
}

/// The probe against the motion-captured outline (see [`check_setup`]).
fn probe_distance_warnings(
    log: &PushLog,
    outline: &ObjectOutline,
    probe_radius: f64,
    radius: f64,
    inradius: f64,
) -> SetupWarnings {
    let mm = |v: f64| short_number((v * 1e3 * 10.0).round() / 10.0);
    let mut j = 0;
    let mut gaps: Vec<f64> = Vec::new();
    for (t, tip) in &log.tip {
        while j + 1 < log.object_pose.len() && log.object_pose[j + 1].0 <= *t {
            j += 1;
        }
        let (to, object) = log.object_pose[j];
        if (to - t).abs() > 0.1 {
            continue;
        }
        let local = object.transform_to(&tip.translation());
        gaps.push(outline.sdf(&local) - probe_radius);
    }
    let mut out = Vec::new();
    if gaps.is_empty() {
        return out;
    }
    let closest = gaps.iter().copied().fold(f64::INFINITY, f64::min);
    let far = (0.5 * radius).max(0.02);
    if closest > far {
        out.push(format!(
            "the probe never comes within {} mm of the motion-captured object (closest {} \
             mm): wrong object size, probe radius, units or frames?",
            mm(far),
            mm(closest)
        ));
    }
    if closest < -0.5 * inradius {
        out.push(format!(
            "the probe sinks {} mm into the motion-captured object (half its inradius is {} \
             mm): object or probe too large, or a motion-capture offset?",
            mm(-closest),
            mm(0.5 * inradius)
        ));
    }
    out
}

fn pose_rows(poses: &[StampedPose]) -> Vec<[f64; 4]> {
    poses.iter().map(|(t, p)| [*t, p.x, p.y, p.theta]).collect()
}

/// Writes `log` in `format` (atomically). MIT Push keeps only its three streams.
pub fn write_push_log(
    path: &Path,
    log: &PushLog,
    format: PushLogFormat,
) -> Result<(), DatasetError> {
    if matches!(format, PushLogFormat::Mcap | PushLogFormat::RosBag) {
        return Err(invalid(
            path,
            "MCAP recordings and ROS bags are written by touchtrack-ros, not as JSON",
        ));
    }
    let mut map = serde_json::Map::new();
    if format == PushLogFormat::PushLog {
        let object = log
            .object
            .as_ref()
            .ok_or_else(|| invalid(path, "a push log needs its object"))?;
        map.insert(
            "object".into(),
            serde_json::to_value(object).map_err(|e| invalid(path, e.to_string()))?,
        );
        map.insert(
            "probe_radius_m".into(),
            log.probe_radius.unwrap_or(0.0).into(),
        );
    }
    map.insert(TIP_POSE.into(), rows_json(&pose_rows(&log.tip)));
    map.insert(OBJECT_POSE.into(), rows_json(&pose_rows(&log.object_pose)));
    if !log.wrench.is_empty() {
        let rows: Vec<[f64; 4]> = log
            .wrench
            .iter()
            .map(|(t, w)| [*t, w[0], w[1], w[2]])
            .collect();
        map.insert(FT_WRENCH.into(), rows_json(&rows));
    }
    if let (PushLogFormat::PushLog, Some(c)) = (format, &log.contact) {
        let rows: Vec<[f64; 2]> = c
            .iter()
            .map(|(t, f)| [*t, f64::from(u8::from(*f))])
            .collect();
        map.insert(CONTACT.into(), rows_json(&rows));
    }
    let bytes =
        serde_json::to_vec(&Value::Object(map)).map_err(|e| invalid(path, e.to_string()))?;
    write_atomic(path, &bytes)
}

/// Plain number rows as JSON (they always serialise).
fn rows_json<const N: usize>(rows: &[[f64; N]]) -> Value {
    Value::Array(
        rows.iter()
            .map(|r| Value::Array(r.iter().map(|x| (*x).into()).collect()))
            .collect(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn poses_interpolate_the_short_way_round_and_hold_at_the_ends() {
        let s = vec![
            (0.0, Pose2::new(0.0, 0.0, 3.1)),
            (1.0, Pose2::new(1.0, 2.0, -3.1)),
        ];
        let p = pose_at(&s, 0.5).expect("a pose");
        assert!((p.x - 0.5).abs() < 1e-12 && (p.y - 1.0).abs() < 1e-12);
        assert!(
            p.theta.abs() > 3.1,
            "through ±π, not through 0: {}",
            p.theta
        );
        assert_eq!(pose_at(&s, 2.0), Some(s[1].1));
        assert_eq!(pose_at(&s, -1.0), Some(s[0].1));
        assert_eq!(pose_at(&[], 0.0), None);
    }

    fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    const GOOD: &str = r#"{"tip_pose": [[0.0, 0, 0, 0], [0.01, 0.001, 0, 0]],
        "object_pose": [[0.002, 0.05, 0, 0]], "ft_wrench": [[0.0, 0, 0, 0]]}"#;

    #[test]
    fn mit_push_reads_and_round_trips() {
        let dir = tempfile::tempdir().unwrap();
        let p = write(dir.path(), "a.json", GOOD);
        let log = read_push_log(&p).unwrap();
        assert_eq!(log.format, PushLogFormat::MitPush);
        assert_eq!(
            (log.tip.len(), log.object_pose.len(), log.wrench.len()),
            (2, 1, 1)
        );
        let q = dir.path().join("b.json");
        write_push_log(&q, &log, PushLogFormat::MitPush).unwrap();
        let back = read_push_log(&q).unwrap();
        assert_eq!(back.tip, log.tip);
        assert_eq!(back.wrench, log.wrench);
    }

    #[test]
    fn push_log_with_a_polygon_round_trips() {
        let dir = tempfile::tempdir().unwrap();
        let text = r#"{"object": {"shape": "polygon", "vertices_m": [[0,0],[0.1,0],[0,0.1]],
            "corner_radius_m": 0.002}, "probe_radius_m": 0.00475,
            "tip_pose": [[1.5, 0, 0, 0]], "object_pose": [[1.5, 0.05, 0, 0]],
            "contact": [[1.5, 0], [1.6, 1]]}"#;
        let p = write(dir.path(), "a.json", text);
        let log = read_push_log(&p).unwrap();
        assert_eq!(log.format, PushLogFormat::PushLog);
        assert_eq!(log.probe_radius, Some(0.00475));
        assert_eq!(log.contact, Some(vec![(1.5, false), (1.6, true)]));
        let outline = log.object.as_ref().unwrap().outline().unwrap();
        assert_eq!(outline.corner_radius(), 0.002);
        let q = dir.path().join("b.json");
        write_push_log(&q, &log, PushLogFormat::PushLog).unwrap();
        assert_eq!(
            read_push_log(&q).unwrap(),
            PushLog {
                path: q.clone(),
                ..log
            }
        );
    }

    #[test]
    fn bad_streams_name_the_stream_and_row() {
        let dir = tempfile::tempdir().unwrap();
        let cases = [
            (
                r#"{"tip_pose": [], "object_pose": [[0,0,0,0]]}"#,
                "\"tip_pose\" is empty",
            ),
            (r#"{"tip_pose": [[0,0,0,0]]}"#, "no \"object_pose\""),
            (
                r#"{"tip_pose": [[0,0,0,0],[0,1,0,0]], "object_pose": [[0,0,0,0]]}"#,
                "duplicate",
            ),
            (
                r#"{"tip_pose": [[1,0,0,0],[0,1,0,0]], "object_pose": [[0,0,0,0]]}"#,
                "unsorted",
            ),
            (
                r#"{"tip_pose": [[0,0,0,0]], "object_pose": [[0,NaN,0,0]]}"#,
                "\"object_pose\": row 0, column 1 is not finite",
            ),
            (
                r#"{"tip_pose": [[0,0,0]], "object_pose": [[0,0,0,0]]}"#,
                "row 0 has 3 values",
            ),
            (
                r#"{"tip_pose": [[0,0,0,0]], "object_pose": [[0,0,0,0]], "ft_wrench": []}"#,
                "\"ft_wrench\" is empty",
            ),
            (
                r#"{"object": {"shape": "polygon", "vertices_m": [[0,0],[1,1]]}, "probe_radius_m": 0.01, "tip_pose": [[0,0,0,0]], "object_pose": [[0,0,0,0]]}"#,
                "at least 3 vertices",
            ),
        ];
        for (i, (text, want)) in cases.iter().enumerate() {
            let p = write(dir.path(), &format!("bad{i}.json"), text);
            let err = read_push_log(&p).unwrap_err().to_string();
            assert!(
                err.contains(want) && err.contains(&format!("bad{i}.json")),
                "{err}"
            );
        }
    }

    #[test]
    fn non_finite_tokens_in_strings_are_left_alone() {
        assert_eq!(
            non_finite_to_null(r#"["NaN", NaN, -Infinity]"#),
            r#"["NaN", null, null]"#
        );
    }
}
