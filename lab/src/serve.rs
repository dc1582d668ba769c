//! `pbvs serve` and `pbvs sim serve`: the servo loop in wall-clock time against a camera and a
//! robot in other processes, and the simulated camera and robot as such a process
//! (`pbvs_serve`; the wire format is in `docs/serve.md`).

use std::net::SocketAddr;
use std::ops::ControlFlow;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use pbvs_control::{StopReason, SummaryBuilder};
pub use pbvs_serve::NetworkModel;
use pbvs_serve::{ServeConfig, ServePlant, SimConfig, SimReport, TimingStats, Transport, UdpTransport};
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
}

impl ServeOutcome {
    /// The report `pbvs serve` prints.
    #[must_use]
    pub fn report(&self) -> String {
        let mut ages = self.counts.latency_ms.clone();
        ages.sort_by(f64::total_cmp);
        let age = |q: f64| {
            ages.get(((ages.len().max(1) - 1) as f64 * q).round() as usize).copied().unwrap_or(f64::NAN)
        };
        let error =
            self.last_error.map_or("none".to_owned(), |(t, r)| format!("{t:.3e} m, {:.3e}°", r.to_degrees()));
        format!(
            "periods            {}\nstopped by         {}\nlast estimated error {error}\ntiming             {}\n\
             images             {} fused, {} used again, {} dropped (late or superseded), {} refused datagrams, {} camera restarts\n\
             image age          {:.1}/{:.1}/{:.1} ms at the command instant (median/p99/max)\n\
             held periods       {} (no fresh image)\nlimited commands   {}\nestimator failures {}\n",
            self.steps,
            stop_text(&self.stop),
            self.timing.summary(),
            self.counts.images,
            self.counts.repeated,
            self.counts.dropped_images,
            self.counts.refused,
            self.counts.camera_restarts,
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
    let written = match (recorder, &options.record) {
        (Some(r), Some(path)) => r.finish().ok().map(|()| path.clone()),
        _ => None,
    };
    Ok(ServeOutcome {
        steps: end.steps,
        stop: end.stop,
        last_error,
        timing: plant.timing(),
        counts: plant.counts().clone(),
        estimator_failures: failures,
        written,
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

/// What the simulation did, with the truth at its end.
#[derive(Debug)]
pub struct SimOutcome {
    /// The simulation's own report.
    pub report: SimReport,
    /// The camera's distance from its goal at the end (m) and the rotation left (°).
    pub final_error: Option<(f64, f64)>,
}

impl SimOutcome {
    /// The report `pbvs sim serve` prints.
    #[must_use]
    pub fn text(&self) -> String {
        let r = &self.report;
        let error = self.final_error.map_or("none".to_owned(), |(t, d)| format!("{t:.3e} m, {d:.3e}°"));
        format!(
            "images sent        {} (the last at {})\ncommands received  {} ({} older than the one held, dropped; {} zero twists)\n\
             watchdog stops     {}\nlast motion        {}\nfinal true error   {error}\n",
            r.images_sent,
            r.last_image_s.map_or("none".to_owned(), |t| format!("{t:.3} s")),
            r.commands_received,
            r.commands_dropped,
            r.zero_commands,
            r.watchdog_stops.iter().map(|t| format!("{t:.3} s")).collect::<Vec<_>>().join(", "),
            r.last_motion_s.map_or("never".to_owned(), |t| format!("{t:.3} s")),
        )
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
    debug_assert!(transport.local_addr().is_ok());
    let mut rng = ChaCha8Rng::seed_from_u64(scenario.sensor.seed ^ 0x5e7e);
    let report = pbvs_serve::sim::run(&mut plant, &mut transport, &config, &mut rng, stop)
        .map_err(|e| ServeError::Camera(e.to_string()))?;
    let cd_from_o = scenario.desired.to_pose();
    let final_error = report.trajectory.last().map(|(_, c_from_o, _)| {
        let cd_from_c = cd_from_o * c_from_o.inverse();
        (cd_from_c.translation.vector.norm(), cd_from_c.rotation.angle().to_degrees())
    });
    Ok(SimOutcome { report, final_error })
}
