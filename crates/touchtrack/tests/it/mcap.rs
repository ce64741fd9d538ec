//! Robot recordings in MCAP and ROS 1 bags: a simulated push written as MCAP and as a bag
//! tracks as its push-log JSON does; the estimate goes back out as MCAP; a truncated recording is refused with its file
//! and offset while the rest of the batch is tracked; a stream without headers takes the
//! receive time; a rig's bag (a vendor message for the tip, a static tf chain, F/T) tracks as
//! its JSON.

use crate::common;

use common::{bin, temp_dir};
use touchtrack_geometry::{ObjectOutline, OutlineBase, Polygon, Pose2, Vector2};
use touchtrack_ros::mcap::{Item, McapReader};
use touchtrack_ros::pushlog::{read_push_log, write_push_log, Topics};
use touchtrack_sim::{simulate_push, PushSpec};

const SQUARE: &str = "--vertices=-0.0495,-0.0495,0.0495,-0.0495,0.0495,0.0495,-0.0495,0.0495";

fn square() -> ObjectOutline {
    let h = 0.0495;
    let v = [(-h, -h), (h, -h), (h, h), (-h, h)].map(|(x, y)| Vector2::new(x, y));
    ObjectOutline::sharp(OutlineBase::Polygon(Polygon::new(&v).unwrap()))
}

fn json(path: &std::path::Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

#[test]
fn an_mcap_push_tracks_as_its_json_and_the_estimate_goes_out_as_mcap() {
    let d = temp_dir("mcap", "round-trip");
    let pushes = d.join("pushes");
    let o = bin()
        .args([
            "simulate-push",
            "--pushes",
            "2",
            "--seed",
            "77",
            "--format",
            "all",
            "--out",
        ])
        .arg(&pushes)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let track = |input: &str, out: &str, extra: &[&str]| {
        let o = bin()
            .arg("track-log")
            .arg(pushes.join(input))
            .args(extra)
            .arg("--out")
            .arg(d.join(out))
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        json(&d.join(out).join("summary.json"))
    };
    let from_json = track("push-log", "json", &[]);
    let shape = [
        "--shape",
        "polygon",
        SQUARE,
        "--probe-radius",
        "0.00475",
        "--mcap",
    ];
    let from_mcap = track("mcap", "mcap", &shape);
    let from_bag = track("bag", "bag", &shape[..5]);
    let opts = touchtrack_track::pushlog::LogTrackOptions::new(square(), 0.00475);
    for k in 0..2 {
        for other in [&from_mcap, &from_bag] {
            let (a, b) = (
                &from_json["logs"][k]["metrics"],
                &other["logs"][k]["metrics"],
            );
            for m in ["smoothed", "causal", "open-loop"] {
                for f in ["trans_rmse_mm", "rot_rmse_deg"] {
                    let x = a["methods"][m][f].as_f64().unwrap();
                    let y = b["methods"][m][f].as_f64().unwrap();
                    assert!(
                        (x - y).abs() <= 1e-6 * x.abs().max(1e-3),
                        "{k} {m} {f}: {x} vs {y}"
                    );
                }
            }
        }
        // Every estimate agrees to a nanometre (the library, not the CSV's six decimals).
        let file = |sub: &str, ext: &str| pushes.join(format!("{sub}/push_{k:04}.{ext}"));
        let json_log = touchtrack_data::read_push_log(&file("push-log", "json")).unwrap();
        let mcap_log = read_push_log(&file("mcap", "mcap"), &Topics::written())
            .unwrap()
            .log;
        let bag_log = read_push_log(&file("bag", "bag"), &Topics::written())
            .unwrap()
            .log;
        assert_eq!(bag_log.format, touchtrack_data::PushLogFormat::RosBag);
        // The same push as an MCAP of ROS 1 messages (what `mcap convert` makes of a bag).
        let ros1 = d.join(format!("ros1_{k}.mcap"));
        touchtrack_ros::pushlog::write_push_log_mcap_ros1(&ros1, &json_log).unwrap();
        let mut r = McapReader::open(&ros1).unwrap();
        while let Some(item) = r.next_item().unwrap() {
            match item {
                Item::Channel(c) => assert_eq!(c.message_encoding, "ros1"),
                Item::Schema(s) => assert_eq!(s.encoding, "ros1msg"),
                Item::Message(_) => {}
            }
        }
        let ros1_log = read_push_log(&ros1, &Topics::written()).unwrap().log;
        let ra = touchtrack_track::pushlog::track_log(&json_log, &opts).unwrap();
        for other in [&mcap_log, &bag_log, &ros1_log] {
            let rb = touchtrack_track::pushlog::track_log(other, &opts).unwrap();
            for (ta, tb) in ra.trajectories.iter().zip(&rb.trajectories) {
                assert_eq!(ta.len(), tb.len());
                for (pa, pb) in ta.iter().zip(tb) {
                    let close = (pa.x - pb.x).abs() < 1e-9
                        && (pa.y - pb.y).abs() < 1e-9
                        && (pa.theta - pb.theta).abs() < 1e-9;
                    assert!(close, "{pa:?} vs {pb:?}");
                }
            }
        }
        // The estimate for viewers: five channels, one smoothed pose per step.
        let mut r =
            McapReader::open(&d.join("mcap").join(format!("push_{k:04}/estimate.mcap"))).unwrap();
        let (mut channels, mut messages) = (Vec::new(), 0);
        while let Some(item) = r.next_item().unwrap() {
            match item {
                Item::Channel(c) => channels.push(c.topic),
                Item::Message(_) => messages += 1,
                Item::Schema(_) => {}
            }
        }
        assert_eq!(channels.len(), 5, "{channels:?}");
        assert!(messages > 1000);
    }
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn a_truncated_recording_is_named_and_the_batch_goes_on() {
    let d = temp_dir("mcap", "truncated");
    let pushes = d.join("pushes");
    let o = bin()
        .args([
            "simulate-push",
            "--pushes",
            "2",
            "--seed",
            "3",
            "--format",
            "mcap",
            "--out",
        ])
        .arg(&pushes)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let cut = pushes.join("mcap").join("push_0001.mcap");
    let bytes = std::fs::read(&cut).unwrap();
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let o = bin()
        .arg("track-log")
        .arg(pushes.join("mcap"))
        .args([
            "--shape",
            "polygon",
            SQUARE,
            "--probe-radius",
            "0.00475",
            "--json",
            "--out",
        ])
        .arg(d.join("out"))
        .output()
        .unwrap();
    assert_eq!(
        o.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(
        (v["n_scored"].as_u64(), v["n_failed"].as_u64()),
        (Some(1), Some(1))
    );
    let err = v["logs"][1]["error"].as_str().unwrap();
    assert!(
        err.contains("push_0001.mcap") && err.contains("at byte") && err.contains("truncated"),
        "{err}"
    );
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn topics_are_checked_and_a_headerless_stream_takes_the_receive_time() {
    let d = temp_dir("mcap", "topics");
    let mut sim = simulate_push(&PushSpec::mit_push_like(square(), 0.00475), 5);
    sim.log.contact = Some(
        sim.log
            .tip
            .iter()
            .zip(&sim.touching)
            .map(|((t, _), c)| (*t, *c))
            .collect(),
    );
    let path = d.join("push.mcap");
    write_push_log(&path, &sim.log).unwrap();
    let read = read_push_log(&path, &Topics::written()).unwrap();
    assert_eq!(read.log.tip.len(), sim.log.tip.len());
    let (t0, p0): (f64, Pose2) = read.log.tip[0];
    assert!((t0 - sim.log.tip[0].0).abs() < 1e-6 && (p0.x - sim.log.tip[0].1.x).abs() < 1e-15);
    assert_eq!(
        read.log.contact.as_ref().map(Vec::len),
        Some(sim.touching.len())
    );
    assert!(
        read.notes
            .iter()
            .any(|n| n.contains("/contact") && n.contains("receive time")),
        "{:?}",
        read.notes
    );
    // A topic the file does not have, named with the ones it has.
    let topics = Topics::parse("object=/mocap,tip=/tip/pose").unwrap();
    let err = read_push_log(&path, &topics).unwrap_err().to_string();
    assert!(err.contains("/mocap") && err.contains("/tip/pose"), "{err}");
    // A stream of the wrong type for its role.
    let topics = Topics::parse("object=/object/pose,tip=/tip/pose,wrench=/contact").unwrap();
    let err = read_push_log(&path, &topics).unwrap_err().to_string();
    assert!(
        err.contains("WrenchStamped") && err.contains("std_msgs/Bool"),
        "{err}"
    );
    assert!(
        Topics::parse("tip=/a").is_err() && Topics::parse("object=/a,tip=/b,speed=/c").is_err()
    );
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn a_vendor_message_reads_through_a_mapping_file() {
    let d = temp_dir("mcap", "mapping");
    let mut sim = simulate_push(&PushSpec::mit_push_like(square(), 0.00475), 8);
    sim.log.wrench.clear();
    // The robot's own Cartesian log for the tip: millimetres and a quaternion, no header.
    touchtrack_ros::bag::write_bag(&d.join("rig.bag"), |bag| {
    let cart = bag.add_connection(
        "/robot/cartesian_log",
        "abb_driver/CartesianLog",
        "# Tool pose as the controller logs it\nfloat64 x_mm\nfloat64 y_mm\nfloat64 z_mm\nfloat64[4] q\nuint8 MODE_AUTO=1\nuint8 mode\n",
    );
    let pose_def = "Header header\ngeometry_msgs/Pose pose\n\
================================================================================\n\
MSG: std_msgs/Header\nuint32 seq\ntime stamp\nstring frame_id\n\
================================================================================\n\
MSG: geometry_msgs/Pose\nPoint position\nQuaternion orientation\n\
================================================================================\n\
MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n\
================================================================================\n\
MSG: geometry_msgs/Quaternion\nfloat64 x\nfloat64 y\nfloat64 z\nfloat64 w\n";
    let mocap = bag.add_connection("/vicon/block", "geometry_msgs/PoseStamped", pose_def);
    for (t, p) in &sim.log.tip {
        let mut b = Vec::new();
        let (s, c) = (0.5 * p.theta).sin_cos();
        for x in [p.x * 1e3, p.y * 1e3, 50.0, 0.0, 0.0, s, c] {
            b.extend(x.to_le_bytes());
        }
        b.push(1);
        bag.write(cart, *t, &b)?;
    }
    for (k, (t, p)) in sim.log.object_pose.iter().enumerate() {
        let (sec, nsec) = touchtrack_ros::cdr::split_time(*t);
        let mut b = (k as u32).to_le_bytes().to_vec();
        b.extend((sec as u32).to_le_bytes());
        b.extend(nsec.to_le_bytes());
        b.extend(5u32.to_le_bytes());
        b.extend(b"vicon");
        let (s, c) = (0.5 * p.theta).sin_cos();
        for x in [p.x, p.y, 0.0, 0.0, 0.0, s, c] {
            b.extend(x.to_le_bytes());
        }
        bag.write(mocap, *t, &b)?;
    }
        Ok(())
    })
    .unwrap();
    let mapping = d.join("mapping.json");
    std::fs::write(
        &mapping,
        r#"{"object": {"topic": "/vicon/block"},
            "tip": {"topic": "/robot/cartesian_log", "x": "x_mm", "y": "y_mm", "scale": 0.001,
                    "quaternion": ["q.0", "q.1", "q.2", "q.3"]}}"#,
    )
    .unwrap();
    let topics = touchtrack_ros::pushlog::Mapping::read(&mapping)
        .unwrap()
        .topics();
    let read = read_push_log(&d.join("rig.bag"), &topics).unwrap();
    assert_eq!(read.log.tip.len(), sim.log.tip.len());
    for ((ta, pa), (tb, pb)) in read.log.tip.iter().zip(&sim.log.tip) {
        assert!((ta - tb).abs() < 1e-6, "receive time {ta} vs {tb}");
        assert!((pa.x - pb.x).abs() < 1e-12 && (pa.theta - pb.theta).abs() < 1e-12);
    }
    // Through the CLI, with the object and probe given.
    let o = bin()
        .arg("track-log")
        .arg(d.join("rig.bag"))
        .args([
            "--shape",
            "polygon",
            SQUARE,
            "--probe-radius",
            "0.00475",
            "--contact",
            "geometry",
            "--json",
            "--mapping",
        ])
        .arg(&mapping)
        .arg("--out")
        .arg(d.join("out"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // A mapping that points at a field the message does not have names it.
    std::fs::write(
        &mapping,
        r#"{"object": {"topic": "/vicon/block"},
            "tip": {"topic": "/robot/cartesian_log", "x": "x_m", "y": "y_mm", "yaw": "q.2"}}"#,
    )
    .unwrap();
    let topics = touchtrack_ros::pushlog::Mapping::read(&mapping)
        .unwrap()
        .topics();
    let err = read_push_log(&d.join("rig.bag"), &topics)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("x_m") && err.contains("abb_driver/CartesianLog"),
        "{err}"
    );
    std::fs::write(&mapping, r#"{"tip": {"topic": "/a"}}"#).unwrap();
    assert!(touchtrack_ros::pushlog::Mapping::read(&mapping).is_err());
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn a_static_transform_brings_the_motion_capture_into_the_robot_frame() {
    let d = temp_dir("mcap", "tf");
    let sim = simulate_push(&PushSpec::mit_push_like(square(), 0.00475), 9);
    let world_to_vicon = Pose2::new(0.005, -0.002, 1f64.to_radians());
    let defs = "================================================================================\n\
MSG: std_msgs/Header\nuint32 seq\ntime stamp\nstring frame_id\n\
================================================================================\n\
MSG: geometry_msgs/Pose\nPoint position\nQuaternion orientation\n\
================================================================================\n\
MSG: geometry_msgs/Transform\nVector3 translation\nQuaternion rotation\n\
================================================================================\n\
MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n\
================================================================================\n\
MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n\
================================================================================\n\
MSG: geometry_msgs/Quaternion\nfloat64 x\nfloat64 y\nfloat64 z\nfloat64 w\n";
    touchtrack_ros::bag::write_bag(&d.join("rig.bag"), |bag| {
    let tf = bag.add_connection(
        "/tf_static",
        "tf2_msgs/TFMessage",
        &format!("geometry_msgs/TransformStamped[] transforms\n================================================================================\nMSG: geometry_msgs/TransformStamped\nHeader header\nstring child_frame_id\nTransform transform\n{defs}"),
    );
    let pose_def = format!("Header header\ngeometry_msgs/Pose pose\n{defs}");
    let object = bag.add_connection("/vicon/block", "geometry_msgs/PoseStamped", &pose_def);
    let tip = bag.add_connection("/tip", "geometry_msgs/PoseStamped", &pose_def);
    let tf_def = format!("geometry_msgs/TransformStamped[] transforms\n================================================================================\nMSG: geometry_msgs/TransformStamped\nHeader header\nstring child_frame_id\nTransform transform\n{defs}");
    let moving = bag.add_connection("/tf", "tf2_msgs/TFMessage", &tf_def);
    // One transform in a TFMessage: `parent → child` at `t`.
    let b = ros1_transform(0, sim.log.tip[0].0, "world", "vicon", &world_to_vicon);
    bag.write(tf, sim.log.tip[0].0, &b)?;
    // The block also as motion capture publishes bodies: on /tf, beside another body.
    for (k, (t, p)) in sim.log.object_pose.iter().enumerate() {
        let in_vicon = world_to_vicon.inverse().compose(p);
        bag.write(moving, *t, &ros1_transform(k as u32, *t, "vicon", "wand", &Pose2::identity()))?;
        bag.write(moving, *t, &ros1_transform(k as u32, *t, "vicon", "block", &in_vicon))?;
    }
    write_object_and_tip(bag, &sim.log, (object, tip), |_, p| {
        world_to_vicon.inverse().compose(p)
    })?;
        Ok(())
    })
    .unwrap();
    let topics = Topics::parse("object=/vicon/block,tip=/tip").unwrap();
    let read = read_push_log(&d.join("rig.bag"), &topics).unwrap();
    for ((_, a), (_, b)) in read.log.object_pose.iter().zip(&sim.log.object_pose) {
        assert!(
            (a.x - b.x).abs() < 1e-9 && (a.y - b.y).abs() < 1e-9,
            "{a:?} vs {b:?}"
        );
        assert!((a.theta - b.theta).abs() < 1e-9);
    }
    assert!(
        read.notes.iter().any(|n| n.contains("/tf_static")),
        "{:?}",
        read.notes
    );
    // The same poses from /tf, brought into the robot frame by the same static chain.
    let topics = Topics::parse("object=tf:block,tip=/tip").unwrap();
    let from_tf = read_push_log(&d.join("rig.bag"), &topics).unwrap();
    assert_eq!(from_tf.log.object_pose.len(), read.log.object_pose.len());
    for ((ta, a), (tb, b)) in from_tf.log.object_pose.iter().zip(&read.log.object_pose) {
        assert!((ta - tb).abs() < 1e-9, "stamps {ta} vs {tb}");
        let close = (a.x - b.x).abs() < 1e-12 && (a.y - b.y).abs() < 1e-12;
        assert!(close && (a.theta - b.theta).abs() < 1e-12, "{a:?} vs {b:?}");
    }
    let err = read_push_log(
        &d.join("rig.bag"),
        &Topics::parse("object=tf:nobody,tip=/tip").unwrap(),
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("rig.bag") && err.contains("\"nobody\"") && err.contains("block, wand"),
        "{err}"
    );
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn a_moving_frame_on_tf_is_interpolated_at_each_pose() {
    let d = temp_dir("mcap", "dynamic-tf");
    let sim = simulate_push(&PushSpec::mit_push_like(square(), 0.00475), 10);
    // Motion capture on a cart that drives through the world: world → cart on /tf (linear in
    // time, published at half the motion capture's rate), cart → vicon on /tf_static.
    let t0 = sim.log.object_pose[0].0;
    let cart = |t: f64| Pose2::new(0.01 + 0.02 * (t - t0), -0.005 * (t - t0), 0.01);
    let cart_to_vicon = Pose2::new(0.003, 0.001, 0.5f64.to_radians());
    let tf_def = format!("geometry_msgs/TransformStamped[] transforms\n================================================================================\nMSG: geometry_msgs/TransformStamped\nHeader header\nstring child_frame_id\nTransform transform\n{ROS1_HEADER_POSE}");
    let pose_def = format!("Header header\ngeometry_msgs/Pose pose\n{ROS1_HEADER_POSE}");
    touchtrack_ros::bag::write_bag(&d.join("cart.bag"), |bag| {
        let fixed = bag.add_connection("/tf_static", "tf2_msgs/TFMessage", &tf_def);
        let moving = bag.add_connection("/tf", "tf2_msgs/TFMessage", &tf_def);
        let object = bag.add_connection("/vicon/block", "geometry_msgs/PoseStamped", &pose_def);
        let tip = bag.add_connection("/tip", "geometry_msgs/PoseStamped", &pose_def);
        bag.write(
            fixed,
            t0,
            &ros1_transform(0, t0, "cart", "vicon", &cart_to_vicon),
        )?;
        let last = sim.log.object_pose.last().unwrap().0;
        let mut k = 0;
        let mut t = t0;
        while t <= last + 0.02 {
            bag.write(moving, t, &ros1_transform(k, t, "world", "cart", &cart(t)))?;
            k += 1;
            t += 0.02;
        }
        write_object_and_tip(bag, &sim.log, (object, tip), |t, p| {
            cart(t).compose(&cart_to_vicon).inverse().compose(p)
        })?;
        Ok(())
    })
    .unwrap();
    let topics = Topics::parse("object=/vicon/block,tip=/tip").unwrap();
    let read = read_push_log(&d.join("cart.bag"), &topics).unwrap();
    assert_eq!(read.log.object_pose.len(), sim.log.object_pose.len());
    for ((_, a), (_, b)) in read.log.object_pose.iter().zip(&sim.log.object_pose) {
        let close = (a.x - b.x).abs() < 1e-9 && (a.y - b.y).abs() < 1e-9;
        assert!(close && (a.theta - b.theta).abs() < 1e-9, "{a:?} vs {b:?}");
    }
    assert!(
        read.notes.iter().any(|n| n.contains("through /tf")),
        "{:?}",
        read.notes
    );
    std::fs::remove_dir_all(&d).ok();
}

/// ROS 1 definitions the rig bag below carries.
const ROS1_HEADER_POSE: &str =
    "================================================================================\n\
MSG: std_msgs/Header\nuint32 seq\ntime stamp\nstring frame_id\n\
================================================================================\n\
MSG: geometry_msgs/Pose\nPoint position\nQuaternion orientation\n\
================================================================================\n\
MSG: geometry_msgs/Transform\nVector3 translation\nQuaternion rotation\n\
================================================================================\n\
MSG: geometry_msgs/Wrench\nVector3 force\nVector3 torque\n\
================================================================================\n\
MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n\
================================================================================\n\
MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n\
================================================================================\n\
MSG: geometry_msgs/Quaternion\nfloat64 x\nfloat64 y\nfloat64 z\nfloat64 w\n";

/// A ROS 1 header: seq, stamp, frame.
fn ros1_header(b: &mut Vec<u8>, seq: u32, t: f64, frame: &str) {
    let (sec, nsec) = touchtrack_ros::cdr::split_time(t);
    b.extend(seq.to_le_bytes());
    b.extend((sec as u32).to_le_bytes());
    b.extend(nsec.to_le_bytes());
    b.extend((frame.len() as u32).to_le_bytes());
    b.extend(frame.as_bytes());
}

/// A ROS 1 `geometry_msgs/Pose` (or `Transform`): planar position and yaw as a quaternion.
fn ros1_pose7(b: &mut Vec<u8>, p: &Pose2) {
    let (s, c) = (0.5 * p.theta).sin_cos();
    f64s(b, &[p.x, p.y, 0.0, 0.0, 0.0, s, c]);
}

/// A ROS 1 `geometry_msgs/PoseStamped`.
fn ros1_pose_stamped(seq: u32, t: f64, frame: &str, p: &Pose2) -> Vec<u8> {
    let mut b = Vec::new();
    ros1_header(&mut b, seq, t, frame);
    ros1_pose7(&mut b, p);
    b
}

/// The log's object poses as motion capture publishes them (in the `vicon` frame, by
/// `to_vicon(t, pose)`) and its tip poses (in `world`), on the `(object, tip)` connections.
fn write_object_and_tip<W: std::io::Write + std::io::Seek>(
    bag: &mut touchtrack_ros::bag::BagWriter<W>,
    log: &touchtrack_data::PushLog,
    (object, tip): (u32, u32),
    to_vicon: impl Fn(f64, &Pose2) -> Pose2,
) -> std::io::Result<()> {
    for (k, (t, p)) in log.object_pose.iter().enumerate() {
        bag.write(
            object,
            *t,
            &ros1_pose_stamped(k as u32, *t, "vicon", &to_vicon(*t, p)),
        )?;
    }
    for (k, (t, p)) in log.tip.iter().enumerate() {
        bag.write(tip, *t, &ros1_pose_stamped(k as u32, *t, "world", p))?;
    }
    Ok(())
}

/// A ROS 1 `TFMessage` of one transform, `parent → child` at `t`.
fn ros1_transform(seq: u32, t: f64, parent: &str, child: &str, p: &Pose2) -> Vec<u8> {
    let mut b = 1u32.to_le_bytes().to_vec();
    ros1_header(&mut b, seq, t, parent);
    b.extend((child.len() as u32).to_le_bytes());
    b.extend(child.as_bytes());
    ros1_pose7(&mut b, p);
    b
}

fn f64s(b: &mut Vec<u8>, v: &[f64]) {
    for x in v {
        b.extend(x.to_le_bytes());
    }
}

#[test]
fn a_rig_bag_with_a_vendor_tip_a_tf_chain_and_a_wrench_tracks_as_its_json() {
    let d = temp_dir("mcap", "rig");
    let spec = PushSpec {
        ft_sensor: Some([0.25, 0.1]),
        ..PushSpec::mit_push_like(square(), 0.00475)
    };
    let sim = simulate_push(&spec, 12);
    let json_path = d.join("push.json");
    touchtrack_data::write_push_log(
        &json_path,
        &sim.log,
        touchtrack_data::PushLogFormat::PushLog,
    )
    .unwrap();
    let from_json = touchtrack_data::read_push_log(&json_path).unwrap();
    // The rig: motion capture in a `vicon` frame that /tf_static places in `world`, the robot's
    // own Cartesian log for the tip (mm, quaternion, no header), a WrenchStamped F/T.
    let world_to_vicon = Pose2::new(-0.012, 0.004, 2f64.to_radians());
    let quaternion = |theta: f64| {
        let (s, c) = (0.5 * theta).sin_cos();
        [0.0, 0.0, s, c]
    };
    touchtrack_ros::bag::write_bag(&d.join("rig.bag"), |bag| {
        let tf = bag.add_connection(
            "/tf_static",
            "tf2_msgs/TFMessage",
            &format!("geometry_msgs/TransformStamped[] transforms\n================================================================================\nMSG: geometry_msgs/TransformStamped\nHeader header\nstring child_frame_id\nTransform transform\n{ROS1_HEADER_POSE}"),
        );
        let mocap = bag.add_connection(
            "/vicon/block",
            "geometry_msgs/PoseStamped",
            &format!("Header header\ngeometry_msgs/Pose pose\n{ROS1_HEADER_POSE}"),
        );
        let cart = bag.add_connection(
            "/robot/cartesian_log",
            "abb_driver/CartesianLog",
            "float64 x_mm\nfloat64 y_mm\nfloat64 z_mm\nfloat64[4] q\n",
        );
        let ft = bag.add_connection(
            "/netft/data",
            "geometry_msgs/WrenchStamped",
            &format!("Header header\ngeometry_msgs/Wrench wrench\n{ROS1_HEADER_POSE}"),
        );
        let t0 = sim.log.tip[0].0;
        let mut b = 1u32.to_le_bytes().to_vec();
        ros1_header(&mut b, 0, t0, "world");
        b.extend(5u32.to_le_bytes());
        b.extend(b"vicon");
        let w = &world_to_vicon;
        f64s(&mut b, &[w.x, w.y, 0.0]);
        f64s(&mut b, &quaternion(w.theta));
        bag.write(tf, t0, &b)?;
        for (k, (t, p)) in sim.log.object_pose.iter().enumerate() {
            let q = world_to_vicon.inverse().compose(p);
            let mut b = Vec::new();
            ros1_header(&mut b, k as u32, *t, "vicon");
            f64s(&mut b, &[q.x, q.y, 0.0]);
            f64s(&mut b, &quaternion(q.theta));
            bag.write(mocap, *t, &b)?;
        }
        for (t, p) in &sim.log.tip {
            let mut b = Vec::new();
            f64s(&mut b, &[p.x * 1e3, p.y * 1e3, 40.0]);
            f64s(&mut b, &quaternion(p.theta));
            bag.write(cart, *t, &b)?;
        }
        for (k, (t, f)) in sim.log.wrench.iter().enumerate() {
            let mut b = Vec::new();
            ros1_header(&mut b, k as u32, *t, "probe");
            f64s(&mut b, &[f[0], f[1], 0.0, 0.0, 0.0, f[2]]);
            bag.write(ft, *t, &b)?;
        }
        Ok(())
    })
    .unwrap();
    let mapping = d.join("mapping.json");
    std::fs::write(
        &mapping,
        r#"{"object": {"topic": "/vicon/block"},
            "tip": {"topic": "/robot/cartesian_log", "x": "x_mm", "y": "y_mm", "scale": 0.001,
                    "quaternion": ["q.0", "q.1", "q.2", "q.3"], "frame": "world"},
            "wrench": {"topic": "/netft/data"}}"#,
    )
    .unwrap();
    let topics = touchtrack_ros::pushlog::Mapping::read(&mapping)
        .unwrap()
        .topics();
    let from_bag = read_push_log(&d.join("rig.bag"), &topics).unwrap();
    assert!(
        from_bag.notes.iter().any(|n| n.contains("/tf_static")),
        "{:?}",
        from_bag.notes
    );
    // Tracked the same: every pose within 1e-7 (the two inputs differ in their last bits —
    // millimetres, quaternions — and the solver's relinearisation decisions can follow
    // them), every RMSE within 1e-6 relative.
    let opts = touchtrack_track::pushlog::LogTrackOptions::new(square(), 0.00475);
    let a = touchtrack_track::pushlog::track_log(&from_json, &opts).unwrap();
    let b = touchtrack_track::pushlog::track_log(&from_bag.log, &opts).unwrap();
    for (ta, tb) in a.trajectories.iter().zip(&b.trajectories) {
        assert_eq!(ta.len(), tb.len());
        for (pa, pb) in ta.iter().zip(tb) {
            let close = (pa.x - pb.x).abs() < 1e-7
                && (pa.y - pb.y).abs() < 1e-7
                && (pa.theta - pb.theta).abs() < 1e-7;
            assert!(close, "{pa:?} vs {pb:?}");
        }
    }
    for (ma, mb) in a.metrics.iter().zip(&b.metrics) {
        for (x, y) in [
            (ma.trans_rmse_mm, mb.trans_rmse_mm),
            (ma.rot_rmse_deg, mb.rot_rmse_deg),
        ] {
            assert!((x - y).abs() <= 1e-6 * x.abs().max(1e-3), "{x} vs {y}");
        }
    }
    std::fs::remove_dir_all(&d).ok();
}
