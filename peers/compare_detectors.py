#!/usr/bin/env python3
"""The LED detectors users would compare pbvs's with, on the very same images.

For each image log (a pbvs MCAP with `/camera/image` PNGs and `/truth/c_from_o`), the true LED
centres are the pinhole projections of the logged truth, and each detector's points are undistorted
with the calibration's distortion (when it has one) to the same pinhole frame. Each detector's points are scored against them: for every true LED in the image,
the distance to the nearest detected point (found when under 1 px), the RMS and the 95th
percentile of those distances, the norm of their mean (the bias), and the detections that are no
LED. Coordinates are pbvs's: the pixel (i, j) covers [i, i+1) x [j, j+1), so OpenCV's and ViSP's
integer pixel centres are shifted by +0.5 px.

Detectors:
  pbvs (tracking, full frame)   `pbvs detect` [--full-frame]; its report gives the time per image.
  OpenCV SimpleBlobDetector     bright blobs, thresholds from pbvs's in 4 DN steps, area >= 1 px,
                                shape filters off.
  OpenCV threshold + moments    connectedComponentsWithStats at pbvs's threshold, then the
                                background-subtracted intensity centroid over the blob's box
                                grown by 2 px: what a careful OpenCV user writes.
  ViSP vpDot2                   initialised at the first image's true centres, then tracked;
                                grey-level precision 0.8 (ViSP's default) and 0.5, and a fixed
                                threshold at pbvs's.

Usage: compare_detectors.py --pbvs PBVS [--visp VISP_DOT2] [--check] LOG.mcap...
(PBVS is a command: a binary, or e.g. "cargo run -q -p pbvs_cli --".) With --check, exits non-zero
unless pbvs finds every LED, with nothing else, and its fitted centres are more accurate than
every OpenCV detector's, in every log.
"""

import argparse
import base64
import json
import math
import os
import re
import shlex
import subprocess
import sys
import tempfile
import time

import cv2
import numpy as np
from mcap.reader import make_reader

MATCH_PX = 1.0


def stamp_ns(message):
    t = message["timestamp"]
    return int(t["sec"]) * 1_000_000_000 + int(t["nsec"])


def read_log(path):
    """Calibration, LED model, and per image (in stamp order) the grey image and the truth."""
    images, truths, calibration, target = {}, {}, None, None
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            topic = channel.topic
            if topic not in ("/camera/image", "/truth/c_from_o", "/camera/calibration", "/target/model"):
                continue
            m = json.loads(message.data)
            if topic == "/camera/image":
                data = np.frombuffer(base64.b64decode(m["data"]), np.uint8)
                images[stamp_ns(m)] = cv2.imdecode(data, cv2.IMREAD_UNCHANGED)
            elif topic == "/truth/c_from_o":
                truths[stamp_ns(m)] = m["pose"]
            elif topic == "/camera/calibration":
                calibration = m
            else:
                target = np.array([[p["x"], p["y"], p["z"]] for p in m["points"]])
    stamps = sorted(s for s in images if s in truths)
    if not stamps or calibration is None or target is None:
        sys.exit(f"{path}: needs /camera/image, /truth/c_from_o, /camera/calibration and /target/model")
    k = np.array(calibration["K"], dtype=float).reshape(3, 3)
    d = np.array(calibration["D"] or [0.0] * 5, dtype=float)
    return stamps, [images[s] for s in stamps], [truths[s] for s in stamps], k, d, target


def project(pose, target, k, d):
    q = pose["orientation"]
    rotation = np.array(
        [
            [1 - 2 * (q["y"] ** 2 + q["z"] ** 2), 2 * (q["x"] * q["y"] - q["z"] * q["w"]),
             2 * (q["x"] * q["z"] + q["y"] * q["w"])],
            [2 * (q["x"] * q["y"] + q["z"] * q["w"]), 1 - 2 * (q["x"] ** 2 + q["z"] ** 2),
             2 * (q["y"] * q["z"] - q["x"] * q["w"])],
            [2 * (q["x"] * q["z"] - q["y"] * q["w"]), 2 * (q["y"] * q["z"] + q["x"] * q["w"]),
             1 - 2 * (q["x"] ** 2 + q["y"] ** 2)],
        ]
    )
    t = np.array([pose["position"][a] for a in "xyz"])
    rvec, _ = cv2.Rodrigues(rotation)
    uv, _ = cv2.projectPoints(target.reshape(-1, 1, 3), rvec, t, k, d)
    return uv.reshape(-1, 2)


def undistort(uv, k, d):
    """Detected raw pixels (pbvs convention) to the pinhole points the truth is in."""
    if len(uv) == 0 or not np.any(d):
        return uv
    # OpenCV's distortion works in its own convention; pbvs's K has the same numbers, so the
    # model is applied to the same coordinates on both sides.
    return cv2.undistortPoints(uv.reshape(-1, 1, 2).astype(float), k, d, P=k).reshape(-1, 2)


def score(truths_uv, detected_uv, shape):
    """Distances from each true LED inside the image to the nearest detection."""
    h, w = shape
    errors, signed, missed, extra = [], [], 0, 0
    for truth, found in zip(truths_uv, detected_uv):
        used = set()
        for p in truth:
            if not (0 <= p[0] < w and 0 <= p[1] < h):
                continue
            if len(found) == 0:
                missed += 1
                continue
            dist = np.linalg.norm(found - p, axis=1)
            j = int(np.argmin(dist))
            if dist[j] < MATCH_PX:
                errors.append(dist[j])
                signed.append(found[j] - p)
                used.add(j)
            else:
                missed += 1
        extra += len(found) - len(used)
    e = np.array(errors)
    return {
        "found": len(errors),
        "missed": missed,
        "extra": extra,
        "rms": math.sqrt(float(np.mean(e**2))) if len(e) else float("nan"),
        "p95": float(np.percentile(e, 95)) if len(e) else float("nan"),
        "bias": float(np.linalg.norm(np.mean(signed, axis=0))) if signed else float("nan"),
    }


def background_and_threshold(image):
    """pbvs's automatic threshold: the median grey level plus 6 robust sigmas (MAD), 3 DN at least."""
    values = image.astype(float).ravel()
    median = float(np.median(values))
    sigma = 1.4826 * float(np.median(np.abs(values - median)))
    return median, median + max(6.0 * sigma, 3.0)


def opencv_simple_blob(images):
    """Tuned for small bright spots: thresholds from pbvs's (of the first image) in steps of 4 DN,
    a blob kept when two thresholds see it, no shape filters."""
    _, threshold = background_and_threshold(images[0])
    params = cv2.SimpleBlobDetector_Params()
    params.filterByColor = True
    params.blobColor = 255
    params.minThreshold = threshold
    params.maxThreshold = 255
    params.thresholdStep = 4
    params.minRepeatability = 2
    params.minDistBetweenBlobs = 3
    params.filterByArea = True
    params.minArea = 1
    params.maxArea = 5000
    params.filterByCircularity = False
    params.filterByInertia = False
    params.filterByConvexity = False
    detector = cv2.SimpleBlobDetector_create(params)
    out, times = [], []
    for image in images:
        start = time.perf_counter()
        keypoints = detector.detect(image)
        times.append((time.perf_counter() - start) * 1e6)
        out.append(np.array([[kp.pt[0] + 0.5, kp.pt[1] + 0.5] for kp in keypoints]).reshape(-1, 2))
    return out, times


def opencv_moments(images):
    """Threshold, connected components, background-subtracted intensity moments, all in OpenCV.
    The background and threshold are pbvs's automatic ones, from the first image (pbvs's tracking
    mode also keeps them from an earlier image)."""
    background, threshold = background_and_threshold(images[0])
    out, times = [], []
    for image in images:
        start = time.perf_counter()
        _, mask = cv2.threshold(image, threshold, 1, cv2.THRESH_BINARY)
        n, _, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
        points = []
        for x, y, w, h, _ in stats[1:]:
            x0, y0 = max(x - 2, 0), max(y - 2, 0)
            x1, y1 = min(x + w + 2, image.shape[1]), min(y + h + 2, image.shape[0])
            m = cv2.moments(cv2.subtract(image[y0:y1, x0:x1].astype(np.float32), background))
            if m["m00"] > 0:
                points.append([x0 + m["m10"] / m["m00"] + 0.5, y0 + m["m01"] / m["m00"] + 0.5])
        times.append((time.perf_counter() - start) * 1e6)
        out.append(np.array(points).reshape(-1, 2))
    return out, times


def visp_dot2(binary, images, truths, precision, gray_min, mode):
    """vpDot2 through peers/visp_dot2.cpp: `track` from the first image's true centres, or `seed`
    at every image's true centres (its centre of gravity without its tracking)."""
    with tempfile.TemporaryDirectory() as tmp:
        paths = []
        for i, image in enumerate(images):
            p = os.path.join(tmp, f"{i:04}.pgm")
            cv2.imwrite(p, image)
            paths.append(p)
        listing = os.path.join(tmp, "list.txt")
        with open(listing, "w") as f:
            f.write(f"{len(truths[0])} {precision} {gray_min} {mode}\n" + "\n".join(paths) + "\n")
        seeds = truths[:1] if mode == "track" else truths
        # ViSP's convention: pixel centres at integers.
        stdin = "".join(f"{u - 0.5} {v - 0.5}\n" for frame in seeds for u, v in frame)
        run = subprocess.run([binary, listing], input=stdin, capture_output=True, text=True, check=True)
    out = [[] for _ in images]
    times = []
    for line in run.stdout.splitlines():
        fields = line.split()
        if fields[0] == "time":
            times.append(float(fields[2]))
        elif fields[4] == "1":
            out[int(fields[0])].append([float(fields[2]) + 0.5, float(fields[3]) + 0.5])
    return [np.array(p).reshape(-1, 2) for p in out], times


def pbvs_detect(binary, log, flags):
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "points.mcap")
        args = shlex.split(binary) + ["detect", log, "--out", out] + flags
        report = subprocess.run(args, capture_output=True, text=True, check=True).stdout
        points = read_log_points(out)
    median = float(re.search(r"([\d.]+) µs per image \(median", report).group(1))
    return points, median


def read_log_points(path):
    points = {}
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(topics=["/camera/leds"]):
            m = json.loads(message.data)
            points[stamp_ns(m)] = np.array([[p["u"], p["v"]] for p in m["points"]]).reshape(-1, 2)
    return points


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--pbvs", required=True, help="the pbvs command")
    parser.add_argument("--check", action="store_true", help="fail unless pbvs finds every LED and is the most accurate")
    parser.add_argument("--visp", help="the visp_dot2 binary (peers/visp_dot2.cpp); skipped without it")
    parser.add_argument("logs", nargs="+")
    args = parser.parse_args()
    print(f"OpenCV {cv2.__version__}; times are per image, median, detection only (no decoding)\n")
    failures = []
    for log in args.logs:
        stamps, images, poses, k, d, target = read_log(log)
        # Every detector's points are undistorted to the pinhole points the truth projects to.
        truths = [project(p, target, k, np.zeros(5)) for p in poses]
        peak = int(max(int(i.max()) for i in images))
        print(f"## {os.path.basename(log)}: {len(images)} images {images[0].shape[1]}x{images[0].shape[0]}, "
              f"{sum(len(t) for t in truths)} true LED centres, brightest pixel {peak} DN\n")
        rows = []
        for label, flags in (("tracking", []), ("full frame", ["--full-frame"]),
                             ("tracking, centroid only", ["--no-refine"]),
                             ("full frame, centroid only", ["--full-frame", "--no-refine"])):
            found, median = pbvs_detect(args.pbvs, log, flags)
            detected = [found.get(s, np.zeros((0, 2))) for s in stamps]
            rows.append((f"pbvs LedDetector, {label}", score(truths, detected, images[0].shape), median))
        for name, detector in (("OpenCV SimpleBlobDetector", opencv_simple_blob),
                               ("OpenCV threshold + intensity moments", opencv_moments)):
            detected, times = detector(images)
            detected = [undistort(p, k, d) for p in detected]
            rows.append((name, score(truths, detected, images[0].shape), float(np.median(times))))
        if args.visp:
            _, threshold = background_and_threshold(images[0])
            for mode in ("track", "seed"):
                for label, precision, gray_min in (("precision 0.8 (default)", 0.8, 0), ("precision 0.5", 0.5, 0),
                                                   (f"threshold {int(threshold)} DN", 0.8, int(threshold))):
                    detected, times = visp_dot2(args.visp, images, truths, precision, gray_min, mode)
                    detected = [undistort(p, k, d) for p in detected]
                    how = "tracked" if mode == "track" else "seeded at the truth"
                    rows.append((f"ViSP vpDot2 {how}, {label}", score(truths, detected, images[0].shape),
                                 float(np.median(times))))
        if args.check:
            pbvs, opencv = rows[0][1], [r[1] for r in rows if r[0].startswith("OpenCV")]
            failures += [f"{log}: pbvs missed {pbvs['missed']} LEDs or found {pbvs['extra']} others"] * bool(
                pbvs["missed"] or pbvs["extra"])
            failures += [f"{log}: an OpenCV detector is as accurate as pbvs ({o['rms']:.4f} px against "
                         f"{pbvs['rms']:.4f} px)" for o in opencv if not o["rms"] > pbvs["rms"]]
        print("| detector | found | missed | not an LED | RMS error px | p95 px | bias px | µs per image |")
        print("|---|---|---|---|---|---|---|---|")
        for name, s, us in rows:
            print(f"| {name} | {s['found']} | {s['missed']} | {s['extra']} | {s['rms']:.4f} | {s['p95']:.4f} "
                  f"| {s['bias']:.4f} | {us:.1f} |")
        print()
    if args.check:
        for f in failures:
            print(f"check failed: {f}", file=sys.stderr)
        if failures:
            sys.exit(1)
        print("pbvs found every LED and nothing else, more accurately than every OpenCV detector: OK")


if __name__ == "__main__":
    main()
