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
