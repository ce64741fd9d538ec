//! Estimates written for viewers: one MCAP per tracked log with standard ROS 2 messages that
//! Foxglove and Rerun read — the smoothed estimate with its covariance
//! (`geometry_msgs/msg/PoseWithCovarianceStamped`), the causal estimate, the motion capture and
//! the probe (`geometry_msgs/msg/PoseStamped`), the contact flag (`std_msgs/msg/Bool`), the
//! tactile images of a gel recording (`sensor_msgs/msg/CompressedImage`) — and
//! the definitions (`ros2msg`) those messages are written with.

use crate::cdr::Encoder;
use crate::mcap::McapWriter;
use crate::RosError;
use std::io::Write;
use std::path::Path;
use touchtrack_geometry::Pose2;

const SEPARATOR: &str =
    "================================================================================\n";

const HEADER: &str = "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n";
const TIME: &str = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n";
const POSE: &str = "MSG: geometry_msgs/Pose\nPoint position\nQuaternion orientation\n";
const POINT: &str = "MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n";
const QUATERNION: &str =
    "MSG: geometry_msgs/Quaternion\nfloat64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n";
const VECTOR3: &str = "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n";

fn definition(own: &str, deps: &[&str]) -> String {
    let mut s = own.to_string();
    for d in deps {
        s.push_str(SEPARATOR);
        s.push_str(d);
    }
    s
}

/// `geometry_msgs/msg/PoseStamped`, as `ros2 bag` stores it.
pub const POSE_STAMPED: &str = "std_msgs/Header header\nPose pose\n\
================================================================================\n\
MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n\
================================================================================\n\
MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n\
================================================================================\n\
MSG: geometry_msgs/Pose\nPoint position\nQuaternion orientation\n\
================================================================================\n\
MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n\
================================================================================\n\
MSG: geometry_msgs/Quaternion\nfloat64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n";

/// `geometry_msgs/msg/PoseWithCovarianceStamped`.
pub fn pose_with_covariance_stamped() -> String {
    definition(
        "std_msgs/Header header\nPoseWithCovariance pose\n",
        &[
            HEADER,
            TIME,
            "MSG: geometry_msgs/PoseWithCovariance\nPose pose\nfloat64[36] covariance\n",
            POSE,
            POINT,
            QUATERNION,
        ],
    )
}

/// `geometry_msgs/msg/WrenchStamped`.
pub fn wrench_stamped() -> String {
    definition(
        "std_msgs/Header header\nWrench wrench\n",
        &[
            HEADER,
            TIME,
            "MSG: geometry_msgs/Wrench\nVector3 force\nVector3 torque\n",
            VECTOR3,
        ],
    )
}

/// `std_msgs/msg/Bool`.
pub const BOOL: &str = "bool data\n";

/// `sensor_msgs/msg/CompressedImage`.
pub fn compressed_image() -> String {
    definition(
        "std_msgs/Header header\nstring format\nuint8[] data\n",
        &[HEADER, TIME],
    )
}

/// One estimator's trajectories (`name`: its channels' prefix, empty for the only one).
pub struct Estimate<'a> {
    /// The mode's name (`""`: channels `/touchtrack/smoothed`, else `/touchtrack/NAME/smoothed`).
    pub name: &'a str,
    /// The smoothed estimate.
    pub smoothed: &'a [Pose2],
    /// Its covariance `[x, y, θ]` (tangent space), where known.
    pub smoothed_covariance: &'a [Option<[[f64; 3]; 3]>],
    /// The causal estimate.
    pub causal: &'a [Pose2],
}

/// What one tracked log holds, per step, for the viewer file.
pub struct TrackedLog<'a> {
    /// Step times (s, the log's clock).
    pub times: &'a [f64],
    /// The estimates (one per mode).
    pub estimates: Vec<Estimate<'a>>,
    /// The motion capture (or the simulator's truth), where there is a row.
    pub truth: &'a [Option<Pose2>],
    /// The probe (or the tactile sensor).
    pub probe: &'a [Pose2],
    /// The contact decision.
    pub contact: &'a [bool],
    /// Per step, the tactile image's PNG file (gel recordings), written as
    /// `sensor_msgs/msg/CompressedImage` on `/touchtrack/tactile`.
    pub images: &'a [std::path::PathBuf],
}

fn pose_stamped(time: f64, p: &Pose2) -> Vec<u8> {
    let mut e = Encoder::new();
    e.header(time, "world").planar_pose(p.x, p.y, p.theta);
    e.finish()
}

/// A `PoseWithCovarianceStamped`: the planar covariance in the x, y and yaw rows and columns
/// of the 6×6 (row-major over x, y, z, roll, pitch, yaw), zero elsewhere.
fn pose_with_covariance(time: f64, p: &Pose2, c: Option<[[f64; 3]; 3]>) -> Vec<u8> {
    let mut e = Encoder::new();
    e.header(time, "world").planar_pose(p.x, p.y, p.theta);
    let slot = |i: usize| [0usize, 1, 5].iter().position(|&k| k == i);
    for r in 0..6 {
        for col in 0..6 {
            let v = match (c, slot(r), slot(col)) {
                (Some(c), Some(a), Some(b)) => c[a][b],
                _ => 0.0,
            };
            e.f64(v);
        }
    }
    e.finish()
}

fn topic(name: &str, stream: &str) -> String {
    match name {
        "" => format!("/touchtrack/{stream}"),
        n => format!("/touchtrack/{n}/{stream}"),
    }
}

/// Writes `log` as an MCAP at `path` (atomically; an existing file is refused).
pub fn write_tracked(path: &Path, log: &TrackedLog) -> Result<(), RosError> {
    crate::mcap::write_mcap(path, |w| write_tracked_into(w, log))
}

fn write_tracked_into(w: &mut McapWriter<&mut dyn Write>, log: &TrackedLog) -> std::io::Result<()> {
    let pwc = pose_with_covariance_stamped();
    let mut channels = Vec::new();
    for est in &log.estimates {
        let smoothed = w.add_channel(
            &topic(est.name, "smoothed"),
            "geometry_msgs/msg/PoseWithCovarianceStamped",
            &pwc,
        )?;
        let causal = w.add_channel(
            &topic(est.name, "causal"),
            "geometry_msgs/msg/PoseStamped",
            POSE_STAMPED,
        )?;
        channels.push((smoothed, causal));
    }
    let pose = "geometry_msgs/msg/PoseStamped";
    let truth = w.add_channel("/touchtrack/mocap", pose, POSE_STAMPED)?;
    let probe = w.add_channel("/touchtrack/probe", pose, POSE_STAMPED)?;
    let contact = w.add_channel("/touchtrack/contact", "std_msgs/msg/Bool", BOOL)?;
    let image = match log.images.is_empty() {
        true => None,
        false => Some(w.add_channel(
            "/touchtrack/tactile",
            "sensor_msgs/msg/CompressedImage",
            &compressed_image(),
        )?),
    };
    for (k, &t) in log.times.iter().enumerate() {
        let ns = crate::cdr::nanos(t);
        for (est, &(smoothed, causal)) in log.estimates.iter().zip(&channels) {
            if let Some(p) = est.smoothed.get(k) {
                let c = est.smoothed_covariance.get(k).copied().flatten();
                w.write(smoothed, ns, &pose_with_covariance(t, p, c))?;
            }
            if let Some(p) = est.causal.get(k) {
                w.write(causal, ns, &pose_stamped(t, p))?;
            }
        }
        if let Some(Some(p)) = log.truth.get(k) {
            w.write(truth, ns, &pose_stamped(t, p))?;
        }
        if let Some(p) = log.probe.get(k) {
            w.write(probe, ns, &pose_stamped(t, p))?;
        }
        if let Some(&c) = log.contact.get(k) {
            let mut e = Encoder::new();
            e.bool(c);
            w.write(contact, ns, &e.finish())?;
        }
        if let (Some(ch), Some(file)) = (image, log.images.get(k)) {
            let png = std::fs::read(file)
                .map_err(|e| std::io::Error::new(e.kind(), format!("{}: {e}", file.display())))?;
            let mut e = Encoder::new();
            e.header(t, "sensor").string("png").bytes(&png);
            w.write(ch, ns, &e.finish())?;
        }
    }
    Ok(())
}
