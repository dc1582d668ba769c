//! The robustness sweep: deterministic whatever the thread count, shards merge into exactly the
//! unsharded result, a bad merge is refused, limits are checked before any work, and the physics
//! shows (more noise, more error).

use pbvs_lab::experiments::robustness::{
    Axis, Job, MAX_RUNS_PER_PROCESS, Options, Provenance, cells, merge, run, runs_csv, total_jobs,
};

fn options(threads: usize, shard: (usize, usize)) -> Options {
    Options { seeds: 2, base_seed: 7, iterations: 120, threads, shard }
}

fn shard_file(o: &Options) -> String {
    runs_csv(&Provenance::of(o), &run(o, |_, _| {}).unwrap())
}

#[test]
fn shards_merge_into_the_unsharded_sweep_for_any_thread_count() {
    let whole = run(&options(2, (0, 1)), |_, _| {}).unwrap();
    assert_eq!(whole, run(&options(1, (0, 1)), |_, _| {}).unwrap(), "thread count changes nothing");
    let shards: Vec<(String, String)> =
        (0..3).map(|i| (format!("shard {i}"), shard_file(&options(2, (i, 3))))).collect();
    let (provenance, merged) = merge(&shards).unwrap();
    assert_eq!(runs_csv(&provenance, &merged), runs_csv(&Provenance::of(&options(2, (0, 1))), &whole));
    assert_eq!(cells(&merged), cells(&whole));
    // Missing or repeated shards are errors, not a silently smaller table.
    assert!(merge(&shards[..2]).unwrap_err().contains("missing"));
    let twice = [shards[0].clone(), shards[0].clone(), shards[1].clone(), shards[2].clone()];
    assert!(merge(&twice).unwrap_err().contains("twice"));
    assert!(merge(&[("x".into(), "not,a,runs,file\n".into())]).unwrap_err().contains("first line"));
}

#[test]
fn merge_refuses_shards_of_different_sweeps_and_loose_fields() {
    let a = options(2, (0, 2));
    let other_seed = Options { base_seed: 8, shard: (1, 2), ..a.clone() };
    let other_iterations = Options { iterations: 60, shard: (1, 2), ..a.clone() };
    let first = ("a".to_owned(), shard_file(&a));
    for o in [other_seed, other_iterations] {
        let e = merge(&[first.clone(), ("b".into(), shard_file(&o))]).unwrap_err();
        assert!(e.contains("another sweep"), "{e}");
    }
    // `success` must be 0 or 1: `true`, `yes`, `2` used to be read as failure or success silently.
    let second = ("b".to_owned(), shard_file(&Options { shard: (1, 2), ..a.clone() }));
    for bad in ["true", "yes", "2"] {
        let mut lines: Vec<String> = second.1.lines().map(str::to_owned).collect();
        let mut fields: Vec<String> = lines[2].split(',').map(str::to_owned).collect();
        fields[7] = bad.to_owned();
        lines[2] = fields.join(",");
        let e = merge(&[first.clone(), ("b".into(), lines.join("\n"))]).unwrap_err();
        assert!(e.contains("success must be 0 or 1"), "{e}");
    }
    // A row whose fields do not describe the job its index names.
    let mut lines: Vec<String> = second.1.lines().map(str::to_owned).collect();
    lines[2] = lines[2].replacen("pixel_noise_px", "latency_ms", 1);
    assert!(merge(&[first, ("b".into(), lines.join("\n"))]).unwrap_err().contains("does not describe"));
}

#[test]
fn limits_are_checked_before_any_work() {
    // A million runs per cell on one process, or more shards than runs, are refused at once
    // (the first used to build all 288 M jobs before running one).
    let huge = Options { seeds: 1_000_000, base_seed: 1, iterations: 200, threads: 1, shard: (0, 1) };
    assert!(huge.check().unwrap_err().to_string().contains("split the sweep"));
    let too_many_shards = Options { shard: (0, 100_000_000_000), ..huge.clone() };
    assert!(too_many_shards.check().unwrap_err().to_string().contains("at most one shard per run"));
    // Sharded small enough, it runs only its own jobs, computed from their indices.
    let n = total_jobs(1_000_000).div_ceil(MAX_RUNS_PER_PROCESS);
    assert!(Options { shard: (0, n), ..huge.clone() }.check().is_ok());
    let few = Options { shard: (5, 1_000_000), iterations: 20, ..huge };
    let results = run(&few, |_, _| {}).unwrap();
    assert_eq!(results.len(), pbvs_lab::experiments::robustness::CELLS);
    assert!(results.iter().all(|(j, _)| j.index % 1_000_000 == 5 && Some(*j) == Job::at(j.index, 1_000_000)));
}

#[test]
fn more_pixel_noise_means_larger_final_errors() {
    let results =
        run(&Options { seeds: 6, base_seed: 3, iterations: 200, threads: 2, shard: (0, 1) }, |_, _| {})
            .unwrap();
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
