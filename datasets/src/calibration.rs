//! A logged camera calibration (ROS `sensor_msgs/CameraInfo`, Foxglove `CameraCalibration`) and
//! what it means for LED points.
//!
//! pbvs's estimators take undistorted pinhole points. A calibration with distortion is not
//! ignored: the points are undistorted (`plumb_bob`, `rational_polynomial`: Brown–Conrady, as
//! OpenCV and ROS define them), rectified with `R` and projected with `P`, whose left 3 × 3 then
//! gives the intrinsics. Any other model with non-zero coefficients is refused, by name. Binning
//! and a region of interest map points back to the full-resolution sensor first.
//!
//! ```text
//! raw point (u, v), in the (binned, cropped) image the calibration describes
//!   → full sensor:   u·bx + x_offset,  v·by + y_offset
//!   → normalised:    K⁻¹ (u, v, 1)                     (distorted)
//!   → undistorted:   solve distort(x, y) = normalised   (Newton, checked)
//!   → rectified:     R (x, y, 1), divided by its third coordinate
//!   → pixels:        P's left 3 × 3 applied             (the intrinsics pbvs then uses)
//! ```

use pbvs_core::{PinholeIntrinsics, nalgebra::Point2};

/// A calibration as logged.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraCalibration {
    /// The frame of the camera (`header.frame_id`).
    pub frame_id: String,
    /// Image width (px, of the full sensor; 0 if unknown).
    pub width: u32,
    /// Image height (px).
    pub height: u32,
    /// `plumb_bob`, `rational_polynomial`, `equidistant`, … (empty: none).
    pub distortion_model: String,
    /// Distortion coefficients, in the model's order.
    pub d: Vec<f64>,
    /// Camera matrix, row-major.
    pub k: [f64; 9],
    /// Rectification rotation, row-major (all zeros: identity).
    pub r: [f64; 9],
    /// Projection matrix, row-major 3 × 4 (all zeros: `K`).
    pub p: [f64; 12],
    /// Horizontal and vertical binning (0 and 1 both mean none).
    pub binning: (u32, u32),
    /// Region of interest `(x_offset, y_offset, width, height)` (all zeros: the full image).
    pub roi: (u32, u32, u32, u32),
}

/// Why a calibration cannot be used.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum CameraModelError {
    /// A distortion model pbvs does not undistort, with non-zero coefficients.
    #[error(
        "distortion model {model:?} with non-zero coefficients is not supported (pbvs undistorts \
         plumb_bob and rational_polynomial; give undistorted points and zero D)"
    )]
    UnsupportedDistortion {
        /// The model's name.
        model: String,
    },
    /// A supported model with a coefficient count it does not have.
    #[error("distortion model {model} takes {expected} coefficients, the calibration has {got}")]
    CoefficientCount {
        /// The model.
        model: &'static str,
        /// How many it takes.
        expected: &'static str,
        /// How many were logged.
        got: usize,
    },
    /// `K` or `P` is not a camera matrix: a focal length not positive, a value not finite, a
    /// skew in the output, a last row other than `0 0 1`.
    #[error("{matrix} is not a pinhole camera matrix ({why})")]
    BadMatrix {
        /// `K`, `P` or `R`.
        matrix: &'static str,
        /// What is wrong.
        why: &'static str,
    },
}

impl CameraModelError {
    /// A stable `snake_case` name of the variant.
    #[must_use]
    pub fn kind(&self) -> &'static str {
        match self {
            Self::UnsupportedDistortion { .. } => "unsupported_distortion",
            Self::CoefficientCount { .. } => "coefficient_count",
            Self::BadMatrix { .. } => "bad_matrix",
        }
    }
}

pub use pbvs_core::Distortion;

/// How raw LED points become the undistorted pinhole points pbvs estimates from.
#[derive(Clone, Debug, PartialEq)]
pub struct PointModel {
    /// The intrinsics of the corrected points.
    pub intrinsics: PinholeIntrinsics,
    /// What is done to each point (`None`: nothing, the points are already pinhole points).
    pub correction: Option<Correction>,
}

/// The per-point correction of a calibration with distortion, rectification, binning or a
/// region of interest.
#[derive(Clone, Debug, PartialEq)]
pub struct Correction {
    /// The distortion model's name, for messages.
    pub model: String,
    scale: (f64, f64),
    offset: (f64, f64),
    k_inv: [f64; 6],
    distortion: Option<Distortion>,
    r: [f64; 9],
    out: PinholeIntrinsics,
}

impl Correction {
    /// The corrected point, or `None` if it cannot be undistorted (outside the model's domain).
    #[must_use]
    pub fn apply(&self, uv: Point2<f64>) -> Option<Point2<f64>> {
        let (u, v) = (uv.x * self.scale.0 + self.offset.0, uv.y * self.scale.1 + self.offset.1);
        let [a, b, c, d, e, f] = self.k_inv;
        let (xd, yd) = (a * u + b * v + c, d * u + e * v + f);
        let (x, y) = match &self.distortion {
            Some(dist) => dist.undo(xd, yd)?,
            None => (xd, yd),
        };
        let r = &self.r;
        let w = r[6] * x + r[7] * y + r[8];
        if !(w.is_finite() && w > 1e-12) {
            return None;
        }
        let (xr, yr) = ((r[0] * x + r[1] * y + r[2]) / w, (r[3] * x + r[4] * y + r[5]) / w);
        let k = &self.out;
        let p = Point2::new(k.fx * xr + k.cx, k.fy * yr + k.cy);
        (p.x.is_finite() && p.y.is_finite()).then_some(p)
    }
}

const IDENTITY: [f64; 9] = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];

impl CameraCalibration {
    /// A distortion-free calibration of `k` (what pbvs writes).
    #[must_use]
    pub fn pinhole(k: &PinholeIntrinsics, frame_id: &str) -> Self {
        Self {
            frame_id: frame_id.to_owned(),
            width: k.image_size.map_or(0, |s| s.width),
            height: k.image_size.map_or(0, |s| s.height),
            distortion_model: "plumb_bob".into(),
            d: vec![0.0; 5],
            k: [k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0],
            r: IDENTITY,
            p: [k.fx, 0.0, k.cx, 0.0, 0.0, k.fy, k.cy, 0.0, 0.0, 0.0, 1.0, 0.0],
            binning: (1, 1),
            roi: (0, 0, 0, 0),
        }
    }

    /// A camera with lens distortion: `plumb_bob` (`D = [k1, k2, p1, p2, k3]`), or
    /// `rational_polynomial` (8 coefficients) when the radial denominator is not zero.
    #[must_use]
    pub fn distorted(k: &PinholeIntrinsics, distortion: &Distortion, frame_id: &str) -> Self {
        let (r, p, q) = (distortion.k, distortion.p, distortion.k_den);
        let mut c = Self::pinhole(k, frame_id);
        if q.iter().all(|&v| v == 0.0) {
            c.d = vec![r[0], r[1], p[0], p[1], r[2]];
        } else {
            c.distortion_model = "rational_polynomial".into();
            c.d = vec![r[0], r[1], p[0], p[1], r[2], q[0], q[1], q[2]];
        }
        c
    }

    /// The distortion, `None` when every coefficient is zero.
    ///
    /// # Errors
    /// A model pbvs does not undistort with non-zero coefficients, or a wrong coefficient count.
    pub fn distortion(&self) -> Result<Option<Distortion>, CameraModelError> {
        if self.d.iter().all(|&c| c == 0.0) {
            return Ok(None);
        }
        let d = &self.d;
        match self.distortion_model.as_str() {
            "plumb_bob" | "radtan" => {
                if d.len() > 5 && d[5..].iter().any(|&c| c != 0.0) || d.len() < 4 {
                    return Err(CameraModelError::CoefficientCount {
                        model: "plumb_bob",
                        expected: "4 or 5",
                        got: d.len(),
                    });
                }
                Ok(Some(Distortion {
                    k: [d[0], d[1], d.get(4).copied().unwrap_or(0.0)],
                    p: [d[2], d[3]],
                    k_den: [0.0; 3],
                }))
            }
            "rational_polynomial" => {
                if d.len() < 8 || d[8..].iter().any(|&c| c != 0.0) {
                    return Err(CameraModelError::CoefficientCount {
                        model: "rational_polynomial",
                        expected: "8",
                        got: d.len(),
                    });
                }
                Ok(Some(Distortion { k: [d[0], d[1], d[4]], p: [d[2], d[3]], k_den: [d[5], d[6], d[7]] }))
            }
            other => Err(CameraModelError::UnsupportedDistortion { model: other.to_owned() }),
        }
    }

    /// What the calibration means for points detected in the image it describes (or, with
    /// `points_rectified`, in the rectified image: then `P` alone applies).
    ///
    /// # Errors
    /// A [`CameraModelError`]: a model pbvs does not undistort, a matrix that is not a camera.
    pub fn point_model(&self, points_rectified: bool) -> Result<PointModel, CameraModelError> {
        let finite = |m: &[f64]| m.iter().all(|v| v.is_finite());
        if !finite(&self.k) || !finite(&self.p) || !finite(&self.r) || !finite(&self.d) {
            return Err(CameraModelError::BadMatrix { matrix: "K, P, R or D", why: "a value is not finite" });
        }
        let k = self.k;
        if !(k[0] > 0.0 && k[4] > 0.0) || k[3] != 0.0 || k[6] != 0.0 || k[7] != 0.0 || k[8] != 1.0 {
            return Err(CameraModelError::BadMatrix {
                matrix: "K",
                why: "positive fx, fy and rows [* * *; 0 * *; 0 0 1]",
            });
        }
        let p_given = self.p.iter().any(|&v| v != 0.0);
        let out_matrix = if p_given {
            [
                self.p[0], self.p[1], self.p[2], self.p[4], self.p[5], self.p[6], self.p[8], self.p[9],
                self.p[10],
            ]
        } else {
            k
        };
        let o = out_matrix;
        if !(o[0] > 0.0 && o[4] > 0.0)
            || o[1] != 0.0
            || o[3] != 0.0
            || o[6] != 0.0
            || o[7] != 0.0
            || o[8] != 1.0
        {
            return Err(CameraModelError::BadMatrix {
                matrix: if p_given { "P" } else { "K" },
                why: "positive fx, fy, no skew, rows [* 0 *; 0 * *; 0 0 1]",
            });
        }
        let mut out = PinholeIntrinsics::new(o[0], o[4], o[2], o[5]);
        if self.width > 0 && self.height > 0 {
            out = out.with_image_size(self.width, self.height);
        }
        if points_rectified {
            let plain_binning =
                self.binning.0 <= 1 && self.binning.1 <= 1 && self.roi.0 == 0 && self.roi.1 == 0;
            return Ok(PointModel { intrinsics: out, correction: None }.with_binning(self, plain_binning));
        }
        let distortion = self.distortion()?;
        let r = if self.r.iter().all(|&v| v == 0.0) { IDENTITY } else { self.r };
        let scale = (f64::from(self.binning.0.max(1)), f64::from(self.binning.1.max(1)));
        let offset = (f64::from(self.roi.0), f64::from(self.roi.1));
        let identity = distortion.is_none()
            && r == IDENTITY
            && out_matrix == k
            && scale == (1.0, 1.0)
            && offset == (0.0, 0.0);
        if identity {
            return Ok(PointModel { intrinsics: out, correction: None });
        }
        let (fx, fy, s, cx, cy) = (k[0], k[4], k[1], k[2], k[5]);
        // K⁻¹ of an upper-triangular K with skew s.
        let k_inv = [1.0 / fx, -s / (fx * fy), (s * cy - cx * fy) / (fx * fy), 0.0, 1.0 / fy, -cy / fy];
        Ok(PointModel {
            intrinsics: out,
            correction: Some(Correction {
                model: if distortion.is_some() { self.distortion_model.clone() } else { "none".into() },
                scale,
                offset,
                k_inv,
                distortion,
                r,
                out,
            }),
        })
    }
}

impl PointModel {
    /// Points of a rectified image that is binned or cropped still map back to the full sensor.
    fn with_binning(mut self, c: &CameraCalibration, plain: bool) -> Self {
        if !plain {
            let out = self.intrinsics;
            self.correction = Some(Correction {
                model: "none".into(),
                scale: (f64::from(c.binning.0.max(1)), f64::from(c.binning.1.max(1))),
                offset: (f64::from(c.roi.0), f64::from(c.roi.1)),
                k_inv: [1.0 / out.fx, 0.0, -out.cx / out.fx, 0.0, 1.0 / out.fy, -out.cy / out.fy],
                distortion: None,
                r: IDENTITY,
                out,
            });
        }
        self
    }

    /// A sentence for `inspect`: what is done to the points.
    #[must_use]
    pub fn describe(&self) -> String {
        match &self.correction {
            None => "points used as logged (no distortion)".to_owned(),
            Some(c) if c.distortion.is_some() => {
                format!("points undistorted ({}), rectified with R, projected with P", c.model)
            }
            Some(_) => "points mapped to the full sensor and rectified (no distortion)".to_owned(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn distorted(model: &str, d: Vec<f64>) -> CameraCalibration {
        let mut c = CameraCalibration::pinhole(&PinholeIntrinsics::centred(800.0, 768, 576), "camera");
        c.distortion_model = model.to_owned();
        c.d = d;
        c
    }

    proptest! {
        #[test]
        fn undistortion_inverts_distortion(
            x in -0.45f64..0.45, y in -0.35f64..0.35,
            k1 in -0.4f64..0.4, k2 in -0.2f64..0.2, p1 in -0.01f64..0.01, p2 in -0.01f64..0.01,
            k3 in -0.05f64..0.05, rational in any::<bool>(),
        ) {
            let d = if rational { vec![k1, k2, p1, p2, k3, 0.1 * k1, 0.0, 0.0] } else { vec![k1, k2, p1, p2, k3] };
            let c = distorted(if rational { "rational_polynomial" } else { "plumb_bob" }, d);
            let dist = c.distortion().unwrap().unwrap();
            let (xd, yd) = dist.apply(x, y);
            // A model that folds inside this range has no unique inverse: skip those draws.
            prop_assume!(dist.undo(xd, yd).is_some());
            let (ux, uy) = dist.undo(xd, yd).unwrap();
            prop_assert!((ux - x).abs() < 1e-9 && (uy - y).abs() < 1e-9, "{ux} {uy} vs {x} {y}");
            // Through the pixel pipeline: the corrected point is the pinhole projection.
            let model = c.point_model(false).unwrap();
            let raw = Point2::new(800.0 * xd + 384.0, 800.0 * yd + 288.0);
            let p = model.correction.as_ref().unwrap().apply(raw).unwrap();
            prop_assert!((p.x - (800.0 * x + 384.0)).abs() < 1e-6 && (p.y - (800.0 * y + 288.0)).abs() < 1e-6);
        }
    }

    #[test]
    fn zero_distortion_is_no_correction_and_others_are_refused_by_name() {
        let plain = CameraCalibration::pinhole(&PinholeIntrinsics::centred(800.0, 768, 576), "camera");
        let m = plain.point_model(false).unwrap();
        assert!(m.correction.is_none());
        assert_eq!(m.intrinsics, PinholeIntrinsics::centred(800.0, 768, 576));
        let mut empty = plain.clone();
        empty.d.clear();
        assert!(empty.point_model(false).unwrap().correction.is_none());
        let fisheye = distorted("equidistant", vec![0.1, 0.0, 0.0, 0.0]);
        let e = fisheye.point_model(false).unwrap_err();
        assert!(e.to_string().contains("\"equidistant\""), "{e}");
        assert_eq!(e.kind(), "unsupported_distortion");
        // Distorted points are still fine if they were detected in the rectified image.
        assert!(fisheye.point_model(true).unwrap().correction.is_none());
        assert_eq!(
            distorted("plumb_bob", vec![0.1, 0.0]).point_model(false).unwrap_err().kind(),
            "coefficient_count"
        );
        let mut bad_k = plain.clone();
        bad_k.k[0] = -1.0;
        assert_eq!(bad_k.point_model(false).unwrap_err().kind(), "bad_matrix");
    }

    #[test]
    fn binning_and_roi_map_points_to_the_full_sensor() {
        let mut c = CameraCalibration::pinhole(&PinholeIntrinsics::centred(800.0, 768, 576), "camera");
        c.binning = (2, 2);
        c.roi = (100, 50, 200, 200);
        let m = c.point_model(false).unwrap();
        let p = m.correction.as_ref().unwrap().apply(Point2::new(10.0, 20.0)).unwrap();
        assert!((p.x - 120.0).abs() < 1e-9 && (p.y - 90.0).abs() < 1e-9, "{p}");
        assert_eq!(m.intrinsics, PinholeIntrinsics::centred(800.0, 768, 576));
    }

    #[test]
    fn p_gives_the_intrinsics_of_rectified_points() {
        let mut c = distorted("plumb_bob", vec![-0.2, 0.05, 0.0, 0.0, 0.0]);
        c.p = [700.0, 0.0, 380.0, 0.0, 0.0, 700.0, 290.0, 0.0, 0.0, 0.0, 1.0, 0.0];
        let m = c.point_model(false).unwrap();
        assert_eq!((m.intrinsics.fx, m.intrinsics.cx, m.intrinsics.cy), (700.0, 380.0, 290.0));
        // The principal point maps to P's principal point.
        let p = m.correction.as_ref().unwrap().apply(Point2::new(384.0, 288.0)).unwrap();
        assert!((p.x - 380.0).abs() < 1e-9 && (p.y - 290.0).abs() < 1e-9);
    }
}
