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
        .map(|(id, p)| LedPoint {
            id: Some(id as u32),
            uv: intrinsics.project(&(c_from_o * p)).expect("in front"),
        })
        .collect();
    Observation { stamp: Timestamp(0), points, ground_truth_c_from_o: Some(*c_from_o) }
}

/// Translation and rotation distance between two poses (m, rad).
pub fn pose_error(a: &Pose, b: &Pose) -> (f64, f64) {
    ((a.translation.vector - b.translation.vector).norm(), a.rotation.angle_to(&b.rotation))
}

/// A seeded random ᶜTₒ at 0.4–1.5 m with a rotation of at most `max_angle_deg`, target in view.
pub fn random_c_from_o(rng: &mut impl rand::Rng, max_angle_deg: f64) -> Pose {
    use rand::RngExt;
    let z = rng.random_range(0.4..1.5);
    let (u, v) = (rng.random_range(-0.1..0.1), rng.random_range(-0.1..0.1));
    let axis = loop {
        let a = Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        if a.norm() > 0.1 && a.norm() <= 1.0 {
            break a.normalize();
        }
    };
    let angle = rng.random_range(0.0..max_angle_deg.to_radians());
    Pose::from_parts(Translation3::new(u * z, v * z, z), UnitQuaternion::from_scaled_axis(axis * angle))
}

/// `observation` with independent N(0, σ²) noise on every pixel coordinate.
pub fn with_noise(observation: &Observation, sigma_px: f64, rng: &mut impl rand::Rng) -> Observation {
    use rand_distr::{Distribution, StandardNormal};
    let mut noisy = observation.clone();
    for p in &mut noisy.points {
        let (a, b): (f64, f64) = (StandardNormal.sample(rng), StandardNormal.sample(rng));
        p.uv.x += sigma_px * a;
        p.uv.y += sigma_px * b;
    }
    noisy
}
