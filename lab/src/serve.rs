//! `pbvs serve` and `pbvs sim serve`: the servo loop in wall-clock time against a camera and a
//! robot in other processes, and the simulated camera and robot as such a process
//! (`pbvs_serve`; the wire format is in `docs/serve.md`).

use std::net::SocketAddr;
use std::ops::ControlFlow;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use pbvs_control::{StopReason, SummaryBuilder};
use pbvs_core::PbvsState;
use pbvs_core::nalgebra::Vector3;
pub use pbvs_serve::NetworkModel;
use pbvs_serve::{ServeConfig, ServePlant, SimConfig, SimReport, TimingStats, UdpTransport};
use rand_chacha::{ChaCha8Rng, rand_core::SeedableRng};

use crate::Scenario;
use crate::record::Recorder;

/// `pbvs serve`'s settings besides the scenario (estimator, filter, controller, desired pose,
/// camera and target models, period, iterations).
#[derive(Clone, Debug, PartialEq)]
pub struct ServeOptions {
    /// Where the node listens for the camera's LED observations.
    pub listen: SocketAddr,
    /// Where the robot listens for twists.
    pub robot: SocketAddr,
    /// How long to wait for the first image.
    pub wait: Duration,
    /// The run ends (typed error) when the camera stays silent this long.
    pub camera_timeout: Duration,
    /// The longest wait for the next image (periods) before the robot is held.
    pub max_image_gap_periods: f64,
    /// The camera's address (`None`: the first sender).
    pub camera: Option<SocketAddr>,
    /// The oldest image fused (exposure to arrival).
    pub max_image_age: Duration,
    /// The served run as an MCAP log.
    pub record: Option<PathBuf>,
    /// The log's format.
    pub record_format: pbvs_datasets::LogFormat,
}

/// What a served run did.
#[derive(Debug)]
pub struct ServeOutcome {
    /// Periods run.
    pub steps: usize,
    /// How it ended.
    pub stop: StopReason,
    /// The last estimated `‖x‖` (m) and θ (rad) the controller saw.
    pub last_error: Option<(f64, f64)>,
    /// Per-period timing.
    pub timing: TimingStats,
    /// What the node counted.
    pub counts: pbvs_serve::NodeCounts,
    /// Estimator failures.
    pub estimator_failures: usize,
    /// The log, when one was asked for and written.
    pub written: Option<PathBuf>,
    /// Why the log asked for could not be written (its path keeps its old contents).
    pub output_error: Option<String>,
    /// The paper's table from the servo's side (measured states; the truth is the simulation's).
    pub table: String,
}

impl ServeOutcome {
    /// The report `pbvs serve` prints.
    #[must_use]
    pub fn report(&self) -> String {
        let age = |q: f64| self.counts.latency_ms.quantile(q);
        let error =
            self.last_error.map_or("none".to_owned(), |(t, r)| format!("{t:.3e} m, {:.3e}°", r.to_degrees()));
        format!(
            "{}\nperiods            {}\nstopped by         {}\nlast estimated error {error}\ntiming             {}\n\
             images             {} fused, {} used again, {} dropped (late or superseded), {} refused datagrams, {} camera restarts\n\
             refused images     {} implausible stamps, {} from another sender\n\
             image age          {:.1}/{:.1}/{:.1} ms at the command instant (median/p99/max)\n\
             held periods       {} (no fresh image)\nlimited commands   {}\nestimator failures {}\n",
            self.table,
            self.steps,
            stop_text(&self.stop),
            self.timing.summary(),
            self.counts.images,
            self.counts.repeated,
            self.counts.dropped_images,
            self.counts.refused,
            self.counts.camera_restarts,
            self.counts.implausible,
            self.counts.foreign,
            age(0.5),
            age(0.99),
            age(1.0),
            self.counts.held_periods,
            self.counts.limited,
            self.estimator_failures,
        )
    }
}

fn stop_text(stop: &StopReason) -> String {
    match stop {
        StopReason::MaxIterations => "iteration cap".into(),
        StopReason::Converged => "converged".into(),
        StopReason::Interrupted => "interrupted".into(),
        StopReason::Aborted(e) => format!("aborted: {e}"),
    }
}

/// Why a served run did not start.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ServeError {
    /// The scenario is invalid.
    #[error("invalid scenario: {0}")]
    Scenario(crate::ScenarioError),
    /// The socket could not be bound.
    #[error("binding {addr}: {message}")]
    Bind {
        /// The address.
        addr: SocketAddr,
        /// What failed.
        message: String,
    },
    /// No image arrived in time.
    #[error("{0}")]
    Camera(String),
    /// The log could not be created.
    #[error("creating {path}: {message}")]
    Record {
        /// The path.
        path: String,
        /// What failed.
        message: String,
    },
}

/// Runs the scenario's loop against the camera and robot of `options` until its stop rule, an
/// abort, or `cancel()`; the robot gets the zero twist on every way out.
///
/// # Errors
/// [`ServeError`] before the loop starts.
pub fn serve(
    scenario: &Scenario,
    options: &ServeOptions,
    cancel: &dyn Fn() -> bool,
) -> Result<ServeOutcome, ServeError> {
    scenario.validate().map_err(ServeError::Scenario)?;
    let transport = UdpTransport::bind(options.listen)
        .map_err(|e| ServeError::Bind { addr: options.listen, message: e.to_string() })?;
    let period = Duration::from_secs_f64(scenario.dt_secs);
    let config = ServeConfig {
        max_image_gap_periods: options.max_image_gap_periods,
        camera_timeout: options.camera_timeout,
        camera: options.camera,
        max_image_age: options.max_image_age,
        limits: pbvs_control::VelocityLimits {
            max_linear_m_per_s: scenario.controller.max_linear_m_per_s,
            max_angular_rad_per_s: scenario.controller.max_angular_deg_per_s.to_radians(),
        },
        ..ServeConfig::new(options.robot, period)
    };
    let mut recorder =
        match &options.record {
            Some(path) => Some(Recorder::create(path, scenario, options.record_format).map_err(|e| {
                ServeError::Record { path: path.display().to_string(), message: e.to_string() }
            })?),
            None => None,
        };
    let mut plant = ServePlant::new(transport, config);
    plant.wait_for_camera(options.wait).map_err(|e| ServeError::Camera(e.to_string()))?;
    // The loop owns the plant as a `dyn Plant`; its timing and counts are read back through a
    // shared handle when it ends.
    let shared = std::sync::Arc::new(std::sync::Mutex::new(plant));
    let mut servo = scenario.build_with_plant(Box::new(Shared(std::sync::Arc::clone(&shared))));
    let mut summary = SummaryBuilder::new();
    let (mut last_error, mut failures) = (None, 0);
    let end = servo.run_streaming(scenario.stop_rule(), |step| {
        summary.push(&step);
        if let Some(c) = &step.control {
            last_error = Some((c.translation_error_m, c.rotation_error_rad));
        }
        failures += usize::from(step.estimator_error.is_some());
        if let Some(r) = &mut recorder {
            r.step(&step, None);
        }
        if cancel() { ControlFlow::Break(()) } else { ControlFlow::Continue(()) }
    });
    drop(servo);
    let mut plant = shared.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    let _ = plant.stop();
    let (written, output_error) = match (recorder, &options.record) {
        (Some(r), Some(path)) => match r.finish() {
            Ok(()) => (Some(path.clone()), None),
            Err(e) => (None, Some(format!("writing {}: {e}", path.display()))),
        },
        _ => (None, None),
    };
    let table = crate::report::table(scenario, &summary.finish(None), &end.stop);
    Ok(ServeOutcome {
        table,
        steps: end.steps,
        stop: end.stop,
        last_error,
        timing: plant.timing(),
        counts: plant.counts().clone(),
        estimator_failures: failures,
        written,
        output_error,
    })
}

/// A served plant the loop can own while the caller keeps a handle on it.
struct Shared(std::sync::Arc<std::sync::Mutex<ServePlant<UdpTransport>>>);

impl pbvs_core::Plant for Shared {
    fn step(&mut self, t: &pbvs_core::Twist, dt: f64) -> Result<pbvs_core::Twist, pbvs_core::PlantError> {
        self.0.lock().unwrap_or_else(std::sync::PoisonError::into_inner).step(t, dt)
    }
    fn observe(&mut self) -> Result<pbvs_core::Observation, pbvs_core::PlantError> {
        self.0.lock().unwrap_or_else(std::sync::PoisonError::into_inner).observe()
    }
    fn now(&self) -> Option<pbvs_core::Timestamp> {
        self.0.lock().unwrap_or_else(std::sync::PoisonError::into_inner).now()
    }
}

/// `pbvs sim serve`'s settings besides the scenario (the simulated camera, robot and target).
#[derive(Clone, Debug, PartialEq)]
pub struct SimOptions {
    /// Where the robot listens for twists.
    pub listen: SocketAddr,
    /// Where the servo listens for images.
    pub servo: SocketAddr,
    /// How long to run.
    pub duration: Duration,
    /// The emulated network, each way.
    pub network: NetworkModel,
    /// The camera's clock minus the servo's (s).
    pub clock_offset_s: f64,
    /// The camera is off in `[start, end)` s after the start.
    pub camera_outage_s: Option<(f64, f64)>,
    /// The robot stops without a command for this long; default three periods.
    pub command_timeout: Option<Duration>,
}

/// The paper's figures of merit from the simulation's truth, one sample per camera period from
/// the period before the robot first moved.
#[derive(Clone, Debug, PartialEq)]
pub struct TruthRows {
    /// `x(0)` and `y(0)` of the true state.
    pub x0: Vector3<f64>,
    /// `y(0)`.
    pub y0: Vector3<f64>,
    /// Camera periods until ‖x‖ and ‖y‖ are both below 10 % of their start.
    pub to_10_percent: Option<usize>,
    /// … below 1 %.
    pub to_1_percent: Option<usize>,
    /// … until ‖x‖ < 1 mm.
    pub to_1_mm: Option<usize>,
    /// The largest distance of the camera from the straight chord to the goal (m).
    pub max_deviation_m: f64,
}

fn truth_rows(trajectory: &[(f64, pbvs_core::Pose, f64)], cd_from_o: &pbvs_core::Pose) -> Option<TruthRows> {
    let first_motion = trajectory.iter().position(|(_, _, v)| *v > 0.0)?;
    let states: Vec<PbvsState> = trajectory[first_motion.saturating_sub(1)..]
        .iter()
        .map(|(_, c, _)| PbvsState::from_poses(cd_from_o, c))
        .collect();
    let (x0, y0) = (states[0].x, states[0].y);
    let below = |f: f64| states.iter().position(|s| s.x.norm() < f * x0.norm() && s.y.norm() < f * y0.norm());
    let d = x0.normalize();
    let max_deviation_m = states.iter().map(|s| (s.x - d * s.x.dot(&d)).norm()).fold(0.0, f64::max);
    Some(TruthRows {
        x0,
        y0,
        to_10_percent: below(0.1),
        to_1_percent: below(0.01),
        to_1_mm: states.iter().position(|s| s.x.norm() < 1e-3),
        max_deviation_m,
    })
}

/// What the simulation did, with the truth at its end.
#[derive(Debug)]
pub struct SimOutcome {
    /// The simulation's own report.
    pub report: SimReport,
    /// The camera's distance from its goal at the end (m) and the rotation left (°).
    pub final_error: Option<(f64, f64)>,
    /// The paper's figures of merit from the truth.
    pub truth: Option<TruthRows>,
    /// The paper's row, when the scenario is one of its experiments.
    pub paper: Option<crate::PaperRow>,
    /// The camera period (s).
    pub period_s: f64,
}

impl SimOutcome {
    /// The report `pbvs sim serve` prints.
    #[must_use]
    pub fn text(&self) -> String {
        let r = &self.report;
        let error = self.final_error.map_or("none".to_owned(), |(t, d)| format!("{t:.3e} m, {d:.3e}°"));
        let mut out = format!(
            "images sent        {} (the last at {})\ncommands received  {} ({} older than the one held, dropped; {} zero twists)\n\
             watchdog stops     {}\nlast motion        {}\nfinal true error   {error}\n",
            r.images_sent,
            r.last_image_s.map_or("none".to_owned(), |t| format!("{t:.3} s")),
            r.commands_received,
            r.commands_dropped,
            r.zero_commands,
            r.watchdog_stops.iter().map(|t| format!("{t:.3} s")).collect::<Vec<_>>().join(", "),
            r.last_motion_s.map_or("never".to_owned(), |t| format!("{t:.3} s")),
        );
        if let Some(t) = &self.truth {
            let v = |x: &Vector3<f64>| format!("({:.3}, {:.3}, {:.3})", x.x, x.y, x.z);
            let n = |k: Option<usize>| {
                k.map_or("not reached".to_owned(), |k| format!("{k} ({:.2} s)", k as f64 * self.period_s))
            };
            let paper = self.paper;
            let row = |label: &str, value: String, reference: String| {
                format!("{}\n", format!("{label:<34}{value:<34}{reference}").trim_end())
            };
            out.push_str(&row(
                "",
                "true, this run".into(),
                if paper.is_some() { "paper".into() } else { String::new() },
            ));
            out.push_str(&row(
                "x(0) true [m]",
                v(&t.x0),
                paper.map(|p| v(&Vector3::from(p.x0))).unwrap_or_default(),
            ));
            out.push_str(&row(
                "y(0) true",
                v(&t.y0),
                paper.map(|p| v(&Vector3::from(p.y0))).unwrap_or_default(),
            ));
            out.push_str(&row("periods to 10 %", n(t.to_10_percent), String::new()));
            let around = if paper.is_some() { "convergence at around 100".into() } else { String::new() };
            out.push_str(&row("periods to 1 %", n(t.to_1_percent), around));
            out.push_str(&row("periods to 1 mm", n(t.to_1_mm), String::new()));
            let straight =
                if paper.is_some() { "approximates a straight line".into() } else { String::new() };
            out.push_str(&row(
                "max deviation from straight line",
                format!("{:.2} mm", t.max_deviation_m * 1e3),
                straight,
            ));
        }
        out
    }
}

/// Runs the scenario's simulated camera and robot for the servo at `options.servo`.
///
/// # Errors
/// [`ServeError`]: an invalid scenario, a socket that cannot be bound; the simulation's own
/// errors as [`ServeError::Camera`].
pub fn sim_serve(
    scenario: &Scenario,
    options: &SimOptions,
    stop: &AtomicBool,
) -> Result<SimOutcome, ServeError> {
    scenario.validate().map_err(ServeError::Scenario)?;
    let mut plant = crate::parts::plant(scenario).map_err(ServeError::Scenario)?;
    let mut transport = UdpTransport::bind(options.listen)
        .map_err(|e| ServeError::Bind { addr: options.listen, message: e.to_string() })?;
    let period = Duration::from_secs_f64(scenario.dt_secs);
    let config = SimConfig {
        camera_period: period,
        command_timeout: options.command_timeout.unwrap_or(period * 3),
        network: options.network,
        clock_offset_s: options.clock_offset_s,
        camera_outage_s: options.camera_outage_s,
        ..SimConfig::new(options.servo, options.duration)
    };
    let mut rng = ChaCha8Rng::seed_from_u64(scenario.sensor.seed ^ 0x5e7e);
    let report = pbvs_serve::sim::run(&mut plant, &mut transport, &config, &mut rng, stop)
        .map_err(|e| ServeError::Camera(e.to_string()))?;
    let cd_from_o = scenario.desired.to_pose();
    let final_error = report.trajectory.last().map(|(_, c_from_o, _)| {
        let cd_from_c = cd_from_o * c_from_o.inverse();
        (cd_from_c.translation.vector.norm(), cd_from_c.rotation.angle().to_degrees())
    });
    let truth = truth_rows(&report.trajectory, &cd_from_o);
    Ok(SimOutcome { report, final_error, truth, paper: scenario.paper_row(), period_s: scenario.dt_secs })
}
