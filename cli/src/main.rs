//! `pbvs`: run the seed paper's experiments and any scenario, replay logs, run the studies.
//!
//! Each subcommand parses its arguments, calls one function of `pbvs_lab`, and prints what it
//! returns; exit codes: 0 success, 1 a run that aborted, 2 bad input (flags, files, outputs),
//! 128 + n for a run stopped by signal n (130 for SIGINT, 143 for SIGTERM).

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use anyhow::Context as _;
use clap::builder::{PossibleValuesParser, TypedValueParser as _};
use clap::{Parser, Subcommand};
use pbvs_control::StopReason;
use pbvs_lab::experiments::{forward_motion as fm, robustness as rb};
use pbvs_lab::{ControllerKind, EstimatorKind, FilterKind, Kind, Scenario};

// `print!` and `println!` that end the process quietly with 141 (128 + SIGPIPE, what a shell
// reports for a tool killed by it) when standard output is closed (`pbvs inspect … | head -1`),
// instead of panicking as the standard macros do.
macro_rules! print {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        if let Err(e) = write!(std::io::stdout(), $($arg)*) {
            stdout_failed(&e)
        }
    }};
}

macro_rules! println {
    () => { print!("\n") };
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        if let Err(e) = writeln!(std::io::stdout(), $($arg)*) {
            stdout_failed(&e)
        }
    }};
}

/// Standard output failed: a closed pipe ends the process as SIGPIPE would; anything else is
/// reported.
fn stdout_failed(e: &std::io::Error) -> ! {
    if e.kind() == std::io::ErrorKind::BrokenPipe {
        std::process::exit(141);
    }
    eprintln!("pbvs: error: writing to standard output: {e}");
    std::process::exit(1)
}

/// A clap parser for a [`Kind`], listing its names in `--help`.
fn kind<K: Kind + Send + Sync + Clone>() -> impl clap::builder::TypedValueParser<Value = K> {
    PossibleValuesParser::new(
        K::ALL.iter().map(|k| clap::builder::PossibleValue::new(k.name()).help(k.help())),
    )
    .map(|s| K::from_name(&s).expect("clap only passes listed names"))
}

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
    /// Describe MCAP logs (pbvs logs and ROS 2 bags): which topic feeds what, the camera and
    /// target pbvs will use, ground truth, duration, metadata, and what the reader did about an
    /// untidy log.
    Inspect(InspectArgs),
    /// Replay logs' LED points through every chosen estimator × filter and compare them.
    Evaluate(EvaluateArgs),
    /// Calibrate the LED model, the images' time offset, the hand-eye error and optionally the
    /// intrinsics from servo logs of a static target, jointly, with their uncertainties
    /// (docs/calibration.md); write the calibrated scenario with --out.
    Calibrate(CalibrateArgs),
    /// Turn an image log into a points log: the LEDs of every camera image detected
    /// (docs/led-imaging.md), every other topic pbvs reads kept.
    Detect(DetectArgs),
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
    /// The servo loop in wall-clock time against a camera and a robot in other processes, over
    /// UDP with ROS 2 CDR messages (docs/serve.md): LED observations in, camera twists out.
    Serve(ServeArgs),
    /// The simulated camera and robot as processes of their own.
    Sim {
        #[command(subcommand)]
        command: SimCommand,
    },
}

#[derive(Subcommand, Debug)]
enum SimCommand {
    /// The simulated camera and robot for `pbvs serve`, in wall-clock time, with an emulated
    /// network (delay, jitter, loss) and camera clock offset.
    Serve(SimServeArgs),
}

#[derive(clap::Args, Debug)]
struct ServeArgs {
    /// A TOML scenario: the estimator, filter, controller, desired pose, camera and target models
    /// and the period (missing keys take experiment 1's values).
    #[arg(long, value_name = "FILE.toml")]
    config: Option<PathBuf>,
    /// Pose estimator.
    #[arg(long, value_parser = kind::<EstimatorKind>())]
    estimator: Option<EstimatorKind>,
    /// Pose filter.
    #[arg(long, value_parser = kind::<FilterKind>())]
    filter: Option<FilterKind>,
    /// Controller gain K (1/s); K·T must be below 2.
    #[arg(long)]
    gain: Option<f64>,
    /// Control period (ms). Default: the scenario's (80).
    #[arg(long)]
    period_ms: Option<f64>,
    /// Periods to run (at most 10,000,000).
    #[arg(long)]
    iterations: Option<usize>,
    /// Where the camera sends its LED observations.
    #[arg(long, default_value = "127.0.0.1:7600")]
    listen: std::net::SocketAddr,
    /// Where the robot listens for twists.
    #[arg(long, default_value = "127.0.0.1:7601")]
    robot: std::net::SocketAddr,
    /// Seconds to wait for the first image.
    #[arg(long, default_value_t = 10.0)]
    wait_s: f64,
    /// Seconds of camera silence that end the run (the robot is held meanwhile).
    #[arg(long, default_value_t = 30.0)]
    camera_timeout_s: f64,
    /// The longest wait for the next image (periods) before the robot is held.
    #[arg(long, default_value_t = 1.5)]
    max_image_gap_periods: f64,
    /// The camera's address: only its datagrams are taken. Default: the first sender (another
    /// address only after the camera was silent for 1 s: a restarted camera).
    #[arg(long, value_name = "ADDR")]
    camera: Option<std::net::SocketAddr>,
    /// The oldest image fused (ms from exposure to arrival); older ones are refused and counted.
    #[arg(long, default_value_t = 1000.0)]
    max_image_age_ms: f64,
    /// Record the served run as an MCAP log (`pbvs evaluate` reads it).
    #[arg(long, value_name = "FILE.mcap")]
    record: Option<PathBuf>,
}

#[derive(clap::Args, Debug)]
struct SimServeArgs {
    /// A TOML scenario: the simulated camera, sensor, robot, target, start pose and period.
    #[arg(long, value_name = "FILE.toml")]
    config: Option<PathBuf>,
    /// The paper's experiment 1 or 2 (without --config).
    #[arg(long, value_parser = clap::value_parser!(u8).range(1..=2), conflicts_with = "config")]
    experiment: Option<u8>,
    /// Camera period (ms). Default: the scenario's (80).
    #[arg(long)]
    period_ms: Option<f64>,
    /// Gaussian pixel noise (px).
    #[arg(long)]
    noise_px: Option<f64>,
    /// Where the servo listens for images.
    #[arg(long, default_value = "127.0.0.1:7600")]
    servo: std::net::SocketAddr,
    /// Where the robot listens for twists.
    #[arg(long, default_value = "127.0.0.1:7601")]
    listen: std::net::SocketAddr,
    /// Seconds to run.
    #[arg(long, default_value_t = 20.0)]
    duration_s: f64,
    /// One-way network delay (ms), each way.
    #[arg(long, default_value_t = 0.0)]
    net_delay_ms: f64,
    /// Extra delay, uniform in [0, ms]: datagrams overtake each other.
    #[arg(long, default_value_t = 0.0)]
    net_jitter_ms: f64,
    /// Probability that a datagram is lost, each way.
    #[arg(long, default_value_t = 0.0)]
    net_loss: f64,
    /// The camera's clock minus the servo's (ms).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    clock_offset_ms: f64,
    /// The camera is off from A to B seconds after the start (`A,B`).
    #[arg(long, value_name = "A,B", value_delimiter = ',')]
    camera_outage_s: Option<Vec<f64>>,
    /// The robot stops by itself without a command for this long (ms). Default: three periods.
    #[arg(long)]
    command_timeout_ms: Option<f64>,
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
    #[arg(long, value_parser = kind::<EstimatorKind>())]
    estimator: Option<EstimatorKind>,
    /// Pose filter.
    #[arg(long, value_parser = kind::<FilterKind>())]
    filter: Option<FilterKind>,
    /// Controller.
    #[arg(long, value_parser = kind::<ControllerKind>())]
    controller: Option<ControllerKind>,
    /// Controller gain K (1/s); K·T must be below 2.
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
    /// `points` (projected LED points with the point noise model) or `image` (images rendered
    /// from physics, `[image]` in the scenario, and the LED detector; points come unlabeled).
    #[arg(long, value_parser = ["points", "image"])]
    sensor: Option<String>,
    /// Take every image as MS old at the command instant, whatever its stamp (0: act on every
    /// pose as if it were current, the uncompensated loop). Default: measure each image's age
    /// from its stamp.
    #[arg(long, value_name = "MS")]
    assumed_latency_ms: Option<f64>,
    /// Servo through four goals about the desired pose (rotations about the target's three axes,
    /// changes of depth) before it, a fifth of the iterations each: the motion `pbvs calibrate`
    /// needs (`controller.calibration_motion`).
    #[arg(long)]
    calibration_motion: bool,
    /// Number of iterations (at most 10,000,000).
    #[arg(long)]
    iterations: Option<usize>,
    /// Write one CSV row per iteration to this file (replaced when the run ends).
    #[arg(long, value_name = "FILE.csv")]
    csv: Option<PathBuf>,
    /// Record the run as an MCAP log (docs/log-format.md), streamed as it runs.
    #[arg(long, value_name = "FILE.mcap")]
    record: Option<PathBuf>,
    /// The recording's format: pbvs's JSON topics, or a ROS 2 bag (CDR, ros2msg schemas,
    /// standard types; plays with `ros2 bag play`).
    #[arg(long, value_parser = log_format(), default_value = "json", requires = "record")]
    format: pbvs_lab::logs::LogFormat,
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

/// `json` or `ros2`.
fn log_format() -> impl clap::builder::TypedValueParser<Value = pbvs_lab::logs::LogFormat> {
    use pbvs_lab::logs::LogFormat;
    PossibleValuesParser::new([
        clap::builder::PossibleValue::new("json").help("pbvs's JSON topics (docs/log-format.md)"),
        clap::builder::PossibleValue::new("ros2").help("a ROS 2 bag: CDR, ros2msg schemas, standard types"),
    ])
    .map(|s| if s == "ros2" { LogFormat::Ros2 } else { LogFormat::Json })
}

/// How logs are read: topic and frame mapping, and a camera and target for logs without them.
#[derive(clap::Args, Debug)]
#[command(next_help_heading = "Reading logs (docs/log-format.md)")]
struct LogArgs {
    /// A TOML file whose `[topics]` table maps topics and frames (keys: leds, calibration,
    /// target, twist, truth, tf, estimate, camera_frame, object_frame, points_rectified).
    #[arg(long, value_name = "FILE.toml")]
    topics: Option<PathBuf>,
    /// The LED points (pbvs.LedObservation, pbvs_msgs/msg/LedObservation,
    /// vision_msgs/msg/Detection2DArray).
    #[arg(long, value_name = "TOPIC")]
    leds_topic: Option<String>,
    /// The camera calibration (foxglove.CameraCalibration, sensor_msgs/msg/CameraInfo).
    #[arg(long, value_name = "TOPIC")]
    calibration_topic: Option<String>,
    /// The target model (pbvs.LedTarget, pbvs_msgs/msg/LedTarget).
    #[arg(long, value_name = "TOPIC")]
    target_topic: Option<String>,
    /// The commanded camera twist (pbvs.Twist, geometry_msgs/msg/TwistStamped).
    #[arg(long, value_name = "TOPIC")]
    twist_topic: Option<String>,
    /// Ground truth: the object's pose (foxglove.PoseInFrame, geometry_msgs/msg/PoseStamped).
    #[arg(long, value_name = "TOPIC")]
    truth_topic: Option<String>,
    /// Transform topics, comma-separated (default: every tf2_msgs/msg/TFMessage topic).
    #[arg(long, value_name = "TOPIC", value_delimiter = ',')]
    tf_topic: Vec<String>,
    /// A logged estimate (pbvs.PoseEstimate, pbvs_msgs/msg/PoseEstimate).
    #[arg(long, value_name = "TOPIC")]
    estimate_topic: Option<String>,
    /// Camera images (foxglove.CompressedImage / RawImage, sensor_msgs/msg/Image /
    /// CompressedImage).
    #[arg(long, value_name = "TOPIC")]
    image_topic: Option<String>,
    /// The camera's frame in the transforms (default: the LED messages' frame_id).
    #[arg(long, value_name = "FRAME")]
    camera_frame: Option<String>,
    /// The target's frame in the transforms (default: object).
    #[arg(long, value_name = "FRAME")]
    object_frame: Option<String>,
    /// The LED points were detected in the rectified image (P applies, no undistortion).
    #[arg(long)]
    points_rectified: bool,
    /// For logs without a calibration: focal length along u (px).
    #[arg(long)]
    fx: Option<f64>,
    /// … along v (px); default: fx.
    #[arg(long, requires = "fx")]
    fy: Option<f64>,
    /// … principal point u (px); default: the image centre.
    #[arg(long, requires = "fx")]
    cx: Option<f64>,
    /// … principal point v (px); default: the image centre.
    #[arg(long, requires = "fx")]
    cy: Option<f64>,
    /// … image width (px).
    #[arg(long, requires = "fx", default_value_t = 768)]
    width: u32,
    /// … image height (px).
    #[arg(long, requires = "fx", default_value_t = 576)]
    height: u32,
    /// For logs without a target model: a regular tetrahedron of this edge (m), ids as pbvs
    /// numbers them (docs/log-format.md).
    #[arg(long, conflicts_with = "target_points")]
    target_edge_m: Option<f64>,
    /// … or the LEDs of a CSV file (header x_m,y_m,z_m; id = row index).
    #[arg(long, value_name = "FILE.csv")]
    target_points: Option<PathBuf>,
}

impl LogArgs {
    fn input(&self) -> anyhow::Result<pbvs_lab::logs::LogInput> {
        use pbvs_lab::import::TargetSource;
        use pbvs_lab::logs::{merge_topics, topics_from_toml};
        let file = match &self.topics {
            Some(path) => {
                let text =
                    std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
                topics_from_toml(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?
            }
            None => pbvs_lab::logs::TopicMap::default(),
        };
        let flags = pbvs_lab::logs::TopicMap {
            leds: self.leds_topic.clone(),
            calibration: self.calibration_topic.clone(),
            target: self.target_topic.clone(),
            twist: self.twist_topic.clone(),
            truth: self.truth_topic.clone(),
            tf: (!self.tf_topic.is_empty()).then(|| self.tf_topic.clone()),
            estimate: self.estimate_topic.clone(),
            image: self.image_topic.clone(),
            camera_frame: self.camera_frame.clone(),
            object_frame: self.object_frame.clone(),
            points_rectified: self.points_rectified,
        };
        let camera = match self.fx {
            Some(fx) => {
                Some(pbvs_lab::import::camera(fx, self.fy, self.cx, self.cy, (self.width, self.height))?)
            }
            None => None,
        };
        let target = match (&self.target_points, self.target_edge_m) {
            (Some(p), _) => Some(TargetSource::Points(p.clone())),
            (None, Some(edge_m)) => Some(TargetSource::Tetrahedron { edge_m }),
            (None, None) => None,
        };
        let input = pbvs_lab::logs::LogInput { topics: merge_topics(file, flags), camera, target };
        input.target_model().map_err(|e| anyhow::anyhow!(e))?;
        Ok(input)
    }
}

/// Worker threads: 1 to 1024.
fn threads_parser() -> clap::builder::RangedU64ValueParser<usize> {
    clap::builder::RangedU64ValueParser::<usize>::new().range(1..=pbvs_lab::experiments::MAX_THREADS as u64)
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
    /// Worker threads, 1–1024 (default: every core).
    #[arg(long, value_parser = threads_parser())]
    threads: Option<usize>,
    /// Run only shard i of n (`i/n`, 0-based) and write its runs to OUT/runs-i-of-n.csv.
    #[arg(long, value_name = "i/n", conflicts_with = "merge")]
    shard: Option<String>,
    /// Merge shards' runs-*.csv files into the full tables and plots.
    #[arg(long, value_name = "RUNS.csv", num_args = 1..)]
    merge: Vec<PathBuf>,
    /// On the LED-model and hand-eye axes, servo with models calibrated from a calibration-motion
    /// run of each draw's world (`pbvs calibrate`'s estimate) instead of the nominal ones.
    #[arg(long, conflicts_with = "merge")]
    calibrated: bool,
    /// Instead of the sweep: time 10,000 episodes of 200 steps (POSIT + non-linear law, 0.5 px).
    #[arg(long, conflicts_with_all = ["merge", "shard", "calibrated"])]
    bench: bool,
    /// Output directory (its files are replaced).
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
    #[arg(long, default_value_t = 60, value_parser = clap::value_parser!(u64).range(fm::MIN_ITERATIONS as u64..=100_000))]
    iterations: u64,
    /// Worker threads, 1–1024 (default: every core).
    #[arg(long, value_parser = threads_parser())]
    threads: Option<usize>,
    /// `points`: the point-level noise models (fast); `image`: rendered images and the LED
    /// detector, each physical mechanism alone.
    #[arg(long, default_value = "points", value_parser = ["points", "image"])]
    level: String,
    /// Output directory (its files are replaced).
    #[arg(long, default_value = "forward-motion")]
    out: PathBuf,
}

#[derive(Subcommand, Debug)]
enum DatasetCommand {
    /// Write the datasets of datasets/data/ (byte for byte from their seeds).
    Generate {
        /// Output directory (its files are replaced).
        #[arg(long, default_value = "datasets/data")]
        out: PathBuf,
    },
    /// Convert LED pixel tracks (CSV: stamp_ns,led_id,u_px,v_px; docs/log-format.md) to a log.
    ImportCsv(ImportArgs),
    /// Write a log again in the other format (a pbvs log as a ROS 2 bag, or back): the same
    /// metadata, calibration, target, frames, estimates, twists and states.
    Convert(Box<ConvertArgs>),
}

#[derive(clap::Args, Debug)]
#[command(allow_negative_numbers = true)]
struct ConvertArgs {
    /// The log to read (a pbvs log or a ROS 2 bag).
    #[arg(value_name = "IN.mcap")]
    input: PathBuf,
    /// The log to write (replaced once complete).
    #[arg(value_name = "OUT.mcap")]
    output: PathBuf,
    /// The format to write.
    #[arg(long, value_parser = log_format())]
    to: pbvs_lab::logs::LogFormat,
    #[command(flatten)]
    log: LogArgs,
}

#[derive(clap::Args, Debug)]
#[command(allow_negative_numbers = true)]
struct DetectArgs {
    /// The image log (a pbvs log or a ROS 2 bag with camera images).
    #[arg(value_name = "IN.mcap")]
    input: PathBuf,
    /// The points log to write (replaced once complete).
    #[arg(long, value_name = "OUT.mcap")]
    out: PathBuf,
    /// The format to write.
    #[arg(long, value_parser = log_format(), default_value = "json")]
    format: pbvs_lab::logs::LogFormat,
    /// The sensor's gain (grey levels per electron), to weigh the centre fits by shot noise.
    #[arg(long)]
    gain_dn_per_e: Option<f64>,
    /// Search every image whole instead of windows around the previous image's LEDs.
    #[arg(long)]
    full_frame: bool,
    /// Skip the Gaussian fit: each LED is the background-subtracted intensity centroid of its
    /// blob (faster, less accurate; docs/led-imaging.md).
    #[arg(long)]
    no_refine: bool,
    /// The grey level at which the sensor saturates, for images whose container is deeper than
    /// the sensor (a 12-bit camera's raw `mono16`: 4095); default: the image's largest value
    /// (a PNG's `sBIT` chunk gives the sensor's depth).
    #[arg(long)]
    saturation_dn: Option<u16>,
    #[command(flatten)]
    log: LogArgs,
}

#[derive(clap::Args, Debug)]
#[command(allow_negative_numbers = true)]
struct ImportArgs {
    /// The tracks.
    #[arg(value_name = "TRACKS.csv")]
    csv: PathBuf,
    /// The log to write (replaced once complete).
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
#[command(allow_negative_numbers = true)]
struct EvaluateArgs {
    /// MCAP logs to replay.
    #[arg(required = true, value_name = "LOG.mcap")]
    logs: Vec<PathBuf>,
    /// Estimators, comma-separated [default: posit,lm,ekf; on a log of independent frames the
    /// temporal ones are left out unless named].
    #[arg(long, value_parser = kind::<EstimatorKind>(), value_delimiter = ',')]
    estimator: Option<Vec<EstimatorKind>>,
    /// Filters, comma-separated [default: none,cv-kalman; as for --estimator].
    #[arg(long, value_parser = kind::<FilterKind>(), value_delimiter = ',')]
    filter: Option<Vec<FilterKind>>,
    /// Also write the rows to FILE.csv or FILE.json (replaced once complete).
    #[arg(long, value_name = "FILE")]
    out: Option<PathBuf>,
    /// Draw each log's errors over time to FILE.png or FILE.svg (with several logs:
    /// FILE-LOG.png, one per log).
    #[arg(long, value_name = "FILE.png")]
    plot: Option<PathBuf>,
    /// Skip the batch smoother (no smoother row; logs without ground truth get no reference).
    #[arg(long)]
    no_smoother: bool,
    /// The pixel noise the smoother assumes (px); by default it is estimated from each log's
    /// per-frame fits.
    #[arg(long)]
    smoother_sigma_px: Option<f64>,
    /// The pixel noise the estimators assume (px); by default the recorded scenario's, else
    /// estimated from each log's per-frame fits.
    #[arg(long)]
    pixel_noise_px: Option<f64>,
    /// What the rows are scored against: the ground truth when the log has it, else the
    /// smoother (auto); the truth only; or the smoother even on a log with truth (to see how a
    /// log without truth is scored).
    #[arg(long, value_parser = ["auto", "truth", "smoother"], default_value = "auto")]
    reference: String,
    /// Apply the `[calibration]` table of a TOML file (`pbvs calibrate --out`'s) to every log
    /// before replaying it: its LED model, intrinsics, time offset, hand-eye and distortion.
    #[arg(long, value_name = "FILE.toml")]
    config: Option<PathBuf>,
    #[command(flatten)]
    log: LogArgs,
}

#[derive(clap::Args, Debug)]
#[command(allow_negative_numbers = true)]
struct CalibrateArgs {
    /// Servo logs of one setup (pbvs logs or ROS 2 bags with LED points and commanded twists).
    #[arg(required = true, value_name = "LOG.mcap")]
    logs: Vec<PathBuf>,
    /// Also estimate fx, fy, cx, cy.
    #[arg(long)]
    intrinsics: bool,
    /// Also estimate the radial distortion k1, k2 left in the points (needs a motion that moves
    /// the target's image towards the corners; the report names what it did not excite).
    #[arg(long)]
    distortion: bool,
    /// Keep the LED model as it is.
    #[arg(long)]
    no_leds: bool,
    /// Keep the hand-eye as it is.
    #[arg(long)]
    no_hand_eye: bool,
    /// Keep the images' stamps as they are.
    #[arg(long)]
    no_time_offset: bool,
    /// The pixel noise (px); default: estimated from the residual.
    #[arg(long)]
    pixel_noise_px: Option<f64>,
    /// Write the calibrated scenario (the first log's recorded scenario, or the default one,
    /// with its `[calibration]` table set) to this TOML file.
    #[arg(long, value_name = "FILE.toml")]
    out: Option<PathBuf>,
    #[command(flatten)]
    log: LogArgs,
}

#[derive(clap::Args, Debug)]
#[command(allow_negative_numbers = true)]
struct InspectArgs {
    /// MCAP logs to describe.
    #[arg(required = true, value_name = "LOG.mcap")]
    logs: Vec<PathBuf>,
    #[command(flatten)]
    log: LogArgs,
}

/// A failure with its exit code: 2 for bad input (flags, files), 1 for a run that aborted.
struct Failure(u8, anyhow::Error);

fn usage(e: impl Into<anyhow::Error>) -> Failure {
    Failure(2, e.into())
}

/// The estimator, filter and gain flags `run` and `serve` share, applied to a scenario.
fn set_parts(
    scenario: &mut Scenario,
    estimator: Option<EstimatorKind>,
    filter: Option<FilterKind>,
    gain: Option<f64>,
) {
    if let Some(v) = estimator {
        scenario.estimator.kind = v;
    }
    if let Some(v) = filter {
        scenario.filter.kind = v;
    }
    if let Some(v) = gain {
        scenario.controller.gain = v;
    }
}

fn scenario_of(args: &RunArgs) -> anyhow::Result<Scenario> {
    let mut scenario = match &args.config {
        Some(path) => scenario_file(Some(path))?,
        None => Scenario::experiment(args.experiment.unwrap_or(1)).context("unknown experiment")?,
    };
    set_parts(&mut scenario, args.estimator, args.filter, args.gain);
    if let Some(v) = args.controller {
        scenario.controller.kind = v;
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
    match args.sensor.as_deref() {
        Some("image") => scenario.sensor.model = pbvs_lab::SensorKind::Image,
        Some("points") => scenario.sensor.model = pbvs_lab::SensorKind::Points,
        _ => {}
    }
    if let Some(v) = args.iterations {
        scenario.iterations = v;
    }
    if let Some(ms) = args.assumed_latency_ms {
        scenario.latency =
            pbvs_lab::LatencyConfig { assumed_ms: ms, ..pbvs_lab::LatencyConfig::uncompensated() };
    }
    if args.calibration_motion {
        scenario.controller.calibration_motion = true;
    }
    scenario.validate().context("invalid scenario")?;
    Ok(scenario)
}

/// SIGINT and SIGTERM set the returned number to the signal's; a second one ends the process
/// at once (128 + n).
fn interrupt_flag() -> anyhow::Result<Arc<AtomicUsize>> {
    use signal_hook::consts::{SIGINT, SIGTERM};
    let which = Arc::new(AtomicUsize::new(0));
    let armed = Arc::new(AtomicBool::new(false));
    for signal in [SIGINT, SIGTERM] {
        signal_hook::flag::register_conditional_shutdown(signal, 128 + signal, Arc::clone(&armed))?;
        signal_hook::flag::register(signal, Arc::clone(&armed))?;
        signal_hook::flag::register_usize(signal, Arc::clone(&which), signal as usize)?;
    }
    Ok(which)
}

fn run(args: &RunArgs) -> Result<(), Failure> {
    let scenario = scenario_of(args).map_err(usage)?;
    let outputs = pbvs_lab::run::Outputs {
        csv: args.csv.clone(),
        record: args.record.clone(),
        record_format: args.format,
        plot: args.plot.clone(),
    };
    let signal = interrupt_flag().map_err(usage)?;
    let cancel = || signal.load(Ordering::Relaxed) != 0;
    let outcome = pbvs_lab::run::run(&scenario, &outputs, &cancel).map_err(usage)?;
    print!("{}", outcome.table(&scenario));
    for w in &outcome.warnings {
        eprintln!("pbvs: warning: {w}");
    }
    for f in &outcome.written {
        eprintln!("pbvs: wrote {}", f.display());
    }
    if !outcome.output_errors.is_empty() {
        for e in &outcome.output_errors {
            eprintln!("pbvs: error: {e}");
        }
        return Err(usage(anyhow::anyhow!("{} output(s) could not be written", outcome.output_errors.len())));
    }
    ended(&outcome.stop, &signal, "the run", "outputs written")
}

/// The exit of a loop that ended by `stop`: 1 for an abort, 128 + n for signal n.
fn ended(stop: &StopReason, signal: &AtomicUsize, what: &str, on_signal: &str) -> Result<(), Failure> {
    match stop {
        StopReason::Aborted(e) => Err(Failure(1, anyhow::anyhow!("{what} aborted: {e}"))),
        StopReason::Interrupted => {
            let n = signal.load(Ordering::Relaxed);
            Err(Failure((128 + n).min(255) as u8, anyhow::anyhow!("interrupted by signal {n}: {on_signal}")))
        }
        _ => Ok(()),
    }
}

fn scenario_file(config: Option<&PathBuf>) -> anyhow::Result<Scenario> {
    match config {
        Some(path) => {
            let text =
                std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
            Ok(Scenario::from_toml(&text).with_context(|| format!("{}", path.display()))?)
        }
        None => Ok(Scenario::experiment_1()),
    }
}

fn seconds(name: &str, s: f64) -> anyhow::Result<std::time::Duration> {
    if s.is_finite() && (0.0..=1e6).contains(&s) {
        Ok(std::time::Duration::from_secs_f64(s))
    } else {
        anyhow::bail!("{name}: must be between 0 and 1e6 s, got {s}")
    }
}

fn serve(args: &ServeArgs) -> Result<(), Failure> {
    let mut scenario = scenario_file(args.config.as_ref()).map_err(usage)?;
    set_parts(&mut scenario, args.estimator, args.filter, args.gain);
    if let Some(ms) = args.period_ms {
        scenario.dt_secs = ms * 1e-3;
    }
    if let Some(n) = args.iterations {
        scenario.iterations = n;
    }
    scenario.validate().context("invalid scenario").map_err(usage)?;
    let options = pbvs_lab::serve::ServeOptions {
        listen: args.listen,
        robot: args.robot,
        wait: seconds("--wait-s", args.wait_s).map_err(usage)?,
        camera_timeout: seconds("--camera-timeout-s", args.camera_timeout_s).map_err(usage)?,
        max_image_gap_periods: if args.max_image_gap_periods.is_finite() && args.max_image_gap_periods >= 1.0
        {
            args.max_image_gap_periods
        } else {
            return Err(usage(anyhow::anyhow!(
                "--max-image-gap-periods: at least 1, got {}",
                args.max_image_gap_periods
            )));
        },
        camera: args.camera,
        max_image_age: match seconds("--max-image-age-ms", args.max_image_age_ms * 1e-3) {
            Ok(d) if !d.is_zero() => d,
            _ => {
                return Err(usage(anyhow::anyhow!(
                    "--max-image-age-ms: a positive number of ms, got {}",
                    args.max_image_age_ms
                )));
            }
        },
        record: args.record.clone(),
        record_format: pbvs_lab::logs::LogFormat::Json,
    };
    let signal = interrupt_flag().map_err(usage)?;
    let cancel = || signal.load(Ordering::Relaxed) != 0;
    eprintln!(
        "pbvs serve: listening on {} for the camera, commanding the robot at {}",
        args.listen, args.robot
    );
    let outcome = pbvs_lab::serve::serve(&scenario, &options, &cancel).map_err(|e| {
        // Bad input (an address in use, a log that cannot be created) is a usage error; a camera
        // that never sent is a run that did not happen.
        let code = if matches!(e, pbvs_lab::serve::ServeError::Camera(_)) { 1 } else { 2 };
        Failure(code, e.into())
    })?;
    print!("{}", outcome.report());
    if let Some(f) = &outcome.written {
        eprintln!("pbvs: wrote {}", f.display());
    }
    if let Some(e) = &outcome.output_error {
        eprintln!("pbvs: error: {e}");
        return Err(usage(anyhow::anyhow!("the log could not be written")));
    }
    ended(&outcome.stop, &signal, "the served run", "the robot was sent the zero twist")
}

fn sim_serve(args: &SimServeArgs) -> Result<(), Failure> {
    let mut scenario = match args.experiment {
        Some(n) => Scenario::experiment(n).context("unknown experiment").map_err(usage)?,
        None => scenario_file(args.config.as_ref()).map_err(usage)?,
    };
    if let Some(ms) = args.period_ms {
        scenario.dt_secs = ms * 1e-3;
    }
    if let Some(v) = args.noise_px {
        scenario.sensor.noise_px = v;
    }
    scenario.validate().context("invalid scenario").map_err(usage)?;
    if !(0.0..=1.0).contains(&args.net_loss) {
        return Err(usage(anyhow::anyhow!("--net-loss: a probability in [0, 1], got {}", args.net_loss)));
    }
    let ms = |name: &str, v: f64| seconds(name, v * 1e-3).map_err(usage);
    let options = pbvs_lab::serve::SimOptions {
        listen: args.listen,
        servo: args.servo,
        duration: seconds("--duration-s", args.duration_s).map_err(usage)?,
        network: pbvs_serve_network(
            ms("--net-delay-ms", args.net_delay_ms)?,
            ms("--net-jitter-ms", args.net_jitter_ms)?,
            args.net_loss,
        ),
        clock_offset_s: args.clock_offset_ms * 1e-3,
        camera_outage_s: match args.camera_outage_s.as_deref() {
            None => None,
            Some(&[a, b]) if a.is_finite() && b.is_finite() && a <= b => Some((a, b)),
            Some(v) => {
                return Err(usage(anyhow::anyhow!("--camera-outage-s: two times A,B with A ≤ B, got {v:?}")));
            }
        },
        command_timeout: args.command_timeout_ms.map(|v| ms("--command-timeout-ms", v)).transpose()?,
    };
    if !(options.clock_offset_s.is_finite() && options.clock_offset_s.abs() < 1e6) {
        return Err(usage(anyhow::anyhow!("--clock-offset-ms: must be finite, within ±1e9 ms")));
    }
    let signal = interrupt_flag().map_err(usage)?;
    let stop = Arc::new(AtomicBool::new(false));
    let (flag, watch) = (Arc::clone(&stop), Arc::clone(&signal));
    std::thread::spawn(move || {
        while watch.load(Ordering::Relaxed) == 0 {
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
        flag.store(true, Ordering::Relaxed);
    });
    eprintln!("pbvs sim serve: camera → {}, robot listening on {}", args.servo, args.listen);
    let outcome = pbvs_lab::serve::sim_serve(&scenario, &options, &stop).map_err(|e| {
        let code = if matches!(e, pbvs_lab::serve::ServeError::Bind { .. }) { 2 } else { 1 };
        Failure(code, e.into())
    })?;
    print!("{}", outcome.text());
    match signal.load(Ordering::Relaxed) {
        0 => Ok(()),
        n => Err(Failure(
            (128 + n).min(255) as u8,
            anyhow::anyhow!("interrupted by signal {n}: the simulated robot was stopped"),
        )),
    }
}

fn pbvs_serve_network(
    delay: std::time::Duration,
    jitter: std::time::Duration,
    loss: f64,
) -> pbvs_lab::serve::NetworkModel {
    pbvs_lab::serve::NetworkModel { delay_s: delay.as_secs_f64(), jitter_s: jitter.as_secs_f64(), loss }
}

fn calibrate(args: &CalibrateArgs) -> Result<(), Failure> {
    if let Some(s) = args.pixel_noise_px
        && !(s.is_finite() && s > 0.0)
    {
        return Err(usage(anyhow::anyhow!("--pixel-noise-px must be a positive number, got {s}")));
    }
    let options = pbvs_lab::calibrate::Options {
        logs: args.logs.clone(),
        input: args.log.input().map_err(usage)?,
        calibration: pbvs_calibrate::CalibrationOptions {
            leds: !args.no_leds,
            hand_eye: !args.no_hand_eye,
            time_offset: !args.no_time_offset,
            intrinsics: args.intrinsics,
            distortion: args.distortion,
            pixel_std_px: args.pixel_noise_px,
            ..pbvs_calibrate::CalibrationOptions::default()
        },
        out: args.out.clone(),
    };
    let bar = indicatif::ProgressBar::new(pbvs_calibrate::EXPECTED_SOLVES as u64);
    if let Ok(style) =
        indicatif::ProgressStyle::with_template("calibrating {bar:40} {pos}/{len} solves, eta {eta}")
    {
        bar.set_style(style);
    }
    let result = pbvs_lab::calibrate::run_with_progress(&options, &mut |done, expected| {
        bar.set_length(expected as u64);
        bar.set_position(done as u64);
    });
    bar.finish_and_clear();
    let outcome = result.map_err(|e| match e {
        pbvs_lab::calibrate::RunError::Calibration(_) => Failure(1, e.into()),
        pbvs_lab::calibrate::RunError::Refused { ref report, .. } => {
            // The report, then why nothing was written.
            print!("{}", pbvs_lab::calibrate::report(report, &args.logs));
            Failure(1, e.into())
        }
        _ => usage(e),
    })?;
    print!("{}", pbvs_lab::calibrate::report(&outcome, &args.logs));
    for f in &outcome.written {
        eprintln!("pbvs: wrote {}", f.display());
    }
    Ok(())
}

fn inspect(args: &InspectArgs) -> Result<(), Failure> {
    let input = args.log.input().map_err(usage)?;
    for path in &args.logs {
        let log = input.read(path).map_err(|m| usage(anyhow::anyhow!("{}: {m}", path.display())))?;
        print!("{}", pbvs_lab::report::inspection(&path.display().to_string(), &log));
    }
    Ok(())
}

fn evaluate(args: &EvaluateArgs) -> Result<(), Failure> {
    let options = pbvs_lab::evaluate::Options {
        logs: args.logs.clone(),
        estimators: args
            .estimator
            .clone()
            .unwrap_or_else(|| pbvs_lab::evaluate::Options::default().estimators),
        filters: args.filter.clone().unwrap_or_else(|| pbvs_lab::evaluate::Options::default().filters),
        parts_chosen: args.estimator.is_some() || args.filter.is_some(),
        calibration: match &args.config {
            None => None,
            Some(path) => {
                let text = std::fs::read_to_string(path)
                    .with_context(|| format!("reading {}", path.display()))
                    .map_err(usage)?;
                if !text.lines().any(|l| l.trim() == "[calibration]") {
                    return Err(usage(anyhow::anyhow!(
                        "{}: no [calibration] table to apply",
                        path.display()
                    )));
                }
                let scenario =
                    Scenario::from_toml(&text).with_context(|| path.display().to_string()).map_err(usage)?;
                Some(scenario.calibration)
            }
        },
        smoother: !args.no_smoother,
        smoother_sigma_px: args.smoother_sigma_px,
        pixel_noise_px: args.pixel_noise_px,
        out: args.out.clone(),
        plot: args.plot.clone(),
        input: args.log.input().map_err(usage)?,
        reference: pbvs_lab::evaluate::ReferenceChoice::from_name(&args.reference)
            .expect("clap checks the names"),
    };
    let bar = indicatif::ProgressBar::new(1);
    if let Ok(style) = indicatif::ProgressStyle::with_template("{msg} {bar:40} {percent} %, eta {eta}") {
        bar.set_style(style);
    }
    let result = pbvs_lab::evaluate::run(&options, &mut |p| {
        bar.set_length(p.total as u64);
        bar.set_position(p.done as u64);
        bar.set_message(format!("{}: {}", p.log, p.stage));
    });
    bar.finish_and_clear();
    let result = result.map_err(usage)?;
    for w in &result.warnings {
        eprintln!("pbvs: warning: {w}");
    }
    print!("{}", pbvs_lab::evaluate::table(&result.rows));
    for f in &result.written {
        eprintln!("pbvs: wrote {}", f.display());
    }
    for e in &result.output_errors {
        eprintln!("pbvs: error: {e}");
    }
    for f in &result.failures {
        eprintln!("pbvs: error: {}: {}", f.log, f.message);
    }
    if result.failures.is_empty() && result.output_errors.is_empty() {
        Ok(())
    } else {
        Err(usage(anyhow::anyhow!(
            "{} of {} logs could not be evaluated, {} output(s) not written; the table has the others",
            result.failures.len(),
            args.logs.len(),
            result.output_errors.len()
        )))
    }
}

fn threads(requested: Option<usize>) -> usize {
    requested.unwrap_or_else(pbvs_lab::experiments::available_threads).max(1)
}

fn forward_motion(args: &ForwardMotionArgs) -> Result<(), Failure> {
    let options = fm::Options {
        seeds: args.seeds as usize,
        base_seed: args.seed,
        iterations: args.iterations as usize,
        threads: threads(args.threads),
        level: if args.level == "image" { fm::Level::Image } else { fm::Level::Points },
    };
    let command = format!(
        "pbvs experiment forward-motion --seeds {} --seed {} --iterations {} --level {}",
        args.seeds, args.seed, args.iterations, args.level
    );
    let last = AtomicUsize::new(0);
    let (study, files) = fm::study_into(&options, &args.out, &command, |done, total| {
        let decile = done * 10 / total;
        if last.fetch_max(decile, Ordering::Relaxed) < decile {
            eprint!("\rpbvs: {done}/{total} runs");
        }
    })
    .map_err(usage)?;
    eprintln!();
    print!("{}", fm::table(&study));
    println!();
    print!("{}", study.verdict.text());
    println!(
        "({} runs in {:.1} s on {} threads)",
        2 * options.level.mechanisms().len() * options.seeds,
        study.seconds,
        options.threads
    );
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

fn parse_shard(text: &str) -> Result<(usize, usize), Failure> {
    text.split_once('/')
        .and_then(|(a, b)| Some((a.parse().ok()?, b.parse().ok()?)))
        .ok_or_else(|| usage(anyhow::anyhow!("--shard {text}: expected i/n with 0 ≤ i < n")))
}

fn robustness(args: &RobustnessArgs) -> Result<(), Failure> {
    let threads = threads(args.threads);
    if args.bench {
        let bar = progress_bar(10_000);
        let b = rb::bench(threads, |_| bar.inc(1));
        bar.finish_and_clear();
        println!(
            "{} episodes, {} steps (POSIT + non-linear law, 0.5 px) in {:.2} s on {} threads: \
             {:.0} episodes/s, {:.2} µs per step per thread",
            b.episodes,
            b.steps,
            b.seconds,
            b.threads,
            b.episodes as f64 / b.seconds,
            b.seconds * 1e6 * b.threads as f64 / b.steps as f64
        );
        return Ok(());
    }
    let output = if args.merge.is_empty() {
        let shard = match &args.shard {
            None => (0, 1),
            Some(text) => parse_shard(text)?,
        };
        let options = rb::Options {
            seeds: args.seeds as usize,
            base_seed: args.seed,
            iterations: args.iterations as usize,
            threads,
            shard,
            calibrated: args.calibrated,
        };
        options.check().map_err(usage)?;
        let bar = progress_bar(options.work_units());
        let output = rb::sweep(&options, &args.out, |_, _| bar.inc(1));
        bar.finish_and_clear();
        let output = output.map_err(usage)?;
        eprintln!(
            "pbvs: {} runs of {} iterations in {:.1} s on {threads} threads",
            output.runs, options.iterations, output.seconds
        );
        if shard.1 > 1 {
            println!(
                "{}: shard {}/{}, {} runs; merge every shard with --merge",
                output.written[0].display(),
                shard.0,
                shard.1,
                output.runs
            );
            return Ok(());
        }
        output
    } else {
        rb::merge_files(&args.merge, &args.out).map_err(usage)?
    };
    print!("{}", output.table);
    for f in &output.written {
        eprintln!("pbvs: wrote {}", f.display());
    }
    Ok(())
}

fn import_csv(args: &ImportArgs) -> Result<(), Failure> {
    use pbvs_lab::import::{ImportOptions, TargetSource, import};
    let options = ImportOptions {
        csv: args.csv.clone(),
        out: args.out.clone(),
        fx: args.fx,
        fy: args.fy,
        cx: args.cx,
        cy: args.cy,
        size: (args.width, args.height),
        target: match &args.target_points {
            Some(p) => TargetSource::Points(p.clone()),
            None => TargetSource::Tetrahedron { edge_m: args.target_edge_m },
        },
    };
    let frames = import(&options).map_err(usage)?;
    println!("{}: {frames} images from {}", args.out.display(), args.csv.display());
    Ok(())
}

fn convert(args: &ConvertArgs) -> Result<(), Failure> {
    let input = args.log.input().map_err(usage)?;
    let log = pbvs_lab::logs::convert(&input, &args.input, &args.output, args.to)
        .map_err(|m| usage(anyhow::anyhow!(m)))?;
    for w in &log.episode.warnings {
        eprintln!("pbvs: warning: {}: {w}", args.input.display());
    }
    println!(
        "{}: {} frames from {} as a {}",
        args.output.display(),
        log.episode.observations.len(),
        args.input.display(),
        match args.to {
            pbvs_lab::logs::LogFormat::Json => "pbvs log",
            pbvs_lab::logs::LogFormat::Ros2 => "ROS 2 bag",
        }
    );
    Ok(())
}

fn detect(args: &DetectArgs) -> Result<(), Failure> {
    let input = args.log.input().map_err(usage)?;
    let settings = pbvs_lab::detect::DetectSettings {
        detector: pbvs_lab::detect::DetectorConfig {
            gain_dn_per_e: args.gain_dn_per_e,
            refine: !args.no_refine,
            saturation_dn: args.saturation_dn,
            ..Default::default()
        },
        tracking: !args.full_frame,
    };
    let (log, report) = pbvs_lab::logs::detect(&input, &args.input, &args.out, args.format, &settings)
        .map_err(|m| usage(anyhow::anyhow!(m)))?;
    for w in &log.episode.warnings {
        eprintln!("pbvs: warning: {}: {w}", args.input.display());
    }
    println!("{}: {}", args.input.display(), report.describe());
    println!("{}: {} frames of LED points", args.out.display(), log.episode.observations.len());
    Ok(())
}

fn generate(out: &std::path::Path) -> Result<(), Failure> {
    pbvs_lab::output::check_dir(out).map_err(usage)?;
    pbvs_lab::generate::generate(out)
        .with_context(|| format!("writing datasets to {}", out.display()))
        .map_err(usage)?;
    for (name, what) in pbvs_lab::generate::DATASETS {
        println!("{}: {what}", out.join(name).display());
    }
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse(); // clap prints usage errors and exits with code 2
    let result = match &cli.command {
        Command::Run(args) => run(args),
        Command::Inspect(args) => inspect(args),
        Command::Calibrate(args) => calibrate(args),
        Command::Evaluate(args) => evaluate(args),
        Command::Dataset { command: DatasetCommand::ImportCsv(args) } => import_csv(args),
        Command::Dataset { command: DatasetCommand::Generate { out } } => generate(out),
        Command::Dataset { command: DatasetCommand::Convert(args) } => convert(args),
        Command::Detect(args) => detect(args),
        Command::Experiment { command: ExperimentCommand::ForwardMotion(args) } => forward_motion(args),
        Command::Experiment { command: ExperimentCommand::Robustness(args) } => robustness(args),
        Command::Serve(args) => serve(args),
        Command::Sim { command: SimCommand::Serve(args) } => sim_serve(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(Failure(code, error)) => {
            eprintln!("pbvs: error: {error:#}");
            ExitCode::from(code)
        }
    }
}
