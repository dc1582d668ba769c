//! The pixel noise σ of a log, estimated from per-frame fits.
//!
//! ```text
//! σ̂² = Σ_f m_f·rms_f² / Σ_f (2m_f − 6)      over frames f with m_f > 3 points
//! ```
//! Each frame's least-squares pose leaves `2m − 6` degrees of freedom in its `2m` residuals, so
//! this is unbiased for Gaussian pixel noise (dividing by `2m` instead would make σ² 4× too small
//! with 4 LEDs).

use pbvs_core::{LedTarget, Observation, PinholeIntrinsics, PoseEstimator};

use crate::LmPnp;

/// An accumulator of per-frame fits for [`PixelNoiseEstimate::std_px`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PixelNoiseEstimate {
    sum_sq: f64,
    dof: f64,
}

impl PixelNoiseEstimate {
    /// Adds one frame's fit: its number of points and reprojection RMS (px). Frames with 3
    /// points or fewer carry no information about σ and are ignored.
    pub fn add_fit(&mut self, points: usize, rms_px: f64) {
        if points > 3 && rms_px.is_finite() {
            let m = points as f64;
            self.sum_sq += m * rms_px * rms_px;
            self.dof += 2.0 * m - 6.0;
        }
    }

    /// σ̂ (px), or `None` before any usable frame.
    #[must_use]
    pub fn std_px(&self) -> Option<f64> {
        (self.dof > 0.0).then(|| (self.sum_sq / self.dof).sqrt())
    }

    /// The estimate over a log's labeled frames, fitting each with LM PnP (frames that fail or
    /// have unlabeled points are skipped).
    #[must_use]
    pub fn from_frames(intrinsics: &PinholeIntrinsics, target: &LedTarget, frames: &[Observation]) -> Self {
        let mut lm = LmPnp::new(*intrinsics, target.clone());
        let mut out = Self::default();
        for f in frames {
            if let Ok(e) = lm.estimate(f) {
                out.add_fit(f.points.len(), e.reprojection_rms_px);
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pbvs_core::testing::{observe, random_c_from_o, with_noise};
    use rand::SeedableRng;

    #[test]
    fn recovers_the_simulated_noise() {
        let (k, target) = (PinholeIntrinsics::default(), LedTarget::default());
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let frames: Vec<Observation> = (0..2000)
            .map(|_| {
                let pose = random_c_from_o(&mut rng, 40.0);
                with_noise(&observe(&k, &target, &pose), 0.7, &mut rng)
            })
            .collect();
        let sigma = PixelNoiseEstimate::from_frames(&k, &target, &frames).std_px().unwrap();
        // 2000 frames × 2 dof: the estimate's relative standard error is 1/√(2·4000) ≈ 1.1 %.
        assert!((sigma / 0.7 - 1.0).abs() < 0.04, "σ̂ = {sigma}");
        assert_eq!(PixelNoiseEstimate::default().std_px(), None);
    }
}
