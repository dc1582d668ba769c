//! Pixel-integrated Gaussians: the fraction of a Gaussian spot that falls in each pixel, and its
//! derivatives, in closed form through the error function.

use std::f64::consts::{FRAC_1_SQRT_2, PI};

/// `Φ(x)`, the standard normal distribution function.
#[must_use]
pub fn normal_cdf(x: f64) -> f64 {
    if x < 0.0 { 0.5 * libm::erfc(-x * FRAC_1_SQRT_2) } else { 1.0 - 0.5 * libm::erfc(x * FRAC_1_SQRT_2) }
}

/// `φ(x)`, the standard normal density.
#[must_use]
pub fn normal_pdf(x: f64) -> f64 {
    (-0.5 * x * x).exp() / (2.0 * PI).sqrt()
}

/// The fractions of a 1-D Gaussian of centre `c` and standard deviation `s` (px) falling in the
/// pixels `first..first + out.len()` (pixel `i` spans `[i, i + 1)`), written into `out`.
pub fn fractions(first: i64, c: f64, s: f64, out: &mut [f64]) {
    let mut below = normal_cdf((first as f64 - c) / s);
    for (k, o) in out.iter_mut().enumerate() {
        let above = normal_cdf((first as f64 + k as f64 + 1.0 - c) / s);
        *o = above - below;
        below = above;
    }
}

/// As [`fractions`], with each fraction's derivatives with respect to the centre `c` and the
/// width `s`: `(g, ∂g/∂c, ∂g/∂s)`.
pub fn fractions_with_derivatives(first: i64, c: f64, s: f64, out: &mut [(f64, f64, f64)]) {
    let edge = |x: f64| {
        let z = (x - c) / s;
        (normal_cdf(z), normal_pdf(z), z)
    };
    let (mut cdf0, mut pdf0, mut z0) = edge(first as f64);
    for (k, o) in out.iter_mut().enumerate() {
        let (cdf1, pdf1, z1) = edge(first as f64 + k as f64 + 1.0);
        // d/dc Φ((x − c)/s) = −φ(z)/s;  d/ds Φ((x − c)/s) = −φ(z)·z/s.
        *o = (cdf1 - cdf0, -(pdf1 - pdf0) / s, -(pdf1 * z1 - pdf0 * z0) / s);
        (cdf0, pdf0, z0) = (cdf1, pdf1, z1);
    }
}

/// `(Φ(z), φ(z))` with one exponential: Abramowitz & Stegun's 7.1.26 for the error function
/// (absolute error below 1.5e-7 in `Φ`), `φ` exact. What the detector's fit evaluates many
/// times; a pixel fraction's error is then below 3e-7 of the spot's electrons, far under the
/// shot noise of any pixel.
#[must_use]
pub fn fast_cdf_pdf(z: f64) -> (f64, f64) {
    const P: f64 = 0.327_591_1;
    const A: [f64; 5] = [0.254_829_592, -0.284_496_736, 1.421_413_741, -1.453_152_027, 1.061_405_429];
    let e = (-0.5 * z * z).exp();
    let x = z.abs() * FRAC_1_SQRT_2;
    let t = 1.0 / (1.0 + P * x);
    let erfc = t * (A[0] + t * (A[1] + t * (A[2] + t * (A[3] + t * A[4])))) * e;
    let upper = 0.5 * erfc; // P(Z > |z|)
    let cdf = if z >= 0.0 { 1.0 - upper } else { upper };
    (cdf, e / (2.0 * PI).sqrt())
}

/// As [`fractions_with_derivatives`], with [`fast_cdf_pdf`].
pub fn fast_fractions_with_derivatives(first: i64, c: f64, s: f64, out: &mut [(f64, f64, f64)]) {
    let edge = |x: f64| {
        let z = (x - c) / s;
        let (cdf, pdf) = fast_cdf_pdf(z);
        (cdf, pdf, z)
    };
    let (mut cdf0, mut pdf0, mut z0) = edge(first as f64);
    for (k, o) in out.iter_mut().enumerate() {
        let (cdf1, pdf1, z1) = edge(first as f64 + k as f64 + 1.0);
        *o = (cdf1 - cdf0, -(pdf1 - pdf0) / s, -(pdf1 * z1 - pdf0 * z0) / s);
        (cdf0, pdf0, z0) = (cdf1, pdf1, z1);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fractions_sum_to_the_mass_inside_and_derivatives_match_differences() {
        let mut g = [0.0; 21];
        fractions(-10, 0.3, 1.7, &mut g);
        let total: f64 = g.iter().sum();
        assert!((total - (normal_cdf((11.0 - 0.3) / 1.7) - normal_cdf((-10.0 - 0.3) / 1.7))).abs() < 1e-15);
        let mut d = [(0.0, 0.0, 0.0); 21];
        fractions_with_derivatives(-10, 0.3, 1.7, &mut d);
        let h = 1e-6;
        let (mut gp, mut gm, mut sp, mut sm) = ([0.0; 21], [0.0; 21], [0.0; 21], [0.0; 21]);
        fractions(-10, 0.3 + h, 1.7, &mut gp);
        fractions(-10, 0.3 - h, 1.7, &mut gm);
        fractions(-10, 0.3, 1.7 + h, &mut sp);
        fractions(-10, 0.3, 1.7 - h, &mut sm);
        for k in 0..21 {
            assert!((d[k].0 - g[k]).abs() < 1e-15);
            assert!((d[k].1 - (gp[k] - gm[k]) / (2.0 * h)).abs() < 1e-8, "{k}");
            assert!((d[k].2 - (sp[k] - sm[k]) / (2.0 * h)).abs() < 1e-8, "{k}");
        }
    }

    #[test]
    fn the_fast_cdf_is_within_its_bound() {
        let mut worst: f64 = 0.0;
        for i in -8000..=8000 {
            let z = f64::from(i) * 1e-3;
            let (c, p) = fast_cdf_pdf(z);
            worst = worst.max((c - normal_cdf(z)).abs());
            assert!((p - normal_pdf(z)).abs() < 1e-16);
        }
        assert!(worst < 1.5e-7 / 2.0 + 1e-12, "{worst}");
    }

    #[test]
    fn the_cdf_keeps_its_tails() {
        assert!((normal_cdf(0.0) - 0.5).abs() < 1e-16);
        assert!(normal_cdf(-30.0) > 0.0 && normal_cdf(-30.0) < 1e-190);
        assert!((normal_cdf(1.0) - 0.841_344_746_068_542_9).abs() < 1e-15);
    }
}
