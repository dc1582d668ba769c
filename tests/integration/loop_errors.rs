//! Errors from the plant and the filter stop the loop with a typed error, keeping every step.

use pbvs_control::{Latency, LoopError, NonlinearPbvs, ServoLoop, StopReason, StopRule};
use pbvs_core::{
    FilterError, GroundTruth, LedTarget, Observation, PinholeIntrinsics, Plant, PlantError, PoseEstimate,
    PoseFilter, Situation, Timestamp, Twist,
};
use pbvs_estimators::{Passthrough, TruthEstimator};
use pbvs_plants::SimulatedEyeInHand;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn sim() -> SimulatedEyeInHand<ChaCha8Rng> {
    SimulatedEyeInHand::new(
        PinholeIntrinsics::default(),
        LedTarget::default(),
        Situation::new(0.0, 0.0, 0.5, 0.0, 0.0, 0.0).to_pose(),
        ChaCha8Rng::seed_from_u64(0),
    )
}

/// A plant whose robot faults after `ok_steps` commands.
struct FaultyRobot {
    inner: SimulatedEyeInHand<ChaCha8Rng>,
    ok_steps: usize,
}

impl Plant for FaultyRobot {
    fn step(&mut self, twist: &Twist, dt_secs: f64) -> Result<Twist, PlantError> {
        if self.ok_steps == 0 {
            return Err(PlantError::NonFiniteCommand);
        }
        self.ok_steps -= 1;
        self.inner.step(twist, dt_secs)
    }
    fn observe(&mut self) -> Result<Observation, PlantError> {
        self.inner.observe()
    }
    fn ground_truth(&self) -> Option<GroundTruth> {
        self.inner.ground_truth()
    }
    fn now(&self) -> Option<Timestamp> {
        self.inner.now()
    }
}

/// A filter that rejects its third measurement.
struct PickyFilter(usize);

impl PoseFilter for PickyFilter {
    fn update(&mut self, m: &PoseEstimate) -> Result<PoseEstimate, FilterError> {
        self.0 += 1;
        if self.0 == 3 { Err(FilterError::NonFinite) } else { Ok(m.clone()) }
    }
    fn predict(&mut self, _: Timestamp) -> Option<PoseEstimate> {
        None
    }
    fn reset(&mut self) {}
    fn name(&self) -> &str {
        "picky"
    }
}

fn law() -> NonlinearPbvs {
    NonlinearPbvs::new(Situation::new(0.0, 0.0, 1.2, 15.0, -15.0, -30.0).to_pose())
}

#[test]
fn a_plant_fault_aborts_with_its_error() {
    let plant = FaultyRobot { inner: sim(), ok_steps: 5 };
    let episode =
        ServoLoop::new(plant, TruthEstimator, Passthrough::default(), law()).run(StopRule::iterations(50));
    assert!(matches!(episode.stop, StopReason::Aborted(LoopError::Plant(PlantError::NonFiniteCommand))));
    assert_eq!(episode.steps.len(), 5);
}

#[test]
fn a_filter_rejection_aborts_with_its_error() {
    let episode = ServoLoop::new(sim(), TruthEstimator, PickyFilter(0), law()).run(StopRule::iterations(50));
    assert!(matches!(episode.stop, StopReason::Aborted(LoopError::Filter(FilterError::NonFinite))));
    assert_eq!(episode.steps.len(), 2);
}

#[test]
fn the_stop_rule_ends_a_converged_run_early() {
    let rule = StopRule::iterations(1000).until_converged(Some(1e-3), Some(1e-3));
    let episode = ServoLoop::new(sim(), TruthEstimator, Passthrough::default(), law()).run(rule);
    assert!(matches!(episode.stop, StopReason::Converged));
    let last = episode.steps.last().unwrap().control.unwrap();
    assert!(last.translation_error_m < 1e-3 && last.rotation_error_rad < 1e-3);
    let before = episode.steps[episode.steps.len() - 2].control.unwrap();
    assert!(before.translation_error_m >= 1e-3 || before.rotation_error_rad >= 1e-3);
}

/// A plant that steps and observes but has no ground truth: a real robot and camera (with a
/// clock, unless `clock` is false).
struct RealRobot(SimulatedEyeInHand<ChaCha8Rng>, bool);

impl Plant for RealRobot {
    fn step(&mut self, twist: &Twist, dt_secs: f64) -> Result<Twist, PlantError> {
        self.0.step(twist, dt_secs)
    }
    fn observe(&mut self) -> Result<Observation, PlantError> {
        let mut o = self.0.observe()?;
        o.ground_truth_c_from_o = None;
        Ok(o)
    }
    fn now(&self) -> Option<Timestamp> {
        if self.1 { self.0.now() } else { None }
    }
}

/// Without a clock the images' age cannot be measured: the loop refuses at once, unless the
/// latency is configured.
#[test]
fn a_plant_without_a_clock_needs_a_configured_latency() {
    let posit = || pbvs_estimators::Posit::new(PinholeIntrinsics::default(), LedTarget::default());
    let episode = ServoLoop::new(RealRobot(sim(), false), posit(), Passthrough::default(), law())
        .run(StopRule::iterations(5));
    assert!(matches!(episode.stop, StopReason::Aborted(LoopError::NoClock)), "{:?}", episode.stop);
    assert!(episode.steps.is_empty());
    let episode = ServoLoop::new(RealRobot(sim(), false), posit(), Passthrough::default(), law())
        .latency(Latency::Assumed { latency_s: 0.0 })
        .run(StopRule::iterations(5));
    assert!(matches!(episode.stop, StopReason::MaxIterations));
    assert!(
        episode.steps.iter().all(|s| s.command_stamp == s.stamp),
        "a current image: fused at the command instant"
    );
}

#[test]
fn a_plant_without_ground_truth_runs_and_records_none() {
    let episode = ServoLoop::new(
        RealRobot(sim(), true),
        pbvs_estimators::Posit::new(PinholeIntrinsics::default(), LedTarget::default()),
        Passthrough::default(),
        law(),
    )
    .run(StopRule::iterations(150));
    assert!(matches!(episode.stop, StopReason::MaxIterations));
    assert!(episode.steps.iter().all(|s| s.true_state.is_none() && s.estimated_state.is_some()));
    assert!(episode.final_true_state.is_none() && episode.true_states().next().is_none());
    let summary = pbvs_control::EpisodeSummary::of(&episode);
    assert!(summary.x0_true.is_none() && summary.final_translation_error_m.is_none());
    assert!(summary.iterations_to_1_percent.is_none() && summary.max_path_deviation_m.is_none());
    assert_eq!((summary.iterations, summary.estimator_failures), (150, 0));
    // It servoes all the same: the estimated error has come down from 0.76 m.
    let last = episode.steps.last().unwrap().control.unwrap();
    assert!(last.translation_error_m < 0.01, "{}", last.translation_error_m);
}
