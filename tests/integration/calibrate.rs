//! Calibration from the simulator's own servo runs: the injected LED, hand-eye, stamp and focal
//! errors come back within their reported uncertainty, and a loop given the calibrated models
//! servos like one with the true models.

use pbvs_calibrate::{CalibrationOptions, Log, calibrate};
use pbvs_control::Episode;
use pbvs_core::{Observation, Situation, Timestamp, Twist};
use pbvs_lab::{CalibrationConfig, Scenario};

/// A servo run towards `desired` with every injected error; images stamped 60 ms late.
fn scenario(desired: Situation, seed: u64) -> Scenario {
    let mut s = Scenario::experiment_1();
    s.desired = desired;
    s.iterations = 120;
    s.sensor.noise_px = 0.5;
    s.sensor.seed = seed;
    s.sensor.led_model_error_mm = 1.0;
    s.sensor.focal_error = 0.02;
    s.sensor.stamp_delay_ms = 60.0;
    s.robot.hand_eye_translation_mm = [3.0, -3.0, 0.0];
    s.robot.hand_eye_rotation_deg = [1.8, -1.8, 1.8];
    s
}

fn log_of(episode: &Episode) -> (Vec<Observation>, Vec<(Timestamp, Twist)>) {
    let steps = episode.steps.iter().filter(|s| !s.repeated_image);
    let observations = steps.map(|s| s.observation.clone()).collect();
    let twists = episode.steps.iter().map(|s| (s.command_stamp, s.twist)).collect();
    (observations, twists)
}

/// Runs `s`, and calibrates its log with `options`.
fn calibrated_from_run(s: &Scenario, options: &CalibrationOptions) -> pbvs_calibrate::Calibration {
    let (observations, twists) = log_of(&s.build().unwrap().run(s.stop_rule()));
    let log = Log { observations: &observations, twists: &twists };
    let c = calibrate(&[log], s.intrinsics(), &s.target_model(), options).unwrap();
    assert!(c.unexcited.is_empty(), "{:?}", c.unexcited);
    c
}

/// k1 and k2 within 4σ of `truth`.
fn assert_lens(c: &pbvs_calibrate::Calibration, truth: [f64; 2]) {
    let sd = c.radial_distortion_std.unwrap();
    for i in 0..2 {
        let (est, sd) = (c.radial_distortion[i], sd[i]);
        assert!((est - truth[i]).abs() < 4.0 * sd, "k{}: {est} ± {sd} against {}", i + 1, truth[i]);
    }
}

const GOALS: [Situation; 3] = [
    Situation::new(0.0, 0.0, 1.2, 15.0, -15.0, -30.0),
    Situation::new(0.05, -0.03, 0.9, -20.0, 10.0, 15.0),
    Situation::new(-0.04, 0.04, 1.0, 10.0, 20.0, -10.0),
];

#[test]
fn three_servo_runs_calibrate_the_simulated_errors() {
    let runs: Vec<_> = GOALS
        .iter()
        .map(|g| {
            // One physical target: the simulator draws its LED error from the sensor seed, so the
            // runs share it (and, frame by frame, their noise values, at different poses).
            let s = scenario(*g, 20);
            log_of(&s.build().unwrap().run(s.stop_rule()))
        })
        .collect();
    let logs: Vec<Log<'_>> = runs.iter().map(|(o, t)| Log { observations: o, twists: t }).collect();
    let s = scenario(GOALS[0], 20);
    let options = CalibrationOptions { intrinsics: true, ..CalibrationOptions::default() };
    let c = calibrate(&logs, s.intrinsics(), &s.target_model(), &options).unwrap();
    // the time offset: images stamped 60 ms after their exposure
    let z_tau = (c.time_offset_s - 0.060) / c.time_offset_std_s;
    assert!(z_tau.abs() < 4.0, "τ {} ms ± {}", c.time_offset_s * 1e3, c.time_offset_std_s * 1e3);
    // the hand-eye error, as the simulator applies it
    let truth = s.robot.model().hand_eye_error;
    let he = Twist::log(&(c.hand_eye * truth.inverse())).to_vector();
    for i in 0..6 {
        assert!(he[i].abs() < 4.0 * c.hand_eye_std[i], "hand-eye {i}: {} ± {}", he[i], c.hand_eye_std[i]);
    }
    // the focal lengths, 2 % long
    let fx = s.intrinsics().fx * 1.02;
    let sd = c.intrinsics_std.unwrap();
    assert!((c.intrinsics.fx - fx).abs() < 4.0 * sd[0], "fx {} ± {} against {fx}", c.intrinsics.fx, sd[0]);
    // the fit: the calibrated models explain the pixels to the noise, the nominal ones do not
    assert!(
        c.reprojection_rms_px < 0.75 && c.nominal_rms_px > 2.0,
        "{} / {}",
        c.reprojection_rms_px,
        c.nominal_rms_px
    );

    // The same servo run with the calibrated models: its path is back to the error-free one's.
    let mut calibrated = scenario(GOALS[0], 20);
    let (roll, pitch, yaw) = c.hand_eye.rotation.euler_angles();
    let t = c.hand_eye.translation.vector * 1e3;
    calibrated.calibration = CalibrationConfig {
        leds_m: Some(c.leds.iter().map(|p| [p.x, p.y, p.z]).collect()),
        fx_px: Some(c.intrinsics.fx),
        fy_px: Some(c.intrinsics.fy),
        cx_px: Some(c.intrinsics.cx),
        cy_px: Some(c.intrinsics.cy),
        hand_eye_translation_mm: [t.x, t.y, t.z],
        hand_eye_rotation_deg: [roll.to_degrees(), pitch.to_degrees(), yaw.to_degrees()],
        stamp_offset_ms: c.time_offset_s * 1e3,
        radial_distortion: [0.0; 2],
    };
    calibrated.iterations = 300;
    let mut nominal = calibrated.clone();
    nominal.calibration = CalibrationConfig::default();
    let final_error = |s: &Scenario| {
        let e = s.build().unwrap().run(s.stop_rule());
        e.final_true_state.unwrap().x.norm()
    };
    let (with, without) = (final_error(&calibrated), final_error(&nominal));
    assert!(with < 2e-3 && without > 2.0 * with, "final error {with} m calibrated, {without} m nominal");
}

/// `controller.calibration_motion` (`pbvs run --calibration-motion`): one run through the goals
/// about the desired pose excites every parameter, the lens's radial distortion included, and
/// gives each injected error back.
#[test]
fn the_calibration_motion_excites_every_parameter() {
    let mut s = scenario(Situation::new(0.0, 0.0, 1.0, 10.0, -10.0, -20.0), 3);
    s.iterations = 300;
    s.controller.calibration_motion = true;
    s.sensor.radial_distortion = [-0.15, 0.05];
    let options = CalibrationOptions { intrinsics: true, distortion: true, ..CalibrationOptions::default() };
    let c = calibrated_from_run(&s, &options);
    assert!(
        ((c.time_offset_s - 0.060) / c.time_offset_std_s).abs() < 4.0,
        "τ {} ± {}",
        c.time_offset_s,
        c.time_offset_std_s
    );
    let he = Twist::log(&(c.hand_eye * s.robot.model().hand_eye_error.inverse())).to_vector();
    for i in 0..6 {
        assert!(he[i].abs() < 4.0 * c.hand_eye_std[i], "hand-eye {i}: {} ± {}", he[i], c.hand_eye_std[i]);
    }
    let sd = c.intrinsics_std.unwrap();
    for (est, truth, sd) in [
        (c.intrinsics.fx, s.intrinsics().fx * 1.02, sd[0]),
        (c.intrinsics.fy, s.intrinsics().fy * 1.02, sd[1]),
    ] {
        assert!((est - truth).abs() < 4.0 * sd, "focal {est} ± {sd} against {truth}");
    }
    // the lens: the legs that move the target's image half-way to the corners excite k1 and k2
    assert_lens(&c, [-0.15, 0.05]);
    assert!(c.radial_distortion_std.unwrap()[0] < 0.03, "k1 pinned to {:?}", c.radial_distortion_std);
    // the goals were checked to keep the target in view
    assert_eq!(s.calibration_goals().len(), 5);
    assert!(s.validate().is_ok());
}

/// A lens with radial distortion and a goal that puts the target off-centre: the calibration
/// motion pins k1 and k2, and the loop that takes them out of the points ends within 1 cm,
/// where the one with the pinhole model ends centimetres away (the lens bends the measured pose).
#[test]
fn a_calibrated_lens_brings_an_off_centre_goal_back() {
    let mut s = Scenario::experiment_1();
    s.desired = Situation::new(0.25, 0.18, 1.0, 0.0, 0.0, 0.0);
    s.iterations = 300;
    s.sensor.noise_px = 0.5;
    s.sensor.seed = 4;
    s.sensor.radial_distortion = [-0.15, 0.05];
    s.controller.calibration_motion = true;
    let c =
        calibrated_from_run(&s, &CalibrationOptions { distortion: true, ..CalibrationOptions::default() });
    assert_lens(&c, [-0.15, 0.05]);
    s.controller.calibration_motion = false;
    let final_error = |radial: [f64; 2]| {
        let mut run = s.clone();
        run.calibration = CalibrationConfig { radial_distortion: radial, ..CalibrationConfig::default() };
        let e = run.build().unwrap().run(run.stop_rule());
        e.final_true_state.unwrap().x.norm()
    };
    let (with, without) = (final_error(c.radial_distortion), final_error([0.0; 2]));
    assert!(with < 0.01 && without > 2.0 * with, "final error {with} m with the lens, {without} m without");
}

/// `pbvs evaluate --config` with the `[calibration]` `pbvs calibrate` wrote: a log recorded with
/// every injected error (60 ms late stamps, a 2 % focal error, 1 mm LEDs, a 3 mm / 3° hand-eye)
/// replays through the calibrated models, and the estimators' errors against the truth fall by
/// more than half.
#[test]
fn evaluate_applies_the_calibration_calibrate_wrote() {
    let dir = std::env::temp_dir().join(format!("pbvs-evaluate-config-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let log = dir.join("errors.mcap");
    let mut s = scenario(GOALS[0], 20);
    s.controller.calibration_motion = true;
    s.iterations = 300;
    let outputs = pbvs_lab::run::Outputs { record: Some(log.clone()), ..Default::default() };
    pbvs_lab::run::run(&s, &outputs, &|| false).unwrap();
    let options = pbvs_lab::calibrate::Options {
        logs: vec![log.clone()],
        input: pbvs_lab::logs::LogInput::default(),
        calibration: CalibrationOptions { intrinsics: true, ..CalibrationOptions::default() },
        out: None,
    };
    let calibrated = pbvs_lab::calibrate::run(&options).unwrap().scenario.calibration;
    let median = |calibration: Option<CalibrationConfig>| {
        let options = pbvs_lab::evaluate::Options {
            estimators: vec![pbvs_lab::EstimatorKind::Lm, pbvs_lab::EstimatorKind::Ekf],
            filters: vec![pbvs_lab::FilterKind::None],
            smoother: false,
            calibration,
            ..pbvs_lab::evaluate::Options::default()
        };
        let rows = pbvs_lab::evaluate::evaluate_log(&log, &options, &mut Vec::new(), &mut |_| {}).unwrap();
        rows.iter().map(|r| r.translation_error_m.unwrap().median).collect::<Vec<_>>()
    };
    let (nominal, with) = (median(None), median(Some(calibrated)));
    // Measured: LM 31 → 11 mm, EKF 33 → 10 mm. What is left is mostly the calibrated principal
    // point ((380, 293) px for a true (384, 288)), which one run's motion confounds with the pose.
    for (n, c) in nominal.iter().zip(&with) {
        assert!(*n > 0.02 && *c < 0.5 * n, "median error {n} m nominal, {c} m calibrated");
    }
}
