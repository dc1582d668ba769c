"""A stand-in for someone else's LED tracker: writes a tracks CSV (docs/log-format.md, "LED
tracks as CSV") of a camera approaching the pbvs tetrahedron, in pure Python.

150 images, 80 ms apart; σ = 0.5 px Gaussian noise (seeded); the camera moves from 1.2 m to
0.5 m and its rotation decays exponentially, like a servo. LED 3 is hidden in images 60–69 and
image 100 sees no LED at all.

Usage: python3 make_tracks.py OUT.csv [SEED]
"""
import math
import random
import sys

FX = FY = 800.0
CX, CY = 384.0, 288.0
EDGE = 0.1


def tetrahedron(a):
    """LedTarget::tetrahedron(a): a regular tetrahedron centred on its centroid."""
    h = a * math.sqrt(2.0 / 3.0)
    raw = [(0.0, 0.0, 0.0), (a, 0.0, 0.0), (a / 2, a * math.sqrt(3) / 2, 0.0), (a / 2, a * math.sqrt(3) / 6, h)]
    g = [sum(p[i] for p in raw) / 4 for i in range(3)]
    return [tuple(p[i] - g[i] for i in range(3)) for p in raw]


def rotation(roll, pitch, yaw):
    """R = Rz(yaw)·Ry(pitch)·Rx(roll), as a row-major 3×3."""
    cr, sr, cp, sp, cy, sy = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch), math.cos(yaw), math.sin(yaw)
    return [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]


def main(path, seed):
    rng = random.Random(seed)
    leds = tetrahedron(EDGE)
    with open(path, "w") as f:
        f.write("# tracks of a camera approaching the pbvs tetrahedron (make_tracks.py)\n")
        f.write("stamp_ns,led_id,u_px,v_px\n")
        for k in range(150):
            t = 0.08 * k
            decay = math.exp(-0.5 * t)
            position = (0.05 * decay, -0.03 * decay, 0.5 + 0.7 * decay)
            r = rotation(math.radians(10) * decay, math.radians(-10) * decay, math.radians(20) * decay)
            stamp = k * 80_000_000
            rows = 0
            for i, p in enumerate(leds):
                if (i == 3 and 60 <= k < 70) or k == 100:
                    continue
                c = [sum(r[j][m] * p[m] for m in range(3)) + position[j] for j in range(3)]
                u = FX * c[0] / c[2] + CX + rng.gauss(0.0, 0.5)
                v = FY * c[1] / c[2] + CY + rng.gauss(0.0, 0.5)
                f.write(f"{stamp},{i},{u:.4f},{v:.4f}\n")
                rows += 1
            if rows == 0:
                f.write(f"{stamp},,,\n")


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 1)
