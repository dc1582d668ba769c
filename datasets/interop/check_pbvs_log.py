"""Reads a log written by `pbvs run --record` with the Python `mcap` package and checks it
against docs/log-format.md: schemas, encodings, message fields, timestamps, metadata.

Usage: python3 check_pbvs_log.py LOG.mcap EXPECTED_FRAMES
"""
import json
import sys

from mcap.reader import make_reader

REQUIRED = {
    "/camera/leds": "pbvs.LedObservation",
    "/camera/calibration": "foxglove.CameraCalibration",
    "/target/model": "pbvs.LedTarget",
    "/truth/c_from_o": "foxglove.PoseInFrame",
    "/control/twist": "pbvs.Twist",
    "/estimate": "pbvs.PoseEstimate",
    "/camera/leds/annotations": "foxglove.ImageAnnotations",
    "/tf": "foxglove.FrameTransform",
}

path, frames = sys.argv[1], int(sys.argv[2])
counts = {}
last_leds = {}
with open(path, "rb") as f:
    reader = make_reader(f)
    for schema, channel, message in reader.iter_messages():
        counts[channel.topic] = counts.get(channel.topic, 0) + 1
        assert schema.encoding == "jsonschema", schema.encoding
        assert channel.message_encoding == "json", channel.message_encoding
        json.loads(schema.data)  # the schema itself is valid JSON
        if channel.topic in REQUIRED:
            assert schema.name == REQUIRED[channel.topic], (channel.topic, schema.name)
        m = json.loads(message.data)
        if "timestamp" in m:
            t = m["timestamp"]["sec"] * 1_000_000_000 + m["timestamp"]["nsec"]
            assert t == message.log_time, (channel.topic, t, message.log_time)
        if channel.topic == "/camera/leds":
            last_leds[message.log_time] = m["points"]
            assert m["frame_id"] == "camera"
            for p in m["points"]:
                assert p["id"] is None or 0 <= p["id"] < 4, p
                assert 0 <= p["u"] < 768 and 0 <= p["v"] < 576, p
        if channel.topic == "/camera/leds/annotations":
            leds = last_leds[message.log_time]
            assert len(m["circles"]) == len(leds), (m, leds)
            for c, p in zip(m["circles"], leds):
                assert (c["position"]["x"], c["position"]["y"]) == (p["u"], p["v"]), (c, p)
        if channel.topic == "/tf":
            assert m["parent_frame_id"] == "camera" and m["child_frame_id"] in ("object", "object_estimated"), m
        if channel.topic == "/truth/c_from_o":
            q = m["pose"]["orientation"]
            norm = (q["x"] ** 2 + q["y"] ** 2 + q["z"] ** 2 + q["w"] ** 2) ** 0.5
            assert abs(norm - 1) < 1e-9, norm
    metadata = {m.name: m.metadata for m in reader.iter_metadata()}

assert counts.get("/camera/leds") == frames, counts
for topic in REQUIRED:
    assert topic in counts, (topic, counts)
assert "scenario_toml" in metadata["pbvs"], metadata
print(f"python mcap read {sum(counts.values())} messages on {len(counts)} topics: OK")
