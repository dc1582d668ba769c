//! The robustness sweep: deterministic whatever the thread count, shards merge into exactly the
//! unsharded result, a bad merge is refused, limits are checked before any work, and the physics
//! shows (more noise, more error).

use pbvs_lab::experiments::robustness::{
    Axis, Job, MAX_RUNS_PER_PROCESS, Options, Provenance, cells, merge, run, runs_csv, total_jobs,
};

fn options(threads: usize, shard: (usize, usize)) -> Options {
    Options { seeds: 2, base_seed: 7, iterations: 120, threads, shard, calibrated: false }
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
        fields[8] = bad.to_owned();
        lines[2] = fields.join(",");
        let e = merge(&[first.clone(), ("b".into(), lines.join("\n"))]).unwrap_err();
        assert!(e.contains("success must be 0 or 1"), "{e}");
    }
    // A figure that is infinite, negative, or NaN in a success; a success its errors deny. A NaN
    // of a run that did not servo is what the sweep writes, and stays out of the medians.
    let edit = |field: usize, value: &str, success: Option<&str>| {
        let mut lines: Vec<String> = second.1.lines().map(str::to_owned).collect();
        let mut fields: Vec<String> = lines[2].split(',').map(str::to_owned).collect();
        fields[field] = value.to_owned();
        if let Some(s) = success {
            fields[8] = s.to_owned();
        }
        lines[2] = fields.join(",");
        merge(&[first.clone(), ("b".into(), lines.join("\n"))])
    };
    for (value, success, needle) in [
        ("inf", None, "is not a figure"),
        ("-1", None, "is not a figure"),
        ("NaN", Some("1"), "is not a figure of a successful run"),
        ("0.5", Some("1"), "not within 10 mm"),
    ] {
        let e = edit(11, value, success).unwrap_err();
        assert!(e.contains(needle), "{value}: {e}");
    }
    let merged = edit(11, "NaN", Some("0")).expect("a failed run's NaN is a valid row");
    assert!(cells(&merged.1).iter().all(|c| !c.median_final_translation_m.is_nan()), "a NaN median");
    // A row whose fields do not describe the job its index names.
    let mut lines: Vec<String> = second.1.lines().map(str::to_owned).collect();
    lines[2] = lines[2].replacen("pixel_noise_px", "latency_ms", 1);
    assert!(merge(&[first, ("b".into(), lines.join("\n"))]).unwrap_err().contains("does not describe"));
}

#[test]
fn limits_are_checked_before_any_work() {
    // A million runs per cell on one process, or more shards than runs, are refused at once
    // (the first used to build all 288 M jobs before running one).
    let huge = Options {
        seeds: 1_000_000,
        base_seed: 1,
        iterations: 200,
        threads: 1,
        shard: (0, 1),
        calibrated: false,
    };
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
    let results = run(
        &Options { seeds: 6, base_seed: 3, iterations: 200, threads: 2, ..Options::default() },
        |_, _| {},
    )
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

/// `--calibrated`: each draw of the LED-model and hand-eye axes is calibrated from a
/// calibration-motion run of its own world, and the loop with those models is back to the
/// error-free figures where the physics allows — success in the LEDs' own frame on the LED axis,
/// the straight path on the hand-eye axis — while the rigid part of an LED error stays
/// unobservable (the object-frame success does not come back). Shards merge as without it, and
/// calibrated and nominal shards do not merge.
#[test]
fn calibrated_models_recover_the_error_free_figures() {
    let options = |calibrated, shard| Options {
        seeds: 2,
        base_seed: 7,
        iterations: 200,
        threads: 2,
        shard,
        calibrated,
    };
    let nominal = cells(&run(&options(false, (0, 1)), |_, _| {}).unwrap());
    let whole = run(&options(true, (0, 1)), |_, _| {}).unwrap();
    let calibrated = cells(&whole);
    let pick = |cells: &[pbvs_lab::experiments::robustness::Cell], axis: Axis, level: f64| {
        cells.iter().filter(|c| c.axis == axis && c.level == level).cloned().collect::<Vec<_>>()
    };
    let mean = |v: &[pbvs_lab::experiments::robustness::Cell],
                f: &dyn Fn(&pbvs_lab::experiments::robustness::Cell) -> f64| {
        v.iter().map(f).sum::<f64>() / v.len() as f64
    };
    for level in Axis::LedModel.levels() {
        let c = pick(&calibrated, Axis::LedModel, *level);
        assert!(c.iter().all(|c| c.calibration_failures == 0), "{c:?}");
        assert!(c.iter().all(|c| c.success_rate_led_frame == 1.0), "LED {level} mm calibrated: {c:?}");
    }
    // Without calibration, 2 mm fails in either frame; with it, the object frame keeps the
    // unobservable rigid part: its final error stays far above the LED frame's.
    let (n2, c2) = (pick(&nominal, Axis::LedModel, 2.0), pick(&calibrated, Axis::LedModel, 2.0));
    assert!(mean(&n2, &|c| c.success_rate_led_frame) < 0.5, "{n2:?}");
    assert!(
        mean(&c2, &|c| c.median_final_translation_m)
            > 5.0 * mean(&c2, &|c| c.median_final_translation_led_frame_m),
        "{c2:?}"
    );
    // Hand-eye 5°: the path bends several times the error-free one's without calibration, and is
    // back within 1.5× of it with.
    let deviation =
        |cells: &[_], level| mean(&pick(cells, Axis::HandEye, level), &|c| c.median_path_deviation_m);
    let free = deviation(&nominal, 0.0);
    assert!(deviation(&nominal, 5.0) > 4.0 * free, "{} against {free}", deviation(&nominal, 5.0));
    assert!(deviation(&calibrated, 5.0) < 1.5 * free, "{} against {free}", deviation(&calibrated, 5.0));
    // Other axes are not calibrated: the same runs as the nominal sweep.
    for axis in [Axis::PixelNoise, Axis::Latency, Axis::UncompensatedLatency] {
        assert_eq!(
            nominal.iter().filter(|c| c.axis == axis).collect::<Vec<_>>(),
            calibrated.iter().filter(|c| c.axis == axis).collect::<Vec<_>>()
        );
    }
    // Shards each calibrate the draws they need and merge into the whole calibrated sweep.
    let shards: Vec<(String, String)> =
        (0..2).map(|i| (format!("shard {i}"), shard_file(&options(true, (i, 2))))).collect();
    let (provenance, merged) = merge(&shards).unwrap();
    assert_eq!(merged, whole);
    assert!(provenance.calibrated);
    let mixed = [shards[0].clone(), ("n".into(), shard_file(&options(false, (1, 2))))];
    assert!(merge(&mixed).unwrap_err().contains("calibrated models"), "{:?}", merge(&mixed));
}
