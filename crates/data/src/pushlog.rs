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

use crate::files::{invalid, io_error, write_atomic};
use crate::{parse_shape, DatasetError};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::path::{Path, PathBuf};
use touchtrack_geometry::{ObjectOutline, OutlineBase, Polygon, Pose2, Vector2};

/// Which format a log file is in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PushLogFormat {
    /// The MIT Push dataset's JSON.
    MitPush,
    /// touchtrack's own pushing-log JSON.
    PushLog,
}

impl PushLogFormat {
    /// The name used on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            PushLogFormat::MitPush => "mit-push",
            PushLogFormat::PushLog => "push-log",
        }
    }
}

/// One timestamped planar pose.
pub type StampedPose = (f64, Pose2);

/// A pushing log as recorded: every stream on its own timeline.
#[derive(Clone, Debug, PartialEq)]
pub struct PushLog {
    /// The file it was read from.
    pub path: PathBuf,
    /// Its format.
    pub format: PushLogFormat,
    /// The object, when the file names it.
    pub object: Option<ObjectSpec>,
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

/// An object description as a log stores it (our `object.json`'s fields plus polygons).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectSpec {
    /// `disc`, `rect`, `ellip` or `polygon`.
    pub shape: String,
    /// Rectangle `[width, height]` (m).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub size_m: Option<[f64; 2]>,
    /// Disc radius (m).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub radius_m: Option<f64>,
    /// Ellipse full axes `[x, y]` (m).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub axes_m: Option<[f64; 2]>,
    /// Polygon vertices `[[x, y], …]` (m, object frame).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vertices_m: Option<Vec<[f64; 2]>>,
    /// Corner rounding radius (m).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub corner_radius_m: Option<f64>,
}

impl ObjectSpec {
    /// The outline it describes, or what is wrong with it.
    pub fn outline(&self) -> Result<ObjectOutline, String> {
        let base = if matches!(self.shape.as_str(), "polygon" | "poly") {
            let v = self
                .vertices_m
                .as_ref()
                .ok_or("a polygon needs vertices_m [[x, y], …]")?;
            let pts: Vec<Vector2> = v.iter().map(|p| Vector2::new(p[0], p[1])).collect();
            OutlineBase::Polygon(Polygon::new(&pts)?)
        } else {
            OutlineBase::Shape(parse_shape(
                &self.shape,
                self.size_m,
                self.radius_m,
                self.axes_m,
            )?)
        };
        ObjectOutline::rounded(base, self.corner_radius_m.unwrap_or(0.0))
    }

    /// The description of `outline`.
    pub fn of_outline(outline: &ObjectOutline) -> ObjectSpec {
        let mut spec = ObjectSpec {
            shape: String::new(),
            size_m: None,
            radius_m: None,
            axes_m: None,
            vertices_m: None,
            corner_radius_m: (outline.corner_radius() > 0.0).then_some(outline.corner_radius()),
        };
        match outline.base() {
            OutlineBase::Polygon(p) => {
                spec.shape = "polygon".into();
                spec.vertices_m = Some(p.vertices().iter().map(|v| [v[0], v[1]]).collect());
            }
            OutlineBase::Shape(s) => {
                let f = crate::ObjectFile::of_shape(s, None);
                spec.shape = f.shape;
                spec.size_m = f.size_m;
                spec.radius_m = f.radius_m;
                spec.axes_m = f.axes_m;
            }
        }
        spec
    }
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
    let text = std::fs::read_to_string(path).map_err(io_error(path))?;
    let value: Value =
        serde_json::from_str(&non_finite_to_null(&text)).map_err(|source| DatasetError::Json {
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
        PushLogFormat::MitPush => (None, None),
        PushLogFormat::PushLog => {
            let object: ObjectSpec = serde_json::from_value(map["object"].clone())
                .map_err(|e| invalid(path, format!("\"object\": {e}")))?;
            object
                .outline()
                .map_err(|e| invalid(path, format!("\"object\": {e}")))?;
            let r = map
                .get("probe_radius_m")
                .ok_or_else(|| invalid(path, "a push log needs \"probe_radius_m\""))?
                .as_f64()
                .filter(|r| r.is_finite() && *r >= 0.0)
                .ok_or_else(|| invalid(path, "\"probe_radius_m\" must be a number ≥ 0"))?;
            (Some(object), Some(r))
        }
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
    let contact = if map.contains_key(CONTACT) {
        let r = rows(CONTACT, 2, true)?;
        if let Some(k) = r.iter().position(|(_, v)| v[0] != 0.0 && v[0] != 1.0) {
            return Err(invalid(
                path,
                format!(
                    "stream \"contact\": row {k}: the flag must be 0 or 1, got {}",
                    r[k].1[0]
                ),
            ));
        }
        Some(r.into_iter().map(|(t, v)| (t, v[0] == 1.0)).collect())
    } else {
        None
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

/// The rows of one stream: arrays of `width` finite numbers, times strictly increasing.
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
                    "row {k}: time {t} is not after row {}'s {prev} ({what} timestamps)",
                    k - 1
                ));
            }
        }
        out.push((t, values[1..].to_vec()));
    }
    Ok(out)
}

/// `NaN`, `Infinity` and `-Infinity` tokens outside strings replaced by `null`.
fn non_finite_to_null(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let (mut in_string, mut escaped) = (false, false);
    let mut rest = text;
    while let Some(c) = rest.chars().next() {
        if in_string {
            if escaped {
                escaped = false;
            } else if c == '\\' {
                escaped = true;
            } else if c == '"' {
                in_string = false;
            }
        } else if c == '"' {
            in_string = true;
        } else {
            let token = ["-Infinity", "Infinity", "NaN"]
                .into_iter()
                .find(|t| rest.starts_with(t));
            if let Some(t) = token {
                out.push_str("null");
                rest = &rest[t.len()..];
                continue;
            }
        }
        out.push(c);
        rest = &rest[c.len_utf8()..];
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
