//! The paper's experiments, end to end.

use pbvs_cli::{EstimatorKind, Scenario};
use pbvs_control::{EpisodeSummary, StopReason};

fn run(mut scenario: Scenario, estimator: EstimatorKind, iterations: usize) -> pbvs_control::Episode {
    scenario.estimator.kind = estimator;
    scenario.iterations = iterations;
    let episode = scenario.build().run(scenario.stop_rule());
    assert!(matches!(episode.stop, StopReason::MaxIterations), "{:?}", episode.stop);
    episode
}

#[test]
fn debug_ratio() {
    let e = run(Scenario::experiment(1).unwrap(), EstimatorKind::Truth, 300);
    let norms: Vec<f64> = e.true_states().map(|s| s.x.norm()).collect();
    let worst = norms.windows(2).map(|w| (w[1] / w[0] - 0.96).abs()).fold(0.0, f64::max);
    println!("worst ratio deviation {worst:e}");
    let s = EpisodeSummary::of(&e);
    println!("{s:?}");
}
