//! POSIT and the truth estimator: exactness and every error path.

use pbvs_core::{
    EstimateError, LedPoint, LedTarget, Observation, PinholeIntrinsics, PoseEstimator, Situation,
    nalgebra::{Point2, Point3},
};
use pbvs_estimators::{Posit, TruthEstimator};
use proptest::prelude::*;

use crate::support::{arb_c_from_o, observe, pose_error};

fn posit() -> Posit {
    Posit::new(PinholeIntrinsics::default(), LedTarget::default())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn posit_recovers_random_poses_exactly(c_from_o in arb_c_from_o()) {
        let k = PinholeIntrinsics::default();
        let obs = observe(&k, &LedTarget::default(), &c_from_o);
        let est = posit().estimate(&obs).unwrap();
        let (dt, dr) = pose_error(&est.c_from_o, &c_from_o);
        prop_assert!(dt <= 1e-9 && dr <= 1e-9, "translation {dt:e} m, rotation {dr:e} rad");
        prop_assert!(est.reprojection_rms_px < 1e-6);
    }

    /// The order of the points is not information (`Observation` says so): on noisy pixels,
    /// every one of the 24 orders of the four LEDs gives the same pose to 1e-9. (With the first
    /// point as DeMenthon's reference, 3,2,1,0 against 0,1,2,3 moved the translation by 0.4 mm
    /// median at 0.5 px.)
    #[test]
    fn posit_is_independent_of_point_order(c_from_o in arb_c_from_o(), seed in 0u64..1_000_000) {
        use rand::SeedableRng;
        let k = PinholeIntrinsics::default();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let obs = pbvs_core::testing::with_noise(&observe(&k, &LedTarget::default(), &c_from_o), 0.5, &mut rng);
        let reference = posit().estimate(&obs).unwrap();
        for order in permutations(4) {
            let mut shuffled = obs.clone();
            shuffled.points = order.iter().map(|&i| obs.points[i]).collect();
            let est = posit().estimate(&shuffled).unwrap();
            let (dt, dr) = pose_error(&est.c_from_o, &reference.c_from_o);
            prop_assert!(dt <= 1e-9 && dr <= 1e-9, "order {order:?}: {dt:e} m, {dr:e} rad");
            prop_assert_eq!(est.iterations, reference.iterations);
        }
    }
}

/// Every permutation of `0..n`.
fn permutations(n: usize) -> Vec<Vec<usize>> {
    if n == 0 {
        return vec![Vec::new()];
    }
    let mut out = Vec::new();
    for p in permutations(n - 1) {
        for i in 0..=p.len() {
            let mut q = p.clone();
            q.insert(i, n - 1);
            out.push(q);
        }
    }
    out
}

#[test]
fn posit_cost_is_linear_in_the_number_of_leds() {
    // A complexity guard, not a speed target: a million LEDs. With the quadratic duplicate-id
    // scan it took 7.8 s at 100,000 LEDs (so ~13 min here); linear, it takes about a second.
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let n = 1_000_000;
    let points: Vec<Point3<f64>> = (0..n)
        .map(|_| {
            Point3::new(
                rng.random_range(-0.15..0.15),
                rng.random_range(-0.15..0.15),
                rng.random_range(-0.15..0.15),
            )
        })
        .collect();
    let target = LedTarget::from_points(points).centred();
    let c_from_o = Situation::new(0.01, -0.02, 1.0, 10.0, -5.0, 20.0).to_pose();
    let k = PinholeIntrinsics::new(800.0, 800.0, 384.0, 288.0);
    let obs = observe(&k, &target, &c_from_o);
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let est = Posit::new(k, target).estimate(&obs);
        let _ = tx.send(est);
    });
    let est = rx.recv_timeout(std::time::Duration::from_secs(120)).expect("POSIT on 1e6 LEDs finishes");
    let (dt, dr) = pose_error(&est.unwrap().c_from_o, &c_from_o);
    assert!(dt < 1e-9 && dr < 1e-9, "{dt:e} {dr:e}");
}

fn papers_near_observation() -> Observation {
    let c_from_o = Situation::new(0.02, -0.01, 0.5, 10.0, -5.0, 20.0).to_pose();
    observe(&PinholeIntrinsics::default(), &LedTarget::default(), &c_from_o)
}

#[test]
fn too_few_points() {
    let mut obs = papers_near_observation();
    obs.points.truncate(3);
    assert!(matches!(posit().estimate(&obs), Err(EstimateError::TooFewPoints { required: 4, actual: 3 })));
    obs.points.clear();
    assert!(matches!(posit().estimate(&obs), Err(EstimateError::TooFewPoints { required: 4, actual: 0 })));
}

#[test]
fn nan_and_infinite_pixels() {
    for bad in [f64::NAN, f64::INFINITY] {
        let mut obs = papers_near_observation();
        obs.points[2].uv.y = bad;
        assert!(matches!(posit().estimate(&obs), Err(EstimateError::NonFinitePixel { index: 2 })));
    }
}

#[test]
fn unknown_and_duplicate_ids() {
    let mut obs = papers_near_observation();
    obs.points[1].id = Some(9);
    assert!(matches!(posit().estimate(&obs), Err(EstimateError::UnknownLed { id: 9, target_leds: 4 })));
    let mut obs = papers_near_observation();
    obs.points[3].id = Some(0);
    assert!(matches!(posit().estimate(&obs), Err(EstimateError::DuplicateLed { id: 0 })));
}

#[test]
fn coplanar_target_is_degenerate() {
    // A tetrahedron flattened into its base plane.
    let mut points = LedTarget::tetrahedron(0.1).points_in_object().to_vec();
    points[3].z = points[0].z;
    let flat = LedTarget::from_points(points);
    let c_from_o = Situation::new(0.0, 0.0, 0.8, 20.0, 10.0, 0.0).to_pose();
    let obs = observe(&PinholeIntrinsics::default(), &flat, &c_from_o);
    let mut posit = Posit::new(PinholeIntrinsics::default(), flat);
    match posit.estimate(&obs) {
        Err(EstimateError::Degenerate { condition, .. }) => assert!(condition > 100.0),
        other => panic!("expected Degenerate, got {other:?}"),
    }
}

#[test]
fn nearly_coplanar_target_is_degenerate_above_the_threshold() {
    let mut points = LedTarget::tetrahedron(0.1).points_in_object().to_vec();
    points[3].z = points[0].z + 5e-4; // a 0.5 mm apex on a 0.1 m base: condition ≈ 300
    let target = LedTarget::from_points(points);
    let obs = observe(
        &PinholeIntrinsics::default(),
        &target,
        &Situation::new(0.0, 0.0, 0.8, 20.0, 10.0, 0.0).to_pose(),
    );
    assert!(matches!(
        Posit::new(PinholeIntrinsics::default(), target).estimate(&obs),
        Err(EstimateError::Degenerate { .. })
    ));
}

#[test]
fn coincident_image_points_are_degenerate() {
    let mut obs = papers_near_observation();
    for p in &mut obs.points {
        p.uv = Point2::new(300.0, 200.0);
    }
    let r = posit().estimate(&obs);
    assert!(matches!(r, Err(EstimateError::Degenerate { .. })), "{r:?}");
}

#[test]
fn a_solution_behind_the_camera_is_an_error() {
    // Pixels that only a pose with one LED behind the camera explains (its projection through
    // the centre of projection lands on the sensor, mirrored).
    let target = LedTarget::from_points(vec![
        Point3::new(0.0, 0.0, 0.0),
        Point3::new(0.1, 0.0, 0.0),
        Point3::new(0.0, 0.1, 0.0),
        Point3::new(0.02, 0.03, -0.8),
    ]);
    let k = PinholeIntrinsics::default();
    let c_from_o = Situation::new(0.0, 0.0, 0.5, 0.0, 0.0, 0.0).to_pose();
    let points = target
        .points_in_object()
        .iter()
        .enumerate()
        .map(|(id, p)| {
            let q = c_from_o * p;
            LedPoint {
                id: Some(id as u32),
                uv: Point2::new(k.fx * q.x / q.z + k.cx, k.fy * q.y / q.z + k.cy),
            }
        })
        .collect();
    let obs = Observation { points, ..Default::default() };
    match Posit::new(k, target).estimate(&obs) {
        Err(EstimateError::PointBehindCamera { id: 3, depth_m }) => assert!(depth_m <= 0.0),
        Err(EstimateError::NotConverged { .. } | EstimateError::Degenerate { .. }) => {
            panic!("POSIT should converge to the mirrored solution and flag it")
        }
        other => panic!("expected PointBehindCamera, got {other:?}"),
    }
}

#[test]
fn not_converged_carries_the_last_iterate() {
    let obs = papers_near_observation();
    match posit().max_iterations(2).estimate(&obs) {
        Err(EstimateError::NotConverged { iterations: 2, best, rms_px }) => {
            let truth = obs.ground_truth_c_from_o.unwrap();
            let (dt, _) = pose_error(&best.c_from_o, &truth);
            assert!(dt < 0.01 && dt > 1e-9, "two passes are close but not exact: {dt}");
            assert!((best.reprojection_rms_px - rms_px).abs() < 1e-15 && rms_px > 0.0);
        }
        other => panic!("expected NotConverged, got {other:?}"),
    }
}

#[test]
fn truth_needs_ground_truth() {
    let mut obs = papers_near_observation();
    let est = TruthEstimator.estimate(&obs).unwrap();
    assert_eq!(Some(est.c_from_o), obs.ground_truth_c_from_o);
    obs.ground_truth_c_from_o = None;
    assert!(matches!(TruthEstimator.estimate(&obs), Err(EstimateError::NoGroundTruth)));
}
