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
//! loopback, well under a millisecond on a LAN). A camera whose address changes, or whose images
//! return after the robot was held for their absence (a restarted process, maybe with another
//! clock), starts a new estimate.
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
}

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
    /// Datagrams that were not valid pbvs messages.
    pub refused: u64,
    /// Periods in which the robot was held for lack of images.
    pub held_periods: u64,
    /// Commands scaled by the velocity or acceleration limit.
    pub limited: u64,
    /// Camera restarts: a new sender address, or images again after the robot was held.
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
    fn push(&mut self, receive: Timestamp, sent: Timestamp) {
        if self.samples.len() == 64 {
            self.samples.pop_front();
        }
        self.samples.push_back(receive.0 as i64 - sent.0 as i64);
    }

    fn offset_ns(&self) -> i64 {
        self.samples.iter().copied().min().unwrap_or(0)
    }
}

/// The camera and the robot, over a transport.
pub struct ServePlant<T: Transport> {
    transport: T,
    config: ServeConfig,
    clock: Clock,
    schedule: Option<Schedule>,
    camera: Option<SocketAddr>,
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
            config,
            clock: Clock::system(),
            schedule: None,
            camera: None,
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

    /// An observation on the servo's clock, if it is newer than the last one taken.
    fn accept(&mut self, from: SocketAddr, d: Datagram) -> Option<Observation> {
        let Message::Leds(mut o) = d.message else {
            self.counts.refused += 1;
            return None;
        };
        // A new sender, or the first image after the camera went silent (a restarted process
        // may reuse the address, with another clock): a new clock offset and a new stamp order.
        if self.camera != Some(from) || self.camera_lost {
            if self.camera.is_some() {
                self.counts.camera_restarts += 1;
            }
            self.camera = Some(from);
            self.camera_lost = false;
            self.offsets = OffsetEstimate::default();
            self.last_stamp = None;
        }
        self.offsets.push(self.clock.now(), d.sent);
        let local = o.stamp.0 as i64 + self.offsets.offset_ns();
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
