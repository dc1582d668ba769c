//! The forward-motion study: its verdict names the same mechanism for two base seeds, and the
//! physics it rests on holds (geometry alone makes experiment 2's start noisier in depth).

use pbvs_cli::experiments::forward_motion::{Options, QUANTITIES, mechanisms, run};

fn headline(verdict: &str) -> String {
    let start = verdict.find("**").expect("a bold mechanism");
    let rest = &verdict[start + 2..];
    rest[..rest.find("**").unwrap()].to_owned()
}

#[test]
fn the_verdict_is_stable_across_base_seeds() {
    let study = |seed| run(&Options { seeds: 200, base_seed: seed, iterations: 40, threads: 2 }, |_, _| {});
    let (a, b) = (study(1), study(2));
    assert_eq!(a.rows.len(), mechanisms().len() * QUANTITIES.len());
    assert_eq!(headline(&a.verdict), headline(&b.verdict), "{}\n---\n{}", a.verdict, b.verdict);
    assert!(headline(&a.verdict).contains("smear noise"), "{}", a.verdict);
    // Pixel noise alone: experiment 2 starts at 1.2 m, so its early depth noise is higher.
    let floor_z = &a.rows[0];
    assert_eq!(floor_z.quantity, "Z");
    assert!(floor_z.ratio.1 > 1.0, "{floor_z:?}");
    // Same seed, any thread count: the same numbers.
    let one = run(&Options { seeds: 20, base_seed: 5, iterations: 40, threads: 1 }, |_, _| {});
    let two = run(&Options { seeds: 20, base_seed: 5, iterations: 40, threads: 2 }, |_, _| {});
    assert_eq!(one.rows, two.rows);
}
