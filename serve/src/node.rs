//! The servo node's side of the wire: a [`Plant`] whose camera and robot are other processes.
//!
//! `observe` takes the newest LED observation that arrived (older ones are dropped: reordered
//! or superseded), its exposure stamp moved onto the servo's clock; `step` passes the command
//! through the safety supervisor, sends it to the robot and sleeps until the next period
//! (absolute deadlines); `now` is the servo's clock, so the loop measures each image's age from
//! its stamp ([`pbvs_control::Latency::FromStamps`]).
//!
//! **Clocks.** The camera stamps on its own clock. Each datagram carries the sender's clock at
//! sending; `receive − sent` is the clock offset plus the transit time, and its minimum over the
//! last 64 datagrams estimates the offset (to within the shortest transit: tens of µs on the
//! loopback, well under a millisecond on a LAN). A camera whose images return after the robot was
//! held for their absence (a restarted process, maybe with another clock) starts a new estimate.
//!
//! **Plausibility.** An image is fused only when its stamps are physically possible; any other is
//! refused, counted (`implausible`) and changes nothing — not the offset estimate, not the stamp
//! order — so the robot is held by the watchdog, never driven, by such images:
//! * it was exposed before it was sent (`stamp ≤ sent` on the camera's clock);
//! * on the servo's clock it was exposed before it arrived, and at most `max_image_age` before
//!   (1 s by default: the longest latency a sensor model accepts, inside the loop's 2 s twist
//!   history, so every fused image's latency can be compensated);
//! * its `receive − sent` does not lower the established offset by more than
//!   [`MAX_OFFSET_STEP`] (100 ms): transit times vary by milliseconds, a clock does not jump. A
//!   camera whose clock did step is refused until the watchdog holds the robot, then re-acquired
//!   with a new estimate.
//!
//! **One camera.** The camera is one source: the address the user names
//! ([`ServeConfig::camera`]), or else the first sender. Datagrams from any other address are
//! refused and counted (`foreign`); without a named camera, another address is taken as a
//! restarted camera process (a new port) only after the camera has been silent for
//! `camera_restart_silence` (1 s by default), never while it is live.
//!
//! **Safety.** When no new image arrived in a period, the last one is given again (the loop
//! moves its estimate on without fusing it twice) while it arrived within
//! `max_image_gap_periods` (1.5). The node receives all through the period, so it knows each
//! image's arrival: when the camera has been silent that long, a watchdog sends the zero twist at
//! once, mid-period; the loop then steps once more on a frame without points (the supervisor
//! sends, and the loop records, the zero twist), and `observe` holds the robot (the zero twist
//! every period) until an image arrives, so a restarted camera is picked up, or until
//! `camera_timeout` (a typed error ends the run). The robot is thus held 1.5 periods after the last
//! image arrived (the node cannot tell a dead camera from a late one sooner); the loop's motion
//! models see the hold from the next period on. Every command is limited in velocity (common-factor scaling)
//! and in acceleration (the change from the last command sent, over one period);
//! [`ServePlant::stop`] (called on drop) sends the zero twist three times. The loop's failure
//! streak (estimator failures on images that did arrive) stops the servo.

use std::collections::VecDeque;
use std::net::SocketAddr;
use std::time::Duration;

use pbvs_control::VelocityLimits;
use pbvs_core::{Observation, Plant, PlantError, Timestamp, Twist};

use crate::clock::{Clock, Quantiles, Schedule, TimingStats};
use crate::transport::{Received, Transport};
use crate::wire::{Datagram, Message};

/// The servo node's settings.
#[derive(Clone, Debug, PartialEq)]
pub struct ServeConfig {
    /// Where the robot listens.
    pub robot: SocketAddr,
    /// The control period.
    pub period: Duration,
    /// The longest wait for the next image (periods): until then the last image is used again
    /// (its estimate moved on); beyond, the supervisor holds the robot. Default: 1.5 (a camera at
    /// the loop's rate, out of phase with it, delivers a period apart give or take its jitter).
    pub max_image_gap_periods: f64,
    /// Velocity limits applied to every command.
    pub limits: VelocityLimits,
    /// Largest change of the linear velocity (m/s²). Default: 5 (the paper's first command,
    /// 0.38 m/s from rest, passes in one 80 ms period).
    pub max_linear_accel_m_s2: f64,
    /// Largest change of the angular velocity (rad/s²). Default: 10.
    pub max_angular_accel_rad_s2: f64,
    /// The node gives up (a typed error ends the run) when the camera stays silent this long.
    /// Default: 30 s.
    pub camera_timeout: Duration,
    /// The camera's address: only its datagrams are taken. `None` (the default): the first sender
    /// is the camera (see the module's documentation on restarts).
    pub camera: Option<SocketAddr>,
    /// The oldest image fused, from its exposure to its arrival on the servo's clock. Default: 1 s.
    pub max_image_age: Duration,
    /// Without a named camera, how long the camera must have been silent before another address
    /// is taken as the camera restarted. Default: 1 s.
    pub camera_restart_silence: Duration,
}

/// The largest drop of the clock-offset estimate one datagram may cause: transit times vary by
/// milliseconds; a larger drop is a clock step or a forged `sent`, and the datagram is refused.
pub const MAX_OFFSET_STEP: Duration = Duration::from_millis(100);

impl ServeConfig {
    /// The defaults for a robot at `robot` and a period.
    #[must_use]
    pub fn new(robot: SocketAddr, period: Duration) -> Self {
        Self {
            robot,
            period,
            max_image_gap_periods: 1.5,
            limits: VelocityLimits::default(),
            max_linear_accel_m_s2: 5.0,
            max_angular_accel_rad_s2: 10.0,
            camera_timeout: Duration::from_secs(30),
            camera: None,
            max_image_age: Duration::from_secs(1),
            camera_restart_silence: Duration::from_secs(1),
        }
    }
}

/// What the node saw on the wire and did, for its report.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct NodeCounts {
    /// Observations accepted.
    pub images: u64,
    /// Observations dropped as older than one already taken (reordered), or superseded in the
    /// same period.
    pub dropped_images: u64,
    /// Periods that used the last image again (none newer had arrived).
    pub repeated: u64,
    /// Datagrams that were not valid pbvs messages (or not an observation).
    pub refused: u64,
    /// Observations from the camera whose stamps are not physically possible (exposed after
    /// being sent, after arriving, longer ago than `max_image_age`, or a clock step): refused.
    pub implausible: u64,
    /// Datagrams from a sender that is not the camera: refused.
    pub foreign: u64,
    /// Periods in which the robot was held for lack of images.
    pub held_periods: u64,
    /// Commands scaled by the velocity or acceleration limit.
    pub limited: u64,
    /// Camera restarts: images again after the robot was held, or (no camera named) a new sender
    /// after the camera was silent for `camera_restart_silence`.
    pub camera_restarts: u64,
    /// The fused images' ages: command instant − exposure (ms).
    pub latency_ms: Quantiles,
}

/// The clock offset of one sender, from the minimum of `receive − sent`.
#[derive(Clone, Debug, Default)]
struct OffsetEstimate {
    samples: VecDeque<i64>,
}

impl OffsetEstimate {
    fn push(&mut self, sample_ns: i64) {
        if self.samples.len() == 64 {
            self.samples.pop_front();
        }
        self.samples.push_back(sample_ns);
    }

    /// The estimate, `None` before the first sample.
    fn offset_ns(&self) -> Option<i64> {
        self.samples.iter().copied().min()
    }
}

/// `a − b` in ns, saturating (stamps are u64 ns since the epoch; a forged one may be anything).
fn signed_diff_ns(a: Timestamp, b: Timestamp) -> i64 {
    let d = i128::from(a.0) - i128::from(b.0);
    d.clamp(i128::from(i64::MIN), i128::from(i64::MAX)) as i64
}

/// The camera and the robot, over a transport.
pub struct ServePlant<T: Transport> {
    transport: T,
    config: ServeConfig,
    clock: Clock,
    schedule: Option<Schedule>,
    camera: Option<SocketAddr>,
    camera_heard: Option<std::time::Instant>,
    offsets: OffsetEstimate,
    last_stamp: Option<Timestamp>,
    last_image: Option<Observation>,
    pending: Option<Observation>,
    last_arrival: Option<std::time::Instant>,
    holding: bool,
    told_hold: bool,
    last_sent: Twist,
    seq: u32,
    stopped: bool,
    camera_lost: bool,
    counts: NodeCounts,
}

impl<T: Transport> ServePlant<T> {
    /// The node over `transport` (bound where the camera sends).
    #[must_use]
    pub fn new(transport: T, config: ServeConfig) -> Self {
        Self {
            transport,
            clock: Clock::system(),
            schedule: None,
            camera: config.camera,
            camera_heard: None,
            offsets: OffsetEstimate::default(),
            last_stamp: None,
            last_image: None,
            pending: None,
            last_arrival: None,
            holding: false,
            told_hold: false,
            last_sent: Twist::zero(),
            seq: 0,
            stopped: false,
            camera_lost: false,
            counts: NodeCounts::default(),
            config,
        }
    }

    /// Waits up to `timeout` for the first image (the servo starts on it).
    ///
    /// # Errors
    /// [`PlantError::Sensor`] when none arrived, or the socket failed.
    pub fn wait_for_camera(&mut self, timeout: Duration) -> Result<(), PlantError> {
        let end = std::time::Instant::now() + timeout;
        loop {
            let left = end.saturating_duration_since(std::time::Instant::now());
            if left.is_zero() {
                return Err(PlantError::Sensor {
                    message: format!("no image from the camera within {timeout:?}"),
                });
            }
            match self.transport.recv(left.min(Duration::from_millis(50))).map_err(sensor)? {
                Some(Received::Datagram { from, datagram }) => {
                    if let Some(o) = self.accept(from, datagram) {
                        self.last_stamp = Some(o.stamp);
                        self.pending = Some(o);
                        self.last_arrival = Some(std::time::Instant::now());
                        return Ok(());
                    }
                }
                Some(Received::Refused { .. }) => self.counts.refused += 1,
                None => {}
            }
        }
    }

    /// The timing so far.
    #[must_use]
    pub fn timing(&self) -> TimingStats {
        self.schedule.as_ref().map(|s| s.stats.clone()).unwrap_or_default()
    }

    /// What the node counted so far.
    #[must_use]
    pub fn counts(&self) -> &NodeCounts {
        &self.counts
    }

    /// Sends the zero twist (three datagrams: UDP may lose one). Called on drop as well.
    ///
    /// # Errors
    /// The socket's error.
    pub fn stop(&mut self) -> Result<(), PlantError> {
        self.stopped = true;
        for _ in 0..3 {
            self.send(Twist::zero())?;
        }
        Ok(())
    }

    /// Receives until `until` (at least once, without waiting when it is past): the newest
    /// acceptable image is kept for the next `observe`, with its arrival; when the camera has been
    /// silent for `max_image_gap_periods` the robot gets the zero twist at once (the watchdog).
    fn pump(&mut self, until: std::time::Instant) -> Result<(), PlantError> {
        let gap = self.config.period.mul_f64(self.config.max_image_gap_periods);
        loop {
            // Polled, with short sleeps: a socket's read timeout is rounded to the kernel's tick
            // (4 ms at 250 Hz), a sleep is not.
            let received = self.transport.recv(Duration::ZERO).map_err(sensor)?;
            let idle = received.is_none();
            if idle {
                let left = until.saturating_duration_since(std::time::Instant::now());
                if !left.is_zero() {
                    std::thread::sleep(left.min(Duration::from_micros(500)));
                }
            }
            match received {
                Some(Received::Datagram { from, datagram }) => {
                    if let Some(o) = self.accept(from, datagram) {
                        if self.pending.is_some() {
                            self.counts.dropped_images += 1;
                        }
                        self.last_stamp = Some(o.stamp);
                        self.pending = Some(o);
                        self.last_arrival = Some(std::time::Instant::now());
                    }
                }
                Some(Received::Refused { .. }) => self.counts.refused += 1,
                None => {}
            }
            if !self.holding && self.pending.is_none() && self.last_arrival.is_some_and(|a| a.elapsed() > gap)
            {
                self.holding = true;
                self.camera_lost = true;
                self.send(Twist::zero())?;
                self.last_sent = Twist::zero();
            }
            // Past `until`, the queue is drained before returning.
            if idle && std::time::Instant::now() >= until {
                return Ok(());
            }
        }
    }

    /// Ends the period and waits for the next one, receiving meanwhile.
    fn wait_period(&mut self) -> Result<(), PlantError> {
        let period = self.config.period;
        let wake_at = self.schedule.get_or_insert_with(|| Schedule::start(period)).end_period();
        self.pump(wake_at)?;
        if let Some(s) = self.schedule.as_mut() {
            s.begin_period(wake_at);
        }
        Ok(())
    }

    fn send(&mut self, twist: Twist) -> Result<(), PlantError> {
        let now = self.clock.now();
        let d = Datagram { seq: self.seq, sent: now, message: Message::Twist { stamp: now, twist } };
        self.seq = self.seq.wrapping_add(1);
        self.transport
            .send(&d, self.config.robot)
            .map_err(|e| PlantError::Sensor { message: format!("robot: {e}") })
    }

    /// An observation on the servo's clock, if it is from the camera, physically possible, and
    /// newer than the last one taken (see the module's documentation).
    fn accept(&mut self, from: SocketAddr, d: Datagram) -> Option<Observation> {
        let Message::Leds(mut o) = d.message else {
            self.counts.refused += 1;
            return None;
        };
        let arrival = self.clock.now();
        let now = std::time::Instant::now();
        let restart = match self.camera {
            None => true,
            Some(camera) if camera == from => self.camera_lost,
            // Another address: a restarted camera process only when none is named and the camera
            // has been silent long enough; otherwise a foreign sender.
            Some(_) => {
                let silent = self
                    .camera_heard
                    .is_none_or(|t| now.duration_since(t) >= self.config.camera_restart_silence);
                if self.config.camera.is_some() || !silent {
                    self.counts.foreign += 1;
                    return None;
                }
                true
            }
        };
        if self.camera == Some(from) {
            // The camera is live, whatever its stamps say: no other sender takes its place.
            self.camera_heard = Some(now);
        }
        // Exposed before it was sent, on the camera's own clock.
        if o.stamp > d.sent {
            self.counts.implausible += 1;
            return None;
        }
        let sample = signed_diff_ns(arrival, d.sent);
        let established = if restart { None } else { self.offsets.offset_ns() };
        let offset = established.map_or(sample, |e| e.min(sample));
        let local = i128::from(o.stamp.0) + i128::from(offset);
        let age_ns = i128::from(arrival.0) - local;
        // (i128: a forged `sent` puts the sample anywhere in i64.)
        let plausible = established
            .is_none_or(|e| i128::from(e) - i128::from(offset) <= MAX_OFFSET_STEP.as_nanos() as i128)
            && (0..=self.config.max_image_age.as_nanos() as i128).contains(&age_ns);
        if !plausible {
            self.counts.implausible += 1;
            return None;
        }
        // Taken: the camera is this sender, on a new estimate when it restarted.
        if restart {
            if self.offsets.offset_ns().is_some() {
                self.counts.camera_restarts += 1;
            }
            self.camera = Some(from);
            self.camera_heard = Some(now);
            self.camera_lost = false;
            self.offsets = OffsetEstimate::default();
            self.last_stamp = None;
        }
        self.offsets.push(sample);
        o.stamp = Timestamp(local.max(0) as u64);
        if self.last_stamp.is_some_and(|last| o.stamp <= last) {
            self.counts.dropped_images += 1;
            return None;
        }
        Some(o)
    }

    /// The command the robot gets: zero when stale, else limited in velocity and acceleration.
    fn supervise(&mut self, twist: &Twist, dt: f64) -> Twist {
        if self.holding {
            self.counts.held_periods += 1;
            return Twist::zero();
        }
        let l = &self.config.limits;
        let scale_v = |v: f64, max: f64| if v > max { max / v } else { 1.0 };
        let s = scale_v(twist.linear.norm(), l.max_linear_m_per_s)
            .min(scale_v(twist.angular.norm(), l.max_angular_rad_per_s));
        let mut out = twist.scaled(s);
        let dv = out.linear - self.last_sent.linear;
        let dw = out.angular - self.last_sent.angular;
        let a = scale_v(dv.norm(), self.config.max_linear_accel_m_s2 * dt)
            .min(scale_v(dw.norm(), self.config.max_angular_accel_rad_s2 * dt));
        if a < 1.0 {
            out = Twist::new(self.last_sent.linear + dv * a, self.last_sent.angular + dw * a);
        }
        if s < 1.0 || a < 1.0 {
            self.counts.limited += 1;
        }
        out
    }
}

fn sensor(e: crate::transport::TransportError) -> PlantError {
    PlantError::Sensor { message: format!("camera: {e}") }
}

impl<T: Transport> Plant for ServePlant<T> {
    /// Supervises and sends the command, then sleeps until the next period.
    ///
    /// # Errors
    /// `NonFiniteCommand`; the socket's error.
    fn step(&mut self, camera_twist: &Twist, dt_secs: f64) -> Result<Twist, PlantError> {
        if !camera_twist.is_finite() {
            return Err(PlantError::NonFiniteCommand);
        }
        let out = self.supervise(camera_twist, dt_secs);
        self.send(out)?;
        self.last_sent = out;
        self.wait_period()?;
        Ok(out)
    }

    /// The newest image that arrived since the last period; else the last one again (the loop
    /// moves its estimate on) unless the watchdog is holding the robot; when it is, once a frame
    /// without points (the loop steps, the supervisor sends the zero twist and the loop records
    /// it), then, holding the robot (the zero twist every period), the first image that arrives.
    ///
    /// # Errors
    /// The socket's error; [`PlantError::Sensor`] when the camera stayed silent for
    /// `camera_timeout`.
    fn observe(&mut self) -> Result<Observation, PlantError> {
        let period = self.config.period;
        self.schedule.get_or_insert_with(|| Schedule::start(period));
        self.pump(std::time::Instant::now())?;
        let mut held_since: Option<std::time::Instant> = None;
        loop {
            if let Some(o) = self.pending.take() {
                self.holding = false;
                self.told_hold = false;
                self.counts.images += 1;
                self.counts.latency_ms.record(self.clock.now().0.saturating_sub(o.stamp.0) as f64 * 1e-6);
                self.last_image = Some(o.clone());
                return Ok(o);
            }
            if !self.holding {
                if let Some(o) = &self.last_image {
                    self.counts.repeated += 1;
                    return Ok(o.clone());
                }
            } else if !self.told_hold {
                // The loop steps once more: the supervisor sends, and the loop records, the zero twist.
                self.told_hold = true;
                return Ok(Observation {
                    stamp: self.clock.now(),
                    points: Vec::new(),
                    ground_truth_c_from_o: None,
                });
            }
            let since = *held_since.get_or_insert_with(std::time::Instant::now);
            if since.elapsed() > self.config.camera_timeout {
                return Err(PlantError::Sensor {
                    message: format!("no image from the camera for {:.1} s", since.elapsed().as_secs_f64()),
                });
            }
            self.counts.held_periods += 1;
            self.send(Twist::zero())?;
            self.last_sent = Twist::zero();
            self.wait_period()?;
        }
    }

    fn now(&self) -> Option<Timestamp> {
        Some(self.clock.now())
    }
}

impl<T: Transport> Drop for ServePlant<T> {
    fn drop(&mut self) {
        if !self.stopped {
            let _ = self.stop();
        }
    }
}

#[cfg(test)]
mod tests {
    use pbvs_core::{LedPoint, nalgebra::Point2};

    use super::*;
    use crate::transport::TransportError;

    /// A transport that receives nothing and drops what it sends.
    struct Loopback;

    impl Transport for Loopback {
        fn send(&mut self, _d: &Datagram, _to: SocketAddr) -> Result<(), TransportError> {
            Ok(())
        }
        fn recv(&mut self, _timeout: Duration) -> Result<Option<Received>, TransportError> {
            Ok(None)
        }
        fn local_addr(&self) -> Result<SocketAddr, TransportError> {
            Ok("127.0.0.1:1".parse().expect("an address"))
        }
    }

    const CAMERA: &str = "127.0.0.1:4000";
    const OTHER: &str = "127.0.0.1:4001";

    fn node(config: impl FnOnce(ServeConfig) -> ServeConfig) -> ServePlant<Loopback> {
        let robot = "127.0.0.1:2".parse().expect("an address");
        ServePlant::new(Loopback, config(ServeConfig::new(robot, Duration::from_millis(20))))
    }

    /// An image exposed at `stamp`, sent at `sent` (the camera's clock).
    fn image(stamp: Timestamp, sent: Timestamp) -> Datagram {
        let points = vec![LedPoint { id: Some(0), uv: Point2::new(100.0, 200.0) }];
        Datagram { seq: 0, sent, message: Message::Leds(Observation::new(stamp, points)) }
    }

    fn camera_now(offset_s: f64) -> Timestamp {
        Clock { offset_ns: (offset_s * 1e9) as i64 }.now()
    }

    fn ms(t: Timestamp, ms: i64) -> Timestamp {
        Timestamp(t.0.saturating_add_signed(ms * 1_000_000))
    }

    /// A stamp after the datagram was sent, after its arrival, or older than the oldest image
    /// the loop can compensate, and a forged clock that would move the offset by years: each
    /// refused and counted, and none of them moves the offset or the stamp order, so the next
    /// good image is placed exactly.
    #[test]
    fn implausible_stamps_are_refused_and_leave_the_clock_estimate_alone() {
        let mut n = node(|c| c);
        let from = CAMERA.parse().expect("an address");
        let offset = 57.0 * 365.25 * 86_400.0; // a camera clock 57 years ahead
        let t = camera_now(offset);
        let first = n.accept(from, image(ms(t, -5), t)).expect("a good image");
        let servo = n.clock;
        let error_ms = |o: &Observation| (o.stamp.0 as f64 - servo.now().0 as f64) * 1e-6 + 5.0;
        assert!(error_ms(&first).abs() < 2.0, "{} ms", error_ms(&first));
        let t = camera_now(offset);
        let forged = [
            // sent 0: the header's clock 57 years behind its own stamp
            image(ms(t, -5), Timestamp(0)),
            // exposed at sec = 2³¹ − 1
            image(Timestamp(((1u64 << 31) - 1) * 1_000_000_000), t),
            // stamp and sent both a year ahead: consistent, but the offset would step by a year
            image(ms(t, 365 * 86_400_000 - 5), ms(t, 365 * 86_400_000)),
            // exposed 2 s before it was sent: older than any latency the loop compensates
            image(ms(t, -2000), t),
            // 150 ms ahead in both: a clock step, not transit jitter
            image(ms(t, 145), ms(t, 150)),
        ];
        for d in forged {
            assert!(n.accept(from, d).is_none());
        }
        assert_eq!(
            (n.counts.implausible, n.counts.images, n.counts.dropped_images),
            (5, 0, 0),
            "{:?}",
            n.counts
        );
        // The next good image is placed on the servo's clock as the first was.
        let t = camera_now(offset);
        let next = n.accept(from, image(ms(t, -5), t)).expect("a good image after the forged ones");
        assert!(error_ms(&next).abs() < 2.0, "{} ms", error_ms(&next));
        // Within the transit's spread (a datagram that took 40 ms longer) the offset holds.
        std::thread::sleep(Duration::from_millis(50));
        let t = camera_now(offset);
        assert!(n.accept(from, image(ms(t, -45), ms(t, -40))).is_some());
        assert_eq!(n.counts.implausible, 5);
        // A camera clock behind the servo's, then `sent` at u64::MAX: the offset's step is taken in
        // i128 (it overflowed i64: a panic, found by sending random datagrams into a node).
        let mut n = node(|c| c);
        let t = camera_now(-10.0);
        assert!(n.accept(from, image(ms(t, -5), t)).is_some());
        assert!(n.accept(from, image(ms(t, -4), Timestamp(u64::MAX))).is_none());
        assert_eq!(n.counts.implausible, 1);
    }

    /// While the camera is live, another sender on its port is refused, not fused; after the
    /// camera has been silent for `camera_restart_silence` a new address is its restart; a
    /// named camera is the only source, whatever the silence.
    #[test]
    fn a_camera_is_one_source() {
        let (camera, other) = (CAMERA.parse().expect("an address"), OTHER.parse().expect("an address"));
        let silence = Duration::from_millis(30);
        let mut n = node(|c| ServeConfig { camera_restart_silence: silence, ..c });
        let good = || {
            let t = camera_now(0.0);
            image(ms(t, -3), t)
        };
        assert!(n.accept(camera, good()).is_some());
        for _ in 0..20 {
            assert!(n.accept(other, good()).is_none(), "a second sender taken while the camera is live");
        }
        assert_eq!((n.counts.foreign, n.counts.camera_restarts), (20, 0));
        std::thread::sleep(silence + Duration::from_millis(5));
        assert!(n.accept(other, good()).is_some(), "the camera restarted on another port");
        assert_eq!(n.counts.camera_restarts, 1);
        // and now the old address is the foreign one
        assert!(n.accept(camera, good()).is_none());
        assert_eq!(n.counts.foreign, 21);

        let mut named = node(|c| ServeConfig { camera: Some(camera), camera_restart_silence: silence, ..c });
        assert!(named.accept(other, good()).is_none(), "not the named camera");
        std::thread::sleep(silence + Duration::from_millis(5));
        assert!(named.accept(other, good()).is_none(), "not the named camera, however long it was silent");
        assert!(named.accept(camera, good()).is_some());
        assert_eq!((named.counts.foreign, named.counts.camera_restarts), (2, 0));
    }
}
