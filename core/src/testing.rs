//! Seeded scenes for tests, benches and the dataset generator (feature `testing`).
//!
//! One home for the helpers every suite needs: a random pose of the target in front of the
//! camera, the noise-free observation of every LED, Gaussian pixel noise, and proptest
//! strategies over poses.
//!
//! ```
//! use pbvs_core::{LedTarget, PinholeIntrinsics, testing};
//! use rand::SeedableRng;
//!
//! let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
//! let c_from_o = testing::random_c_from_o(&mut rng, 40.0);
//! let observation = testing::observe(&PinholeIntrinsics::default(), &LedTarget::default(), &c_from_o);
//! assert_eq!(observation.points.len(), 4);
//! ```

use nalgebra::{Point2, Translation3, UnitQuaternion, Vector3};
use proptest::prelude::*;
use rand::{Rng, RngExt};
use rand_distr::{Distribution, StandardNormal};

use crate::{LedPoint, LedTarget, Observation, PinholeIntrinsics, Pose, Timestamp};

/// A seeded random ᶜTₒ: depth `Z` uniform in [0.4, 1.5) m, a rotation of uniform angle below
/// `max_angle_deg` about a random axis, and the target's centre within ±0.1·Z of the optical axis
/// (so a 0.1 m target is in view of the default camera). The draws, in order: Z, the axis (three
/// uniforms in [−1, 1), normalised), the angle, x/Z, y/Z.
#[must_use]
pub fn random_c_from_o(rng: &mut impl Rng, max_angle_deg: f64) -> Pose {
    let z = rng.random_range(0.4..1.5);
    let axis =
        Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0))
            .try_normalize(1e-3)
            .unwrap_or_else(Vector3::z);
    let angle = rng.random_range(0.0..max_angle_deg.to_radians());
    Pose::from_parts(
        Translation3::new(rng.random_range(-0.1..0.1) * z, rng.random_range(-0.1..0.1) * z, z),
        UnitQuaternion::from_scaled_axis(axis * angle),
    )
}

/// `n` poses of [`random_c_from_o`] (40°) from one seed.
#[must_use]
pub fn random_poses(n: usize, rng: &mut impl Rng) -> Vec<Pose> {
    (0..n).map(|_| random_c_from_o(rng, 40.0)).collect()
}

/// The noise-free image of every LED of `target` that is in front of the camera, labeled, in id
/// order, with the true pose as ground truth, at time 0.
#[must_use]
pub fn observe(intrinsics: &PinholeIntrinsics, target: &LedTarget, c_from_o: &Pose) -> Observation {
    let points = target
        .points_in_object()
        .iter()
        .enumerate()
        .filter_map(|(id, p)| {
            intrinsics.project(&(c_from_o * p)).map(|uv| LedPoint { id: Some(id as u32), uv })
        })
        .collect();
    Observation { stamp: Timestamp(0), points, ground_truth_c_from_o: Some(*c_from_o) }
}

/// `observation` with independent N(0, σ²) noise on every pixel coordinate (u then v per point).
#[must_use]
pub fn with_noise(observation: &Observation, sigma_px: f64, rng: &mut impl Rng) -> Observation {
    let mut noisy = observation.clone();
    for p in &mut noisy.points {
        let (a, b): (f64, f64) = (StandardNormal.sample(rng), StandardNormal.sample(rng));
        p.uv = Point2::new(p.uv.x + sigma_px * a, p.uv.y + sigma_px * b);
    }
    noisy
}

/// Translation and rotation distance between two poses (m, rad).
#[must_use]
pub fn pose_error(a: &Pose, b: &Pose) -> (f64, f64) {
    ((a.translation.vector - b.translation.vector).norm(), a.rotation.angle_to(&b.rotation))
}

/// Proptest: a rotation of angle below `max_angle_rad` about a uniformly random axis.
pub fn arb_rotation(max_angle_rad: f64) -> impl Strategy<Value = UnitQuaternion<f64>> {
    (-1.0..1.0f64, 0.0..std::f64::consts::TAU, 0.0..max_angle_rad).prop_map(|(z, phi, angle)| {
        let r = (1.0 - z * z).sqrt();
        let axis = Vector3::new(r * phi.cos(), r * phi.sin(), z);
        UnitQuaternion::from_scaled_axis(axis * angle)
    })
}

/// Proptest: ᶜTₒ with the target 0.4–1.5 m ahead, near the optical axis, rotated up to 60°.
pub fn arb_c_from_o() -> impl Strategy<Value = Pose> {
    (0.4..1.5f64, -0.15..0.15f64, -0.15..0.15f64, arb_rotation(60f64.to_radians()))
        .prop_map(|(z, u, v, q)| Pose::from_parts(Translation3::new(u * z, v * z, z), q))
}
