//! Direction-preserving velocity saturation.
//!
//! ```text
//! s = min(1, v_max/‖v‖, ω_max/‖ω‖),   (v, ω) ← s·(v, ω)
//! ```
//! One common factor for all six components keeps the screw axis, hence the straight-line path of
//! the PBVS laws (ViSP's `vpRobot::saturateVelocities` scales per component, with the same effect).

use pbvs_core::{ControlError, Twist};

/// Speed limits applied by one common factor.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VelocityLimits {
    /// Largest `‖v‖` (m/s).
    pub max_linear_m_per_s: f64,
    /// Largest `‖ω‖` (rad/s).
    pub max_angular_rad_per_s: f64,
}

impl Default for VelocityLimits {
    /// 1 m/s and 90 °/s: inactive in the paper's experiments (0.38 m/s and 20 °/s at the start),
    /// active in large-rotation starts.
    fn default() -> Self {
        Self { max_linear_m_per_s: 1.0, max_angular_rad_per_s: std::f64::consts::FRAC_PI_2 }
    }
}

impl VelocityLimits {
    /// No limit.
    #[must_use]
    pub fn unlimited() -> Self {
        Self { max_linear_m_per_s: f64::INFINITY, max_angular_rad_per_s: f64::INFINITY }
    }

    /// The saturated twist and the factor applied (1 when within limits).
    ///
    /// # Errors
    /// [`ControlError::NonFiniteCommand`] when a speed is not finite (a NaN, or a law whose twist
    /// overflowed): scaling it would give a zero or NaN twist that looks like a command.
    pub fn apply(&self, twist: &Twist) -> Result<(Twist, f64), ControlError> {
        let mut scale: f64 = 1.0;
        let v = twist.linear.norm();
        let w = twist.angular.norm();
        if !(v.is_finite() && w.is_finite()) {
            return Err(ControlError::NonFiniteCommand { linear_m_per_s: v, angular_rad_per_s: w });
        }
        if v > self.max_linear_m_per_s {
            scale = scale.min(self.max_linear_m_per_s / v);
        }
        if w > self.max_angular_rad_per_s {
            scale = scale.min(self.max_angular_rad_per_s / w);
        }
        Ok((twist.scaled(scale), scale))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pbvs_core::nalgebra::Vector3;

    #[test]
    fn common_factor_keeps_direction() {
        let t = Twist::new(Vector3::new(2.0, 0.0, 0.0), Vector3::new(0.0, 0.5, 0.0));
        let (s, k) = VelocityLimits::default().apply(&t).unwrap();
        assert!((k - 0.5).abs() < 1e-15);
        assert!((s.linear.norm() - 1.0).abs() < 1e-15 && (s.angular.norm() - 0.25).abs() < 1e-15);
        let (same, one) = VelocityLimits::default().apply(&t.scaled(0.1)).unwrap();
        assert_eq!((same, one), (t.scaled(0.1), 1.0));
        // An overflowed speed is an error, not a zero twist.
        let huge = Twist::new(Vector3::new(1e155, 1e155, 0.0), Vector3::zeros());
        assert!(matches!(VelocityLimits::default().apply(&huge), Err(ControlError::NonFiniteCommand { .. })));
    }
}
