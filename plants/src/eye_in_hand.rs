//! The simulated eye-in-hand plant.

use pbvs_core::{
    GroundTruth, LedPoint, LedTarget, Observation, PinholeIntrinsics, Plant, PlantError, Pose, Timestamp,
    Twist,
    nalgebra::{Point2, Vector3},
};
use rand::{Rng, RngExt};
use rand_distr::{Distribution, StandardNormal};

/// How the robot holds a commanded twist during one period.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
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
    w_from_c: Pose,
    w_from_o: Pose,
    time_ns: u64,
    noise_std_px: f64,
    hold: TwistHold,
    unlabeled: bool,
    rng: R,
}

impl<R: Rng> SimulatedEyeInHand<R> {
    /// A plant whose camera starts with the object at `c_from_o` (the world frame is the starting
    /// camera frame). Ideal sensor; see [`SimulatedEyeInHand::noise_std_px`].
    #[must_use]
    pub fn new(intrinsics: PinholeIntrinsics, target: LedTarget, c_from_o: Pose, rng: R) -> Self {
        Self {
            intrinsics,
            target,
            w_from_c: Pose::identity(),
            w_from_o: c_from_o,
            time_ns: 0,
            noise_std_px: 0.0,
            hold: TwistHold::CameraFrame,
            unlabeled: false,
            rng,
        }
    }

    /// Standard deviation of the Gaussian noise added to each pixel coordinate (px).
    /// Default: 0 (ideal sensor). Negative or non-finite values are treated as 0.
    #[must_use]
    pub fn noise_std_px(mut self, noise_std_px: f64) -> Self {
        self.noise_std_px = if noise_std_px.is_finite() { noise_std_px.max(0.0) } else { 0.0 };
        self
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

    fn noise(&mut self) -> f64 {
        if self.noise_std_px > 0.0 {
            let n: f64 = StandardNormal.sample(&mut self.rng);
            n * self.noise_std_px
        } else {
            0.0
        }
    }
}

impl<R: Rng> Plant for SimulatedEyeInHand<R> {
    /// # Errors
    /// `NonFiniteCommand` or `InvalidPeriod`; the robot does not move then.
    fn step(&mut self, camera_twist: &Twist, dt_secs: f64) -> Result<(), PlantError> {
        if !(dt_secs.is_finite() && dt_secs > 0.0) {
            return Err(PlantError::InvalidPeriod { dt_secs });
        }
        if !camera_twist.is_finite() {
            return Err(PlantError::NonFiniteCommand);
        }
        match self.hold {
            TwistHold::CameraFrame => self.w_from_c *= camera_twist.exp(dt_secs),
            TwistHold::BaseFrame => {
                let linear_in_w = self.w_from_c.rotation * camera_twist.linear;
                let turn = Twist::new(Vector3::zeros(), camera_twist.angular).exp(dt_secs);
                self.w_from_c.rotation *= turn.rotation;
                self.w_from_c.translation.vector += linear_in_w * dt_secs;
            }
        }
        self.w_from_c.rotation.renormalize_fast();
        self.time_ns += Timestamp::from_secs(dt_secs).0;
        Ok(())
    }

    fn observe(&mut self) -> Result<Observation, PlantError> {
        let c_from_o = self.w_from_c.inv_mul(&self.w_from_o);
        let mut points = Vec::with_capacity(self.target.len());
        for id in 0..self.target.len() {
            let p = c_from_o * self.target.points_in_object()[id];
            let Some(uv) = self.intrinsics.project(&p) else { continue };
            if !self.intrinsics.contains(&uv) {
                continue;
            }
            let noisy = Point2::new(uv.x + self.noise(), uv.y + self.noise());
            points.push(LedPoint { id: Some(id as u32), uv: noisy });
        }
        if self.unlabeled {
            // Fisher–Yates with the plant's own RNG, then drop the ids.
            for i in (1..points.len()).rev() {
                let j = self.rng.random_range(0..=i);
                points.swap(i, j);
            }
            for p in &mut points {
                p.id = None;
            }
        }
        Ok(Observation { stamp: Timestamp(self.time_ns), points, ground_truth_c_from_o: Some(c_from_o) })
    }

    fn ground_truth(&self) -> GroundTruth {
        GroundTruth { stamp: Timestamp(self.time_ns), w_from_c: self.w_from_c, w_from_o: self.w_from_o }
    }
}
