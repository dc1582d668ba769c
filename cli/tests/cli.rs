//! Process-level tests of the `pbvs` binary: output, exit codes, files written.

use std::process::{Command, Output};

fn pbvs(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_pbvs")).args(args).output().expect("spawn pbvs")
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn temp(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("pbvs-cli-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

#[test]
fn default_run_prints_the_papers_table() {
    let o = pbvs(&["run"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stdout(&o);
    assert!(out.contains("experiment 1"), "{out}");
    assert!(
        out.contains("estimator posit · filter none · controller nonlinear (gain 0.5) · T = 80 ms"),
        "{out}"
    );
    let line = |label: &str| {
        out.lines().find(|l| l.starts_with(label)).unwrap_or_else(|| panic!("{label}: {out}")).to_owned()
    };
    // The measured column (POSIT on the first image) against the paper's column, parsed from
    // the same line: they agree within the paper's rounding (its x₂ and y₂ differ by 0.001).
    for label in ["x(0) measured", "y(0) measured"] {
        let row = line(label);
        let triples: Vec<Vec<f64>> = row
            .split(['(', ')'])
            .filter(|p| p.contains(','))
            .map(|p| p.split(',').map(|v| v.trim().parse().unwrap()).collect())
            .collect();
        assert_eq!(triples.len(), 2, "{row}");
        for (m, p) in triples[0].iter().zip(&triples[1]) {
            assert!((m - p).abs() <= 0.0015, "{label}: measured {m} vs paper {p}");
        }
    }
    assert!(line("x(0) measured").contains("(0.173, 0.050, 0.733)"));
    assert!(line("y(0) measured").contains("(-0.175, 0.302, 0.454)"));
    assert!(line("iterations to 1 %").contains("113 (9.04 s)"));
    assert!(line("stopped by").contains("iteration cap"));
}

#[test]
fn flags_change_the_run() {
    let o = pbvs(&[
        "run",
        "--experiment",
        "2",
        "--estimator",
        "truth",
        "--controller",
        "theta-u",
        "--iterations",
        "50",
        "--gain",
        "1.0",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stdout(&o);
    assert!(
        out.contains("experiment 2")
            && out.contains("estimator truth · filter none · controller theta-u (gain 1)"),
        "{out}"
    );
    assert!(out.contains("50 iterations"), "{out}");
    let noisy = stdout(&pbvs(&["run", "--noise-px", "0.5", "--seed", "3", "--iterations", "20"]));
    assert!(noisy.contains("noise 0.5 px (seed 3)"), "{noisy}");
}

#[test]
fn every_estimator_and_filter_runs_from_the_cli() {
    for estimator in ["posit", "lm", "ekf", "iekf", "ukf", "truth"] {
        for filter in ["none", "cv-kalman"] {
            let o = pbvs(&[
                "run",
                "--estimator",
                estimator,
                "--filter",
                filter,
                "--noise-px",
                "0.3",
                "--iterations",
                "150",
            ]);
            assert!(o.status.success(), "{estimator} {filter}: {}", stderr(&o));
            let out = stdout(&o);
            assert!(out.contains(&format!("estimator {estimator} · filter {filter}")), "{out}");
            assert!(out.contains("estimator failures                0"), "{out}");
        }
    }
    assert_usage_error(&pbvs(&["run", "--filter", "median"]), "median");
}

#[test]
fn unlabeled_leds_are_matched() {
    let o = pbvs(&["run", "--unlabeled", "--noise-px", "0.5", "--iterations", "200"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stdout(&o);
    assert!(out.contains("estimator posit (unlabeled LEDs, matched)"), "{out}");
    assert!(out.contains("estimator failures                0"), "{out}");
}

#[test]
fn csv_has_one_row_per_iteration() {
    let path = temp("run.csv");
    let o = pbvs(&["run", "--iterations", "25", "--csv", path.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = std::fs::read_to_string(&path).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 26);
    let columns = lines[0].split(',').count();
    assert!(lines.iter().all(|l| l.split(',').count() == columns));
    assert!(lines[1].starts_with("0,0.000000,1.729579"), "{}", lines[1]);
}

fn assert_usage_error(o: &Output, needle: &str) {
    assert_eq!(o.status.code(), Some(2), "stdout {} stderr {}", stdout(o), stderr(o));
    let err = stderr(o);
    assert!(err.contains(needle), "expected {needle:?} in {err}");
}

#[test]
fn bad_flags_exit_with_code_2() {
    assert_usage_error(&pbvs(&["run", "--experiment", "3"]), "3");
    assert_usage_error(&pbvs(&["run", "--estimator", "magic"]), "magic");
    assert_usage_error(&pbvs(&["run", "--frobnicate"]), "frobnicate");
    assert_usage_error(&pbvs(&["run", "--gain", "-1"]), "controller.gain");
    assert_usage_error(&pbvs(&["run", "--noise-px", "nan"]), "sensor.noise_px");
    assert_usage_error(&pbvs(&["run", "--iterations", "0"]), "iterations");
}

#[test]
fn bad_files_exit_with_code_2_and_one_line() {
    let missing = pbvs(&["run", "--config", "/nonexistent/scenario.toml"]);
    assert_usage_error(&missing, "reading /nonexistent/scenario.toml");
    assert_eq!(stderr(&missing).trim_end().lines().count(), 1);
    let path = temp("bad.toml");
    std::fs::write(&path, "iterations = 10\n[controller]\ngian = 0.4\n").unwrap();
    let o = pbvs(&["run", "--config", path.to_str().unwrap()]);
    assert_usage_error(&o, "controller.gian");
    assert_eq!(stderr(&o).trim_end().lines().count(), 1, "{}", stderr(&o));
    let o = pbvs(&["run", "--csv", "/nonexistent/dir/out.csv"]);
    assert_usage_error(&o, "/nonexistent/dir/out.csv: the directory /nonexistent/dir does not exist");
}

#[test]
fn a_config_file_drives_the_run() {
    let path = temp("ok.toml");
    std::fs::write(
        &path,
        "name = \"near-to-near\"\niterations = 30\n[initial]\nz_m = 0.6\n[desired]\nz_m = 0.7\nyaw_deg = 10.0\n[controller]\nkind = \"pd\"\n",
    )
    .unwrap();
    let o = pbvs(&["run", "--config", path.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stdout(&o);
    assert!(out.contains("near-to-near") && out.contains("controller pd"), "{out}");
    assert!(!out.contains("paper"), "no paper column for a custom scenario: {out}");
}

#[test]
fn an_aborted_run_prints_its_table_and_exits_1() {
    // 80.2° from the goal with the law set to refuse beyond 80°: the first command aborts.
    let path = temp("refuse.toml");
    std::fs::write(&path, "[initial]\nroll_deg = 85.0\n[controller]\nsingularity = \"refuse\"\n").unwrap();
    let o = pbvs(&["run", "--config", path.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stdout(&o).contains("aborted: controller: rotation error 80.17°"), "{}", stdout(&o));
    assert!(stderr(&o).contains("the run aborted"), "{}", stderr(&o));
    // With --plot it still says why, draws nothing of a run without steps, and exits 1 (it used
    // to exit 2 with "panel has no data" and no reason).
    let dir = temp("refuse-figures");
    let o = pbvs(&["run", "--config", path.to_str().unwrap(), "--plot", dir.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stdout(&o).contains("stopped by                        aborted"), "{}", stdout(&o));
    assert!(
        stderr(&o).contains("no step to draw") && stderr(&o).contains("rotation error 80.17°"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn record_then_inspect() {
    let path = temp("rec.mcap");
    let o = pbvs(&["run", "--iterations", "40", "--noise-px", "0.2", "--record", path.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = pbvs(&["inspect", path.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stdout(&o);
    assert!(out.contains("frames 40 over 3.120 s"), "{out}");
    assert!(out.contains("ground truth: yes"), "{out}");
    let leds = out.lines().find(|l| l.trim_start().starts_with("/camera/leds ")).expect("the LED topic");
    let fields: Vec<&str> = leds.split_whitespace().collect();
    assert_eq!(
        fields,
        ["/camera/leds", "pbvs.LedObservation", "json", "40", "messages", "→", "leds"],
        "{out}"
    );
    assert!(
        out.contains("camera from /camera/calibration: fx 800 fy 800 cx 384 cy 288 px, 768 × 576 px"),
        "{out}"
    );
    assert!(out.contains("LED 3: (0.000, 0.000, 61.237)"), "{out}");
    assert!(out.contains("seed: 0"), "{out}");
    // The same run as a ROS 2 bag: the same frames, each topic's role named.
    let bag = temp("rec-ros2.mcap");
    let o = pbvs(&[
        "run",
        "--iterations",
        "40",
        "--noise-px",
        "0.2",
        "--record",
        bag.to_str().unwrap(),
        "--format",
        "ros2",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = pbvs(&["inspect", bag.to_str().unwrap()]);
    let ros = stdout(&o);
    assert!(ros.contains("(") && ros.lines().next().unwrap().ends_with("ROS 2 bag)"), "{ros}");
    assert!(ros.contains("frames 40 over 3.120 s") && ros.contains("ground truth: yes"), "{ros}");
    for (topic, role) in
        [("/camera/camera_info", "calibration"), ("/camera/leds", "leds"), ("/control/twist", "twist")]
    {
        let line = ros
            .lines()
            .find(|l| l.trim_start().starts_with(&format!("{topic} ")))
            .unwrap_or_else(|| panic!("{topic}: {ros}"));
        assert!(line.ends_with(&format!("→ {role}")), "{line}");
    }
    // the recorded scenario is a valid scenario file
    let bytes = std::fs::read(&path).unwrap();
    let log = pbvs_datasets::read_episode(&bytes).unwrap();
    let toml = &log.metadata["pbvs"]["scenario_toml"];
    let scenario = pbvs_lab::Scenario::from_toml(toml).unwrap();
    assert_eq!(scenario.iterations, 40);
    assert_eq!(scenario.sensor.noise_px, 0.2);
    // a cut log still inspects, with a warning
    let cut = temp("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let o = pbvs(&["inspect", cut.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("warning: truncated at byte"), "{}", stdout(&o));
    // garbage is a one-line error with code 2
    let junk = temp("junk.mcap");
    std::fs::write(&junk, b"definitely not mcap").unwrap();
    assert_usage_error(&pbvs(&["inspect", junk.to_str().unwrap()]), "junk.mcap");
    assert_usage_error(
        &pbvs(&["run", "--record", "/nonexistent/dir/x.mcap"]),
        "/nonexistent/dir/x.mcap: the directory /nonexistent/dir does not exist",
    );
}

#[test]
fn evaluate_replays_recorded_logs() {
    let path = temp("eval.mcap");
    let o = pbvs(&["run", "--iterations", "60", "--noise-px", "0.5", "--record", path.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let json = temp("eval.json");
    let o = pbvs(&[
        "evaluate",
        path.to_str().unwrap(),
        "--estimator",
        "posit,ekf",
        "--filter",
        "none",
        "--out",
        json.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stdout(&o);
    // header + 2 rows + the smoother's; the consistency block (a blank line, its title, its
    // header, the EKF's row: POSIT without a filter has neither NIS nor covariance); the
    // smoother's uncertainty
    assert_eq!(out.lines().count(), 9, "{out}");
    assert!(out.contains("\nconsistency: "), "{out}");
    assert!(out.lines().last().unwrap().starts_with("eval.mcap: the smoother (motion prior q = "), "{out}");
    let rows: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let rows = rows.as_array().unwrap();
    assert_eq!(rows.len(), 3);
    let median = |row: &serde_json::Value| row["translation_error_m"]["median"].as_f64().unwrap();
    for row in rows {
        assert_eq!(row["frames"], 60);
        assert_eq!(row["estimated"], 60);
        assert_eq!(row["reference"], "truth");
        assert!(median(row) > 0.0 && median(row) < 0.02, "{row}");
    }
    // The smoother's row: scored against the truth too, and better than the causal estimators.
    assert_eq!(rows[2]["estimator"], "smoother");
    assert!(median(&rows[2]) < median(&rows[0]) && median(&rows[2]) < median(&rows[1]), "{rows:?}");
    let csv = temp("eval.csv");
    assert!(pbvs(&["evaluate", path.to_str().unwrap(), "--out", csv.to_str().unwrap()]).status.success());
    assert_eq!(
        std::fs::read_to_string(&csv).unwrap().lines().count(),
        1 + 6 + 1,
        "3 estimators × 2 filters + the smoother"
    );
    assert_usage_error(&pbvs(&["evaluate", path.to_str().unwrap(), "--out", "x.txt"]), "csv or .json");
    // --plot: one figure per log (FILE-<log>.png with several), PNG or SVG by extension.
    let png = temp("errors.png");
    let o = pbvs(&["evaluate", path.to_str().unwrap(), "--filter", "none", "--plot", png.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(&std::fs::read(&png).unwrap()[1..4], b"PNG");
    let copy = temp("eval2.mcap");
    std::fs::copy(&path, &copy).unwrap();
    let svg = temp("errors.svg");
    let o = pbvs(&[
        "evaluate",
        path.to_str().unwrap(),
        copy.to_str().unwrap(),
        "--estimator",
        "posit",
        "--filter",
        "none",
        "--plot",
        svg.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    for name in ["errors-eval.svg", "errors-eval2.svg"] {
        let text = std::fs::read_to_string(temp(name)).unwrap();
        assert!(text.contains("translation error against the truth") && text.contains("posit + none"));
    }
    assert_usage_error(&pbvs(&["evaluate", path.to_str().unwrap(), "--plot", "x.jpg"]), ".png or .svg");
    assert_usage_error(&pbvs(&["evaluate", "/nonexistent.mcap"]), "/nonexistent.mcap");
}

/// A tracks CSV of a camera approaching the default target (σ = 0 px), LED 3 hidden in frames
/// 10–14, no LED in frame 20.
fn tracks_csv() -> String {
    use pbvs_core::{LedTarget, PinholeIntrinsics, Situation};
    let (k, target) = (PinholeIntrinsics::default(), LedTarget::default());
    let mut csv = String::from("# test tracks\nstamp_ns,led_id,u_px,v_px\n");
    for f in 0..40u64 {
        let s = (-0.04 * f as f64).exp();
        let c_from_o =
            Situation::new(0.03 * s, -0.02 * s, 0.5 + 0.6 * s, 8.0 * s, -6.0 * s, 12.0 * s).to_pose();
        let stamp = f * 80_000_000;
        if f == 20 {
            csv += &format!("{stamp},,,\n");
            continue;
        }
        for (id, p) in target.points_in_object().iter().enumerate() {
            if id == 3 && (10..15).contains(&f) {
                continue;
            }
            let uv = k.project(&(c_from_o * p)).unwrap();
            csv += &format!("{stamp},{id},{},{}\n", uv.x, uv.y);
        }
    }
    csv
}

#[test]
fn import_csv_then_evaluate_against_the_smoother() {
    let csv = temp("tracks.csv");
    std::fs::write(&csv, tracks_csv()).unwrap();
    let log = temp("tracks.mcap");
    let o = pbvs(&["dataset", "import-csv", csv.to_str().unwrap(), "--out", log.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("40 images"), "{}", stdout(&o));
    let o = pbvs(&["inspect", log.to_str().unwrap()]);
    assert!(stdout(&o).contains("ground truth: no"), "{}", stdout(&o));
    let json = temp("tracks.json");
    let o = pbvs(&["evaluate", log.to_str().unwrap(), "--filter", "none", "--out", json.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let rows: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let rows = rows.as_array().unwrap();
    assert_eq!(rows.len(), 4, "3 estimators + the smoother");
    for row in &rows[..2] {
        // POSIT and LM: exact on noise-free pixels, so they agree with the smoother's reference
        // wherever they have a pose; 6 frames have fewer than 4 LEDs.
        assert_eq!(row["reference"], "smoother", "{row}");
        assert_eq!(row["failures"]["too_few_points"], 6, "{row}");
        assert!(row["translation_error_m"]["max"].as_f64().unwrap() < 1e-6, "{row}");
    }
    assert_eq!(rows[3]["estimator"], "smoother");
    assert_eq!(rows[3]["reference"], "none");

    // A target given as points (the default tetrahedron's, written out) imports the same frames.
    let target = temp("target.csv");
    let mut points = String::from("x_m,y_m,z_m\n");
    for p in pbvs_core::LedTarget::default().points_in_object() {
        points += &format!("{},{},{}\n", p.x, p.y, p.z);
    }
    std::fs::write(&target, points).unwrap();
    let log2 = temp("tracks2.mcap");
    let o = pbvs(&[
        "dataset",
        "import-csv",
        csv.to_str().unwrap(),
        "--out",
        log2.to_str().unwrap(),
        "--target-points",
        target.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
}

#[test]
fn import_csv_errors_name_the_line_and_exit_2() {
    let csv = temp("bad.csv");
    std::fs::write(&csv, "stamp_ns,led_id,u_px,v_px\n0,0,1,2\n0,0,nan,2\n").unwrap();
    let out = temp("bad.mcap");
    assert_usage_error(
        &pbvs(&["dataset", "import-csv", csv.to_str().unwrap(), "--out", out.to_str().unwrap()]),
        "line 3",
    );
    let target = temp("bad-target.csv");
    std::fs::write(&target, "x_m,y_m,z_m\n0,0,0\n1,0,0\n").unwrap();
    std::fs::write(&csv, tracks_csv()).unwrap();
    assert_usage_error(
        &pbvs(&[
            "dataset",
            "import-csv",
            csv.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--target-points",
            target.to_str().unwrap(),
        ]),
        "4 at least",
    );
    assert_usage_error(
        &pbvs(&["dataset", "import-csv", "/nonexistent.csv", "--out", out.to_str().unwrap()]),
        "/nonexistent.csv",
    );
}

#[test]
fn run_plot_draws_the_papers_figures() {
    let dir = temp("figures");
    let o = pbvs(&["run", "--iterations", "80", "--noise-px", "0.3", "--plot", dir.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    for stem in ["trajectory", "state", "control"] {
        assert_eq!(&std::fs::read(dir.join(format!("{stem}.png"))).unwrap()[1..4], b"PNG");
        let svg = std::fs::read_to_string(dir.join(format!("{stem}.svg"))).unwrap();
        assert!(svg.contains("experiment 1") && svg.contains("iteration") || stem == "trajectory", "{stem}");
    }
    let svg = std::fs::read_to_string(dir.join("control.svg")).unwrap();
    assert!(svg.contains("V (m/s)") && svg.contains("Ω (°/s)"));
    assert_usage_error(
        &pbvs(&["run", "--iterations", "5", "--plot", "/proc/nonexistent/x"]),
        "the directory /proc/nonexistent does not exist",
    );
}

/// Runs `pbvs` under a shell with its virtual memory limited to `kib` KiB.
fn pbvs_limited(kib: u64, args: &[&str]) -> Output {
    let quoted: Vec<String> = args.iter().map(|a| format!("'{a}'")).collect();
    Command::new("sh")
        .arg("-c")
        .arg(format!("ulimit -v {kib} && exec '{}' {}", env!("CARGO_BIN_EXE_pbvs"), quoted.join(" ")))
        .output()
        .expect("spawn sh")
}

#[test]
fn hostile_thread_counts_are_refused_not_a_panic() {
    // `--threads 100000` used to panic ("failed to spawn thread").
    for command in [["experiment", "robustness"], ["experiment", "forward-motion"]] {
        let o = pbvs(&[command[0], command[1], "--threads", "100000", "--out", temp("t").to_str().unwrap()]);
        assert_usage_error(&o, "100000");
        assert!(!stderr(&o).contains("panicked"), "{}", stderr(&o));
    }
    // 1024 threads (accepted) under a 1 GiB address-space limit: four workers a core are
    // started, so their stacks and memory fit (512 aborted in 5 of 13 tries).
    for _ in 0..2 {
        let out = temp("threads-1024");
        let o = pbvs_limited(
            1 << 20,
            &[
                "experiment",
                "robustness",
                "--threads",
                "1024",
                "--seeds",
                "1",
                "--iterations",
                "20",
                "--out",
                out.to_str().unwrap(),
            ],
        );
        assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    }
}

#[test]
fn memory_grows_with_what_is_kept() {
    // A two-million-step run keeps no steps: it fits in 600 MB of address space (it used to
    // reserve ~1 KB per iteration up front, 2 GB here, and abort).
    let o = pbvs_limited(600_000, &["run", "--iterations", "2000000"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("2000000 iterations"), "{}", stdout(&o));
    // A sweep too large for one process, or sharded into more shards than runs, is refused at
    // once (the second used to build 288 M jobs to run one).
    let out = temp("rb-huge");
    let o = pbvs_limited(
        600_000,
        &["experiment", "robustness", "--seeds", "1000000", "--out", out.to_str().unwrap()],
    );
    assert_usage_error(&o, "split the sweep");
    let o = pbvs_limited(
        600_000,
        &[
            "experiment",
            "robustness",
            "--seeds",
            "1000000",
            "--shard",
            "0/100000000000",
            "--out",
            out.to_str().unwrap(),
        ],
    );
    assert_usage_error(&o, "at most one shard per run");
}

fn config(name: &str, text: &str) -> std::path::PathBuf {
    let path = temp(name);
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn values_outside_the_models_validity_are_refused_with_their_key() {
    let cases = [
        // ~185 s per frame before: the iteration settings are bounded.
        (
            "iter.toml",
            "[estimator]\nmax_iterations = 4294967295\ntolerance = 1e-12\n",
            "estimator.max_iterations",
        ),
        ("tol.toml", "[estimator]\ntolerance = 1e-300\n", "estimator.tolerance"),
        // A gain whose squared speed overflows used to give a zero twist and rc 0.
        ("gain.toml", "[controller]\ngain = 1e155\n", "controller.gain"),
        // A desired pose 1e200 m away printed "iterations to 1 % 0" and "final error inf m".
        ("far.toml", "[desired]\nx_m = 1e200\n", "desired"),
        // Extra or non-numeric array elements were accepted and dropped.
        ("pp.toml", "[sensor]\nprincipal_point_error_px = [5, 0, 999]\n", "sensor.principal_point_error_px"),
        (
            "junk.toml",
            "[sensor]\nprincipal_point_error_px = [5, \"junk\"]\n",
            "sensor.principal_point_error_px",
        ),
        ("he.toml", "[robot]\nhand_eye_rotation_deg = [1, 2]\n", "robot.hand_eye_rotation_deg"),
        ("roll.toml", "[initial]\nroll_deg = 1e300\n", "initial.roll_deg"),
        // A period below a nanosecond never advanced the clock; a run past the log's u32
        // seconds or a latency of 1e297 s overflowed the plant's clock.
        ("dt.toml", "dt_secs = 1e-300\n", "dt_secs"),
        ("long.toml", "iterations = 10000000\ndt_secs = 1000.0\n[controller]\ngain = 1e-6\n", "iterations"),
        ("lat.toml", "[sensor]\nlatency_ms = 1e300\n", "sensor.latency_ms: 1e300"),
        // A lens distortion that folds the image over, in the world or in the loop's model.
        ("k.toml", "[sensor]\nradial_distortion = [-3.0, 0.0]\n", "sensor.radial_distortion"),
        ("k3.toml", "[sensor]\nradial_distortion = [0.1, 0.0, 0.01]\n", "sensor.radial_distortion"),
        ("kc.toml", "[calibration]\nradial_distortion = [0.0, 1e9]\n", "calibration.radial_distortion"),
        // Convergence is judged per leg: the calibration motion would stop at its first goal.
        (
            "cm.toml",
            "[controller]\ncalibration_motion = true\n[stop]\ntranslation_m = 0.001\n",
            "controller.calibration_motion",
        ),
        (
            "ki.toml",
            "[sensor]\nmodel = \"image\"\nradial_distortion = [0.1, 0.0]\n",
            "sensor.radial_distortion",
        ),
    ];
    for (name, text, key) in cases {
        let o = pbvs(&["run", "--config", config(name, text).to_str().unwrap()]);
        assert_usage_error(&o, key);
    }
    assert_usage_error(&pbvs(&["run", "--gain", "1e155"]), "controller.gain");
    assert_usage_error(&pbvs(&["run", "--gain", "25"]), "must be below 2");
}

#[test]
fn a_start_at_the_goal_is_reached_at_once() {
    // It used to print "not reached" for every residual.
    let path =
        config("at-goal.toml", "[initial]\nz_m = 1.2\nroll_deg = 15.0\npitch_deg = -15.0\nyaw_deg = -30.0\n");
    let o = pbvs(&["run", "--config", path.to_str().unwrap(), "--iterations", "20"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stdout(&o);
    for label in ["iterations to 10 %", "iterations to 1 %", "iterations to 1 mm"] {
        let line = out.lines().find(|l| l.starts_with(label)).unwrap();
        assert!(line.contains("0 (already there at the start)"), "{line}");
    }
}

#[test]
fn outputs_are_checked_first_and_never_lost() {
    // An existing CSV keeps its contents when the run is refused for another output (it used
    // to be emptied before the run).
    let csv = temp("keep.csv");
    std::fs::write(&csv, "precious\n").unwrap();
    let not_a_dir = temp("plain-file");
    std::fs::write(&not_a_dir, "").unwrap();
    let o = pbvs(&["run", "--csv", csv.to_str().unwrap(), "--plot", not_a_dir.to_str().unwrap()]);
    assert_usage_error(&o, "is a file, expected a directory");
    let o = pbvs(&["run", "--csv", csv.to_str().unwrap(), "--record", "/nonexistent/dir/x.mcap"]);
    assert_usage_error(&o, "does not exist");
    assert_eq!(std::fs::read_to_string(&csv).unwrap(), "precious\n");
    // The same path for two outputs is refused (it gave an unreadable log and rc 0).
    let same = temp("same.out");
    let o = pbvs(&["run", "--csv", same.to_str().unwrap(), "--record", same.to_str().unwrap()]);
    assert_usage_error(&o, "are the same file");
    assert!(!same.exists());
    // Written when complete, with no temporary file left behind.
    let o = pbvs(&["run", "--iterations", "10", "--csv", csv.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(std::fs::read_to_string(&csv).unwrap().lines().count(), 11);
    let dir = csv.parent().unwrap();
    let leftovers: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .filter_map(Result::ok)
        .filter(|e| e.file_name().to_string_lossy().contains(".pbvs-"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}

#[test]
fn evaluate_checks_outputs_first_and_keeps_the_good_logs() {
    let (a, b) = (temp("ev-a"), temp("ev-b"));
    std::fs::create_dir_all(&a).unwrap();
    std::fs::create_dir_all(&b).unwrap();
    let (la, lb) = (a.join("x.mcap"), b.join("x.mcap"));
    for (log, seed) in [(&la, "1"), (&lb, "2")] {
        let o = pbvs(&[
            "run",
            "--iterations",
            "30",
            "--noise-px",
            "0.3",
            "--seed",
            seed,
            "--record",
            log.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    // Two logs named x.mcap: two figures, not one written twice.
    let png = temp("ev.png");
    let o = pbvs(&[
        "evaluate",
        la.to_str().unwrap(),
        lb.to_str().unwrap(),
        "--filter",
        "none",
        "--plot",
        png.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    for name in ["ev-1-x.png", "ev-2-x.png"] {
        assert_eq!(&std::fs::read(temp(name)).unwrap()[1..4], b"PNG", "{name}");
    }
    // A bad --out is refused before any log is evaluated: no table.
    let o = pbvs(&["evaluate", la.to_str().unwrap(), "--out", temp("rows.txt").to_str().unwrap()]);
    assert_usage_error(&o, ".csv or .json");
    assert!(stdout(&o).is_empty(), "{}", stdout(&o));
    // One bad log among good ones: the table and --out keep the good ones; the exit code says
    // one failed.
    let junk = temp("junk-log.mcap");
    std::fs::write(&junk, b"not a log").unwrap();
    let json = temp("good-rows.json");
    let o = pbvs(&[
        "evaluate",
        la.to_str().unwrap(),
        junk.to_str().unwrap(),
        "--estimator",
        "posit",
        "--filter",
        "none",
        "--out",
        json.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("junk-log.mcap") && stderr(&o).contains("1 of 2 logs"), "{}", stderr(&o));
    let rows: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(rows.as_array().unwrap().len(), 2, "posit + the smoother of the good log");
    // A smoother noise that is not a positive number is refused (it only warned, rc 0).
    for sigma in ["0", "-1", "nan"] {
        assert_usage_error(
            &pbvs(&["evaluate", la.to_str().unwrap(), "--smoother-sigma-px", sigma]),
            "--smoother-sigma-px",
        );
    }
}

#[test]
fn error_messages_say_each_cause_once() {
    // `(os error 2): … (os error 2)` before.
    let o = pbvs(&["run", "--config", "/nonexistent/scenario.toml"]);
    assert_eq!(stderr(&o).matches("os error 2").count(), 1, "{}", stderr(&o));
    let o = pbvs(&["inspect", "/nonexistent.mcap"]);
    assert_eq!(stderr(&o).matches("os error 2").count(), 1, "{}", stderr(&o));
    // This one said "io: No such file or directory (os error 2): No such file or directory (os
    // error 2)"; the output is now checked first, and named once.
    let csv = temp("one.csv");
    std::fs::write(&csv, "stamp_ns,led_id,u_px,v_px\n0,0,1,2\n").unwrap();
    let o = pbvs(&["dataset", "import-csv", csv.to_str().unwrap(), "--out", "/nonexistent/x.mcap"]);
    assert_usage_error(&o, "/nonexistent/x.mcap");
    assert!(stderr(&o).matches("/nonexistent").count() <= 2 && !stderr(&o).contains("): "), "{}", stderr(&o));
}

#[test]
fn import_csv_refuses_stamps_and_targets_it_cannot_represent() {
    // 5e18 ns was written as sec = 705032704 (a u32 wrap) with the message time at 5e18.
    let csv = temp("late.csv");
    std::fs::write(&csv, "stamp_ns,led_id,u_px,v_px\n5000000000000000000,0,100,100\n").unwrap();
    let out = temp("late.mcap");
    let o = pbvs(&["dataset", "import-csv", csv.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert_usage_error(&o, "line 2");
    assert!(stderr(&o).contains("u32"), "{}", stderr(&o));
    // Coplanar, collinear or repeated LEDs: every frame would be Degenerate.
    std::fs::write(&csv, tracks_csv()).unwrap();
    for (name, points, needle) in [
        ("flat.csv", "x_m,y_m,z_m\n0,0,0\n0.1,0,0\n0.1,0.1,0\n0,0.1,0\n", "coplanar"),
        ("line.csv", "x_m,y_m,z_m\n0,0,0\n0.1,0,0\n0.2,0,0\n0.3,0,0\n", "collinear"),
        ("twice.csv", "x_m,y_m,z_m\n0,0,0\n0.1,0,0\n0,0.1,0\n0,0,0\n0,0,0.1\n", "same place"),
    ] {
        let target = temp(name);
        std::fs::write(&target, points).unwrap();
        let o = pbvs(&[
            "dataset",
            "import-csv",
            csv.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--target-points",
            target.to_str().unwrap(),
        ]);
        assert_usage_error(&o, needle);
    }
    // An edge whose millimetres overflow: it was written as `"x": null`, an unreadable log.
    let o = pbvs(&[
        "dataset",
        "import-csv",
        csv.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--target-edge-m",
        "1e308",
    ]);
    assert_usage_error(&o, "--target-edge-m 1e308: LED 0");
    assert!(!out.exists(), "nothing is written for a refused import");
}

/// Spawns `pbvs run` with a long recording, waits until it is streaming, sends `signal`, and
/// returns its output and the log's bytes.
fn interrupted_run(signal: &str) -> (Output, Vec<u8>) {
    let log = temp(&format!("interrupted-{signal}.mcap"));
    let _ = std::fs::remove_file(&log);
    let mut child = Command::new(env!("CARGO_BIN_EXE_pbvs"))
        .args(["run", "--iterations", "10000000", "--noise-px", "0.2", "--record", log.to_str().unwrap()])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // The recorder writes at the path, closing a chunk every 25 frames; wait for some.
    let start = std::time::Instant::now();
    while !std::fs::metadata(&log).is_ok_and(|m| m.len() > 100_000) {
        if start.elapsed().as_secs() > 60 {
            let _ = child.kill();
            let _ = child.wait();
            panic!("the run did not start recording");
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let status =
        Command::new("kill").args([&format!("-{signal}"), &child.id().to_string()]).status().unwrap();
    assert!(status.success());
    let o = child.wait_with_output().unwrap();
    (o, std::fs::read(&log).expect("the log is at its path"))
}

/// SIGINT and SIGTERM: the log is finished with its summary, the table printed, the exit code
/// 128 + n.
fn gently_interrupted_run(signal: &str, code: i32) {
    let (o, bytes) = interrupted_run(signal);
    assert_eq!(o.status.code(), Some(code), "{}", stderr(&o));
    assert!(stdout(&o).contains("stopped by                        interrupted"), "{}", stdout(&o));
    let episode = pbvs_datasets::read_episode(&bytes).unwrap();
    assert!(episode.truncated.is_none(), "the log was finished with its summary: {:?}", episode.truncated);
    assert!(episode.observations.len() >= 25, "{}", episode.observations.len());
}

/// `kill -9`: nothing runs after it, yet the path holds a complete MCAP file of every frame to
/// the last closed chunk — the provisional footer (no summary) the recorder writes with each
/// chunk — so a reader that trusts the footer opens it (checked with Python's `mcap` in CI).
#[test]
fn a_killed_recording_leaves_a_valid_file_at_its_path() {
    let (o, bytes) = interrupted_run("KILL");
    assert_eq!(o.status.code(), None, "killed by a signal");
    let footer = &bytes[bytes.len() - 37..];
    assert_eq!(&footer[29..], b"\x89MCAP0\r\n", "ends with the magic");
    assert_eq!(footer[0], 0x02, "a footer record before it");
    assert_eq!(&footer[9..29], &[0; 20], "with no summary: read linearly");
    let episode = pbvs_datasets::read_episode(&bytes).unwrap();
    assert!(episode.truncated.is_none(), "{:?}", episode.truncated);
    assert!(
        episode.observations.len() >= 25 && episode.observations.len().is_multiple_of(25),
        "{}",
        episode.observations.len()
    );
}

#[test]
fn sigint_and_sigterm_finish_the_log_and_print_the_table() {
    gently_interrupted_run("INT", 130);
    gently_interrupted_run("TERM", 143);
}

/// A closed standard output (`pbvs … | head -1`) ends the process quietly with 141, as SIGPIPE
/// would, instead of a panic.
#[test]
fn a_closed_stdout_is_not_a_panic() {
    let data = concat!(env!("CARGO_MANIFEST_DIR"), "/../datasets/data/exp1-0.5px.mcap");
    for args in [vec!["inspect", data], vec!["run", "--iterations", "50"]] {
        let mut child = Command::new(env!("CARGO_BIN_EXE_pbvs"))
            .args(&args)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        drop(child.stdout.take()); // the reader goes away before the first line is written
        let out = child.wait_with_output().unwrap();
        let err = stderr(&out);
        assert!(!err.contains("panicked"), "{args:?}: {err}");
        assert!(matches!(out.status.code(), Some(141) | Some(0)), "{args:?}: {:?} {err}", out.status);
    }
}

/// An output that is the command's input (by the same path, another spelling, or a hard link)
/// is refused before anything is read or written: `detect X --out X` and `dataset convert X X`
/// turned a ROS 2 bag into a JSON log over itself, losing the topics pbvs does not read.
#[test]
fn an_output_that_is_an_input_is_refused_and_the_input_kept() {
    let log = temp("self.mcap");
    let o = pbvs(&["run", "--iterations", "5", "--record", log.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let before = std::fs::read(&log).unwrap();
    let dotted = log.parent().unwrap().join(".").join("self.mcap");
    let linked = temp("self-link.mcap");
    let _ = std::fs::remove_file(&linked);
    std::fs::hard_link(&log, &linked).unwrap();
    let (l, d, h) = (log.to_str().unwrap(), dotted.to_str().unwrap(), linked.to_str().unwrap());
    for args in [
        vec!["detect", l, "--out", l],
        vec!["detect", l, "--out", h],
        vec!["dataset", "convert", l, d, "--to", "ros2"],
        vec!["dataset", "convert", l, h, "--to", "json"],
    ] {
        assert_usage_error(&pbvs(&args), "is the input");
        assert_eq!(std::fs::read(&log).unwrap(), before, "{args:?} changed its input");
    }
    let csv = temp("self-tracks.csv");
    std::fs::write(&csv, tracks_csv()).unwrap();
    let c = csv.to_str().unwrap();
    assert_usage_error(&pbvs(&["dataset", "import-csv", c, "--out", c]), "is the input");
    assert_eq!(std::fs::read_to_string(&csv).unwrap(), tracks_csv());
}

/// Every subcommand exits as the README promises: 0 success, 1 a run (or a calibration) that
/// aborted, 2 bad input (flags, files, outputs, an address in use), 128 + n on signal n.
#[test]
fn every_subcommand_exits_as_documented() {
    let good = temp("codes-good.mcap");
    // 6 frames: a log to read, too short to calibrate from (10 frames at least).
    assert!(pbvs(&["run", "--iterations", "6", "--record", good.to_str().unwrap()]).status.success());
    let junk = temp("codes-junk.mcap");
    std::fs::write(&junk, "not an MCAP file").unwrap();
    let refuse = temp("codes-refuse.toml");
    std::fs::write(&refuse, "[initial]\nroll_deg = 85.0\n[controller]\nsingularity = \"refuse\"\n").unwrap();
    let csv = temp("codes-tracks.csv");
    std::fs::write(&csv, tracks_csv()).unwrap();
    let taken = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let busy = taken.local_addr().unwrap().to_string();
    let free = || std::net::UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap().to_string();
    let (g, j, r, c) =
        (good.to_str().unwrap(), junk.to_str().unwrap(), refuse.to_str().unwrap(), csv.to_str().unwrap());
    let out = |name: &str| temp(name).to_str().unwrap().to_owned();
    let (o1, o2, o3, o4) =
        (out("codes-o1.mcap"), out("codes-o2.mcap"), out("codes-o3.json"), out("codes-o4.mcap"));
    let (f1, f2, f3) = (free(), free(), free());
    let table: Vec<(Vec<&str>, i32)> = vec![
        (vec!["run", "--iterations", "3"], 0),
        (vec!["run", "--config", r], 1),
        (vec!["run", "--gain", "-1"], 2),
        (vec!["run", "--csv", "/nonexistent/dir/x.csv"], 2),
        (vec!["inspect", g], 0),
        (vec!["inspect", j], 2),
        (vec!["evaluate", g, "--estimator", "posit", "--filter", "none", "--out", &o3], 0),
        (vec!["evaluate", j, "--out", &o3], 2),
        (vec!["evaluate", g, "--out", g], 2),
        (vec!["evaluate", g, "--config", r], 2),
        (vec!["calibrate", g], 1),
        (vec!["calibrate", j], 2),
        (vec!["calibrate", g, "--out", "/nonexistent/x.toml"], 2),
        (vec!["detect", g, "--out", &o1], 2),
        (vec!["detect", j, "--out", &o1], 2),
        (vec!["dataset", "convert", g, &o2, "--to", "ros2"], 0),
        (vec!["dataset", "convert", j, &o2, "--to", "ros2"], 2),
        (vec!["dataset", "import-csv", c, "--out", &o4], 0),
        (vec!["dataset", "import-csv", j, "--out", &o4], 2),
        (vec!["dataset", "generate", "--out", "/nonexistent/dir"], 2),
        (vec!["experiment", "robustness", "--threads", "0"], 2),
        (vec!["experiment", "forward-motion", "--out", "/nonexistent/dir"], 2),
        (vec!["serve", "--listen", &busy, "--wait-s", "0.2"], 2),
        (vec!["serve", "--listen", &f1, "--wait-s", "0.2"], 1),
        (vec!["serve", "--max-image-age-ms", "0"], 2),
        (vec!["sim", "serve", "--listen", &busy, "--duration-s", "0.2"], 2),
        (vec!["sim", "serve", "--listen", &f2, "--servo", &f3, "--duration-s", "0.2"], 0),
        (vec!["frobnicate"], 2),
    ];
    for (args, code) in &table {
        let o = pbvs(args);
        assert_eq!(o.status.code(), Some(*code), "pbvs {}: {}", args.join(" "), stderr(&o));
        if *code == 2 {
            assert!(!stderr(&o).trim().is_empty(), "pbvs {}: no reason given", args.join(" "));
        }
    }
    // evaluate's refused log left the table it wrote before as it was (it wrote an empty file).
    let rows: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&o3).unwrap()).unwrap();
    assert!(rows.as_array().is_some_and(|r| !r.is_empty()), "{rows}");
    // A signal: 128 + n, for the long-running commands too (sim serve exited 0).
    for (signal, code) in [("INT", 130), ("TERM", 143)] {
        let (l, s) = (free(), free());
        let child = Command::new(env!("CARGO_BIN_EXE_pbvs"))
            .args(["sim", "serve", "--listen", &l, "--servo", &s, "--duration-s", "30"])
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        std::thread::sleep(std::time::Duration::from_millis(500));
        assert!(
            Command::new("kill")
                .args([&format!("-{signal}"), &child.id().to_string()])
                .status()
                .unwrap()
                .success()
        );
        let o = child.wait_with_output().unwrap();
        assert_eq!(o.status.code(), Some(code), "sim serve on SIG{signal}: {}", stderr(&o));
    }
    drop(taken);
}
