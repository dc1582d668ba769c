//! The paper's experiments, end to end (Scenario → ServoLoop → EpisodeSummary).

use pbvs_control::{Episode, EpisodeSummary, LoopError, StopReason};
use pbvs_core::{EstimateError, nalgebra::Vector3};
use pbvs_lab::{ControllerKind, EstimatorKind, Scenario, generate::Occluding, parts};
use pbvs_plants::TwistHold;

fn run(scenario: &Scenario) -> Episode {
    scenario.build().unwrap().run(scenario.stop_rule())
}

fn experiment(n: u8, estimator: EstimatorKind, iterations: usize) -> Scenario {
    let mut s = Scenario::experiment(n).unwrap();
    s.estimator.kind = estimator;
    s.iterations = iterations;
    s
}

fn round3(v: f64) -> f64 {
    (v * 1e3).round() / 1e3
}

#[test]
fn experiment_1_reproduces_the_papers_initial_state() {
    let episode = run(&experiment(1, EstimatorKind::Posit, 1));
    let s = EpisodeSummary::of(&episode);
    let (x, y) = (s.x0_measured.unwrap(), s.y0_measured.unwrap());
    assert_eq!([round3(x.x), round3(x.z)], [0.173, 0.733]);
    assert!([0.049, 0.050].contains(&round3(x.y)), "x(0).y = {}", x.y);
    assert_eq!([round3(y.x), round3(y.z)], [-0.175, 0.454]);
    assert!([0.302, 0.303].contains(&round3(y.y)), "y(0).y = {}", y.y);
}

#[test]
fn experiment_2_is_within_a_hundredth_of_the_papers_sensor_readings() {
    let episode = run(&experiment(2, EstimatorKind::Posit, 1));
    let s = EpisodeSummary::of(&episode);
    let paper_x = Vector3::new(-0.313, -0.305, -0.619);
    let paper_y = Vector3::new(0.178, -0.306, -0.453);
    assert!((s.x0_measured.unwrap() - paper_x).amax() < 0.01, "{}", s.x0_measured.unwrap());
    assert!((s.y0_measured.unwrap() - paper_y).amax() < 0.01, "{}", s.y0_measured.unwrap());
}

fn translation_ratios(episode: &Episode) -> Vec<f64> {
    let norms: Vec<f64> = episode.true_states().map(|s| s.x.norm()).collect();
    norms.windows(2).map(|w| w[1] / w[0]).collect()
}

#[test]
fn ideal_sensor_decays_by_exactly_one_minus_kt_when_v_is_held_in_the_base_frame() {
    let mut scenario = experiment(1, EstimatorKind::Truth, 300);
    scenario.robot.twist_hold = TwistHold::BaseFrame;
    let episode = run(&scenario);
    for (k, r) in translation_ratios(&episode).iter().enumerate() {
        assert!((r - 0.96).abs() < 1e-9, "step {k}: ratio {r}");
    }
    let s = EpisodeSummary::of(&episode);
    assert!(s.max_path_deviation_m.unwrap() < 1e-9, "{}", s.max_path_deviation_m.unwrap());
}

#[test]
fn ideal_sensor_with_the_twist_held_in_the_camera_frame() {
    // The default plant holds the twist in the turning camera frame (exact SE(3) exponential):
    // the displacement over a period is R·J(ΩT)·V·T instead of R·V·T, which shortens it by a
    // second-order term ~ KT·(‖Ω‖T)²/6 (2.5e-6 here) and bends the path by ~1.7 mm.
    let episode = run(&experiment(1, EstimatorKind::Truth, 300));
    let ratios = translation_ratios(&episode);
    let worst = ratios.iter().map(|r| (r - 0.96).abs()).fold(0.0, f64::max);
    assert!(worst < 5e-6, "worst |ratio − 0.96| = {worst:e}");
    let s = EpisodeSummary::of(&episode);
    assert_eq!(s.iterations_to_10_percent, Some(57));
    assert!((111..=115).contains(&s.iterations_to_1_percent.unwrap()), "{:?}", s.iterations_to_1_percent);
    assert!(s.max_path_deviation_m.unwrap() < 2e-3, "{} m", s.max_path_deviation_m.unwrap());
    assert!(
        s.max_path_deviation_m.unwrap() > 1e-3,
        "the hold effect is real: {} m",
        s.max_path_deviation_m.unwrap()
    );
}

#[test]
fn posit_on_noise_free_pixels_converges_to_the_goal() {
    for n in [1, 2] {
        let episode = run(&experiment(n, EstimatorKind::Posit, 400));
        let s = EpisodeSummary::of(&episode);
        assert!(matches!(episode.stop, StopReason::MaxIterations));
        assert_eq!(s.estimator_failures, 0);
        assert!(
            s.final_translation_error_m.unwrap() < 1e-6,
            "exp {n}: {} m",
            s.final_translation_error_m.unwrap()
        );
        assert!(
            s.final_rotation_error_rad.unwrap() < 1e-6,
            "exp {n}: {} rad",
            s.final_rotation_error_rad.unwrap()
        );
    }
}

#[test]
fn every_controller_converges_on_both_experiments() {
    for n in [1, 2] {
        for kind in [ControllerKind::Nonlinear, ControllerKind::ThetaU, ControllerKind::Pd] {
            let mut scenario = experiment(n, EstimatorKind::Posit, 500);
            scenario.controller.kind = kind;
            let s = EpisodeSummary::of(&run(&scenario));
            assert!(
                s.final_translation_error_m.unwrap() < 1e-5,
                "exp {n} {kind:?}: {}",
                s.final_translation_error_m.unwrap()
            );
            assert!(
                s.final_rotation_error_rad.unwrap() < 1e-5,
                "exp {n} {kind:?}: {}",
                s.final_rotation_error_rad.unwrap()
            );
            // Both PBVS laws move the camera on a straight line (up to the hold effect).
            if kind != ControllerKind::Pd {
                assert!(
                    s.max_path_deviation_m.unwrap() < 5e-3,
                    "exp {n} {kind:?}: {}",
                    s.max_path_deviation_m.unwrap()
                );
            }
        }
    }
}

#[test]
fn noisy_posit_loop_converges_and_is_reproducible() {
    // 0.5 px noise: at the 1.2 m goal POSIT's depth noise is σ_Z ≈ Z²σ/(f a) = 9 mm per frame;
    // the loop (KT = 0.04) averages it down. Fixed seed, so the numbers are exact repeats.
    let mut scenario = experiment(1, EstimatorKind::Posit, 300);
    scenario.sensor.noise_px = 0.5;
    scenario.sensor.seed = 42;
    let a = EpisodeSummary::of(&run(&scenario));
    let b = EpisodeSummary::of(&run(&scenario));
    assert_eq!(a, b);
    assert_eq!(a.estimator_failures, 0);
    assert!(a.final_translation_error_m.unwrap() < 0.01, "{}", a.final_translation_error_m.unwrap());
    assert!(
        a.final_rotation_error_rad.unwrap() < 1f64.to_radians(),
        "{}",
        a.final_rotation_error_rad.unwrap()
    );
    scenario.sensor.seed = 43;
    assert_ne!(
        EpisodeSummary::of(&run(&scenario)).final_translation_error_m.unwrap(),
        a.final_translation_error_m.unwrap()
    );
}

#[test]
fn losing_the_target_stops_the_robot_and_then_the_episode() {
    // The LEDs are hidden from frame 20 on: the estimator fails, the robot gets the zero twist,
    // and after 10 failed frames the run aborts, keeping every step.
    let scenario = experiment(1, EstimatorKind::Posit, 300);
    let plant = Occluding::new(parts::plant(&scenario).unwrap(), vec![(20, 300, 0)]);
    let episode = scenario.build_with_plant(Box::new(plant)).run(scenario.stop_rule());
    match &episode.stop {
        StopReason::Aborted(LoopError::TooManyFailures { consecutive: 10, last }) => {
            assert!(matches!(last, EstimateError::TooFewPoints { .. }), "{last:?}")
        }
        other => panic!("expected TooManyFailures, got {other:?}"),
    }
    let failed: Vec<_> = episode.steps.iter().rev().take(10).collect();
    assert!(failed.iter().all(|s| s.estimator_error.is_some() && s.twist.linear.norm() == 0.0));
    assert_eq!(episode.steps.len(), 30);
}
