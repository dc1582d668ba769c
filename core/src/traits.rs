//! The four traits wired by the servo loop, and the types they exchange.
//!
//! All four are dyn-compatible (no generic methods, no associated constants) so the CLI can choose
//! implementations at run time through `Box<dyn …>`, while tests and benches stay monomorphised.

use nalgebra::Matrix6;

use crate::{ControlError, EstimateError, FilterError, Observation, PlantError, Pose, Timestamp, Twist};

/// A filter's innovation test for one frame: the normalised innovation squared `νᵀS⁻¹ν` of the
/// frame's measurement against the prediction, and its degrees of freedom (the measurement's
/// dimension). For a consistent filter it is χ²(dof)-distributed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Innovation {
    /// `νᵀS⁻¹ν`.
    pub nis: f64,
    /// Degrees of freedom (2 per fused LED for a filter over pixels, 6 for one over poses).
    pub dof: usize,
}

/// A pose measurement `c_from_o` with its diagnostics.
#[derive(Clone, Debug, PartialEq)]
pub struct PoseEstimate {
    /// Exposure time of the image it came from.
    pub stamp: Timestamp,
    /// Object pose in the camera frame, ᶜTₒ.
    pub c_from_o: Pose,
    /// Covariance of a left perturbation `δ = [ρ; φ]` (camera frame, m and rad), when known.
    pub covariance: Option<Matrix6<f64>>,
    /// Rate of the relative pose as a camera-frame (left) twist `w`,
    /// `c_from_o(t + h) ≈ exp(h w) · c_from_o(t)`, when the source estimates it (a filter, the EKF);
    /// `None` for per-frame estimators. A static target seen from a camera moving with twist `U`
    /// has `w = −U`.
    pub c_from_o_rate: Option<Twist>,
    /// Condition number of the estimate's (scaled) information matrix, when the method has one:
    /// large values mean some pose direction is poorly determined by the pixels.
    pub condition_number: Option<f64>,
    /// Root-mean-square reprojection error over the points used (px); 0 when not applicable.
    pub reprojection_rms_px: f64,
    /// Iterations the method ran.
    pub iterations: u32,
    /// The frame's innovation test, from a filter that fused a measurement against a
    /// prediction; `None` for per-frame estimators, a filter's first frame or a prediction alone.
    pub innovation: Option<Innovation>,
}

impl PoseEstimate {
    /// An estimate with no covariance, no rate and zero diagnostics.
    #[must_use]
    pub fn from_pose(stamp: Timestamp, c_from_o: Pose) -> Self {
        Self {
            stamp,
            c_from_o,
            covariance: None,
            c_from_o_rate: None,
            condition_number: None,
            reprojection_rms_px: 0.0,
            iterations: 0,
            innovation: None,
        }
    }
}

/// Estimates the object pose in the camera, ᶜTₒ, from one image.
pub trait PoseEstimator {
    /// Estimates `c_from_o` from one observation. Stateful estimators keep their state in `self`.
    ///
    /// # Errors
    /// An [`EstimateError`] saying why there is no pose; `NotConverged` carries the best one.
    fn estimate(&mut self, observation: &Observation) -> Result<PoseEstimate, EstimateError>;
    /// Smallest number of LED points the method accepts.
    fn min_points(&self) -> usize;
    /// Tells a tracking estimator that the camera moves with `camera_twist` (camera frame) from
    /// the command instant `start`, nominally for `dt_secs` (until the next command): the control
    /// input of a motion model, kept in a [`crate::TwistHistory`] so that an image exposed before
    /// `start` is still fused at its own stamp. Per-frame methods ignore it.
    fn apply_camera_motion(&mut self, _camera_twist: &Twist, _start: Timestamp, _dt_secs: f64) {}
    /// Forgets any state carried between frames.
    fn reset(&mut self) {}
    /// Short name for tables and logs (`posit`, `truth`, …).
    fn name(&self) -> &str;
}

/// Smooths or predicts a sequence of pose estimates.
pub trait PoseFilter {
    /// Fuses one measurement and returns the filtered estimate.
    ///
    /// # Errors
    /// A [`FilterError`] when the measurement is unusable (non-finite, out of order).
    fn update(&mut self, measured: &PoseEstimate) -> Result<PoseEstimate, FilterError>;
    /// The prediction at `stamp` without a measurement (a dropped frame); `None` before the first
    /// update, or for a filter without a motion model.
    fn predict(&mut self, stamp: Timestamp) -> Option<PoseEstimate>;
    /// Tells the filter the camera moves with `camera_twist` from the command instant `start`,
    /// nominally for `dt_secs` (the control input of its motion model; see
    /// [`PoseEstimator::apply_camera_motion`]). Default: ignored.
    fn apply_camera_motion(&mut self, _camera_twist: &Twist, _start: Timestamp, _dt_secs: f64) {}
    /// Forgets the state.
    fn reset(&mut self);
    /// Short name (`none`, `cv-kalman`, …).
    fn name(&self) -> &str;
}

/// Which law produced a command.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ControlRegime {
    /// The controller's own law.
    Nominal,
    /// A documented fallback near a singularity (e.g. the θu law for large rotations).
    Fallback,
}

/// A camera velocity command and the error it acts on.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ControlOutput {
    /// Camera twist in the current camera frame (m/s, rad/s).
    pub twist: Twist,
    /// `‖x‖`, distance of the camera from its desired position (m).
    pub translation_error_m: f64,
    /// θ, the rotation angle between current and desired camera (rad).
    pub rotation_error_rad: f64,
    /// Which law produced the twist.
    pub regime: ControlRegime,
    /// Factor applied by the common-factor velocity saturation (1 when inactive).
    pub saturation_scale: f64,
}

/// Computes the camera twist that drives the camera towards the desired pose.
pub trait Controller {
    /// The velocity command for the current estimate, in the current camera frame.
    ///
    /// # Errors
    /// [`ControlError::InvalidInput`] on non-finite input; controllers configured to refuse
    /// near their singularity return [`ControlError::NearSingularity`].
    fn command(&mut self, estimate: &PoseEstimate, dt_secs: f64) -> Result<ControlOutput, ControlError>;
    /// The desired object pose in the camera, `cd_from_o` (the paper's `M_o`).
    fn cd_from_o(&self) -> &Pose;
    /// Forgets any history (derivative terms).
    fn reset(&mut self) {}
    /// Short name (`nonlinear`, `theta-u`, `pd`).
    fn name(&self) -> &str;
}

/// Ground truth of a simulated plant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GroundTruth {
    /// Time of the plant state.
    pub stamp: Timestamp,
    /// Camera pose in the world.
    pub w_from_c: Pose,
    /// Object pose in the world.
    pub w_from_o: Pose,
}

impl GroundTruth {
    /// The true ᶜTₒ.
    #[must_use]
    pub fn c_from_o(&self) -> Pose {
        self.w_from_c.inv_mul(&self.w_from_o)
    }
}

/// A velocity-controlled robot carrying the camera, and the camera itself: a simulator, or a real
/// robot and camera behind a driver.
///
/// A plant steps and observes. A simulated plant also knows its true state and returns it from
/// [`Plant::ground_truth`]; a real one keeps the default, `None`, and the servo loop then records
/// no truth.
pub trait Plant {
    /// Holds the camera twist (current camera frame) for `dt_secs`, and returns the twist the
    /// robot was given: the command itself, or what the plant's own safety layer made of it (a
    /// hold, a limit). The servo loop records that one, and the motion models use it.
    ///
    /// # Errors
    /// [`PlantError`] for a non-finite twist or period; the state is then left unchanged.
    fn step(&mut self, camera_twist: &Twist, dt_secs: f64) -> Result<Twist, PlantError>;
    /// The latest image of the target. Its stamp is the instant it was exposed, on the plant's
    /// clock; with latency that is before [`Plant::now`].
    ///
    /// # Errors
    /// [`PlantError`] if the sensor cannot produce an observation.
    fn observe(&mut self) -> Result<Observation, PlantError>;
    /// The plant's clock: the instant a command sent now takes effect, on the clock of the
    /// images' stamps. Default: `None` (a plant without a clock; the servo loop then needs a
    /// configured latency to place its commands in time).
    fn now(&self) -> Option<Timestamp> {
        None
    }
    /// The plant's true state, when it knows it (a simulator). Default: `None` (a real robot).
    fn ground_truth(&self) -> Option<GroundTruth> {
        None
    }
}

macro_rules! forward_box {
    ($trait:ident { $($body:tt)* }) => {
        impl<T: $trait + ?Sized> $trait for Box<T> { $($body)* }
    };
}

forward_box!(PoseEstimator {
    fn estimate(&mut self, o: &Observation) -> Result<PoseEstimate, EstimateError> { (**self).estimate(o) }
    fn min_points(&self) -> usize { (**self).min_points() }
    fn apply_camera_motion(&mut self, t: &Twist, s: Timestamp, dt: f64) { (**self).apply_camera_motion(t, s, dt) }
    fn reset(&mut self) { (**self).reset() }
    fn name(&self) -> &str { (**self).name() }
});
forward_box!(PoseFilter {
    fn update(&mut self, m: &PoseEstimate) -> Result<PoseEstimate, FilterError> { (**self).update(m) }
    fn predict(&mut self, s: Timestamp) -> Option<PoseEstimate> { (**self).predict(s) }
    fn apply_camera_motion(&mut self, t: &Twist, s: Timestamp, dt: f64) { (**self).apply_camera_motion(t, s, dt) }
    fn reset(&mut self) { (**self).reset() }
    fn name(&self) -> &str { (**self).name() }
});
forward_box!(Controller {
    fn command(&mut self, e: &PoseEstimate, dt: f64) -> Result<ControlOutput, ControlError> { (**self).command(e, dt) }
    fn cd_from_o(&self) -> &Pose { (**self).cd_from_o() }
    fn reset(&mut self) { (**self).reset() }
    fn name(&self) -> &str { (**self).name() }
});
forward_box!(Plant {
    fn step(&mut self, t: &Twist, dt: f64) -> Result<Twist, PlantError> { (**self).step(t, dt) }
    fn observe(&mut self) -> Result<Observation, PlantError> { (**self).observe() }
    fn ground_truth(&self) -> Option<GroundTruth> { (**self).ground_truth() }
    fn now(&self) -> Option<Timestamp> { (**self).now() }
});
