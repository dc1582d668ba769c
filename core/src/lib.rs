//! # pbvs_core — frames, poses, the camera and target models, and the four traits
//!
//! Everything the sibling crates (`pbvs_estimators`, `pbvs_control`, `pbvs_plants`) exchange lives
//! here, so that none of them depends on another.
//!
//! ## Frames
//!
//! | letter | frame |
//! |---|---|
//! | `w`  | world (the robot base of the simulated plant) |
//! | `c`  | current camera: X right, Y down, Z forward along the optical axis |
//! | `cd` | desired camera (the paper's absolute frame `R_A = R_c*`) |
//! | `o`  | object: the LED target, origin at its centroid |
//!
//! A pose `a_from_b` maps points expressed in `b` into `a`: `point_in_a = a_from_b * point_in_b`
//! (ᵃTᵦ in the docs). The paper's matrices are `M_pt = c_from_o`, `M_o = cd_from_o` and
//! `M = M_o · M_pt⁻¹ = cd_from_c`.
//!
//! Units are SI and radians everywhere; degrees appear only in [`Situation`], the paper's
//! (and the CLI's) way of writing a pose.
//!
//! ## Features
//!
//! * `serde`: `Serialize`/`Deserialize` for [`Situation`] and [`ImageSize`] (scenario files).
//! * `sampling`: seeded scenes (`sampling`: random poses, the observation of every LED, pixel
//!   noise), what the dataset generator draws from.
//! * `testing`: for tests, benches and examples (`testing`: the seeded scenes and proptest
//!   strategies over poses).
//!
//! ```
//! use pbvs_core::{PbvsState, Situation};
//! // The paper's experiment 1: the object seen at 0.5 m, to be seen at 1.2 m with rpy (15, -15, -30)°.
//! let c_from_o = Situation::new(0.0, 0.0, 0.5, 0.0, 0.0, 0.0).to_pose();
//! let cd_from_o = Situation::new(0.0, 0.0, 1.2, 15.0, -15.0, -30.0).to_pose();
//! let state = PbvsState::from_poses(&cd_from_o, &c_from_o);
//! assert!((state.x.x - 0.173).abs() < 5e-4);
//! assert!((state.y.z - 0.454).abs() < 5e-4);
//! ```

pub use nalgebra;

mod camera;
mod error;
mod geometry;
mod history;
mod motion;
mod observation;
#[cfg(feature = "sampling")]
pub mod sampling;
mod state;
mod target;
#[cfg(feature = "testing")]
pub mod testing;
mod traits;

pub use camera::{Distortion, ImageSize, PinholeIntrinsics};
pub use error::{ControlError, EstimateError, FilterError, PlantError};
pub use geometry::{
    Pose, Situation, Twist, adjoint, rigid_fit, rotation_from_rpy, skew, so3_left_jacobian_inverse, theta_u,
    twist_from_vector, vee,
};
pub use history::TwistHistory;
pub use motion::{Matrix12, ProcessNoise, chi_square_quantile};
pub use observation::{
    Correspondence, Correspondences, LedPoint, Observation, Timestamp, collect_correspondences,
};
pub use state::PbvsState;
pub use target::{LedTarget, MAX_TARGET_CONDITION, MAX_TARGET_COORDINATE_M, TargetError};
pub use traits::{
    ControlOutput, ControlRegime, Controller, GroundTruth, Innovation, Plant, PoseEstimate, PoseEstimator,
    PoseFilter,
};
