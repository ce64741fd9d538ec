//! Push logs from MCAP recordings: the topics named for the object's motion capture, the
//! pusher tip and (optionally) the force/torque sensor and a contact flag, read message by
//! message and decoded from the schemas the file carries. Standard types: poses from
//! `geometry_msgs/msg/PoseStamped` or `TransformStamped` (planar: x, y and the yaw of the
//! quaternion), force from `geometry_msgs/msg/WrenchStamped` (fx, fy, τz), contact from
//! `std_msgs/msg/Bool`. Times are the header's stamp; a message without a header (a `Bool`)
//! or with a zero stamp takes the receive time, and the log's notes say so.

use crate::cdr::{decode, split_time, Encoder};
use crate::mcap::{Item, McapReader, McapWriter};
use crate::msg::{normalise, Definitions, Value};
use crate::viewer::{wrench_stamped, BOOL, POSE_STAMPED};
use crate::RosError;
use std::collections::BTreeMap;
use std::path::Path;
use touchtrack_data::{PushLog, PushLogFormat};
use touchtrack_geometry::Pose2;

/// Which topic is which stream.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Topics {
    /// The object's pose (motion capture).
    pub object: String,
    /// The pusher tip's pose (robot kinematics).
    pub tip: String,
    /// The force/torque at the probe.
    pub wrench: Option<String>,
    /// A recorded contact flag.
    pub contact: Option<String>,
    /// Whether the wrench and contact topics must be there (named by the user), or are read
    /// only where the file has them (the defaults).
    pub required: bool,
}

impl Topics {
    /// Parses `object=/a,tip=/b[,wrench=/c][,contact=/d]`.
    pub fn parse(s: &str) -> Result<Topics, String> {
        let mut t = Topics::default();
        for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
            let (role, topic) = part
                .split_once('=')
                .ok_or_else(|| format!("--topics {s:?}: expected ROLE=/topic, got {part:?}"))?;
            let topic = topic.trim().to_string();
            match role.trim() {
                "object" => t.object = topic,
                "tip" => t.tip = topic,
                "wrench" => t.wrench = Some(topic),
                "contact" => t.contact = Some(topic),
                other => {
                    return Err(format!(
                        "--topics: unknown role {other:?} (object, tip, wrench, contact)"
                    ))
                }
            }
        }
        t.required = true;
        if t.object.is_empty() || t.tip.is_empty() {
            return Err(format!(
                "--topics {s:?}: needs object=/topic and tip=/topic (wrench= and contact= optional)"
            ));
        }
        Ok(t)
    }
}

/// A push log read from an MCAP, and what its reading assumed.
#[derive(Clone, Debug)]
pub struct McapPushLog {
    /// The log (object and probe from the caller).
    pub log: PushLog,
    /// What the reader assumed (receive times standing in for stamps …).
    pub notes: Vec<String>,
}

fn yaw(v: &Value, q: &str) -> Option<f64> {
    let (x, y, z, w) = (
        v.f64_at(&format!("{q}.x"))?,
        v.f64_at(&format!("{q}.y"))?,
        v.f64_at(&format!("{q}.z"))?,
        v.f64_at(&format!("{q}.w"))?,
    );
    Some((2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z)))
}

fn stamp(v: &Value) -> Option<f64> {
    let sec = v.f64_at("header.stamp.sec")?;
    let nanosec = v.f64_at("header.stamp.nanosec")?;
    Some(sec + nanosec * 1e-9)
}

/// The planar pose of a pose-like message.
fn planar(ty: &str, v: &Value) -> Option<Pose2> {
    let (pos, rot) = match ty {
        "geometry_msgs/PoseStamped" => ("pose.position", "pose.orientation"),
        "geometry_msgs/TransformStamped" => ("transform.translation", "transform.rotation"),
        "geometry_msgs/PoseWithCovarianceStamped" => {
            ("pose.pose.position", "pose.pose.orientation")
        }
        _ => return None,
    };
    Some(Pose2::new(
        v.f64_at(&format!("{pos}.x"))?,
        v.f64_at(&format!("{pos}.y"))?,
        yaw(v, rot)?,
    ))
}

/// One topic's channel: its message type and definitions.
struct Decoding {
    ty: String,
    defs: Definitions,
}

/// Reads the push log of `path` from the streams `topics` names.
pub fn read_push_log(path: &Path, topics: &Topics) -> Result<McapPushLog, RosError> {
    let content = |problem: String| RosError::Content {
        path: path.to_path_buf(),
        problem,
    };
    let mut reader = McapReader::open(path)?;
    let mut schemas: BTreeMap<u16, (String, String, Vec<u8>)> = BTreeMap::new();
    let mut channels: BTreeMap<u16, (String, Decoding)> = BTreeMap::new();
    let wanted: Vec<&str> = [Some(&topics.object), Some(&topics.tip)]
        .into_iter()
        .chain([topics.wrench.as_ref(), topics.contact.as_ref()])
        .flatten()
        .map(String::as_str)
        .collect();
    let mut log = PushLog {
        path: path.to_path_buf(),
        format: PushLogFormat::Mcap,
        object: None,
        probe_radius: None,
        tip: Vec::new(),
        object_pose: Vec::new(),
        wrench: Vec::new(),
        contact: None,
    };
    let mut receive_time_used: BTreeMap<String, usize> = BTreeMap::new();
    let mut seen_topics: Vec<String> = Vec::new();
    while let Some(item) = reader.next_item()? {
        match item {
            Item::Schema(s) => {
                schemas.insert(s.id, (s.name, s.encoding, s.data));
            }
            Item::Channel(c) => {
                seen_topics.push(c.topic.clone());
                if !wanted.contains(&c.topic.as_str()) {
                    continue;
                }
                if c.message_encoding != "cdr" {
                    return Err(content(format!(
                        "topic {} is {:?}-encoded: only ROS 2 CDR messages are read",
                        c.topic, c.message_encoding
                    )));
                }
                let (name, encoding, data) = schemas.get(&c.schema_id).ok_or_else(|| {
                    content(format!(
                        "topic {} names schema {}, which the file does not have",
                        c.topic, c.schema_id
                    ))
                })?;
                if encoding != "ros2msg" {
                    return Err(content(format!(
                        "topic {}: schema encoding {encoding:?} (only ros2msg is read)",
                        c.topic
                    )));
                }
                let defs = Definitions::parse(name, &String::from_utf8_lossy(data))
                    .map_err(|e| content(format!("topic {}: {e}", c.topic)))?;
                channels.insert(
                    c.id,
                    (
                        c.topic,
                        Decoding {
                            ty: normalise(name),
                            defs,
                        },
                    ),
                );
            }
            Item::Message(m) => {
                let Some((topic, d)) = channels.get(&m.channel_id) else {
                    continue;
                };
                let v =
                    decode(&d.defs, &m.data).map_err(|e| content(format!("topic {topic}: {e}")))?;
                let receive = m.log_time as f64 * 1e-9;
                let t = match stamp(&v) {
                    Some(t) if t != 0.0 => t,
                    _ => {
                        *receive_time_used.entry(topic.clone()).or_default() += 1;
                        receive
                    }
                };
                let unsupported = || {
                    content(format!(
                        "topic {topic} has type {}: the {} stream needs {}",
                        d.ty,
                        role_of(topics, topic),
                        expected_types(topics, topic)
                    ))
                };
                if *topic == topics.object || *topic == topics.tip {
                    let p = planar(&d.ty, &v).ok_or_else(unsupported)?;
                    if *topic == topics.object {
                        log.object_pose.push((t, p));
                    }
                    if *topic == topics.tip {
                        log.tip.push((t, p));
                    }
                } else if topics.wrench.as_deref() == Some(topic) {
                    if d.ty != "geometry_msgs/WrenchStamped" {
                        return Err(unsupported());
                    }
                    let f = |k: &str| v.f64_at(k).ok_or_else(unsupported);
                    log.wrench.push((
                        t,
                        [
                            f("wrench.force.x")?,
                            f("wrench.force.y")?,
                            f("wrench.torque.z")?,
                        ],
                    ));
                } else if topics.contact.as_deref() == Some(topic) {
                    let Some(Value::Bool(b)) = v.get("data") else {
                        return Err(unsupported());
                    };
                    log.contact.get_or_insert_with(Vec::new).push((t, *b));
                }
            }
        }
    }
    let needed = if topics.required { wanted.len() } else { 2 };
    for topic in &wanted[..needed] {
        if !seen_topics.iter().any(|t| t == topic) {
            return Err(content(format!(
                "has no topic {topic} (topics: {})",
                seen_topics.join(", ")
            )));
        }
    }
    // Messages of one topic in stamp order (a recorder writes them as they arrive).
    for s in [&mut log.tip, &mut log.object_pose] {
        s.sort_by(|a, b| a.0.total_cmp(&b.0));
    }
    log.wrench.sort_by(|a, b| a.0.total_cmp(&b.0));
    if let Some(c) = log.contact.as_mut() {
        c.sort_by(|a, b| a.0.total_cmp(&b.0));
    }
    touchtrack_data::check_push_log_streams(&log).map_err(content)?;
    let notes = receive_time_used
        .into_iter()
        .map(|(topic, n)| {
            format!("{topic}: {n} messages without a header stamp: their receive time is used")
        })
        .collect();
    Ok(McapPushLog { log, notes })
}

fn role_of(topics: &Topics, topic: &str) -> &'static str {
    if topic == topics.object {
        "object"
    } else if topic == topics.tip {
        "tip"
    } else if topics.wrench.as_deref() == Some(topic) {
        "wrench"
    } else {
        "contact"
    }
}

fn expected_types(topics: &Topics, topic: &str) -> &'static str {
    match role_of(topics, topic) {
        "object" | "tip" => {
            "geometry_msgs/msg/PoseStamped, TransformStamped or PoseWithCovarianceStamped"
        }
        "wrench" => "geometry_msgs/msg/WrenchStamped",
        _ => "std_msgs/msg/Bool",
    }
}

impl Topics {
    /// The topics [`write_push_log`] writes, the force and contact where the file has them.
    pub fn written() -> Topics {
        Topics {
            object: "/object/pose".into(),
            tip: "/tip/pose".into(),
            wrench: Some("/ft/wrench".into()),
            contact: Some("/contact".into()),
            required: false,
        }
    }
}

/// Writes `log` as an MCAP with the topics of [`Topics::written`] (`PoseStamped`, `WrenchStamped`
/// and, receive time only, `std_msgs/Bool`), atomically.
pub fn write_push_log(path: &Path, log: &PushLog) -> Result<(), RosError> {
    let mut w = McapWriter::create(path, "ros2")?;
    let object = w.add_channel(
        "/object/pose",
        "geometry_msgs/msg/PoseStamped",
        POSE_STAMPED,
    )?;
    let tip = w.add_channel("/tip/pose", "geometry_msgs/msg/PoseStamped", POSE_STAMPED)?;
    let ns = |t: f64| {
        let (s, n) = split_time(t);
        (s.max(0) as u64) * 1_000_000_000 + n as u64
    };
    let pose = |t: f64, p: &Pose2| {
        let mut e = Encoder::new();
        e.header(t, "world").planar_pose(p.x, p.y, p.theta);
        e.finish()
    };
    // One stream after another: readers sort by stamp.
    for (t, p) in &log.object_pose {
        w.write(object, ns(*t), &pose(*t, p))?;
    }
    for (t, p) in &log.tip {
        w.write(tip, ns(*t), &pose(*t, p))?;
    }
    if !log.wrench.is_empty() {
        let ft = w.add_channel(
            "/ft/wrench",
            "geometry_msgs/msg/WrenchStamped",
            &wrench_stamped(),
        )?;
        for (t, f) in &log.wrench {
            let mut e = Encoder::new();
            e.header(*t, "probe")
                .f64(f[0])
                .f64(f[1])
                .f64(0.0)
                .f64(0.0)
                .f64(0.0)
                .f64(f[2]);
            w.write(ft, ns(*t), &e.finish())?;
        }
    }
    if let Some(c) = &log.contact {
        let ch = w.add_channel("/contact", "std_msgs/msg/Bool", BOOL)?;
        for (t, flag) in c {
            let mut e = Encoder::new();
            e.bool(*flag);
            w.write(ch, ns(*t), &e.finish())?;
        }
    }
    w.finish()
}
