//! Classic PBVS, Chaumette & Hutchinson, *Visual servo control, Part I*, IEEE RAM 2006,
//! eye-in-hand, `(cdMc, θu)` features — ViSP's `vpFeatureTranslation(cdMc)` + `vpFeatureThetaU(cdRc)`.
//!
//! ```text
//! cd_from_c = cd_from_o · c_from_o⁻¹ = (R, x)
//! v = −λ_t · Rᵀ · x          [m/s,   camera frame]
//! ω = −λ_r · θu(R)           [rad/s, camera frame]   (L_θu⁻¹ θu = θu)
//! ```
//! Defined for every rotation below the half-turn; at exactly θ = π the axis is arbitrary but the
//! command still turns the camera away from the half-turn.

use pbvs_core::{ControlError, ControlOutput, ControlRegime, Controller, Pose, PoseEstimate, Twist, theta_u};

use crate::{VelocityLimits, checked_state, rotation_angle};

/// `v = −λ Rᵀ x`, `ω = −λ θu`.
#[derive(Clone, Debug)]
pub struct ThetaUPbvs {
    cd_from_o: Pose,
    translation_gain: f64,
    rotation_gain: f64,
    limits: VelocityLimits,
}

impl ThetaUPbvs {
    /// The law for a desired object pose `cd_from_o`, with `λ = 0.5` 1/s.
    #[must_use]
    pub fn new(cd_from_o: Pose) -> Self {
        Self { cd_from_o, translation_gain: 0.5, rotation_gain: 0.5, limits: VelocityLimits::default() }
    }

    /// `λ_t = λ_r = λ` (1/s). Default: 0.5.
    #[must_use]
    pub fn gain(mut self, lambda: f64) -> Self {
        self.translation_gain = lambda;
        self.rotation_gain = lambda;
        self
    }

    /// Speed limits. Default: [`VelocityLimits::default`].
    #[must_use]
    pub fn limits(mut self, limits: VelocityLimits) -> Self {
        self.limits = limits;
        self
    }
}

impl Controller for ThetaUPbvs {
    /// # Errors
    /// `InvalidInput` for a non-finite pose or `dt ≤ 0`; `NonFiniteCommand` when the twist
    /// overflows (a gain far outside the law's range).
    fn command(&mut self, estimate: &PoseEstimate, dt_secs: f64) -> Result<ControlOutput, ControlError> {
        let state = checked_state(&self.cd_from_o, estimate, dt_secs)?;
        let cd_from_c = self.cd_from_o * estimate.c_from_o.inverse();
        let linear = -(state.rotation.transpose() * state.x) * self.translation_gain;
        let angular = -theta_u(&cd_from_c.rotation) * self.rotation_gain;
        let (twist, saturation_scale) = self.limits.apply(&Twist::new(linear, angular))?;
        Ok(ControlOutput {
            twist,
            translation_error_m: state.x.norm(),
            rotation_error_rad: rotation_angle(&state),
            regime: ControlRegime::Nominal,
            saturation_scale,
        })
    }

    fn cd_from_o(&self) -> &Pose {
        &self.cd_from_o
    }

    fn name(&self) -> &str {
        "theta-u"
    }
}
