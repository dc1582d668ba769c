//! One conformance suite for every estimator and estimator + filter combination, on the same
//! reference scenes (ViSP's `testPose.cpp` idea): exactness, Monte Carlo accuracy against the
//! maximum-likelihood pose, the EKF's steady state, tracking through occlusion, and every error path.

use pbvs_core::{
    EstimateError, LedTarget, Observation, PinholeIntrinsics, Pose, PoseEstimate, PoseEstimator, PoseFilter,
    Situation, Timestamp, Twist,
    nalgebra::{Matrix6, Vector3, Vector6},
};
use pbvs_estimators::{CvKalman, FeatureEkf, LmInit, LmPnp, Passthrough, Posit, TruthEstimator};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::support::{observe, pose_error, random_c_from_o, with_noise};

fn k() -> PinholeIntrinsics {
    PinholeIntrinsics::default()
}

fn target() -> LedTarget {
    LedTarget::default()
}

fn estimators() -> Vec<Box<dyn PoseEstimator>> {
    vec![
        Box::new(Posit::new(k(), target())),
        Box::new(LmPnp::new(k(), target())),
        Box::new(LmPnp::new(k(), target()).init(LmInit::Previous)),
        Box::new(FeatureEkf::new(k(), target())),
        Box::new(iekf()),
        // The unscented estimate is the posterior mean of a statistically linearised model, off
        // the noise-free pose by a term second order in the prior's spread (the next test): here
        // the spread is scaled by 10⁻⁴, which takes that term to 10⁻¹³ m.
        Box::new(scaled_ukf(1e-4)),
        Box::new(TruthEstimator),
    ]
}

/// The iterated EKF as the `iekf` estimator builds it.
fn iekf() -> FeatureEkf {
    FeatureEkf::iekf(k(), target())
}

/// The unscented filter as the `ukf` estimator builds it.
fn ukf() -> FeatureEkf {
    FeatureEkf::ukf(k(), target())
}

/// The unscented filter with every source of prior spread scaled by `s`: the pixel σ, the
/// initial velocity σ and the process noise's σ.
fn scaled_ukf(s: f64) -> FeatureEkf {
    ukf()
        .pixel_std_px(0.5 * s)
        .initial_velocity_std(0.01 * s, 0.01 * s)
        .process_noise(pbvs_core::ProcessNoise::uniform(1e-4 * s * s))
}

/// The EKF, the iterated EKF and the unscented filter, built alike by `f`.
fn feature_ekfs(f: impl Fn(FeatureEkf) -> FeatureEkf) -> [FeatureEkf; 3] {
    [f(FeatureEkf::new(k(), target())), f(iekf()), f(ukf())]
}

fn filters() -> Vec<Box<dyn PoseFilter>> {
    vec![Box::new(Passthrough::default()), Box::new(CvKalman::new())]
}

/// The reference scenes: the paper's two situations and 50 seeded random poses.
fn scenes() -> Vec<Pose> {
    let mut rng = ChaCha8Rng::seed_from_u64(2024);
    let mut s = vec![
        Situation::new(0.0, 0.0, 0.5, 0.0, 0.0, 0.0).to_pose(),
        Situation::new(0.0, 0.0, 1.2, 15.0, -15.0, -30.0).to_pose(),
    ];
    s.extend((0..50).map(|_| random_c_from_o(&mut rng, 40.0)));
    s
}

fn at(obs: &Observation, k: u64) -> Observation {
    Observation { stamp: Timestamp(k * 80_000_000), ..obs.clone() }
}

#[test]
fn every_combination_is_exact_on_noise_free_pixels() {
    for truth in scenes() {
        let obs = observe(&k(), &target(), &truth);
        for mut estimator in estimators() {
            for mut filter in filters() {
                // a static sequence of five identical frames
                for frame in 0..5 {
                    let raw = estimator.estimate(&at(&obs, frame)).unwrap();
                    let out = filter.update(&raw).unwrap();
                    let (dt, dr) = pose_error(&out.c_from_o, &truth);
                    assert!(
                        dt < 1e-9 && dr < 1e-9,
                        "{} + {} frame {frame}: {dt:e} m, {dr:e} rad",
                        estimator.name(),
                        filter.name()
                    );
                }
            }
        }
    }
}

/// On noise-free pixels the unscented filter is not exact: its innovation is taken about the
/// σ-points' mean prediction `E[π(T·P)]`, not `π(T⁻·P)`, and the regression it fuses with does
/// not pass through the prior's mean. The offset is second order in the prior's spread: halving
/// every σ the filter assumes quarters it (measured 0.2501 and 0.2502), and at the default
/// tuning it is below 0.2 % of the filter's own position σ (20 µm against 15 mm at 1.2 m).
#[test]
fn the_unscented_offset_on_noise_free_pixels_is_second_order_in_the_prior_spread() {
    for truth in [
        Situation::new(0.0, 0.0, 0.5, 0.0, 0.0, 0.0).to_pose(),
        Situation::new(0.0, 0.0, 1.2, 15.0, -15.0, -30.0).to_pose(),
    ] {
        let obs = observe(&k(), &target(), &truth);
        let second_frame = |s: f64| {
            let mut f = scaled_ukf(s);
            f.estimate(&at(&obs, 0)).unwrap();
            let e = f.estimate(&at(&obs, 1)).unwrap();
            let c = e.covariance.unwrap();
            (pose_error(&e.c_from_o, &truth).0, (c[(0, 0)] + c[(1, 1)] + c[(2, 2)]).sqrt())
        };
        let ((full, sigma), (half, _)) = (second_frame(1.0), second_frame(0.5));
        assert!(full > 1e-8 && full < 2e-3 * sigma, "offset {full:e} m, σ {sigma:e} m");
        let ratio = half / full;
        assert!((ratio - 0.25).abs() < 0.01, "halving the spread scales the offset by {ratio}");
    }
}

struct Stats {
    translation_mse: f64,
    rotation_mse: f64,
}

fn monte_carlo(
    estimator: &mut dyn PoseEstimator,
    truth: &Pose,
    sigma: f64,
    trials: usize,
    seed: u64,
) -> Stats {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let clean = observe(&k(), &target(), truth);
    let (mut t, mut r) = (0.0, 0.0);
    for _ in 0..trials {
        estimator.reset();
        let e = estimator.estimate(&with_noise(&clean, sigma, &mut rng)).unwrap();
        let (dt, dr) = pose_error(&e.c_from_o, truth);
        t += dt * dt;
        r += dr * dr;
    }
    Stats { translation_mse: t / trials as f64, rotation_mse: r / trials as f64 }
}

/// The Cramér–Rao bound at the true pose: σ²(JᵀJ)⁻¹ (left perturbation, camera frame).
fn cramer_rao(truth: &Pose, sigma: f64) -> Matrix6<f64> {
    let clean = observe(&k(), &target(), truth);
    let mut lm = LmPnp::new(k(), target()).pixel_noise_std_px(Some(sigma));
    lm.estimate_from(&clean, truth).unwrap().covariance.unwrap()
}

#[test]
fn monte_carlo_lm_reaches_the_ml_error_and_posit_is_a_little_worse() {
    // A 40° rotation at 0.8 m; 1500 trials per noise level, fixed seeds.
    let truth = Situation::new(0.03, -0.02, 0.8, 20.0, -25.0, 15.0).to_pose();
    for (sigma, seed) in [(0.1, 1), (0.5, 2), (1.0, 3)] {
        let crb = cramer_rao(&truth, sigma);
        // translation MSE bound: tr Σ_ρ (the left perturbation moves t by ρ + φ × t; compare the
        // rotation block only, and the translation through its own Monte Carlo)
        let crb_rot = crb[(3, 3)] + crb[(4, 4)] + crb[(5, 5)];
        let lm = monte_carlo(&mut LmPnp::new(k(), target()), &truth, sigma, 1500, seed);
        let posit = monte_carlo(&mut Posit::new(k(), target()), &truth, sigma, 1500, seed);
        let ratio = lm.rotation_mse / crb_rot;
        assert!((0.85..1.2).contains(&ratio), "σ = {sigma}: LM rotation MSE / CRB = {ratio}");
        assert!(posit.rotation_mse > lm.rotation_mse, "σ = {sigma}: POSIT should be worse than ML");
        assert!(posit.rotation_mse < 1.6 * lm.rotation_mse, "σ = {sigma}: but only a little worse");
        assert!(posit.translation_mse >= 0.98 * lm.translation_mse, "σ = {sigma}");
    }
}

#[test]
fn lm_from_cold_reaches_the_same_minimum_as_from_the_truth() {
    // Issue target: ≥ 99.9 % of frames at σ = 0.5 px, poses at 0.4–1.5 m, rotations up to 40°.
    // Both run to the minimum (no stop at a fraction of the noise), so that reaching the same
    // minimum can be checked to 1e-7; the noise stop's own accuracy is tested with LmPnp.
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    let mut lm = LmPnp::new(k(), target()).noise_fraction(0.0);
    let mut reference = LmPnp::new(k(), target()).noise_fraction(0.0);
    let n = 4000;
    let mut same = 0;
    for _ in 0..n {
        let truth = random_c_from_o(&mut rng, 40.0);
        let obs = with_noise(&observe(&k(), &target(), &truth), 0.5, &mut rng);
        let cold = lm.estimate(&obs).unwrap();
        let ml = reference.estimate_from(&obs, &truth).unwrap();
        let (dt, dr) = pose_error(&cold.c_from_o, &ml.c_from_o);
        if dt < 1e-7 && dr < 1e-7 {
            same += 1;
        }
    }
    assert!(same as f64 >= 0.999 * n as f64, "{same} of {n} frames reached the ML pose");
}

#[test]
fn lm_covariance_is_consistent() {
    // With the known σ, the normalised estimation error squared averages 6 (χ²₆).
    let truth = Situation::new(0.0, 0.05, 1.0, 10.0, 10.0, -20.0).to_pose();
    let clean = observe(&k(), &target(), &truth);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut lm = LmPnp::new(k(), target()).pixel_noise_std_px(Some(0.5));
    let trials = 2000;
    let mut nees = 0.0;
    for _ in 0..trials {
        let e = lm.estimate(&with_noise(&clean, 0.5, &mut rng)).unwrap();
        let err = Twist::log(&(truth * e.c_from_o.inverse())).to_vector();
        nees += (err.transpose() * e.covariance.unwrap().try_inverse().unwrap() * err)[(0, 0)];
    }
    let mean = nees / trials as f64;
    assert!((5.5..6.5).contains(&mean), "mean NEES {mean}");
    // Residual-based σ² over 2n − 6 = 2 dof is unbiased but noisy: it exists and is positive.
    let e = LmPnp::new(k(), target()).estimate(&with_noise(&clean, 0.5, &mut rng)).unwrap();
    assert!(e.covariance.unwrap().diagonal().iter().all(|v| *v > 0.0));
}

/// The 2-norm condition number of the Marquardt-scaled information `S = D^{-1/2} H D^{-1/2}` at
/// `c_from_o`, computed independently of LM (from the projection Jacobians and an eigen
/// decomposition).
fn scaled_condition(c_from_o: &Pose) -> f64 {
    let mut h = Matrix6::zeros();
    for p in target().points_in_object() {
        let (_, j) = pbvs_estimators::project_with_jacobian(&k(), &(c_from_o * p)).unwrap();
        h += j.transpose() * j;
    }
    let d = h.diagonal().map(f64::sqrt);
    let s = Matrix6::from_fn(|i, j| h[(i, j)] / (d[i] * d[j]));
    let e = s.symmetric_eigenvalues();
    e.max() / e.min()
}

#[test]
fn lm_reports_the_condition_of_its_information_matrix() {
    // LM's figure is the Frobenius condition ‖S‖_F‖S⁻¹‖_F, between κ₂ and 6κ₂ of the same S; and it
    // grows where the pose is less determined (a smaller, farther target image).
    let mut previous = 0.0;
    for z in [0.5, 1.0, 2.0, 4.0] {
        let truth = Situation::new(0.0, 0.02, z, 10.0, 10.0, -20.0).to_pose();
        let e = LmPnp::new(k(), target()).estimate(&observe(&k(), &target(), &truth)).unwrap();
        let reported = e.condition_number.unwrap();
        let kappa2 = scaled_condition(&e.c_from_o);
        assert!(
            reported >= kappa2 * (1.0 - 1e-9) && reported <= 6.0 * kappa2 * (1.0 + 1e-9),
            "z {z}: {reported} vs κ₂ {kappa2}"
        );
        assert!(reported > previous, "z {z}: {reported} after {previous}");
        previous = reported;
    }
}

fn static_run(
    estimator: &mut dyn PoseEstimator,
    filter: &mut dyn PoseFilter,
    truth: &Pose,
    frames: u64,
) -> f64 {
    let mut rng = ChaCha8Rng::seed_from_u64(77);
    let clean = observe(&k(), &target(), truth);
    let mut sq = 0.0;
    let settle = 50;
    for frame in 0..frames {
        let raw = estimator.estimate(&with_noise(&at(&clean, frame), 0.5, &mut rng)).unwrap();
        let out = filter.update(&raw).unwrap();
        if frame >= settle {
            sq += pose_error(&out.c_from_o, truth).0.powi(2);
        }
    }
    (sq / (frames - settle) as f64).sqrt()
}

#[test]
fn ekf_steady_state_beats_the_per_frame_estimators_at_a_static_pose() {
    let truth = Situation::new(0.02, 0.01, 1.0, 10.0, -10.0, 20.0).to_pose();
    let frames = 400;
    let posit = static_run(&mut Posit::new(k(), target()), &mut Passthrough::default(), &truth, frames);
    let lm = static_run(&mut LmPnp::new(k(), target()), &mut Passthrough::default(), &truth, frames);
    let ekf = static_run(&mut FeatureEkf::new(k(), target()), &mut Passthrough::default(), &truth, frames);
    // LM told the pixel noise, so its covariance — the filter's R — is calibrated.
    let calibrated = || LmPnp::new(k(), target()).pixel_noise_std_px(Some(0.5));
    let lm_kf = static_run(&mut calibrated(), &mut CvKalman::new(), &truth, frames);
    assert!(ekf < 0.5 * lm, "EKF {ekf:e} m vs LM {lm:e} m");
    assert!(lm <= posit * 1.02, "LM {lm:e} vs POSIT {posit:e}");
    assert!(lm_kf < 0.5 * lm, "LM + CV Kalman {lm_kf:e} vs LM {lm:e}");
}

#[test]
fn ekf_keeps_tracking_with_three_two_one_and_no_led() {
    // The camera approaches a static target at 5 cm/s; LEDs drop out for 8 frames each.
    let start = Situation::new(0.01, -0.02, 1.0, 5.0, 10.0, -15.0).to_pose();
    let u = Twist::new(Vector3::new(0.0, 0.0, 0.05), Vector3::new(0.0, 0.02, 0.0));
    for mut ekf in feature_ekfs(|f| f.pixel_std_px(0.3)) {
        keeps_tracking(&mut ekf, start, u);
    }
}

fn keeps_tracking(ekf: &mut FeatureEkf, start: Pose, u: Twist) {
    let name = ekf.name().to_owned();
    let mut lm = LmPnp::new(k(), target());
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let mut c_from_o = start;
    let mut worst: f64 = 0.0;
    let mut stds = Vec::new();
    for frame in 0..60u64 {
        let visible = match frame {
            20..28 => 3,
            28..36 => 2,
            36..44 => 1,
            44..48 => 0,
            _ => 4,
        };
        let mut obs = with_noise(&at(&observe(&k(), &target(), &c_from_o), frame), 0.3, &mut rng);
        obs.points.truncate(visible);
        let e = ekf.estimate(&obs).unwrap();
        let std = e.covariance.unwrap().fixed_view::<3, 3>(0, 0).trace().sqrt();
        stds.push(std);
        if frame >= 10 {
            worst = worst.max(pose_error(&e.c_from_o, &c_from_o).0);
        }
        if visible < 4 {
            assert!(matches!(lm.estimate(&obs), Err(EstimateError::TooFewPoints { .. })));
        }
        ekf.apply_camera_motion(&u, obs.stamp, 0.08);
        c_from_o = u.scaled(-1.0).exp(0.08) * c_from_o; // the camera moved
    }
    // Per-frame LM at 1 m and 0.3 px has σ_Z ≈ 3.8 mm; the EKF stays within 5 mm throughout.
    assert!(worst < 5e-3, "{name}: worst position error {worst} m");
    // Its uncertainty grows while LEDs are missing and collapses when they return.
    assert!(stds[47] > 2.0 * stds[19], "{name}: {} vs {}", stds[47], stds[19]);
    assert!(stds[59] < 0.5 * stds[47], "{name}: {} vs {}", stds[59], stds[47]);
    assert_eq!(ekf.covariance_is_spd(), Some(true), "{name}");
}

#[test]
fn ekf_loses_the_track_and_restarts_after_a_long_blackout() {
    let truth = Situation::new(0.0, 0.0, 0.8, 0.0, 10.0, 0.0).to_pose();
    let clean = observe(&k(), &target(), &truth);
    let mut ekf = FeatureEkf::new(k(), target()).max_position_std_m(0.02);
    ekf.estimate(&at(&clean, 0)).unwrap();
    let blind = Observation { points: vec![], ..at(&clean, 1) };
    let mut lost = None;
    for frame in 1..200 {
        match ekf.estimate(&Observation { stamp: Timestamp(frame * 80_000_000), ..blind.clone() }) {
            Ok(_) => {}
            Err(e) => {
                lost = Some((frame, e));
                break;
            }
        }
    }
    let (frame, error) = lost.expect("the track must be declared lost");
    assert!(
        matches!(error, EstimateError::TrackLost { position_std_m } if position_std_m > 0.02),
        "{error:?}"
    );
    // Without points it cannot restart; with four it does.
    assert!(matches!(ekf.estimate(&at(&blind, frame + 1)), Err(EstimateError::TooFewPoints { .. })));
    let back = ekf.estimate(&at(&clean, frame + 2)).unwrap();
    assert!(pose_error(&back.c_from_o, &truth).0 < 1e-9);
    assert!(ekf.last_update().initialised);
}

#[test]
fn ekf_gates_an_outlier_led() {
    let truth = Situation::new(0.0, 0.0, 0.8, 0.0, 10.0, 0.0).to_pose();
    let clean = observe(&k(), &target(), &truth);
    for mut ekf in feature_ekfs(|f| f) {
        for frame in 0..10 {
            ekf.estimate(&at(&clean, frame)).unwrap();
        }
        let mut bad = at(&clean, 10);
        bad.points[2].uv.x += 40.0;
        let e = ekf.estimate(&bad).unwrap();
        assert_eq!(ekf.last_update().gated, 1, "{}", ekf.name());
        assert_eq!(ekf.last_update().used, 3, "{}", ekf.name());
        assert!(pose_error(&e.c_from_o, &truth).0 < 1e-6, "{}", ekf.name());
        assert!(!ekf.last_update().reacquired, "{}: an outlier is not a wrong prediction", ekf.name());
    }
}

/// `Σ‖z_i − π(T P_i)‖² / σ²` over every LED of `obs` at `c_from_o`.
fn chi_square_of_all_leds(obs: &Observation, c_from_o: &Pose, sigma_px: f64) -> f64 {
    obs.points
        .iter()
        .map(|p| {
            let id = p.id.expect("labelled");
            let uv = k().project(&(c_from_o * target().points_in_object()[id as usize])).expect("in front");
            (p.uv - uv).norm_squared() / (sigma_px * sigma_px)
        })
        .sum()
}

#[test]
fn feature_filters_reacquire_when_a_jump_aliases_three_leds() {
    // Independent random poses at 0.5 px, one every 80 ms: no motion model holds, and a
    // prediction far from the frame can fit three LEDs by a wrong pose and gate the fourth. Every
    // pose a filter returns must explain all four LEDs at the noise it assumes (its χ² of 8
    // coordinates below 40, where χ²₈'s 99.9 % point is 26); the restart from LM PnP is what keeps
    // it so (without it one frame ends 22.9° from the truth with a χ² of 176).
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let frames: Vec<(Pose, Observation)> = (0..5000)
        .map(|frame| {
            let truth = random_c_from_o(&mut rng, 40.0);
            (truth, with_noise(&at(&observe(&k(), &target(), &truth), frame), 0.5, &mut rng))
        })
        .collect();
    for mut ekf in feature_ekfs(|f| f) {
        let mut reacquired = 0;
        for (frame, (truth, obs)) in frames.iter().enumerate() {
            let Ok(e) = ekf.estimate(obs) else { continue };
            reacquired += usize::from(ekf.last_update().reacquired);
            // at the noise the filter itself assumes: σ² + σ_m²
            let sigma = (0.25 + ekf.last_update().model_noise_px.powi(2)).sqrt();
            let chi2 = chi_square_of_all_leds(obs, &e.c_from_o, sigma);
            let rotation = pose_error(&e.c_from_o, truth).1.to_degrees();
            assert!(
                chi2 < 40.0,
                "{} frame {frame}: χ² {chi2:.1} over all LEDs at σ = {sigma:.2} px, {rotation:.1}° from the truth",
                ekf.name()
            );
        }
        assert!(reacquired > 0, "{}: the alias check was never exercised", ekf.name());
    }
}

#[test]
fn ekf_covariance_stays_symmetric_positive_definite_in_a_noisy_loop() {
    for mut ekf in feature_ekfs(|f| f) {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut c_from_o = Situation::new(0.0, 0.0, 0.6, 0.0, 0.0, 0.0).to_pose();
        let u = Twist::new(Vector3::new(0.01, 0.0, -0.05), Vector3::new(0.0, 0.0, 0.05));
        for frame in 0..500 {
            let obs = with_noise(&at(&observe(&k(), &target(), &c_from_o), frame), 1.0, &mut rng);
            ekf.estimate(&obs).unwrap();
            assert_eq!(ekf.covariance_is_spd(), Some(true), "{} frame {frame}", ekf.name());
            ekf.apply_camera_motion(&u, obs.stamp, 0.08);
            c_from_o = u.scaled(-1.0).exp(0.08) * c_from_o;
        }
    }
}

#[test]
fn cv_kalman_predicts_dropped_frames_along_the_motion() {
    // Constant camera twist, control input given: a prediction over a dropped frame lands on the truth.
    let u = Twist::new(Vector3::new(0.0, 0.02, 0.1), Vector3::new(0.0, 0.05, 0.0));
    let mut f = CvKalman::new();
    let mut c_from_o = Situation::new(0.0, 0.0, 1.0, 0.0, 0.0, 0.0).to_pose();
    assert!(f.predict(Timestamp(0)).is_none(), "nothing to predict before the first update");
    for frame in 0..10u64 {
        f.update(&PoseEstimate::from_pose(Timestamp(frame * 80_000_000), c_from_o)).unwrap();
        f.apply_camera_motion(&u, Timestamp(frame * 80_000_000), 0.08);
        c_from_o = u.scaled(-1.0).exp(0.08) * c_from_o;
    }
    let predicted = f.predict(Timestamp(10 * 80_000_000)).unwrap();
    assert!(pose_error(&predicted.c_from_o, &c_from_o).0 < 1e-6);
    // and its rate is the relative motion −U
    let rate = predicted.c_from_o_rate.unwrap();
    assert!((rate.to_vector() + u.to_vector()).norm() < 1e-6, "{rate:?}");
}

#[test]
fn every_estimator_reports_its_error_paths() {
    let truth = Situation::new(0.02, -0.01, 0.5, 10.0, -5.0, 20.0).to_pose();
    let clean = observe(&k(), &target(), &truth);
    let mut flat_points = target().points_in_object().to_vec();
    flat_points[3].z = flat_points[0].z;
    let flat = LedTarget::from_points(flat_points);
    let flat_obs = observe(&k(), &flat, &truth);
    let per_frame: Vec<(Box<dyn PoseEstimator>, Box<dyn PoseEstimator>)> = vec![
        (Box::new(Posit::new(k(), target())), Box::new(Posit::new(k(), flat.clone()))),
        (Box::new(LmPnp::new(k(), target())), Box::new(LmPnp::new(k(), flat.clone()))),
        (Box::new(FeatureEkf::new(k(), target())), Box::new(FeatureEkf::new(k(), flat.clone()))),
        (Box::new(iekf()), Box::new(FeatureEkf::iekf(k(), flat.clone()))),
        (Box::new(ukf()), Box::new(FeatureEkf::ukf(k(), flat.clone()))),
    ];
    for (mut e, mut on_flat) in per_frame {
        let name = e.name().to_owned();
        let mut few = clean.clone();
        few.points.truncate(3);
        assert!(
            matches!(e.estimate(&few), Err(EstimateError::TooFewPoints { required: 4, actual: 3 })),
            "{name}"
        );
        let mut nan = clean.clone();
        nan.points[0].uv.x = f64::NAN;
        assert!(matches!(e.estimate(&nan), Err(EstimateError::NonFinitePixel { index: 0 })), "{name}");
        assert!(matches!(on_flat.estimate(&flat_obs), Err(EstimateError::Degenerate { .. })), "{name}");
        let mut dup = clean.clone();
        dup.points[1].id = Some(0);
        assert!(matches!(e.estimate(&dup), Err(EstimateError::DuplicateLed { id: 0 })), "{name}");
    }
    // Points behind the camera: LM from a guess behind it, the EKF when its prediction is behind.
    let mut lm = LmPnp::new(k(), target());
    assert!(matches!(
        lm.estimate_from(&clean, &Pose::translation(0.0, 0.0, -1.0)),
        Err(EstimateError::PointBehindCamera { .. })
    ));
    for mut ekf in feature_ekfs(|f| f) {
        ekf.estimate(&at(&clean, 0)).unwrap();
        ekf.apply_camera_motion(
            &Twist::new(Vector3::new(0.0, 0.0, 10.0), Vector3::zeros()),
            Timestamp(0),
            0.08,
        );
        assert!(matches!(ekf.estimate(&at(&clean, 1)), Err(EstimateError::PointBehindCamera { .. })));
    }
    // A covariance of the wrong shape never reaches the filters: NaN poses are refused.
    let mut nan_pose = PoseEstimate::from_pose(Timestamp(0), truth);
    nan_pose.c_from_o.translation.z = f64::NAN;
    for mut f in filters() {
        assert!(f.update(&nan_pose).is_err(), "{}", f.name());
    }
    let _ = Vector6::<f64>::zeros();
}

#[test]
fn lm_not_converged_carries_its_best_pose() {
    let truth = Situation::new(0.0, 0.0, 0.9, 10.0, 20.0, -10.0).to_pose();
    let obs = with_noise(&observe(&k(), &target(), &truth), 0.5, &mut ChaCha8Rng::seed_from_u64(4));
    let far_guess = Twist::new(Vector3::new(0.05, -0.03, 0.2), Vector3::new(0.2, -0.1, 0.3)).exp(1.0) * truth;
    let mut lm = LmPnp::new(k(), target()).max_iterations(1);
    match lm.estimate_from(&obs, &far_guess) {
        Err(EstimateError::NotConverged { iterations: 1, best, rms_px }) => {
            let start = pose_error(&far_guess, &truth).0;
            let after = pose_error(&best.c_from_o, &truth).0;
            assert!(after < start, "one step improves the guess: {after} vs {start}");
            assert_eq!(best.reprojection_rms_px, rms_px);
        }
        other => panic!("expected NotConverged, got {other:?}"),
    }
}

/// One Gauss–Newton step of the iterated update is the EKF's update: the same pose and velocity
/// from the same prior (the EKF fuses the points one at a time, the iterated update in one
/// batch), the covariance moved to the corrected pose's tangent by the left Jacobian (the EKF
/// keeps it at the prediction's: a first-order difference, here below 1 %).
#[test]
fn one_iteration_of_the_iterated_update_is_the_ekf_update() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let truth = Situation::new(0.03, -0.02, 0.8, 5.0, -10.0, 10.0).to_pose();
    let (mut ekf, mut once) =
        (FeatureEkf::new(k(), target()), FeatureEkf::iekf(k(), target()).max_iterations(1));
    let u = Twist::new(Vector3::new(0.02, 0.0, -0.05), Vector3::new(0.0, 0.05, 0.0));
    let first = with_noise(&at(&observe(&k(), &target(), &truth), 0), 0.5, &mut rng);
    for f in [&mut ekf, &mut once] {
        f.estimate(&first).unwrap();
        f.apply_camera_motion(&u, first.stamp, 0.08);
    }
    let moved = u.scaled(-1.0).exp(0.08) * truth;
    let second = with_noise(&at(&observe(&k(), &target(), &moved), 1), 0.5, &mut rng);
    let (a, b) = (ekf.estimate(&second).unwrap(), once.estimate(&second).unwrap());
    let gap = Twist::log(&(a.c_from_o * b.c_from_o.inverse())).to_vector().amax();
    assert!(gap < 1e-12, "pose {gap}");
    let rate_gap = (a.c_from_o_rate.unwrap().to_vector() - b.c_from_o_rate.unwrap().to_vector()).amax();
    assert!(rate_gap < 1e-12, "velocity {rate_gap}");
    let (ca, cb) = (a.covariance.unwrap(), b.covariance.unwrap());
    let relative = (ca - cb).amax() / ca.amax();
    assert!(relative > 0.0 && relative < 1e-2, "covariance {relative}");
    assert_eq!((once.last_update().iterations, ekf.last_update().iterations), (1, 1));
    // the frame's NIS: the sequential sum equals the batch form
    let (na, nb) = (ekf.last_update().nis, once.last_update().nis);
    assert!((na - nb).abs() < 1e-9 * na.max(1.0), "NIS {na} vs {nb}");
}

/// With an uninformative prior (a process noise that forgets everything between frames) the
/// iterated update is the frame's own maximum-likelihood pose: LM started from it takes no
/// step, and LM from cold (POSIT) ends within its own relative-cost stop of it.
#[test]
fn the_iterated_update_with_an_uninformative_prior_is_the_frames_ml_pose() {
    let truth = Situation::new(0.02, 0.01, 1.0, 10.0, -10.0, 20.0).to_pose();
    let mut f = FeatureEkf::iekf(k(), target())
        .max_iterations(50)
        .update_tolerance(1e-12)
        .process_noise(pbvs_core::ProcessNoise::uniform(1e12));
    let mut lm = LmPnp::new(k(), target()).noise_fraction(0.0).step_tolerance(1e-14).max_iterations(200);
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let (mut to_minimum, mut to_cold) = (0.0f64, 0.0f64);
    for frame in 0..30 {
        let obs = with_noise(&at(&observe(&k(), &target(), &truth), frame), 0.5, &mut rng);
        let e = f.estimate(&obs).unwrap();
        if frame == 0 {
            continue; // the start is LM PnP's own
        }
        let polished = lm.estimate_from(&obs, &e.c_from_o).unwrap();
        to_minimum =
            to_minimum.max(Twist::log(&(e.c_from_o * polished.c_from_o.inverse())).to_vector().amax());
        let cold = lm.estimate(&obs).unwrap();
        to_cold = to_cold.max(Twist::log(&(e.c_from_o * cold.c_from_o.inverse())).to_vector().amax());
        assert!(f.last_update().iterations > 1, "frame {frame}");
    }
    assert!(to_minimum < 1e-9, "LM moves the iterated update's pose by {to_minimum}");
    assert!(to_cold < 5e-9, "LM from cold ends {to_cold} away");
}

/// The NEES of the EKF, the iterated EKF and the unscented filter over 400 seeds. At their
/// default tuning, in a world that moves as their model says (the target's own velocity drawn
/// from the filters' prior, 0.01 m/s and 0.01 rad/s per axis, white accelerations at the default
/// process noise, 0.5 px): once the noise estimate has settled (frame 40) the mean NEES lies in
/// χ²(6·400)/400's 95 % interval. At a static target the same default is conservative (it allows
/// a motion the target does not have), and a process noise that says the target is static makes
/// them consistent there: one density cannot be both, since any that lets the velocity wander
/// over-states the error of a target that does not move.
#[test]
fn feature_filters_are_consistent_where_the_world_follows_their_model() {
    use rand_distr::{Distribution, StandardNormal};
    let seeds = 400u32;
    // χ²(6·400)/400 has mean 6 and standard deviation √(12/400)
    let half = 1.96 * (12.0f64 / f64::from(seeds)).sqrt();
    let (lo, hi) = (6.0 - half, 6.0 + half);
    for make in [|| FeatureEkf::new(k(), target()), iekf as fn() -> FeatureEkf, ukf] {
        let name = make().name().to_owned();
        // (whether the world moves, the filters' process-noise density: `None` is the default).
        // At a static target the filters are consistent once their model says it is static: a
        // density of 10⁻¹⁴ (any that lets the velocity wander makes them conservative there: 5.4
        // at 10⁻⁶, 5.6 at 10⁻⁸), the default velocity prior (its 0.01 m/s allows a motion the data
        // rule out by frame 40).
        for (moving, density) in [(true, None), (false, None), (false, Some(1e-14))] {
            let (mut start, mut settled) = (0.0, 0.0);
            for seed in 0..seeds {
                let mut f = make();
                if let Some(density) = density {
                    f = f.process_noise(pbvs_core::ProcessNoise::uniform(density));
                }
                let mut rng = ChaCha8Rng::seed_from_u64(5000 + u64::from(seed));
                let mut normal = || -> f64 { StandardNormal.sample(&mut rng) };
                let q = pbvs_core::ProcessNoise::default();
                let mut w = if moving { Vector6::from_fn(|_, _| 0.01 * normal()) } else { Vector6::zeros() };
                let mut c_from_o = Situation::new(0.0, 0.0, 0.8, 5.0, 0.0, 10.0).to_pose();
                for frame in 0..41u64 {
                    let mut noise_rng = ChaCha8Rng::seed_from_u64(u64::from(seed) * 1000 + frame);
                    let obs =
                        with_noise(&at(&observe(&k(), &target(), &c_from_o), frame), 0.5, &mut noise_rng);
                    let e = f.estimate(&obs).unwrap();
                    let d = Twist::log(&(c_from_o * e.c_from_o.inverse())).to_vector();
                    let nees = (d.transpose() * e.covariance.unwrap().try_inverse().unwrap() * d)[(0, 0)];
                    match frame {
                        0 => start += nees / f64::from(seeds),
                        40 => settled += nees / f64::from(seeds),
                        _ => {}
                    }
                    c_from_o = pbvs_core::twist_from_vector(&w).exp(0.08) * c_from_o;
                    if moving {
                        for i in 0..6 {
                            let psd = if i < 3 { q.linear_psd } else { q.angular_psd };
                            w[i] += (psd * 0.08).sqrt() * normal();
                        }
                    }
                }
            }
            match (moving, density) {
                (true, _) => {
                    // The start is LM PnP's covariance (5.65 here), not inflated by the noise
                    // estimate: it was 4.4 when the first frame's 2-dof residual set the model
                    // noise whenever it exceeded σ², noise or not.
                    assert!((0.9 * lo..hi).contains(&start), "{name}: NEES {start} at the start");
                    assert!((lo..hi).contains(&settled), "{name}: NEES {settled} at frame 40, [{lo}, {hi}]");
                }
                (false, None) => {
                    assert!(settled < lo, "{name}: NEES {settled} at a static target: conservative");
                }
                (false, Some(q)) => {
                    assert!(
                        (lo..hi).contains(&settled),
                        "{name}: NEES {settled} at a static target, q = {q}"
                    );
                }
            }
        }
    }
}
