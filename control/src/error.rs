//! Errors of the servo loop.
//!
//! Each variant's message includes the error it wraps, so `source()` returns `None`: an error
//! chain printed in full (`anyhow`'s `{:#}`) then says each thing once.

use pbvs_core::{ControlError, EstimateError, FilterError, PlantError};

/// Why a servo loop stopped before its stop rule.
#[derive(Debug, Clone, thiserror::Error)]
#[non_exhaustive]
pub enum LoopError {
    /// The plant refused a command or could not observe.
    #[error("plant: {0}")]
    Plant(PlantError),
    /// The controller refused (e.g. near its singularity).
    #[error("controller: {0}")]
    Control(ControlError),
    /// The filter rejected a measurement.
    #[error("filter: {0}")]
    Filter(FilterError),
    /// The loop takes the latency from the images' stamps ([`crate::Latency::FromStamps`]) but
    /// the plant has no clock to compare them with.
    #[error(
        "the plant has no clock, so the images' age cannot be measured from their stamps: configure the latency"
    )]
    NoClock,
    /// Too many consecutive frames without a usable pose.
    #[error("{consecutive} consecutive frames without a pose; last: {last}")]
    TooManyFailures {
        /// Consecutive failed frames.
        consecutive: usize,
        /// The last estimator error.
        last: EstimateError,
    },
}

impl LoopError {
    /// A stable `snake_case` name: the stage, then the wrapped error's kind
    /// (`controller.near_singularity`, `too_many_failures`).
    #[must_use]
    pub fn kind(&self) -> String {
        match self {
            Self::Plant(e) => format!("plant.{}", e.kind()),
            Self::Control(e) => format!("controller.{}", e.kind()),
            Self::Filter(e) => format!("filter.{}", e.kind()),
            Self::NoClock => "no_clock".to_owned(),
            Self::TooManyFailures { .. } => "too_many_failures".to_owned(),
        }
    }
}

impl From<PlantError> for LoopError {
    fn from(e: PlantError) -> Self {
        Self::Plant(e)
    }
}

impl From<ControlError> for LoopError {
    fn from(e: ControlError) -> Self {
        Self::Control(e)
    }
}

impl From<FilterError> for LoopError {
    fn from(e: FilterError) -> Self {
        Self::Filter(e)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::error::Error as _;

    #[test]
    fn messages_say_the_cause_once() {
        let e = LoopError::from(PlantError::NonFiniteCommand);
        assert_eq!(e.to_string(), "plant: commanded twist is not finite");
        assert!(e.source().is_none(), "the cause is in the message; a source would repeat it");
        assert_eq!(e.kind(), "plant.non_finite_command");
    }
}
