//! Errors of the servo loop.

use pbvs_core::{ControlError, EstimateError, FilterError, PlantError};

/// Why a servo loop stopped before its stop rule.
#[derive(Debug, Clone, thiserror::Error)]
#[non_exhaustive]
pub enum LoopError {
    /// The plant refused a command or could not observe.
    #[error("plant: {0}")]
    Plant(#[from] PlantError),
    /// The controller refused (e.g. near its singularity).
    #[error("controller: {0}")]
    Control(#[from] ControlError),
    /// The filter rejected a measurement.
    #[error("filter: {0}")]
    Filter(#[from] FilterError),
    /// Too many consecutive frames without a usable pose.
    #[error("{consecutive} consecutive frames without a pose; last: {last}")]
    TooManyFailures {
        /// Consecutive failed frames.
        consecutive: usize,
        /// The last estimator error.
        last: EstimateError,
    },
}
