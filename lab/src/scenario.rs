//! Scenarios: every parameter of a run, built in or read from TOML.
//!
//! Values are checked against the range where the models hold, not only for being numbers: the
//! target must be in view at the start and at the goal, the gain must keep the sampled loop
//! stable (`0 < K·T < 2`), iteration settings are bounded. Each error names its key.

use pbvs_control::{ServoLoop, StopRule};
use pbvs_core::{
    Controller, LedTarget, PinholeIntrinsics, Plant, Pose, PoseEstimator, PoseFilter, Situation,
    nalgebra::{Point3, Translation3},
};
use pbvs_plants::{ModelError, RobotField, RobotModel, SensorField, SensorModel, TwistHold};
use serde::{Deserialize, Deserializer, Serialize, de::DeserializeOwned};

use crate::kinds::{ControllerKind, EstimatorKind, FilterKind};

/// The servo loop with run-time-chosen parts.
pub type ServoLoopDyn =
    ServoLoop<Box<dyn Plant>, Box<dyn PoseEstimator>, Box<dyn PoseFilter>, Box<dyn Controller>>;

/// The pixel noise the filters assume for an ideal sensor (px): a zero variance would make them
/// trust every pixel infinitely.
pub const IDEAL_SENSOR_ASSUMED_NOISE_PX: f64 = 0.5;

/// The σ (px) the estimators and filters are given for a sensor of noise `sigma_px`: itself, or
/// [`IDEAL_SENSOR_ASSUMED_NOISE_PX`] when it is 0 (or not a positive number).
#[must_use]
pub fn assumed_pixel_noise(sigma_px: f64) -> f64 {
    if sigma_px > 0.0 && sigma_px.is_finite() { sigma_px } else { IDEAL_SENSOR_ASSUMED_NOISE_PX }
}

/// A scenario file or value is wrong; `key` is the dotted path of the offending key.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{key}: {message}")]
pub struct ScenarioError {
    /// Dotted key path (`controller.gain`), or `scenario` when no key applies.
    pub key: String,
    /// What is wrong.
    pub message: String,
}

pub(crate) fn bad(key: &str, message: impl Into<String>) -> ScenarioError {
    ScenarioError { key: key.to_owned(), message: message.into() }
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

/// Deserialises exactly `N` numbers: TOML's fixed-size arrays otherwise accept and drop extra
/// elements.
fn exactly<'de, D: Deserializer<'de>, const N: usize>(d: D) -> Result<[f64; N], D::Error> {
    let v = Vec::<f64>::deserialize(d)?;
    let n = v.len();
    v.try_into().map_err(|_| serde::de::Error::custom(format!("expected {N} numbers, got {n}")))
}

/// `[robot]`: the velocity-controlled Cartesian robot and its imperfections (all off by
/// default).
#[derive(Clone, Copy, Debug, PartialEq, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobotConfig {
    /// `camera-frame` or `base-frame`. Default: `camera-frame`.
    pub twist_hold: TwistHold,
    /// Hand-eye calibration error, translation of `c_from_c′` (mm). Default: 0.
    #[serde(deserialize_with = "exactly::<_, 3>")]
    pub hand_eye_translation_mm: [f64; 3],
    /// Hand-eye calibration error, rotation of `c_from_c′` as roll, pitch, yaw (°). Default: 0.
    #[serde(deserialize_with = "exactly::<_, 3>")]
    pub hand_eye_rotation_deg: [f64; 3],
    /// The robot's own linear speed limit (m/s), common factor. Default: none.
    pub max_linear_m_per_s: Option<f64>,
    /// The robot's own angular speed limit (°/s), common factor. Default: none.
    pub max_angular_deg_per_s: Option<f64>,
    /// First-order actuator lag, time constant (ms). Default: 0.
    pub actuator_lag_ms: f64,
}

/// What the simulated camera delivers.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SensorKind {
    /// LED image points from the projection, with the point-level noise model of `[sensor]`.
    #[default]
    Points,
    /// Images rendered from physics (`[image]`), in which a detector finds the LEDs.
    Image,
}

impl SensorKind {
    /// `points` or `image`.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Points => "points",
            Self::Image => "image",
        }
    }
}

/// `[sensor]`: the camera and LED detector, ideal by default.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorConfig {
    /// `points` (the projection plus the noise model below) or `image` (rendered images and a
    /// detector, set in `[image]`; the point-noise keys below must then stay unset and the
    /// points come without ids). Default: `points`.
    pub model: SensorKind,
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
    #[serde(deserialize_with = "exactly::<_, 2>")]
    pub principal_point_error_px: [f64; 2],
    /// The camera stamps each image this long after its exposure, unknown to the loop (ms).
    /// Default: 0.
    pub stamp_delay_ms: f64,
    /// The true lens's radial distortion `[k1, k2]`, which the camera model lacks (each in
    /// [−1, 1]). Default: [0, 0].
    #[serde(deserialize_with = "exactly::<_, 2>")]
    pub radial_distortion: [f64; 2],
}

impl Default for SensorConfig {
    fn default() -> Self {
        Self {
            model: SensorKind::Points,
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
            stamp_delay_ms: 0.0,
            radial_distortion: [0.0, 0.0],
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
            stamp_delay_s: self.stamp_delay_ms * 1e-3,
            radial_distortion: self.radial_distortion,
        }
    }

    /// The scenario key of a sensor-model field.
    #[must_use]
    pub fn key(field: SensorField) -> &'static str {
        match field {
            SensorField::NoiseStdPx => "sensor.noise_px",
            SensorField::QuantisationPx => "sensor.quantisation_px",
            SensorField::LatencyS => "sensor.latency_ms",
            SensorField::JitterS => "sensor.jitter_ms",
            SensorField::ExposureS => "sensor.exposure_ms",
            SensorField::SmearNoisePerPx => "sensor.smear_noise_per_px",
            SensorField::FieldOffsetS => "sensor.field_offset_ms",
            SensorField::ThresholdClip => "sensor.threshold_clip",
            SensorField::LedModelErrorM => "sensor.led_model_error_mm",
            SensorField::FocalScaleError => "sensor.focal_error",
            SensorField::PrincipalPointErrorPx => "sensor.principal_point_error_px",
            SensorField::StampDelayS => "sensor.stamp_delay_ms",
            SensorField::RadialDistortion => "sensor.radial_distortion",
        }
    }
}

impl RobotConfig {
    /// The plant's robot model (SI units).
    #[must_use]
    pub fn model(&self) -> RobotModel {
        RobotModel {
            hand_eye_error: hand_eye_pose(self.hand_eye_translation_mm, self.hand_eye_rotation_deg),
            limits: match (self.max_linear_m_per_s, self.max_angular_deg_per_s) {
                (None, None) => None,
                (v, w) => Some((v.unwrap_or(f64::INFINITY), w.map_or(f64::INFINITY, f64::to_radians))),
            },
            actuator_lag_s: self.actuator_lag_ms * 1e-3,
        }
    }

    /// The scenario key of a robot-model field.
    #[must_use]
    pub fn key(field: RobotField) -> &'static str {
        match field {
            RobotField::HandEyeTranslation => "robot.hand_eye_translation_mm",
            RobotField::HandEyeRotation => "robot.hand_eye_rotation_deg",
            RobotField::MaxLinearSpeed => "robot.max_linear_m_per_s",
            RobotField::MaxAngularSpeed => "robot.max_angular_deg_per_s",
            RobotField::ActuatorLagS => "robot.actuator_lag_ms",
        }
    }
}

/// The scenario error of a plant-model error, with the TOML key of its field.
pub(crate) fn model_error(e: ModelError) -> ScenarioError {
    match e {
        ModelError::Sensor { field, value, domain } => {
            let key = SensorConfig::key(field);
            // The model is in SI; the key in ms or mm where its name says so.
            let shown = if key.ends_with("_ms") || key.ends_with("_mm") { value * 1e3 } else { value };
            bad(key, format!("{} is out of its domain: it must be {domain}", num(shown)))
        }
        ModelError::Robot { field, value, domain } => {
            let key = RobotConfig::key(field);
            let shown = if key.ends_with("_ms") || key.ends_with("_mm") { value * 1e3 } else { value };
            bad(key, format!("{} is out of its domain: it must be {domain}", num(shown)))
        }
        _ => bad("scenario", e.to_string()),
    }
}

/// The largest POSIT iteration cap a scenario accepts (the iteration converges in 5–20 passes).
pub const MAX_ESTIMATOR_ITERATIONS: u32 = 1000;
/// The tolerance range on POSIT's `max |Δε|` a scenario accepts: below 1e-15 is round-off.
pub const ESTIMATOR_TOLERANCE_RANGE: (f64, f64) = (1e-15, 1e-2);
/// The longest run a scenario accepts (iterations): 9.3 days at 80 ms.
pub const MAX_ITERATIONS: usize = 10_000_000;
/// The longest simulated time a scenario accepts (s): within the logs' `u32` seconds.
pub const MAX_DURATION_S: f64 = 4.0e9;

/// A number for a message: plain when readable, else in exponent form.
fn num(v: f64) -> String {
    if v != 0.0 && !(1e-4..1e6).contains(&v.abs()) { format!("{v:e}") } else { format!("{v}") }
}

/// `[estimator]`.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct EstimatorConfig {
    /// `posit`, `lm`, `ekf`, `iekf`, `ukf` or `truth`. Default: `posit`.
    pub kind: EstimatorKind,
    /// POSIT iteration cap, 1–1000. Default: 100.
    pub max_iterations: u32,
    /// POSIT tolerance on `max |Δε|`, 1e-15 to 1e-2. Default: 1e-12.
    pub tolerance: f64,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        Self { kind: EstimatorKind::Posit, max_iterations: 100, tolerance: 1e-12 }
    }
}

/// `[filter]`.
#[derive(Clone, Copy, Debug, PartialEq, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct FilterConfig {
    /// `none` or `cv-kalman`. Default: `none`.
    pub kind: FilterKind,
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
    /// K (nonlinear), λ (theta-u) or K_p (pd), 1/s; `0 < K·T < 2` (for the PD,
    /// `K·T < 2(1 − K_d)`). Default: 0.5.
    pub gain: f64,
    /// K_d of the PD (dimensionless), in `[0, 1)`. Default: 0.1.
    pub kd: f64,
    /// Speed limit, m/s. Default: 1.0.
    pub max_linear_m_per_s: f64,
    /// Angular speed limit, °/s. Default: 90.
    pub max_angular_deg_per_s: f64,
    /// `switch` or `refuse`. Default: `switch`.
    pub singularity: SingularityConfig,
    /// Angle of the singularity policy, degrees in (0, 90). Default: 80.
    pub singularity_angle_deg: f64,
    /// Before the desired pose, servo to four goals about it that rotate the camera about the
    /// target's three axes and change its depth, `iterations / 5` periods each: a motion that
    /// excites every parameter `pbvs calibrate` estimates ([`Scenario::calibration_goals`]).
    /// Default: false.
    pub calibration_motion: bool,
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
            calibration_motion: false,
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

const NEAR: Situation = Situation::new(0.0, 0.0, 0.5, 0.0, 0.0, 0.0);
const FAR: Situation = Situation::new(0.0, 0.0, 1.2, 15.0, -15.0, -30.0);

/// A situation table whose missing keys take `default`'s values (experiment 1's start or goal).
fn situation_over<'de, D: Deserializer<'de>>(d: D, default: Situation) -> Result<Situation, D::Error> {
    over(d, default)
}

fn over<'de, D: Deserializer<'de>, T: Serialize + DeserializeOwned>(d: D, default: T) -> Result<T, D::Error> {
    use serde::de::Error as _;
    let given = toml::Table::deserialize(d)?;
    let mut base = toml::Table::try_from(default).map_err(D::Error::custom)?;
    base.extend(given);
    T::deserialize(base).map_err(D::Error::custom)
}

fn initial_situation<'de, D: Deserializer<'de>>(d: D) -> Result<Situation, D::Error> {
    situation_over(d, NEAR)
}

fn desired_situation<'de, D: Deserializer<'de>>(d: D) -> Result<Situation, D::Error> {
    situation_over(d, FAR)
}

/// Every parameter of a run. Missing TOML keys take experiment 1's values.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct Scenario {
    /// A label for reports.
    pub name: String,
    /// Object pose in the camera at the start (`c_from_o`): metres, degrees.
    #[serde(deserialize_with = "initial_situation")]
    pub initial: Situation,
    /// Desired object pose in the camera (`cd_from_o`, the paper's `M_o`).
    #[serde(deserialize_with = "desired_situation")]
    pub desired: Situation,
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
    /// The image sensor (with `sensor.model = "image"`).
    pub image: crate::imaging::ImageSensorConfig,
    /// Estimator.
    pub estimator: EstimatorConfig,
    /// Pose filter.
    pub filter: FilterConfig,
    /// Controller.
    pub controller: ControllerConfig,
    /// Stop rule.
    pub stop: StopConfig,
    /// How the loop knows the images' age.
    pub latency: LatencyConfig,
    /// The loop's calibrated models.
    pub calibration: CalibrationConfig,
}

/// `[calibration]`: what the loop believes where it differs from the nominal models (written by
/// `pbvs calibrate`). The world — the simulated target, camera and robot of `[target]`,
/// `[camera]`, `[sensor]` and `[robot]` — is unchanged by it; the estimators use these LEDs and
/// intrinsics, the robot is sent `Ad(E⁻¹)·U` for the camera twist `U` (`E = c_from_c′`, the
/// hand-eye error as `[robot]` writes it), and every image's stamp is taken back by the offset.
#[derive(Clone, Debug, PartialEq, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct CalibrationConfig {
    /// The LED positions in the object frame (m), in id order. Default: the target's.
    pub leds_m: Option<Vec<[f64; 3]>>,
    /// Focal length in u (px). Default: the camera's.
    pub fx_px: Option<f64>,
    /// Focal length in v (px). Default: the camera's.
    pub fy_px: Option<f64>,
    /// Principal point u (px). Default: the camera's.
    pub cx_px: Option<f64>,
    /// Principal point v (px). Default: the camera's.
    pub cy_px: Option<f64>,
    /// The hand-eye error's translation, `c_from_c′` (mm). Default: 0.
    #[serde(deserialize_with = "exactly::<_, 3>")]
    pub hand_eye_translation_mm: [f64; 3],
    /// Its rotation as roll, pitch, yaw (°). Default: 0.
    #[serde(deserialize_with = "exactly::<_, 3>")]
    pub hand_eye_rotation_deg: [f64; 3],
    /// Every image was exposed this long before its stamp (ms). Default: 0.
    pub stamp_offset_ms: f64,
    /// The radial distortion `[k1, k2]` left in the points, taken out of each before the
    /// estimators (in the loop's camera model's normalised coordinates). Default: [0, 0].
    #[serde(deserialize_with = "exactly::<_, 2>")]
    pub radial_distortion: [f64; 2],
}

/// `c_from_c′` from a scenario's translation (mm) and roll, pitch, yaw (°).
fn hand_eye_pose(translation_mm: [f64; 3], rotation_deg: [f64; 3]) -> Pose {
    let [x, y, z] = translation_mm.map(|v| v * 1e-3);
    let [r, p, w] = rotation_deg.map(f64::to_radians);
    Pose::from_parts(Translation3::new(x, y, z), pbvs_core::rotation_from_rpy(r, p, w))
}

/// A target from a scenario's `[[x, y, z], ...]` (m).
fn led_target(leds: &[[f64; 3]]) -> LedTarget {
    LedTarget::from_points(leds.iter().map(|p| Point3::new(p[0], p[1], p[2])).collect())
}

impl CalibrationConfig {
    /// `nominal` with this table's intrinsics where it has them.
    #[must_use]
    pub fn intrinsics(&self, nominal: PinholeIntrinsics) -> PinholeIntrinsics {
        let mut k = nominal;
        k.fx = self.fx_px.unwrap_or(k.fx);
        k.fy = self.fy_px.unwrap_or(k.fy);
        k.cx = self.cx_px.unwrap_or(k.cx);
        k.cy = self.cy_px.unwrap_or(k.cy);
        k
    }

    /// This table's LED model, if it has one.
    #[must_use]
    pub fn target(&self) -> Option<LedTarget> {
        self.leds_m.as_deref().map(led_target)
    }

    /// `E = c_from_c′`.
    #[must_use]
    pub fn hand_eye(&self) -> Pose {
        hand_eye_pose(self.hand_eye_translation_mm, self.hand_eye_rotation_deg)
    }

    /// Whether the loop's plant must be wrapped ([`pbvs_plants::Calibrated`]): the commands,
    /// the stamps or the points change.
    #[must_use]
    pub fn wraps_the_plant(&self) -> bool {
        self.hand_eye_translation_mm != [0.0; 3]
            || self.hand_eye_rotation_deg != [0.0; 3]
            || self.stamp_offset_ms != 0.0
            || self.radial_distortion != [0.0; 2]
    }

    fn validate(&self) -> Result<(), ScenarioError> {
        for (key, v) in [("calibration.fx_px", self.fx_px), ("calibration.fy_px", self.fy_px)] {
            if v.is_some_and(|v| !(v.is_finite() && v > 0.0)) {
                return Err(bad(key, "must be a positive number"));
            }
        }
        for (key, v) in [("calibration.cx_px", self.cx_px), ("calibration.cy_px", self.cy_px)] {
            if v.is_some_and(|v| !v.is_finite()) {
                return Err(bad(key, "must be finite"));
            }
        }
        for (key, v) in [
            ("calibration.hand_eye_translation_mm", self.hand_eye_translation_mm),
            ("calibration.hand_eye_rotation_deg", self.hand_eye_rotation_deg),
        ] {
            if v.iter().any(|x| !x.is_finite()) {
                return Err(bad(key, "must be finite"));
            }
        }
        if self.radial_distortion.iter().any(|k| !(k.is_finite() && k.abs() <= 1.0)) {
            return Err(bad("calibration.radial_distortion", "each coefficient must be in [−1, 1]"));
        }
        let o = self.stamp_offset_ms;
        if !(o.is_finite() && o.abs() <= 1000.0) {
            return Err(bad(
                "calibration.stamp_offset_ms",
                format!("must be in [−1000, 1000] ms, got {}", num(o)),
            ));
        }
        if let Some(leds) = &self.leds_m {
            if leds.iter().flatten().any(|v| !v.is_finite()) {
                return Err(bad("calibration.leds_m", "must be finite"));
            }
            led_target(leds).validate().map_err(|e| bad("calibration.leds_m", e.to_string()))?;
        }
        Ok(())
    }
}

/// How the loop learns each image's age at the command instant.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum LatencyCompensation {
    /// The image's stamp is its exposure instant on the plant's clock (the simulated camera's
    /// stamps are exact): its age is measured.
    #[default]
    Stamps,
    /// Every image is `latency.assumed_ms` old, whatever its stamp; 0 is the uncompensated loop,
    /// which acts on every pose as if it were current.
    Assumed,
}

/// `[latency]`: how the loop places each image in time (estimators fuse it at its exposure and the
/// pose is moved to the command instant along the commanded twists).
#[derive(Clone, Copy, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct LatencyConfig {
    /// `stamps` or `assumed`. Default: `stamps`.
    pub compensation: LatencyCompensation,
    /// With `compensation = "assumed"`: every image's age at the command instant (ms, 0–1000).
    /// Default: 0.
    pub assumed_ms: f64,
}

impl Default for LatencyConfig {
    fn default() -> Self {
        Self { compensation: LatencyCompensation::Stamps, assumed_ms: 0.0 }
    }
}

impl LatencyConfig {
    /// An uncompensated loop: every image taken as current.
    #[must_use]
    pub fn uncompensated() -> Self {
        Self { compensation: LatencyCompensation::Assumed, assumed_ms: 0.0 }
    }

    /// The servo loop's setting.
    #[must_use]
    pub fn loop_latency(&self) -> pbvs_control::Latency {
        match self.compensation {
            LatencyCompensation::Stamps => pbvs_control::Latency::FromStamps,
            LatencyCompensation::Assumed => {
                pbvs_control::Latency::Assumed { latency_s: self.assumed_ms * 1e-3 }
            }
        }
    }
}

impl Default for Scenario {
    fn default() -> Self {
        Self::experiment_1()
    }
}

impl Scenario {
    /// The paper's experiment 1: `(0,0,0.5,0,0,0) → (0,0,1.2,15,−15,−30)`, POSIT, the non-linear
    /// law, K = 0.5, T = 80 ms, no noise, 400 iterations.
    #[must_use]
    pub fn experiment_1() -> Self {
        Self {
            name: "experiment 1".into(),
            initial: NEAR,
            desired: FAR,
            dt_secs: 0.08,
            iterations: 400,
            robot: RobotConfig::default(),
            camera: CameraConfig::default(),
            target: TargetConfig::default(),
            sensor: SensorConfig::default(),
            image: crate::imaging::ImageSensorConfig::default(),
            estimator: EstimatorConfig::default(),
            filter: FilterConfig::default(),
            controller: ControllerConfig::default(),
            stop: StopConfig::default(),
            latency: LatencyConfig::default(),
            calibration: CalibrationConfig::default(),
        }
    }

    /// The paper's experiment 2: experiment 1 reversed.
    #[must_use]
    pub fn experiment_2() -> Self {
        Self { name: "experiment 2".into(), initial: FAR, desired: NEAR, ..Self::experiment_1() }
    }

    /// The paper's experiment `n` (1 or 2).
    #[must_use]
    pub fn experiment(n: u8) -> Option<Self> {
        match n {
            1 => Some(Self::experiment_1()),
            2 => Some(Self::experiment_2()),
            _ => None,
        }
    }

    /// The paper's table row when this scenario is one of its experiments (same situations).
    #[must_use]
    pub fn paper_row(&self) -> Option<PaperRow> {
        if self.initial == NEAR && self.desired == FAR {
            Some(PaperRow { x0: [0.173, 0.049, 0.733], y0: [-0.175, 0.303, 0.454] })
        } else if self.initial == FAR && self.desired == NEAR {
            Some(PaperRow { x0: [-0.313, -0.305, -0.619], y0: [0.178, -0.306, -0.453] })
        } else {
            None
        }
    }

    /// The scenario as TOML (every key written), as stored in a recorded log's metadata.
    ///
    /// # Errors
    /// A value TOML cannot hold (never for a validated scenario); the error says which.
    pub fn to_toml(&self) -> Result<String, ScenarioError> {
        toml::to_string(self).map_err(|e| bad("scenario", format!("cannot be written as TOML: {e}")))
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

    /// Checks every value against the range where the models hold.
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
        if !(self.dt_secs >= 1e-6 && self.dt_secs <= 3600.0) {
            return Err(bad(
                "dt_secs",
                format!("must be between 1 µs and 3600 s (stamps are in ns), got {}", num(self.dt_secs)),
            ));
        }
        if self.iterations == 0 || self.iterations > MAX_ITERATIONS {
            return Err(bad(
                "iterations",
                format!("must be in 1..={MAX_ITERATIONS}, got {}", self.iterations),
            ));
        }
        let duration = self.iterations as f64 * self.dt_secs;
        if duration > MAX_DURATION_S {
            return Err(bad(
                "iterations",
                format!(
                    "{} iterations of {} s last {} s, beyond the log format's time range ({MAX_DURATION_S:e} s)",
                    self.iterations,
                    num(self.dt_secs),
                    num(duration)
                ),
            ));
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
        for (key, s) in [("initial", &self.initial), ("desired", &self.desired)] {
            self.check_situation(key, s)?;
        }
        if self.controller.calibration_motion {
            for g in self.calibration_goals() {
                self.check_situation("controller.calibration_motion", &g)?;
            }
            // Convergence is judged against the current leg's goal: the run would stop at the first.
            if self.stop.translation_m.is_some() || self.stop.rotation_deg.is_some() {
                return Err(bad(
                    "controller.calibration_motion",
                    "cannot be combined with [stop] translation_m or rotation_deg (the run would stop at \
                     the first goal); it runs its iterations",
                ));
            }
        }
        self.sensor.model().validate().map_err(model_error)?;
        if self.sensor.model == SensorKind::Image {
            self.check_image_sensor()?;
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
        self.robot.model().validate().map_err(model_error)?;
        if !(1..=MAX_ESTIMATOR_ITERATIONS).contains(&self.estimator.max_iterations) {
            return Err(bad(
                "estimator.max_iterations",
                format!("must be in 1..={MAX_ESTIMATOR_ITERATIONS}, got {}", self.estimator.max_iterations),
            ));
        }
        let (lo, hi) = ESTIMATOR_TOLERANCE_RANGE;
        let tol = self.estimator.tolerance;
        if !(tol >= lo && tol <= hi) {
            return Err(bad(
                "estimator.tolerance",
                format!("must be in [{lo:e}, {hi:e}] (below 1e-15 is round-off), got {tol:e}"),
            ));
        }
        self.check_gains()?;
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
        let assumed = self.latency.assumed_ms;
        if !(assumed.is_finite() && (0.0..=1000.0).contains(&assumed)) {
            return Err(bad("latency.assumed_ms", format!("must be in [0, 1000] ms, got {}", num(assumed))));
        }
        self.calibration.validate()?;
        if self.latency.compensation == LatencyCompensation::Stamps && assumed != 0.0 {
            return Err(bad(
                "latency.assumed_ms",
                "is used only with latency.compensation = \"assumed\" (with \"stamps\" each image's age \
                 is measured from its stamp)",
            ));
        }
        Ok(())
    }

    /// A situation is finite, its angles within ±360°, and the whole target is in view from it,
    /// its LEDs at least a pixel apart (else no estimator can see it).
    fn check_situation(&self, key: &str, s: &Situation) -> Result<(), ScenarioError> {
        for (name, v, limit) in [
            ("x_m", s.x_m, f64::INFINITY),
            ("y_m", s.y_m, f64::INFINITY),
            ("z_m", s.z_m, f64::INFINITY),
            ("roll_deg", s.roll_deg, 360.0),
            ("pitch_deg", s.pitch_deg, 360.0),
            ("yaw_deg", s.yaw_deg, 360.0),
        ] {
            if !(v.is_finite() && v.abs() <= limit) {
                let range = if limit.is_finite() { " and within ±360°" } else { "" };
                return Err(bad(&format!("{key}.{name}"), format!("must be finite{range}, got {v}")));
            }
        }
        if s.z_m <= 0.0 {
            return Err(bad(
                &format!("{key}.z_m"),
                format!("the target must be in front of the camera (z > 0), got {}", s.z_m),
            ));
        }
        let k = self.intrinsics();
        let c_from_o = s.to_pose();
        let mut pixels = Vec::with_capacity(4);
        for (id, p) in self.target_model().points_in_object().iter().enumerate() {
            let in_camera = c_from_o * p;
            match k.project(&in_camera) {
                Some(uv) if k.contains(&uv) => pixels.push(uv),
                _ => {
                    return Err(bad(
                        key,
                        format!(
                            "LED {id} is out of view from this pose (at {:.3}, {:.3}, {:.3} m in the \
                             camera): both the start and the goal must see the whole target",
                            in_camera.x, in_camera.y, in_camera.z
                        ),
                    ));
                }
            }
        }
        for (i, a) in pixels.iter().enumerate() {
            for b in &pixels[i + 1..] {
                if (a - b).norm() < 1.0 {
                    return Err(bad(
                        key,
                        "the LEDs' images are less than a pixel apart from this pose (too far away)",
                    ));
                }
            }
        }
        Ok(())
    }

    /// The sampled loop's stability bounds: with `x_{k+1} = (1 − K·T)·x_k` the laws converge for
    /// `0 < K·T < 2`; the PD's `e_{k+1} = (1 − K_p·T − K_d)·e_k + K_d·e_{k−1}` needs
    /// `0 ≤ K_d < 1` and `K_p·T < 2(1 − K_d)`.
    fn check_gains(&self) -> Result<(), ScenarioError> {
        let c = &self.controller;
        if !(c.gain.is_finite() && c.gain > 0.0) {
            return Err(bad("controller.gain", format!("must be a positive number, got {}", c.gain)));
        }
        if !(c.kd.is_finite() && (0.0..1.0).contains(&c.kd)) {
            return Err(bad(
                "controller.kd",
                format!("must be in [0, 1) for the sampled PD to be stable, got {}", c.kd),
            ));
        }
        let kt = c.gain * self.dt_secs;
        let limit = if c.kind == ControllerKind::Pd { 2.0 * (1.0 - c.kd) } else { 2.0 };
        if kt >= limit {
            return Err(bad(
                "controller.gain",
                format!(
                    "K·T = {} × {} s = {} must be below {limit} for the sampled loop to converge \
                     (each period scales the error by 1 − K·T)",
                    num(c.gain),
                    num(self.dt_secs),
                    num(kt)
                ),
            ));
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

    /// The LED target model.
    #[must_use]
    pub fn target_model(&self) -> LedTarget {
        LedTarget::tetrahedron(self.target.edge_m)
    }

    /// The goals of `controller.calibration_motion`, in order, ending with the desired pose: the
    /// desired situation rolled by 12° and 0.15 m nearer; pitched by 12° with the target moved
    /// aside, its image half-way to a corner (0.55 of the half-width and half-height, at the
    /// desired depth); yawed by 20° (rolled back 8°) and 0.1 m further; pitched by −10° with the
    /// image half-way to the opposite corner. The rotations about three axes excite the
    /// hand-eye, the accelerations the time offset, the depth changes the focal length, the
    /// image radius the radial distortion.
    #[must_use]
    pub fn calibration_goals(&self) -> Vec<Situation> {
        let d = self.desired;
        let shifted = |dx: f64, dy: f64, dz: f64, roll: f64, pitch: f64, yaw: f64| Situation {
            x_m: d.x_m + dx,
            y_m: d.y_m + dy,
            z_m: d.z_m + dz,
            roll_deg: d.roll_deg + roll,
            pitch_deg: d.pitch_deg + pitch,
            yaw_deg: d.yaw_deg + yaw,
        };
        let k = self.intrinsics();
        let (ax, ay) = (0.55 * k.cx / k.fx * d.z_m, 0.55 * k.cy / k.fy * d.z_m);
        vec![
            shifted(0.0, 0.0, -0.15, 12.0, 0.0, 0.0),
            shifted(ax - d.x_m, ay - d.y_m, 0.0, 0.0, 12.0, 0.0),
            shifted(0.0, 0.0, 0.1, -8.0, 0.0, 20.0),
            shifted(-ax - d.x_m, -ay - d.y_m, 0.0, 0.0, -10.0, 0.0),
            d,
        ]
    }

    /// The camera model the loop's estimators use: [`Scenario::intrinsics`] with `[calibration]`'s
    /// values where it has them.
    #[must_use]
    pub fn loop_intrinsics(&self) -> PinholeIntrinsics {
        self.calibration.intrinsics(self.intrinsics())
    }

    /// The LED model the loop's estimators use: `[calibration]`'s LEDs, else the target's.
    #[must_use]
    pub fn loop_target(&self) -> LedTarget {
        self.calibration.target().unwrap_or_else(|| self.target_model())
    }

    /// The pixel noise the estimators and filters assume (px): the sensor's, or 0.5 px for an
    /// ideal sensor (a zero variance would make the filters trust every pixel infinitely).
    #[must_use]
    pub fn assumed_pixel_noise_px(&self) -> f64 {
        assumed_pixel_noise(self.sensor.noise_px)
    }

    /// The stop rule.
    #[must_use]
    pub fn stop_rule(&self) -> StopRule {
        StopRule::iterations(self.iterations)
            .until_converged(self.stop.translation_m, self.stop.rotation_deg.map(f64::to_radians))
    }

    /// Whether the estimator gets points without ids (identical LEDs, or an image sensor).
    #[must_use]
    pub fn points_are_unlabeled(&self) -> bool {
        self.sensor.unlabeled || self.sensor.model == SensorKind::Image
    }

    /// The image sensor's checks: the point-noise keys unset, the renderer and detector
    /// settings in range (named as scenario keys).
    fn check_image_sensor(&self) -> Result<(), ScenarioError> {
        let s = &self.sensor;
        for (key, set) in [
            ("sensor.noise_px", s.noise_px != 0.0),
            ("sensor.quantisation_px", s.quantisation_px != 0.0),
            ("sensor.jitter_ms", s.jitter_ms != 0.0),
            ("sensor.exposure_ms", s.exposure_ms != 0.0),
            ("sensor.smear_noise_per_px", s.smear_noise_per_px != 0.0),
            ("sensor.interlaced", s.interlaced),
            ("sensor.threshold_clip", s.threshold_clip != 0.0),
            ("sensor.radial_distortion", s.radial_distortion != [0.0; 2]),
        ] {
            if set {
                return Err(bad(
                    key,
                    "is a point-sensor setting; with sensor.model = \"image\" the noise, exposure and \
                     interlace come from the [image] table",
                ));
            }
        }
        let prefix = |field: &str| format!("image.render.{field}");
        pbvs_imaging::Renderer::new(self.image.render.clone(), self.intrinsics(), self.target_model())
            .map_err(|e| match e {
                pbvs_imaging::RenderError::Setting { field, .. } => bad(&prefix(field), e.to_string()),
                other => bad("image.render", other.to_string()),
            })?;
        pbvs_imaging::LedDetector::new(self.image.detector).map_err(|e| match e {
            pbvs_imaging::DetectError::Setting { field, .. } => {
                bad(&format!("image.{}", field), e.to_string())
            }
            other => bad("image.detector", other.to_string()),
        })?;
        Ok(())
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
    let header = line.trim();
    // An error raised for a whole table (a situation table checked as one value) points at its
    // header; the message names the key inside it ("… in `z_m`").
    let (table, key) = if header.starts_with('[') && header.ends_with(']') {
        let inner =
            message.rsplit_once("in `").and_then(|(_, k)| k.split_once('`')).map(|(k, _)| k.to_owned());
        (Some(header.trim_matches(|c| c == '[' || c == ']').trim().to_owned()), inner)
    } else {
        let key = line.split('=').next().map(str::trim).filter(|k| !k.is_empty() && !k.starts_with('['));
        (table, key.map(str::to_owned))
    };
    let path = match (table, key) {
        (Some(t), Some(k)) => format!("{t}.{k}"),
        (None, Some(k)) => k,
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
        let e = Scenario::from_toml("[initial]\nz_m = \"far\"\n").unwrap_err();
        assert_eq!(e.key, "initial.z_m", "{e}");
        let e = Scenario::from_toml("iterations = 3\n\n[desired]\nzz_m = 1.0\n").unwrap_err();
        assert!(e.key.starts_with("desired") && e.message.contains("zz_m"), "{e}");
    }

    #[test]
    fn partial_files_take_experiment_one_defaults() {
        let s = Scenario::from_toml("iterations = 50\n[sensor]\nnoise_px = 0.3\n").unwrap();
        assert_eq!(s.iterations, 50);
        assert_eq!(s.initial, Scenario::experiment_1().initial);
        assert!(s.paper_row().is_some());
        // A partial situation table keeps experiment 1's other values for that table.
        let s = Scenario::from_toml("[desired]\nyaw_deg = -20.0\n").unwrap();
        assert_eq!(s.desired, Situation::new(0.0, 0.0, 1.2, 15.0, -15.0, -20.0));
    }

    #[test]
    fn the_toml_round_trips() {
        let mut s = Scenario::experiment_2();
        s.sensor.principal_point_error_px = [1.5, -2.0];
        s.robot.twist_hold = TwistHold::BaseFrame;
        let back = Scenario::from_toml(&s.to_toml().unwrap()).unwrap();
        assert_eq!(back, s);
    }
}
