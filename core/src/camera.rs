//! Pinhole camera intrinsics (no distortion: pixels are assumed undistorted).
//!
//! ```text
//! u = fx · X/Z + cx        x = (u − cx)/fx   (normalised, on the z = 1 plane)
//! v = fy · Y/Z + cy        y = (v − cy)/fy
//! ```
//! Pixel origin at the top-left corner of the image, u to the right, v down.

use nalgebra::{Point2, Point3};

/// Pinhole intrinsics in pixels, with the image size used for visibility.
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
    /// Image width (px).
    pub width: u32,
    /// Image height (px).
    pub height: u32,
}

impl Default for PinholeIntrinsics {
    /// `f = 800 px`, 768 × 576 (a PAL frame, as in the paper's era), principal point at the centre.
    fn default() -> Self {
        Self::centred(800.0, 768, 576)
    }
}

impl PinholeIntrinsics {
    /// Square pixels of focal length `focal_px`, principal point at the image centre.
    #[must_use]
    pub fn centred(focal_px: f64, width: u32, height: u32) -> Self {
        Self {
            fx: focal_px,
            fy: focal_px,
            cx: f64::from(width) / 2.0,
            cy: f64::from(height) / 2.0,
            width,
            height,
        }
    }

    /// Whether every parameter is finite and positive where it must be.
    #[must_use]
    pub fn is_valid(&self) -> bool {
        self.fx.is_finite()
            && self.fy.is_finite()
            && self.fx > 0.0
            && self.fy > 0.0
            && self.cx.is_finite()
            && self.cy.is_finite()
            && self.width > 0
            && self.height > 0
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

    /// Whether a pixel lies on the sensor, `[0, width) × [0, height)`.
    #[must_use]
    pub fn contains(&self, uv: &Point2<f64>) -> bool {
        uv.x >= 0.0 && uv.y >= 0.0 && uv.x < f64::from(self.width) && uv.y < f64::from(self.height)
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
