//! The plant's sensor and robot imperfections: each one's physics, checked alone.

use pbvs_core::{
    LedTarget, Observation, PinholeIntrinsics, Plant, Pose, PoseEstimator, Situation, Twist,
    nalgebra::{UnitQuaternion, Vector3},
};
use pbvs_estimators::Posit;
use pbvs_plants::{RobotModel, SensorModel, SimulatedEyeInHand};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::support::pose_error;

const DT: f64 = 0.08;

fn start() -> Pose {
    Situation::new(0.02, -0.01, 0.8, 5.0, -5.0, 10.0).to_pose()
}

fn plant(sensor: SensorModel, robot: RobotModel, seed: u64) -> SimulatedEyeInHand<ChaCha8Rng> {
    SimulatedEyeInHand::new(
        PinholeIntrinsics::default(),
        LedTarget::default(),
        start(),
        ChaCha8Rng::seed_from_u64(seed),
    )
    .sensor(sensor)
    .unwrap()
    .robot(robot)
    .unwrap()
}

fn posit(obs: &Observation) -> Pose {
    Posit::new(PinholeIntrinsics::default(), LedTarget::default()).estimate(obs).unwrap().c_from_o
}

fn turning() -> Twist {
    Twist::new(Vector3::new(0.05, 0.0, 0.2), Vector3::new(0.0, 0.35, 0.1)) // 20°/s about y
}

#[test]
fn latency_shows_the_pose_of_the_past() {
    let sensor = SensorModel { latency_s: 0.04, ..SensorModel::default() };
    let mut p = plant(sensor, RobotModel::default(), 0);
    let mut reference = plant(SensorModel::default(), RobotModel::default(), 0);
    for _ in 0..5 {
        p.step(&turning(), DT).unwrap();
        reference.step(&turning(), DT).unwrap();
    }
    let obs = p.observe().unwrap();
    // 40 ms before the control instant: half a period back along the held twist.
    let now = reference.truth().c_from_o();
    let then = turning().exp(0.04) * now; // c(t−τ)_from_o = exp(Uτ)·c(t)_from_o for a held twist
    let (dt, dr) = pose_error(&obs.ground_truth_c_from_o.unwrap(), &then);
    assert!(dt < 1e-12 && dr < 1e-12, "{dt} {dr}");
    let (dt, dr) = pose_error(&posit(&obs), &then);
    assert!(dt < 1e-9 && dr < 1e-9, "the image is the past pose's: {dt} {dr}");
    assert_eq!(obs.stamp.0, p.truth().stamp.0 - 40_000_000);
    // The target's position in the camera moves at −(V + Ω × t): the sensor is that far behind.
    let (lag, _) = pose_error(&posit(&obs), &now);
    let speed = (turning().linear + turning().angular.cross(&now.translation.vector)).norm();
    assert!((lag / (0.04 * speed) - 1.0).abs() < 0.05, "lag {lag} m for {speed} m/s");
}

#[test]
fn jitter_delays_each_image_by_a_random_amount_within_its_bound() {
    let sensor = SensorModel { jitter_s: 0.02, ..SensorModel::default() };
    let mut p = plant(sensor, RobotModel::default(), 3);
    let mut delays = Vec::new();
    for _ in 0..200 {
        p.step(&turning(), DT).unwrap();
        let obs = p.observe().unwrap();
        delays.push((p.truth().stamp.0 - obs.stamp.0) as f64 * 1e-9);
    }
    assert!(delays.iter().all(|d| (0.0..=0.02).contains(d)));
    let mean = delays.iter().sum::<f64>() / delays.len() as f64;
    assert!((mean - 0.01).abs() < 1.5e-3, "uniform on [0, 20 ms]: mean {mean}");
}

#[test]
fn a_plain_smear_is_the_mid_exposure_image() {
    // Without clipping, interlace or smear noise, a smear only adds half an exposure of delay:
    // the barycentre of the path is (to second order) the image at mid-exposure.
    let sensor = SensorModel { exposure_s: 0.04, ..SensorModel::default() };
    let mut p = plant(sensor, RobotModel::default(), 0);
    for _ in 0..5 {
        p.step(&turning(), DT).unwrap();
    }
    let obs = p.observe().unwrap();
    assert_eq!(obs.stamp.0, p.truth().stamp.0 - 20_000_000, "stamped at mid-exposure");
    let (dt, dr) = pose_error(&posit(&obs), &obs.ground_truth_c_from_o.unwrap());
    assert!(dt < 5e-5 && dr < 5e-5, "{dt} m {dr} rad");
}

/// Standard deviation of POSIT's depth over repeated images at a constant twist.
fn depth_std(sensor: SensorModel, twist: Twist) -> f64 {
    let mut p = plant(sensor, RobotModel::default(), 11);
    let mut errors = Vec::new();
    for _ in 0..300 {
        // Keep the camera where it is: move for one period, observe, come back.
        p.step(&twist, DT).unwrap();
        let obs = p.observe().unwrap();
        errors.push(posit(&obs).translation.z - obs.ground_truth_c_from_o.unwrap().translation.z);
        p.step(&twist.scaled(-1.0), DT).unwrap();
    }
    let mean = errors.iter().sum::<f64>() / errors.len() as f64;
    (errors.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / errors.len() as f64).sqrt()
}

#[test]
fn smear_noise_grows_with_image_motion() {
    let sensor = SensorModel {
        noise_std_px: 0.2,
        exposure_s: 0.04,
        smear_noise_per_px: 0.1,
        ..SensorModel::default()
    };
    let still = depth_std(sensor, Twist::zero());
    let rotating = depth_std(sensor, Twist::new(Vector3::zeros(), Vector3::new(0.0, 0.35, 0.0)));
    // 20°/s at f = 800 px is 280 px/s: an 11 px smear in 40 ms, so σ = √(0.2² + 1.1²) px.
    let expected = ((0.2f64.powi(2) + (0.1 * 0.35 * 800.0 * 0.04f64).powi(2)).sqrt()) / 0.2;
    let ratio = rotating / still;
    assert!(ratio > 0.6 * expected && ratio < 1.4 * expected, "ratio {ratio}, expected ≈ {expected}");
}

#[test]
fn interlace_and_clipping_add_noise_only_in_motion() {
    let base = SensorModel { noise_std_px: 0.1, exposure_s: 0.02, ..SensorModel::default() };
    let moving = Twist::new(Vector3::zeros(), Vector3::new(0.0, 0.35, 0.0));
    for variant in [SensorModel { interlaced: true, ..base }, SensorModel { threshold_clip: 0.3, ..base }] {
        let still = depth_std(variant, Twist::zero());
        let plain_still = depth_std(base, Twist::zero());
        assert!((still / plain_still - 1.0).abs() < 0.25, "no motion, no effect: {still} vs {plain_still}");
        let in_motion = depth_std(variant, moving);
        let plain_motion = depth_std(base, moving);
        assert!(in_motion > 1.5 * plain_motion, "{variant:?}: {in_motion} vs {plain_motion}");
    }
}

#[test]
fn quantised_centroids_lie_on_the_grid() {
    let sensor = SensorModel { noise_std_px: 0.3, quantisation_px: 0.125, ..SensorModel::default() };
    let mut p = plant(sensor, RobotModel::default(), 5);
    for _ in 0..20 {
        p.step(&turning(), DT).unwrap();
        for pt in p.observe().unwrap().points {
            for v in [pt.uv.x, pt.uv.y] {
                assert_eq!((v / 0.125).round() * 0.125, v);
            }
        }
    }
}

#[test]
fn hand_eye_error_turns_the_executed_twist() {
    let e = Pose::from_parts(
        Vector3::new(0.01, 0.0, 0.0).into(),
        UnitQuaternion::from_euler_angles(0.0, 0.0, 0.1),
    );
    let robot = RobotModel { hand_eye_error: e, ..RobotModel::default() };
    let mut a = plant(SensorModel::default(), robot, 0);
    let mut ideal = plant(SensorModel::default(), RobotModel::default(), 0);
    let u = Twist::new(Vector3::new(0.1, 0.0, 0.0), Vector3::zeros());
    a.step(&u, 1.0).unwrap();
    ideal.step(&u, 1.0).unwrap();
    // A pure translation of c′ is the translation R_E·v of the camera.
    let moved = a.truth().w_from_c.translation.vector;
    assert!((moved - e.rotation * Vector3::new(0.1, 0.0, 0.0)).norm() < 1e-12, "{moved}");
    assert!((ideal.truth().w_from_c.translation.vector - Vector3::new(0.1, 0.0, 0.0)).norm() < 1e-12);
}

#[test]
fn robot_limits_scale_the_twist_by_one_factor() {
    let robot = RobotModel { limits: Some((0.1, 0.2)), ..RobotModel::default() };
    let u = Twist::new(Vector3::new(0.3, 0.0, 0.4), Vector3::new(0.0, 0.1, 0.0)); // |V| = 0.5
    let executed = robot.executed(&u);
    assert!((executed.linear.norm() - 0.1).abs() < 1e-15);
    assert!((executed.to_vector().normalize() - u.to_vector().normalize()).norm() < 1e-15, "same direction");
    let slow = Twist::new(Vector3::new(0.01, 0.0, 0.0), Vector3::zeros());
    assert_eq!(robot.executed(&slow), slow);
}

#[test]
fn actuator_lag_is_first_order() {
    let tau = 0.1;
    let robot = RobotModel { actuator_lag_s: tau, ..RobotModel::default() };
    let mut p = plant(SensorModel::default(), robot, 0);
    let v = 0.2;
    p.step(&Twist::new(Vector3::new(v, 0.0, 0.0), Vector3::zeros()), DT).unwrap();
    // x(T) = v (T − τ (1 − e^(−T/τ))) from rest
    let expected = v * (DT - tau * (1.0 - (-DT / tau).exp()));
    let x = p.truth().w_from_c.translation.x;
    assert!((x - expected).abs() < 1e-12, "{x} vs {expected}");
    for _ in 0..100 {
        p.step(&Twist::new(Vector3::new(v, 0.0, 0.0), Vector3::zeros()), DT).unwrap();
    }
    let before = p.truth().w_from_c.translation.x;
    p.step(&Twist::new(Vector3::new(v, 0.0, 0.0), Vector3::zeros()), DT).unwrap();
    assert!(((p.truth().w_from_c.translation.x - before) - v * DT).abs() < 1e-9, "steady state");
    // A very long lag barely moves the robot: x(T) ≈ v T²/(2τ). With 1 − e^(−h/τ) computed
    // directly it rounded to 0 for τ ≥ ~1e15 s and the robot moved as with no lag at all.
    for tau in [1e3, 1e15, 1e18] {
        let robot = RobotModel { actuator_lag_s: tau, ..RobotModel::default() };
        let mut p = plant(SensorModel::default(), robot, 0);
        p.step(&Twist::new(Vector3::new(v, 0.0, 0.0), Vector3::zeros()), DT).unwrap();
        let x = p.truth().w_from_c.translation.x;
        let expected = v * DT * DT / (2.0 * tau);
        assert!(x >= 0.0 && x <= 1.1 * expected + 1e-300, "τ = {tau}: moved {x} m, expected ≈ {expected}");
    }
}

#[test]
fn model_errors_are_seeded_and_of_the_set_size() {
    let sensor = SensorModel { led_model_error_m: 1e-3, ..SensorModel::default() };
    let a = plant(sensor, RobotModel::default(), 9);
    let b = plant(sensor, RobotModel::default(), 9);
    assert_eq!(a.true_target(), b.true_target(), "the same seed gives the same target");
    let mut sq = 0.0;
    let mut n = 0.0;
    for seed in 0..200 {
        let p = plant(sensor, RobotModel::default(), seed);
        for (t, m) in p.true_target().points_in_object().iter().zip(LedTarget::default().points_in_object()) {
            sq += (t - m).norm_squared();
            n += 3.0;
        }
    }
    let sigma = (sq / n).sqrt();
    assert!((sigma - 1e-3).abs() < 1e-4, "{sigma}");

    // Intrinsics error: the image is the true camera's, so POSIT with the model misreads depth.
    let sensor = SensorModel { focal_scale_error: 0.02, ..SensorModel::default() };
    let mut p = plant(sensor, RobotModel::default(), 0);
    let obs = p.observe().unwrap();
    let z = posit(&obs).translation.z;
    assert!((z / start().translation.z - 1.0 / 1.02).abs() < 2e-3, "depth scales with the focal error: {z}");
}

/// Radial distortion: the true lens moves each point radially by `r·(k1 r² + k2 r⁴)` (normalised),
/// and `Calibrated::undistorting` with the same coefficients gives the pinhole points back, also
/// under the time-varying sensor path (latency).
#[test]
fn radial_distortion_moves_points_radially_and_is_undone_by_the_calibrated_model() {
    let k = PinholeIntrinsics::default();
    let radial = [-0.2, 0.08];
    // the target off-centre, so the distortion is a few pixels
    let aside = Situation::new(0.2, -0.12, 0.7, 5.0, -5.0, 10.0).to_pose();
    for latency_s in [0.0, 0.04] {
        let build = |radial: [f64; 2]| {
            SimulatedEyeInHand::new(k, LedTarget::default(), aside, ChaCha8Rng::seed_from_u64(1))
                .sensor(SensorModel { radial_distortion: radial, latency_s, ..SensorModel::default() })
                .unwrap()
        };
        let mut pinhole = build([0.0; 2]);
        let mut lens = build(radial);
        let mut undone =
            pbvs_plants::Calibrated::new(build(radial), &Pose::identity(), 0.0).undistorting(k, radial);
        for _ in 0..3 {
            let (a, b, c) = (pinhole.observe().unwrap(), lens.observe().unwrap(), undone.observe().unwrap());
            assert_eq!((a.points.len(), c.points.len()), (4, 4));
            for ((p, d), u) in a.points.iter().zip(&b.points).zip(&c.points) {
                let (x, y) = ((p.uv.x - k.cx) / k.fx, (p.uv.y - k.cy) / k.fy);
                let r2 = x * x + y * y;
                let shift = r2 * (radial[0] + r2 * radial[1]);
                let expected = (k.fx * x * shift, k.fy * y * shift);
                assert!(
                    (d.uv.x - p.uv.x - expected.0).abs() < 1e-9
                        && (d.uv.y - p.uv.y - expected.1).abs() < 1e-9,
                    "distorted by {:?}, expected {expected:?}",
                    d.uv - p.uv
                );
                assert!(expected.0.hypot(expected.1) > 1.0, "a few pixels: {expected:?}");
                assert!((u.uv - p.uv).norm() < 1e-9, "undistorted {} against {}", u.uv, p.uv);
            }
            let twist = turning();
            for plant in [&mut pinhole as &mut dyn Plant, &mut lens, &mut undone] {
                plant.step(&twist, DT).unwrap();
            }
        }
    }
    // outside [−1, 1] the lens is refused by name
    let e = SensorModel { radial_distortion: [0.1, 1.5], ..SensorModel::default() }.validate().unwrap_err();
    assert!(e.to_string().contains("radial_distortion"), "{e}");
}

#[test]
fn the_ideal_sensor_is_unchanged_and_runs_are_reproducible() {
    let full = SensorModel {
        noise_std_px: 0.3,
        latency_s: 0.04,
        jitter_s: 0.01,
        exposure_s: 0.02,
        smear_noise_per_px: 0.05,
        interlaced: true,
        threshold_clip: 0.2,
        quantisation_px: 0.125,
        ..SensorModel::default()
    };
    let run = |sensor| {
        let mut p = plant(sensor, RobotModel { actuator_lag_s: 0.03, ..RobotModel::default() }, 21);
        (0..30)
            .map(|_| {
                p.step(&turning(), DT).unwrap();
                p.observe().unwrap()
            })
            .collect::<Vec<_>>()
    };
    assert_eq!(run(full), run(full));
    // SensorModel::default() is the plant without a sensor model.
    let mut a = plant(SensorModel { noise_std_px: 0.5, ..SensorModel::default() }, RobotModel::default(), 4);
    let mut b = SimulatedEyeInHand::new(
        PinholeIntrinsics::default(),
        LedTarget::default(),
        start(),
        ChaCha8Rng::seed_from_u64(4),
    )
    .noise_std_px(0.5);
    for _ in 0..10 {
        a.step(&turning(), DT).unwrap();
        b.step(&turning(), DT).unwrap();
        assert_eq!(a.observe().unwrap(), b.observe().unwrap());
    }
}
