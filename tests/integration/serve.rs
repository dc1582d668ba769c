//! `pbvs serve` against `pbvs sim serve` on the loopback, in wall-clock time: the served loop
//! converges through a delaying, jittering, lossy network and a camera clock 0.3 s off; the
//! servo holds the robot within two periods of the camera going silent and picks up when it
//! returns; the robot stops by itself without commands; every command is limited.

use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::AtomicBool;
use std::thread;
use std::time::Duration;

use pbvs_control::{NonlinearPbvs, ServoLoop, StopReason, StopRule};
use pbvs_core::{LedTarget, PinholeIntrinsics, Pose, Situation, Timestamp, Twist, nalgebra::Vector3};
use pbvs_estimators::{Passthrough, Posit};
use pbvs_plants::{SensorModel, SimulatedEyeInHand};
use pbvs_serve::{
    Datagram, Message, NetworkModel, ServeConfig, ServePlant, SimConfig, SimReport, Transport, UdpTransport,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

const PERIOD: Duration = Duration::from_millis(20);

fn loopback() -> SocketAddr {
    "127.0.0.1:0".parse().unwrap()
}

fn desired() -> Pose {
    Situation::new(0.0, 0.0, 1.2, 15.0, -15.0, -30.0).to_pose()
}

fn world() -> SimulatedEyeInHand<ChaCha8Rng> {
    SimulatedEyeInHand::new(
        PinholeIntrinsics::default(),
        LedTarget::default(),
        Situation::new(0.0, 0.0, 0.5, 0.0, 0.0, 0.0).to_pose(),
        ChaCha8Rng::seed_from_u64(5),
    )
    .sensor(SensorModel { noise_std_px: 0.2, ..SensorModel::default() })
    .unwrap()
}

/// The simulation on its own thread, sending to `servo`; returns its robot address and handle.
fn spawn_sim(
    servo: SocketAddr,
    config: impl FnOnce(SimConfig) -> SimConfig,
) -> (SocketAddr, thread::JoinHandle<SimReport>) {
    let mut transport = UdpTransport::bind(loopback()).unwrap();
    let robot = transport.local_addr().unwrap();
    let config = config(SimConfig {
        camera_period: PERIOD,
        command_timeout: PERIOD * 2,
        ..SimConfig::new(servo, Duration::from_secs(5))
    });
    let handle = thread::spawn(move || {
        let stop = AtomicBool::new(false);
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        pbvs_serve::sim::run(&mut world(), &mut transport, &config, &mut rng, &stop).unwrap()
    });
    (robot, handle)
}

fn final_error_m(report: &SimReport) -> f64 {
    let (_, c_from_o, _) = report.trajectory.last().unwrap();
    // The camera's distance from its goal: the translation of cd_from_c = cd_from_o · c_from_o⁻¹.
    (desired() * c_from_o.inverse()).translation.vector.norm()
}

/// K·T = 2.5 × 20 ms = 0.05 per period, close to the paper's 0.04: 1 % in about 90 periods.
fn servo(
    plant: ServePlant<UdpTransport>,
) -> ServoLoop<ServePlant<UdpTransport>, Posit, Passthrough, NonlinearPbvs> {
    let k = PinholeIntrinsics::default();
    ServoLoop::new(
        plant,
        Posit::new(k, LedTarget::default()),
        Passthrough::default(),
        NonlinearPbvs::new(desired()).gain(2.5),
    )
    .dt_secs(PERIOD.as_secs_f64())
}

#[test]
fn the_served_loop_converges_through_a_real_network() {
    let camera_side = UdpTransport::bind(loopback()).unwrap();
    let servo_addr = camera_side.local_addr().unwrap();
    let (robot, sim) = spawn_sim(servo_addr, |c| SimConfig {
        network: NetworkModel { delay_s: 0.004, jitter_s: 0.006, loss: 0.02 },
        clock_offset_s: 0.3,
        duration: Duration::from_millis(4500),
        ..c
    });
    let mut plant = ServePlant::new(camera_side, ServeConfig::new(robot, PERIOD));
    plant.wait_for_camera(Duration::from_secs(2)).unwrap();
    let mut lp = servo(plant);
    let episode = lp.run(StopRule::iterations(180));
    assert!(matches!(episode.stop, StopReason::MaxIterations), "{:?}", episode.stop);
    let timing = lp.plant.timing();
    let counts = lp.plant.counts().clone();
    drop(lp);
    let report = sim.join().unwrap();
    let error = final_error_m(&report);
    assert!(error < 0.01, "final error {error} m; {counts:?}");
    // The loop's own work meets every deadline; a period the host woke after its deadline is
    // reported apart (it was lost before the loop ran).
    assert_eq!(timing.misses - timing.wakeup_misses, 0, "{}", timing.summary());
    // The 0.3 s clock offset is estimated away: an image's age at the command instant is the
    // network's 4–10 ms plus its wait for the servo's period (0–20 ms).
    let ages = &counts.latency_ms;
    let median = ages.quantile(0.5);
    assert!(
        (4.0..30.0).contains(&median) && ages.min() > 3.0 && ages.max() < 40.0,
        "image ages {:?} ms (median/p99/max)",
        ages.summary()
    );
    // The images reached the node: fused, or superseded by a newer one in the same period (the two
    // free-running 20 ms clocks beat, so some periods see two images and the next none).
    assert!(counts.images + counts.dropped_images > 150 && report.images_sent > 150, "{counts:?}");
}

#[test]
fn a_silent_camera_holds_the_robot_within_two_periods_and_is_picked_up_again() {
    let camera_side = UdpTransport::bind(loopback()).unwrap();
    let servo_addr = camera_side.local_addr().unwrap();
    let (robot, sim) = spawn_sim(servo_addr, |c| SimConfig {
        camera_outage_s: Some((0.6, 1.2)),
        duration: Duration::from_millis(4000),
        ..c
    });
    let mut plant = ServePlant::new(camera_side, ServeConfig::new(robot, PERIOD));
    plant.wait_for_camera(Duration::from_secs(2)).unwrap();
    let mut lp = servo(plant);
    let episode = lp.run(StopRule::iterations(160));
    assert!(matches!(episode.stop, StopReason::MaxIterations), "{:?}", episode.stop);
    let counts = lp.plant.counts().clone();
    drop(lp);
    let report = sim.join().unwrap();
    // The robot was moving before the outage, holds (zero twist) within two periods of the last
    // image (plus a 2 ms tick and the network), and moves again after.
    let moving =
        |t0: f64, t1: f64| report.trajectory.iter().any(|(t, _, v)| *t >= t0 && *t < t1 && *v > 1e-4);
    assert!(moving(0.3, 0.6), "moving before the outage");
    let held_from = 0.6 + 2.0 * PERIOD.as_secs_f64() + 0.007;
    assert!(!moving(held_from, 1.2), "the robot still moved {held_from} s after the camera stopped");
    assert!(moving(1.2, 1.6), "the servo picked up the camera again");
    assert!(counts.held_periods > 10, "{counts:?}");
    assert!(final_error_m(&report) < 0.02, "{}", final_error_m(&report));
}

#[test]
fn the_robot_stops_by_itself_without_commands() {
    let servo_side = UdpSocket::bind(loopback()).unwrap();
    let (robot, sim) = spawn_sim(servo_side.local_addr().unwrap(), |c| SimConfig {
        duration: Duration::from_millis(600),
        ..c
    });
    let mut commander = UdpTransport::bind(loopback()).unwrap();
    let twist = Twist::new(Vector3::new(0.0, 0.0, 0.05), Vector3::zeros());
    for k in 0..5u64 {
        let d = Datagram {
            seq: k as u32,
            sent: Timestamp(k),
            message: Message::Twist { stamp: Timestamp(k + 1), twist },
        };
        commander.send(&d, robot).unwrap();
        thread::sleep(PERIOD);
    }
    let report = sim.join().unwrap();
    assert_eq!(report.watchdog_stops.len(), 1, "{report:?}");
    let last = report.last_motion_s.unwrap();
    let stop = report.watchdog_stops[0];
    // Commands stopped at ≈ 0.1 s; the watchdog is two periods.
    assert!(stop < 0.1 + 2.0 * PERIOD.as_secs_f64() + 0.03, "stopped at {stop} s");
    assert!(last <= stop, "moved at {last} s, after the watchdog's stop at {stop} s");
}

/// Every way out sends the robot the zero twist: `stop`, and dropping the node (a panic, an
/// error path, SIGINT in `pbvs serve`).
#[test]
fn leaving_sends_the_zero_twist() {
    let mut robot = UdpTransport::bind(loopback()).unwrap();
    let camera_side = UdpTransport::bind(loopback()).unwrap();
    let mut plant = ServePlant::new(camera_side, ServeConfig::new(robot.local_addr().unwrap(), PERIOD));
    use pbvs_core::Plant as _;
    let sent = plant.step(&Twist::new(Vector3::new(0.0, 0.0, 5.0), Vector3::zeros()), 0.02).unwrap();
    // The command is limited: 1 m/s at most, and no more than 5 m/s² × 20 ms from rest.
    assert!((sent.linear.norm() - 0.1).abs() < 1e-12, "{sent:?}");
    drop(plant);
    let mut twists = Vec::new();
    while let Some(r) = robot.recv(Duration::from_millis(200)).unwrap() {
        if let pbvs_serve::Received::Datagram {
            datagram: Datagram { message: Message::Twist { twist, .. }, .. },
            ..
        } = r
        {
            twists.push(twist);
        }
    }
    assert_eq!(twists.len(), 4, "{twists:?}");
    assert!((twists[0].linear.z - 0.1).abs() < 1e-12);
    assert!(twists[1..].iter().all(|t| *t == Twist::zero()), "{twists:?}");
}

/// The LED observation of the target at `c_from_o`, stamped `stamp`, sent at `sent`.
fn exact_image(c_from_o: &Pose, stamp: Timestamp, sent: Timestamp) -> Datagram {
    let k = PinholeIntrinsics::default();
    let target = LedTarget::default();
    let points = target
        .points_in_object()
        .iter()
        .enumerate()
        .map(|(i, p)| pbvs_core::LedPoint { id: Some(i as u32), uv: k.project(&(c_from_o * p)).unwrap() })
        .collect::<Vec<_>>();
    Datagram { seq: 0, sent, message: Message::Leds(pbvs_core::Observation::new(stamp, points)) }
}

/// The camera sits exactly at its goal, so every correct command is zero. Among its images come
/// datagrams whose header `sent` is 0 (57 years behind their stamps), one exposed at
/// sec = 2³¹ − 1, and one whose stamp and `sent` are both a year ahead; a second local sender
/// on the camera's port sends images of another pose at 200 Hz. The node refuses and counts every
/// one of them, and the robot is never driven: no command it receives exceeds 1 nm/s (a forged
/// image 0.3 m away would be commanded at the acceleration limit, 0.1 m/s in its first period).
#[test]
fn implausible_or_foreign_images_never_drive_the_robot() {
    let camera_side = UdpTransport::bind(loopback()).unwrap();
    let servo_addr = camera_side.local_addr().unwrap();
    let mut robot = UdpTransport::bind(loopback()).unwrap();
    let robot_addr = robot.local_addr().unwrap();
    let done = std::sync::Arc::new(AtomicBool::new(false));
    let clock = pbvs_serve::Clock::system();
    let camera = {
        let done = std::sync::Arc::clone(&done);
        thread::spawn(move || {
            let mut tx = UdpTransport::bind(loopback()).unwrap();
            let year = 365 * 86_400 * 1_000_000_000u64;
            for k in 0u64.. {
                if done.load(std::sync::atomic::Ordering::Relaxed) || k > 1000 {
                    break;
                }
                let now = clock.now();
                let stamp = Timestamp(now.0 - 3_000_000);
                let d = match k % 10 {
                    3 => exact_image(&desired(), stamp, Timestamp(0)),
                    6 => exact_image(&desired(), Timestamp(((1 << 31) - 1) * 1_000_000_000), now),
                    8 => exact_image(&desired(), Timestamp(stamp.0 + year), Timestamp(now.0 + year)),
                    _ => exact_image(&desired(), stamp, now),
                };
                tx.send(&d, servo_addr).unwrap();
                thread::sleep(PERIOD / 2);
            }
        })
    };
    let mut plant = ServePlant::new(camera_side, ServeConfig::new(robot_addr, PERIOD));
    plant.wait_for_camera(Duration::from_secs(2)).unwrap();
    // The forger starts once the camera is live (a sender that comes first is the camera, unless
    // `ServeConfig::camera` names it: the unit tests cover that).
    let forger = {
        let done = std::sync::Arc::clone(&done);
        thread::spawn(move || {
            let mut tx = UdpTransport::bind(loopback()).unwrap();
            let elsewhere = Situation::new(0.05, -0.03, 0.9, 10.0, 0.0, -20.0).to_pose();
            let mut sent = 0u64;
            while !done.load(std::sync::atomic::Ordering::Relaxed) && sent < 2000 {
                let now = clock.now();
                tx.send(&exact_image(&elsewhere, Timestamp(now.0 - 3_000_000), now), servo_addr).unwrap();
                sent += 1;
                thread::sleep(Duration::from_millis(5));
            }
            sent
        })
    };
    let mut lp = servo(plant);
    let episode = lp.run(StopRule::iterations(60));
    let counts = lp.plant.counts().clone();
    drop(lp);
    done.store(true, std::sync::atomic::Ordering::Relaxed);
    camera.join().unwrap();
    let forged = forger.join().unwrap();
    assert!(matches!(episode.stop, StopReason::MaxIterations), "{:?}", episode.stop);
    let mut fastest: f64 = 0.0;
    let mut commands = 0;
    while let Some(r) = robot.recv(Duration::from_millis(100)).unwrap() {
        if let pbvs_serve::Received::Datagram {
            datagram: Datagram { message: Message::Twist { twist, .. }, .. },
            ..
        } = r
        {
            fastest = fastest.max(twist.linear.norm()).max(twist.angular.norm());
            commands += 1;
        }
    }
    assert!(commands >= 60, "{commands} commands");
    eprintln!("fastest command {fastest:e}");
    assert!(fastest < 1e-9, "the robot was driven at {fastest} m/s (rad/s); {counts:?}");
    // Three implausible images in every ten the camera sent, and every forged one refused.
    assert!(counts.implausible >= 30, "{counts:?}");
    assert!(counts.foreign > 0 && counts.foreign <= forged, "{counts:?}, {forged} forged");
    assert_eq!(counts.camera_restarts, 0, "{counts:?}");
    assert!(counts.images >= 40, "{counts:?}");
}

/// A camera port open to anyone, scripted: about one datagram a millisecond, from the camera or
/// from another address, each good (the target near the goal, stamped now), with random stamps
/// and `sent` (any u64), with random points (any values, any count), or random bytes.
struct Hostile {
    rng: ChaCha8Rng,
    last: std::time::Instant,
    clock: pbvs_serve::Clock,
    sent: std::sync::Arc<std::sync::Mutex<Vec<Twist>>>,
    good_until: std::time::Instant,
}

impl Transport for Hostile {
    fn send(&mut self, d: &Datagram, _to: SocketAddr) -> Result<(), pbvs_serve::TransportError> {
        if let Message::Twist { twist, .. } = d.message {
            self.sent.lock().unwrap().push(twist);
        }
        Ok(())
    }

    fn recv(
        &mut self,
        _timeout: Duration,
    ) -> Result<Option<pbvs_serve::Received>, pbvs_serve::TransportError> {
        use rand::{Rng, RngExt};
        if self.last.elapsed() < Duration::from_millis(1) {
            std::thread::sleep(Duration::from_micros(200));
            return Ok(None);
        }
        self.last = std::time::Instant::now();
        let camera: SocketAddr = "127.0.0.1:4000".parse().unwrap();
        let other: SocketAddr = "127.0.0.1:4001".parse().unwrap();
        let from = if self.rng.random_bool(0.8) { camera } else { other };
        let now = self.clock.now();
        let r = &mut self.rng;
        let near =
            Situation::new(r.random_range(-0.02..0.02), r.random_range(-0.02..0.02), 1.2, 15.0, -15.0, -30.0);
        let good = exact_image(&near.to_pose(), Timestamp(now.0 - 2_000_000), now);
        let bytes = match (self.last < self.good_until, r.random_range(0..4)) {
            (true, _) | (false, 0) => pbvs_serve::wire::encode_datagram(&good),
            (false, 1) => {
                let mut d = good.clone();
                d.sent = Timestamp(r.next_u64());
                if let Message::Leds(o) = &mut d.message {
                    o.stamp = Timestamp(if r.random_bool(0.5) {
                        r.next_u64()
                    } else {
                        now.0.wrapping_add(r.next_u64() % 4_000_000_000)
                    });
                }
                pbvs_serve::wire::encode_datagram(&d)
            }
            (false, 2) => {
                let n = r.random_range(0..12);
                let points = (0..n).map(|_| pbvs_core::LedPoint {
                    id: r.random_bool(0.7).then(|| r.random_range(0..6)),
                    uv: pbvs_core::nalgebra::Point2::new(
                        r.random_range(-1e6..1e6),
                        f64::from_bits(r.next_u64() >> 2),
                    ),
                });
                let d = Datagram {
                    seq: 0,
                    sent: now,
                    message: Message::Leds(pbvs_core::Observation::new(
                        Timestamp(now.0 - 2_000_000),
                        points.collect::<Vec<_>>(),
                    )),
                };
                pbvs_serve::wire::encode_datagram(&d)
            }
            _ => {
                let mut b = pbvs_serve::wire::encode_datagram(&good);
                for _ in 0..r.random_range(1..8) {
                    let i = r.random_range(0..b.len());
                    b[i] = r.random();
                }
                b.truncate(r.random_range(0..=b.len()));
                b
            }
        };
        Ok(Some(match pbvs_serve::wire::decode_datagram(&bytes) {
            Ok(datagram) => pbvs_serve::Received::Datagram { from, datagram },
            Err(error) => pbvs_serve::Received::Refused { from, error },
        }))
    }

    fn local_addr(&self) -> Result<SocketAddr, pbvs_serve::TransportError> {
        Ok(loopback())
    }
}

/// Random datagrams into a running node, over seeds: every command the robot gets is finite and
/// within the velocity limits, every change between non-zero commands within the acceleration
/// limit; after a good start, once only hostile datagrams come (random stamps, points, bytes,
/// another sender), the robot is held: the last commands are zero or tiny.
#[test]
fn random_datagrams_never_drive_the_robot_beyond_its_limits() {
    let period = Duration::from_millis(3);
    for seed in 0..6u64 {
        let start = std::time::Instant::now();
        let sent = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
        let transport = Hostile {
            rng: ChaCha8Rng::seed_from_u64(seed),
            last: start,
            clock: pbvs_serve::Clock::system(),
            sent: std::sync::Arc::clone(&sent),
            good_until: start + Duration::from_millis(150),
        };
        let config =
            ServeConfig { camera_timeout: Duration::from_secs(5), ..ServeConfig::new(loopback(), period) };
        let limits = config.limits;
        let dt = period.as_secs_f64();
        let (max_dv, max_dw) = (config.max_linear_accel_m_s2 * dt, config.max_angular_accel_rad_s2 * dt);
        let mut plant = ServePlant::new(transport, config);
        plant.wait_for_camera(Duration::from_secs(2)).unwrap();
        let k = PinholeIntrinsics::default();
        let mut lp = ServoLoop::new(
            plant,
            Posit::new(k, LedTarget::default()),
            Passthrough::default(),
            NonlinearPbvs::new(desired()).gain(2.5),
        )
        .dt_secs(dt)
        .max_consecutive_failures(1_000_000);
        let _ = lp.run(StopRule::iterations(400));
        let counts = lp.plant.counts().clone();
        drop(lp);
        let sent = sent.lock().unwrap().clone();
        assert!(sent.len() >= 400, "seed {seed}: {} commands", sent.len());
        let mut previous = Twist::zero();
        for (i, u) in sent.iter().enumerate() {
            assert!(u.is_finite(), "seed {seed}, command {i}: {u:?}");
            assert!(
                u.linear.norm() <= limits.max_linear_m_per_s + 1e-12
                    && u.angular.norm() <= limits.max_angular_rad_per_s + 1e-12,
                "seed {seed}, command {i} beyond the velocity limits: {u:?}"
            );
            if *u != Twist::zero() {
                let (dv, dw) = ((u.linear - previous.linear).norm(), (u.angular - previous.angular).norm());
                assert!(
                    dv <= max_dv + 1e-12 && dw <= max_dw + 1e-12,
                    "seed {seed}, command {i}: a jump of {dv} m/s, {dw} rad/s"
                );
            }
            previous = *u;
        }
        // Hostile datagrams were refused for what they are, not fused.
        assert!(counts.refused + counts.implausible + counts.foreign > 100, "seed {seed}: {counts:?}");
        // After the good start, the target near the goal or nothing usable: the last commands are
        // small (the good images say the camera is within 2 cm of its goal), never the limit.
        let tail = &sent[sent.len() - 50..];
        assert!(tail.iter().all(|u| u.linear.norm() < 0.2), "seed {seed}: {:?}", &tail[..5]);
    }
}
