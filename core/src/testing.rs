//! Test helpers (feature `testing`): proptest strategies over poses, and the seeded scenes of
//! [`crate::sampling`] (a random pose of the target in front of the camera, the noise-free
//! observation of every LED, Gaussian pixel noise) re-exported, one home for every suite.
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

use nalgebra::{Translation3, UnitQuaternion, Vector3};
use proptest::prelude::*;

use crate::Pose;
pub use crate::sampling::{observe, pose_error, random_c_from_o, random_poses, with_noise};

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
