//! Identical LEDs: the matcher, its ambiguity report, the mirror pose, and the closed loop with
//! an unlabeled sensor.

use pbvs_control::{EpisodeSummary, StopReason};
use pbvs_core::{
    EstimateError, LedTarget, Observation, PinholeIntrinsics, PoseEstimator, Situation,
    nalgebra::{Point3, Vector3},
};
use pbvs_estimators::{LedMatcher, LmPnp, Matched, Posit};
use pbvs_lab::{EstimatorKind, Scenario};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::support::{observe, pose_error, with_noise};

fn k() -> PinholeIntrinsics {
    PinholeIntrinsics::default()
}

/// The observation with ids removed and the points reversed.
fn unlabel(obs: &Observation) -> Observation {
    let mut o = obs.clone();
    o.points.reverse();
    for p in &mut o.points {
        p.id = None;
    }
    o
}

#[test]
fn a_close_prior_recovers_the_labels() {
    let truth = Situation::new(0.02, -0.01, 0.9, 10.0, -20.0, 30.0).to_pose();
    let obs = observe(&k(), &LedTarget::default(), &truth);
    // the prior is 2 cm and 3° off (about 60 px of image shift at 0.9 m)
    let prior =
        pbvs_core::Twist::new(Vector3::new(0.02, 0.0, 0.0), Vector3::new(0.0, 0.05, 0.0)).exp(1.0) * truth;
    let mut matcher = LedMatcher::new(k(), LedTarget::default()).with_prior(prior);
    let mut labelled = Observation::default();
    let report = matcher.assign(&unlabel(&obs), &mut labelled).unwrap();
    let mut sorted = labelled.points.clone();
    sorted.sort_by_key(|p| p.id);
    assert_eq!(sorted, obs.points, "labels recovered");
    assert!(report.used_prior && report.reprojection_rms_px < 1e-6);
    assert!(report.second_cost_px > 5.0 * report.best_cost_px, "{report:?}");
    // the mirror pose is reported, and fits far worse at 0.9 m than the true pose (0 px)
    let mirror = report.mirror.unwrap();
    assert!(mirror.rms_px > 0.05 && mirror.rms_px < 3.0, "mirror {mirror:?}");
    assert!(pose_error(&mirror.c_from_o, &truth).1 > 5f64.to_radians());
}

#[test]
fn the_mirror_pose_fits_within_a_fraction_of_a_pixel_at_1_2_m() {
    // docs/posit.md: the best odd relabelling (the mirror pose) fits within a fraction of a pixel
    // at 1.2 m.
    let truth = Situation::new(0.0, 0.0, 1.2, 15.0, -15.0, -30.0).to_pose();
    let obs = observe(&k(), &LedTarget::default(), &truth);
    let mut matcher = LedMatcher::new(k(), LedTarget::default()).with_prior(truth);
    let report = matcher.assign(&unlabel(&obs), &mut Observation::default()).unwrap();
    let mirror = report.mirror.unwrap().rms_px;
    assert!(mirror < 1.0, "mirror fits to {mirror} px");
    // at 0.5 px noise this is within the noise: the report is what tells the user.
    assert!(mirror > 0.05);
}

#[test]
fn without_a_prior_the_tetrahedron_is_ambiguous() {
    let truth = Situation::new(0.0, 0.0, 0.8, 10.0, 5.0, 0.0).to_pose();
    let obs = observe(&k(), &LedTarget::default(), &truth);
    let mut matcher = LedMatcher::new(k(), LedTarget::default());
    match matcher.assign(&unlabel(&obs), &mut Observation::default()) {
        Err(EstimateError::Ambiguous { best_rms_px, second_rms_px }) => {
            assert!(best_rms_px < 1e-6 && second_rms_px < 1e-6, "symmetric relabellings fit exactly");
        }
        other => panic!("expected Ambiguous, got {other:?}"),
    }
}

#[test]
fn an_asymmetric_target_needs_no_prior() {
    let target = LedTarget::from_points(vec![
        Point3::new(0.0, 0.0, 0.0),
        Point3::new(0.12, 0.0, 0.0),
        Point3::new(0.03, 0.08, 0.0),
        Point3::new(0.05, 0.02, 0.09),
        Point3::new(-0.04, 0.06, 0.03),
    ])
    .centred();
    let truth = Situation::new(0.01, 0.02, 0.7, 10.0, -10.0, 20.0).to_pose();
    let obs = observe(&k(), &target, &truth);
    let mut matched = Matched::new(LedMatcher::new(k(), target.clone()), LmPnp::new(k(), target));
    let e = matched.estimate(&unlabel(&obs)).unwrap();
    let (dt, dr) = pose_error(&e.c_from_o, &truth);
    assert!(dt < 1e-9 && dr < 1e-9);
    assert!(!matched.matcher().last_report().used_prior);
    // the next frame uses the estimate as its prior
    matched.estimate(&unlabel(&obs)).unwrap();
    assert!(matched.matcher().last_report().used_prior);
}

#[test]
fn matcher_errors() {
    let truth = Situation::new(0.0, 0.0, 0.8, 0.0, 0.0, 0.0).to_pose();
    let obs = unlabel(&observe(&k(), &LedTarget::default(), &truth));
    let mut nan = obs.clone();
    nan.points[1].uv.y = f64::NAN;
    let mut m = LedMatcher::new(k(), LedTarget::default()).with_prior(truth);
    assert!(matches!(
        m.assign(&nan, &mut Observation::default()),
        Err(EstimateError::NonFinitePixel { index: 1 })
    ));
    let mut five = obs.clone();
    five.points.push(five.points[0]);
    assert!(matches!(m.assign(&five, &mut Observation::default()), Err(EstimateError::Degenerate { .. })));
    let mut no_prior = LedMatcher::new(k(), LedTarget::default());
    let mut three = obs.clone();
    three.points.truncate(3);
    assert!(matches!(
        no_prior.assign(&three, &mut Observation::default()),
        Err(EstimateError::TooFewPoints { required: 4, actual: 3 })
    ));
    // an estimator given unlabeled points without a matcher says so
    assert!(matches!(
        Posit::new(k(), LedTarget::default()).estimate(&obs),
        Err(EstimateError::Unlabeled { index: 0 })
    ));
}

#[test]
fn noisy_unlabeled_tracking_keeps_the_labels() {
    // The camera approaches the target at 0.2 m/s with a turn; the prior is moved by the command.
    let target = LedTarget::default();
    let u = pbvs_core::Twist::new(Vector3::new(0.01, -0.01, 0.1), Vector3::new(0.05, 0.05, -0.1));
    let mut c_from_o = Situation::new(0.0, 0.0, 1.2, 15.0, -15.0, -30.0).to_pose();
    let mut matched = Matched::new(
        LedMatcher::new(k(), target.clone()).with_prior(c_from_o),
        Posit::new(k(), target.clone()),
    );
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    for frame in 0..50 {
        let obs = with_noise(&observe(&k(), &target, &c_from_o), 0.5, &mut rng);
        let e = matched.estimate(&unlabel(&obs)).unwrap();
        assert!(pose_error(&e.c_from_o, &c_from_o).1 < 3f64.to_radians(), "frame {frame}: labels lost");
        matched.apply_camera_motion(&u, obs.stamp, 0.08);
        c_from_o = u.scaled(-1.0).exp(0.08) * c_from_o;
    }
}

#[test]
fn the_papers_experiments_run_with_identical_leds() {
    for n in [1, 2] {
        for estimator in [EstimatorKind::Posit, EstimatorKind::Lm, EstimatorKind::Ekf] {
            let mut s = Scenario::experiment(n).unwrap();
            s.sensor.unlabeled = true;
            s.sensor.noise_px = 0.3;
            s.estimator.kind = estimator;
            let episode = s.build().unwrap().run(s.stop_rule());
            assert!(
                matches!(episode.stop, StopReason::MaxIterations),
                "exp {n} {estimator:?}: {:?}",
                episode.stop
            );
            let summary = EpisodeSummary::of(&episode);
            assert_eq!(summary.estimator_failures, 0);
            assert!(
                summary.final_translation_error_m.unwrap() < 5e-3,
                "exp {n} {estimator:?}: {}",
                summary.final_translation_error_m.unwrap()
            );
        }
    }
}
