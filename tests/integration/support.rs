//! Shared strategies and helpers.

use pbvs_core::{
    LedPoint, LedTarget, Observation, PinholeIntrinsics, Pose, Timestamp,
    nalgebra::{Translation3, UnitQuaternion, Vector3},
};
use proptest::prelude::*;

/// Random rotation of angle `< max_angle_rad` about a random axis.
pub fn arb_rotation(max_angle_rad: f64) -> impl Strategy<Value = UnitQuaternion<f64>> {
    (-1.0..1.0f64, 0.0..std::f64::consts::TAU, 0.0..max_angle_rad).prop_map(|(z, phi, angle)| {
        let r = (1.0 - z * z).sqrt();
        let axis = Vector3::new(r * phi.cos(), r * phi.sin(), z);
        UnitQuaternion::from_scaled_axis(axis * angle)
    })
}

/// Random ᶜTₒ with the target 0.4–1.5 m ahead, near the optical axis, rotated up to 60°.
pub fn arb_c_from_o() -> impl Strategy<Value = Pose> {
    (0.4..1.5f64, -0.15..0.15f64, -0.15..0.15f64, arb_rotation(60f64.to_radians()))
        .prop_map(|(z, u, v, q)| Pose::from_parts(Translation3::new(u * z, v * z, z), q))
}

/// The noise-free observation of every LED.
pub fn observe(intrinsics: &PinholeIntrinsics, target: &LedTarget, c_from_o: &Pose) -> Observation {
    let points = target
        .points_in_object()
        .iter()
        .enumerate()
        .map(|(id, p)| LedPoint { id: id as u32, uv: intrinsics.project(&(c_from_o * p)).expect("in front") })
        .collect();
    Observation { stamp: Timestamp(0), points, ground_truth_c_from_o: Some(*c_from_o) }
}

/// Translation and rotation distance between two poses (m, rad).
pub fn pose_error(a: &Pose, b: &Pose) -> (f64, f64) {
    ((a.translation.vector - b.translation.vector).norm(), a.rotation.angle_to(&b.rotation))
}
