//! The seed paper's non-linear PBVS law, with the corrected closed form of `A⁻¹`
//! (derived in `docs/control-law.md`; Martinet & Gallice 1999, eqs. 9, 11–13).
//!
//! ```text
//! X = (x, y),  x = t(cd_from_c),  [y]× = (Rᵀ − R)/2,  R = R(cd_from_c),  c = cos θ = (tr R − 1)/2
//! Ẋ = B(X)·U,  B = diag(R, A),  A = −½ (tr(R)·I − Rᵀ)
//! U = −B⁻¹(X)·K·X:   V = −Rᵀ·(K_t x),   Ω = −A⁻¹·(K_r y)
//! A⁻¹ = −I − [y]×/(1 + c) − y yᵀ/(c (1 + c))          (uses only R; exact −I at θ = 0)
//! ```
//! With `K = k·I` the closed loop is `Ẋ = −kX`: the camera moves on a straight line in `cd` and
//! turns about the fixed axis `u` at `k·tan θ`.
//!
//! ## Near the singularities (the policy)
//!
//! `A` is singular at θ = 90° (`det A = −cos θ cos²(θ/2)`) and the law demands `k·tan θ`; beyond
//! 90° it drives `y → 0` at the half-turn θ = 180°, where `y = 0` although `R ≠ I`. Two policies:
//!
//! * [`SingularityPolicy::SwitchToThetaU`] (default, switch at 80°): beyond the switch angle `θ_s`
//!   the rotation command becomes the θu law `Ω = −(tan θ_s/θ_s)·K_r·θu(R)`. Same axis, and with a
//!   scalar `K_r` the same speed at `θ_s` (continuous), but it stays bounded and points towards
//!   θ = 0 all the way to the half-turn. Then the common-factor [`VelocityLimits`] apply.
//! * [`SingularityPolicy::Refuse`]: beyond the limit angle, [`ControlError::NearSingularity`].
//!
//! In the paper's experiments (θ = 34.9°) neither is ever active.

use pbvs_core::{
    ControlError, ControlOutput, ControlRegime, Controller, Pose, PoseEstimate, Twist,
    nalgebra::{Matrix3, Vector3, Vector6},
    skew, theta_u,
};

use crate::{VelocityLimits, checked_state, rotation_angle, uniform_gain};

/// What [`NonlinearPbvs`] does at large rotation errors.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SingularityPolicy {
    /// Above `switch_rad`, command rotation with the continuous-speed θu law (see the module docs).
    SwitchToThetaU {
        /// Switch angle θ_s (rad), in (0, π/2).
        switch_rad: f64,
    },
    /// Above `limit_rad`, return [`ControlError::NearSingularity`].
    Refuse {
        /// Largest accepted θ (rad), in (0, π/2).
        limit_rad: f64,
    },
}

impl Default for SingularityPolicy {
    /// Switch to θu at 80° (where `‖A⁻¹‖ = 1/cos θ = 5.8`).
    fn default() -> Self {
        Self::SwitchToThetaU { switch_rad: 80f64.to_radians() }
    }
}

/// `A = −½ (tr(R)·I − Rᵀ)`, the orientation block of `B(X)`: `ẏ = A·Ω`.
#[must_use]
pub fn interaction_a(rotation: &Matrix3<f64>) -> Matrix3<f64> {
    (Matrix3::identity() * rotation.trace() - rotation.transpose()) * -0.5
}

/// `A⁻¹` in closed form, `−I − [y]×/(1 + c) − y yᵀ/(c(1 + c))`; `None` when `c ≤ 1e-9`
/// (θ within 1e-9 rad of 90° or beyond, where `A` is singular or the law no longer converges to I).
#[must_use]
pub fn a_inverse(rotation: &Matrix3<f64>) -> Option<Matrix3<f64>> {
    let y = pbvs_core::vee(&((rotation.transpose() - rotation) * 0.5));
    let c = ((rotation.trace() - 1.0) * 0.5).clamp(-1.0, 1.0);
    if c <= 1e-9 {
        return None;
    }
    Some(-Matrix3::identity() - skew(&y) / (1.0 + c) - (y * y.transpose()) / (c * (1.0 + c)))
}

/// `U = −B⁻¹(X)·K·X`, the seed paper's law.
#[derive(Clone, Debug)]
pub struct NonlinearPbvs {
    cd_from_o: Pose,
    gain: Vector6<f64>,
    limits: VelocityLimits,
    policy: SingularityPolicy,
}

impl NonlinearPbvs {
    /// The law for a desired object pose `cd_from_o` (the paper's `M_o`), with `K = 0.5·I₆`.
    #[must_use]
    pub fn new(cd_from_o: Pose) -> Self {
        Self {
            cd_from_o,
            gain: uniform_gain(0.5),
            limits: VelocityLimits::default(),
            policy: SingularityPolicy::default(),
        }
    }

    /// `K = k·I₆` (1/s). Default: 0.5, the paper's.
    #[must_use]
    pub fn gain(mut self, k: f64) -> Self {
        self.gain = uniform_gain(k);
        self
    }

    /// Diagonal `K = diag(k_x, k_y, k_z, k_yx, k_yy, k_yz)` (1/s). The camera path is straight
    /// only if the three translation gains are equal.
    #[must_use]
    pub fn gains(mut self, diagonal: Vector6<f64>) -> Self {
        self.gain = diagonal;
        self
    }

    /// Speed limits, applied by one common factor. Default: [`VelocityLimits::default`].
    #[must_use]
    pub fn limits(mut self, limits: VelocityLimits) -> Self {
        self.limits = limits;
        self
    }

    /// Large-rotation policy. Default: [`SingularityPolicy::default`] (θu beyond 80°).
    #[must_use]
    pub fn singularity_policy(mut self, policy: SingularityPolicy) -> Self {
        self.policy = policy;
        self
    }
}

impl Controller for NonlinearPbvs {
    /// # Errors
    /// `InvalidInput` for a non-finite pose or `dt ≤ 0`; `NearSingularity` under
    /// [`SingularityPolicy::Refuse`] beyond its limit; `NonFiniteCommand` when the twist
    /// overflows (a gain far outside the law's range).
    fn command(&mut self, estimate: &PoseEstimate, dt_secs: f64) -> Result<ControlOutput, ControlError> {
        let state = checked_state(&self.cd_from_o, estimate, dt_secs)?;
        let theta = rotation_angle(&state);
        let k_t = self.gain.fixed_rows::<3>(0).into_owned();
        let k_r: Vector3<f64> = self.gain.fixed_rows::<3>(3).into_owned();
        let linear = -(state.rotation.transpose() * k_t.component_mul(&state.x));
        let (angular, regime) = match self.policy {
            SingularityPolicy::Refuse { limit_rad } if theta > limit_rad => {
                return Err(ControlError::NearSingularity { theta_rad: theta, limit_rad });
            }
            SingularityPolicy::SwitchToThetaU { switch_rad } if theta > switch_rad => {
                let rotation = pbvs_core::nalgebra::UnitQuaternion::from_matrix(&state.rotation);
                let scale = switch_rad.tan() / switch_rad;
                (-(k_r.component_mul(&theta_u(&rotation))) * scale, ControlRegime::Fallback)
            }
            _ => {
                let a_inv = a_inverse(&state.rotation).ok_or(ControlError::NearSingularity {
                    theta_rad: theta,
                    limit_rad: std::f64::consts::FRAC_PI_2,
                })?;
                (-(a_inv * k_r.component_mul(&state.y)), ControlRegime::Nominal)
            }
        };
        let (twist, saturation_scale) = self.limits.apply(&Twist::new(linear, angular))?;
        Ok(ControlOutput {
            twist,
            translation_error_m: state.x.norm(),
            rotation_error_rad: theta,
            regime,
            saturation_scale,
        })
    }

    fn cd_from_o(&self) -> &Pose {
        &self.cd_from_o
    }

    fn name(&self) -> &str {
        "nonlinear"
    }
}
