//! A Wilson-style Cartesian PD on the pose error (Wilson, Williams Hulls & Bell, IEEE TRA 1996:
//! a PD on the estimated relative pose), for comparison with the paper's law. Its sampled-loop
//! stability bound is derived in `docs/control-law.md`.
//!
//! ```text
//! e = (x, θu(R)),  (R, x) = cd_from_c                       [m, rad]
//! ė  from the filter's rate when the estimate carries one:   ė ≈ (e(exp(hw)·T) − e(exp(−hw)·T))/2h
//!    otherwise from the loop's history:                     ė ≈ (e_k − e_{k−1})/(t_k − t_{k−1})  (0 at the first step)
//! v = −Rᵀ (K_p x + K_d ẋ)       [m/s,   camera frame]
//! ω = −(K_p θu + K_d d(θu)/dt)  [rad/s, camera frame]
//! ```
//! On the kinematic plant `ė ≈ u` this closes to `ė = −K_p/(1 + K_d)·e`: the D term adds damping
//! against a moving target, at the price of differentiating a noisy pose.

use pbvs_core::{
    ControlError, ControlOutput, ControlRegime, Controller, Pose, PoseEstimate, Timestamp, Twist,
    nalgebra::{Vector3, Vector6},
    theta_u,
};

use crate::{VelocityLimits, checked_state, rotation_angle};

/// Cartesian PD on `(x, θu)` of `cd_from_c`.
#[derive(Clone, Debug)]
pub struct PdBaseline {
    cd_from_o: Pose,
    kp: f64,
    kd: f64,
    limits: VelocityLimits,
    previous: Option<(Timestamp, Vector6<f64>)>,
}

impl PdBaseline {
    /// The PD for a desired object pose, `K_p = 0.5` 1/s, `K_d = 0.1` (dimensionless).
    #[must_use]
    pub fn new(cd_from_o: Pose) -> Self {
        Self { cd_from_o, kp: 0.5, kd: 0.1, limits: VelocityLimits::default(), previous: None }
    }

    /// Proportional gain `K_p` (1/s). Default: 0.5.
    #[must_use]
    pub fn kp(mut self, kp: f64) -> Self {
        self.kp = kp;
        self
    }

    /// Derivative gain `K_d` (dimensionless: s × 1/s). Default: 0.1.
    #[must_use]
    pub fn kd(mut self, kd: f64) -> Self {
        self.kd = kd;
        self
    }

    /// Speed limits. Default: [`VelocityLimits::default`].
    #[must_use]
    pub fn limits(mut self, limits: VelocityLimits) -> Self {
        self.limits = limits;
        self
    }

    fn error(&self, c_from_o: &Pose) -> Vector6<f64> {
        let cd_from_c = self.cd_from_o * c_from_o.inverse();
        let t = cd_from_c.translation.vector;
        let r = theta_u(&cd_from_c.rotation);
        Vector6::new(t.x, t.y, t.z, r.x, r.y, r.z)
    }
}

impl Controller for PdBaseline {
    /// # Errors
    /// `InvalidInput` for a non-finite pose or `dt ≤ 0`; `NonFiniteCommand` when the twist
    /// overflows (a gain far outside the law's range).
    fn command(&mut self, estimate: &PoseEstimate, dt_secs: f64) -> Result<ControlOutput, ControlError> {
        let state = checked_state(&self.cd_from_o, estimate, dt_secs)?;
        let e = self.error(&estimate.c_from_o);
        let e_dot = match (estimate.c_from_o_rate, self.previous) {
            (Some(rate), _) => {
                const H: f64 = 1e-4; // s; the error map is smooth, central difference error O(h²)
                let ahead = self.error(&(rate.exp(H) * estimate.c_from_o));
                let behind = self.error(&(rate.exp(-H) * estimate.c_from_o));
                (ahead - behind) / (2.0 * H)
            }
            (None, Some((stamp, previous))) => {
                let elapsed =
                    if estimate.stamp > stamp { (estimate.stamp.0 - stamp.0) as f64 * 1e-9 } else { dt_secs };
                (e - previous) / elapsed
            }
            (None, None) => Vector6::zeros(),
        };
        self.previous = Some((estimate.stamp, e));
        let u = e * self.kp + e_dot * self.kd;
        let linear = -(state.rotation.transpose() * Vector3::new(u[0], u[1], u[2]));
        let angular = -Vector3::new(u[3], u[4], u[5]);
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

    fn reset(&mut self) {
        self.previous = None;
    }

    fn name(&self) -> &str {
        "pd"
    }
}
