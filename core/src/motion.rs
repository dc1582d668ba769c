//! The constant-velocity motion model's process noise, shared by the causal filters and the
//! batch smoother.
//!
//! White acceleration of power spectral density `q` on each of the six axes of a pose and its
//! velocity (`[δρ; δφ; δv; δω]`, 12 states) gives, over an interval `Δ`, per axis
//!
//! ```text
//! Q(Δ) = q · | Δ³/3  Δ²/2 |          Q(Δ)⁻¹ = (1/q) · | 12/Δ³  −6/Δ² |
//!            | Δ²/2   Δ   |                           | −6/Δ²   4/Δ  |
//! ```
//! (Bar-Shalom, Li & Kirubarajan 2001, §6.2.2, the continuous white-noise acceleration model.)

use nalgebra::SMatrix;

/// A 12 × 12 matrix over `[δρ; δφ; δv; δω]`.
pub type Matrix12 = SMatrix<f64, 12, 12>;

/// White-acceleration process noise of the constant-velocity model.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ProcessNoise {
    /// Power spectral density of the linear acceleration (m²/s³).
    pub linear_psd: f64,
    /// Power spectral density of the angular acceleration (rad²/s³).
    pub angular_psd: f64,
}

impl Default for ProcessNoise {
    /// 1e-4 m²/s³ and 1e-4 rad²/s³ (per 80 ms period, velocity random walks of 2.8 mm/s and
    /// 0.16 °/s): a static target, and a robot that executes its commands, whose twist is the
    /// model's control input. Raise it for a moving target or when the control input is off
    /// (the velocity states must then follow the camera's own accelerations).
    fn default() -> Self {
        Self { linear_psd: 1e-4, angular_psd: 1e-4 }
    }
}

impl ProcessNoise {
    /// The same density on every axis.
    #[must_use]
    pub const fn uniform(psd: f64) -> Self {
        Self { linear_psd: psd, angular_psd: psd }
    }

    /// Whether both densities are positive and finite.
    #[must_use]
    pub fn is_valid(&self) -> bool {
        self.linear_psd > 0.0
            && self.angular_psd > 0.0
            && self.linear_psd.is_finite()
            && self.angular_psd.is_finite()
    }

    fn psd(&self, axis: usize) -> f64 {
        if axis < 3 { self.linear_psd } else { self.angular_psd }
    }

    /// `Q(Δ)`, the covariance added over an interval of `dt_secs`.
    #[must_use]
    pub fn covariance(&self, dt_secs: f64) -> Matrix12 {
        let mut q = Matrix12::zeros();
        self.add_covariance(dt_secs, &mut q);
        q
    }

    /// `p += Q(Δ)`, touching only `Q`'s 24 non-zero entries (a predict step's hot path).
    pub fn add_covariance(&self, dt_secs: f64, p: &mut Matrix12) {
        let dt = dt_secs;
        for i in 0..6 {
            let qi = self.psd(i);
            p[(i, i)] += qi * dt * dt * dt / 3.0;
            p[(i, i + 6)] += qi * dt * dt / 2.0;
            p[(i + 6, i)] += qi * dt * dt / 2.0;
            p[(i + 6, i + 6)] += qi * dt;
        }
    }

    /// `Q(Δ)⁻¹` in closed form (`dt_secs > 0`).
    #[must_use]
    pub fn information(&self, dt_secs: f64) -> Matrix12 {
        let dt = dt_secs;
        let mut w = Matrix12::zeros();
        for i in 0..6 {
            let qi = self.psd(i);
            w[(i, i)] = 12.0 / (qi * dt * dt * dt);
            w[(i, i + 6)] = -6.0 / (qi * dt * dt);
            w[(i + 6, i)] = -6.0 / (qi * dt * dt);
            w[(i + 6, i + 6)] = 4.0 / (qi * dt);
        }
        w
    }
}

/// The quantile of χ²(k) at the standard normal quantile `z` (Wilson & Hilferty 1931:
/// `k (1 − 2/(9k) + z √(2/(9k)))³`, within 0.5 % for k ≥ 10; 9.22 for the exact 9.21 at k = 2,
/// z = 2.326). The consistency checks of the filters and of `pbvs evaluate` share it.
#[must_use]
pub fn chi_square_quantile(k: f64, z: f64) -> f64 {
    let c = 2.0 / (9.0 * k);
    k * (1.0 - c + z * c.sqrt()).max(0.0).powi(3)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn information_inverts_covariance() {
        for (q, dt) in
            [(ProcessNoise { linear_psd: 2e-3, angular_psd: 5e-4 }, 0.08), (ProcessNoise::uniform(1.0), 1.5)]
        {
            let product = q.information(dt) * q.covariance(dt);
            assert!((product - Matrix12::identity()).amax() < 1e-9, "{product}");
        }
        assert!(!ProcessNoise::uniform(0.0).is_valid() && ProcessNoise::default().is_valid());
    }
}
