//! Shared inputs of the criterion benches: seeded scenes, observations and noise.

use pbvs_core::{
    LedPoint, LedTarget, Observation, PinholeIntrinsics, Pose, Situation, Timestamp,
    nalgebra::{Point3, Translation3, UnitQuaternion, Vector3},
};
use rand::{Rng, RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// The paper's start (0.5 m, frontal) and goal (1.2 m, rpy 15/−15/−30°) situations.
pub const NEAR: Situation = Situation::new(0.0, 0.0, 0.5, 0.0, 0.0, 0.0);
/// See [`NEAR`].
pub const FAR: Situation = Situation::new(0.0, 0.0, 1.2, 15.0, -15.0, -30.0);

/// A target of `n` LEDs: the tetrahedron for 4, else `n` seeded random points in a 0.3 m cube.
#[must_use]
pub fn target(n: usize) -> LedTarget {
    if n == 4 {
        return LedTarget::default();
    }
    let mut rng = ChaCha8Rng::seed_from_u64(n as u64);
    LedTarget::from_points(
        (0..n)
            .map(|_| {
                Point3::new(
                    rng.random_range(-0.15..0.15),
                    rng.random_range(-0.15..0.15),
                    rng.random_range(-0.15..0.15),
                )
            })
            .collect(),
    )
    .centred()
}

/// The observation of every LED of `target` from `c_from_o`, with N(0, σ²) pixel noise.
#[must_use]
pub fn observe(target: &LedTarget, c_from_o: &Pose, sigma_px: f64, rng: &mut impl Rng) -> Observation {
    let k = PinholeIntrinsics::default();
    let points = target
        .points_in_object()
        .iter()
        .enumerate()
        .map(|(id, p)| {
            let uv = k.project(&(c_from_o * p)).expect("in front");
            let (a, b): (f64, f64) = (StandardNormal.sample(rng), StandardNormal.sample(rng));
            LedPoint {
                id: Some(id as u32),
                uv: pbvs_core::nalgebra::Point2::new(uv.x + sigma_px * a, uv.y + sigma_px * b),
            }
        })
        .collect();
    Observation { stamp: Timestamp(0), points, ground_truth_c_from_o: Some(*c_from_o) }
}

/// Seeded random poses at 0.4–1.5 m, rotations up to 40°, as in the accuracy target.
#[must_use]
pub fn random_poses(n: usize, seed: u64) -> Vec<Pose> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            let z = rng.random_range(0.4..1.5);
            let axis = Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            )
            .try_normalize(1e-3)
            .unwrap_or_else(Vector3::z);
            let angle = rng.random_range(0.0..40f64.to_radians());
            Pose::from_parts(
                Translation3::new(rng.random_range(-0.1..0.1) * z, rng.random_range(-0.1..0.1) * z, z),
                UnitQuaternion::from_scaled_axis(axis * angle),
            )
        })
        .collect()
}
