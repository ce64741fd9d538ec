//! A gel-sensor recording read from a bag or MCAP: the tactile images of one topic
//! (`sensor_msgs/Image` or `CompressedImage`), streamed one at a time to the caller, and the
//! sensor's and the object's poses (and a contact flag, where recorded) read as a push log's
//! streams are ([`crate::pushlog::read_push_log`]: standard pose messages, `tf:FRAME`, a
//! mapping for vendor messages, `/tf_static` between frames).

use crate::msg::Value;
use crate::pushlog::{
    bag_messages, mcap_messages, read_push_log, stamp, topic_roles, Decoded, Topics,
};
use crate::RosError;
use std::path::Path;
use touchtrack_data::StampedPose;

/// Which topic is which stream of a gel recording.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct GelTopics {
    /// The tactile images.
    pub image: String,
    /// The sensor's pose (robot kinematics): a pose topic or `tf:FRAME`.
    pub sensor: String,
    /// The object's pose (motion capture), as `sensor`.
    pub object: String,
    /// A recorded contact flag (`std_msgs/Bool`), when there is one.
    pub contact: Option<String>,
}

impl GelTopics {
    /// Parses `image=/a,sensor=/b,object=/c[,contact=/d]`.
    pub fn parse(s: &str) -> Result<GelTopics, String> {
        let mut t = GelTopics::default();
        for (role, topic) in topic_roles(s, &["image", "sensor", "object", "contact"])? {
            match role {
                "image" => t.image = topic,
                "sensor" => t.sensor = topic,
                "object" => t.object = topic,
                _ => t.contact = Some(topic),
            }
        }
        if t.image.is_empty() || t.sensor.is_empty() || t.object.is_empty() {
            return Err(format!(
                "--topics {s:?}: needs image=/topic, sensor=/topic and object=/topic \
                 (contact= optional)"
            ));
        }
        Ok(t)
    }

    /// The pose streams as a push log's topics (the sensor as the tip).
    fn pose_topics(&self) -> Topics {
        Topics {
            object: self.object.clone(),
            tip: self.sensor.clone(),
            wrench: None,
            contact: self.contact.clone(),
            required: true,
            fields: Default::default(),
        }
    }
}

/// One tactile image as the recording holds it.
#[derive(Clone, Debug, PartialEq)]
pub enum TactileImage {
    /// `sensor_msgs/CompressedImage`: its `format` (`png`, `jpeg`, …) and bytes.
    Compressed {
        /// The format string.
        format: String,
        /// The encoded image.
        data: Vec<u8>,
    },
    /// `sensor_msgs/Image`: raw pixels.
    Raw {
        /// Width (px).
        width: u32,
        /// Height (px).
        height: u32,
        /// `rgb8`, `bgr8`, `rgba8`, `bgra8`, `mono8` …
        encoding: String,
        /// Bytes per row.
        step: u32,
        /// The pixels.
        data: Vec<u8>,
    },
}

/// The pose streams of a gel recording (each on its own timeline), and what reading assumed.
#[derive(Clone, Debug)]
pub struct GelStreams {
    /// The sensor's poses.
    pub sensor: Vec<StampedPose>,
    /// The object's poses (motion capture), in the sensor's frame.
    pub object: Vec<StampedPose>,
    /// The recorded contact flags, where there is a topic.
    pub contact: Option<Vec<(f64, bool)>>,
    /// What the reader assumed (receive times for stamps, frames chained).
    pub notes: Vec<String>,
}

/// Reads a gel recording: `each(time, image)` for every message of the image topic in file
/// order (its header stamp, else its receive time), then the pose streams.
pub fn read_gel_recording(
    path: &Path,
    topics: &GelTopics,
    each: &mut dyn FnMut(f64, TactileImage) -> Result<(), String>,
) -> Result<GelStreams, RosError> {
    let content = |problem: String| RosError::Content {
        path: path.to_path_buf(),
        problem,
    };
    // 1. The images, one message at a time.
    let is_bag = path.extension().is_some_and(|x| x == "bag");
    let wanted = [topics.image.as_str()];
    let mut count = 0usize;
    let mut receive_used = 0usize;
    let mut take = |m: Decoded| -> Result<(), RosError> {
        let image = tactile_image(&m.ty, &m.value)
            .map_err(|e| content(format!("topic {}: message {count}: {e}", m.topic)))?;
        let time = stamp(&m.value).unwrap_or_else(|| {
            receive_used += 1;
            m.receive
        });
        count += 1;
        each(time, image).map_err(|e| content(format!("topic {}: {e}", m.topic)))
    };
    let seen = match is_bag {
        true => bag_messages(path, &wanted, &mut take)?,
        false => mcap_messages(path, &wanted, &mut take)?,
    };
    if !seen.contains(&topics.image) {
        return Err(content(format!(
            "has no topic {} (topics: {})",
            topics.image,
            seen.join(", ")
        )));
    }
    if count == 0 {
        return Err(content(format!("topic {} holds no image", topics.image)));
    }
    // 2. The poses and the contact flag, as a push log's.
    let poses = read_push_log(path, &topics.pose_topics())?;
    let mut notes = poses.notes;
    if receive_used > 0 {
        notes.push(format!(
            "{receive_used} of {count} images on {} have no header: their receive times stand in",
            topics.image
        ));
    }
    Ok(GelStreams {
        sensor: poses.log.tip,
        object: poses.log.object_pose,
        contact: poses.log.contact,
        notes,
    })
}

/// The image of an image message.
fn tactile_image(ty: &str, v: &Value) -> Result<TactileImage, String> {
    let bytes = |f: &str| {
        v.bytes_at(f)
            .map(<[u8]>::to_vec)
            .ok_or_else(|| format!("{ty} has no {f} bytes"))
    };
    match ty {
        "sensor_msgs/CompressedImage" => Ok(TactileImage::Compressed {
            format: v.str_at("format").unwrap_or("").to_string(),
            data: bytes("data")?,
        }),
        "sensor_msgs/Image" => {
            let dim = |f: &str| {
                v.f64_at(f)
                    .map(|x| x as u32)
                    .ok_or_else(|| format!("{ty} has no {f}"))
            };
            Ok(TactileImage::Raw {
                width: dim("width")?,
                height: dim("height")?,
                encoding: v.str_at("encoding").unwrap_or("").to_string(),
                step: dim("step")?,
                data: bytes("data")?,
            })
        }
        other => Err(format!(
            "{other} is not an image (sensor_msgs/Image or sensor_msgs/CompressedImage)"
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cdr::{decode, Encoder};
    use crate::msg::Definitions;

    const IMAGE: &str = "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\n\
        uint8 is_bigendian\nuint32 step\nuint8[] data\n\
        ================================================================================\n\
        MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n\
        ================================================================================\n\
        MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n";

    #[test]
    fn image_messages_decode_to_their_pixels_and_bytes() {
        let defs = Definitions::parse("sensor_msgs/msg/Image", IMAGE).unwrap();
        let mut e = Encoder::new();
        e.header(2.5, "sensor").u32(1).u32(2).string("bgr8");
        e.bool(false).u32(6).bytes(&[1, 2, 3, 4, 5, 6]);
        let v = decode(&defs, &e.finish()).unwrap();
        assert_eq!(stamp(&v), Some(2.5));
        let img = tactile_image("sensor_msgs/Image", &v).unwrap();
        assert_eq!(
            img,
            TactileImage::Raw {
                width: 2,
                height: 1,
                encoding: "bgr8".into(),
                step: 6,
                data: vec![1, 2, 3, 4, 5, 6],
            }
        );
        let defs = Definitions::parse(
            "sensor_msgs/msg/CompressedImage",
            &crate::viewer::compressed_image(),
        )
        .unwrap();
        let mut e = Encoder::new();
        e.header(3.0, "sensor").string("png").bytes(b"\x89PNG...");
        let v = decode(&defs, &e.finish()).unwrap();
        let img = tactile_image("sensor_msgs/CompressedImage", &v).unwrap();
        assert!(
            matches!(img, TactileImage::Compressed { ref format, ref data }
            if format == "png" && data.starts_with(b"\x89PNG"))
        );
        let pose = Value::Message(vec![]);
        assert!(tactile_image("geometry_msgs/PoseStamped", &pose)
            .unwrap_err()
            .contains("not an image"));
    }

    #[test]
    fn topics_name_every_stream_they_need() {
        let t = GelTopics::parse("image=/digit, sensor=/ee ,object=tf:box,contact=/c").unwrap();
        assert_eq!((t.image.as_str(), t.object.as_str()), ("/digit", "tf:box"));
        assert_eq!(t.contact.as_deref(), Some("/c"));
        assert!(GelTopics::parse("image=/digit,sensor=/ee")
            .unwrap_err()
            .contains("object="));
        assert!(GelTopics::parse("image=/a,sensor=/b,object=/c,wrench=/d")
            .unwrap_err()
            .contains("unknown role"));
    }
}
