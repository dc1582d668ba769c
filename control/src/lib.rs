//! # pbvs_control — visual-servo controllers and the servo loop
//!
//! * [`NonlinearPbvs`]: the seed paper's non-linear state feedback `U = −B⁻¹(X)·K·X`.
//! * [`ThetaUPbvs`]: the classic PBVS law of Chaumette & Hutchinson (2006), `(cdMc, θu)` variant.
//! * [`PdBaseline`]: a Wilson-style Cartesian PD on the pose error.
//! * [`ServoLoop`]: plant → sensor → estimator → filter → controller → plant, through the
//!   [`pbvs_core`] traits only, with an [`Episode`] record and the paper's [`EpisodeSummary`].
//!
//! Frames: `c` current camera, `cd` desired camera, `o` object. Every controller takes ᶜTₒ
//! (`c_from_o`) and its desired value ᶜ*Tₒ (`cd_from_o`) and forms `cd_from_c = cd_from_o · c_from_o⁻¹`;
//! twists are in the current camera frame.
//!
//! ```
//! use pbvs_control::NonlinearPbvs;
//! use pbvs_core::{Controller, PoseEstimate, Situation, Timestamp};
//!
//! let cd_from_o = Situation::new(0.0, 0.0, 1.2, 15.0, -15.0, -30.0).to_pose();
//! let c_from_o = Situation::new(0.0, 0.0, 0.5, 0.0, 0.0, 0.0).to_pose();
//! let mut law = NonlinearPbvs::new(cd_from_o).gain(0.5);
//! let out = law.command(&PoseEstimate::from_pose(Timestamp(0), c_from_o), 0.08)?;
//! assert!((out.twist.linear.norm() - 0.378).abs() < 1e-3);        // docs/control-law.md
//! assert!((out.twist.angular.norm().to_degrees() - 20.0).abs() < 0.1);
//! # Ok::<(), pbvs_core::ControlError>(())
//! ```

mod error;
mod metrics;
mod nonlinear;
mod pd;
mod saturation;
mod servo_loop;
mod theta_u;
mod waypoints;

pub use error::LoopError;
pub use metrics::EpisodeSummary;
pub use metrics::SummaryBuilder;
pub use nonlinear::{NonlinearPbvs, SingularityPolicy, a_inverse, interaction_a};
pub use pd::PdBaseline;
pub use saturation::VelocityLimits;
pub use servo_loop::{Episode, Latency, RunEnd, ServoLoop, StepRecord, StopReason, StopRule};
pub use theta_u::ThetaUPbvs;
pub use waypoints::Waypoints;

use pbvs_core::{ControlError, PbvsState, PoseEstimate, nalgebra::Vector6};

/// Checks a controller's input and forms the state `X` of `cd_from_c`.
pub(crate) fn checked_state(
    cd_from_o: &pbvs_core::Pose,
    estimate: &PoseEstimate,
    dt_secs: f64,
) -> Result<PbvsState, ControlError> {
    let p = &estimate.c_from_o;
    let finite = p.translation.vector.iter().chain(p.rotation.coords.iter()).all(|v| v.is_finite());
    if !(finite && dt_secs.is_finite() && dt_secs > 0.0) {
        return Err(ControlError::InvalidInput);
    }
    Ok(PbvsState::from_poses(cd_from_o, p))
}

/// θ ∈ [0, π] of a state, from `‖y‖ = sin θ` and `cos θ` (accurate at both ends).
pub(crate) fn rotation_angle(state: &PbvsState) -> f64 {
    state.y.norm().atan2(state.cos_theta())
}

/// `[k, k, k, k, k, k]`.
pub(crate) fn uniform_gain(k: f64) -> Vector6<f64> {
    Vector6::repeat(k)
}
