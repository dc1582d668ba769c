//! Logs that are not as tidy as pbvs's own, evaluated end to end: twists in another convention,
//! one impossible pixel, messages out of time order and repeated, stamps that go backwards.

use std::path::{Path, PathBuf};

use pbvs_core::{
    Observation, Timestamp, Twist,
    nalgebra::{Point2, UnitQuaternion, Vector3},
};
use pbvs_datasets::{Episode, EpisodeWriter, read_episode};
use pbvs_lab::{
    EstimatorKind, FilterKind,
    evaluate::{
        self, EvaluationRow, NoiseSource, Options, ReferenceChoice, ReferenceKind, SMOOTHER_ROW, evaluate_log,
    },
};
use pbvs_smoother::TwistVerdict;

fn shipped(name: &str) -> Episode {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../datasets/data").join(name);
    read_episode(&std::fs::read(path).unwrap()).unwrap()
}

/// A scratch directory of this test's own, emptied first.
fn scratch(test: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("pbvs-untidy-{}-{test}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn write(episode: &Episode, path: &Path) {
    let mut w = EpisodeWriter::options().create(std::fs::File::create(path).unwrap()).unwrap();
    w.write_episode(episode).unwrap();
    w.finish().unwrap();
}

fn evaluate(path: &Path, reference: ReferenceChoice) -> (Vec<EvaluationRow>, Vec<String>) {
    let options = Options { reference, ..Options::default() };
    let mut warnings = Vec::new();
    let rows = evaluate_log(path, &options, &mut warnings, &mut |_| {}).unwrap();
    (rows, warnings)
}

fn row<'a>(rows: &'a [EvaluationRow], estimator: &str, filter: &str) -> &'a EvaluationRow {
    rows.iter().find(|r| r.estimator == estimator && r.filter == filter).unwrap()
}

fn median_t(r: &EvaluationRow) -> f64 {
    r.translation_error_m.unwrap().median
}

#[test]
fn twists_in_another_convention_are_caught_and_kept_out_of_the_reference() {
    let dir = scratch("twists");
    let log = shipped("exp1-0.5px.mcap");
    // The same twists negated, and expressed in a base frame looking down at the target
    // (b_from_c rotated 180° about x and 0.3 rad about z, camera 0.6 m above the base):
    // ω_b = R ω_c, v_b = R v_c + p × ω_b.
    let r = UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.3);
    let p = Vector3::new(0.4, 0.1, 0.6);
    let base = |u: &Twist| {
        let w = r * u.angular;
        Twist::new(r * u.linear + p.cross(&w), w)
    };
    let mut no_twists = log.clone();
    no_twists.twists.clear();
    let variants: [(&str, Episode, TwistVerdict); 4] = [
        ("as-logged", log.clone(), TwistVerdict::Fits),
        ("negated", with_twists(&log, |u| u.scaled(-1.0)), TwistVerdict::Negated),
        ("base-frame", with_twists(&log, base), TwistVerdict::DoesNotFit),
        ("no-twists", no_twists, TwistVerdict::NotExcited),
    ];
    let (mut smoothed, mut ekf_errors) = (Vec::new(), Vec::new());
    for (name, episode, verdict) in variants {
        let path = dir.join(format!("{name}.mcap"));
        write(&episode, &path);
        let (rows, warnings) = evaluate(&path, ReferenceChoice::Auto);
        let warned: Vec<&String> = warnings.iter().filter(|w| w.contains("commanded twists")).collect();
        match verdict {
            TwistVerdict::Negated => {
                assert!(warned.len() == 1 && warned[0].contains("sign flipped"), "{warnings:?}");
                assert!(warned[0].contains("uses them negated"), "{warnings:?}");
            }
            TwistVerdict::DoesNotFit => {
                assert!(warned.len() == 1 && warned[0].contains("another frame"), "{warnings:?}");
                assert!(warned[0].contains("leaves them out"), "{warnings:?}");
            }
            _ => assert!(warned.is_empty(), "{name}: {warned:?}"),
        }
        let fit = evaluate::reference(
            &episode,
            Some(pbvs_smoother::Smoother::new(episode.intrinsics.unwrap(), episode.target.clone().unwrap())),
        )
        .twist_fit;
        assert_eq!(fit.map_or(TwistVerdict::NotExcited, |f| f.verdict()), verdict, "{name}: {fit:?}");
        // What the warning is for: the EKF predicts with the twists (1.9 mm as logged; measured
        // 3.4 mm negated, 4.3 mm in the base frame, no better than without twists).
        let ekf = median_t(row(&rows, "ekf", "none"));
        ekf_errors.push(ekf);
        if matches!(verdict, TwistVerdict::Negated | TwistVerdict::DoesNotFit) {
            assert!(ekf > 1.5 * ekf_errors[0], "{name}: EKF {ekf:.3e} m, {:.3e} m as logged", ekf_errors[0]);
        }
        smoothed.push(row(&rows, SMOOTHER_ROW.0, SMOOTHER_ROW.1).clone());
    }
    // The reference of the negated log is the logged one's; that of the base-frame log is the
    // one of the log without twists (less precise: its velocity states carry the motion).
    let same = |a: &EvaluationRow, b: &EvaluationRow| {
        assert_eq!(a.translation_error_m, b.translation_error_m);
        assert_eq!(a.rotation_error_deg, b.rotation_error_deg);
    };
    same(&smoothed[1], &smoothed[0]);
    same(&smoothed[2], &smoothed[3]);
}

fn with_twists(log: &Episode, f: impl Fn(&Twist) -> Twist) -> Episode {
    let mut out = log.clone();
    for (_, u) in &mut out.twists {
        *u = f(u);
    }
    out
}

#[test]
fn one_impossible_pixel_costs_one_point_not_the_reference() {
    let dir = scratch("pixel");
    let log = shipped("exp1-0.5px.mcap");
    let width = f64::from(log.intrinsics.unwrap().image_size.unwrap().width);
    let (clean, _) = evaluate(
        &{
            let p = dir.join("clean.mcap");
            write(&log, &p);
            p
        },
        ReferenceChoice::Smoother,
    );
    for bad in [width * 6.5, 1e160] {
        let mut episode = log.clone();
        episode.observations[70].points[1].uv = Point2::new(bad, 300.0);
        let path = dir.join(format!("bad-{bad:e}.mcap"));
        write(&episode, &path);
        let (rows, warnings) = evaluate(&path, ReferenceChoice::Smoother);
        assert!(warnings.iter().all(|w| !w.contains("no frame has 4 usable")), "{warnings:?}");
        assert!(
            warnings.iter().any(|w| w.contains("left out 1 point(s) outside the camera's view")),
            "u = {bad:e}: {warnings:?}"
        );
        let s = row(&rows, SMOOTHER_ROW.0, SMOOTHER_ROW.1);
        let c = row(&clean, SMOOTHER_ROW.0, SMOOTHER_ROW.1);
        assert_eq!(s.frames, 200);
        // One point of 800 moves the reference by far less than its own uncertainty.
        let std = s.reference_std.unwrap().translation_m.unwrap().median;
        assert!(
            (median_t(s) - median_t(c)).abs() < 0.1 * std,
            "{} vs {} (σ {std})",
            median_t(s),
            median_t(c)
        );
        for r in rows.iter().filter(|r| r.estimator != SMOOTHER_ROW.0) {
            assert_eq!(r.reference, ReferenceKind::Smoother, "{}+{}", r.estimator, r.filter);
        }
    }
}

#[test]
fn frames_out_of_time_order_and_repeated_evaluate_with_every_filter() {
    let dir = scratch("order");
    let log = shipped("exp2-0.5px.mcap");
    let path = dir.join("shuffled.mcap");
    {
        // Frames written in a shuffled order, frame 40 written twice; the rest as a run writes it.
        let mut w = EpisodeWriter::options().create(std::fs::File::create(&path).unwrap()).unwrap();
        let mut rest = log.clone();
        rest.observations.clear();
        w.write_episode(&rest).unwrap();
        let n = log.observations.len();
        let mut order: Vec<usize> = (0..n).map(|i| (i * 37) % n).collect();
        order.insert(5, 40);
        for i in order {
            w.write_observation(&log.observations[i]).unwrap();
        }
        w.finish().unwrap();
    }
    let read = read_episode(&std::fs::read(&path).unwrap()).unwrap();
    assert!(read.observations.windows(2).all(|w| w[0].stamp < w[1].stamp));
    assert_eq!(read.observations.len(), log.observations.len());
    assert!(read.warnings.iter().any(|w| w.kind() == "duplicate_stamps"), "{:?}", read.warnings);
    let (rows, _) = evaluate(&path, ReferenceChoice::Auto);
    let (tidy, _) = evaluate(
        &{
            let p = dir.join("tidy.mcap");
            write(&log, &p);
            p
        },
        ReferenceChoice::Auto,
    );
    assert_eq!(rows.len(), 7);
    for (r, t) in rows.iter().zip(&tidy) {
        assert!(r.failures.is_empty(), "{}+{}: {:?}", r.estimator, r.filter, r.failures);
        assert_eq!((r.estimated, r.translation_error_m), (t.estimated, t.translation_error_m));
    }
}

#[test]
fn stamps_that_go_backwards_are_failures_of_one_kind_in_a_rectangular_csv() {
    let mut log = shipped("exp1-0.5px.mcap");
    // Bypassing the reader (which sorts): a caller's own episode with stamps running backwards.
    let n = log.observations.len() as u64;
    for (i, o) in log.observations.iter_mut().enumerate() {
        o.stamp = Timestamp((n - i as u64) * 80_000_000);
    }
    log.observations.truncate(50);
    let reference = evaluate::reference(&log, None);
    let noise = (0.5, NoiseSource::Given);
    let mut rows = Vec::new();
    for filter in [FilterKind::CvKalman, FilterKind::None] {
        rows.push(
            evaluate::evaluate("backwards", &log, EstimatorKind::Posit, filter, &reference, noise).unwrap(),
        );
    }
    let kalman = &rows[0];
    assert_eq!(kalman.failures.len(), 1, "{:?}", kalman.failures);
    let (kind, count) = kalman.failures.iter().next().unwrap();
    assert_eq!(kind, "filter.out_of_order");
    assert_eq!(*count, 49);
    let text = evaluate::csv(&rows);
    let columns: Vec<usize> = text.lines().map(|l| l.split(',').count()).collect();
    assert_eq!(columns, vec![23; 3], "{text}");
    let _: &Observation = &log.observations[0];
}
