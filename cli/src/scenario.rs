//! Scenarios: every parameter of a run, built in or read from TOML.

use pbvs_control::{
    NonlinearPbvs, PdBaseline, ServoLoop, SingularityPolicy, StopRule, ThetaUPbvs, VelocityLimits,
};
use pbvs_core::{
    Controller, LedTarget, PinholeIntrinsics, Plant, Pose, PoseEstimator, PoseFilter, Situation,
    nalgebra::Translation3,
};
use pbvs_estimators::{CvKalman, FeatureEkf, LedMatcher, LmPnp, Matched, Passthrough, Posit, TruthEstimator};
use pbvs_plants::{RobotModel, SensorModel, SimulatedEyeInHand, TwistHold};
use rand_chacha::{ChaCha8Rng, rand_core::SeedableRng};
use serde::{Deserialize, Serialize};

/// The servo loop with run-time-chosen parts.
pub type ServoLoopDyn =
    ServoLoop<Box<dyn Plant>, Box<dyn PoseEstimator>, Box<dyn PoseFilter>, Box<dyn Controller>>;

/// A scenario file or value is wrong; `key` is the dotted path of the offending key.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{key}: {message}")]
pub struct ScenarioError {
    /// Dotted key path (`controller.gain`), or `scenario` when no key applies.
    pub key: String,
    /// What is wrong.
    pub message: String,
}

fn bad(key: &str, message: impl Into<String>) -> ScenarioError {
    ScenarioError { key: key.to_owned(), message: message.into() }
}

/// A pose in the paper's notation: metres and degrees, `R = Rz(yaw)·Ry(pitch)·Rx(roll)`.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
#[allow(missing_docs)]
pub struct SituationConfig {
    pub x_m: f64,
    pub y_m: f64,
    pub z_m: f64,
    pub roll_deg: f64,
    pub pitch_deg: f64,
    pub yaw_deg: f64,
}

impl Default for SituationConfig {
    fn default() -> Self {
        Self::from(Situation::new(0.0, 0.0, 0.5, 0.0, 0.0, 0.0))
    }
}

impl From<Situation> for SituationConfig {
    fn from(s: Situation) -> Self {
        Self {
            x_m: s.x_m,
            y_m: s.y_m,
            z_m: s.z_m,
            roll_deg: s.roll_deg,
            pitch_deg: s.pitch_deg,
            yaw_deg: s.yaw_deg,
        }
    }
}

impl SituationConfig {
    /// As a core [`Situation`].
    #[must_use]
    pub fn situation(&self) -> Situation {
        Situation::new(self.x_m, self.y_m, self.z_m, self.roll_deg, self.pitch_deg, self.yaw_deg)
    }
}

/// `[camera]`: pinhole intrinsics.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraConfig {
    /// Focal length (px). Default: 800.
    pub focal_px: f64,
    /// Image width (px). Default: 768.
    pub width: u32,
    /// Image height (px). Default: 576.
    pub height: u32,
    /// Principal point u (px). Default: the image centre.
    pub cx: Option<f64>,
    /// Principal point v (px). Default: the image centre.
    pub cy: Option<f64>,
}

impl Default for CameraConfig {
    fn default() -> Self {
        Self { focal_px: 800.0, width: 768, height: 576, cx: None, cy: None }
    }
}

/// `[target]`: the LED tetrahedron.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct TargetConfig {
    /// Edge of the regular tetrahedron (m). Default: 0.10.
    pub edge_m: f64,
}

impl Default for TargetConfig {
    fn default() -> Self {
        Self { edge_m: 0.10 }
    }
}

/// How the robot holds a twist over one period.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Deserialize, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum TwistHoldConfig {
    /// Held in the moving camera frame, exact SE(3) exponential.
    #[default]
    CameraFrame,
    /// Linear velocity held in the base frame.
    BaseFrame,
}

/// `[robot]`: the velocity-controlled Cartesian robot and its imperfections (all off by
/// default).
#[derive(Clone, Copy, Debug, PartialEq, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobotConfig {
    /// `camera-frame` or `base-frame`. Default: `camera-frame`.
    pub twist_hold: TwistHoldConfig,
    /// Hand-eye calibration error, translation of `c_from_c′` (mm). Default: 0.
    pub hand_eye_translation_mm: [f64; 3],
    /// Hand-eye calibration error, rotation of `c_from_c′` as roll, pitch, yaw (°). Default: 0.
    pub hand_eye_rotation_deg: [f64; 3],
    /// The robot's own linear speed limit (m/s), common factor. Default: none.
    pub max_linear_m_per_s: Option<f64>,
    /// The robot's own angular speed limit (°/s), common factor. Default: none.
    pub max_angular_deg_per_s: Option<f64>,
    /// First-order actuator lag, time constant (ms). Default: 0.
    pub actuator_lag_ms: f64,
}

/// `[sensor]`: the camera and LED detector, ideal by default.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorConfig {
    /// Gaussian pixel noise, standard deviation per coordinate (px). Default: 0.
    pub noise_px: f64,
    /// RNG seed (ChaCha8). Default: 0.
    pub seed: u64,
    /// Identical LEDs (the paper's): points come without ids, in random order, and a matcher
    /// labels them, seeded with the initial situation as its prior. Default: false.
    pub unlabeled: bool,
    /// Centroids rounded to multiples of this (px). Default: 0 (off).
    pub quantisation_px: f64,
    /// End of exposure to control instant (ms). Default: 0. The paper: 40.
    pub latency_ms: f64,
    /// Extra delay, uniform in `[0, jitter_ms]` per image (ms). Default: 0.
    pub jitter_ms: f64,
    /// Exposure time (ms): the LED image is the barycentre of its path. Default: 0.
    pub exposure_ms: f64,
    /// κ: centroid noise `√(σ₀² + (κ b)²)` for a smear of `b` px. Default: 0.
    pub smear_noise_per_px: f64,
    /// Interlaced fields, mixed per LED with a random weight. Default: false.
    pub interlaced: bool,
    /// Time between the fields (ms). Default: 20.
    pub field_offset_ms: f64,
    /// Fraction of the smear lost at each end, at most (0–0.5). Default: 0.
    pub threshold_clip: f64,
    /// True LED positions = model + N(0, σ²) per coordinate (mm). Default: 0.
    pub led_model_error_mm: f64,
    /// True focal lengths = model × (1 + this). Default: 0.
    pub focal_error: f64,
    /// True principal point = model + this (px). Default: [0, 0].
    pub principal_point_error_px: [f64; 2],
}

impl Default for SensorConfig {
    fn default() -> Self {
        Self {
            noise_px: 0.0,
            seed: 0,
            unlabeled: false,
            quantisation_px: 0.0,
            latency_ms: 0.0,
            jitter_ms: 0.0,
            exposure_ms: 0.0,
            smear_noise_per_px: 0.0,
            interlaced: false,
            field_offset_ms: 20.0,
            threshold_clip: 0.0,
            led_model_error_mm: 0.0,
            focal_error: 0.0,
            principal_point_error_px: [0.0, 0.0],
        }
    }
}

impl SensorConfig {
    /// The plant's sensor model (SI units).
    #[must_use]
    pub fn model(&self) -> SensorModel {
        SensorModel {
            noise_std_px: self.noise_px,
            quantisation_px: self.quantisation_px,
            latency_s: self.latency_ms * 1e-3,
            jitter_s: self.jitter_ms * 1e-3,
            exposure_s: self.exposure_ms * 1e-3,
            smear_noise_per_px: self.smear_noise_per_px,
            interlaced: self.interlaced,
            field_offset_s: self.field_offset_ms * 1e-3,
            threshold_clip: self.threshold_clip,
            led_model_error_m: self.led_model_error_mm * 1e-3,
            focal_scale_error: self.focal_error,
            principal_point_error_px: (self.principal_point_error_px[0], self.principal_point_error_px[1]),
        }
    }
}

impl RobotConfig {
    /// The plant's robot model (SI units).
    #[must_use]
    pub fn model(&self) -> RobotModel {
        let [x, y, z] = self.hand_eye_translation_mm.map(|v| v * 1e-3);
        let [r, p, w] = self.hand_eye_rotation_deg.map(f64::to_radians);
        RobotModel {
            hand_eye_error: Pose::from_parts(
                Translation3::new(x, y, z),
                pbvs_core::rotation_from_rpy(r, p, w),
            ),
            limits: match (self.max_linear_m_per_s, self.max_angular_deg_per_s) {
                (None, None) => None,
                (v, w) => Some((v.unwrap_or(f64::INFINITY), w.map_or(f64::INFINITY, f64::to_radians))),
            },
            actuator_lag_s: self.actuator_lag_ms * 1e-3,
        }
    }
}

/// Which estimator a scenario uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Deserialize, Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum EstimatorKind {
    /// DeMenthon & Davis' POSIT.
    #[default]
    Posit,
    /// Levenberg–Marquardt PnP (POSIT start).
    Lm,
    /// The 12-state feature EKF.
    Ekf,
    /// The plant's ground truth (ideal 3D sensor).
    Truth,
}

/// `[estimator]`.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct EstimatorConfig {
    /// `posit`, `lm`, `ekf` or `truth`. Default: `posit`.
    pub kind: EstimatorKind,
    /// POSIT iteration cap. Default: 100.
    pub max_iterations: u32,
    /// POSIT tolerance on `max |Δε|`. Default: 1e-12.
    pub tolerance: f64,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        Self { kind: EstimatorKind::Posit, max_iterations: 100, tolerance: 1e-12 }
    }
}

/// Which pose filter a scenario uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Deserialize, Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum FilterKind {
    /// No filter (passthrough).
    #[default]
    None,
    /// Constant-velocity Kalman filter on SE(3).
    CvKalman,
}

/// `[filter]`.
#[derive(Clone, Copy, Debug, PartialEq, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct FilterConfig {
    /// `none` or `cv-kalman`. Default: `none`.
    pub kind: FilterKind,
}

/// Which controller a scenario uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Deserialize, Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum ControllerKind {
    /// The seed paper's `U = −B⁻¹KX`.
    #[default]
    Nonlinear,
    /// Classic PBVS, `ω = −λθu`.
    ThetaU,
    /// Wilson-style Cartesian PD.
    Pd,
}

/// What the non-linear law does at large rotations.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Deserialize, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum SingularityConfig {
    /// Switch to the θu law beyond `singularity_angle_deg`.
    #[default]
    Switch,
    /// Refuse (stop the run with an error) beyond `singularity_angle_deg`.
    Refuse,
}

/// `[controller]`.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerConfig {
    /// `nonlinear`, `theta-u` or `pd`. Default: `nonlinear`.
    pub kind: ControllerKind,
    /// K (nonlinear), λ (theta-u) or K_p (pd), 1/s. Default: 0.5.
    pub gain: f64,
    /// K_d of the PD (dimensionless). Default: 0.1.
    pub kd: f64,
    /// Speed limit, m/s. Default: 1.0.
    pub max_linear_m_per_s: f64,
    /// Angular speed limit, °/s. Default: 90.
    pub max_angular_deg_per_s: f64,
    /// `switch` or `refuse`. Default: `switch`.
    pub singularity: SingularityConfig,
    /// Angle of the singularity policy, degrees in (0, 90). Default: 80.
    pub singularity_angle_deg: f64,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            kind: ControllerKind::Nonlinear,
            gain: 0.5,
            kd: 0.1,
            max_linear_m_per_s: 1.0,
            max_angular_deg_per_s: 90.0,
            singularity: SingularityConfig::Switch,
            singularity_angle_deg: 80.0,
        }
    }
}

/// `[stop]`.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct StopConfig {
    /// Stop early once the estimated `‖x‖` is below this (m). Default: none.
    pub translation_m: Option<f64>,
    /// Stop early once the estimated θ is below this (°). Default: none.
    pub rotation_deg: Option<f64>,
    /// Failed frames in a row before the run is aborted. Default: 10.
    pub max_consecutive_failures: usize,
}

impl Default for StopConfig {
    fn default() -> Self {
        Self { translation_m: None, rotation_deg: None, max_consecutive_failures: 10 }
    }
}

/// The paper's reported initial state for a built-in experiment.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PaperRow {
    /// x(0) (m).
    pub x0: [f64; 3],
    /// y(0).
    pub y0: [f64; 3],
}

/// Every parameter of a run. Missing TOML keys take experiment 1's values.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct Scenario {
    /// A label for reports.
    pub name: String,
    /// Object pose in the camera at the start (`c_from_o`).
    pub initial: SituationConfig,
    /// Desired object pose in the camera (`cd_from_o`, the paper's `M_o`).
    pub desired: SituationConfig,
    /// Sampling period (s). Default: 0.08.
    pub dt_secs: f64,
    /// Iteration cap. Default: 400 (enough for 1e-6 m from experiment 1's 0.755 m).
    pub iterations: usize,
    /// Robot.
    pub robot: RobotConfig,
    /// Camera.
    pub camera: CameraConfig,
    /// LED target.
    pub target: TargetConfig,
    /// Sensor noise.
    pub sensor: SensorConfig,
    /// Estimator.
    pub estimator: EstimatorConfig,
    /// Pose filter.
    pub filter: FilterConfig,
    /// Controller.
    pub controller: ControllerConfig,
    /// Stop rule.
    pub stop: StopConfig,
}

impl Default for Scenario {
    fn default() -> Self {
        Self::experiment(1).expect("experiment 1 exists")
    }
}

const NEAR: Situation = Situation::new(0.0, 0.0, 0.5, 0.0, 0.0, 0.0);
const FAR: Situation = Situation::new(0.0, 0.0, 1.2, 15.0, -15.0, -30.0);

impl Scenario {
    /// The paper's experiment 1 (`(0,0,0.5,0,0,0) → (0,0,1.2,15,−15,−30)`) or 2 (the reverse), with
    /// POSIT, the non-linear law, K = 0.5, T = 80 ms, no noise, 400 iterations.
    #[must_use]
    pub fn experiment(n: u8) -> Option<Self> {
        let (initial, desired) = match n {
            1 => (NEAR, FAR),
            2 => (FAR, NEAR),
            _ => return None,
        };
        Some(Self {
            name: format!("experiment {n}"),
            initial: initial.into(),
            desired: desired.into(),
            dt_secs: 0.08,
            iterations: 400,
            robot: RobotConfig::default(),
            camera: CameraConfig::default(),
            target: TargetConfig::default(),
            sensor: SensorConfig::default(),
            estimator: EstimatorConfig::default(),
            filter: FilterConfig::default(),
            controller: ControllerConfig::default(),
            stop: StopConfig::default(),
        })
    }

    /// The paper's table row when this scenario is one of its experiments (same situations).
    #[must_use]
    pub fn paper_row(&self) -> Option<PaperRow> {
        let (i, d) = (self.initial.situation(), self.desired.situation());
        if i == NEAR && d == FAR {
            Some(PaperRow { x0: [0.173, 0.049, 0.733], y0: [-0.175, 0.303, 0.454] })
        } else if i == FAR && d == NEAR {
            Some(PaperRow { x0: [-0.313, -0.305, -0.619], y0: [0.178, -0.306, -0.453] })
        } else {
            None
        }
    }

    /// The scenario as TOML (every key written), as stored in a recorded log's metadata.
    #[must_use]
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }

    /// Parses and validates a TOML scenario.
    ///
    /// # Errors
    /// A [`ScenarioError`] naming the key: unknown key, wrong type, or a value out of range.
    pub fn from_toml(text: &str) -> Result<Self, ScenarioError> {
        let scenario: Self = toml::from_str(text).map_err(|e| toml_error(text, &e))?;
        scenario.validate()?;
        Ok(scenario)
    }

    /// Checks every value's range.
    ///
    /// # Errors
    /// The first [`ScenarioError`] found.
    pub fn validate(&self) -> Result<(), ScenarioError> {
        let positive = |key: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(bad(key, format!("must be a positive number, got {v}")))
            }
        };
        let non_negative = |key: &str, v: f64| {
            if v.is_finite() && v >= 0.0 { Ok(()) } else { Err(bad(key, format!("must be ≥ 0, got {v}"))) }
        };
        for (key, s) in [("initial", &self.initial), ("desired", &self.desired)] {
            if !s.situation().is_finite() {
                return Err(bad(key, "every component must be finite"));
            }
            if s.z_m <= 0.0 {
                return Err(bad(
                    &format!("{key}.z_m"),
                    format!("the target must be in front of the camera (z > 0), got {}", s.z_m),
                ));
            }
        }
        positive("dt_secs", self.dt_secs)?;
        if self.iterations == 0 || self.iterations > 10_000_000 {
            return Err(bad("iterations", format!("must be in 1..=10000000, got {}", self.iterations)));
        }
        positive("camera.focal_px", self.camera.focal_px)?;
        if self.camera.width == 0 || self.camera.height == 0 {
            return Err(bad("camera.width", "width and height must be positive"));
        }
        for (key, v) in [("camera.cx", self.camera.cx), ("camera.cy", self.camera.cy)] {
            if v.is_some_and(|v| !v.is_finite()) {
                return Err(bad(key, "must be finite"));
            }
        }
        positive("target.edge_m", self.target.edge_m)?;
        non_negative("sensor.noise_px", self.sensor.noise_px)?;
        if let Some(field) = self.sensor.model().invalid_field() {
            let key = match field {
                "quantisation_px" => "sensor.quantisation_px",
                "latency_s" => "sensor.latency_ms",
                "jitter_s" => "sensor.jitter_ms",
                "exposure_s" => "sensor.exposure_ms",
                "smear_noise_per_px" => "sensor.smear_noise_per_px",
                "field_offset_s" => "sensor.field_offset_ms",
                "threshold_clip" => "sensor.threshold_clip",
                "led_model_error_m" => "sensor.led_model_error_mm",
                "focal_scale_error" => "sensor.focal_error",
                "principal_point_error_px" => "sensor.principal_point_error_px",
                _ => "sensor",
            };
            return Err(bad(
                key,
                "out of its domain (times, noises and errors are finite and ≥ 0; threshold_clip ≤ 0.5; focal_error > −0.5)",
            ));
        }
        for (key, v) in [
            ("robot.max_linear_m_per_s", self.robot.max_linear_m_per_s),
            ("robot.max_angular_deg_per_s", self.robot.max_angular_deg_per_s),
        ] {
            if let Some(v) = v {
                positive(key, v)?;
            }
        }
        non_negative("robot.actuator_lag_ms", self.robot.actuator_lag_ms)?;
        if self.robot.model().invalid_field().is_some() {
            return Err(bad("robot.hand_eye_translation_mm", "hand-eye error components must be finite"));
        }
        if self.estimator.max_iterations == 0 {
            return Err(bad("estimator.max_iterations", "must be ≥ 1"));
        }
        positive("estimator.tolerance", self.estimator.tolerance)?;
        positive("controller.gain", self.controller.gain)?;
        non_negative("controller.kd", self.controller.kd)?;
        positive("controller.max_linear_m_per_s", self.controller.max_linear_m_per_s)?;
        positive("controller.max_angular_deg_per_s", self.controller.max_angular_deg_per_s)?;
        let a = self.controller.singularity_angle_deg;
        if !(a.is_finite() && a > 0.0 && a < 90.0) {
            return Err(bad("controller.singularity_angle_deg", format!("must be in (0, 90), got {a}")));
        }
        if let Some(t) = self.stop.translation_m {
            positive("stop.translation_m", t)?;
        }
        if let Some(r) = self.stop.rotation_deg {
            positive("stop.rotation_deg", r)?;
        }
        if self.stop.max_consecutive_failures == 0 {
            return Err(bad("stop.max_consecutive_failures", "must be ≥ 1"));
        }
        Ok(())
    }

    /// The camera model.
    #[must_use]
    pub fn intrinsics(&self) -> PinholeIntrinsics {
        let mut k = PinholeIntrinsics::centred(self.camera.focal_px, self.camera.width, self.camera.height);
        k.cx = self.camera.cx.unwrap_or(k.cx);
        k.cy = self.camera.cy.unwrap_or(k.cy);
        k
    }

    /// The stop rule.
    #[must_use]
    pub fn stop_rule(&self) -> StopRule {
        StopRule::iterations(self.iterations)
            .until_converged(self.stop.translation_m, self.stop.rotation_deg.map(f64::to_radians))
    }

    /// Builds the loop (call [`Scenario::validate`] first for values from outside).
    #[must_use]
    pub fn build(&self) -> ServoLoopDyn {
        let intrinsics = self.intrinsics();
        let target = LedTarget::tetrahedron(self.target.edge_m);
        let plant = SimulatedEyeInHand::new(
            intrinsics,
            target.clone(),
            self.initial.situation().to_pose(),
            ChaCha8Rng::seed_from_u64(self.sensor.seed),
        )
        .sensor(self.sensor.model())
        .robot(self.robot.model())
        .unlabeled(self.sensor.unlabeled)
        .twist_hold(match self.robot.twist_hold {
            TwistHoldConfig::CameraFrame => TwistHold::CameraFrame,
            TwistHoldConfig::BaseFrame => TwistHold::BaseFrame,
        });
        // The pixel noise the estimators assume (covariances, EKF): the sensor's, or 0.5 px for an
        // ideal sensor (a zero variance would make the filters trust every pixel infinitely).
        let pixel_sigma = if self.sensor.noise_px > 0.0 { self.sensor.noise_px } else { 0.5 };
        let estimator: Box<dyn PoseEstimator> = match self.estimator.kind {
            EstimatorKind::Posit => Box::new(
                Posit::new(intrinsics, target)
                    .max_iterations(self.estimator.max_iterations)
                    .tolerance(self.estimator.tolerance),
            ),
            EstimatorKind::Lm => {
                Box::new(LmPnp::new(intrinsics, target).pixel_noise_std_px(Some(pixel_sigma)))
            }
            EstimatorKind::Ekf => Box::new(FeatureEkf::new(intrinsics, target).pixel_std_px(pixel_sigma)),
            EstimatorKind::Truth => Box::new(TruthEstimator),
        };
        let estimator: Box<dyn PoseEstimator> =
            if self.sensor.unlabeled && self.estimator.kind != EstimatorKind::Truth {
                let matcher = LedMatcher::new(intrinsics, LedTarget::tetrahedron(self.target.edge_m))
                    .with_prior(self.initial.situation().to_pose());
                Box::new(Matched::new(matcher, estimator))
            } else {
                estimator
            };
        let filter: Box<dyn PoseFilter> = match self.filter.kind {
            FilterKind::None => Box::new(Passthrough::default()),
            FilterKind::CvKalman => Box::new(CvKalman::new()),
        };
        let c = &self.controller;
        let cd_from_o = self.desired.situation().to_pose();
        let limits = VelocityLimits {
            max_linear_m_per_s: c.max_linear_m_per_s,
            max_angular_rad_per_s: c.max_angular_deg_per_s.to_radians(),
        };
        let angle = c.singularity_angle_deg.to_radians();
        let controller: Box<dyn Controller> = match c.kind {
            ControllerKind::Nonlinear => {
                Box::new(NonlinearPbvs::new(cd_from_o).gain(c.gain).limits(limits).singularity_policy(
                    match c.singularity {
                        SingularityConfig::Switch => SingularityPolicy::SwitchToThetaU { switch_rad: angle },
                        SingularityConfig::Refuse => SingularityPolicy::Refuse { limit_rad: angle },
                    },
                ))
            }
            ControllerKind::ThetaU => Box::new(ThetaUPbvs::new(cd_from_o).gain(c.gain).limits(limits)),
            ControllerKind::Pd => Box::new(PdBaseline::new(cd_from_o).kp(c.gain).kd(c.kd).limits(limits)),
        };
        ServoLoop::new(Box::new(plant) as Box<dyn Plant>, estimator, filter, controller)
            .dt_secs(self.dt_secs)
            .max_consecutive_failures(self.stop.max_consecutive_failures)
    }
}

/// Turns a TOML error into a one-line error naming the dotted key at its span.
fn toml_error(text: &str, error: &toml::de::Error) -> ScenarioError {
    let message = error.message().replace('\n', " ");
    let Some(span) = error.span() else { return bad("scenario", message) };
    let before = &text[..span.start.min(text.len())];
    let line_no = before.matches('\n').count() + 1;
    let line = text.lines().nth(line_no - 1).unwrap_or("");
    let table = before
        .lines()
        .rev()
        .map(str::trim)
        .find(|l| l.starts_with('[') && l.ends_with(']'))
        .map(|l| l.trim_matches(|c| c == '[' || c == ']').trim().to_owned());
    let key = line.split('=').next().map(str::trim).filter(|k| !k.is_empty() && !k.starts_with('['));
    let path = match (table, key) {
        (Some(t), Some(k)) => format!("{t}.{k}"),
        (None, Some(k)) => k.to_owned(),
        (Some(t), None) => t,
        (None, None) => "scenario".to_owned(),
    };
    bad(&path, format!("{message} (line {line_no})"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_and_bad_keys_are_named() {
        let e = Scenario::from_toml("[controller]\ngian = 0.5\n").unwrap_err();
        assert_eq!(e.key, "controller.gian");
        assert!(e.message.contains("unknown field"), "{e}");
        let e = Scenario::from_toml("dt_secs = 0.08\n[controller]\ngain = \"fast\"\n").unwrap_err();
        assert_eq!(e.key, "controller.gain", "{e}");
        let e = Scenario::from_toml("[controller]\ngain = -1.0\n").unwrap_err();
        assert_eq!(e.key, "controller.gain");
        let e = Scenario::from_toml("[estimator]\nkind = \"magic\"\n").unwrap_err();
        assert_eq!(e.key, "estimator.kind", "{e}");
        let e = Scenario::from_toml("[initial]\nz_m = -0.5\n").unwrap_err();
        assert_eq!(e.key, "initial.z_m");
    }

    #[test]
    fn partial_files_take_experiment_one_defaults() {
        let s = Scenario::from_toml("iterations = 50\n[sensor]\nnoise_px = 0.3\n").unwrap();
        assert_eq!(s.iterations, 50);
        assert_eq!(s.initial, Scenario::experiment(1).unwrap().initial);
        assert!(s.paper_row().is_some());
    }
}
