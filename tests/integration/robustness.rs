//! The robustness sweep: deterministic whatever the thread count, shards merge into exactly the
//! unsharded result, a bad merge is refused, and the physics shows (more noise, more error).

use pbvs_cli::experiments::robustness::{Axis, Options, cells, merge, run, runs_csv};

fn options(threads: usize, shard: (usize, usize)) -> Options {
    Options { seeds: 2, base_seed: 7, iterations: 120, threads, shard }
}

#[test]
fn shards_merge_into_the_unsharded_sweep_for_any_thread_count() {
    let whole = run(&options(2, (0, 1)), |_, _| {});
    assert_eq!(whole, run(&options(1, (0, 1)), |_, _| {}), "thread count changes nothing");
    let shards: Vec<(String, String)> =
        (0..3).map(|i| (format!("shard {i}"), runs_csv(&run(&options(2, (i, 3)), |_, _| {})))).collect();
    let merged = merge(&shards).unwrap();
    assert_eq!(runs_csv(&merged), runs_csv(&whole));
    assert_eq!(cells(&merged), cells(&whole));
    // Missing or repeated shards are errors, not a silently smaller table.
    assert!(merge(&shards[..2]).unwrap_err().contains("missing"));
    let twice = [shards[0].clone(), shards[0].clone(), shards[1].clone(), shards[2].clone()];
    assert!(merge(&twice).unwrap_err().contains("twice"));
    assert!(merge(&[("x".into(), "not,a,runs,file\n".into())]).unwrap_err().contains("header"));
}

#[test]
fn more_pixel_noise_means_larger_final_errors() {
    let results =
        run(&Options { seeds: 6, base_seed: 3, iterations: 200, threads: 2, shard: (0, 1) }, |_, _| {});
    let cells = cells(&results);
    let error = |level: f64| {
        let v: Vec<f64> = cells
            .iter()
            .filter(|c| c.axis == Axis::PixelNoise && c.level == level)
            .map(|c| c.median_final_translation_m)
            .collect();
        v.iter().sum::<f64>() / v.len() as f64
    };
    assert!(
        error(0.2) < error(1.0) && error(1.0) < error(2.0),
        "{} {} {}",
        error(0.2),
        error(1.0),
        error(2.0)
    );
    // With the nominal sensor every combination converges.
    assert!(
        cells.iter().filter(|c| c.axis == Axis::PixelNoise && c.level == 0.2).all(|c| c.success_rate == 1.0),
        "{cells:?}"
    );
}
