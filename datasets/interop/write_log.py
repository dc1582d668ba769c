"""Writes a log the way docs/log-format.md describes, with the Python `mcap` package only (no
pbvs code): what a user with their own LED tracker would do. `pbvs inspect` must read it.

Usage: python3 write_log.py OUT.mcap
"""
import json
import math
import sys

from mcap.writer import Writer

LED_SCHEMA = {
    "title": "pbvs.LedObservation",
    "type": "object",
    "properties": {
        "timestamp": {"type": "object"},
        "frame_id": {"type": "string"},
        "points": {"type": "array"},
    },
    "required": ["timestamp", "frame_id", "points"],
}

with open(sys.argv[1], "wb") as f:
    w = Writer(f)
    w.start(profile="", library="pbvs interop test")
    schema = w.register_schema("pbvs.LedObservation", "jsonschema", json.dumps(LED_SCHEMA).encode())
    leds = w.register_channel("/camera/leds", "json", schema)
    extra_schema = w.register_schema("my.Custom", "jsonschema", b"{}")
    extra = w.register_channel("/my/own/topic", "json", extra_schema)
    for k in range(30):
        t = k * 40_000_000  # 25 Hz, nanoseconds
        points = [
            {"u": 384 + 60 * math.cos(a + 0.01 * k), "v": 288 + 60 * math.sin(a + 0.01 * k)}  # unlabeled: no id
            for a in (0.0, 2.1, 4.2)
        ] + [{"id": 3, "u": 384.0, "v": 288.0}]
        msg = {"timestamp": {"sec": t // 1_000_000_000, "nsec": t % 1_000_000_000}, "frame_id": "camera", "points": points}
        w.add_message(leds, log_time=t, publish_time=t, data=json.dumps(msg).encode(), sequence=k)
        w.add_message(extra, log_time=t, publish_time=t, data=b'{"anything": true}', sequence=k)
    w.add_metadata("tracker", {"name": "my-tracker", "version": "1"})
    w.finish()
