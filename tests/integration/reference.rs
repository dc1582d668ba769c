//! The smoother as a reference for logs without ground truth, checked on logs with it: scored
//! against the smoother, every estimator × filter row's median errors are within 15 % of its
//! errors against the truth, and rows the truth tells apart (by more than 30 %) are ranked alike.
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
    const TOLERANCE: f64 = 0.15;
    for log in ["exp1-0.5px.mcap", "exp2-0.5px.mcap", "occlusion.mcap", "unlabeled.mcap"] {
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
                    (b / a - 1.0).abs() <= TOLERANCE,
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
