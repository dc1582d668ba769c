//! Latency-aware servoing: with the images' age known the loop is the latency-free loop, exactly;
//! without it the path changes; the robustness sweep's compensated latency axis is flat; the
//! feature EKF degrades under a wrong LED model like the per-frame estimators instead of
//! diverging.

use pbvs_control::{Episode, StopReason};
use pbvs_lab::experiments::robustness::{Axis, Outcome, jobs, run_job};
use pbvs_lab::{EstimatorKind, FilterKind, LatencyConfig, Scenario};

fn run(
    estimator: EstimatorKind,
    filter: FilterKind,
    latency_ms: f64,
    jitter_ms: f64,
    known: bool,
) -> Episode {
    let mut s = Scenario::experiment_1();
    s.iterations = 150;
    (s.estimator.kind, s.filter.kind) = (estimator, filter);
    (s.sensor.latency_ms, s.sensor.jitter_ms, s.sensor.seed) = (latency_ms, jitter_ms, 4);
    if !known {
        s.latency = LatencyConfig::uncompensated();
    }
    s.build().unwrap().run(s.stop_rule())
}

/// The largest difference between two runs' true states `X = (x, y)` over their steps.
fn largest_difference(a: &Episode, b: &Episode) -> f64 {
    a.true_states()
        .zip(b.true_states())
        .map(|(p, q)| (p.x - q.x).amax().max((p.y - q.y).amax()))
        .fold(0.0, f64::max)
}

/// Noise-free, a held twist, a static target: the pose moved from the exposure to the command
/// instant along the commanded twists is the pose at the command instant, so every command, and
/// the whole path, is the latency-free loop's — for per-frame estimators, the feature EKF (which
/// fuses each image at its own stamp between two commands) and the pose filter alike, for a
/// constant latency longer than the period and for a random one.
#[test]
fn with_the_latency_known_the_loop_is_the_latency_free_loop() {
    for (estimator, filter) in [
        (EstimatorKind::Posit, FilterKind::None),
        (EstimatorKind::Lm, FilterKind::CvKalman),
        (EstimatorKind::Ekf, FilterKind::None),
        (EstimatorKind::Ekf, FilterKind::CvKalman),
    ] {
        let free = run(estimator, filter, 0.0, 0.0, true);
        assert!(matches!(free.stop, StopReason::MaxIterations));
        for (latency, jitter) in [(40.0, 0.0), (120.0, 0.0), (60.0, 30.0)] {
            let late = run(estimator, filter, latency, jitter, true);
            let d = largest_difference(&free, &late);
            assert!(d < 1e-7, "{estimator:?}+{filter:?} at {latency} ms (jitter {jitter}): {d:e}");
            // The acted-on estimate is the pose at the command instant, later than the image.
            let step = &late.steps[20];
            assert!(step.command_stamp.0 >= step.stamp.0 + (latency * 1e6) as u64);
            assert_eq!(step.estimate.as_ref().unwrap().stamp, step.command_stamp);
        }
        // The same latency not compensated: the loop acts on old poses and its path is another.
        let blind = run(estimator, filter, 120.0, 0.0, false);
        let d = largest_difference(&free, &blind);
        assert!(d > 1e-3, "{estimator:?}+{filter:?} uncompensated: {d:e}");
    }
}

fn outcomes(axis: Axis, level: f64, estimator: EstimatorKind, filter: FilterKind) -> Vec<Outcome> {
    jobs(20)
        .into_iter()
        .filter(|j| j.axis == axis && j.level == level && j.estimator == estimator && j.filter == filter)
        .filter(|j| j.controller == pbvs_lab::ControllerKind::Nonlinear)
        .map(|j| run_job(&j, 1, 200, None))
        .collect()
}

/// The sweep's latency axis with the latency known: every estimator × filter converges in
/// every run up to 160 ms (0.2 px noise).
#[test]
fn the_compensated_latency_axis_is_flat() {
    for estimator in [EstimatorKind::Posit, EstimatorKind::Lm, EstimatorKind::Ekf] {
        for filter in [FilterKind::None, FilterKind::CvKalman] {
            for level in [120.0, 160.0] {
                let runs = outcomes(Axis::Latency, level, estimator, filter);
                assert_eq!(runs.len(), 20);
                let ok = runs.iter().filter(|o| o.success).count();
                assert_eq!(ok, runs.len(), "{estimator:?}+{filter:?} at {level} ms: {ok} of 20");
            }
        }
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    0.5 * (v[(v.len() - 1) / 2] + v[v.len() / 2])
}

/// A 1 mm error in the LED model (1 % of the target): the EKF's residuals are systematic, several
/// times the pixel noise. Without its model-noise estimate its gate rejected every point and it
/// drifted (0.27 m median final error); with it, and a velocity prior that knows the target is
/// static, the EKF ends where POSIT ends on the same LED errors (the sweep's common random numbers
/// pair the runs): the final error is the model's bias at the goal, whichever estimator sees it.
#[test]
fn the_ekf_degrades_like_the_per_frame_estimators_under_a_wrong_led_model() {
    let final_errors = |e| {
        outcomes(Axis::LedModel, 1.0, e, FilterKind::None)
            .iter()
            .map(|o| o.final_translation_m)
            .collect::<Vec<_>>()
    };
    let (ekf, posit) = (final_errors(EstimatorKind::Ekf), final_errors(EstimatorKind::Posit));
    let excess: Vec<f64> = ekf.iter().zip(&posit).map(|(e, p)| e - p).collect();
    let worst = excess.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let (median_excess, median_posit) = (median(excess), median(posit));
    // Measured: the EKF ends 1.5 mm further than POSIT in the median (its smoothing lags the
    // last of the motion; at 600 iterations the two agree), 6.8 mm at worst, POSIT at 19 mm.
    assert!(
        median_excess <= 0.1 * median_posit,
        "median EKF − POSIT {median_excess} m (POSIT {median_posit} m)"
    );
    assert!(worst < 0.01, "no run ends far from POSIT's: worst {worst} m");
}

/// A plant that gives each image twice (a camera at half the loop's rate).
struct SlowCamera(
    pbvs_plants::SimulatedEyeInHand<rand_chacha::ChaCha8Rng>,
    Option<pbvs_core::Observation>,
    usize,
);

impl pbvs_core::Plant for SlowCamera {
    fn step(&mut self, t: &pbvs_core::Twist, dt: f64) -> Result<pbvs_core::Twist, pbvs_core::PlantError> {
        self.0.step(t, dt)
    }
    fn observe(&mut self) -> Result<pbvs_core::Observation, pbvs_core::PlantError> {
        self.2 += 1;
        if self.2.is_multiple_of(2)
            && let Some(o) = &self.1
        {
            return Ok(o.clone());
        }
        let o = self.0.observe()?;
        self.1 = Some(o.clone());
        Ok(o)
    }
    fn now(&self) -> Option<pbvs_core::Timestamp> {
        self.0.now()
    }
    fn ground_truth(&self) -> Option<pbvs_core::GroundTruth> {
        self.0.ground_truth()
    }
}

/// An estimator that counts its frames.
struct Counting(pbvs_estimators::FeatureEkf, std::rc::Rc<std::cell::Cell<usize>>);

impl pbvs_core::PoseEstimator for Counting {
    fn estimate(
        &mut self,
        o: &pbvs_core::Observation,
    ) -> Result<pbvs_core::PoseEstimate, pbvs_core::EstimateError> {
        self.1.set(self.1.get() + 1);
        self.0.estimate(o)
    }
    fn min_points(&self) -> usize {
        4
    }
    fn apply_camera_motion(&mut self, t: &pbvs_core::Twist, s: pbvs_core::Timestamp, dt: f64) {
        self.0.apply_camera_motion(t, s, dt);
    }
    fn name(&self) -> &str {
        "counting"
    }
}

/// The same image given twice is fused once: the second period moves the first period's
/// estimate on to its command instant, and the noise-free loop still follows the latency-free
/// path of a camera at the loop's rate to within what a held image costs.
#[test]
fn an_image_given_twice_is_fused_once() {
    use rand::SeedableRng as _;
    let s = Scenario::experiment_1();
    let plant = SlowCamera(
        pbvs_plants::SimulatedEyeInHand::new(
            s.intrinsics(),
            s.target_model(),
            s.initial.to_pose(),
            rand_chacha::ChaCha8Rng::seed_from_u64(0),
        ),
        None,
        0,
    );
    let calls = std::rc::Rc::new(std::cell::Cell::new(0));
    let estimator =
        Counting(pbvs_estimators::FeatureEkf::new(s.intrinsics(), s.target_model()), calls.clone());
    let mut lp = pbvs_control::ServoLoop::new(
        plant,
        estimator,
        pbvs_estimators::Passthrough::default(),
        pbvs_control::NonlinearPbvs::new(s.desired.to_pose()),
    );
    let episode = lp.run(pbvs_control::StopRule::iterations(200));
    assert_eq!(calls.get(), 100, "each image estimated once");
    assert_eq!(episode.steps.iter().filter(|s| s.repeated_image).count(), 100);
    assert!(episode.steps.iter().all(|s| s.estimator_error.is_none()));
    let last = episode.final_true_state.unwrap();
    assert!(last.x.norm() < 1e-3, "converges on half the images: {}", last.x.norm());
}
