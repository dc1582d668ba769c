//! Filter consistency as `pbvs evaluate` reports it: the χ² interval against tabulated quantiles,
//! LM's covariance consistent on a shipped log, and the two ways a pose filter is over-confident
//! (fed POSIT, which has no covariance, or fed the EKF's already-filtered, correlated poses).

use std::path::PathBuf;

use pbvs_lab::evaluate::{EvaluationRow, Options, ReferenceChoice, evaluate_log};
use pbvs_lab::stats::ChiSquare;
use pbvs_lab::{EstimatorKind, FilterKind};

#[test]
fn the_interval_matches_tabulated_chi_square_quantiles() {
    // χ²(k) quantiles 2.5 % and 97.5 % (Abramowitz & Stegun, table 26.8)
    for (k, lo, hi) in [(100, 74.222, 129.561), (1000, 914.257, 1089.531)] {
        let c = ChiSquare { sum: k as f64, dof: k, frames: k };
        let (a, b) = c.interval_95().unwrap();
        assert!(
            (a * k as f64 / lo - 1.0).abs() < 2e-3 && (b * k as f64 / hi - 1.0).abs() < 2e-3,
            "{k}: {a} {b}"
        );
        assert_eq!(c.verdict(), Some("consistent"));
        assert_eq!(ChiSquare { sum: 1.2 * hi, ..c }.verdict(), Some("over-confident"));
        assert_eq!(ChiSquare { sum: 0.8 * lo, ..c }.verdict(), Some("under-confident"));
    }
    let mut c = ChiSquare::default();
    assert!(c.per_dof().is_none() && c.interval_95().is_none() && c.verdict().is_none());
    c.add(f64::NAN, 6);
    c.add(3.0, 0);
    assert_eq!(c, ChiSquare::default(), "non-finite or dimensionless terms are not counted");
}

fn rows() -> Vec<EvaluationRow> {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../datasets/data/exp1-0.5px.mcap");
    let options = Options {
        estimators: vec![
            EstimatorKind::Posit,
            EstimatorKind::Lm,
            EstimatorKind::Ekf,
            EstimatorKind::Iekf,
            EstimatorKind::Ukf,
        ],
        filters: vec![FilterKind::None, FilterKind::CvKalman],
        reference: ReferenceChoice::Truth,
        ..Options::default()
    };
    evaluate_log(&path, &options, &mut Vec::new(), &mut |_| {}).unwrap()
}

#[test]
fn evaluate_reports_nis_and_nees_against_the_chi_square_bounds() {
    let rows = rows();
    let row = |e: &str, f: &str| rows.iter().find(|r| r.estimator == e && r.filter == f).unwrap();
    // LM's covariance σ²(JᵀJ)⁻¹ with the known σ: its NEES per dof is 1 within the interval
    // (its frames are independent, so the interval holds).
    let lm = row("lm", "none");
    assert_eq!(lm.nees.unwrap().frames, 200);
    assert_eq!(lm.nees.unwrap().verdict(), Some("consistent"), "{:?}", lm.nees);
    assert!(lm.nis.is_none(), "a per-frame estimator has no innovation");
    // POSIT has no covariance: no NEES; the CV Kalman filter then assumes 2 mm and 0.2°, far
    // below POSIT's depth noise at 1.2 m, and is over-confident in its NIS and its NEES.
    assert!(row("posit", "none").nees.is_none());
    let posit_kf = row("posit", "cv-kalman");
    assert!(posit_kf.nis.unwrap().per_dof().unwrap() > 5.0, "{:?}", posit_kf.nis);
    assert_eq!(posit_kf.nees.unwrap().verdict(), Some("over-confident"));
    // The EKF, the iterated EKF and the unscented filter report their NIS (2 dof per fused LED) on every frame after
    // the first; a pose filter behind them takes their correlated outputs for independent
    // measurements and is over-confident.
    for e in ["ekf", "iekf", "ukf"] {
        let nis = row(e, "none").nis.unwrap();
        assert_eq!((nis.frames, nis.dof), (199, 199 * 8), "{e}");
        assert_eq!(row(e, "cv-kalman").nees.unwrap().verdict(), Some("over-confident"), "{e}");
    }
}
