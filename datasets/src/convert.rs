//! Conversions between core types and log messages.

use pbvs_core::{
    LedTarget, PinholeIntrinsics, Pose, Timestamp, Twist,
    nalgebra::{Point3, Quaternion, Translation3, UnitQuaternion, Vector3},
};

use crate::schema;

pub(crate) fn vec3(v: &Vector3<f64>) -> schema::Vector3 {
    schema::Vector3 { x: v.x, y: v.y, z: v.z }
}

pub(crate) fn from_vec3(v: &schema::Vector3) -> Vector3<f64> {
    Vector3::new(v.x, v.y, v.z)
}

pub(crate) fn pose(p: &Pose) -> schema::Pose {
    let q = p.rotation.quaternion();
    schema::Pose {
        position: vec3(&p.translation.vector),
        orientation: schema::Quaternion { x: q.i, y: q.j, z: q.k, w: q.w },
    }
}

/// `None` when the quaternion is not a finite, non-zero rotation.
pub(crate) fn from_pose(p: &schema::Pose) -> Option<Pose> {
    let o = &p.orientation;
    let q = Quaternion::new(o.w, o.x, o.y, o.z);
    let n = q.norm();
    if !(n.is_finite() && n > 1e-6) {
        return None;
    }
    let t = from_vec3(&p.position);
    if !t.iter().all(|v| v.is_finite()) {
        return None;
    }
    Some(Pose::from_parts(Translation3::from(t), unit(q)))
}

/// A quaternion of non-zero finite norm as a rotation. One already of unit norm to round-off
/// is kept as it is, so a pose read and written again keeps every bit.
pub(crate) fn unit(q: Quaternion<f64>) -> UnitQuaternion<f64> {
    if (q.norm() - 1.0).abs() <= 4.0 * f64::EPSILON {
        UnitQuaternion::new_unchecked(q)
    } else {
        UnitQuaternion::from_quaternion(q)
    }
}

/// The schema's time; the writer checks every stamp against [`schema::Time::MAX_NANOS`] first.
pub(crate) fn time(t: Timestamp) -> schema::Time {
    schema::Time::from_nanos(t.0).unwrap_or(schema::Time { sec: u32::MAX, nsec: 999_999_999 })
}

pub(crate) fn calibration(k: &PinholeIntrinsics, stamp: Timestamp) -> schema::CameraCalibration {
    schema::CameraCalibration {
        timestamp: time(stamp),
        frame_id: "camera".into(),
        // 0 × 0: the image size is not known (the schema's fields are required).
        width: k.image_size.map_or(0, |s| s.width),
        height: k.image_size.map_or(0, |s| s.height),
        distortion_model: "plumb_bob".into(),
        D: vec![],
        K: [k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0],
        R: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        P: [k.fx, 0.0, k.cx, 0.0, 0.0, k.fy, k.cy, 0.0, 0.0, 0.0, 1.0, 0.0],
    }
}

/// A calibration as logged, for `foxglove.CameraCalibration` (which has no binning or region of
/// interest: `None` when the calibration has either).
pub(crate) fn logged_calibration(
    c: &crate::calibration::CameraCalibration,
    stamp: Timestamp,
) -> Option<schema::CameraCalibration> {
    let plain = c.binning.0 <= 1 && c.binning.1 <= 1 && c.roi == (0, 0, 0, 0);
    plain.then(|| schema::CameraCalibration {
        timestamp: time(stamp),
        frame_id: c.frame_id.clone(),
        width: c.width,
        height: c.height,
        distortion_model: c.distortion_model.clone(),
        D: c.d.clone(),
        K: c.k,
        R: c.r,
        P: c.p,
    })
}

pub(crate) fn target(t: &LedTarget) -> schema::LedTarget {
    schema::LedTarget {
        frame_id: "object".into(),
        points: t.points_in_object().iter().map(|p| vec3(&p.coords)).collect(),
    }
}

pub(crate) fn from_target(t: &schema::LedTarget) -> LedTarget {
    LedTarget::from_points(t.points.iter().map(|p| Point3::new(p.x, p.y, p.z)).collect())
}

pub(crate) fn twist(t: &Twist, stamp: Timestamp) -> schema::Twist {
    schema::Twist {
        timestamp: time(stamp),
        frame_id: "camera".into(),
        linear: vec3(&t.linear),
        angular: vec3(&t.angular),
    }
}

/// The LED points as Foxglove circles (green: labelled, orange: unlabeled) with their ids.
pub(crate) fn annotations(obs: &pbvs_core::Observation) -> schema::ImageAnnotations {
    let timestamp = time(obs.stamp);
    let colour = |r, g, b, a| schema::Color { r, g, b, a };
    let (clear, white) = (colour(0.0, 0.0, 0.0, 0.0), colour(1.0, 1.0, 1.0, 1.0));
    let circles = obs
        .points
        .iter()
        .map(|p| schema::CircleAnnotation {
            timestamp,
            position: schema::Point2 { x: p.uv.x, y: p.uv.y },
            diameter: 14.0,
            thickness: 2.0,
            fill_color: clear,
            outline_color: if p.id.is_some() {
                colour(0.2, 0.9, 0.3, 1.0)
            } else {
                colour(1.0, 0.6, 0.1, 1.0)
            },
        })
        .collect();
    let texts = obs
        .points
        .iter()
        .filter_map(|p| {
            Some(schema::TextAnnotation {
                timestamp,
                position: schema::Point2 { x: p.uv.x + 9.0, y: p.uv.y - 9.0 },
                text: p.id?.to_string(),
                font_size: 14.0,
                text_color: white,
                background_color: colour(0.0, 0.0, 0.0, 0.5),
            })
        })
        .collect();
    schema::ImageAnnotations { circles, points: Vec::new(), texts }
}

/// `camera` → `child` as a Foxglove frame transform.
pub(crate) fn frame_transform(p: &Pose, child: &str, stamp: Timestamp) -> schema::FrameTransform {
    let pose = pose(p);
    schema::FrameTransform {
        timestamp: time(stamp),
        parent_frame_id: "camera".into(),
        child_frame_id: child.into(),
        translation: pose.position,
        rotation: pose.orientation,
    }
}
