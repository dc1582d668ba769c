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

impl LedPoint {
    /// A point of a known LED at `(u, v)` px.
    #[must_use]
    pub const fn labeled(id: u32, u: f64, v: f64) -> Self {
        Self { id: Some(id), uv: Point2::new(u, v) }
    }

    /// A point of an unknown LED at `(u, v)` px (a matcher assigns it).
    #[must_use]
    pub const fn unlabeled(u: f64, v: f64) -> Self {
        Self { id: None, uv: Point2::new(u, v) }
    }
}

impl From<(u32, Point2<f64>)> for LedPoint {
    fn from((id, uv): (u32, Point2<f64>)) -> Self {
        Self { id: Some(id), uv }
    }
}

impl From<(u32, [f64; 2])> for LedPoint {
    fn from((id, [u, v]): (u32, [f64; 2])) -> Self {
        Self::labeled(id, u, v)
    }
}

/// A slice's element: `&(id, [u, v])`, `&LedPoint`, … (anything `Copy` that converts).
impl<T: Copy + Into<LedPoint>> From<&T> for LedPoint {
    fn from(point: &T) -> Self {
        (*point).into()
    }
}

impl From<Point2<f64>> for LedPoint {
    fn from(uv: Point2<f64>) -> Self {
        Self { id: None, uv }
    }
}

/// The LEDs visible in one image.
///
/// ```
/// use pbvs_core::{Observation, Timestamp};
/// // LED id and pixel (u, v), from any tracker: a slice, a Vec, an iterator.
/// let points = [(0, [412.0, 301.5]), (1, [455.2, 299.8]), (2, [433.9, 262.4]), (3, [431.1, 287.0])];
/// let observation = Observation::new(Timestamp(40_000_000), points);
/// assert_eq!(observation.points.len(), 4);
/// assert_eq!(observation.points[2].id, Some(2));
/// let first_three = Observation::new(Timestamp(40_000_000), &points[..3]);
/// assert_eq!(first_three.points.len(), 3);
/// ```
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

impl Observation {
    /// An image at `stamp` with these points: anything that converts into a [`LedPoint`]
    /// (`(id, [u, v])`, `(id, Point2)`, an unlabeled `Point2`, a `LedPoint`), no ground truth.
    #[must_use]
    pub fn new<P: Into<LedPoint>>(stamp: Timestamp, points: impl IntoIterator<Item = P>) -> Self {
        Self { stamp, points: points.into_iter().map(Into::into).collect(), ground_truth_c_from_o: None }
    }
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
/// caller owns the buffer so that estimators allocate nothing per frame). The cost is linear in
/// the number of points (a repeated id is found with a bit set over the target's ids).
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
    out: &mut Correspondences,
) -> Result<(), EstimateError> {
    out.collect(observation, target, min_points)
}

/// A reusable buffer of correspondences and the bit set that detects repeated ids.
#[derive(Clone, Debug, Default)]
pub struct Correspondences {
    list: Vec<Correspondence>,
    seen: Vec<u64>,
}

impl Correspondences {
    /// An empty buffer.
    #[must_use]
    pub fn new() -> Self {
        Self::default()
    }

    /// The pairs collected by the last call, in the observation's order.
    #[must_use]
    pub fn as_slice(&self) -> &[Correspondence] {
        &self.list
    }

    /// Number of pairs.
    #[must_use]
    pub fn len(&self) -> usize {
        self.list.len()
    }

    /// Whether there is none.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.list.is_empty()
    }

    /// Replaces the contents with the pairs of `observation` (see [`collect_correspondences`]).
    ///
    /// # Errors
    /// As [`collect_correspondences`].
    pub fn collect(
        &mut self,
        observation: &Observation,
        target: &LedTarget,
        min_points: usize,
    ) -> Result<(), EstimateError> {
        self.clear_seen();
        self.list.clear();
        let words = target.len().div_ceil(64);
        if self.seen.len() < words {
            self.seen.resize(words, 0);
        }
        for (index, p) in observation.points.iter().enumerate() {
            if !(p.uv.x.is_finite() && p.uv.y.is_finite()) {
                return Err(EstimateError::NonFinitePixel { index });
            }
            let id = p.id.ok_or(EstimateError::Unlabeled { index })?;
            let point_in_object =
                *target.point(id).ok_or(EstimateError::UnknownLed { id, target_leds: target.len() })?;
            let (word, bit) = (id as usize / 64, 1u64 << (id % 64));
            if self.seen[word] & bit != 0 {
                return Err(EstimateError::DuplicateLed { id });
            }
            self.seen[word] |= bit;
            self.list.push(Correspondence { id, point_in_object, uv: p.uv });
        }
        if self.list.len() < min_points {
            return Err(EstimateError::TooFewPoints { required: min_points, actual: self.list.len() });
        }
        Ok(())
    }

    /// Clears the bits set by the last collection (only those: linear in the points, not in the
    /// target).
    fn clear_seen(&mut self) {
        for c in &self.list {
            if let Some(w) = self.seen.get_mut(c.id as usize / 64) {
                *w = 0;
            }
        }
    }
}

impl std::ops::Deref for Correspondences {
    type Target = [Correspondence];
    fn deref(&self) -> &[Correspondence] {
        &self.list
    }
}

impl<'a> IntoIterator for &'a Correspondences {
    type Item = &'a Correspondence;
    type IntoIter = std::slice::Iter<'a, Correspondence>;
    fn into_iter(self) -> Self::IntoIter {
        self.list.iter()
    }
}
