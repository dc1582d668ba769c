//! The shared scene helpers are `pbvs_core::testing`'s (feature `testing`).

pub use pbvs_core::testing::{arb_c_from_o, arb_rotation, observe, pose_error, random_c_from_o, with_noise};
