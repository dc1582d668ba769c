//! CDR payloads of the ROS 2 messages pbvs writes (the layouts of [`super::types::MESSAGES`]).

use pbvs_core::{LedPoint, LedTarget, Pose, Timestamp, Twist, nalgebra::Vector3};

use super::cdr::CdrWriter;
use crate::calibration::CameraCalibration;
use crate::schema;

fn header(w: &mut CdrWriter, stamp: Timestamp, frame_id: &str) {
    // builtin_interfaces/Time: int32 sec, uint32 nanosec; the writer checks stamps against the
    // u32 seconds of the JSON schema, and ROS's int32 seconds hold until 2038.
    w.i32(i32::try_from(stamp.0 / 1_000_000_000).unwrap_or(i32::MAX));
    w.u32((stamp.0 % 1_000_000_000) as u32);
    w.string(frame_id);
}

fn vector3(w: &mut CdrWriter, v: &Vector3<f64>) {
    w.f64(v.x);
    w.f64(v.y);
    w.f64(v.z);
}

fn pose(w: &mut CdrWriter, p: &Pose) {
    vector3(w, &p.translation.vector);
    let q = p.rotation.quaternion();
    for c in [q.i, q.j, q.k, q.w] {
        w.f64(c);
    }
}

/// `pbvs_msgs/msg/LedObservation`.
#[must_use]
pub fn led_observation(stamp: Timestamp, frame_id: &str, points: &[LedPoint]) -> Vec<u8> {
    let mut w = CdrWriter::new();
    header(&mut w, stamp, frame_id);
    w.sequence_len(points.len());
    for p in points {
        w.i32(p.id.map_or(-1, |id| i32::try_from(id).unwrap_or(i32::MAX)));
        w.f64(p.uv.x);
        w.f64(p.uv.y);
    }
    w.finish()
}

/// `vision_msgs/msg/Detection2DArray` (Humble and later): one detection per LED, a box of
/// `size_px` centred on it, the LED id as `results[0].hypothesis.class_id` (no result for an
/// unlabeled LED).
#[must_use]
pub fn detections(stamp: Timestamp, frame_id: &str, points: &[LedPoint], size_px: f64) -> Vec<u8> {
    let mut w = CdrWriter::new();
    header(&mut w, stamp, frame_id);
    w.sequence_len(points.len());
    for p in points {
        header(&mut w, stamp, frame_id);
        match p.id {
            Some(id) => {
                w.sequence_len(1);
                w.string(&id.to_string());
                w.f64(1.0);
                pose(&mut w, &Pose::identity());
                for _ in 0..36 {
                    w.f64(0.0);
                }
            }
            None => w.sequence_len(0),
        }
        w.f64(p.uv.x);
        w.f64(p.uv.y);
        w.f64(0.0); // theta
        w.f64(size_px);
        w.f64(size_px);
        w.string(&p.id.map(|id| format!("led{id}")).unwrap_or_default());
    }
    w.finish()
}

/// `sensor_msgs/msg/CameraInfo`.
#[must_use]
pub fn camera_info(stamp: Timestamp, c: &CameraCalibration) -> Vec<u8> {
    let mut w = CdrWriter::new();
    header(&mut w, stamp, &c.frame_id);
    w.u32(c.height);
    w.u32(c.width);
    w.string(&c.distortion_model);
    w.sequence_len(c.d.len());
    for &x in c.d.iter().chain(&c.k).chain(&c.r).chain(&c.p) {
        w.f64(x);
    }
    w.u32(c.binning.0);
    w.u32(c.binning.1);
    let (x, y, width, height) = c.roi;
    for v in [x, y, height, width] {
        w.u32(v);
    }
    w.bool(false);
    w.finish()
}

/// `pbvs_msgs/msg/LedTarget`.
#[must_use]
pub fn led_target(stamp: Timestamp, frame_id: &str, target: &LedTarget) -> Vec<u8> {
    let mut w = CdrWriter::new();
    header(&mut w, stamp, frame_id);
    w.sequence_len(target.len());
    for p in target.points_in_object() {
        vector3(&mut w, &p.coords);
    }
    w.finish()
}

/// `geometry_msgs/msg/PoseStamped`.
#[must_use]
pub fn pose_stamped(stamp: Timestamp, frame_id: &str, p: &Pose) -> Vec<u8> {
    let mut w = CdrWriter::new();
    header(&mut w, stamp, frame_id);
    pose(&mut w, p);
    w.finish()
}

/// `tf2_msgs/msg/TFMessage` of one transform `parent → child` (`p` = `parent_from_child`).
#[must_use]
pub fn tf_message(stamp: Timestamp, parent: &str, child: &str, p: &Pose) -> Vec<u8> {
    let mut w = CdrWriter::new();
    w.sequence_len(1);
    header(&mut w, stamp, parent);
    w.string(child);
    pose(&mut w, p);
    w.finish()
}

/// `geometry_msgs/msg/TwistStamped`.
#[must_use]
pub fn twist_stamped(stamp: Timestamp, frame_id: &str, t: &Twist) -> Vec<u8> {
    let mut w = CdrWriter::new();
    header(&mut w, stamp, frame_id);
    vector3(&mut w, &t.linear);
    vector3(&mut w, &t.angular);
    w.finish()
}

/// `pbvs_msgs/msg/State`.
#[must_use]
pub fn state(stamp: Timestamp, x: &Vector3<f64>, y: &Vector3<f64>) -> Vec<u8> {
    let mut w = CdrWriter::new();
    header(&mut w, stamp, "camera");
    vector3(&mut w, x);
    vector3(&mut w, y);
    w.finish()
}

/// `pbvs_msgs/msg/PoseEstimate` from the log's estimate message (`c_from_o` absent: not
/// valid, identity written).
#[must_use]
pub fn pose_estimate(stamp: Timestamp, e: &schema::PoseEstimate, c_from_o: Option<&Pose>) -> Vec<u8> {
    let mut w = CdrWriter::new();
    header(&mut w, stamp, "camera");
    w.string(&e.estimator);
    w.bool(c_from_o.is_some());
    pose(&mut w, c_from_o.unwrap_or(&Pose::identity()));
    w.bool(e.covariance.is_some());
    let cov = e.covariance.as_deref().unwrap_or(&[]);
    for i in 0..36 {
        w.f64(cov.get(i).copied().unwrap_or(0.0));
    }
    w.f64(e.reprojection_rms_px.unwrap_or(0.0));
    w.u32(e.iterations.unwrap_or(0));
    w.string(e.error.as_deref().unwrap_or(""));
    w.finish()
}

/// `sensor_msgs/msg/CompressedImage`: `format` as `image_transport` names it
/// (`"mono8; png compressed"`), `data` the compressed bytes.
#[must_use]
pub fn compressed_image(stamp: Timestamp, frame_id: &str, format: &str, data: &[u8]) -> Vec<u8> {
    let mut w = CdrWriter::new();
    header(&mut w, stamp, frame_id);
    w.string(format);
    w.sequence_len(data.len());
    for &b in data {
        w.u8(b);
    }
    w.finish()
}

/// `sensor_msgs/msg/Image`: `height` rows of `step` bytes in `encoding` (`mono8`, `mono16`, …).
#[must_use]
#[allow(clippy::too_many_arguments)]
pub fn image(
    stamp: Timestamp,
    frame_id: &str,
    width: u32,
    height: u32,
    encoding: &str,
    big_endian: bool,
    step: u32,
    data: &[u8],
) -> Vec<u8> {
    let mut w = CdrWriter::new();
    header(&mut w, stamp, frame_id);
    w.u32(height);
    w.u32(width);
    w.string(encoding);
    w.u8(u8::from(big_endian));
    w.u32(step);
    w.sequence_len(data.len());
    for &b in data {
        w.u8(b);
    }
    w.finish()
}
