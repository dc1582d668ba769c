//! The batch smoother: exactness without noise, accuracy beyond the causal estimators with it,
//! occlusion, outliers, unlabeled LEDs and every input error.

use pbvs_core::{
    LedTarget, Observation, PinholeIntrinsics, Pose, PoseEstimator, Timestamp, Twist, nalgebra::Point2,
};
use pbvs_estimators::{FeatureEkf, LmPnp, ProcessNoise};
use pbvs_lab::Scenario;
use pbvs_smoother::{Smoother, SmootherError, Trajectory, TwistVerdict};

use crate::support::pose_error;

/// A closed-loop run of experiment `n` (POSIT + the non-linear law): the frames it saw, with
/// their ground truth, and the twists it commanded.
fn run(n: u8, noise_px: f64, seed: u64, iterations: usize) -> (Vec<Observation>, Vec<Twist>) {
    let mut scenario = Scenario::experiment(n).unwrap();
    scenario.sensor.noise_px = noise_px;
    scenario.sensor.seed = seed;
    scenario.iterations = iterations;
    let episode = scenario.build().unwrap().run(scenario.stop_rule());
    episode.steps.iter().map(|s| (s.observation.clone(), s.twist)).unzip()
}

fn smoother() -> Smoother {
    Smoother::new(PinholeIntrinsics::default(), LedTarget::tetrahedron(0.1))
}

/// RMS translation (m) and rotation (rad) error of `poses` against the frames' ground truth.
fn rms_error(frames: &[Observation], poses: &[Option<Pose>]) -> (f64, f64) {
    let (mut t, mut r, mut n) = (0.0, 0.0, 0.0);
    for (f, p) in frames.iter().zip(poses) {
        if let (Some(p), Some(truth)) = (p, f.ground_truth_c_from_o) {
            let (dt, dr) = pose_error(p, &truth);
            t += dt * dt;
            r += dr * dr;
            n += 1.0;
        }
    }
    ((t / n).sqrt(), (r / n).sqrt())
}

fn smoothed(t: &Trajectory) -> Vec<Option<Pose>> {
    t.frames.iter().map(|f| Some(f.c_from_o)).collect()
}

fn per_frame_lm(frames: &[Observation]) -> Vec<Option<Pose>> {
    let mut lm = LmPnp::new(PinholeIntrinsics::default(), LedTarget::tetrahedron(0.1));
    frames.iter().map(|f| lm.estimate(f).ok().map(|e| e.c_from_o)).collect()
}

fn causal_ekf(frames: &[Observation], twists: &[Twist]) -> Vec<Option<Pose>> {
    let mut ekf =
        FeatureEkf::new(PinholeIntrinsics::default(), LedTarget::tetrahedron(0.1)).pixel_std_px(0.5);
    let mut out = Vec::new();
    for (i, f) in frames.iter().enumerate() {
        out.push(ekf.estimate(f).ok().map(|e| e.c_from_o));
        if let Some(next) = frames.get(i + 1) {
            ekf.apply_camera_motion(&twists[i], f.stamp, next.stamp.as_secs() - f.stamp.as_secs());
        }
    }
    out
}

#[test]
fn noise_free_log_is_reproduced_exactly() {
    let (frames, twists) = run(1, 0.0, 0, 200);
    let t = smoother().smooth(&frames, Some(&twists)).unwrap();
    assert_eq!(t.frames.len(), frames.len());
    for (f, s) in frames.iter().zip(&t.frames) {
        let (dt, dr) = pose_error(&s.c_from_o, &f.ground_truth_c_from_o.unwrap());
        assert!(dt < 1e-9 && dr < 1e-9, "frame at {:?}: {dt} m, {dr} rad", f.stamp);
        assert!(s.velocity.to_vector().norm() < 1e-7, "a static target has no velocity: {:?}", s.velocity);
        assert!(s.reprojection_rms_px.unwrap() < 1e-6);
    }
    assert!(t.converged);
}

#[test]
fn smoother_beats_every_causal_estimator_on_noisy_logs() {
    for (n, seed) in [(1, 1), (2, 2), (1, 7)] {
        let (frames, twists) = run(n, 0.5, seed, 200);
        let t = smoother().smooth(&frames, Some(&twists)).unwrap();
        assert!(t.converged && t.final_cost < t.initial_cost);
        let (st, sr) = rms_error(&frames, &smoothed(&t));
        let (lt, lr) = rms_error(&frames, &per_frame_lm(&frames));
        let (et, er) = rms_error(&frames, &causal_ekf(&frames, &twists));
        // Same motion model and noise as the EKF, but every frame's pose is fixed by the pixels
        // of the past and the future: below the EKF (which sees the past only) and well below
        // single-frame LM (the ML pose of one frame). Measured: 0.21–0.34 × LM, 0.4–0.6 × EKF.
        assert!(
            st < 0.5 * lt && sr < 0.5 * lr,
            "exp {n}: smoother {st:.2e} m {sr:.2e} rad, LM {lt:.2e} m {lr:.2e} rad"
        );
        assert!(st < et && sr < er, "exp {n}: smoother {st:.2e} m {sr:.2e} rad, EKF {et:.2e} m {er:.2e} rad");
        // The target is static, so a tighter motion prior is a truer one: the error falls with q.
        let with_q = |q: f64| {
            let t = smoother().process_noise(ProcessNoise { linear_psd: q, angular_psd: q });
            rms_error(&frames, &smoothed(&t.smooth(&frames, Some(&twists)).unwrap()))
        };
        let (loose, tight) = (with_q(1e-2), with_q(1e-8));
        assert!(loose.0 > st && st > tight.0, "exp {n}: {loose:?} {st} {tight:?}");
        assert!(loose.1 > sr && sr > tight.1, "exp {n}: {loose:?} {sr} {tight:?}");
    }
}

#[test]
fn without_the_commanded_twists_the_velocity_states_carry_the_camera_motion() {
    let (frames, twists) = run(1, 0.5, 1, 200);
    let q = ProcessNoise { linear_psd: 1e-2, angular_psd: 1e-2 };
    let t = smoother().process_noise(q).smooth(&frames, None).unwrap();
    let (st, sr) = rms_error(&frames, &smoothed(&t));
    let (lt, lr) = rms_error(&frames, &per_frame_lm(&frames));
    assert!(st < 0.5 * lt && sr < 0.5 * lr, "smoother {st:.2e} m {sr:.2e} rad, LM {lt:.2e} m {lr:.2e} rad");
    // The velocity states are then the target's motion relative to the camera: −U.
    let k = 20;
    let rate = t.frames[k].velocity.to_vector() + twists[k].to_vector();
    assert!(rate.norm() < 0.1 * twists[k].to_vector().norm(), "w + U = {rate}");
}

#[test]
fn occluded_frames_are_bridged_by_the_motion_prior() {
    let (mut frames, twists) = run(1, 0.5, 1, 200);
    for (i, f) in frames.iter_mut().enumerate() {
        match i {
            40..60 => f.points.truncate(2),
            60..70 => f.points.clear(),
            _ => {}
        }
    }
    let t = smoother().smooth(&frames, Some(&twists)).unwrap();
    assert_eq!(t.frames[45].points_used, 2);
    assert_eq!(t.frames[65].points_used, 0);
    assert_eq!(t.frames[65].reprojection_rms_px, None);
    let occluded: Vec<Option<Pose>> =
        t.frames.iter().enumerate().map(|(i, f)| (40..70).contains(&i).then_some(f.c_from_o)).collect();
    let (ot, or) = rms_error(&frames, &occluded);
    // Bridged from both sides on the executed twists, the 30 frames where LM cannot even run are
    // known better than LM knows a frame with all 4 LEDs (measured: 0.29 and 0.21 ×).
    let (lt, lr) = rms_error(&frames, &per_frame_lm(&frames));
    assert!(
        ot < 0.5 * lt && or < 0.5 * lr,
        "occluded {ot:.2e} m {or:.2e} rad, LM on full frames {lt:.2e} m {lr:.2e} rad"
    );
}

#[test]
fn huber_loss_keeps_an_outlier_from_bending_the_trajectory() {
    let (frames, twists) = run(1, 0.5, 1, 120);
    let clean = smoother().smooth(&frames, Some(&twists)).unwrap();
    let mut corrupted = frames.clone();
    corrupted[50].points[0].uv.x += 60.0;
    let robust = smoother().smooth(&corrupted, Some(&twists)).unwrap();
    let plain = smoother().huber(None).smooth(&corrupted, Some(&twists)).unwrap();
    let shift = |t: &Trajectory| pose_error(&t.frames[50].c_from_o, &clean.frames[50].c_from_o).0;
    assert!(
        shift(&robust) < 0.25 * shift(&plain),
        "robust {:.2e} m, plain {:.2e} m",
        shift(&robust),
        shift(&plain)
    );
}

#[test]
fn unlabeled_leds_are_labelled_and_give_the_same_trajectory() {
    let (frames, twists) = run(1, 0.5, 1, 80);
    let labelled = smoother().smooth(&frames, Some(&twists)).unwrap();
    let stripped: Vec<Observation> = frames
        .iter()
        .map(|f| {
            let mut f = f.clone();
            f.points.reverse();
            f.points.iter_mut().for_each(|p| p.id = None);
            f
        })
        .collect();
    let prior = frames[0].ground_truth_c_from_o;
    let t = smoother().label_prior(prior).smooth(&stripped, Some(&twists)).unwrap();
    assert_eq!(t.unlabelled_frames, 0);
    for (a, b) in t.frames.iter().zip(&labelled.frames) {
        let (dt, dr) = pose_error(&a.c_from_o, &b.c_from_o);
        assert!(dt < 1e-9 && dr < 1e-9);
    }
}

#[test]
fn unusable_points_are_left_out_and_counted() {
    let (mut frames, twists) = run(1, 0.5, 1, 40);
    frames[3].points[1].uv = Point2::new(f64::NAN, 10.0);
    frames[5].points[2].id = Some(17);
    let dup = frames[7].points[0];
    frames[7].points.push(dup);
    let t = smoother().smooth(&frames, Some(&twists)).unwrap();
    // NaN: 1; unknown id: 1; a repeated id: both copies.
    assert_eq!(t.skipped_points, 4);
    assert_eq!(t.frames[3].points_used, 3);
    assert_eq!(t.frames[7].points_used, 3);
    // Exactly the fit of the same frames with those points removed by hand.
    let mut by_hand = frames.clone();
    by_hand[3].points.remove(1);
    by_hand[5].points.remove(2);
    by_hand[7].points.retain(|p| p.id != Some(dup.id.unwrap()));
    let reference = smoother().smooth(&by_hand, Some(&twists)).unwrap();
    assert_eq!(reference.skipped_points, 0);
    for (a, b) in t.frames.iter().zip(&reference.frames) {
        assert_eq!(a.c_from_o, b.c_from_o);
    }
}

#[test]
fn bad_input_gives_typed_errors() {
    let (frames, twists) = run(1, 0.5, 1, 10);
    let s = smoother();
    assert_eq!(s.smooth(&[], None), Err(SmootherError::Empty));
    assert_eq!(
        s.smooth(&frames, Some(&twists[..5])),
        Err(SmootherError::TwistCount { frames: 10, twists: 5 })
    );
    let mut bad = twists.clone();
    bad[4].linear.x = f64::INFINITY;
    assert_eq!(s.smooth(&frames, Some(&bad)), Err(SmootherError::NonFiniteTwist { frame: 4 }));
    let mut repeated = frames.clone();
    repeated[6].stamp = repeated[5].stamp;
    assert_eq!(s.smooth(&repeated, Some(&twists)), Err(SmootherError::NonIncreasingStamp { frame: 6 }));
    let mut few = frames.clone();
    few.iter_mut().for_each(|f| f.points.truncate(3));
    assert_eq!(s.smooth(&few, Some(&twists)), Err(SmootherError::NoInitialPose));
    assert!(matches!(
        smoother().pixel_std_px(Some(0.0)).smooth(&frames, None),
        Err(SmootherError::InvalidSetting(_))
    ));
    let q = ProcessNoise { linear_psd: f64::NAN, angular_psd: 1.0 };
    assert!(matches!(
        smoother().process_noise(q).smooth(&frames, None),
        Err(SmootherError::InvalidSetting(_))
    ));
    // One frame: no prior, just that frame's ML pose.
    let one = smoother().smooth(&frames[..1], None).unwrap();
    let (dt, _) = pose_error(&one.frames[0].c_from_o, &frames[0].ground_truth_c_from_o.unwrap());
    assert!(dt < 5e-3);
    let _ = Timestamp(0);
}

#[test]
fn windows_match_the_whole_log_smoother() {
    // A long log is solved in windows with overlaps, so the memory is one window's. On a
    // 3000-frame servo run at 0.5 px, windows of 1000 frames give the poses of the whole-log
    // solution to within the bounds below (measured: 1.6e-9 m / 1.3e-6 rad with 50 frames of
    // overlap, 1.2e-12 m / 9.6e-10 rad with 100, 2e-16 m / 9e-16 rad with 200, the default).
    let (frames, twists) = run(2, 0.5, 17, 3000);
    let whole = smoother().window_frames(10_000).smooth(&frames, Some(&twists)).unwrap();
    assert_eq!(whole.windows, 1);
    for (overlap, bound_m, bound_rad) in [(50, 1e-8, 1e-5), (100, 1e-11, 1e-8), (200, 1e-14, 1e-13)] {
        let windowed =
            smoother().window_frames(1000).overlap_frames(overlap).smooth(&frames, Some(&twists)).unwrap();
        assert_eq!(windowed.windows, 3);
        let (mut dt, mut dr) = (0.0f64, 0.0f64);
        for (a, b) in whole.frames.iter().zip(&windowed.frames) {
            let (t, r) = pose_error(&a.c_from_o, &b.c_from_o);
            dt = dt.max(t);
            dr = dr.max(r);
        }
        assert!(
            dt < bound_m && dr < bound_rad,
            "overlap {overlap}: max |Δt| {dt:.3e} m, max |Δθ| {dr:.3e} rad"
        );
        // The whole-log solution is the minimum; the windows' stitched one is above it by
        // 5e-8 relative with 50 frames of overlap, 4e-14 with 100.
        let excess = (windowed.final_cost - whole.final_cost) / whole.final_cost;
        assert!(
            excess > -1e-14 && excess < 10.0 * bound_m.max(1e-13),
            "overlap {overlap}: cost excess {excess:e}"
        );
    }
}

/// The smoother's own uncertainty is its error's spread: over 40 noise seeds of the same run,
/// the mean squared translation and rotation errors against the truth match the mean predicted
/// variances (the RMS radii of `translation_std_m`, `rotation_std_rad`) within 25 %.
#[test]
fn the_smoother_s_uncertainty_is_the_spread_of_its_errors() {
    let (mut sq_t, mut var_t, mut sq_r, mut var_r) = (0.0, 0.0, 0.0, 0.0);
    for seed in 0..40 {
        let (frames, twists) = run(1, 0.5, 1000 + seed, 100);
        let t = smoother()
            .pixel_std_px(Some(0.5))
            .process_noise(ProcessNoise::uniform(1e-8))
            .smooth(&frames, Some(&twists))
            .unwrap();
        for (f, s) in frames.iter().zip(&t.frames) {
            let (dt, dr) = pose_error(&s.c_from_o, &f.ground_truth_c_from_o.unwrap());
            sq_t += dt * dt;
            sq_r += dr * dr;
            var_t += s.translation_std_m.unwrap().powi(2);
            var_r += s.rotation_std_rad.unwrap().powi(2);
        }
    }
    let (ratio_t, ratio_r) = (sq_t / var_t, sq_r / var_r);
    assert!((0.75..1.25).contains(&ratio_t), "translation: measured/predicted variance {ratio_t:.3}");
    assert!((0.75..1.25).contains(&ratio_r), "rotation: measured/predicted variance {ratio_r:.3}");
}

/// One impossible pixel does not cost the log its reference: a point off the image (u = 5000
/// on a 768-px image) or at 1e160 is left out as out of view, a point 60 px off (inside the
/// image) as an outlier, and the rest of the log is solved as if they were not there.
#[test]
fn one_bad_point_is_dropped_and_counted_not_the_log() {
    let (frames, twists) = run(1, 0.5, 3, 150);
    let clean = smoother().smooth(&frames, Some(&twists)).unwrap();
    assert_eq!((clean.out_of_view_points, clean.outlier_points), (0, 0));
    for (bad, out_of_view) in [(Point2::new(5000.0, 300.0), true), (Point2::new(1e160, 1e160), true)] {
        let mut corrupted = frames.clone();
        corrupted[70].points[1].uv = bad;
        let t = smoother().smooth(&corrupted, Some(&twists)).unwrap();
        assert_eq!((t.out_of_view_points, t.outlier_points), (usize::from(out_of_view), 0), "{bad}");
        assert!(
            (t.pixel_std_px / clean.pixel_std_px - 1.0).abs() < 0.02,
            "σ̂ {} vs {}",
            t.pixel_std_px,
            clean.pixel_std_px
        );
        assert!(t.pixel_chi2_per_point.unwrap() < 2.5, "{:?}", t.pixel_chi2_per_point);
        let shift = pose_error(&t.frames[70].c_from_o, &clean.frames[70].c_from_o).0;
        assert!(shift < 2e-4, "{bad}: frame 70 moved {shift:.2e} m");
    }
    let mut corrupted = frames.clone();
    corrupted[70].points[1].uv.x += 60.0;
    let t = smoother().smooth(&corrupted, Some(&twists)).unwrap();
    assert_eq!((t.out_of_view_points, t.outlier_points), (0, 1));
    assert!(t.pixel_chi2_per_point.unwrap() < 2.5, "{:?}", t.pixel_chi2_per_point);
    assert_eq!(t.frames[70].points_used, 3);
}

/// The twist check's gain is an unbiased fit with an honest standard error: over 60 seeds of
/// both experiments the logged twists fit with gain 1, normalised errors of zero mean and unit
/// variance; twists scaled by 1/s fit with gain s (the same noise, so the same normalised error),
/// and the verdict names each; zero twists cannot be checked.
#[test]
fn the_twist_gain_is_what_the_images_show_within_its_standard_error() {
    let mut normalised = Vec::new();
    for seed in 0..60u64 {
        let (frames, twists) = run(1 + (seed % 2) as u8, 0.5, 100 + seed, 150);
        let fit = smoother().twist_fit(&frames, &twists).unwrap().unwrap();
        let z = (fit.gain - 1.0) / fit.gain_std;
        assert!(z.abs() < 4.5 && fit.gain_std < 0.02, "seed {seed}: {fit:?}");
        assert_eq!(fit.verdict(), TwistVerdict::Fits, "seed {seed}: {fit:?}");
        // The χ² as logged: 6 degrees of freedom per interval.
        assert!((4.0..9.0).contains(&fit.chi2_as_given), "seed {seed}: {fit:?}");
        normalised.push(z);
        if seed < 6 {
            for (s, verdict) in [(-1.0, TwistVerdict::Negated), (2.0, TwistVerdict::DoesNotFit)] {
                let scaled: Vec<Twist> = twists.iter().map(|u| u.scaled(1.0 / s)).collect();
                let other = smoother().twist_fit(&frames, &scaled).unwrap().unwrap();
                assert!(((other.gain - s) / other.gain_std - z * s.signum()).abs() < 1e-6, "{other:?}");
                assert_eq!(other.verdict(), verdict, "seed {seed}, s = {s}: {other:?}");
            }
            let zero = vec![Twist::zero(); frames.len()];
            let fit = smoother().twist_fit(&frames, &zero).unwrap().unwrap();
            assert_eq!(fit.verdict(), TwistVerdict::NotExcited);
            // Twists of absurd size (1e100 and 1e300 m/s, whose motion overflows): they do not
            // fit; the overflow used to drop every interval and leave the log unchecked.
            for scale in [1e100, 1e300] {
                let huge: Vec<Twist> = twists.iter().map(|u| u.scaled(scale)).collect();
                let fit = smoother().twist_fit(&frames, &huge).unwrap().unwrap();
                assert_eq!(fit.verdict(), TwistVerdict::DoesNotFit, "seed {seed}, × {scale:e}: {fit:?}");
            }
        }
    }
    let n = normalised.len() as f64;
    let mean = normalised.iter().sum::<f64>() / n;
    let var = normalised.iter().map(|z| (z - mean) * (z - mean)).sum::<f64>() / (n - 1.0);
    // 60 samples: the variance within [0.55, 1.6] (its 99 % interval). Measured: variance 1.15,
    // mean 0.34 — a bias of a third of a standard error (0.002 in gain) from the per-frame poses'
    // own depth bias; half a standard error is allowed, a twentieth of what the verdict tolerates.
    assert!(mean.abs() < 0.5 && (0.55..1.6).contains(&var), "z mean {mean:.3}, variance {var:.3}");
}
