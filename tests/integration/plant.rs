//! The simulated eye-in-hand plant: integration, visibility, noise.

use pbvs_core::{
    LedTarget, PinholeIntrinsics, Plant, PlantError, Pose, Situation, Twist,
    nalgebra::{Translation3, UnitQuaternion, Vector3},
};
use pbvs_plants::{SimulatedEyeInHand, TwistHold};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn plant(c_from_o: Pose, seed: u64) -> SimulatedEyeInHand<ChaCha8Rng> {
    SimulatedEyeInHand::new(
        PinholeIntrinsics::default(),
        LedTarget::default(),
        c_from_o,
        ChaCha8Rng::seed_from_u64(seed),
    )
}

#[test]
fn twist_composes_on_the_right_in_the_camera_frame() {
    let c_from_o = Situation::new(0.0, 0.0, 1.0, 0.0, 0.0, 0.0).to_pose();
    let mut p = plant(c_from_o, 0);
    // Moving along the optical axis brings the object closer.
    p.step(&Twist::new(Vector3::new(0.0, 0.0, 0.5), Vector3::zeros()), 0.08).unwrap();
    assert!((p.truth().c_from_o().translation.z - 0.96).abs() < 1e-15);
    // After a quarter turn about the optical axis, camera-frame x is the old y.
    let mut p = plant(c_from_o, 0);
    p.step(&Twist::new(Vector3::zeros(), Vector3::new(0.0, 0.0, std::f64::consts::FRAC_PI_2)), 1.0).unwrap();
    p.step(&Twist::new(Vector3::new(0.1, 0.0, 0.0), Vector3::zeros()), 1.0).unwrap();
    let w_from_c = p.truth().w_from_c;
    assert!((w_from_c.translation.vector - Vector3::new(0.0, 0.1, 0.0)).norm() < 1e-15);
    assert_eq!(p.truth().stamp.0, 2_000_000_000);
}

#[test]
fn camera_and_base_frame_holds_agree_without_rotation() {
    let c_from_o = Situation::new(0.0, 0.0, 1.0, 0.0, 0.0, 0.0).to_pose();
    let twist = Twist::new(Vector3::new(0.1, -0.2, 0.3), Vector3::zeros());
    let mut a = plant(c_from_o, 0);
    let mut b = plant(c_from_o, 0).twist_hold(TwistHold::BaseFrame);
    a.step(&twist, 0.08).unwrap();
    b.step(&twist, 0.08).unwrap();
    assert!((a.truth().w_from_c.translation.vector - b.truth().w_from_c.translation.vector).norm() < 1e-15);
}

#[test]
fn bad_commands_are_refused_and_leave_the_state_alone() {
    let mut p = plant(Situation::new(0.0, 0.0, 1.0, 0.0, 0.0, 0.0).to_pose(), 0);
    let before = p.ground_truth();
    let nan = Twist::new(Vector3::new(f64::NAN, 0.0, 0.0), Vector3::zeros());
    assert!(matches!(p.step(&nan, 0.08), Err(PlantError::NonFiniteCommand)));
    assert!(matches!(p.step(&Twist::zero(), 0.0), Err(PlantError::InvalidPeriod { .. })));
    assert!(matches!(p.step(&Twist::zero(), -1.0), Err(PlantError::InvalidPeriod { .. })));
    assert_eq!(p.ground_truth(), before);
}

#[test]
fn leds_outside_the_image_or_behind_the_camera_are_not_reported() {
    // Target centred at 0.5 m: all four visible.
    assert_eq!(
        plant(Situation::new(0.0, 0.0, 0.5, 0.0, 0.0, 0.0).to_pose(), 0).observe().unwrap().points.len(),
        4
    );
    // Far to the side: u = 800·0.25/0.5 + 384 = 784 > 768 for the centre, so most LEDs leave the image.
    let obs = plant(Situation::new(0.25, 0.0, 0.5, 0.0, 0.0, 0.0).to_pose(), 0).observe().unwrap();
    assert!(obs.points.len() < 4);
    let k = PinholeIntrinsics::default();
    assert!(obs.points.iter().all(|p| k.contains(&p.uv)));
    // Straddling the image plane: the LEDs behind the camera are dropped.
    let straddle = Pose::from_parts(Translation3::new(0.0, 0.0, 0.01), UnitQuaternion::identity());
    let obs = plant(straddle, 0).observe().unwrap();
    let target = LedTarget::default();
    let in_front = target.points_in_object().iter().filter(|p| (straddle * **p).z > 0.0).count();
    assert!(in_front < 4);
    assert!(obs.points.len() <= in_front);
    assert!(
        obs.points.iter().all(|p| (straddle * target.points_in_object()[p.id.unwrap() as usize]).z > 0.0)
    );
}

#[test]
fn pixel_noise_is_seeded_gaussian_with_the_requested_sigma() {
    let c_from_o = Situation::new(0.0, 0.0, 0.8, 10.0, 5.0, 0.0).to_pose();
    let ideal = plant(c_from_o, 0).observe().unwrap();
    let sigma = 0.5;
    let mut noisy = plant(c_from_o, 7).noise_std_px(sigma);
    let mut residuals = Vec::new();
    for _ in 0..5000 {
        let obs = noisy.observe().unwrap();
        for (a, b) in obs.points.iter().zip(&ideal.points) {
            residuals.push(a.uv.x - b.uv.x);
            residuals.push(a.uv.y - b.uv.y);
        }
    }
    let n = residuals.len() as f64;
    let mean = residuals.iter().sum::<f64>() / n;
    let std = (residuals.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    // 40 000 samples: the standard error of the mean is σ/200, of the std about σ/283.
    assert!(mean.abs() < 4.0 * sigma / 200.0, "mean {mean}");
    assert!((std - sigma).abs() < 4.0 * sigma / 283.0, "std {std}");
    // Same seed, same pixels; another seed, other pixels.
    let a = plant(c_from_o, 7).noise_std_px(sigma).observe().unwrap();
    let b = plant(c_from_o, 7).noise_std_px(sigma).observe().unwrap();
    let c = plant(c_from_o, 8).noise_std_px(sigma).observe().unwrap();
    assert_eq!(a, b);
    assert_ne!(a.points, c.points);
}

#[test]
fn the_clock_refuses_to_overflow() {
    // Steps of 1e9 s pass u64 nanoseconds (1.8e10 s) after 18: the plant refuses the step, keeps
    // its state, and does not panic or wrap around.
    let mut p = plant(Situation::new(0.0, 0.0, 1.0, 0.0, 0.0, 0.0).to_pose(), 0);
    let mut last = 0;
    let error = loop {
        match p.step(&Twist::zero(), 1e9) {
            Ok(_) => last = p.truth().stamp.0,
            Err(e) => break e,
        }
    };
    assert!(matches!(error, PlantError::ClockOverflow { time_ns } if time_ns == last), "{error:?}");
    assert_eq!(p.truth().stamp.0, last);
    assert_eq!(error.kind(), "clock_overflow");
}
