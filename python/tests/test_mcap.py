"""MCAP written by touchtrack opens in the mcap package's reader, and its ROS 2 messages
decode with mcap-ros2-support's CDR decoder: readers that are not ours."""

from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag1 import Reader as Bag1Reader
from rosbags.typesys import Stores, get_typestore

SQUARE = ["--shape", "polygon", "--vertices=-0.0495,-0.0495,0.0495,-0.0495,0.0495,0.0495,-0.0495,0.0495",
          "--probe-radius", "0.00475"]


def test_recordings_and_estimates_open_in_another_reader(cli, tmp_path):
    cli("simulate-push", "--pushes", "1", "--format", "mcap", "--out", tmp_path / "pushes")
    recording = tmp_path / "pushes" / "mcap" / "push_0000.mcap"
    with open(recording, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        topics = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        assert topics == {
            "/object/pose": "geometry_msgs/msg/PoseStamped",
            "/tip/pose": "geometry_msgs/msg/PoseStamped",
            "/ft/wrench": "geometry_msgs/msg/WrenchStamped",
        }
        wrench = next(m for _, _, _, m in reader.iter_decoded_messages(topics=["/ft/wrench"]))
        assert wrench.header.stamp.sec > 0 and wrench.wrench.force.z == 0.0

    cli("track-log", recording, *SQUARE, "--mcap", "--out", tmp_path / "tracked")
    estimate = tmp_path / "tracked" / "push_0000" / "estimate.mcap"
    with open(estimate, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        topics = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        assert topics["/touchtrack/smoothed"] == "geometry_msgs/msg/PoseWithCovarianceStamped"
        assert topics["/touchtrack/contact"] == "std_msgs/msg/Bool"
        assert set(topics) >= {"/touchtrack/causal", "/touchtrack/mocap", "/touchtrack/probe"}
        counts = summary.statistics.channel_message_counts
        smoothed = next(c.id for c in summary.channels.values() if c.topic == "/touchtrack/smoothed")
        assert counts[smoothed] > 100
        last = None
        for _, channel, _, msg in reader.iter_decoded_messages(topics=["/touchtrack/smoothed"]):
            last = msg
        # The planar covariance sits in the x, y, yaw rows of the 6×6.
        assert len(last.pose.covariance) == 36 and last.pose.covariance[0] > 0
        assert last.pose.covariance[35] > 0 and last.pose.covariance[14] == 0


def test_ros1_bags_open_in_rosbags(cli, tmp_path):
    cli("simulate-push", "--pushes", "1", "--format", "bag", "--out", tmp_path / "pushes")
    store = get_typestore(Stores.ROS1_NOETIC)
    with Bag1Reader(Path(tmp_path / "pushes" / "bag" / "push_0000.bag")) as bag:
        topics = {c.topic: c.msgtype for c in bag.connections}
        assert topics == {
            "/object/pose": "geometry_msgs/msg/PoseStamped",
            "/tip/pose": "geometry_msgs/msg/PoseStamped",
            "/ft/wrench": "geometry_msgs/msg/WrenchStamped",
        }
        n = 0
        for conn, _, raw in bag.messages():
            msg = store.deserialize_ros1(raw, conn.msgtype)
            assert msg.header.stamp.sec > 0
            n += 1
        assert n > 1000
    cli("track-log", tmp_path / "pushes" / "bag", *SQUARE, "--out", tmp_path / "tracked")


def test_a_tracked_gel_sequence_goes_out_with_its_tactile_images(cli, small_dataset, tmp_path):
    cli("track", "--data", small_dataset, "--mode", "oracle", "--split", "all", "--mcap",
        "--out", tmp_path / "tracked")
    files = sorted((tmp_path / "tracked").rglob("*.mcap"))
    assert files
    with open(files[0], "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        topics = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        assert topics["/touchtrack/tactile"] == "sensor_msgs/msg/CompressedImage"
        image = next(m for _, _, _, m in reader.iter_decoded_messages(topics=["/touchtrack/tactile"]))
        assert image.format == "png" and bytes(image.data[:4]) == b"\x89PNG"
    cli("eval", "--data", small_dataset, "--modes", "no-tactile,oracle", "--split", "all", "--mcap",
        "--out", tmp_path / "report")
    files = sorted((tmp_path / "report" / "mcap").glob("*.mcap"))
    assert len(files) == 3
    with open(files[0], "rb") as f:
        summary = make_reader(f).get_summary()
        topics = {c.topic for c in summary.channels.values()}
        assert {"/touchtrack/oracle/smoothed", "/touchtrack/no-tactile/causal", "/touchtrack/tactile"} <= topics


def _metrics(out, name):
    import json
    with open(out / name / "metrics.json") as f:
        return json.load(f)["methods"]["smoothed"]


def test_recordings_compressed_by_other_writers_track_as_the_uncompressed(cli, tmp_path):
    """The mcap package's writer chunks with zstd by default; `rosbag record --lz4 / --bz2`
    compresses bags: such files track exactly as the uncompressed recording does."""
    from mcap.writer import CompressionType, Writer
    from rosbags.rosbag1 import Writer as Bag1Writer

    cli("simulate-push", "--pushes", "1", "--format", "all", "--out", tmp_path / "pushes")
    plain = tmp_path / "pushes" / "mcap" / "push_0000.mcap"
    cli("track-log", plain, *SQUARE, "--out", tmp_path / "plain")
    expected = _metrics(tmp_path / "plain", "push_0000")

    for name, compression in [("zstd", CompressionType.ZSTD), ("lz4", CompressionType.LZ4)]:
        rewritten = tmp_path / f"push_{name}.mcap"
        with open(plain, "rb") as src, open(rewritten, "wb") as dst:
            writer = Writer(dst, compression=compression, chunk_size=64 * 1024)
            writer.start(profile="ros2", library="test")
            schemas, channels = {}, {}
            for schema, channel, message in make_reader(src).iter_messages():
                if schema.id not in schemas:
                    schemas[schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
                if channel.id not in channels:
                    channels[channel.id] = writer.register_channel(
                        channel.topic, channel.message_encoding, schemas[schema.id])
                writer.add_message(channels[channel.id], message.log_time, message.data,
                                   message.publish_time, message.sequence)
            writer.finish()
        cli("track-log", rewritten, *SQUARE, "--out", tmp_path / f"out_{name}")
        assert _metrics(tmp_path / f"out_{name}", f"push_{name}") == expected, name

    bag = tmp_path / "pushes" / "bag" / "push_0000.bag"
    cli("track-log", bag, *SQUARE, "--out", tmp_path / "plain_bag")
    expected_bag = _metrics(tmp_path / "plain_bag", "push_0000")
    for name, fmt in [("lz4", Bag1Writer.CompressionFormat.LZ4), ("bz2", Bag1Writer.CompressionFormat.BZ2)]:
        rewritten = tmp_path / f"bag_{name}.bag"
        writer = Bag1Writer(rewritten)
        writer.set_compression(fmt)
        with Bag1Reader(bag) as reader, writer:
            conns = {c.id: writer.add_connection(c.topic, c.msgtype, msgdef=c.msgdef.data, md5sum=c.digest)
                     for c in reader.connections}
            for conn, stamp, raw in reader.messages():
                writer.write(conns[conn.id], stamp, raw)
        cli("track-log", rewritten, *SQUARE, "--out", tmp_path / f"out_bag_{name}")
        assert _metrics(tmp_path / f"out_bag_{name}", f"bag_{name}") == expected_bag, name


_HEADER = """================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
"""
_IMAGE = "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\nuint8[] data\n" + _HEADER
_POSE = ("std_msgs/Header header\ngeometry_msgs/Pose pose\n" + _HEADER + """================================================================================
MSG: geometry_msgs/Pose
geometry_msgs/Point position
geometry_msgs/Quaternion orientation
================================================================================
MSG: geometry_msgs/Point
float64 x
float64 y
float64 z
================================================================================
MSG: geometry_msgs/Quaternion
float64 x
float64 y
float64 z
float64 w
""")


def test_a_gel_recording_written_by_another_writer_imports_as_a_dataset(tmp_path):
    import touchtrack as tt

    """Raw `sensor_msgs/Image` frames (bgr8), poses and a contact flag written by the `mcap`
    package's ROS 2 writer come back through `import_gel` as the frames and poses written."""
    import math

    import numpy as np
    from mcap_ros2.writer import Writer

    path = tmp_path / "gel.mcap"
    rate, n, w, h = 30.0, 90, 8, 6
    rng = np.random.default_rng(4)
    frames = [rng.integers(0, 255, size=(h, w, 3), dtype=np.uint8) for _ in range(n)]
    stamp = lambda t: {"sec": int(t), "nanosec": int(round((t - int(t)) * 1e9))}
    with open(path, "wb") as f:
        writer = Writer(f)
        image = writer.register_msgdef("sensor_msgs/msg/Image", _IMAGE)
        pose = writer.register_msgdef("geometry_msgs/msg/PoseStamped", _POSE)
        flag = writer.register_msgdef("std_msgs/msg/Bool", "bool data\n")
        for k in range(n):
            t = 100.0 + k / rate
            ns = int(round(t * 1e9))
            header = {"stamp": stamp(t), "frame_id": "world"}
            bgr = frames[k][:, :, ::-1].tobytes()
            writer.write_message("/digit", image, {"header": header, "height": h, "width": w,
                                 "encoding": "bgr8", "is_bigendian": 0, "step": 3 * w, "data": bgr},
                                 log_time=ns, publish_time=ns)
            yaw = 0.01 * k
            ee = {"position": {"x": 0.1 + 0.001 * k, "y": 0.0, "z": 0.0},
                  "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)}}
            writer.write_message("/ee", pose, {"header": header, "pose": ee}, log_time=ns, publish_time=ns)
            obj = {"position": {"x": 0.0, "y": 0.0, "z": 0.0},
                   "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}
            writer.write_message("/obj", pose, {"header": header, "pose": obj}, log_time=ns, publish_time=ns)
            writer.write_message("/contact", flag, {"data": 40 <= k < 70}, log_time=ns, publish_time=ns)
        writer.finish()
    out = tmp_path / "data"
    report = tt.import_gel([path], out, topics="image=/digit,sensor=/ee,object=/obj,contact=/contact",
                           shape="disc", size="0.05")
    assert report[0]["frames"] == n and report[0]["episodes"] == 1 and report[0]["contact_frames"] == 30
    rec = tt.read_dataset(out)[0]
    assert len(rec["images"]) == n
    assert np.array_equal(tt.read_image(rec["images"][50]), frames[50])
    assert np.allclose(rec["sensor_measured"][:, 0], 0.1 + 0.001 * np.arange(n), atol=1e-12)
    assert np.allclose(rec["sensor_measured"][:, 2], 0.01 * np.arange(n), atol=1e-9)
    assert rec["contact"].sum() == 30
    with pytest.raises(tt.TouchtrackError, match="/nope"):
        tt.import_gel([path], tmp_path / "bad", topics="image=/nope,sensor=/ee,object=/obj",
                      shape="disc", size="0.05")
