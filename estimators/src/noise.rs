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
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PixelNoiseEstimate {
    /// Per frame: `m·rms²` (the squared residual sum) and its degrees of freedom `2m − 6`.
    fits: Vec<(f64, f64)>,
}

/// A frame whose own `σ̂` exceeds the median frame's by this factor holds an outlier (one
/// impossible pixel), and is left out of the pooled estimate. With honest Gaussian noise a
/// 4-point frame passes it with probability 1 − e⁻⁶⁹.
pub const OUTLIER_FRAME_FACTOR: f64 = 10.0;

impl PixelNoiseEstimate {
    /// Adds one frame's fit: its number of points and reprojection RMS (px). Frames with 3
    /// points or fewer carry no information about σ and are ignored.
    pub fn add_fit(&mut self, points: usize, rms_px: f64) {
        if points > 3 && rms_px.is_finite() {
            let m = points as f64;
            self.fits.push((m * rms_px * rms_px, 2.0 * m - 6.0));
        }
    }

    /// σ̂ (px), pooled over the frames, or `None` before any usable frame. Frames whose own σ̂
    /// is more than [`OUTLIER_FRAME_FACTOR`] times the median frame's are left out, so one
    /// impossible pixel does not inflate the log's noise.
    #[must_use]
    pub fn std_px(&self) -> Option<f64> {
        if self.fits.is_empty() {
            return None;
        }
        let mut vars: Vec<f64> = self.fits.iter().map(|(s, d)| s / d).collect();
        let mid = vars.len() / 2;
        let median = *vars.select_nth_unstable_by(mid, f64::total_cmp).1;
        let limit = median * OUTLIER_FRAME_FACTOR * OUTLIER_FRAME_FACTOR;
        let (sum, dof) = self
            .fits
            .iter()
            .filter(|(s, d)| s / d <= limit)
            .fold((0.0, 0.0), |(a, b), (s, d)| (a + s, b + d));
        (dof > 0.0).then(|| (sum / dof).sqrt())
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
        // One impossible pixel leaves the estimate as it was.
        let mut corrupted = frames.clone();
        corrupted[7].points[0].uv.x += 4000.0;
        let robust = PixelNoiseEstimate::from_frames(&k, &target, &corrupted).std_px().unwrap();
        assert!((robust / sigma - 1.0).abs() < 0.01, "σ̂ = {robust} with an outlier, {sigma} without");
    }
}
