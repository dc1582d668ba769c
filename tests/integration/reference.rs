//! The smoother as a reference for logs without ground truth, checked on every shipped servo log
//! with noise and truth: scored against the smoother, every estimator × filter row's median
//! errors are within 6 % of its errors against the truth (13 % on the occlusion log, where the
//! smoother sees as few LEDs as the estimators for 40 frames), and rows the truth tells apart
//! (by more than 30 %) are ranked alike. These are the figures the README states.
//! With the filters' own motion prior the EKF was flattered by up to 47 % (the reference shared
//! its smoothing); the reference keeps the stiffest prior the pixels accept instead.

use std::path::PathBuf;

use pbvs_lab::evaluate::{
    EvaluationRow, Options, ReferenceChoice, ReferenceKind, SMOOTHER_ROW, evaluate_log,
};

fn rows(log: &str, reference: ReferenceChoice) -> Vec<EvaluationRow> {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../datasets/data").join(log);
    let options = Options { reference, ..Options::default() };
    let rows = evaluate_log(&path, &options, &mut Vec::new(), &mut |_| {}).unwrap();
    rows.into_iter().filter(|r| r.estimator != SMOOTHER_ROW.0).collect()
}

#[test]
fn scored_against_the_smoother_the_rows_match_their_scores_against_the_truth() {
    // The ranking is checked between rows the truth tells apart by more than 2 × 15 %.
    const TOLERANCE: f64 = 0.15;
    // Measured on these logs: within ±4.8 % on the three whose LEDs stay in view, −12.6 % at
    // worst on occlusion.mcap (LM + CV Kalman).
    for (log, bound) in [
        ("exp1-0.5px.mcap", 0.06),
        ("exp2-0.5px.mcap", 0.06),
        ("unlabeled.mcap", 0.06),
        ("occlusion.mcap", 0.13),
    ] {
        let truth = rows(log, ReferenceChoice::Truth);
        let smoother = rows(log, ReferenceChoice::Smoother);
        assert_eq!(truth.len(), 6);
        let median =
            |r: &EvaluationRow| (r.translation_error_m.unwrap().median, r.rotation_error_deg.unwrap().median);
        for (t, s) in truth.iter().zip(&smoother) {
            assert_eq!((t.reference, s.reference), (ReferenceKind::Truth, ReferenceKind::Smoother));
            assert!(s.reference_std.is_some(), "the reference's own uncertainty is given");
            let ((tt, tr), (st, sr)) = (median(t), median(s));
            for (what, a, b) in [("translation", tt, st), ("rotation", tr, sr)] {
                assert!(
                    (b / a - 1.0).abs() <= bound,
                    "{log} {}+{}: {what} {b:.3e} against the smoother, {a:.3e} against the truth",
                    t.estimator,
                    t.filter
                );
            }
        }
        for i in 0..truth.len() {
            for j in 0..truth.len() {
                let (a, b) = (median(&truth[i]).0, median(&truth[j]).0);
                if a < b / (1.0 + 2.0 * TOLERANCE) {
                    assert!(
                        median(&smoother[i]).0 < median(&smoother[j]).0,
                        "{log}: {}+{} ranks below {}+{} against the smoother",
                        truth[i].estimator,
                        truth[i].filter,
                        truth[j].estimator,
                        truth[j].filter
                    );
                }
            }
        }
    }
}

/// A robot that does not execute its twists exactly (a 40 ms first-order actuator lag) must not
/// get a reference stiffer than its twists are true: the prior ladder stops where the prior's
/// normalised χ² starts to rise, and the smoother's errors against the truth stay within its
/// own stated uncertainty. (Kept at the stiffest prior, q = 1e-10, the reference is biased.)
#[test]
fn a_robot_that_lags_its_twists_gets_a_reference_within_its_own_uncertainty() {
    use pbvs_core::Timestamp;
    use pbvs_lab::{Scenario, evaluate};

    let mut scenario = Scenario::experiment(1).unwrap();
    scenario.sensor.noise_px = 0.5;
    scenario.sensor.seed = 11;
    scenario.robot.actuator_lag_ms = 40.0;
    scenario.iterations = 200;
    let run = scenario.build().unwrap().run(scenario.stop_rule());
    let log = pbvs_datasets::Episode {
        intrinsics: Some(scenario.intrinsics()),
        target: Some(scenario.target_model()),
        observations: run.steps.iter().map(|s| s.observation.clone()).collect(),
        twists: run.steps.iter().map(|s| (Timestamp(s.observation.stamp.0), s.twist)).collect(),
        ..Default::default()
    };
    let k = log.intrinsics.unwrap();
    let reference = evaluate::reference_with_progress(
        &log,
        Some(pbvs_smoother::Smoother::new(k, log.target.clone().unwrap())),
        ReferenceChoice::Smoother,
        &mut |_, _| {},
    );
    let smoothed = reference.smoothed.as_ref().unwrap();
    let q = reference.prior_q.unwrap();
    assert!(q > 1e-10, "the ladder went to the stiffest prior, {q:e}, on twists that are not the motion");
    let (mut t_err, mut r_err, mut t_std, mut r_std) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for (f, o) in smoothed.frames.iter().zip(&log.observations) {
        let truth = o.ground_truth_c_from_o.unwrap();
        t_err.push((f.c_from_o.translation.vector - truth.translation.vector).norm());
        r_err.push(f.c_from_o.rotation.angle_to(&truth.rotation));
        t_std.push(f.translation_std_m.unwrap());
        r_std.push(f.rotation_std_rad.unwrap());
    }
    let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
    // The RMS error against the truth within 1.5× the RMS predicted radius (a reference with its
    // uncertainty right gives about 1; biased by a prior that is too stiff, several).
    assert!(
        rms(&t_err) < 1.5 * rms(&t_std),
        "translation {:.3e} m vs σ {:.3e} m (q {q:e})",
        rms(&t_err),
        rms(&t_std)
    );
    assert!(
        rms(&r_err) < 1.5 * rms(&r_std),
        "rotation {:.3e} rad vs σ {:.3e} rad (q {q:e})",
        rms(&r_err),
        rms(&r_std)
    );
}

/// The static logs hold independent random poses: evaluate says that temporal filters do not
/// apply and leaves them out of its default table (their CV-Kalman rows showed 175–574 mm
/// median errors and a "lag" at the edge of its search, with no word why), shows them when
/// asked; no servo log is taken for independent frames.
#[test]
fn independent_frames_are_named_and_their_temporal_rows_left_out_by_default() {
    let data = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../datasets/data");
    let evaluate = |log: &str, parts_chosen: bool| {
        let options = Options { parts_chosen, ..Options::default() };
        let mut warnings = Vec::new();
        let rows = evaluate_log(&data.join(log), &options, &mut warnings, &mut |_| {}).unwrap();
        let independent = warnings.iter().any(|w| w.contains("independent poses"));
        (rows, independent)
    };
    for log in ["static-0.1px.mcap", "static-0.5px.mcap", "static-1px.mcap"] {
        let (rows, independent) = evaluate(log, false);
        assert!(independent, "{log}");
        let combos: Vec<_> = rows.iter().map(|r| (r.estimator.as_str(), r.filter.as_str())).collect();
        assert_eq!(combos, [("posit", "none"), ("lm", "none")], "{log}");
        let (rows, independent) = evaluate(log, true);
        assert!(independent && rows.len() == 6, "{log}: {} rows", rows.len());
    }
    for log in [
        "exp1-0px.mcap",
        "exp1-0.5px.mcap",
        "exp2-0px.mcap",
        "exp2-0.5px.mcap",
        "occlusion.mcap",
        "unlabeled.mcap",
    ] {
        let (rows, independent) = evaluate(log, false);
        assert!(!independent && rows.len() == 7, "{log}: {} rows", rows.len());
    }
}
