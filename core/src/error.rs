//! The errors named by the four traits.

use crate::{PoseEstimate, Timestamp};

/// Why a pose estimator produced no pose.
#[derive(Debug, Clone, thiserror::Error)]
#[non_exhaustive]
pub enum EstimateError {
    /// Fewer usable points than the method needs.
    #[error("need at least {required} LED points, got {actual}")]
    TooFewPoints {
        /// Minimum number of points.
        required: usize,
        /// Points available.
        actual: usize,
    },
    /// A pixel coordinate is NaN or infinite.
    #[error("image point {index}: pixel coordinate is not finite")]
    NonFinitePixel {
        /// Index of the offending point in the observation.
        index: usize,
    },
    /// A point has no LED id: the sensor emits identical LEDs and no matcher labelled them.
    #[error("image point {index} has no LED id (unlabeled LEDs need a matcher)")]
    Unlabeled {
        /// Index of the point in the observation.
        index: usize,
    },
    /// The LED assignment is ambiguous: two assignments giving different poses fit equally well.
    #[error("ambiguous LED assignment: best {best_rms_px:.3} px, next distinct pose {second_rms_px:.3} px")]
    Ambiguous {
        /// Reprojection RMS of the best assignment (px).
        best_rms_px: f64,
        /// Reprojection RMS of the best assignment with a different pose (px).
        second_rms_px: f64,
    },
    /// An LED id the target model does not have.
    #[error("LED {id} is not in the target model ({target_leds} LEDs)")]
    UnknownLed {
        /// Offending id.
        id: u32,
        /// LEDs in the model.
        target_leds: usize,
    },
    /// The same LED id appears twice in one observation.
    #[error("LED {id} appears twice in one observation")]
    DuplicateLed {
        /// Offending id.
        id: u32,
    },
    /// The model or image points do not determine a pose with this method.
    #[error("degenerate configuration: {reason} (condition number {condition:.3e})")]
    Degenerate {
        /// What is degenerate.
        reason: &'static str,
        /// The condition number that tripped the test (∞ when singular).
        condition: f64,
    },
    /// The solution puts a model point at or behind the camera plane.
    #[error("LED {id} would be behind the camera (depth {depth_m:.4} m)")]
    PointBehindCamera {
        /// Offending LED.
        id: u32,
        /// Its depth in the estimated pose (m).
        depth_m: f64,
    },
    /// The iteration did not converge; `best` is the best pose seen.
    #[error("no convergence after {iterations} iterations (rms {rms_px:.3} px)")]
    NotConverged {
        /// Iterations run.
        iterations: u32,
        /// Reprojection RMS of `best` (px).
        rms_px: f64,
        /// The best estimate reached.
        best: Box<PoseEstimate>,
    },
    /// A tracking estimator's uncertainty grew past its limit (too long without enough points);
    /// it has reset and re-initialises on the next usable frame.
    #[error("track lost: position uncertainty {position_std_m:.3} m")]
    TrackLost {
        /// `√tr Σ_t` when the track was dropped (m).
        position_std_m: f64,
    },
    /// The `truth` estimator was given an observation without ground truth.
    #[error(
        "the observation carries no ground truth (the truth estimator needs a simulator or a log with ground truth)"
    )]
    NoGroundTruth,
}

impl EstimateError {
    /// A stable `snake_case` name of the variant, for tables, CSV and JSON.
    #[must_use]
    pub fn kind(&self) -> &'static str {
        match self {
            Self::TooFewPoints { .. } => "too_few_points",
            Self::NonFinitePixel { .. } => "non_finite_pixel",
            Self::Unlabeled { .. } => "unlabeled",
            Self::Ambiguous { .. } => "ambiguous",
            Self::UnknownLed { .. } => "unknown_led",
            Self::DuplicateLed { .. } => "duplicate_led",
            Self::Degenerate { .. } => "degenerate",
            Self::PointBehindCamera { .. } => "point_behind_camera",
            Self::NotConverged { .. } => "not_converged",
            Self::TrackLost { .. } => "track_lost",
            Self::NoGroundTruth => "no_ground_truth",
        }
    }
}

/// Why a pose filter rejected a measurement.
#[derive(Debug, Clone, thiserror::Error)]
#[non_exhaustive]
pub enum FilterError {
    /// A measurement older than the filter's state.
    #[error("measurement at {stamp:?} is older than the filter state at {state:?}")]
    OutOfOrder {
        /// Measurement time.
        stamp: Timestamp,
        /// Filter time.
        state: Timestamp,
    },
    /// The measurement contains NaN or infinity.
    #[error("measurement is not finite")]
    NonFinite,
}

impl FilterError {
    /// A stable `snake_case` name of the variant, for tables, CSV and JSON.
    #[must_use]
    pub fn kind(&self) -> &'static str {
        match self {
            Self::OutOfOrder { .. } => "out_of_order",
            Self::NonFinite => "non_finite",
        }
    }
}

/// Why a controller produced no command.
#[derive(Debug, Clone, thiserror::Error)]
#[non_exhaustive]
pub enum ControlError {
    /// The rotation error is too close to the law's singularity (θ = π/2, or the half-turn θ = π).
    #[error(
        "rotation error {theta_deg:.2}° is beyond the controller's limit {limit_deg:.2}° (the law U = −B⁻¹KX is singular at 90°)",
        theta_deg = theta_rad.to_degrees(),
        limit_deg = limit_rad.to_degrees()
    )]
    NearSingularity {
        /// Current rotation error θ (rad).
        theta_rad: f64,
        /// The configured limit (rad).
        limit_rad: f64,
    },
    /// The pose or the time step contains NaN or infinity, or `dt ≤ 0`.
    #[error("controller input is not finite or dt is not positive")]
    InvalidInput,
    /// The law's twist overflowed or is not finite (a gain or an error far outside the law's
    /// range): no command is sent rather than a wrong one.
    #[error(
        "the commanded twist is not finite (|v| = {linear_m_per_s:e} m/s, |ω| = {angular_rad_per_s:e} rad/s)"
    )]
    NonFiniteCommand {
        /// `‖v‖` as computed (m/s).
        linear_m_per_s: f64,
        /// `‖ω‖` as computed (rad/s).
        angular_rad_per_s: f64,
    },
}

impl ControlError {
    /// A stable `snake_case` name of the variant, for tables, CSV and JSON.
    #[must_use]
    pub fn kind(&self) -> &'static str {
        match self {
            Self::NearSingularity { .. } => "near_singularity",
            Self::InvalidInput => "invalid_input",
            Self::NonFiniteCommand { .. } => "non_finite_command",
        }
    }
}

/// Why the plant could not act.
#[derive(Debug, Clone, thiserror::Error)]
#[non_exhaustive]
pub enum PlantError {
    /// The commanded twist has a NaN or infinite component.
    #[error("commanded twist is not finite")]
    NonFiniteCommand,
    /// The sampling period is not a positive finite number.
    #[error("sampling period {dt_secs} s is not positive and finite")]
    InvalidPeriod {
        /// The rejected period.
        dt_secs: f64,
    },
    /// The plant's nanosecond clock would overflow.
    #[error("the plant's clock at {time_ns} ns cannot advance further")]
    ClockOverflow {
        /// The clock (ns).
        time_ns: u64,
    },
    /// The camera's sensor or detector could not produce an observation.
    #[error("the sensor failed: {message}")]
    Sensor {
        /// Why, from the sensor.
        message: String,
    },
}

impl PlantError {
    /// A stable `snake_case` name of the variant, for tables, CSV and JSON.
    #[must_use]
    pub fn kind(&self) -> &'static str {
        match self {
            Self::NonFiniteCommand => "non_finite_command",
            Self::InvalidPeriod { .. } => "invalid_period",
            Self::ClockOverflow { .. } => "clock_overflow",
            Self::Sensor { .. } => "sensor",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Pose, Timestamp};

    #[test]
    fn kinds_are_distinct_snake_case() {
        let best = Box::new(PoseEstimate::from_pose(Timestamp(0), Pose::identity()));
        let all = [
            EstimateError::TooFewPoints { required: 4, actual: 3 },
            EstimateError::NonFinitePixel { index: 0 },
            EstimateError::Unlabeled { index: 0 },
            EstimateError::Ambiguous { best_rms_px: 0.0, second_rms_px: 0.0 },
            EstimateError::UnknownLed { id: 9, target_leds: 4 },
            EstimateError::DuplicateLed { id: 1 },
            EstimateError::Degenerate { reason: "x", condition: 1.0 },
            EstimateError::PointBehindCamera { id: 0, depth_m: -1.0 },
            EstimateError::NotConverged { iterations: 1, rms_px: 0.0, best },
            EstimateError::TrackLost { position_std_m: 1.0 },
            EstimateError::NoGroundTruth,
        ];
        let kinds: std::collections::BTreeSet<&str> = all.iter().map(EstimateError::kind).collect();
        assert_eq!(kinds.len(), all.len());
        assert!(kinds.iter().all(|k| k.chars().all(|c| c.is_ascii_lowercase() || c == '_')));
    }
}
