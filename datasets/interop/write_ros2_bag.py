"""Writes a ROS 2 bag the way a real robot's recording looks, with the MCAP project's
`mcap-ros2-support` and nothing of pbvs: the standard message definitions written out here,
a camera with lens distortion (plumb_bob), LED detections as vision_msgs/Detection2DArray in
the camera's optical frame, a commanded TwistStamped, and motion-capture ground truth as TF
(world → camera_link moving, camera_link → camera_optical and world → target static, on /tf
and /tf_static). Stamps are wall-clock times; each message is logged 4–6 ms after its stamp, as
a recorder receives it.

The LED model is pbvs's built-in tetrahedron as docs/log-format.md gives it (edge 0.1 m).
`pbvs evaluate BAG --target-edge-m 0.1 --object-frame target` must score it against the truth.

Usage: python3 write_ros2_bag.py BAG.mcap
"""
import math
import random
import sys

import numpy as np
from mcap_ros2.writer import Writer

SEP = "=" * 80
TIME = "int32 sec\nuint32 nanosec\n"
HEADER = "builtin_interfaces/Time stamp\nstring frame_id\n"


def msgdef(top, deps):
    return top + "".join(f"{SEP}\nMSG: {name}\n{text}" for name, text in deps)


CAMERA_INFO = msgdef(
    "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\nfloat64[] d\n"
    "float64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\nuint32 binning_y\nRegionOfInterest roi\n",
    [
        ("std_msgs/Header", HEADER),
        ("builtin_interfaces/Time", TIME),
        ("sensor_msgs/RegionOfInterest", "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n"),
    ],
)
VEC3 = "float64 x\nfloat64 y\nfloat64 z\n"
QUAT = "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"
DETECTIONS = msgdef(
    "std_msgs/Header header\nDetection2D[] detections\n",
    [
        ("std_msgs/Header", HEADER),
        ("builtin_interfaces/Time", TIME),
        ("vision_msgs/Detection2D", "std_msgs/Header header\nObjectHypothesisWithPose[] results\nBoundingBox2D bbox\nstring id\n"),
        ("vision_msgs/ObjectHypothesisWithPose", "ObjectHypothesis hypothesis\ngeometry_msgs/PoseWithCovariance pose\n"),
        ("vision_msgs/ObjectHypothesis", "string class_id\nfloat64 score\n"),
        ("geometry_msgs/PoseWithCovariance", "Pose pose\nfloat64[36] covariance\n"),
        ("geometry_msgs/Pose", "Point position\nQuaternion orientation\n"),
        ("geometry_msgs/Point", VEC3),
        ("geometry_msgs/Quaternion", QUAT),
        ("vision_msgs/BoundingBox2D", "vision_msgs/Pose2D center\nfloat64 size_x\nfloat64 size_y\n"),
        ("vision_msgs/Pose2D", "vision_msgs/Point2D position\nfloat64 theta\n"),
        ("vision_msgs/Point2D", "float64 x\nfloat64 y\n"),
    ],
)
TWIST = msgdef(
    "std_msgs/Header header\nTwist twist\n",
    [("std_msgs/Header", HEADER), ("builtin_interfaces/Time", TIME), ("geometry_msgs/Twist", "Vector3 linear\nVector3 angular\n"), ("geometry_msgs/Vector3", VEC3)],
)
TF = msgdef(
    "geometry_msgs/TransformStamped[] transforms\n",
    [
        ("geometry_msgs/TransformStamped", "std_msgs/Header header\nstring child_frame_id\nTransform transform\n"),
        ("std_msgs/Header", HEADER),
        ("builtin_interfaces/Time", TIME),
        ("geometry_msgs/Transform", "Vector3 translation\nQuaternion rotation\n"),
        ("geometry_msgs/Vector3", VEC3),
        ("geometry_msgs/Quaternion", QUAT),
    ],
)

# pbvs's tetrahedron, edge a, centred on the LED centroid (docs/log-format.md), ids 0–3.
A = 0.1
LEDS = np.array([
    [-A / 2, -A / (2 * math.sqrt(3)), -A / (2 * math.sqrt(6))],
    [A / 2, -A / (2 * math.sqrt(3)), -A / (2 * math.sqrt(6))],
    [0.0, A / math.sqrt(3), -A / (2 * math.sqrt(6))],
    [0.0, 0.0, A * math.sqrt(6) / 4],
])
FX, FY, CX, CY, W, H = 810.0, 805.0, 380.0, 290.0, 768, 576
D = [-0.21, 0.06, 0.0008, -0.0004, 0.0]  # k1 k2 p1 p2 k3
RATE_HZ, FRAMES, NOISE_PX, T0 = 30.0, 150, 0.3, 1_760_000_000 * 10**9


def rot(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k


def quat(r):
    """(x, y, z, w) of a rotation matrix."""
    w = math.sqrt(max(0.0, 1 + r[0, 0] + r[1, 1] + r[2, 2])) / 2
    x = math.copysign(math.sqrt(max(0.0, 1 + r[0, 0] - r[1, 1] - r[2, 2])) / 2, r[2, 1] - r[1, 2])
    y = math.copysign(math.sqrt(max(0.0, 1 - r[0, 0] + r[1, 1] - r[2, 2])) / 2, r[0, 2] - r[2, 0])
    z = math.copysign(math.sqrt(max(0.0, 1 - r[0, 0] - r[1, 1] + r[2, 2])) / 2, r[1, 0] - r[0, 1])
    return x, y, z, w


def so3_log(r):
    c = max(-1.0, min(1.0, (np.trace(r) - 1) / 2))
    angle = math.acos(c)
    v = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]]) / 2
    return v if angle < 1e-9 else v * angle / math.sin(angle)


# The target stands in the world; the optical frame looks at it from 0.55–0.75 m, moving.
WORLD_FROM_TARGET = (rot([0, 0, 1], 0.3), np.array([1.0, 0.2, 0.4]))
LINK_FROM_OPTICAL = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], float)  # REP 103 optical frame


def world_from_optical(t):
    s = t / (FRAMES / RATE_HZ)
    r_t, p_t = WORLD_FROM_TARGET
    # Around the target: the camera's optical axis (+z) points at it, with a slow roll.
    eye = p_t + r_t @ np.array([0.12 * math.sin(2 * s), -0.08 + 0.1 * s, -0.75 + 0.2 * s])
    z = (p_t - eye) / np.linalg.norm(p_t - eye)
    x = np.cross([0.0, 0.0, 1.0], z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.column_stack([x, y, z]) @ rot([0, 0, 1], 0.2 * math.sin(3 * s)), eye


def distort(x, y):
    k1, k2, p1, p2, k3 = D
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2 * r2 + k3 * r2 ** 3
    return x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x), y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y


def header(stamp, frame):
    return {"stamp": {"sec": stamp // 10**9, "nanosec": stamp % 10**9}, "frame_id": frame}


def transform(stamp, parent, child, r, p):
    x, y, z, w = quat(r)
    return {
        "header": header(stamp, parent),
        "child_frame_id": child,
        "transform": {"translation": {"x": p[0], "y": p[1], "z": p[2]}, "rotation": {"x": x, "y": y, "z": z, "w": w}},
    }


rng = random.Random(20261216)
with open(sys.argv[1], "wb") as f:
    w = Writer(f)
    schemas = {
        "info": w.register_msgdef("sensor_msgs/msg/CameraInfo", CAMERA_INFO),
        "det": w.register_msgdef("vision_msgs/msg/Detection2DArray", DETECTIONS),
        "twist": w.register_msgdef("geometry_msgs/msg/TwistStamped", TWIST),
        "tf": w.register_msgdef("tf2_msgs/msg/TFMessage", TF),
    }
    r_t, p_t = WORLD_FROM_TARGET
    static = {"transforms": [
        transform(T0, "camera_link", "camera_optical", LINK_FROM_OPTICAL, np.zeros(3)),
        transform(T0, "world", "target", r_t, p_t),
    ]}
    w.write_message("/tf_static", schemas["tf"], static, log_time=T0, publish_time=T0)
    dt = 1.0 / RATE_HZ
    for i in range(FRAMES):
        stamp = T0 + round(i * dt * 1e9)
        received = stamp + rng.randint(4_000_000, 6_000_000)
        r_w, p_w = world_from_optical(i * dt)
        # Motion capture at 120 Hz, in between the images.
        for j in range(4):
            ts = stamp + round(j * dt / 4 * 1e9)
            r_m, p_m = world_from_optical(i * dt + j * dt / 4)
            tf = {"transforms": [transform(ts, "world", "camera_link", r_m @ LINK_FROM_OPTICAL.T, p_m)]}
            w.write_message("/tf", schemas["tf"], tf, log_time=ts + 1_000_000, publish_time=ts)
        info = {
            "header": header(stamp, "camera_optical"), "height": H, "width": W, "distortion_model": "plumb_bob",
            "d": D, "k": [FX, 0, CX, 0, FY, CY, 0, 0, 1], "r": [1, 0, 0, 0, 1, 0, 0, 0, 1],
            "p": [FX, 0, CX, 0, 0, FY, CY, 0, 0, 0, 1, 0], "binning_x": 0, "binning_y": 0,
            "roi": {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0, "do_rectify": False},
        }
        w.write_message("/camera/camera_info", schemas["info"], info, log_time=received, publish_time=stamp)
        detections = []
        for led_id, led in enumerate(LEDS):
            p_c = r_w.T @ (p_t + r_t @ led - p_w)
            xd, yd = distort(p_c[0] / p_c[2], p_c[1] / p_c[2])
            u, v = FX * xd + CX + rng.gauss(0, NOISE_PX), FY * yd + CY + rng.gauss(0, NOISE_PX)
            hypothesis = {"hypothesis": {"class_id": str(led_id), "score": 0.97},
                          "pose": {"pose": {"position": {"x": 0, "y": 0, "z": 0}, "orientation": {"x": 0, "y": 0, "z": 0, "w": 1}},
                                   "covariance": [0.0] * 36}}
            detections.append({"header": header(stamp, "camera_optical"), "results": [hypothesis],
                               "bbox": {"center": {"position": {"x": u, "y": v}, "theta": 0.0}, "size_x": 9.0, "size_y": 9.0},
                               "id": ""})
        w.write_message("/leds/detections", schemas["det"], {"header": header(stamp, "camera_optical"), "detections": detections},
                        log_time=received, publish_time=stamp)
        # The commanded twist of the optical frame, in its own axes, held until the next image.
        r_n, p_n = world_from_optical((i + 1) * dt)
        omega = so3_log(r_w.T @ r_n) / dt
        v = r_w.T @ (p_n - p_w) / dt
        twist = {"header": header(stamp, "camera_optical"),
                 "twist": {"linear": dict(zip("xyz", v.tolist())), "angular": dict(zip("xyz", omega.tolist()))}}
        w.write_message("/servo/twist", schemas["twist"], twist, log_time=received, publish_time=stamp)
    w.finish()
print(f"{sys.argv[1]}: {FRAMES} frames, plumb_bob camera, Detection2DArray, TwistStamped, mocap TF")
