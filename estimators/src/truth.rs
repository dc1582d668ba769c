//! The ground-truth "estimator", for ideal-sensor runs.

use pbvs_core::{EstimateError, Observation, PoseEstimate, PoseEstimator};

/// Returns the true ᶜTₒ that a simulated observation (or a log with ground truth) carries.
///
/// It ignores the LED points, so it measures the controller and the plant alone.
#[derive(Clone, Copy, Debug, Default)]
pub struct TruthEstimator;

impl PoseEstimator for TruthEstimator {
    /// # Errors
    /// [`EstimateError::NoGroundTruth`] when the observation has none.
    fn estimate(&mut self, observation: &Observation) -> Result<PoseEstimate, EstimateError> {
        observation
            .ground_truth_c_from_o
            .map(|c_from_o| PoseEstimate::from_pose(observation.stamp, c_from_o))
            .ok_or(EstimateError::NoGroundTruth)
    }

    fn min_points(&self) -> usize {
        0
    }

    fn name(&self) -> &str {
        "truth"
    }
}
