//! Seeded scenes (feature `sampling`): a random pose of the target in front of the camera, the
//! noise-free observation of every LED, Gaussian pixel noise. The dataset generator draws the
//! shipped logs' poses here; the tests and benches reach the same functions through
//! [`crate::testing`].

use nalgebra::{Point2, Translation3, UnitQuaternion, Vector3};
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
