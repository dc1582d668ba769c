//! What makes a real camera and a real robot differ from the ideal plant: each a documented,
//! seeded parameter, off (ideal) by default.

use pbvs_core::{Pose, Twist, adjoint, twist_from_vector};

/// The longest latency, jitter, exposure or field offset a sensor model accepts (s).
pub const MAX_SENSOR_TIME_S: f64 = 3600.0;

/// A field of [`SensorModel`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[allow(missing_docs)]
pub enum SensorField {
    NoiseStdPx,
    QuantisationPx,
    LatencyS,
    JitterS,
    ExposureS,
    SmearNoisePerPx,
    FieldOffsetS,
    ThresholdClip,
    LedModelErrorM,
    FocalScaleError,
    PrincipalPointErrorPx,
    StampDelayS,
    RadialDistortion,
}

impl SensorField {
    /// The field's name in [`SensorModel`].
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::NoiseStdPx => "noise_std_px",
            Self::QuantisationPx => "quantisation_px",
            Self::LatencyS => "latency_s",
            Self::JitterS => "jitter_s",
            Self::ExposureS => "exposure_s",
            Self::SmearNoisePerPx => "smear_noise_per_px",
            Self::FieldOffsetS => "field_offset_s",
            Self::ThresholdClip => "threshold_clip",
            Self::LedModelErrorM => "led_model_error_m",
            Self::FocalScaleError => "focal_scale_error",
            Self::PrincipalPointErrorPx => "principal_point_error_px",
            Self::StampDelayS => "stamp_delay_s",
            Self::RadialDistortion => "radial_distortion",
        }
    }
}

/// A field of [`RobotModel`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[allow(missing_docs)]
pub enum RobotField {
    HandEyeTranslation,
    HandEyeRotation,
    MaxLinearSpeed,
    MaxAngularSpeed,
    ActuatorLagS,
}

impl RobotField {
    /// The field's name in [`RobotModel`].
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::HandEyeTranslation => "hand_eye_error.translation",
            Self::HandEyeRotation => "hand_eye_error.rotation",
            Self::MaxLinearSpeed => "limits.0",
            Self::MaxAngularSpeed => "limits.1",
            Self::ActuatorLagS => "actuator_lag_s",
        }
    }
}

/// A sensor or robot model parameter out of its domain.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ModelError {
    /// A [`SensorModel`] field.
    #[error("sensor model: {} = {value} must be {domain}", field.name())]
    Sensor {
        /// The field.
        field: SensorField,
        /// Its value.
        value: f64,
        /// What it must be.
        domain: &'static str,
    },
    /// A [`RobotModel`] field.
    #[error("robot model: {} = {value} must be {domain}", field.name())]
    Robot {
        /// The field.
        field: RobotField,
        /// Its value.
        value: f64,
        /// What it must be.
        domain: &'static str,
    },
}

/// Sensor imperfections. `Default` is the ideal sensor: instantaneous exposure at the control
/// instant, no noise, exact model.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SensorModel {
    /// Gaussian noise on each centroid coordinate, standard deviation σ₀ (px).
    pub noise_std_px: f64,
    /// Centroids rounded to multiples of this step (px); 0: off. (A centroid of a blob is
    /// sub-pixel; 1/8 px is a typical grid of a blob detector, 1 px a naive one.)
    pub quantisation_px: f64,
    /// Time from the end of the exposure to the control instant that uses it (s): acquisition,
    /// transfer and processing. The paper: 40 ms of image time in an 80 ms period.
    pub latency_s: f64,
    /// Extra delay drawn uniformly in `[0, jitter_s]` for each image (s): frame phase, variable
    /// processing time.
    pub jitter_s: f64,
    /// Exposure time (s). The LED's image is the barycentre of its path during the exposure;
    /// 0: instantaneous.
    pub exposure_s: f64,
    /// κ: centroid noise grows with the smear length `b` (px) as `σ = √(σ₀² + (κ b)²)`, the
    /// effect of blooming, the saturated core and the detector's threshold on a smeared blob.
    pub smear_noise_per_px: f64,
    /// Interlaced camera: the two fields are exposed `field_offset_s` apart, and the centroid
    /// mixes them with a random weight in `[¼, ¾]` per LED and image (its share of lines).
    pub interlaced: bool,
    /// Time between the two fields of an interlaced image (s). PAL: 20 ms.
    pub field_offset_s: f64,
    /// The detector's threshold cuts the faint ends of a smear: a random fraction in
    /// `[0, threshold_clip]` of the path is lost at each end, per LED and image (0 … 0.5).
    pub threshold_clip: f64,
    /// The true LED positions differ from the model by N(0, σ²) per coordinate, drawn once (m).
    pub led_model_error_m: f64,
    /// The true focal lengths are the model's × (1 + this): intrinsics calibration error.
    pub focal_scale_error: f64,
    /// The true principal point is the model's plus this (px).
    pub principal_point_error_px: (f64, f64),
    /// The camera stamps each image this long after its exposure (a stamp taken on arrival, a
    /// camera clock behind the robot's): a time offset between the images and the commands that
    /// the loop does not know (s); 0: exact stamps.
    pub stamp_delay_s: f64,
    /// The true lens's radial distortion `[k1, k2]`, which the model lacks: the camera maps
    /// normalised `(x, y)` to `(x, y)·(1 + k1 r² + k2 r⁴)` before the intrinsics (the points
    /// the loop gets are distorted by it). Each in `[−1, 1]`.
    pub radial_distortion: [f64; 2],
}

impl Default for SensorModel {
    fn default() -> Self {
        Self {
            noise_std_px: 0.0,
            quantisation_px: 0.0,
            latency_s: 0.0,
            jitter_s: 0.0,
            exposure_s: 0.0,
            smear_noise_per_px: 0.0,
            interlaced: false,
            field_offset_s: 0.020,
            threshold_clip: 0.0,
            led_model_error_m: 0.0,
            focal_scale_error: 0.0,
            principal_point_error_px: (0.0, 0.0),
            stamp_delay_s: 0.0,
            radial_distortion: [0.0; 2],
        }
    }
}

impl SensorModel {
    /// Checks every parameter's domain: times, noises and errors finite and ≥ 0, times at most
    /// [`MAX_SENSOR_TIME_S`], the clip in [0, ½], the focal error above −½, the principal-point
    /// error finite, the radial distortion in [−1, 1].
    ///
    /// # Errors
    /// [`ModelError::Sensor`] naming the first field out of its domain.
    pub fn validate(&self) -> Result<(), ModelError> {
        let bad = |field, value, domain| Err(ModelError::Sensor { field, value, domain });
        let nonneg = [
            (self.noise_std_px, SensorField::NoiseStdPx),
            (self.quantisation_px, SensorField::QuantisationPx),
            (self.latency_s, SensorField::LatencyS),
            (self.jitter_s, SensorField::JitterS),
            (self.exposure_s, SensorField::ExposureS),
            (self.smear_noise_per_px, SensorField::SmearNoisePerPx),
            (self.field_offset_s, SensorField::FieldOffsetS),
            (self.threshold_clip, SensorField::ThresholdClip),
            (self.led_model_error_m, SensorField::LedModelErrorM),
            (self.stamp_delay_s, SensorField::StampDelayS),
        ];
        if let Some(&(v, field)) = nonneg.iter().find(|(v, _)| !(v.is_finite() && *v >= 0.0)) {
            return bad(field, v, "finite and ≥ 0");
        }
        if self.threshold_clip > 0.5 {
            return bad(SensorField::ThresholdClip, self.threshold_clip, "at most 0.5");
        }
        let times = [
            (self.latency_s, SensorField::LatencyS),
            (self.jitter_s, SensorField::JitterS),
            (self.exposure_s, SensorField::ExposureS),
            (self.field_offset_s, SensorField::FieldOffsetS),
            (self.stamp_delay_s, SensorField::StampDelayS),
        ];
        if let Some(&(v, field)) = times.iter().find(|(v, _)| *v > MAX_SENSOR_TIME_S) {
            return bad(field, v, "at most 3600 s (the plant keeps the motion history it spans)");
        }
        if !(self.focal_scale_error.is_finite() && self.focal_scale_error > -0.5) {
            return bad(SensorField::FocalScaleError, self.focal_scale_error, "finite and > −0.5");
        }
        let (a, b) = self.principal_point_error_px;
        if !a.is_finite() {
            return bad(SensorField::PrincipalPointErrorPx, a, "finite");
        }
        if !b.is_finite() {
            return bad(SensorField::PrincipalPointErrorPx, b, "finite");
        }
        if let Some(&k) = self.radial_distortion.iter().find(|k| !(k.is_finite() && k.abs() <= 1.0)) {
            return bad(SensorField::RadialDistortion, k, "finite and in [−1, 1]");
        }
        Ok(())
    }

    /// The time before the control instant over which images see the past (s): what the
    /// plant's motion history must cover.
    #[must_use]
    pub fn lookback_s(&self) -> f64 {
        self.latency_s
            + self.jitter_s
            + self.exposure_s
            + if self.interlaced { self.field_offset_s } else { 0.0 }
    }
}

/// Robot imperfections. `Default`: the robot executes the commanded camera twist exactly.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RobotModel {
    /// Hand-eye calibration error `E = c_from_c′`: the robot moves the frame it believes is the
    /// camera (`c′`) with the commanded twist, so the real camera moves with `Ad(E)·U`.
    pub hand_eye_error: Pose,
    /// The robot's own speed limits (m/s, rad/s), applied by one common factor so the twist keeps
    /// its direction. `None`: unlimited.
    pub limits: Option<(f64, f64)>,
    /// First-order actuator lag: the executed twist follows the command with this time
    /// constant (s); 0: instantaneous.
    pub actuator_lag_s: f64,
}

impl Default for RobotModel {
    fn default() -> Self {
        Self { hand_eye_error: Pose::identity(), limits: None, actuator_lag_s: 0.0 }
    }
}

impl RobotModel {
    /// Checks every parameter's domain: the lag finite and ≥ 0, the limits positive, the
    /// hand-eye error finite.
    ///
    /// # Errors
    /// [`ModelError::Robot`] naming the first field out of its domain.
    pub fn validate(&self) -> Result<(), ModelError> {
        let bad = |field, value, domain| Err(ModelError::Robot { field, value, domain });
        if !(self.actuator_lag_s.is_finite() && self.actuator_lag_s >= 0.0) {
            return bad(RobotField::ActuatorLagS, self.actuator_lag_s, "finite and ≥ 0");
        }
        if let Some((v, w)) = self.limits {
            if v.is_nan() || v <= 0.0 {
                return bad(RobotField::MaxLinearSpeed, v, "> 0");
            }
            if w.is_nan() || w <= 0.0 {
                return bad(RobotField::MaxAngularSpeed, w, "> 0");
            }
        }
        let t = &self.hand_eye_error.translation.vector;
        if let Some(&v) = t.iter().find(|v| !v.is_finite()) {
            return bad(RobotField::HandEyeTranslation, v, "finite");
        }
        if let Some(&v) = self.hand_eye_error.rotation.coords.iter().find(|v| !v.is_finite()) {
            return bad(RobotField::HandEyeRotation, v, "finite");
        }
        Ok(())
    }

    /// The camera twist the robot actually executes for a command: its speed limits (common
    /// factor), then the hand-eye error.
    #[must_use]
    pub fn executed(&self, commanded: &Twist) -> Twist {
        let mut u = *commanded;
        if let Some((v_max, w_max)) = self.limits {
            let scale = (u.linear.norm() / v_max).max(u.angular.norm() / w_max);
            if scale > 1.0 {
                u = u.scaled(1.0 / scale);
            }
        }
        if self.hand_eye_error == Pose::identity() {
            u
        } else {
            twist_from_vector(&(adjoint(&self.hand_eye_error) * u.to_vector()))
        }
    }
}

/// A plant seen through calibrated models: the hand-eye error `E = c_from_c′` compensated (the
/// robot is sent `Ad(E⁻¹)·U`, so the camera moves with `U`), the images' time offset `τ`
/// taken off their stamps (each was exposed `τ` before its stamp), and optionally a radial
/// distortion taken out of the points ([`Calibrated::undistorting`]). What the robot was given
/// is reported as the camera's twist, `Ad(E)·` the robot's.
#[derive(Debug)]
pub struct Calibrated<P> {
    inner: P,
    ad_e: pbvs_core::nalgebra::Matrix6<f64>,
    ad_e_inv: pbvs_core::nalgebra::Matrix6<f64>,
    stamp_offset_ns: i128,
    undistort: Option<(pbvs_core::PinholeIntrinsics, pbvs_core::Distortion)>,
}

impl<P> Calibrated<P> {
    /// `inner` with the hand-eye error `e` and the stamp offset `stamp_offset_s` compensated.
    #[must_use]
    pub fn new(inner: P, e: &Pose, stamp_offset_s: f64) -> Self {
        Self {
            inner,
            ad_e: adjoint(e),
            ad_e_inv: adjoint(&e.inverse()),
            stamp_offset_ns: (stamp_offset_s * 1e9).round() as i128,
            undistort: None,
        }
    }

    /// Also takes the radial distortion `[k1, k2]` out of every point, in the normalised
    /// coordinates of `intrinsics` (the loop's camera model): the point `K·(x, y)·(1 + k1 r² +
    /// k2 r⁴)` becomes `K·(x, y)`. A point the model cannot undistort (where it folds over) is
    /// left out of its image. Zero coefficients change nothing.
    #[must_use]
    pub fn undistorting(mut self, intrinsics: pbvs_core::PinholeIntrinsics, radial: [f64; 2]) -> Self {
        self.undistort = (radial != [0.0; 2])
            .then(|| (intrinsics, pbvs_core::Distortion::plumb_bob(radial[0], radial[1], 0.0, 0.0, 0.0)));
        self
    }

    /// The wrapped plant.
    pub fn inner(&self) -> &P {
        &self.inner
    }

    /// An image as the calibrated models see it: its stamp moved to its exposure (`stamp − τ`),
    /// the distortion taken out of its points (a point the model folds over is left out). What
    /// `observe` does to each image; `pbvs evaluate --config` does it to a recording's.
    pub fn calibrate_observation(&self, obs: &mut pbvs_core::Observation) {
        let stamp = (i128::from(obs.stamp.0) - self.stamp_offset_ns).clamp(0, i128::from(u64::MAX));
        obs.stamp = pbvs_core::Timestamp(stamp as u64);
        if let Some((k, d)) = &self.undistort {
            obs.points.retain_mut(|p| {
                let Some((x, y)) = d.undo((p.uv.x - k.cx) / k.fx, (p.uv.y - k.cy) / k.fy) else {
                    return false;
                };
                p.uv = pbvs_core::nalgebra::Point2::new(k.fx * x + k.cx, k.fy * y + k.cy);
                true
            });
        }
    }

    /// The camera's twist when the robot executes `robot`: `Ad(E)·U`.
    #[must_use]
    pub fn camera_twist(&self, robot: &Twist) -> Twist {
        twist_from_vector(&(self.ad_e * robot.to_vector()))
    }
}

impl<P: pbvs_core::Plant> pbvs_core::Plant for Calibrated<P> {
    fn step(&mut self, camera_twist: &Twist, dt_secs: f64) -> Result<Twist, pbvs_core::PlantError> {
        let robot = twist_from_vector(&(self.ad_e_inv * camera_twist.to_vector()));
        let given = self.inner.step(&robot, dt_secs)?;
        Ok(self.camera_twist(&given))
    }

    fn observe(&mut self) -> Result<pbvs_core::Observation, pbvs_core::PlantError> {
        let mut obs = self.inner.observe()?;
        self.calibrate_observation(&mut obs);
        Ok(obs)
    }

    fn now(&self) -> Option<pbvs_core::Timestamp> {
        self.inner.now()
    }

    fn ground_truth(&self) -> Option<pbvs_core::GroundTruth> {
        self.inner.ground_truth()
    }
}
