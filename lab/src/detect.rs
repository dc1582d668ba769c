//! `pbvs detect`: an image log into a points log. Each image is decoded, its LEDs found by
//! [`pbvs_imaging::LedDetector`] (tracking windows around the previous image's blobs, the full
//! frame when one is lost), and mapped through the log's calibration (undistorted, rectified)
//! to the pinhole points pbvs's estimators take. `evaluate` does the same first on a log that has
//! images and no points.

use std::time::Instant;

use pbvs_core::{LedPoint, nalgebra::Point2};
use pbvs_datasets::Episode;
pub use pbvs_imaging::DetectorConfig;
use pbvs_imaging::{GrayImage, LedDetector, Mode};

/// How [`detect_log`] detects.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DetectSettings {
    /// The detector's thresholds, gates and refinement.
    pub detector: DetectorConfig,
    /// Search windows around the previous image's blobs (the full frame when one is lost);
    /// `false` searches every image whole.
    pub tracking: bool,
}

impl Default for DetectSettings {
    fn default() -> Self {
        Self { detector: DetectorConfig::default(), tracking: true }
    }
}

/// What detection did over a log.
#[derive(Clone, Debug, PartialEq)]
pub struct DetectReport {
    /// Images detected.
    pub images: usize,
    /// Blobs found in all.
    pub blobs: usize,
    /// Images whose tracking lost a blob (the full frame was searched).
    pub fell_back: usize,
    /// Images that could not be decoded (their frame keeps no points), with the first reason.
    pub undecodable: usize,
    /// The first undecodable image's error.
    pub first_error: Option<String>,
    /// Detection time per image, median and 99th percentile (µs).
    pub time_us: (f64, f64),
    /// Where the log has truth: the distance (px) from each true LED projection to the nearest
    /// detected point, median and 95th percentile, over frames with truth.
    pub centroid_error_px: Option<(f64, f64)>,
}

/// Detects the LEDs of every image of `log` into its frames' points (replacing any), in place.
///
/// # Errors
/// The log has no images, or the detector's settings are out of range.
pub fn detect_log(log: &mut Episode, settings: &DetectSettings) -> Result<DetectReport, String> {
    if log.images.is_empty() {
        return Err(
            "the log has no camera images (foxglove.CompressedImage, sensor_msgs/msg/Image, …)".into()
        );
    }
    let mut detector = LedDetector::new(settings.detector).map_err(|e| e.to_string())?;
    // The images are the camera's own, whatever the points are: their detections take the
    // calibration's whole correction (undistortion, rectification), even in a log whose logged
    // points are already corrected.
    let correction =
        log.calibration.as_ref().and_then(|c| c.logged.point_model(false).ok()).and_then(|m| m.correction);
    let intrinsics = log.intrinsics;
    // The size the calibration gives the images (its region of interest, binned), if it gives one.
    let expected_size = log.calibration.as_ref().map(|c| &c.logged).and_then(|c| {
        let (w, h) = if c.roi.2 > 0 && c.roi.3 > 0 { (c.roi.2, c.roi.3) } else { (c.width, c.height) };
        let (w, h) = (w / c.binning.0.max(1), h / c.binning.1.max(1));
        (w > 0 && h > 0).then_some((w, h))
    });
    let leds = log.target.as_ref().map_or(0, pbvs_core::LedTarget::len);
    let mut previous: Vec<Point2<f64>> = Vec::new();
    let (mut times, mut errors) = (Vec::new(), Vec::new());
    let mut report = DetectReport {
        images: 0,
        blobs: 0,
        fell_back: 0,
        undecodable: 0,
        first_error: None,
        time_us: (f64::NAN, f64::NAN),
        centroid_error_px: None,
    };
    let mut by_stamp = std::collections::BTreeMap::new();
    for (i, o) in log.observations.iter().enumerate() {
        by_stamp.insert(o.stamp, i);
    }
    for logged in &log.images {
        let Some(&frame) = by_stamp.get(&logged.stamp) else { continue };
        let decoded = logged.decode().map_err(|e| e.to_string()).and_then(|d| {
            // An image of another size than the calibration's is not the calibrated camera's:
            // its points would be mapped with the wrong model.
            if let Some((expected_width, expected_height)) = expected_size
                && (d.width, d.height) != (expected_width, expected_height)
            {
                let e = pbvs_imaging::ImageError::SizeMismatch {
                    width: d.width,
                    height: d.height,
                    expected_width,
                    expected_height,
                };
                return Err(e.to_string());
            }
            GrayImage::from_pixels(d.width, d.height, d.bit_depth, d.pixels).map_err(|e| e.to_string())
        });
        let image = match decoded {
            Ok(image) => image,
            Err(e) => {
                report.undecodable += 1;
                report.first_error.get_or_insert(e);
                log.observations[frame].points.clear();
                continue;
            }
        };
        let start = Instant::now();
        let detection = if settings.tracking && leds > 0 && previous.len() == leds {
            detector.track(&image, &previous)
        } else {
            detector.detect(&image)
        }
        .map_err(|e| e.to_string())?;
        times.push(start.elapsed().as_secs_f64() * 1e6);
        report.images += 1;
        report.blobs += detection.blobs.len();
        if matches!(detection.mode, Mode::FellBack { .. }) {
            report.fell_back += 1;
        }
        previous = detection.blobs.iter().map(|b| b.uv_px).collect();
        let points: Vec<LedPoint> = detection
            .blobs
            .iter()
            .filter_map(|b| {
                let uv = match &correction {
                    Some(c) => c.apply(b.uv_px)?,
                    None => b.uv_px,
                };
                Some(LedPoint { id: None, uv })
            })
            .collect();
        let obs = &mut log.observations[frame];
        if let (Some(truth), Some(k), Some(target)) = (obs.ground_truth_c_from_o, intrinsics, &log.target) {
            for p in target.points_in_object() {
                if let Some(ideal) = k.project(&(truth * p))
                    && k.contains(&ideal)
                {
                    let nearest = points.iter().map(|q| (q.uv - ideal).norm()).fold(f64::INFINITY, f64::min);
                    if nearest.is_finite() {
                        errors.push(nearest);
                    }
                }
            }
        }
        obs.points = points;
    }
    report.time_us = crate::stats::Stats::of(times).map_or((f64::NAN, f64::NAN), |s| (s.median, s.p99));
    report.centroid_error_px = crate::stats::Stats::of(errors).map(|s| (s.median, s.p95));
    Ok(report)
}

impl DetectReport {
    /// One line for a user.
    #[must_use]
    pub fn describe(&self) -> String {
        let mut s = format!(
            "detected {} blobs in {} images ({:.1} per image; {} by the full frame after a lost blob), {:.1} µs per image \
             (median; p99 {:.1})",
            self.blobs,
            self.images,
            self.blobs as f64 / self.images.max(1) as f64,
            self.fell_back,
            self.time_us.0,
            self.time_us.1
        );
        if let Some((median, p95)) = self.centroid_error_px {
            s += &format!("; centroid error against the truth {median:.3} px median, {p95:.3} px p95");
        }
        if self.undecodable > 0 {
            s += &format!(
                "; {} images not decoded (first: {})",
                self.undecodable,
                self.first_error.as_deref().unwrap_or("?")
            );
        }
        s
    }
}
