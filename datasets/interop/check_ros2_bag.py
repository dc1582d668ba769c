"""Decodes every message of a ROS 2 bag written by `pbvs run --record FILE --format ros2` with two
decoders that know nothing of pbvs: `mcap-ros2-support` (the MCAP project's) and `rosbags`
(its own .msg parser and CDR deserializer), from the schema text embedded in the file. Checks
that they agree on every field, that the fields say what docs/log-format.md says, and that the
bag holds the same run as the pbvs JSON log of the same scenario.

Usage: python3 check_ros2_bag.py BAG.mcap JSON_LOG.mcap EXPECTED_FRAMES
"""
import json
import math
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

TYPES = {
    "/camera/camera_info": "sensor_msgs/msg/CameraInfo",
    "/target/model": "pbvs_msgs/msg/LedTarget",
    "/camera/leds": "pbvs_msgs/msg/LedObservation",
    "/camera/leds/detections": "vision_msgs/msg/Detection2DArray",
    "/tf": "tf2_msgs/msg/TFMessage",
    "/truth/c_from_o": "geometry_msgs/msg/PoseStamped",
    "/estimate": "pbvs_msgs/msg/PoseEstimate",
    "/estimate/c_from_o": "geometry_msgs/msg/PoseStamped",
    "/control/twist": "geometry_msgs/msg/TwistStamped",
    "/state/true": "pbvs_msgs/msg/State",
    "/state/estimated": "pbvs_msgs/msg/State",
}

bag, json_log, frames = sys.argv[1], sys.argv[2], int(sys.argv[3])


def plain(value):
    """A decoded message as nested lists and dicts (both decoders' objects alike)."""
    if isinstance(value, (bool, int, float, str)) or value is None:
        return value
    if hasattr(value, "tolist"):  # numpy arrays from rosbags
        return plain(value.tolist())
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    fields = getattr(value, "__slots__", None) or getattr(value, "__dataclass_fields__", None) or vars(value)
    # Constants (UNLABELED) are attributes of rosbags' classes, not fields.
    return {k: plain(getattr(value, k)) for k in fields if not k.startswith("_") and not k.isupper()}


def stamp(header):
    return header["stamp"]["sec"] * 1_000_000_000 + header["stamp"]["nanosec"]


store = get_typestore(Stores.EMPTY)
registered = set()
decoded = {topic: [] for topic in TYPES}
with open(bag, "rb") as f:
    reader = make_reader(f, decoder_factories=[DecoderFactory()])
    header = reader.get_header()
    assert header.profile == "ros2", header.profile
    summary = reader.get_summary()
    for channel in summary.channels.values():
        assert channel.message_encoding == "cdr", channel
        qos = channel.metadata["offered_qos_profiles"]
        assert qos.startswith("- history: 1") and "reliability: 1" in qos, qos
    for schema, channel, message, ros_msg in reader.iter_decoded_messages():
        assert schema.encoding == "ros2msg", schema.encoding
        assert TYPES[channel.topic] == schema.name, (channel.topic, schema.name)
        if schema.name not in registered:
            store.register(get_types_from_msg(schema.data.decode(), schema.name))
            registered.add(schema.name)
        theirs = plain(store.deserialize_cdr(message.data, schema.name))
        ours = plain(ros_msg)
        assert ours == theirs, (channel.topic, ours, theirs)
        if "header" in ours:
            assert stamp(ours["header"]) == message.log_time, (channel.topic, ours["header"], message.log_time)
        decoded[channel.topic].append(ours)

for topic, messages in decoded.items():
    expected = 1 if topic in ("/camera/camera_info", "/target/model") else frames
    if topic == "/tf":
        expected = frames + len(decoded["/estimate/c_from_o"])
    if topic == "/estimate/c_from_o":
        expected = sum(1 for e in decoded["/estimate"] if e["valid"])
    assert len(messages) == expected, (topic, len(messages), expected)

info = decoded["/camera/camera_info"][0]
assert info["k"] == [800.0, 0.0, 384.0, 0.0, 800.0, 288.0, 0.0, 0.0, 1.0], info["k"]
assert (info["width"], info["height"], info["distortion_model"]) == (768, 576, "plumb_bob"), info
assert all(d == 0.0 for d in info["d"]), info["d"]
assert len(decoded["/target/model"][0]["points"]) == 4
for leds, detections in zip(decoded["/camera/leds"], decoded["/camera/leds/detections"]):
    assert leds["header"]["frame_id"] == "camera"
    assert len(leds["points"]) == len(detections["detections"])
    for p, d in zip(leds["points"], detections["detections"]):
        centre = d["bbox"]["center"]["position"]
        assert (centre["x"], centre["y"]) == (p["u"], p["v"]), (p, d)
        ids = [r["hypothesis"]["class_id"] for r in d["results"]]
        assert ids == ([] if p["id"] == -1 else [str(p["id"])]), (p, ids)
for tf in decoded["/tf"]:
    (t,) = tf["transforms"]
    assert t["header"]["frame_id"] == "camera" and t["child_frame_id"] in ("object", "object_estimated"), t
    q = t["transform"]["rotation"]
    assert abs(math.sqrt(q["x"] ** 2 + q["y"] ** 2 + q["z"] ** 2 + q["w"] ** 2) - 1) < 1e-9, q
for twist in decoded["/control/twist"]:
    assert twist["header"]["frame_id"] == "camera", twist

# The same run as the JSON log: the same points, ids, truth and twists, bit for bit.
with open(json_log, "rb") as f:
    by_topic = {}
    for schema, channel, message in make_reader(f).iter_messages():
        by_topic.setdefault(channel.topic, []).append(json.loads(message.data))
for ros, js in zip(decoded["/camera/leds"], by_topic["/camera/leds"]):
    assert [(p["id"], p["u"], p["v"]) for p in ros["points"]] == [
        (-1 if p["id"] is None else p["id"], p["u"], p["v"]) for p in js["points"]
    ], (ros, js)
for ros, js in zip(decoded["/truth/c_from_o"], by_topic["/truth/c_from_o"]):
    assert ros["pose"] == {"position": js["pose"]["position"], "orientation": js["pose"]["orientation"]}, (ros, js)
for ros, js in zip(decoded["/control/twist"], by_topic["/control/twist"]):
    assert ros["twist"] == {"linear": js["linear"], "angular": js["angular"]}, (ros, js)
assert len(by_topic["/camera/leds"]) == frames

print(
    f"{bag}: {sum(len(m) for m in decoded.values())} messages decoded alike by mcap-ros2-support "
    f"and rosbags, the same run as {json_log}: OK"
)
