//! `pbvs sim serve`: the simulated camera and robot as their own process, in wall-clock time,
//! speaking the servo's protocol.
//!
//! Every `tick` the simulation advances the plant by the wall time elapsed with the twist the
//! robot holds; every camera period it takes an image (the plant's sensor model: noise, latency,
//! exposure…) and sends it to the servo, stamped at its exposure on the camera's clock. The
//! network is emulated both ways: a one-way delay with jitter (which reorders), loss, and a
//! clock offset between the camera and the servo. The robot holds the newest command it received
//! and stops by itself (the zero twist) when none arrived within `command_timeout`.

use std::collections::BinaryHeap;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use pbvs_core::{Plant, Pose, Timestamp, Twist};
use rand::{Rng, RngExt};

use crate::clock::Clock;
use crate::transport::{Received, Transport, TransportError};
use crate::wire::{Datagram, Message};

/// The emulated network, each way.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NetworkModel {
    /// One-way delay (s).
    pub delay_s: f64,
    /// Extra delay, uniform in `[0, jitter_s]` (s): datagrams overtake each other.
    pub jitter_s: f64,
    /// Probability that a datagram is lost.
    pub loss: f64,
}

impl Default for NetworkModel {
    fn default() -> Self {
        Self { delay_s: 0.0, jitter_s: 0.0, loss: 0.0 }
    }
}

/// The simulation's settings.
#[derive(Clone, Debug, PartialEq)]
pub struct SimConfig {
    /// Where the servo listens for images.
    pub servo: SocketAddr,
    /// Camera period.
    pub camera_period: Duration,
    /// The robot stops when no command arrived for this long.
    pub command_timeout: Duration,
    /// Simulation step.
    pub tick: Duration,
    /// The network, camera → servo and servo → robot.
    pub network: NetworkModel,
    /// The camera's clock minus the servo's (s).
    pub clock_offset_s: f64,
    /// The camera is off (a crashed process) in `[start, end)` seconds after the start.
    pub camera_outage_s: Option<(f64, f64)>,
    /// How long to run.
    pub duration: Duration,
}

impl SimConfig {
    /// Defaults: an 80 ms camera, a 3-period command timeout (one lost command and some jitter
    /// must not stop the robot), a 2 ms tick, an ideal network.
    #[must_use]
    pub fn new(servo: SocketAddr, duration: Duration) -> Self {
        let camera_period = Duration::from_millis(80);
        Self {
            servo,
            camera_period,
            command_timeout: camera_period * 3,
            tick: Duration::from_millis(2),
            network: NetworkModel::default(),
            clock_offset_s: 0.0,
            camera_outage_s: None,
            duration,
        }
    }
}

/// What the simulation did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SimReport {
    /// Images sent (after loss).
    pub images_sent: u64,
    /// When the last image was sent (s after the start).
    pub last_image_s: Option<f64>,
    /// Commands received (before the emulated delay).
    pub commands_received: u64,
    /// Commands older than the one held, dropped.
    pub commands_dropped: u64,
    /// Zero-twist commands received (a servo's stop, hold or exit).
    pub zero_commands: u64,
    /// Times the watchdog stopped the robot (s after the start).
    pub watchdog_stops: Vec<f64>,
    /// The last time the robot moved with a non-zero twist (s after the start).
    pub last_motion_s: Option<f64>,
    /// `(s after the start, true c_from_o, ‖v‖ of the twist the robot holds)` every camera period.
    pub trajectory: Vec<(f64, Pose, f64)>,
}

/// A datagram in flight, ordered by delivery time.
#[derive(Debug)]
struct InFlight {
    at: Instant,
    seq: u64,
    datagram: Datagram,
}

impl PartialEq for InFlight {
    fn eq(&self, other: &Self) -> bool {
        (self.at, self.seq) == (other.at, other.seq)
    }
}
impl Eq for InFlight {}
impl PartialOrd for InFlight {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for InFlight {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        // The earliest delivery first (a min-heap).
        (other.at, other.seq).cmp(&(self.at, self.seq))
    }
}

fn delay<R: Rng>(net: &NetworkModel, rng: &mut R) -> Option<Duration> {
    if net.loss > 0.0 && rng.random::<f64>() < net.loss {
        return None;
    }
    let jitter = if net.jitter_s > 0.0 { rng.random_range(0.0..net.jitter_s) } else { 0.0 };
    Some(Duration::from_secs_f64(net.delay_s + jitter))
}

/// Runs the simulated camera and robot until `duration` or `stop`.
///
/// # Errors
/// The socket's error, or the plant refusing a command (non-finite).
pub fn run<P: Plant, T: Transport, R: Rng>(
    plant: &mut P,
    transport: &mut T,
    config: &SimConfig,
    rng: &mut R,
    stop: &AtomicBool,
) -> Result<SimReport, SimError> {
    let camera_clock = Clock { offset_ns: (config.clock_offset_s * 1e9).round() as i64 };
    let start = Instant::now();
    // The plant's time `t` is the wall time `start_wall + (t − t0)` on the camera's clock.
    let t0 = plant.now().unwrap_or(Timestamp(0));
    let start_wall = camera_clock.now();
    let to_wall = |t: Timestamp| Timestamp((start_wall.0 + t.0).saturating_sub(t0.0));
    let mut report = SimReport::default();
    let (mut outbound, mut inbound) = (BinaryHeap::new(), BinaryHeap::new());
    let mut seq = 0u64;
    let mut held = Twist::zero();
    let mut held_stamp: Option<Timestamp> = None;
    let mut last_command = start;
    let mut next_frame = start;
    let mut last_tick = start;
    let mut stopped_by_watchdog = true;
    while start.elapsed() < config.duration && !stop.load(Ordering::Relaxed) {
        let now = Instant::now();
        // Commands: received now, delivered after the emulated delay.
        while let Some(r) = transport.recv(Duration::ZERO)? {
            if let Received::Datagram { datagram, .. } = r
                && matches!(datagram.message, Message::Twist { .. })
            {
                report.commands_received += 1;
                if let Message::Twist { twist, .. } = &datagram.message
                    && *twist == Twist::zero()
                {
                    report.zero_commands += 1;
                }
                if let Some(d) = delay(&config.network, rng) {
                    seq += 1;
                    inbound.push(InFlight { at: now + d, seq, datagram });
                }
            }
        }
        while inbound.peek().is_some_and(|f: &InFlight| f.at <= now) {
            let f = inbound.pop().expect("peeked");
            if let Message::Twist { stamp, twist } = f.datagram.message {
                if held_stamp.is_some_and(|s| stamp < s) {
                    report.commands_dropped += 1;
                    continue;
                }
                (held, held_stamp, last_command) = (twist, Some(stamp), now);
                stopped_by_watchdog = false;
            }
        }
        if now.duration_since(last_command) > config.command_timeout && !stopped_by_watchdog {
            held = Twist::zero();
            stopped_by_watchdog = true;
            report.watchdog_stops.push((now - start).as_secs_f64());
        }
        // The robot moves for the elapsed wall time.
        let dt = (now - last_tick).as_secs_f64();
        if dt > 0.0 {
            plant.step(&held, dt).map_err(SimError::Plant)?;
            if held != Twist::zero() {
                report.last_motion_s = Some((now - start).as_secs_f64());
            }
            last_tick = now;
        }
        // The camera.
        if now >= next_frame {
            next_frame += config.camera_period;
            let t = (now - start).as_secs_f64();
            if let Some(g) = plant.ground_truth() {
                report.trajectory.push((t, g.c_from_o(), held.linear.norm()));
            }
            let off = config.camera_outage_s.is_some_and(|(a, b)| t >= a && t < b);
            if !off {
                let mut o = plant.observe().map_err(SimError::Plant)?;
                o.stamp = to_wall(o.stamp);
                o.ground_truth_c_from_o = None;
                if let Some(d) = delay(&config.network, rng) {
                    seq += 1;
                    let datagram =
                        Datagram { seq: seq as u32, sent: Timestamp(0), message: Message::Leds(o) };
                    outbound.push(InFlight { at: now + d, seq, datagram });
                }
            }
        }
        while outbound.peek().is_some_and(|f: &InFlight| f.at <= now) {
            let mut f = outbound.pop().expect("peeked");
            f.datagram.sent = camera_clock.now();
            transport.send(&f.datagram, config.servo)?;
            report.images_sent += 1;
            report.last_image_s = Some((Instant::now() - start).as_secs_f64());
        }
        let next = (last_tick + config.tick).min(next_frame);
        let left = next.saturating_duration_since(Instant::now());
        if !left.is_zero() {
            std::thread::sleep(left);
        }
    }
    Ok(report)
}

/// Why the simulation stopped early.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SimError {
    /// The socket failed.
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// The plant refused.
    #[error("plant: {0}")]
    Plant(pbvs_core::PlantError),
}
