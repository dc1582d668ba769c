//! `pbvs`: run the seed paper's experiments and any scenario.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context as _;
use clap::{Parser, Subcommand};
use pbvs_cli::{ControllerKind, EstimatorKind, FilterKind, Scenario, record::Recorder, report};
use pbvs_control::StopReason;
use pbvs_core::{LedTarget, PinholeIntrinsics};

/// Position-based visual servoing: simulate, estimate, control.
#[derive(Parser, Debug)]
#[command(name = "pbvs", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Run one closed-loop episode and print the paper's table (default: experiment 1).
    Run(RunArgs),
    /// Describe MCAP logs: topics, message counts, duration, metadata, ground truth.
    Inspect(InspectArgs),
    /// Replay logs' LED points through every chosen estimator × filter and compare them.
    Evaluate(EvaluateArgs),
    /// Studies made of many runs.
    Experiment {
        #[command(subcommand)]
        command: ExperimentCommand,
    },
    /// Shipped datasets.
    Dataset {
        #[command(subcommand)]
        command: DatasetCommand,
    },
}

#[derive(clap::Args, Debug)]
#[command(allow_negative_numbers = true)]
struct RunArgs {
    /// The paper's experiment: 1 (0.5 m → 1.2 m, rpy 15/−15/−30°) or 2 (the reverse).
    #[arg(long, value_parser = clap::value_parser!(u8).range(1..=2), conflicts_with = "config")]
    experiment: Option<u8>,
    /// A TOML scenario (missing keys take experiment 1's values).
    #[arg(long, value_name = "FILE.toml")]
    config: Option<PathBuf>,
    /// Pose estimator.
    #[arg(long, value_enum)]
    estimator: Option<EstimatorKind>,
    /// Pose filter.
    #[arg(long, value_enum)]
    filter: Option<FilterKind>,
    /// Controller.
    #[arg(long, value_enum)]
    controller: Option<ControllerKind>,
    /// Controller gain K (1/s).
    #[arg(long)]
    gain: Option<f64>,
    /// Gaussian pixel noise, standard deviation (px).
    #[arg(long)]
    noise_px: Option<f64>,
    /// RNG seed of the sensor noise.
    #[arg(long)]
    seed: Option<u64>,
    /// Identical LEDs: the sensor emits unlabeled points and a matcher assigns them.
    #[arg(long)]
    unlabeled: bool,
    /// Number of iterations.
    #[arg(long)]
    iterations: Option<usize>,
    /// Write one CSV row per iteration to this file.
    #[arg(long, value_name = "FILE.csv")]
    csv: Option<PathBuf>,
    /// Record the run as an MCAP log (docs/log-format.md), streamed as it runs.
    #[arg(long, value_name = "FILE.mcap")]
    record: Option<PathBuf>,
    /// Draw the paper's figures for the run into DIR (trajectory, state, control; PNG and SVG).
    #[arg(long, value_name = "DIR")]
    plot: Option<PathBuf>,
}

#[derive(Subcommand, Debug)]
enum ExperimentCommand {
    /// Is the 3-D sensor noisier moving towards the target (exp 2) than away (exp 1)? Which
    /// mechanism makes it so? Writes a markdown report, a CSV and the overlay figure.
    ForwardMotion(ForwardMotionArgs),
    /// Monte Carlo sweeps (pixel noise, LED model error, hand-eye error, latency) for every
    /// estimator × filter × controller: success rate, iterations to 1 %, final error, path
    /// straightness, peak twist; CSV and plots. Parallel, deterministic, shardable.
    Robustness(RobustnessArgs),
}

#[derive(clap::Args, Debug)]
struct RobustnessArgs {
    /// Runs per cell (axis level × estimator × filter × controller).
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..=1_000_000))]
    seeds: u64,
    /// Base seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Iterations per run.
    #[arg(long, default_value_t = 200, value_parser = clap::value_parser!(u64).range(1..=100_000))]
    iterations: u64,
    /// Worker threads (default: every core).
    #[arg(long)]
    threads: Option<usize>,
    /// Run only shard i of n (`i/n`, 0-based) and write its runs to OUT/runs-i-of-n.csv.
    #[arg(long, value_name = "i/n", conflicts_with = "merge")]
    shard: Option<String>,
    /// Merge shards' runs-*.csv files into the full tables and plots.
    #[arg(long, value_name = "RUNS.csv", num_args = 1..)]
    merge: Vec<PathBuf>,
    /// Instead of the sweep: time 10,000 episodes of 200 steps (POSIT + non-linear law, 0.5 px).
    #[arg(long, conflicts_with_all = ["merge", "shard"])]
    bench: bool,
    /// Output directory.
    #[arg(long, default_value = "robustness")]
    out: PathBuf,
}

#[derive(clap::Args, Debug)]
struct ForwardMotionArgs {
    /// Runs per experiment and configuration.
    #[arg(long, default_value_t = 200, value_parser = clap::value_parser!(u64).range(2..=100_000))]
    seeds: u64,
    /// Base seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Iterations per run (the noise window is iterations 4–28).
    #[arg(long, default_value_t = 60, value_parser = clap::value_parser!(u64).range(33..=100_000))]
    iterations: u64,
    /// Worker threads (default: every core).
    #[arg(long)]
    threads: Option<usize>,
    /// Output directory.
    #[arg(long, default_value = "forward-motion")]
    out: PathBuf,
}

#[derive(Subcommand, Debug)]
enum DatasetCommand {
    /// Write the datasets of datasets/data/ (byte for byte from their seeds).
    Generate {
        /// Output directory.
        #[arg(long, default_value = "datasets/data")]
        out: PathBuf,
    },
    /// Convert LED pixel tracks (CSV: stamp_ns,led_id,u_px,v_px; docs/log-format.md) to a log.
    ImportCsv(ImportArgs),
}

#[derive(clap::Args, Debug)]
#[command(allow_negative_numbers = true)]
struct ImportArgs {
    /// The tracks.
    #[arg(value_name = "TRACKS.csv")]
    csv: PathBuf,
    /// The log to write.
    #[arg(long, value_name = "LOG.mcap")]
    out: PathBuf,
    /// Focal length along u (px).
    #[arg(long, default_value_t = 800.0)]
    fx: f64,
    /// Focal length along v (px); default: fx.
    #[arg(long)]
    fy: Option<f64>,
    /// Principal point u (px); default: the image centre.
    #[arg(long)]
    cx: Option<f64>,
    /// Principal point v (px); default: the image centre.
    #[arg(long)]
    cy: Option<f64>,
    /// Image width (px).
    #[arg(long, default_value_t = 768)]
    width: u32,
    /// Image height (px).
    #[arg(long, default_value_t = 576)]
    height: u32,
    /// The target: a regular tetrahedron of this edge (m), centred, LED ids as pbvs numbers them.
    #[arg(long, default_value_t = 0.1, conflicts_with = "target_points")]
    target_edge_m: f64,
    /// The target's LEDs instead, one per row (CSV header x_m,y_m,z_m; id = row index).
    #[arg(long, value_name = "FILE.csv")]
    target_points: Option<PathBuf>,
}

#[derive(clap::Args, Debug)]
struct EvaluateArgs {
    /// MCAP logs to replay.
    #[arg(required = true, value_name = "LOG.mcap")]
    logs: Vec<PathBuf>,
    /// Estimators, comma-separated.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "posit,lm,ekf")]
    estimator: Vec<EstimatorKind>,
    /// Filters, comma-separated.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "none,cv-kalman")]
    filter: Vec<FilterKind>,
    /// Also write the rows to FILE.csv or FILE.json.
    #[arg(long, value_name = "FILE")]
    out: Option<PathBuf>,
    /// Draw each log's errors over time to FILE.png or FILE.svg (with several logs:
    /// FILE-<log>.png, one per log).
    #[arg(long, value_name = "FILE.png")]
    plot: Option<PathBuf>,
    /// Skip the batch smoother (no smoother row; logs without ground truth get no reference).
    #[arg(long)]
    no_smoother: bool,
    /// The pixel noise the smoother assumes (px); by default it is estimated from each log's
    /// per-frame fits.
    #[arg(long)]
    smoother_sigma_px: Option<f64>,
}

#[derive(clap::Args, Debug)]
struct InspectArgs {
    /// MCAP logs to describe.
    #[arg(required = true, value_name = "LOG.mcap")]
    logs: Vec<PathBuf>,
}

/// A failure with its exit code: 2 for bad input (flags, files), 1 for a run that aborted.
struct Failure(u8, anyhow::Error);

fn scenario_of(args: &RunArgs) -> anyhow::Result<Scenario> {
    let mut scenario = match &args.config {
        Some(path) => {
            let text =
                std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
            Scenario::from_toml(&text).with_context(|| format!("{}", path.display()))?
        }
        None => Scenario::experiment(args.experiment.unwrap_or(1)).context("unknown experiment")?,
    };
    if let Some(v) = args.estimator {
        scenario.estimator.kind = v;
    }
    if let Some(v) = args.filter {
        scenario.filter.kind = v;
    }
    if let Some(v) = args.controller {
        scenario.controller.kind = v;
    }
    if let Some(v) = args.gain {
        scenario.controller.gain = v;
    }
    if let Some(v) = args.noise_px {
        scenario.sensor.noise_px = v;
    }
    if let Some(v) = args.seed {
        scenario.sensor.seed = v;
    }
    if args.unlabeled {
        scenario.sensor.unlabeled = true;
    }
    if let Some(v) = args.iterations {
        scenario.iterations = v;
    }
    scenario.validate().context("invalid scenario")?;
    Ok(scenario)
}

fn run(args: &RunArgs) -> Result<(), Failure> {
    let scenario = scenario_of(args).map_err(|e| Failure(2, e))?;
    // Open the CSV before running, so a bad path fails fast and loses no work.
    let mut csv = match &args.csv {
        Some(path) => Some((
            path,
            std::fs::File::create(path)
                .with_context(|| format!("creating {}", path.display()))
                .map_err(|e| Failure(2, e))?,
        )),
        None => None,
    };
    let mut recorder = match &args.record {
        Some(path) => Some(
            Recorder::create(path, &scenario)
                .with_context(|| format!("creating {}", path.display()))
                .map_err(|e| Failure(2, e))?,
        ),
        None => None,
    };
    let episode = scenario.build().run_with(scenario.stop_rule(), |step| {
        if let Some(r) = &mut recorder {
            r.step(step);
        }
    });
    if let (Some(r), Some(path)) = (recorder, &args.record) {
        r.finish().with_context(|| format!("writing {}", path.display())).map_err(|e| Failure(2, e))?;
    }
    print!("{}", report::table(&scenario, &episode));
    if let Some(dir) = &args.plot {
        let files = pbvs_cli::figures::write_run_figures(&episode, &scenario.name, dir)
            .with_context(|| format!("drawing into {}", dir.display()))
            .map_err(|e| Failure(2, e))?;
        for f in files {
            eprintln!("pbvs: wrote {}", f.display());
        }
    }
    if let Some((path, file)) = &mut csv {
        let mut w = std::io::BufWriter::new(file);
        report::write_csv(&episode, &mut w)
            .and_then(|()| std::io::Write::flush(&mut w))
            .with_context(|| format!("writing {}", path.display()))
            .map_err(|e| Failure(2, e))?;
    }
    match episode.stop {
        StopReason::Aborted(e) => Err(Failure(1, anyhow::Error::new(e).context("the run aborted"))),
        _ => Ok(()),
    }
}

/// A log's bytes and its reading; a file that cannot be read or parsed is a usage error (2).
fn read_log(path: &std::path::Path) -> Result<(Vec<u8>, pbvs_datasets::Episode), Failure> {
    let bytes = std::fs::read(path)
        .with_context(|| format!("reading {}", path.display()))
        .map_err(|e| Failure(2, e))?;
    let log = pbvs_datasets::read_episode(&bytes)
        .with_context(|| format!("{}", path.display()))
        .map_err(|e| Failure(2, e))?;
    Ok((bytes, log))
}

fn inspect(args: &InspectArgs) -> Result<(), Failure> {
    for path in &args.logs {
        let (bytes, log) = read_log(path)?;
        print!("{}", report::inspection(&path.display().to_string(), bytes.len(), &log));
    }
    Ok(())
}

fn evaluate(args: &EvaluateArgs) -> Result<(), Failure> {
    if let Some(plot) = &args.plot
        && !matches!(plot.extension().and_then(|e| e.to_str()), Some("png" | "svg"))
    {
        return Err(Failure(2, anyhow::anyhow!("--plot {}: figures are .png or .svg files", plot.display())));
    }
    let mut rows = Vec::new();
    for path in &args.logs {
        let (_, log) = read_log(path)?;
        if let Some(t) = &log.truncated {
            eprintln!(
                "pbvs: warning: {} is truncated at byte {} ({}); evaluating its complete frames",
                path.display(),
                t.offset,
                t.reason
            );
        }
        let name =
            path.file_name().map_or_else(|| path.display().to_string(), |n| n.to_string_lossy().into_owned());
        let smoother = match (args.no_smoother, log.intrinsics, &log.target) {
            (false, Some(k), Some(target)) => {
                Some(pbvs_smoother::Smoother::new(k, target.clone()).pixel_std_px(args.smoother_sigma_px))
            }
            _ => None,
        };
        let reference = pbvs_cli::evaluate::reference(&log, smoother);
        if let Some(w) = &reference.warning {
            eprintln!("pbvs: warning: {}: {w}", path.display());
        }
        let first = rows.len();
        for &e in &args.estimator {
            for &f in &args.filter {
                rows.push(
                    pbvs_cli::evaluate::evaluate(&name, &log, e, f, &reference)
                        .map_err(|m| Failure(2, anyhow::anyhow!("{}: {m}", path.display())))?,
                );
            }
        }
        rows.extend(pbvs_cli::evaluate::smoother_row(&name, &log, &reference));
        if let Some(plot) = &args.plot {
            let file = if args.logs.len() == 1 {
                plot.clone()
            } else {
                let stem = plot.file_stem().map_or_else(String::new, |s| s.to_string_lossy().into_owned());
                let log_stem =
                    path.file_stem().map_or_else(String::new, |s| s.to_string_lossy().into_owned());
                let ext = plot.extension().map_or_else(String::new, |e| e.to_string_lossy().into_owned());
                plot.with_file_name(format!("{stem}-{log_stem}.{ext}"))
            };
            let these: Vec<_> = rows[first..].iter().collect();
            let panels = pbvs_cli::evaluate::panels(&these);
            if panels.iter().all(|p| p.series.is_empty()) {
                eprintln!("pbvs: warning: {}: no reference to plot errors against", path.display());
            } else {
                pbvs_cli::plot::draw(&file, &format!("pbvs evaluate: {name}"), &panels)
                    .map_err(|e| Failure(2, e.into()))?;
                eprintln!("pbvs: wrote {}", file.display());
            }
        }
    }
    print!("{}", pbvs_cli::evaluate::table(&rows));
    if let Some(out) = &args.out {
        let text = match out.extension().and_then(|e| e.to_str()) {
            Some("json") => serde_json::to_string_pretty(&rows).map_err(|e| Failure(2, e.into()))?,
            Some("csv") => pbvs_cli::evaluate::csv(&rows),
            _ => {
                return Err(Failure(2, anyhow::anyhow!("--out {}: use a .csv or .json file", out.display())));
            }
        };
        std::fs::write(out, text)
            .with_context(|| format!("writing {}", out.display()))
            .map_err(|e| Failure(2, e))?;
    }
    Ok(())
}

fn forward_motion(args: &ForwardMotionArgs) -> Result<(), Failure> {
    use pbvs_cli::experiments::forward_motion as fm;
    let options = fm::Options {
        seeds: args.seeds as usize,
        base_seed: args.seed,
        iterations: args.iterations as usize,
        threads: args.threads.unwrap_or_else(pbvs_cli::experiments::available_threads).max(1),
    };
    let last = std::sync::atomic::AtomicUsize::new(0);
    let study = fm::run(&options, |done, total| {
        let decile = done * 10 / total;
        if last.fetch_max(decile, std::sync::atomic::Ordering::Relaxed) < decile {
            eprint!("\rpbvs: {done}/{total} runs");
        }
    });
    eprintln!();
    print!("{}", fm::table(&study));
    println!();
    print!("{}", study.verdict);
    println!(
        "({} runs in {:.1} s on {} threads)",
        2 * fm::mechanisms().len() * options.seeds,
        study.seconds,
        options.threads
    );
    let command = format!(
        "pbvs experiment forward-motion --seeds {} --seed {} --iterations {}",
        args.seeds, args.seed, args.iterations
    );
    let files = fm::write(&study, &args.out, &command)
        .with_context(|| format!("writing {}", args.out.display()))
        .map_err(|e| Failure(2, e))?;
    for f in files {
        eprintln!("pbvs: wrote {}", f.display());
    }
    Ok(())
}

fn progress_bar(total: usize) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(total as u64);
    if let Ok(style) =
        indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} runs, {per_sec}, eta {eta}")
    {
        bar.set_style(style);
    }
    bar
}

fn robustness(args: &RobustnessArgs) -> Result<(), Failure> {
    use pbvs_cli::experiments::robustness as rb;
    let usage = |m: String| Failure(2, anyhow::anyhow!(m));
    let threads = args.threads.unwrap_or_else(pbvs_cli::experiments::available_threads).max(1);
    let io = |p: &std::path::Path, e: std::io::Error| Failure(2, anyhow::anyhow!("{}: {e}", p.display()));
    std::fs::create_dir_all(&args.out).map_err(|e| io(&args.out, e))?;
    if args.bench {
        let start = std::time::Instant::now();
        let episodes: Vec<u64> = (0..10_000).collect();
        let bar = progress_bar(episodes.len());
        let steps: Vec<usize> = pbvs_cli::experiments::parallel_map(
            &episodes,
            threads,
            |&i| {
                let mut s = Scenario::experiment(1 + (i % 2) as u8).expect("built in");
                s.sensor.noise_px = 0.5;
                s.sensor.seed = i;
                s.iterations = 200;
                s.build().run(pbvs_control::StopRule::iterations(200)).steps.len()
            },
            |_| bar.inc(1),
        );
        bar.finish_and_clear();
        let seconds = start.elapsed().as_secs_f64();
        let total: usize = steps.iter().sum();
        println!(
            "{} episodes, {total} steps (POSIT + non-linear law, 0.5 px) in {seconds:.2} s on {threads} threads: \
             {:.0} episodes/s, {:.2} µs per step per thread",
            episodes.len(),
            episodes.len() as f64 / seconds,
            seconds * 1e6 * threads as f64 / total as f64
        );
        return Ok(());
    }
    let results = if args.merge.is_empty() {
        let shard = match &args.shard {
            None => (0, 1),
            Some(text) => {
                let parsed = text.split_once('/').and_then(|(a, b)| Some((a.parse().ok()?, b.parse().ok()?)));
                match parsed {
                    Some((i, n)) if n > 0 && i < n => (i, n),
                    _ => return Err(usage(format!("--shard {text}: expected i/n with 0 ≤ i < n"))),
                }
            }
        };
        let options = rb::Options {
            seeds: args.seeds as usize,
            base_seed: args.seed,
            iterations: args.iterations as usize,
            threads,
            shard,
        };
        let total = rb::jobs(options.seeds).len().div_ceil(shard.1);
        let bar = progress_bar(total);
        let start = std::time::Instant::now();
        let results = rb::run(&options, |_, _| bar.inc(1));
        bar.finish_and_clear();
        eprintln!(
            "pbvs: {} runs of {} iterations in {:.1} s on {threads} threads",
            results.len(),
            options.iterations,
            start.elapsed().as_secs_f64()
        );
        if args.shard.is_some() {
            let path = args.out.join(format!("runs-{}-of-{}.csv", shard.0, shard.1));
            std::fs::write(&path, rb::runs_csv(&results)).map_err(|e| io(&path, e))?;
            println!(
                "{}: shard {}/{}, {} runs; merge every shard with --merge",
                path.display(),
                shard.0,
                shard.1,
                results.len()
            );
            return Ok(());
        }
        let path = args.out.join("runs.csv");
        std::fs::write(&path, rb::runs_csv(&results)).map_err(|e| io(&path, e))?;
        results
    } else {
        let mut texts = Vec::new();
        for p in &args.merge {
            texts.push((p.display().to_string(), std::fs::read_to_string(p).map_err(|e| io(p, e))?));
        }
        let results = rb::merge(&texts).map_err(usage)?;
        let path = args.out.join("runs.csv");
        std::fs::write(&path, rb::runs_csv(&results)).map_err(|e| io(&path, e))?;
        results
    };
    let cells = rb::cells(&results);
    print!("{}", rb::table(&cells));
    let files = rb::write(&cells, &args.out).map_err(|e| Failure(2, e.into()))?;
    for f in files {
        eprintln!("pbvs: wrote {}", f.display());
    }
    Ok(())
}

fn import_csv(args: &ImportArgs) -> Result<(), Failure> {
    let read = |p: &PathBuf| {
        std::fs::read_to_string(p)
            .with_context(|| format!("reading {}", p.display()))
            .map_err(|e| Failure(2, e))
    };
    let mut k = PinholeIntrinsics::centred(args.fx, args.width, args.height);
    k.fy = args.fy.unwrap_or(args.fx);
    k.cx = args.cx.unwrap_or(k.cx);
    k.cy = args.cy.unwrap_or(k.cy);
    if !k.is_valid() {
        return Err(Failure(2, anyhow::anyhow!("invalid camera: {k:?}")));
    }
    let target = match &args.target_points {
        Some(p) => pbvs_cli::import::parse_target_points(&read(p)?)
            .with_context(|| format!("{}", p.display()))
            .map_err(|e| Failure(2, e))?,
        None if args.target_edge_m > 0.0 && args.target_edge_m.is_finite() => {
            LedTarget::tetrahedron(args.target_edge_m)
        }
        None => return Err(Failure(2, anyhow::anyhow!("--target-edge-m must be positive"))),
    };
    let csv = read(&args.csv)?;
    let source = args.csv.file_name().map_or_else(String::new, |n| n.to_string_lossy().into_owned());
    let frames = pbvs_cli::import::import_csv(&csv, &source, &k, &target, &args.out)
        .with_context(|| format!("{} → {}", args.csv.display(), args.out.display()))
        .map_err(|e| Failure(2, e))?;
    println!("{}: {frames} images from {}", args.out.display(), args.csv.display());
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse(); // clap prints usage errors and exits with code 2
    let result = match &cli.command {
        Command::Run(args) => run(args),
        Command::Inspect(args) => inspect(args),
        Command::Evaluate(args) => evaluate(args),
        Command::Dataset { command: DatasetCommand::ImportCsv(args) } => import_csv(args),
        Command::Experiment { command: ExperimentCommand::ForwardMotion(args) } => forward_motion(args),
        Command::Experiment { command: ExperimentCommand::Robustness(args) } => robustness(args),
        Command::Dataset { command: DatasetCommand::Generate { out } } => pbvs_cli::generate::generate(out)
            .with_context(|| format!("writing datasets to {}", out.display()))
            .map_err(|e| Failure(2, e))
            .map(|()| {
                for (name, what) in pbvs_cli::generate::DATASETS {
                    println!("{}: {what}", out.join(name).display());
                }
            }),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(Failure(code, error)) => {
            eprintln!("pbvs: error: {error:#}");
            ExitCode::from(code)
        }
    }
}
