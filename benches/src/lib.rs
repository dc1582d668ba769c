//! Shared inputs of the criterion benches: seeded scenes, observations and noise.

use pbvs_core::{LedTarget, Observation, PinholeIntrinsics, Pose, Situation, nalgebra::Point3, testing};
use rand::{Rng, RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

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
    let clean = testing::observe(&PinholeIntrinsics::default(), target, c_from_o);
    testing::with_noise(&clean, sigma_px, rng)
}

/// Seeded random poses at 0.4–1.5 m, rotations up to 40° ([`testing::random_c_from_o`]).
#[must_use]
pub fn random_poses(n: usize, seed: u64) -> Vec<Pose> {
    testing::random_poses(n, &mut ChaCha8Rng::seed_from_u64(seed))
}
