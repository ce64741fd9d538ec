//! Push logs from MCAP recordings: the topics named for the object's motion capture, the
//! pusher tip and (optionally) the force/torque sensor and a contact flag, read message by
//! message and decoded from the schemas the file carries. Standard types: poses from
//! `geometry_msgs/msg/PoseStamped` or `TransformStamped` (planar: x, y and the yaw of the
//! quaternion), force from `geometry_msgs/msg/WrenchStamped` (fx, fy, τz), contact from
//! `std_msgs/msg/Bool`. Times are the header's stamp; a message without a header (a `Bool`)
//! or with a zero stamp takes the receive time, and the log's notes say so.

use crate::bag::{BagItem, BagReader};
use crate::cdr::{decode, decode_ros1, split_time, Encoder};
use crate::mcap::{Item, McapReader};
use crate::msg::{normalise, Definitions, Value};
use crate::viewer::{wrench_stamped, BOOL, POSE_STAMPED};
use crate::RosError;
use std::collections::BTreeMap;
use std::path::Path;
use touchtrack_data::{PushLog, PushLogFormat, StampedPose};
use touchtrack_geometry::Pose2;

/// Where one stream's values sit in messages of a type the reader does not know (a mapping
/// file's entry): dotted field paths (an array element by index, `q.3`), a unit scale for
/// positions or forces, and the time field (a `Time` message or seconds; absent: the
/// header's stamp, else the receive time).
#[derive(Clone, Debug, Default, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FieldMap {
    /// The topic.
    pub topic: String,
    /// Position x (poses).
    pub x: Option<String>,
    /// Position y (poses).
    pub y: Option<String>,
    /// Heading in radians (poses), or …
    pub yaw: Option<String>,
    /// … a quaternion's `[x, y, z, w]` fields.
    pub quaternion: Option<[String; 4]>,
    /// Force x (wrench).
    pub fx: Option<String>,
    /// Force y (wrench).
    pub fy: Option<String>,
    /// Torque z (wrench).
    pub tz: Option<String>,
    /// The contact flag (bool or number; contact).
    pub flag: Option<String>,
    /// The time field.
    pub time: Option<String>,
    /// Multiplies positions (poses) or forces (wrench): 0.001 for millimetres.
    pub scale: Option<f64>,
    /// The frame a pose stream's values are in, where its messages say none (no header):
    /// `/tf_static` then brings the other pose stream into it, or it into the other's.
    pub frame: Option<String>,
}

impl FieldMap {
    fn has_fields(&self) -> bool {
        self.x.is_some() || self.fx.is_some() || self.flag.is_some() || self.time.is_some()
    }
}

/// A mapping file: which topic is which stream, and for each non-standard type where its
/// values are (`--mapping FILE`, JSON).
#[derive(Clone, Debug, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Mapping {
    /// The object's motion capture.
    pub object: FieldMap,
    /// The pusher tip.
    pub tip: FieldMap,
    /// The force/torque sensor.
    pub wrench: Option<FieldMap>,
    /// A contact flag.
    pub contact: Option<FieldMap>,
}

impl Mapping {
    /// Reads a mapping file.
    pub fn read(path: &Path) -> Result<Mapping, RosError> {
        let text = std::fs::read_to_string(path).map_err(|source| RosError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        serde_json::from_str(&text).map_err(|e| RosError::Content {
            path: path.to_path_buf(),
            problem: format!("not a mapping file: {e}"),
        })
    }

    /// The topics it names, with its field maps.
    pub fn topics(&self) -> Topics {
        let mut fields = BTreeMap::new();
        for (role, f) in [("object", Some(&self.object)), ("tip", Some(&self.tip))]
            .into_iter()
            .chain([
                ("wrench", self.wrench.as_ref()),
                ("contact", self.contact.as_ref()),
            ])
        {
            if let Some(f) = f.filter(|f| f.has_fields()) {
                fields.insert(role.to_string(), f.clone());
            }
        }
        Topics {
            object: self.object.topic.clone(),
            tip: self.tip.topic.clone(),
            wrench: self.wrench.as_ref().map(|f| f.topic.clone()),
            contact: self.contact.as_ref().map(|f| f.topic.clone()),
            required: true,
            fields,
        }
    }
}

/// Which topic is which stream.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Topics {
    /// The object's pose (motion capture): a pose topic, or `tf:FRAME` — that frame's
    /// transforms on `/tf` (motion capture that publishes its bodies as transforms).
    pub object: String,
    /// The pusher tip's pose (robot kinematics), as `object`.
    pub tip: String,
    /// The force/torque at the probe.
    pub wrench: Option<String>,
    /// A recorded contact flag.
    pub contact: Option<String>,
    /// Whether the wrench and contact topics must be there (named by the user), or are read
    /// only where the file has them (the defaults).
    pub required: bool,
    /// Per role (`object`, `tip`, `wrench`, `contact`): where a non-standard message's values
    /// are (a [`Mapping`]'s entries with fields).
    pub fields: BTreeMap<String, FieldMap>,
}

impl Topics {
    /// Parses `object=/a,tip=/b[,wrench=/c][,contact=/d]`.
    pub fn parse(s: &str) -> Result<Topics, String> {
        let mut t = Topics::default();
        for (role, topic) in topic_roles(s, &["object", "tip", "wrench", "contact"])? {
            match role {
                "object" => t.object = topic,
                "tip" => t.tip = topic,
                "wrench" => t.wrench = Some(topic),
                _ => t.contact = Some(topic),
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

/// The `ROLE=/topic` pairs of a `--topics` list, each role one of `known`.
pub(crate) fn topic_roles<'a>(
    s: &'a str,
    known: &[&str],
) -> Result<Vec<(&'a str, String)>, String> {
    s.split(',')
        .map(str::trim)
        .filter(|p| !p.is_empty())
        .map(|part| {
            let (role, topic) = part
                .split_once('=')
                .ok_or_else(|| format!("--topics {s:?}: expected ROLE=/topic, got {part:?}"))?;
            let role = role.trim();
            match known.contains(&role) {
                true => Ok((role, topic.trim().to_string())),
                false => Err(format!(
                    "--topics: unknown role {role:?} ({})",
                    known.join(", ")
                )),
            }
        })
        .collect()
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

pub(crate) fn stamp(v: &Value) -> Option<f64> {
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

/// One topic's channel: its message type, definitions and serialisation.
struct Decoding {
    ty: String,
    defs: Definitions,
    ros1: bool,
}

/// One decoded message of a wanted topic.
pub(crate) struct Decoded {
    pub(crate) topic: String,
    pub(crate) ty: String,
    pub(crate) value: Value,
    /// Receive time (s).
    pub(crate) receive: f64,
}

/// Calls `each` with every message of the `wanted` topics of an MCAP file, decoded from its
/// schema; returns every topic the file has.
pub(crate) fn mcap_messages(
    path: &Path,
    wanted: &[&str],
    each: &mut dyn FnMut(Decoded) -> Result<(), RosError>,
) -> Result<Vec<String>, RosError> {
    let content = |problem: String| RosError::Content {
        path: path.to_path_buf(),
        problem,
    };
    let mut reader = McapReader::open(path)?;
    let mut schemas: BTreeMap<u16, (String, String, Vec<u8>)> = BTreeMap::new();
    let mut channels: BTreeMap<u16, (String, Decoding)> = BTreeMap::new();
    let mut seen = Vec::new();
    while let Some(item) = reader.next_item()? {
        match item {
            Item::Schema(s) => {
                schemas.insert(s.id, (s.name, s.encoding, s.data));
            }
            Item::Channel(c) => {
                seen.push(c.topic.clone());
                if !wanted.contains(&c.topic.as_str()) {
                    continue;
                }
                let (name, encoding, data) = schemas.get(&c.schema_id).ok_or_else(|| {
                    content(format!(
                        "topic {} names schema {}, which the file does not have",
                        c.topic, c.schema_id
                    ))
                })?;
                // ROS 2 (CDR, ros2msg) and ROS 1 (ros1, ros1msg: a converted bag).
                let ros1 = match (c.message_encoding.as_str(), encoding.as_str()) {
                    ("cdr", "ros2msg") => false,
                    ("ros1", "ros1msg") => true,
                    (m, e) => {
                        return Err(content(format!(
                            "topic {}: {m:?} messages with a {e:?} schema (read: cdr with ros2msg, ros1 with ros1msg)",
                            c.topic
                        )))
                    }
                };
                let defs = Definitions::parse(name, &String::from_utf8_lossy(data))
                    .map_err(|e| content(format!("topic {}: {e}", c.topic)))?;
                let ty = normalise(name);
                channels.insert(c.id, (c.topic, Decoding { ty, defs, ros1 }));
            }
            Item::Message(m) => {
                let Some((topic, d)) = channels.get(&m.channel_id) else {
                    continue;
                };
                let value = match d.ros1 {
                    true => decode_ros1(&d.defs, &m.data),
                    false => decode(&d.defs, &m.data),
                }
                .map_err(|e| content(format!("topic {topic}: {e}")))?;
                each(Decoded {
                    topic: topic.clone(),
                    ty: d.ty.clone(),
                    value,
                    receive: m.log_time as f64 * 1e-9,
                })?;
            }
        }
    }
    Ok(seen)
}

/// The same for a ROS 1 bag, decoded from its connections' definitions.
pub(crate) fn bag_messages(
    path: &Path,
    wanted: &[&str],
    each: &mut dyn FnMut(Decoded) -> Result<(), RosError>,
) -> Result<Vec<String>, RosError> {
    let content = |problem: String| RosError::Content {
        path: path.to_path_buf(),
        problem,
    };
    let mut reader = BagReader::open(path)?;
    let mut connections: BTreeMap<u32, (String, Decoding)> = BTreeMap::new();
    let mut seen: Vec<String> = Vec::new();
    while let Some(item) = reader.next_item()? {
        match item {
            BagItem::Connection(c) => {
                if !seen.contains(&c.topic) {
                    seen.push(c.topic.clone());
                }
                if !wanted.contains(&c.topic.as_str()) || connections.contains_key(&c.id) {
                    continue;
                }
                let defs = Definitions::parse(&c.ty, &c.definition)
                    .map_err(|e| content(format!("topic {}: {e}", c.topic)))?;
                let ty = normalise(&c.ty);
                let ros1 = true;
                connections.insert(c.id, (c.topic, Decoding { ty, defs, ros1 }));
            }
            BagItem::Message {
                connection,
                time,
                data,
            } => {
                let Some((topic, d)) = connections.get(&connection) else {
                    continue;
                };
                let value = decode_ros1(&d.defs, &data)
                    .map_err(|e| content(format!("topic {topic}: {e}")))?;
                each(Decoded {
                    topic: topic.clone(),
                    ty: d.ty.clone(),
                    value,
                    receive: time,
                })?;
            }
        }
    }
    Ok(seen)
}

/// Reads the push log of `path` (MCAP, or a ROS 1 bag by its `.bag` extension) from the
/// streams `topics` names.
pub fn read_push_log(path: &Path, topics: &Topics) -> Result<McapPushLog, RosError> {
    let content = |problem: String| RosError::Content {
        path: path.to_path_buf(),
        problem,
    };
    // 1. The topics to read (a `tf:FRAME` stream is read from /tf).
    let (wanted, needed) = wanted_topics(topics);
    // 2. Every message of them, decoded from the file's definitions, into the streams.
    let is_bag = path.extension().is_some_and(|x| x == "bag");
    let mut gathered = Gathered::new(path, topics, is_bag);
    let mut each = |m: Decoded| gathered.take(m).map_err(content);
    let seen_topics = match is_bag {
        true => bag_messages(path, &wanted, &mut each)?,
        false => mcap_messages(path, &wanted, &mut each)?,
    };
    // 3. Every stream it needs is there.
    for topic in &wanted[..needed] {
        if !seen_topics.iter().any(|t| t == topic) {
            return Err(content(format!(
                "has no topic {topic} (topics: {})",
                seen_topics.join(", ")
            )));
        }
    }
    gathered.check_tf_streams().map_err(content)?;
    // 4. Stamp order, the object in the tip's frame, and what was assumed.
    let (log, notes) = gathered.finish();
    touchtrack_data::check_push_log_streams(&log).map_err(content)?;
    Ok(McapPushLog { log, notes })
}

/// The topics a log reads (`/tf` and `/tf_static` last) and how many of the first must be in
/// the file.
fn wanted_topics(topics: &Topics) -> (Vec<&str>, usize) {
    fn source(t: &str) -> &str {
        if tf_child(t).is_some() {
            TF
        } else {
            t
        }
    }
    let mut wanted: Vec<&str> = [&topics.object, &topics.tip]
        .into_iter()
        .map(|t| source(t))
        .chain(
            [topics.wrench.as_ref(), topics.contact.as_ref()]
                .into_iter()
                .flatten()
                .map(String::as_str),
        )
        .chain([TF_STATIC])
        .collect();
    let both_on_tf = wanted[0] == TF && wanted[1] == TF;
    if both_on_tf {
        wanted.remove(1);
    }
    let needed = match topics.required {
        true => wanted.len() - 1,
        false => 2 - both_on_tf as usize,
    };
    // /tf where the file has it, to connect the streams' frames.
    if !wanted.contains(&TF) {
        wanted.insert(wanted.len() - 1, TF);
    }
    (wanted, needed)
}

/// The streams of a recording as its messages arrive.
struct Gathered<'a> {
    topics: &'a Topics,
    log: PushLog,
    /// Messages per topic whose receive time stood in for a stamp.
    receive_time_used: BTreeMap<String, usize>,
    tf: StaticTf,
    /// The time-varying transforms of /tf.
    dynamic: DynamicTf,
    /// The object's and the tip's frames, from their first headers.
    frames: [Option<String>; 2],
    /// Child frames seen on /tf.
    tf_children: std::collections::BTreeSet<String>,
}

impl<'a> Gathered<'a> {
    fn new(path: &Path, topics: &'a Topics, is_bag: bool) -> Self {
        let format = match is_bag {
            true => PushLogFormat::RosBag,
            false => PushLogFormat::Mcap,
        };
        Gathered {
            topics,
            log: PushLog {
                path: path.to_path_buf(),
                format,
                object: None,
                probe_radius: None,
                tip: Vec::new(),
                object_pose: Vec::new(),
                wrench: Vec::new(),
                contact: None,
            },
            receive_time_used: BTreeMap::new(),
            tf: StaticTf::default(),
            dynamic: DynamicTf::default(),
            frames: [None, None],
            tf_children: Default::default(),
        }
    }

    /// One decoded message into its stream.
    fn take(&mut self, m: Decoded) -> Result<(), String> {
        let topics = self.topics;
        let (topic, v) = (&m.topic, &m.value);
        if topic == TF_STATIC {
            self.tf.add(v);
            return Ok(());
        }
        if topic == TF {
            self.dynamic.add(v);
            if tf_child(&topics.object).is_none() && tf_child(&topics.tip).is_none() {
                return Ok(());
            }
            let frames = &mut self.frames;
            return poses_from_tf(v, topics, &mut self.log, frames, &mut self.tf_children);
        }
        let field_map = topics.fields.get(role_of(topics, topic));
        let frame = match v.get("header.frame_id") {
            Some(Value::String(f)) => Some(f.clone()),
            _ => field_map.and_then(|fm| fm.frame.clone()),
        };
        if let Some(f) = frame {
            let k = if *topic == topics.object { 0 } else { 1 };
            if (*topic == topics.object || *topic == topics.tip) && self.frames[k].is_none() {
                self.frames[k] = Some(f);
            }
        }
        if let Some(fm) = field_map {
            return mapped(&mut self.log, topics, fm, &m)
                .map_err(|p| format!("topic {topic}: {p}"));
        }
        let t = match stamp(v) {
            Some(t) if t != 0.0 => t,
            _ => {
                *self.receive_time_used.entry(topic.clone()).or_default() += 1;
                m.receive
            }
        };
        self.standard(&m, t)
    }

    /// A message of a standard type at time `t`.
    fn standard(&mut self, m: &Decoded, t: f64) -> Result<(), String> {
        let (topics, topic, v) = (self.topics, &m.topic, &m.value);
        let unsupported = || {
            format!(
                "topic {topic} has type {}: the {} stream needs {}",
                m.ty,
                role_of(topics, topic),
                expected_types(topics, topic)
            )
        };
        let log = &mut self.log;
        if *topic == topics.object || *topic == topics.tip {
            let p = planar(&m.ty, v).ok_or_else(unsupported)?;
            if *topic == topics.object {
                log.object_pose.push((t, p));
            }
            if *topic == topics.tip {
                log.tip.push((t, p));
            }
        } else if topics.wrench.as_deref() == Some(topic.as_str()) {
            if m.ty != "geometry_msgs/WrenchStamped" {
                return Err(unsupported());
            }
            let f = |k: &str| v.f64_at(k).ok_or_else(unsupported);
            let wrench = [
                f("wrench.force.x")?,
                f("wrench.force.y")?,
                f("wrench.torque.z")?,
            ];
            log.wrench.push((t, wrench));
        } else if topics.contact.as_deref() == Some(topic.as_str()) {
            let Some(Value::Bool(b)) = v.get("data") else {
                return Err(unsupported());
            };
            log.contact.get_or_insert_with(Vec::new).push((t, *b));
        }
        Ok(())
    }

    /// A `tf:FRAME` stream that got no pose is refused, naming the frames /tf has.
    fn check_tf_streams(&self) -> Result<(), String> {
        let (topics, log) = (self.topics, &self.log);
        for (stream, poses) in [(&topics.object, &log.object_pose), (&topics.tip, &log.tip)] {
            if let (Some(frame), true) = (tf_child(stream), poses.is_empty()) {
                let seen: Vec<&str> = self.tf_children.iter().map(String::as_str).collect();
                let seen = match seen.is_empty() {
                    true => "none".to_string(),
                    false => seen.join(", "),
                };
                return Err(format!(
                    "{TF} has no transform to frame {frame:?} (its child frames: {seen})"
                ));
            }
        }
        Ok(())
    }

    /// The streams in stamp order, the object in the tip's frame where `/tf_static` connects
    /// them, and the notes on what was assumed.
    fn finish(self) -> (PushLog, Vec<String>) {
        let Gathered {
            topics,
            mut log,
            receive_time_used,
            tf,
            dynamic,
            frames,
            ..
        } = self;
        // Messages of one topic in stamp order (a recorder writes them as they arrive).
        for s in [&mut log.tip, &mut log.object_pose] {
            s.sort_by(|a, b| a.0.total_cmp(&b.0));
        }
        log.wrench.sort_by(|a, b| a.0.total_cmp(&b.0));
        if let Some(c) = log.contact.as_mut() {
            c.sort_by(|a, b| a.0.total_cmp(&b.0));
        }
        let mut notes: Vec<String> = receive_time_used
            .into_iter()
            .map(|(topic, n)| {
                format!("{topic}: {n} messages without a header stamp: their receive time is used")
            })
            .collect();
        if let [Some(object_frame), Some(tip_frame)] = &frames {
            if object_frame != tip_frame {
                let tree = TfTree {
                    statics: &tf,
                    dynamic: &dynamic,
                };
                notes.push(into_tip_frame(
                    &mut log,
                    topics,
                    &tree,
                    object_frame,
                    tip_frame,
                ));
            }
        }
        (log, notes)
    }
}

/// Brings the object's poses from `object_frame` into the tip's through the static
/// transforms, else through the tree of static and `/tf` transforms (each time-varying one
/// interpolated at the pose's stamp); says what it did (or that it could not, and took the
/// frames as one).
fn into_tip_frame(
    log: &mut PushLog,
    topics: &Topics,
    tree: &TfTree,
    object_frame: &str,
    tip_frame: &str,
) -> String {
    if let Some(path) = tree.path(tip_frame, object_frame, false) {
        let (t, _) = TfTree::at(&path, 0.0);
        for (_, p) in log.object_pose.iter_mut() {
            *p = t.compose(p);
        }
        return format!(
            "{}: poses in frame {object_frame:?} brought into the tip's {tip_frame:?} by {TF_STATIC}",
            topics.object
        );
    }
    let Some(path) = tree.path(tip_frame, object_frame, true) else {
        return format!(
            "{} is in frame {object_frame:?} and {} in {tip_frame:?}, and neither {TF_STATIC} \
             nor {TF} connects them: taken as the same frame",
            topics.object, topics.tip
        );
    };
    let mut held = 0;
    for (t, p) in log.object_pose.iter_mut() {
        let (transform, outside) = TfTree::at(&path, *t);
        held += outside as usize;
        *p = transform.compose(p);
    }
    let mut note = format!(
        "{}: poses in frame {object_frame:?} brought into the tip's {tip_frame:?} through {TF} \
         (interpolated at each pose's stamp) and {TF_STATIC}",
        topics.object
    );
    if held > 0 {
        note.push_str(&format!(
            "; {held} poses outside a transform's time span use its nearest value"
        ));
    }
    note
}

/// The time-varying transforms of `/tf`, planar: per `(parent, child)`, in stamp order once
/// read.
#[derive(Clone, Debug, Default)]
struct DynamicTf {
    edges: BTreeMap<(String, String), Vec<StampedPose>>,
}

impl DynamicTf {
    /// The transforms of one `TFMessage`.
    fn add(&mut self, v: &Value) {
        for (parent, child, p, time) in planar_transforms(v) {
            if let Some(time) = time {
                let key = (frame(parent).to_string(), frame(child).to_string());
                let series = self.edges.entry(key).or_default();
                // Stamp order, kept as messages arrive (almost always in order already).
                let at = series.partition_point(|q| q.0 <= time);
                series.insert(at, (time, p));
            }
        }
    }
}

/// The planar transforms of a `TFMessage`: parent, child, pose and stamp.
fn planar_transforms(v: &Value) -> Vec<(&str, &str, Pose2, Option<f64>)> {
    let Some(Value::Array(ts)) = v.get("transforms") else {
        return Vec::new();
    };
    ts.iter()
        .filter_map(
            |t| match (t.get("header.frame_id"), t.get("child_frame_id")) {
                (Some(Value::String(parent)), Some(Value::String(child))) => {
                    let p = planar("geometry_msgs/TransformStamped", t)?;
                    Some((parent.as_str(), child.as_str(), p, stamp(t)))
                }
                _ => None,
            },
        )
        .collect()
}

fn frame(name: &str) -> &str {
    name.trim_start_matches('/')
}

/// One edge of a path through the transform tree, walked from parent to child or back.
#[derive(Clone, Copy)]
enum TfStep<'a> {
    Static(Pose2),
    Dynamic(&'a [StampedPose], bool),
}

/// The static and the time-varying transforms together.
struct TfTree<'a> {
    statics: &'a StaticTf,
    dynamic: &'a DynamicTf,
}

impl<'a> TfTree<'a> {
    /// The edges from frame `from` to frame `to` (breadth first: the fewest edges), through
    /// the static transforms and, with `dynamic`, the time-varying ones.
    fn path(&self, from: &str, to: &str, dynamic: bool) -> Option<Vec<TfStep<'a>>> {
        // Each edge: parent, child, and its step walked forward and backward.
        let mut edges: Vec<(&str, &str, TfStep<'a>, TfStep<'a>)> = Vec::new();
        for (parent, child, t) in &self.statics.edges {
            let (f, b) = (TfStep::Static(*t), TfStep::Static(t.inverse()));
            edges.push((frame(parent), frame(child), f, b));
        }
        if dynamic {
            for ((parent, child), series) in &self.dynamic.edges {
                let (f, b) = (
                    TfStep::Dynamic(series, true),
                    TfStep::Dynamic(series, false),
                );
                edges.push((parent, child, f, b));
            }
        }
        let (from, to) = (frame(from), frame(to));
        // Frame → (the edge that reached it, walked forward, the frame it came from).
        let mut came: BTreeMap<&str, (usize, bool, &str)> = BTreeMap::new();
        let mut queue = std::collections::VecDeque::from([from]);
        while let Some(f) = queue.pop_front() {
            if f == to {
                break;
            }
            for (i, (parent, child, _, _)) in edges.iter().enumerate() {
                let (next, forward) = match (*parent == f, *child == f) {
                    (true, _) => (*child, true),
                    (_, true) => (*parent, false),
                    _ => continue,
                };
                if next != from && !came.contains_key(next) {
                    came.insert(next, (i, forward, f));
                    queue.push_back(next);
                }
            }
        }
        if from != to && !came.contains_key(to) {
            return None;
        }
        let mut steps = Vec::new();
        let mut at = to;
        while at != from {
            let (i, forward, prev) = came[at];
            steps.push(if forward { edges[i].2 } else { edges[i].3 });
            at = prev;
        }
        steps.reverse();
        Some(steps)
    }

    /// The transform along `path` at time `t`, and whether a time-varying edge had to hold
    /// its nearest value (no transform on both sides of `t`).
    fn at(path: &[TfStep], t: f64) -> (Pose2, bool) {
        let mut out = Pose2::identity();
        let mut outside = false;
        for step in path {
            let edge = match step {
                TfStep::Static(p) => *p,
                TfStep::Dynamic(series, forward) => {
                    let inside = series.first().is_some_and(|a| a.0 <= t)
                        && series.last().is_some_and(|b| t <= b.0);
                    outside |= !inside;
                    let p = touchtrack_data::pose_at(series, t).unwrap_or_else(Pose2::identity);
                    if *forward {
                        p
                    } else {
                        p.inverse()
                    }
                }
            };
            out = out.compose(&edge);
        }
        (out, outside)
    }
}

/// The topic of static transforms (`tf2_msgs/TFMessage`).
pub const TF_STATIC: &str = "/tf_static";
/// The topic of time-varying transforms (`tf2_msgs/TFMessage`).
pub const TF: &str = "/tf";

/// The frame a pose stream named `tf:FRAME` follows.
fn tf_child(topic: &str) -> Option<&str> {
    topic.strip_prefix("tf:").filter(|f| !f.is_empty())
}

/// The object's and the tip's poses in one `/tf` message: the transforms whose child frame a
/// `tf:FRAME` stream names, stamped by their own headers; their parent frame is the stream's.
fn poses_from_tf(
    v: &Value,
    topics: &Topics,
    log: &mut PushLog,
    frames: &mut [Option<String>; 2],
    children: &mut std::collections::BTreeSet<String>,
) -> Result<(), String> {
    let Some(Value::Array(ts)) = v.get("transforms") else {
        return Err("a /tf message without transforms (expected tf2_msgs/TFMessage)".into());
    };
    for t in ts {
        let Some(Value::String(child)) = t.get("child_frame_id") else {
            continue;
        };
        let child = child.trim_start_matches('/');
        if !children.contains(child) {
            children.insert(child.to_string());
        }
        for (k, stream) in [&topics.object, &topics.tip].into_iter().enumerate() {
            if tf_child(stream).map(|f| f.trim_start_matches('/')) != Some(child) {
                continue;
            }
            let p = planar("geometry_msgs/TransformStamped", t)
                .ok_or_else(|| format!("/tf: the transform to {child:?} has no planar pose"))?;
            let time =
                stamp(t).ok_or_else(|| format!("/tf: the transform to {child:?} has no stamp"))?;
            match k {
                0 => log.object_pose.push((time, p)),
                _ => log.tip.push((time, p)),
            }
            if let (None, Some(Value::String(parent))) = (&frames[k], t.get("header.frame_id")) {
                frames[k] = Some(parent.clone());
            }
        }
    }
    Ok(())
}

/// The static transform tree of a recording, planar: `parent → child` edges.
#[derive(Clone, Debug, Default)]
struct StaticTf {
    edges: Vec<(String, String, Pose2)>,
}

impl StaticTf {
    /// The transforms of one `TFMessage`.
    fn add(&mut self, v: &Value) {
        for (parent, child, p, _) in planar_transforms(v) {
            self.edges.push((parent.to_string(), child.to_string(), p));
        }
    }
}

/// One message of a mapped role into `log`.
fn mapped(log: &mut PushLog, topics: &Topics, fm: &FieldMap, m: &Decoded) -> Result<(), String> {
    let v = &m.value;
    let num = |path: &Option<String>, what: &str| -> Result<f64, String> {
        let p = path
            .as_deref()
            .ok_or_else(|| format!("the mapping gives no {what} field"))?;
        v.f64_at(p)
            .ok_or_else(|| format!("field {p:?} ({what}) is not a number in a {} message", m.ty))
    };
    let t = match fm.time.as_deref() {
        Some(p) => match v.get(p) {
            Some(Value::Message(_)) => {
                let tv = v.get(p).ok_or("no time")?;
                let (s, n) = (tv.f64_at("sec"), tv.f64_at("nanosec"));
                s.zip(n)
                    .map(|(s, n)| s + n * 1e-9)
                    .ok_or_else(|| format!("time field {p:?} has no sec and nanosec"))?
            }
            Some(x) => x
                .as_f64()
                .ok_or_else(|| format!("time field {p:?} is not a number"))?,
            None => return Err(format!("no field {p:?} (time) in a {} message", m.ty)),
        },
        None => stamp(v).filter(|t| *t != 0.0).unwrap_or(m.receive),
    };
    let scale = fm.scale.unwrap_or(1.0);
    match role_of(topics, &m.topic) {
        role @ ("object" | "tip") => {
            let yaw = match (&fm.yaw, &fm.quaternion) {
                (Some(_), _) => num(&fm.yaw, "yaw")?,
                (None, Some(q)) => {
                    let c: Vec<f64> = q
                        .iter()
                        .map(|p| num(&Some(p.clone()), "quaternion"))
                        .collect::<Result<_, _>>()?;
                    (2.0 * (c[3] * c[2] + c[0] * c[1]))
                        .atan2(1.0 - 2.0 * (c[1] * c[1] + c[2] * c[2]))
                }
                (None, None) => return Err("the mapping gives neither yaw nor quaternion".into()),
            };
            let p = Pose2::new(num(&fm.x, "x")? * scale, num(&fm.y, "y")? * scale, yaw);
            match role {
                "object" => log.object_pose.push((t, p)),
                _ => log.tip.push((t, p)),
            }
        }
        "wrench" => log.wrench.push((
            t,
            [
                num(&fm.fx, "fx")? * scale,
                num(&fm.fy, "fy")? * scale,
                num(&fm.tz, "tz")? * scale,
            ],
        )),
        _ => {
            let p = fm
                .flag
                .as_deref()
                .ok_or("the mapping gives no flag field")?;
            let flag = match v.get(p) {
                Some(Value::Bool(b)) => *b,
                Some(x) => x.as_f64().is_some_and(|x| x != 0.0),
                None => return Err(format!("no field {p:?} (flag) in a {} message", m.ty)),
            };
            log.contact.get_or_insert_with(Vec::new).push((t, flag));
        }
    }
    Ok(())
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
            fields: BTreeMap::new(),
        }
    }
}

/// Writes `log` as an MCAP with the topics of [`Topics::written`] (`PoseStamped`, `WrenchStamped`
/// and, receive time only, `std_msgs/Bool`), atomically.
pub fn write_push_log(path: &Path, log: &PushLog) -> Result<(), RosError> {
    crate::mcap::write_mcap(path, |w| {
        let object = w.add_channel(
            "/object/pose",
            "geometry_msgs/msg/PoseStamped",
            POSE_STAMPED,
        )?;
        let tip = w.add_channel("/tip/pose", "geometry_msgs/msg/PoseStamped", POSE_STAMPED)?;
        let ns = crate::cdr::nanos;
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
        Ok(())
    })
}

/// ROS 1 `geometry_msgs/PoseStamped`, as a bag's connection header holds it.
const ROS1_POSE_STAMPED: &str = "Header header\ngeometry_msgs/Pose pose\n\
================================================================================\n\
MSG: std_msgs/Header\nuint32 seq\ntime stamp\nstring frame_id\n\
================================================================================\n\
MSG: geometry_msgs/Pose\nPoint position\nQuaternion orientation\n\
================================================================================\n\
MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n\
================================================================================\n\
MSG: geometry_msgs/Quaternion\nfloat64 x\nfloat64 y\nfloat64 z\nfloat64 w\n";

/// ROS 1 `geometry_msgs/WrenchStamped`.
const ROS1_WRENCH_STAMPED: &str = "Header header\ngeometry_msgs/Wrench wrench\n\
================================================================================\n\
MSG: std_msgs/Header\nuint32 seq\ntime stamp\nstring frame_id\n\
================================================================================\n\
MSG: geometry_msgs/Wrench\nVector3 force\nVector3 torque\n\
================================================================================\n\
MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n";

/// A ROS 1 `std_msgs/Header` (packed: seq, stamp, frame id without a NUL).
fn ros1_header(buf: &mut Vec<u8>, seq: u32, t: f64, frame: &str) {
    let (sec, nsec) = split_time(t);
    buf.extend(seq.to_le_bytes());
    buf.extend((sec.max(0) as u32).to_le_bytes());
    buf.extend(nsec.to_le_bytes());
    buf.extend((frame.len() as u32).to_le_bytes());
    buf.extend(frame.as_bytes());
}

fn ros1_f64s(buf: &mut Vec<u8>, v: &[f64]) {
    for x in v {
        buf.extend(x.to_le_bytes());
    }
}

/// Where ROS 1-serialised messages go: a bag's connections or an MCAP's `ros1` channels.
trait Ros1Sink {
    fn connection(&mut self, topic: &str, ty: &str, definition: &str) -> std::io::Result<u32>;
    fn message(&mut self, connection: u32, time: f64, data: &[u8]) -> std::io::Result<()>;
}

impl<W: std::io::Write + std::io::Seek> Ros1Sink for crate::bag::BagWriter<W> {
    fn connection(&mut self, topic: &str, ty: &str, definition: &str) -> std::io::Result<u32> {
        Ok(self.add_connection(topic, ty, definition))
    }
    fn message(&mut self, connection: u32, time: f64, data: &[u8]) -> std::io::Result<()> {
        self.write(connection, time, data)
    }
}

impl<W: std::io::Write> Ros1Sink for crate::mcap::McapWriter<W> {
    fn connection(&mut self, topic: &str, ty: &str, definition: &str) -> std::io::Result<u32> {
        let encoding = crate::mcap::MessageEncoding::Ros1;
        Ok(self.add_channel_encoded(topic, ty, definition, encoding)? as u32)
    }
    fn message(&mut self, connection: u32, time: f64, data: &[u8]) -> std::io::Result<()> {
        self.write(connection as u16, crate::cdr::nanos(time), data)
    }
}

/// Writes `log` as a ROS 1 bag (uncompressed) with the topics of [`Topics::written`].
pub fn write_push_log_bag(path: &Path, log: &PushLog) -> Result<(), RosError> {
    crate::bag::write_bag(path, |w| write_ros1_messages(w, log))
}

/// Writes `log` as an MCAP of ROS 1 messages (`ros1` channels, `ros1msg` schemas: what
/// `mcap convert` makes of a ROS 1 bag), topics as [`Topics::written`], atomically.
pub fn write_push_log_mcap_ros1(path: &Path, log: &PushLog) -> Result<(), RosError> {
    crate::mcap::write_mcap(path, |w| write_ros1_messages(w, log))
}

/// The push log's streams as ROS 1 messages on the topics of [`Topics::written`].
fn write_ros1_messages(w: &mut dyn Ros1Sink, log: &PushLog) -> std::io::Result<()> {
    let object = w.connection(
        "/object/pose",
        "geometry_msgs/PoseStamped",
        ROS1_POSE_STAMPED,
    )?;
    let tip = w.connection("/tip/pose", "geometry_msgs/PoseStamped", ROS1_POSE_STAMPED)?;
    let pose = |seq: usize, t: f64, p: &Pose2| {
        let mut b = Vec::new();
        ros1_header(&mut b, seq as u32, t, "world");
        let (s, c) = (0.5 * p.theta).sin_cos();
        ros1_f64s(&mut b, &[p.x, p.y, 0.0, 0.0, 0.0, s, c]);
        b
    };
    for (k, (t, p)) in log.object_pose.iter().enumerate() {
        w.message(object, *t, &pose(k, *t, p))?;
    }
    for (k, (t, p)) in log.tip.iter().enumerate() {
        w.message(tip, *t, &pose(k, *t, p))?;
    }
    if !log.wrench.is_empty() {
        let ft = w.connection(
            "/ft/wrench",
            "geometry_msgs/WrenchStamped",
            ROS1_WRENCH_STAMPED,
        )?;
        for (k, (t, f)) in log.wrench.iter().enumerate() {
            let mut b = Vec::new();
            ros1_header(&mut b, k as u32, *t, "probe");
            ros1_f64s(&mut b, &[f[0], f[1], 0.0, 0.0, 0.0, f[2]]);
            w.message(ft, *t, &b)?;
        }
    }
    if let Some(c) = &log.contact {
        let ch = w.connection("/contact", "std_msgs/Bool", "bool data\n")?;
        for (t, flag) in c {
            w.message(ch, *t, &[*flag as u8])?;
        }
    }
    Ok(())
}
