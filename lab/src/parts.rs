//! The one factory: a kind plus its configuration becomes a part. `pbvs run`, `evaluate`,
//! dataset generation and both experiments build every estimator, matcher, filter, controller
//! and simulated plant here, so a part is the same wherever it is used.

use pbvs_control::{NonlinearPbvs, PdBaseline, ServoLoop, SingularityPolicy, ThetaUPbvs, VelocityLimits};
use pbvs_core::{Controller, LedTarget, PinholeIntrinsics, Plant, Pose, PoseEstimator, PoseFilter};
use pbvs_estimators::{CvKalman, FeatureEkf, LedMatcher, LmPnp, Matched, Passthrough, Posit, TruthEstimator};
use pbvs_plants::SimulatedEyeInHand;
use rand_chacha::{ChaCha8Rng, rand_core::SeedableRng};

use crate::kinds::{ControllerKind, EstimatorKind, FilterKind};
use crate::scenario::{
    ControllerConfig, EstimatorConfig, FilterConfig, Scenario, ScenarioError, SensorKind, ServoLoopDyn,
    SingularityConfig, model_error,
};

/// Whether the sensor tells the LEDs apart.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Labels {
    /// Every point carries its LED id.
    Labeled,
    /// Identical LEDs: a [`LedMatcher`] labels the points, starting from `prior` (ᶜTₒ of the
    /// first frame) when there is one.
    Unlabeled {
        /// The first frame's approximate pose.
        prior: Option<Pose>,
    },
}

/// What an estimator needs to know about the camera and the target.
#[derive(Clone, Debug, PartialEq)]
pub struct Sensing {
    /// The camera model.
    pub intrinsics: PinholeIntrinsics,
    /// The LED model.
    pub target: LedTarget,
    /// The pixel noise σ (px) the estimator assumes: LM's covariance, the EKF's measurement
    /// noise. Use [`crate::assumed_pixel_noise`] on a sensor's σ.
    pub pixel_noise_px: f64,
    /// Labeled or identical LEDs.
    pub labels: Labels,
}

/// The estimator of `config` for this sensing: POSIT with the configured iteration cap and
/// tolerance, LM with the known σ, the EKF with σ as its measurement noise, or the truth; with a
/// matcher in front of it for identical LEDs (except the truth, which reads no points).
#[must_use]
pub fn estimator(config: &EstimatorConfig, sensing: &Sensing) -> Box<dyn PoseEstimator> {
    let (k, target, sigma) = (sensing.intrinsics, sensing.target.clone(), sensing.pixel_noise_px);
    let inner: Box<dyn PoseEstimator> = match config.kind {
        EstimatorKind::Posit => {
            Box::new(Posit::new(k, target).max_iterations(config.max_iterations).tolerance(config.tolerance))
        }
        EstimatorKind::Lm => Box::new(LmPnp::new(k, target).pixel_noise_std_px(Some(sigma))),
        EstimatorKind::Ekf => Box::new(FeatureEkf::new(k, target).pixel_std_px(sigma)),
        EstimatorKind::Iekf => Box::new(FeatureEkf::iekf(k, target).pixel_std_px(sigma)),
        EstimatorKind::Ukf => Box::new(FeatureEkf::ukf(k, target).pixel_std_px(sigma)),
        EstimatorKind::Truth => return Box::new(TruthEstimator),
    };
    match sensing.labels {
        Labels::Labeled => inner,
        Labels::Unlabeled { prior } => {
            // The mirror-pose report costs 12 LM runs a frame and nothing here reads it.
            let mut matcher = LedMatcher::new(k, sensing.target.clone()).report_mirror(false);
            matcher.set_prior(prior);
            Box::new(Matched::new(matcher, inner))
        }
    }
}

/// The pose filter of `config`.
#[must_use]
pub fn filter(config: &FilterConfig) -> Box<dyn PoseFilter> {
    match config.kind {
        FilterKind::None => Box::new(Passthrough::default()),
        FilterKind::CvKalman => Box::new(CvKalman::new()),
    }
}

/// The controller of `config` for the desired pose `cd_from_o`.
#[must_use]
pub fn controller(config: &ControllerConfig, cd_from_o: &Pose) -> Box<dyn Controller> {
    let c = config;
    let limits = VelocityLimits {
        max_linear_m_per_s: c.max_linear_m_per_s,
        max_angular_rad_per_s: c.max_angular_deg_per_s.to_radians(),
    };
    let angle = c.singularity_angle_deg.to_radians();
    match c.kind {
        ControllerKind::Nonlinear => {
            Box::new(NonlinearPbvs::new(*cd_from_o).gain(c.gain).limits(limits).singularity_policy(
                match c.singularity {
                    SingularityConfig::Switch => SingularityPolicy::SwitchToThetaU { switch_rad: angle },
                    SingularityConfig::Refuse => SingularityPolicy::Refuse { limit_rad: angle },
                },
            ))
        }
        ControllerKind::ThetaU => Box::new(ThetaUPbvs::new(*cd_from_o).gain(c.gain).limits(limits)),
        ControllerKind::Pd => Box::new(PdBaseline::new(*cd_from_o).kp(c.gain).kd(c.kd).limits(limits)),
    }
}

/// The simulated plant with the image sensor of `[image]` ([`crate::imaging::ImagingPlant`]):
/// the plain plant, its motion history long enough for the image's exposure and interlace.
///
/// # Errors
/// A sensor, robot, renderer or detector parameter out of its domain, named by its key.
pub fn image_plant(scenario: &Scenario) -> Result<crate::imaging::ImagingPlant, ScenarioError> {
    let mut points = scenario.clone();
    let exposure = &scenario.image.render.exposure;
    // The plant keeps its motion history for the sensor's look-back: latency + exposure (+ the
    // second field's offset), which the exposure setting provides.
    points.sensor.exposure_ms =
        (exposure.duration_s + exposure.interlace_offset_s.unwrap_or(0.0).abs()) * 1e3;
    let inner = plant(&points)?;
    crate::imaging::ImagingPlant::new(inner, &scenario.image, scenario.sensor.seed)
        .map_err(|e| crate::scenario::bad("image", e))
}

/// The simulated camera and robot of a scenario: its camera, target, sensor and robot models,
/// seeded from `sensor.seed`.
///
/// # Errors
/// A sensor or robot parameter out of its domain, with its key.
pub fn plant(scenario: &Scenario) -> Result<SimulatedEyeInHand<ChaCha8Rng>, ScenarioError> {
    let plant = SimulatedEyeInHand::new(
        scenario.intrinsics(),
        scenario.target_model(),
        scenario.initial.to_pose(),
        ChaCha8Rng::seed_from_u64(scenario.sensor.seed),
    )
    .sensor(scenario.sensor.model())
    .map_err(model_error)?
    .robot(scenario.robot.model())
    .map_err(model_error)?
    .unlabeled(scenario.sensor.unlabeled)
    .twist_hold(scenario.robot.twist_hold);
    Ok(plant)
}

/// The loop assembly: a scenario's parts, built here, around its plant.
impl Scenario {
    /// Validates the scenario and builds its loop through the factory (this module).
    ///
    /// # Errors
    /// The first [`ScenarioError`] of [`Scenario::validate`].
    pub fn build(&self) -> Result<ServoLoopDyn, ScenarioError> {
        self.validate()?;
        if self.sensor.model == SensorKind::Image {
            let plant = image_plant(self)?;
            return Ok(self.build_with_plant(Box::new(plant)));
        }
        let plant = plant(self)?;
        Ok(self.build_with_plant(Box::new(plant)))
    }

    /// The loop of this scenario around another plant (a wrapper of the simulated one, or a
    /// real robot). The scenario should be valid ([`Scenario::validate`]).
    #[must_use]
    pub fn build_with_plant(&self, plant: Box<dyn Plant>) -> ServoLoopDyn {
        let c = &self.calibration;
        let plant: Box<dyn Plant> = if c.wraps_the_plant() {
            Box::new(
                pbvs_plants::Calibrated::new(plant, &c.hand_eye(), c.stamp_offset_ms * 1e-3)
                    .undistorting(self.loop_intrinsics(), c.radial_distortion),
            )
        } else {
            plant
        };
        let estimator = estimator(
            &self.estimator,
            &Sensing {
                intrinsics: self.loop_intrinsics(),
                target: self.loop_target(),
                pixel_noise_px: self.assumed_pixel_noise_px(),
                labels: if self.points_are_unlabeled() {
                    Labels::Unlabeled { prior: Some(self.initial.to_pose()) }
                } else {
                    Labels::Labeled
                },
            },
        );
        let controller: Box<dyn Controller> = if self.controller.calibration_motion {
            let goals = self.calibration_goals();
            let per_leg = (self.iterations / goals.len()).max(1);
            let legs = goals.iter().map(|g| controller(&self.controller, &g.to_pose())).collect();
            Box::new(pbvs_control::Waypoints::new(legs, per_leg))
        } else {
            controller(&self.controller, &self.desired.to_pose())
        };
        ServoLoop::new(plant, estimator, filter(&self.filter), controller)
            .dt_secs(self.dt_secs)
            .max_consecutive_failures(self.stop.max_consecutive_failures)
            .latency(self.latency.loop_latency())
    }
}
