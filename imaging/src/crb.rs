//! The Cramér–Rao bound of an LED spot's centre.
//!
//! A spot of `N` expected electrons centred at `(u, v)` with a Gaussian PSF of width `σ`, on a
//! background of `b` electrons per pixel, gives pixel `i` the expected count
//! `μ_i = b + N·g_x(i)·g_y(i)` (pixel-integrated Gaussian fractions, [`crate::psf`]). With shot
//! noise, read noise `σ_r` and quantisation at gain `g` DN/e⁻, pixel `i` has variance
//! `μ_i + σ_r² + 1/(12g²)` (e⁻²). Treating the counts as independent Gaussians of that variance,
//! the Fisher information over `θ = (u, v, N, b)` is
//!
//! ```text
//! F = Σ_i ∇μ_i ∇μ_iᵀ / var_i
//! ```
//!
//! and no unbiased estimator of `u` has a variance below `[F⁻¹]_uu` (Cramér 1946, Rao 1945;
//! for spot centroiding see Winick, JOSA A 3(11), 1986). The sum runs over the pixels a
//! detector uses: a window of half-size `radius_px` around the spot.

use pbvs_core::nalgebra::{Matrix4, Point2, Vector4};

use crate::psf;

/// A spot and the sensor's noise, in electrons.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Spot {
    /// Centre (px).
    pub uv_px: Point2<f64>,
    /// Expected electrons.
    pub electrons: f64,
    /// PSF width (px).
    pub sigma_px: f64,
    /// Background electrons per pixel.
    pub background_e: f64,
    /// Read noise (e⁻ RMS).
    pub read_noise_e: f64,
    /// Gain (DN/e⁻), for the quantisation noise.
    pub gain_dn_per_e: f64,
}

/// The bound's standard deviations of `(u, v)` (px) over a window of half-size `radius_px`
/// around the spot's pixel; `None` when the information is singular.
#[must_use]
pub fn centroid_crb(spot: &Spot, radius_px: i64) -> Option<(f64, f64)> {
    let (cx, cy) = (spot.uv_px.x.floor() as i64, spot.uv_px.y.floor() as i64);
    let n = (2 * radius_px + 1) as usize;
    let mut gx = vec![(0.0, 0.0, 0.0); n];
    let mut gy = vec![(0.0, 0.0, 0.0); n];
    psf::fractions_with_derivatives(cx - radius_px, spot.uv_px.x, spot.sigma_px, &mut gx);
    psf::fractions_with_derivatives(cy - radius_px, spot.uv_px.y, spot.sigma_px, &mut gy);
    let quantisation = 1.0 / (12.0 * spot.gain_dn_per_e * spot.gain_dn_per_e);
    let mut f = Matrix4::zeros();
    for &(fy, dy, _) in &gy {
        for &(fx, dx, _) in &gx {
            let mu = spot.background_e + spot.electrons * fx * fy;
            let var = mu + spot.read_noise_e * spot.read_noise_e + quantisation;
            let grad = Vector4::new(spot.electrons * dx * fy, spot.electrons * fx * dy, fx * fy, 1.0);
            f += grad * grad.transpose() / var;
        }
    }
    let inv = f.try_inverse()?;
    Some((inv[(0, 0)].max(0.0).sqrt(), inv[(1, 1)].max(0.0).sqrt()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bright_spot_on_no_background_approaches_sigma_over_root_n() {
        // Shot noise only, a wide window, a spot much wider than a pixel: the continuous limit
        // σ/√N (the photon positions' mean), with the pixel's 1/12 added to σ².
        let spot = Spot {
            uv_px: Point2::new(10.3, 10.6),
            electrons: 1e6,
            sigma_px: 3.0,
            background_e: 0.0,
            read_noise_e: 0.0,
            gain_dn_per_e: 1e6,
        };
        let (su, sv) = centroid_crb(&spot, 20).unwrap();
        let limit = ((9.0 + 1.0 / 12.0) / 1e6_f64).sqrt();
        assert!((su / limit - 1.0).abs() < 0.01 && (sv / limit - 1.0).abs() < 0.01, "{su} {sv} vs {limit}");
    }
}
