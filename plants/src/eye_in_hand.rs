//! The simulated eye-in-hand plant.

use std::collections::VecDeque;

use pbvs_core::{
    GroundTruth, LedPoint, LedTarget, Observation, PinholeIntrinsics, Plant, PlantError, Pose, Timestamp,
    Twist,
    nalgebra::{Point2, Point3, Vector3},
};
use rand::{Rng, RngExt};
use rand_distr::{Distribution, StandardNormal};

use crate::{ModelError, RobotModel, SensorModel};

/// Samples of an LED's path during an exposure (midpoint rule).
const EXPOSURE_SAMPLES: usize = 8;
/// Sub-steps of a period when the actuator lags (the executed twist changes within it).
const LAG_SUBSTEPS: usize = 8;

/// A stretch of the camera's motion with one executed twist.
#[derive(Clone, Copy, Debug)]
struct Segment {
    t0: f64,
    start: Pose,
    twist: Twist,
    dt: f64,
}

/// How the robot holds a commanded twist during one period.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "kebab-case"))]
pub enum TwistHold {
    /// The twist is held constant in the (moving) camera frame and integrated exactly with the
    /// SE(3) exponential, composed on the right: `w_from_c ← w_from_c · exp(ξ T)`. ViSP's
    /// `vpSimulatorCamera` does the same. Because the camera turns during the period, the camera's
    /// displacement is not exactly along `V`: this is what bends the paper's straight line by
    /// ~1.7 mm in experiment 1.
    #[default]
    CameraFrame,
    /// The linear velocity is converted to the base frame once, at the start of the period, and
    /// held there (a Cartesian robot's translation axes driven at constant speed); the rotation is
    /// still `R ← R · exp([Ω T]×)`. Then `x_{k+1} = (1 − KT)·x_k` exactly for the paper's law.
    BaseFrame,
}

/// A camera on a velocity-controlled 6-DOF Cartesian robot, looking at a fixed LED target.
///
/// The commanded camera twist is held for the whole period; [`TwistHold`] says in which frame.
#[derive(Clone, Debug)]
pub struct SimulatedEyeInHand<R> {
    intrinsics: PinholeIntrinsics,
    target: LedTarget,
    true_intrinsics: PinholeIntrinsics,
    true_target: LedTarget,
    w_from_c: Pose,
    w_from_o: Pose,
    time_ns: u64,
    hold: TwistHold,
    unlabeled: bool,
    sensor: SensorModel,
    robot: RobotModel,
    /// The twist the robot is executing (it lags the command with an actuator lag).
    executed: Twist,
    history: VecDeque<Segment>,
    rng: R,
}

impl<R: Rng> SimulatedEyeInHand<R> {
    /// A plant whose camera starts with the object at `c_from_o` (the world frame is the starting
    /// camera frame). Ideal sensor; see [`SimulatedEyeInHand::noise_std_px`].
    #[must_use]
    pub fn new(intrinsics: PinholeIntrinsics, target: LedTarget, c_from_o: Pose, rng: R) -> Self {
        Self {
            true_intrinsics: intrinsics,
            true_target: target.clone(),
            intrinsics,
            target,
            w_from_c: Pose::identity(),
            w_from_o: c_from_o,
            time_ns: 0,
            hold: TwistHold::CameraFrame,
            unlabeled: false,
            sensor: SensorModel::default(),
            robot: RobotModel::default(),
            executed: Twist::zero(),
            history: VecDeque::new(),
            rng,
        }
    }

    /// Standard deviation of the Gaussian noise added to each pixel coordinate (px).
    /// Default: 0 (ideal sensor). Negative or non-finite values are treated as 0.
    #[must_use]
    pub fn noise_std_px(mut self, noise_std_px: f64) -> Self {
        self.sensor.noise_std_px = if noise_std_px.is_finite() { noise_std_px.max(0.0) } else { 0.0 };
        self
    }

    /// The sensor's imperfections ([`SensorModel`]; its `noise_std_px` replaces the one set
    /// before). The LED model error is drawn here, once, from the plant's RNG; the intrinsics
    /// error makes the true camera differ from [`SimulatedEyeInHand::intrinsics`], the model.
    /// The plant's clock starts [`SensorModel::lookback_s`] late, so that every image, even the
    /// first, has a non-negative stamp (the robot is at rest before that).
    ///
    /// # Errors
    /// A parameter out of its domain ([`SensorModel::validate`]); the plant is not built.
    pub fn sensor(mut self, sensor: SensorModel) -> Result<Self, ModelError> {
        sensor.validate()?;
        self.sensor = sensor;
        let mut truth = self.intrinsics;
        truth.fx *= 1.0 + sensor.focal_scale_error;
        truth.fy *= 1.0 + sensor.focal_scale_error;
        truth.cx += sensor.principal_point_error_px.0;
        truth.cy += sensor.principal_point_error_px.1;
        self.true_intrinsics = truth;
        self.true_target = self.target.clone();
        if sensor.led_model_error_m > 0.0 {
            let mut points = self.target.points_in_object().to_vec();
            for p in &mut points {
                for i in 0..3 {
                    let n: f64 = StandardNormal.sample(&mut self.rng);
                    p[i] += n * sensor.led_model_error_m;
                }
            }
            self.true_target = LedTarget::from_points(points);
        }
        self.time_ns = self.time_ns.max(Timestamp::from_secs(sensor.lookback_s()).0);
        Ok(self)
    }

    /// The robot's imperfections ([`RobotModel`]).
    ///
    /// # Errors
    /// A parameter out of its domain ([`RobotModel::validate`]); the plant is not built.
    pub fn robot(mut self, robot: RobotModel) -> Result<Self, ModelError> {
        robot.validate()?;
        self.robot = robot;
        Ok(self)
    }

    /// The true LED positions (the model plus the LED model error).
    #[must_use]
    pub fn true_target(&self) -> &LedTarget {
        &self.true_target
    }

    /// How a twist is held during a period. Default: [`TwistHold::CameraFrame`].
    #[must_use]
    pub fn twist_hold(mut self, hold: TwistHold) -> Self {
        self.hold = hold;
        self
    }

    /// Identical LEDs, as in the paper: the sensor reports points without ids, in a random order
    /// (so the order carries no information). Default: false (labeled points, in id order).
    #[must_use]
    pub fn unlabeled(mut self, unlabeled: bool) -> Self {
        self.unlabeled = unlabeled;
        self
    }

    /// The simulator's true state now (what [`Plant::ground_truth`] returns, never `None`).
    #[must_use]
    pub fn truth(&self) -> GroundTruth {
        GroundTruth { stamp: Timestamp(self.time_ns), w_from_c: self.w_from_c, w_from_o: self.w_from_o }
    }

    /// The true camera (the model plus the intrinsics error).
    #[must_use]
    pub fn true_intrinsics(&self) -> &PinholeIntrinsics {
        &self.true_intrinsics
    }

    /// The sensor model in use.
    #[must_use]
    pub fn sensor_model(&self) -> &SensorModel {
        &self.sensor
    }

    /// The plant's clock (s).
    #[must_use]
    pub fn time_secs(&self) -> f64 {
        self.time_ns as f64 * 1e-9
    }

    /// The true ᶜTₒ at time `t` (s), now or in the past: from the motion history, which reaches
    /// [`SensorModel::lookback_s`] back (the robot is at rest before its first step). What an
    /// image sensor integrates over its exposure.
    #[must_use]
    pub fn true_c_from_o_at(&self, t: f64) -> Pose {
        if self.timing_is_ideal() || t >= self.time_secs() {
            return self.w_from_c.inv_mul(&self.w_from_o);
        }
        self.w_from_c_at(t).inv_mul(&self.w_from_o)
    }

    /// The camera model.
    #[must_use]
    pub fn intrinsics(&self) -> &PinholeIntrinsics {
        &self.intrinsics
    }

    /// The target model.
    #[must_use]
    pub fn target(&self) -> &LedTarget {
        &self.target
    }

    fn noise(&mut self, sigma: f64) -> f64 {
        if sigma > 0.0 {
            let n: f64 = StandardNormal.sample(&mut self.rng);
            n * sigma
        } else {
            0.0
        }
    }

    fn uniform(&mut self, max: f64) -> f64 {
        if max > 0.0 { self.rng.random_range(0.0..max) } else { 0.0 }
    }

    fn advance(&self, start: &Pose, twist: &Twist, dt: f64) -> Pose {
        let mut pose = *start;
        match self.hold {
            TwistHold::CameraFrame => pose *= twist.exp(dt),
            TwistHold::BaseFrame => {
                let linear_in_w = pose.rotation * twist.linear;
                let turn = Twist::new(Vector3::zeros(), twist.angular).exp(dt);
                pose.rotation *= turn.rotation;
                pose.translation.vector += linear_in_w * dt;
            }
        }
        pose.rotation.renormalize_fast();
        pose
    }

    /// `w_from_c` at time `t` (s), from the motion history (at rest before it).
    fn w_from_c_at(&self, t: f64) -> Pose {
        for seg in self.history.iter().rev() {
            if t >= seg.t0 {
                return self.advance(&seg.start, &seg.twist, (t - seg.t0).min(seg.dt));
            }
        }
        self.history.front().map_or(self.w_from_c, |s| s.start)
    }

    /// The image of LED `i` over `[t0, t1]` with the true camera: the barycentre of its path and
    /// the path's length (px), or `None` if it is ever behind the camera.
    fn smeared(&self, i: usize, t0: f64, t1: f64) -> Option<(Point2<f64>, f64)> {
        let p_o: Point3<f64> = self.true_target.points_in_object()[i];
        let at = |t: f64| self.true_project(&(self.w_from_c_at(t).inv_mul(&self.w_from_o) * p_o));
        if t1 - t0 <= 0.0 {
            return at(t1).map(|p| (p, 0.0));
        }
        let h = (t1 - t0) / EXPOSURE_SAMPLES as f64;
        let (mut sum, mut length) = (pbvs_core::nalgebra::Vector2::zeros(), 0.0);
        let mut previous = at(t0)?;
        for k in 0..EXPOSURE_SAMPLES {
            let p = at(t0 + (k as f64 + 0.5) * h)?;
            sum += p.coords;
            length += (p - previous).norm();
            previous = p;
        }
        length += (at(t1)? - previous).norm();
        Some((Point2::from(sum / EXPOSURE_SAMPLES as f64), length))
    }

    /// The image of a camera-frame point through the true camera: its intrinsics and its radial
    /// distortion; `None` behind the camera.
    fn true_project(&self, p: &Point3<f64>) -> Option<Point2<f64>> {
        let [k1, k2] = self.sensor.radial_distortion;
        if k1 == 0.0 && k2 == 0.0 {
            return self.true_intrinsics.project(p);
        }
        if !(p.z > 0.0 && p.z.is_finite()) {
            return None;
        }
        let (x, y) = pbvs_core::Distortion::plumb_bob(k1, k2, 0.0, 0.0, 0.0).apply(p.x / p.z, p.y / p.z);
        let k = &self.true_intrinsics;
        Some(Point2::new(k.fx * x + k.cx, k.fy * y + k.cy))
    }

    /// One image with the full sensor model: latency, jitter, exposure smear, interlace,
    /// threshold clipping, smear noise, quantisation, model errors.
    fn observe_realistic(&mut self) -> Observation {
        let s = self.sensor;
        let now = self.time_ns as f64 * 1e-9;
        let t_end = now - s.latency_s - self.uniform(s.jitter_s);
        let t_start = t_end - s.exposure_s;
        let stamp = 0.5 * (t_start + t_end);
        let mut points = Vec::with_capacity(self.true_target.len());
        for id in 0..self.true_target.len() {
            let (c1, c2) = (self.uniform(s.threshold_clip), self.uniform(s.threshold_clip));
            let window =
                |shift: f64| (t_start + c1 * s.exposure_s - shift, t_end - c2 * s.exposure_s - shift);
            let (a0, a1) = window(0.0);
            let Some((mut uv, mut smear)) = self.smeared(id, a0, a1) else { continue };
            if s.interlaced {
                let (b0, b1) = window(s.field_offset_s);
                let Some((other, smear2)) = self.smeared(id, b0, b1) else { continue };
                let w = 0.25 + self.uniform(0.5);
                uv = Point2::from(uv.coords * w + other.coords * (1.0 - w));
                smear = smear.max(smear2);
            }
            if !self.true_intrinsics.contains(&uv) {
                continue;
            }
            let sigma = (s.noise_std_px.powi(2) + (s.smear_noise_per_px * smear).powi(2)).sqrt();
            let mut noisy = Point2::new(uv.x + self.noise(sigma), uv.y + self.noise(sigma));
            if s.quantisation_px > 0.0 {
                noisy = noisy.map(|v| (v / s.quantisation_px).round() * s.quantisation_px);
            }
            points.push(LedPoint { id: Some(id as u32), uv: noisy });
        }
        let truth = self.w_from_c_at(stamp).inv_mul(&self.w_from_o);
        Observation {
            stamp: Timestamp::from_secs(stamp.max(0.0)),
            points,
            ground_truth_c_from_o: Some(truth),
        }
    }

    fn timing_is_ideal(&self) -> bool {
        self.sensor.lookback_s() == 0.0
    }
}

impl<R: Rng> Plant for SimulatedEyeInHand<R> {
    /// # Errors
    /// `NonFiniteCommand`, `InvalidPeriod`, or `ClockOverflow` (the nanosecond clock would pass
    /// `u64::MAX`, 584 years); the robot does not move then.
    fn step(&mut self, camera_twist: &Twist, dt_secs: f64) -> Result<Twist, PlantError> {
        if !(dt_secs.is_finite() && dt_secs > 0.0) {
            return Err(PlantError::InvalidPeriod { dt_secs });
        }
        if !camera_twist.is_finite() {
            return Err(PlantError::NonFiniteCommand);
        }
        let Some(next_ns) = self.time_ns.checked_add(Timestamp::from_secs(dt_secs).0) else {
            return Err(PlantError::ClockOverflow { time_ns: self.time_ns });
        };
        let target = self.robot.executed(camera_twist);
        let t0 = self.time_ns as f64 * 1e-9;
        let tau = self.robot.actuator_lag_s;
        let pieces = if tau > 0.0 { LAG_SUBSTEPS } else { 1 };
        let h = dt_secs / pieces as f64;
        for k in 0..pieces {
            // The executed twist relaxes towards the command: U(t) = U* + (U₀ − U*) e^(−t/τ);
            // each piece holds its average over the piece.
            let twist = if tau > 0.0 {
                let decay = (-h / tau).exp();
                // (τ/h)(1 − e^(−h/τ)), the piece's mean weight of the starting twist, with
                // 1 − e^(−x) from expm1: it tends to 1 as τ/h grows, where 1 − exp(−x) rounds to 0.
                let kept = tau / h * -(-h / tau).exp_m1();
                let delta = (self.executed.to_vector() - target.to_vector()) * kept;
                let average = pbvs_core::twist_from_vector(&(target.to_vector() + delta));
                self.executed = pbvs_core::twist_from_vector(
                    &(target.to_vector() + (self.executed.to_vector() - target.to_vector()) * decay),
                );
                average
            } else {
                self.executed = target;
                target
            };
            let start = self.w_from_c;
            self.w_from_c = self.advance(&start, &twist, h);
            if !self.timing_is_ideal() {
                self.history.push_back(Segment { t0: t0 + k as f64 * h, start, twist, dt: h });
            }
        }
        let keep_after = t0 + dt_secs - self.sensor.lookback_s() - 2.0 * dt_secs;
        while self.history.len() > 1 && self.history.get(1).is_some_and(|s| s.t0 < keep_after) {
            self.history.pop_front();
        }
        self.time_ns = next_ns;
        Ok(*camera_twist)
    }

    fn observe(&mut self) -> Result<Observation, PlantError> {
        let mut obs = if self.timing_is_ideal() {
            let c_from_o = self.w_from_c.inv_mul(&self.w_from_o);
            let s = self.sensor;
            let mut points = Vec::with_capacity(self.true_target.len());
            for id in 0..self.true_target.len() {
                let p = c_from_o * self.true_target.points_in_object()[id];
                let Some(uv) = self.true_project(&p) else { continue };
                if !self.true_intrinsics.contains(&uv) {
                    continue;
                }
                let mut noisy =
                    Point2::new(uv.x + self.noise(s.noise_std_px), uv.y + self.noise(s.noise_std_px));
                if s.quantisation_px > 0.0 {
                    noisy = noisy.map(|v| (v / s.quantisation_px).round() * s.quantisation_px);
                }
                points.push(LedPoint { id: Some(id as u32), uv: noisy });
            }
            Observation { stamp: Timestamp(self.time_ns), points, ground_truth_c_from_o: Some(c_from_o) }
        } else {
            self.observe_realistic()
        };
        if self.sensor.stamp_delay_s > 0.0 {
            obs.stamp =
                Timestamp(obs.stamp.0.saturating_add(Timestamp::from_secs(self.sensor.stamp_delay_s).0));
        }
        if self.unlabeled {
            // Fisher–Yates with the plant's own RNG, then drop the ids.
            let points = &mut obs.points;
            for i in (1..points.len()).rev() {
                let j = self.rng.random_range(0..=i);
                points.swap(i, j);
            }
            for p in points.iter_mut() {
                p.id = None;
            }
        }
        Ok(obs)
    }

    fn ground_truth(&self) -> Option<GroundTruth> {
        Some(self.truth())
    }

    /// The simulation clock (the instant of the next command; the images' stamps are on it).
    fn now(&self) -> Option<Timestamp> {
        Some(Timestamp(self.time_ns))
    }
}
