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
}
