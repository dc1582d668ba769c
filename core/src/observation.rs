//! What the camera delivers each sampling period.

use nalgebra::{Point2, Point3};

use crate::{EstimateError, LedTarget, Pose};

/// A time in nanoseconds (the unit of MCAP's `log_time`); in simulation, time since the start.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Timestamp(pub u64);

impl Timestamp {
    /// A timestamp from seconds (rounded to the nanosecond; negative or non-finite gives 0).
    #[must_use]
    pub fn from_secs(secs: f64) -> Self {
        if secs.is_finite() && secs > 0.0 { Self((secs * 1e9).round() as u64) } else { Self(0) }
    }

    /// The time in seconds.
    #[must_use]
    pub fn as_secs(self) -> f64 {
        self.0 as f64 * 1e-9
    }
}

/// One LED's image: its id (index into the [`LedTarget`]), if the sensor can tell the LEDs apart,
/// and its centroid in pixels. The paper's LEDs are identical: a sensor that cannot tell them
/// apart reports `id: None`, and a matcher assigns the ids (`pbvs_estimators::LedMatcher`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LedPoint {
    /// LED id, or `None` for an unlabeled point.
    pub id: Option<u32>,
    /// Image position (px), undistorted.
    pub uv: Point2<f64>,
}

/// The LEDs visible in one image.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Observation {
    /// Exposure time.
    pub stamp: Timestamp,
    /// Visible LEDs (order not significant).
    pub points: Vec<LedPoint>,
    /// The true object pose in the camera, when the source knows it (a simulator, a log with
    /// ground truth). Only the `truth` estimator reads it.
    pub ground_truth_c_from_o: Option<Pose>,
}

/// A model point paired with its image point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Correspondence {
    /// LED id.
    pub id: u32,
    /// Position in the object frame (m).
    pub point_in_object: Point3<f64>,
    /// Image position (px).
    pub uv: Point2<f64>,
}

/// Pairs each image point of `observation` with its model point, into `out` (cleared first; the
/// caller owns the buffer so that estimators allocate nothing per frame).
///
/// # Errors
/// * [`EstimateError::NonFinitePixel`]: a coordinate is NaN or infinite.
/// * [`EstimateError::Unlabeled`]: a point without an id (run a matcher first).
/// * [`EstimateError::UnknownLed`]: an id the target does not have.
/// * [`EstimateError::DuplicateLed`]: the same id twice.
/// * [`EstimateError::TooFewPoints`]: fewer than `min_points` remain.
pub fn collect_correspondences(
    observation: &Observation,
    target: &LedTarget,
    min_points: usize,
    out: &mut Vec<Correspondence>,
) -> Result<(), EstimateError> {
    out.clear();
    for (index, p) in observation.points.iter().enumerate() {
        if !(p.uv.x.is_finite() && p.uv.y.is_finite()) {
            return Err(EstimateError::NonFinitePixel { index });
        }
        let id = p.id.ok_or(EstimateError::Unlabeled { index })?;
        let point_in_object =
            *target.point(id).ok_or(EstimateError::UnknownLed { id, target_leds: target.len() })?;
        if out.iter().any(|c| c.id == id) {
            return Err(EstimateError::DuplicateLed { id });
        }
        out.push(Correspondence { id, point_in_object, uv: p.uv });
    }
    if out.len() < min_points {
        return Err(EstimateError::TooFewPoints { required: min_points, actual: out.len() });
    }
    Ok(())
}
