//! What makes a real camera and a real robot differ from the ideal plant: each a documented,
//! seeded parameter, off (ideal) by default.

use pbvs_core::{Pose, Twist, adjoint, twist_from_vector};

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
        }
    }
}

impl SensorModel {
    /// Whether a parameter is out of its domain (negative, non-finite, clip above ½).
    #[must_use]
    pub fn invalid_field(&self) -> Option<&'static str> {
        let nonneg = [
            (self.noise_std_px, "noise_std_px"),
            (self.quantisation_px, "quantisation_px"),
            (self.latency_s, "latency_s"),
            (self.jitter_s, "jitter_s"),
            (self.exposure_s, "exposure_s"),
            (self.smear_noise_per_px, "smear_noise_per_px"),
            (self.field_offset_s, "field_offset_s"),
            (self.threshold_clip, "threshold_clip"),
            (self.led_model_error_m, "led_model_error_m"),
        ];
        if let Some((_, name)) = nonneg.iter().find(|(v, _)| !(v.is_finite() && *v >= 0.0)) {
            return Some(name);
        }
        if self.threshold_clip > 0.5 {
            return Some("threshold_clip");
        }
        if !(self.focal_scale_error.is_finite() && self.focal_scale_error > -0.5) {
            return Some("focal_scale_error");
        }
        let (a, b) = self.principal_point_error_px;
        if !(a.is_finite() && b.is_finite()) {
            return Some("principal_point_error_px");
        }
        None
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
    /// Whether a parameter is out of its domain.
    #[must_use]
    pub fn invalid_field(&self) -> Option<&'static str> {
        if !(self.actuator_lag_s.is_finite() && self.actuator_lag_s >= 0.0) {
            return Some("actuator_lag_s");
        }
        if let Some((v, w)) = self.limits
            && (v.is_nan() || w.is_nan() || v <= 0.0 || w <= 0.0)
        {
            return Some("limits");
        }
        let t = &self.hand_eye_error.translation.vector;
        if !(t.iter().all(|v| v.is_finite())
            && self.hand_eye_error.rotation.coords.iter().all(|v| v.is_finite()))
        {
            return Some("hand_eye_error");
        }
        None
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
