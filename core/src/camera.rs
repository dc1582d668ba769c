//! Pinhole camera intrinsics (no distortion: pixels are assumed undistorted).
//!
//! ```text
//! u = fx · X/Z + cx        x = (u − cx)/fx   (normalised, on the z = 1 plane)
//! v = fy · Y/Z + cy        y = (v − cy)/fy
//! ```
//! Pixel origin at the top-left corner of the image, u to the right, v down.

use nalgebra::{Point2, Point3};

/// The sensor's size in pixels.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct ImageSize {
    /// Width (px).
    pub width: u32,
    /// Height (px).
    pub height: u32,
}

/// Pinhole intrinsics in pixels, and the image size when it is known (it only decides which
/// projected points are on the sensor: the estimators never read it).
///
/// ```
/// use pbvs_core::PinholeIntrinsics;
/// // From a calibration: focal lengths and principal point, no image size needed.
/// let k = PinholeIntrinsics::new(812.4, 810.9, 391.2, 287.7);
/// assert!(k.is_valid());
/// let with_size = k.with_image_size(768, 576);
/// assert!(!with_size.contains(&pbvs_core::nalgebra::Point2::new(800.0, 10.0)));
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PinholeIntrinsics {
    /// Focal length along u (px).
    pub fx: f64,
    /// Focal length along v (px).
    pub fy: f64,
    /// Principal point u (px).
    pub cx: f64,
    /// Principal point v (px).
    pub cy: f64,
    /// The image size, if known; `None`: every finite pixel counts as on the sensor.
    pub image_size: Option<ImageSize>,
}

impl Default for PinholeIntrinsics {
    /// `f = 800 px`, 768 × 576 (a PAL frame, as in the paper's era), principal point at the centre.
    fn default() -> Self {
        Self::centred(800.0, 768, 576)
    }
}

impl PinholeIntrinsics {
    /// Intrinsics from focal lengths and principal point (px), with no image size.
    #[must_use]
    pub const fn new(fx: f64, fy: f64, cx: f64, cy: f64) -> Self {
        Self { fx, fy, cx, cy, image_size: None }
    }

    /// Square pixels of focal length `focal_px`, principal point at the image centre.
    #[must_use]
    pub fn centred(focal_px: f64, width: u32, height: u32) -> Self {
        Self::new(focal_px, focal_px, f64::from(width) / 2.0, f64::from(height) / 2.0)
            .with_image_size(width, height)
    }

    /// The same intrinsics with an image size.
    #[must_use]
    pub const fn with_image_size(mut self, width: u32, height: u32) -> Self {
        self.image_size = Some(ImageSize { width, height });
        self
    }

    /// Whether every parameter is finite and positive where it must be (focal lengths, and the
    /// image size when there is one).
    #[must_use]
    pub fn is_valid(&self) -> bool {
        self.fx.is_finite()
            && self.fy.is_finite()
            && self.fx > 0.0
            && self.fy > 0.0
            && self.cx.is_finite()
            && self.cy.is_finite()
            && self.image_size.is_none_or(|s| s.width > 0 && s.height > 0)
    }

    /// Projects a point in the camera frame to pixels; `None` when it is not in front of the camera
    /// (`Z ≤ 0`). The result may lie outside the image: see [`PinholeIntrinsics::contains`].
    #[must_use]
    pub fn project(&self, point_in_camera: &Point3<f64>) -> Option<Point2<f64>> {
        if point_in_camera.z <= 0.0 || !point_in_camera.z.is_finite() {
            return None;
        }
        let inv_z = 1.0 / point_in_camera.z;
        Some(Point2::new(
            self.fx * point_in_camera.x * inv_z + self.cx,
            self.fy * point_in_camera.y * inv_z + self.cy,
        ))
    }

    /// Pixel to normalised coordinates on the z = 1 plane.
    #[must_use]
    pub fn normalise(&self, uv: &Point2<f64>) -> Point2<f64> {
        Point2::new((uv.x - self.cx) / self.fx, (uv.y - self.cy) / self.fy)
    }

    /// The point at depth `depth_m` (its Z in the camera frame) that projects to `uv`.
    #[must_use]
    pub fn unproject(&self, uv: &Point2<f64>, depth_m: f64) -> Point3<f64> {
        let xy = self.normalise(uv);
        Point3::new(xy.x * depth_m, xy.y * depth_m, depth_m)
    }

    /// Whether a pixel lies on the sensor, `[0, width) × [0, height)`; without an image size,
    /// whether it is finite.
    #[must_use]
    pub fn contains(&self, uv: &Point2<f64>) -> bool {
        match self.image_size {
            Some(s) => uv.x >= 0.0 && uv.y >= 0.0 && uv.x < f64::from(s.width) && uv.y < f64::from(s.height),
            None => uv.x.is_finite() && uv.y.is_finite(),
        }
    }
}

/// Brown–Conrady lens distortion of normalised coordinates, as OpenCV and ROS define it
/// (`plumb_bob`: `k1, k2, p1, p2, k3`; `rational_polynomial` adds the denominator `k4, k5, k6`):
///
/// ```text
/// r² = x² + y²,   radial = (1 + k1 r² + k2 r⁴ + k3 r⁶) / (1 + k4 r² + k5 r⁴ + k6 r⁶)
/// x_d = x·radial + 2 p1 x y + p2 (r² + 2x²),   y_d = y·radial + p1 (r² + 2y²) + 2 p2 x y
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct Distortion {
    /// Radial numerator `k1, k2, k3`.
    pub k: [f64; 3],
    /// Tangential `p1, p2`.
    pub p: [f64; 2],
    /// Radial denominator `k4, k5, k6` (zero for `plumb_bob`).
    pub k_den: [f64; 3],
}

impl Distortion {
    /// The `plumb_bob` model: radial `k1, k2, k3`, tangential `p1, p2`, in OpenCV's order.
    #[must_use]
    pub const fn plumb_bob(k1: f64, k2: f64, p1: f64, p2: f64, k3: f64) -> Self {
        Self { k: [k1, k2, k3], p: [p1, p2], k_den: [0.0; 3] }
    }

    /// Whether every coefficient is zero (the model is the identity).
    #[must_use]
    pub fn is_zero(&self) -> bool {
        self.k.iter().chain(&self.p).chain(&self.k_den).all(|&c| c == 0.0)
    }

    /// Distorts normalised coordinates.
    #[must_use]
    pub fn apply(&self, x: f64, y: f64) -> (f64, f64) {
        let r2 = x * x + y * y;
        let num = 1.0 + r2 * (self.k[0] + r2 * (self.k[1] + r2 * self.k[2]));
        let den = 1.0 + r2 * (self.k_den[0] + r2 * (self.k_den[1] + r2 * self.k_den[2]));
        let radial = num / den;
        let [p1, p2] = self.p;
        (
            x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
        )
    }

    /// The undistorted normalised coordinates whose distortion is `(xd, yd)`: OpenCV's fixed
    /// point iteration to start, then Newton steps, the result checked to 1e-12 (about 1e-9 px).
    /// `None` where the model folds over and no such point is found.
    #[must_use]
    pub fn undo(&self, xd: f64, yd: f64) -> Option<(f64, f64)> {
        let (mut x, mut y) = (xd, yd);
        for _ in 0..10 {
            let r2 = x * x + y * y;
            let num = 1.0 + r2 * (self.k[0] + r2 * (self.k[1] + r2 * self.k[2]));
            let den = 1.0 + r2 * (self.k_den[0] + r2 * (self.k_den[1] + r2 * self.k_den[2]));
            let [p1, p2] = self.p;
            let dx = 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
            let dy = p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
            let (nx, ny) = ((xd - dx) * den / num, (yd - dy) * den / num);
            if !(nx.is_finite() && ny.is_finite()) {
                break;
            }
            (x, y) = (nx, ny);
        }
        for _ in 0..20 {
            let (fx, fy) = self.apply(x, y);
            let (ex, ey) = (fx - xd, fy - yd);
            if ex.abs().max(ey.abs()) < 1e-14 {
                break;
            }
            let h = 1e-7 * (1.0 + x.abs().max(y.abs()));
            let (ax, ay) = self.apply(x + h, y);
            let (bx, by) = self.apply(x - h, y);
            let (cx, cy) = self.apply(x, y + h);
            let (dx, dy) = self.apply(x, y - h);
            let (j00, j10) = ((ax - bx) / (2.0 * h), (ay - by) / (2.0 * h));
            let (j01, j11) = ((cx - dx) / (2.0 * h), (cy - dy) / (2.0 * h));
            let det = j00 * j11 - j01 * j10;
            if !(det.is_finite() && det.abs() > 1e-12) {
                return None;
            }
            x -= (j11 * ex - j01 * ey) / det;
            y -= (-j10 * ex + j00 * ey) / det;
        }
        let (fx, fy) = self.apply(x, y);
        ((fx - xd).abs().max((fy - yd).abs()) < 1e-12 && x.is_finite() && y.is_finite()).then_some((x, y))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn project_unproject_round_trip() {
        let k = PinholeIntrinsics::default();
        let p = Point3::new(0.12, -0.05, 0.9);
        let uv = k.project(&p).unwrap();
        assert!((k.unproject(&uv, 0.9) - p).norm() < 1e-15);
        assert!(k.project(&Point3::new(0.0, 0.0, -1.0)).is_none());
        assert!(k.contains(&Point2::new(384.0, 288.0)));
        assert!(!k.contains(&Point2::new(768.0, 10.0)));
    }
}
