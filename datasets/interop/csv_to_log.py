"""Converts a tracks CSV (docs/log-format.md, "LED tracks as CSV") into a pbvs log with the
Python `mcap` package only, as `pbvs dataset import-csv` does in Rust. The schemas come from
datasets/schemas/, the files pbvs itself embeds.

Usage: python3 csv_to_log.py TRACKS.csv OUT.mcap [--fx 800] [--fy FX] [--cx W/2] [--cy H/2]
                             [--width 768] [--height 576] [--edge 0.1]
"""
import argparse
import json
import math
import os

from mcap.writer import CompressionType, Writer

SCHEMAS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "schemas")


def tetrahedron(a):
    h = a * math.sqrt(2.0 / 3.0)
    raw = [(0.0, 0.0, 0.0), (a, 0.0, 0.0), (a / 2, a * math.sqrt(3) / 2, 0.0), (a / 2, a * math.sqrt(3) / 6, h)]
    g = [sum(p[i] for p in raw) / 4 for i in range(3)]
    return [{"x": p[0] - g[0], "y": p[1] - g[1], "z": p[2] - g[2]} for p in raw]


def read_tracks(path):
    """[(stamp_ns, [point, ...])] in file order; rows of one image are consecutive."""
    frames, header = [], None
    with open(path) as f:
        for n, line in enumerate(f, 1):
            line = line.strip()
            if not line or line.startswith("#"):
                continue
            fields = [x.strip() for x in line.split(",")]
            if header is None:
                header = {name: i for i, name in enumerate(fields)}
                missing = {"stamp_ns", "led_id", "u_px", "v_px"} - header.keys()
                assert not missing, f"line {n}: the header lacks {sorted(missing)}"
                continue
            stamp = int(fields[header["stamp_ns"]])
            if not frames or frames[-1][0] != stamp:
                assert not frames or stamp > frames[-1][0], f"line {n}: stamps must increase"
                frames.append((stamp, []))
            led, u, v = (fields[header[c]] for c in ("led_id", "u_px", "v_px"))
            if led == u == v == "":
                continue  # an image with no LED
            u, v = float(u), float(v)
            assert math.isfinite(u) and math.isfinite(v), f"line {n}: pixels must be finite"
            frames[-1][1].append({"id": int(led) if led else None, "u": u, "v": v})
    return frames


def stamp(ns):
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("csv")
    ap.add_argument("out")
    ap.add_argument("--fx", type=float, default=800.0)
    ap.add_argument("--fy", type=float)
    ap.add_argument("--cx", type=float)
    ap.add_argument("--cy", type=float)
    ap.add_argument("--width", type=int, default=768)
    ap.add_argument("--height", type=int, default=576)
    ap.add_argument("--edge", type=float, default=0.1)
    a = ap.parse_args()
    fy = a.fy if a.fy is not None else a.fx
    cx = a.cx if a.cx is not None else a.width / 2
    cy = a.cy if a.cy is not None else a.height / 2
    frames = read_tracks(a.csv)
    with open(a.out, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start(profile="", library="pbvs csv_to_log.py")
        channels = {}
        for topic, name in [
            ("/camera/calibration", "foxglove.CameraCalibration"),
            ("/target/model", "pbvs.LedTarget"),
            ("/camera/leds", "pbvs.LedObservation"),
        ]:
            with open(os.path.join(SCHEMAS, name + ".json"), "rb") as s:
                schema = w.register_schema(name, "jsonschema", s.read())
            channels[topic] = w.register_channel(topic, "json", schema)
        t0 = frames[0][0]
        calibration = {
            "timestamp": stamp(t0), "frame_id": "camera", "width": a.width, "height": a.height,
            "distortion_model": "plumb_bob", "D": [],
            "K": [a.fx, 0, cx, 0, fy, cy, 0, 0, 1],
            "R": [1, 0, 0, 0, 1, 0, 0, 0, 1],
            "P": [a.fx, 0, cx, 0, 0, fy, cy, 0, 0, 0, 1, 0],
        }
        target = {"frame_id": "object", "points": tetrahedron(a.edge)}
        for topic, msg in [("/camera/calibration", calibration), ("/target/model", target)]:
            w.add_message(channels[topic], log_time=t0, publish_time=t0, data=json.dumps(msg).encode())
        for seq, (ns, points) in enumerate(frames):
            msg = {"timestamp": stamp(ns), "frame_id": "camera", "points": points}
            w.add_message(channels["/camera/leds"], log_time=ns, publish_time=ns, sequence=seq, data=json.dumps(msg).encode())
        w.add_metadata("tracker", {"name": "csv_to_log.py", "source": os.path.basename(a.csv)})
        w.finish()
    print(f"{a.out}: {len(frames)} images from {a.csv}")


if __name__ == "__main__":
    main()
