//! # pbvs_calibrate — the models a servo run needs, from the servo's own log
//!
//! A servo log holds the LED pixels of every frame and the camera twists commanded in between.
//! For a static target those determine every frame's pose from the first one, given the models
//! the servo relies on; so the models can be estimated from the log by maximum likelihood
//! (`docs/calibration.md`):
//!
//! ```text
//! unknowns   T₀ = ᶜTₒ at the first image's exposure          (6, a nuisance)
//!            E  = c_from_c′, the hand-eye error              (6: the robot moves c′ with U)
//!            τ  = the images' time offset: exposure = stamp − τ   (1)
//!            Pⱼ = the LED positions, object frame           (3n − 6: the gauge fixed)
//!            K  = fx, fy, cx, cy                             (4, optional)
//!            k1, k2 = radial distortion of the logged points (2, optional)
//! motion     Mₖ = E·M′(t₀ − τ → tₖ − τ)·E⁻¹,   M′ = Π exp(−U Δ) over the commanded twists U
//! pixels     rₖⱼ = (π_K(Mₖ T₀ Pⱼ) − uₖⱼ)/σ,   π_K(p) = K·(x, y)·(1 + k1 r² + k2 r⁴), (x, y) = p/z
//! priors     weak, centred on the nominal models (E = I, τ = 0, the given LEDs and K, no distortion)
//! cost       ½ Σ ‖rₖⱼ‖² + ½ Σ (θ − θ_nominal)²/σ²_prior
//! ```
//!
//! Gauss–Newton with Levenberg damping on SE(3) × SE(3) × ℝ^(3n − 2 + 4 + 2), analytic Jacobians
//! (left perturbations, `[ρ; φ]` as everywhere in pbvs):
//!
//! ```text
//! ∂(Mₖ T₀)/∂δT₀ = Ad(Mₖ)            ∂(Mₖ T₀)/∂ε = I − Ad(Mₖ)            (E ← exp(ε)·E)
//! ∂(Mₖ T₀)/∂τ  = u(tₖ − τ) − Ad(Mₖ)·u(t₀ − τ),    u = Ad(E)·U, the camera twist held then
//! ```
//!
//! The covariance is the inverse of the Gauss–Newton information at the solution (data and
//! priors); a calibrated parameter whose posterior σ is more than half its prior σ was not
//! excited by the recorded motion, and is reported by name ([`Calibration::unexcited`]).
//!
//! The gauge: any rigid motion of all LEDs, undone by `T₀`, leaves the images unchanged; the LED
//! corrections are kept orthogonal to those six directions (no net translation, no net rotation
//! of the LED set), so the calibrated target has the nominal one's centroid and orientation. The
//! scale is not a gauge freedom: the commanded translations fix it in metres.

mod path;

use pbvs_core::{
    LedTarget, Observation, PinholeIntrinsics, Pose, PoseEstimator, Timestamp, Twist, adjoint,
    nalgebra::{DMatrix, DVector, Matrix2x3, Matrix2x6, Matrix6, Point2, Point3, Vector3, Vector6},
    skew, so3_left_jacobian_inverse, theta_u, twist_from_vector,
};
use pbvs_estimators::LmPnp;

use path::CommandPath;

/// Why a log cannot be calibrated.
#[derive(Clone, Debug, thiserror::Error)]
pub enum CalibrationError {
    /// A log with too few frames with 4 or more labelled LEDs of the target.
    #[error("log {log}: {frames} frames with 4 or more known LEDs; calibration needs at least {required}")]
    TooFewFrames {
        /// The log's index.
        log: usize,
        /// Usable frames.
        frames: usize,
        /// The minimum.
        required: usize,
    },
    /// No log commands any motion: without it, neither the hand-eye, the time offset nor the
    /// scale is observable.
    #[error("no commanded twists in any log: calibration needs the robot's motion")]
    NoMotion,
    /// The images are not in time order.
    #[error("log {log}: image {index} is stamped before the one preceding it")]
    UnorderedImages {
        /// The log's index.
        log: usize,
        /// Index of the first out-of-order observation.
        index: usize,
    },
    /// The first frame's pose could not be estimated.
    #[error("log {0}: no starting pose from its first frame: {1}")]
    NoStart(usize, pbvs_core::EstimateError),
    /// The iteration put an LED behind the camera (the models are too far off to start from).
    #[error("log {log}, frame {frame}: LED {id} behind the camera during the fit")]
    PointBehindCamera {
        /// The log's index.
        log: usize,
        /// Frame index (among the log's usable frames).
        frame: usize,
        /// LED id.
        id: u32,
    },
    /// The information matrix is singular even with the priors (a degenerate log).
    #[error("the information matrix is singular")]
    Singular,
    /// A non-finite option or input.
    #[error("invalid option: {0}")]
    InvalidOption(&'static str),
}

/// Prior standard deviations about the nominal models: weak, so the log decides wherever it is
/// informative, and a parameter it does not excite stays where the nominal model put it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PriorStd {
    /// Each LED coordinate (m). Default: 5 mm.
    pub led_m: f64,
    /// Hand-eye translation, each axis (m). Default: 20 mm.
    pub hand_eye_translation_m: f64,
    /// Hand-eye rotation, each axis of θu (rad). Default: 5°.
    pub hand_eye_rotation_rad: f64,
    /// Time offset (s). Default: 0.2 s.
    pub time_offset_s: f64,
    /// Focal lengths, relative. Default: 0.1.
    pub focal_fraction: f64,
    /// Principal point (px). Default: 30.
    pub principal_point_px: f64,
    /// Each radial distortion coefficient `k1`, `k2` (dimensionless, about zero: the logged
    /// points are the nominal model's pinhole points). Default: 0.5.
    pub radial_distortion: f64,
}

impl Default for PriorStd {
    fn default() -> Self {
        Self {
            led_m: 5e-3,
            hand_eye_translation_m: 20e-3,
            hand_eye_rotation_rad: 5f64.to_radians(),
            time_offset_s: 0.2,
            focal_fraction: 0.1,
            principal_point_px: 30.0,
            radial_distortion: 0.5,
        }
    }
}

/// What to estimate, and how.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CalibrationOptions {
    /// The LED positions. Default: true.
    pub leds: bool,
    /// The hand-eye error. Default: true.
    pub hand_eye: bool,
    /// The images' time offset. Default: true.
    pub time_offset: bool,
    /// fx, fy, cx, cy. Default: false (a servo motion excites them weakly; see the report).
    pub intrinsics: bool,
    /// The radial distortion `k1`, `k2` left in the logged points (Brown–Conrady's first two
    /// radial terms, in the nominal intrinsics' normalised coordinates). Default: false.
    pub distortion: bool,
    /// Known pixel noise (px); `None`: estimated from the residual. Default: `None`.
    pub pixel_std_px: Option<f64>,
    /// The priors.
    pub prior: PriorStd,
    /// Iteration cap. Default: 100.
    pub max_iterations: usize,
}

impl Default for CalibrationOptions {
    fn default() -> Self {
        Self {
            leds: true,
            hand_eye: true,
            time_offset: true,
            intrinsics: false,
            distortion: false,
            pixel_std_px: None,
            prior: PriorStd::default(),
            max_iterations: 100,
        }
    }
}

/// A calibrated parameter the log did not excite: its posterior σ is above half its prior σ.
#[derive(Clone, Debug, PartialEq)]
pub struct Unexcited {
    /// The parameter, as in [`Calibration::parameter_names`].
    pub parameter: String,
    /// Its posterior standard deviation (SI units: m, rad, s, px).
    pub posterior_std: f64,
    /// Its prior standard deviation.
    pub prior_std: f64,
}

/// The calibrated models' residual σ may be this many times the frames' own before it is a
/// [`Finding::ModelsDoNotExplainImages`] warning…
pub const MODEL_RESIDUAL_WARN: f64 = 1.3;
/// … and this many times, a refusal: the models do not explain the images (doubled twists: 18 px
/// against 0.2 px; a log 60 ms late calibrated without τ: 4.5 px).
pub const MODEL_RESIDUAL_REFUSE: f64 = 2.0;
/// About how many solves at a fixed time offset a calibration with one takes: the start, the
/// 40-point scan, the golden-section search and its end, the re-weighing, and the likelihood
/// interval's ends (116 on the shipped logs).
pub const EXPECTED_SOLVES: usize = 116;

/// τ is scanned over ±this (s), in [`TIME_OFFSET_SCAN_STEP_S`] steps.
pub const TIME_OFFSET_SCAN_S: f64 = 0.2;
/// The scan's step (s).
pub const TIME_OFFSET_SCAN_STEP_S: f64 = 0.01;
/// An estimate more than this many prior σ from its nominal value is named.
pub const FAR_PRIOR_SIGMAS: f64 = 10.0;
/// An estimate a 1 % change of a kept model moves by more than this many of its σ depends on it.
pub const KEPT_MODEL_SIGMAS: f64 = 3.0;
/// The changes of a kept model examined for [`Finding::DependsOnKept`]: what a nominal model is
/// plausibly off by. The focal lengths by this fraction (1 %)…
pub const KEPT_FOCAL_CHANGE: f64 = 0.01;
/// … the principal point by this much on each axis (px) …
pub const KEPT_PRINCIPAL_POINT_CHANGE_PX: f64 = 5.0;
/// … each radial distortion coefficient by this much (points taken as undistorted that are not
/// quite) …
pub const KEPT_DISTORTION_CHANGE: f64 = 0.01;
/// … and the LED model by this much in its worst shape direction (m).
pub const KEPT_LED_CHANGE_M: f64 = 5e-4;
/// Two parameters whose estimates correlate beyond this are identified only jointly.
pub const CONFOUNDED_CORRELATION: f64 = 0.95;

/// What a calibration's own numbers say about trusting it.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub enum Finding {
    /// The calibrated models' residual σ is well above the noise the frames show on their own:
    /// the models (twists, hand-eye, time offset, intrinsics) do not explain the images, and the
    /// estimated pixel noise absorbed the difference.
    ModelsDoNotExplainImages {
        /// The calibrated models' residual σ (px).
        residual_px: f64,
        /// The frames' own ([`Calibration::per_frame_pixel_std_px`]).
        per_frame_px: f64,
    },
    /// τ ended at the edge of its scan: the true offset may lie beyond it.
    TimeOffsetAtScanEdge {
        /// The estimate (s).
        time_offset_s: f64,
        /// The scan's half-width (s).
        scan_s: f64,
    },
    /// An estimate tens of its prior σ from the nominal model.
    FarFromNominal {
        /// The parameter.
        parameter: String,
        /// `(θ − θ_nominal)/σ_prior`.
        prior_sigmas: f64,
    },
    /// An estimate that a model the options kept (not estimated) moves by many of its σ: it is
    /// identified only jointly with that assumption (a focal error goes into the hand-eye's
    /// translation along the optical axis).
    DependsOnKept {
        /// The estimate.
        parameter: String,
        /// The kept model (`focal length`, `principal point cx`, `radial distortion k1`, `LED
        /// model`, …).
        kept: String,
        /// The change of it examined (`1 % of the focal length`, `5 px of …`).
        change: String,
        /// How far that change moves the estimate (m, rad, px or none, as the estimate).
        shift: f64,
        /// That shift in the estimate's σ.
        sigmas: f64,
        /// The option that estimates the kept model instead.
        option: &'static str,
    },
    /// Two parameters the log identifies only jointly (their estimates' correlation).
    Confounded {
        /// The first.
        first: String,
        /// The second.
        second: String,
        /// Their correlation.
        correlation: f64,
    },
}

impl Finding {
    /// Whether the result must not be used: the models do not explain the images (beyond
    /// [`MODEL_RESIDUAL_REFUSE`]), or τ is at its scan's edge.
    #[must_use]
    pub fn refuses(&self) -> bool {
        match self {
            Self::ModelsDoNotExplainImages { residual_px, per_frame_px } => {
                *residual_px > MODEL_RESIDUAL_REFUSE * per_frame_px.max(MIN_PIXEL_STD_PX)
            }
            Self::TimeOffsetAtScanEdge { .. } => true,
            _ => false,
        }
    }

    /// A stable `snake_case` name.
    #[must_use]
    pub fn kind(&self) -> &'static str {
        match self {
            Self::ModelsDoNotExplainImages { .. } => "models_do_not_explain_images",
            Self::TimeOffsetAtScanEdge { .. } => "time_offset_at_scan_edge",
            Self::FarFromNominal { .. } => "far_from_nominal",
            Self::Confounded { .. } => "confounded",
            Self::DependsOnKept { .. } => "depends_on_kept",
        }
    }
}

impl std::fmt::Display for Finding {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::ModelsDoNotExplainImages { residual_px, per_frame_px } => write!(
                f,
                "the calibrated models leave a residual of {residual_px:.3} px where each frame's own pose leaves \
                 {per_frame_px:.3} px: they do not explain the images (twists in another frame or scale, a time \
                 offset beyond the model, wrong intrinsics)"
            ),
            Self::TimeOffsetAtScanEdge { time_offset_s, scan_s } => write!(
                f,
                "the time offset ended at {:.0} ms, the edge of its ±{:.0} ms scan: the true offset may lie beyond",
                time_offset_s * 1e3,
                scan_s * 1e3
            ),
            Self::FarFromNominal { parameter, prior_sigmas } => {
                write!(f, "{parameter} is {prior_sigmas:+.1} prior σ from its nominal value")
            }
            Self::DependsOnKept { parameter, kept, change, shift, sigmas, option } => {
                // the hand-eye's rows: ρ in metres, φ in radians; the intrinsics in px
                let shift = if parameter.contains('φ') {
                    format!("{:+.3}°", shift.to_degrees())
                } else if parameter.contains('ρ') {
                    format!("{:+.2} mm", shift * 1e3)
                } else if parameter.starts_with('k') {
                    format!("{shift:+.4}")
                } else {
                    format!("{shift:+.2} px")
                };
                write!(
                    f,
                    "{parameter} moves by {shift} per {change} ({sigmas:.0} σ): it is identified only jointly with \
                     the kept {kept}; estimate it too ({option}) if it is in doubt"
                )
            }
            Self::Confounded { first, second, correlation } => write!(
                f,
                "{first} and {second} are identified only jointly (correlation {correlation:+.3}): the log cannot \
                 tell them apart"
            ),
        }
    }
}

/// The result of [`calibrate`].
#[derive(Clone, Debug)]
pub struct Calibration {
    /// The LED positions in the object frame (m), in the target's id order.
    pub leds: Vec<Point3<f64>>,
    /// Their standard deviations per coordinate (m).
    pub led_std_m: Vec<Vector3<f64>>,
    /// Image time offset τ (s): each image was exposed at its stamp minus τ.
    pub time_offset_s: f64,
    /// Its standard deviation (s).
    pub time_offset_std_s: f64,
    /// The hand-eye error `E = c_from_c′`: the robot moves `c′` with the commanded twist `U`, the
    /// camera moves with `Ad(E)·U`.
    pub hand_eye: Pose,
    /// The standard deviations of `E`'s left perturbation `[ρ; φ]` (m, rad).
    pub hand_eye_std: Vector6<f64>,
    /// The intrinsics (the nominal ones when not estimated).
    pub intrinsics: PinholeIntrinsics,
    /// Standard deviations of fx, fy, cx, cy (px), when estimated.
    pub intrinsics_std: Option<[f64; 4]>,
    /// The radial distortion `[k1, k2]` of the logged points: the camera maps normalised
    /// `(x, y)` to `(x, y)·(1 + k1 r² + k2 r⁴)` before the intrinsics (zero when not estimated).
    pub radial_distortion: [f64; 2],
    /// Their standard deviations, when estimated.
    pub radial_distortion_std: Option<[f64; 2]>,
    /// ᶜTₒ at each log's first usable image's exposure.
    pub c_from_o_first: Vec<Pose>,
    /// The pixel noise the fit used (px).
    pub pixel_std_px: f64,
    /// Whether it was estimated from the residual.
    pub pixel_std_estimated: bool,
    /// The reprojection RMS at the solution (px).
    pub reprojection_rms_px: f64,
    /// The nominal models' reprojection RMS under the best rigid fit of the same motion (px).
    pub nominal_rms_px: f64,
    /// Gauss–Newton iterations.
    pub iterations: usize,
    /// Frames and points used.
    pub frames: usize,
    /// Points used.
    pub points: usize,
    /// Points left out (unknown or repeated ids, non-finite pixels).
    pub skipped_points: usize,
    /// The calibrated parameters the motion did not excite.
    pub unexcited: Vec<Unexcited>,
    /// The pixel noise the frames show on their own: each frame's own LM pose with the nominal
    /// models (`√(Σ r² / Σ (2m − 6))`), independent of the motion models being calibrated.
    pub per_frame_pixel_std_px: f64,
    /// What the result says about how far to trust it ([`Finding::refuses`]: not to be used).
    pub findings: Vec<Finding>,
    /// The names of the covariance's rows, in order.
    pub parameter_names: Vec<String>,
    /// The covariance of all parameters (left perturbations for the poses; the LED rows are the
    /// gauge-free coordinates, see [`Calibration::led_covariance`]).
    pub covariance: DMatrix<f64>,
    led_basis: DMatrix<f64>,
    led_range: Option<(usize, usize)>,
}

impl Calibration {
    /// The `3n × 3n` covariance of the LED coordinates (rank `3n − 6`: the gauge), or `None` when
    /// the LEDs were not estimated.
    #[must_use]
    pub fn led_covariance(&self) -> Option<DMatrix<f64>> {
        let (start, len) = self.led_range?;
        let c = self.covariance.view((start, start), (len, len));
        Some(&self.led_basis * c * self.led_basis.transpose())
    }

    /// The target with the calibrated LEDs.
    #[must_use]
    pub fn target(&self) -> LedTarget {
        LedTarget::from_points(self.leds.clone())
    }
}

/// Frames with fewer usable LEDs are left out.
const MIN_POINTS: usize = 4;
/// The floor of the estimated pixel noise (px): a noise-free log would otherwise weigh the priors
/// down to round-off.
pub const MIN_PIXEL_STD_PX: f64 = 1e-3;
/// Fewest usable frames.
pub const MIN_FRAMES: usize = 10;
/// A parameter whose posterior σ exceeds this fraction of its prior σ counts as unexcited.
pub const UNEXCITED_RATIO: f64 = 0.5;

#[derive(Clone)]
struct Frame {
    t: f64,
    points: Vec<(usize, Point2<f64>)>,
}

/// One log: its frames (seconds from its first) and its commanded motion on the same clock.
#[derive(Clone)]
struct Segment {
    frames: Vec<Frame>,
    path: CommandPath,
}

/// One servo log to calibrate from.
#[derive(Clone, Copy, Debug)]
pub struct Log<'a> {
    /// The images: labelled LED points, in time order.
    pub observations: &'a [Observation],
    /// The commanded camera twists with the instants they were sent, each held until the next.
    pub twists: &'a [(Timestamp, Twist)],
}

/// Column layout of the parameter vector.
#[derive(Clone, Copy, Debug)]
struct Layout {
    /// Logs: a `T₀` each, in columns `6s..6s + 6`.
    segments: usize,
    hand_eye: Option<usize>,
    tau: Option<usize>,
    led: Option<(usize, usize)>,
    intrinsics: Option<usize>,
    distortion: Option<usize>,
    len: usize,
}

impl Layout {
    fn new(options: &CalibrationOptions, led_dims: usize, segments: usize) -> Self {
        let mut len = 6 * segments;
        let mut take = |on: bool, n: usize| {
            on.then(|| {
                let start = len;
                len += n;
                start
            })
        };
        let hand_eye = take(options.hand_eye, 6);
        let tau = take(options.time_offset, 1);
        let led = take(options.leds && led_dims > 0, led_dims).map(|s| (s, led_dims));
        let intrinsics = take(options.intrinsics, 4);
        let distortion = take(options.distortion, 2);
        Self { segments, hand_eye, tau, led, intrinsics, distortion, len }
    }
}

#[derive(Clone, Debug)]
struct State {
    t0: Vec<Pose>,
    e: Pose,
    tau: f64,
    beta: DVector<f64>,
    k: PinholeIntrinsics,
    /// `[k1, k2]`.
    radial: [f64; 2],
}

struct Problem<'a> {
    segments: Vec<Segment>,
    nominal_leds: Vec<Point3<f64>>,
    nominal_k: PinholeIntrinsics,
    basis: DMatrix<f64>,
    /// The gauge directions at the nominal LEDs (`3n × 6`), orthogonal to `basis`.
    gauge: DMatrix<f64>,
    layout: Layout,
    options: &'a CalibrationOptions,
}

/// The Gauss–Newton normal equations at a state: `h` and `g` in the layout's coordinates, except
/// that with a LED model `h`'s LED rows and columns are zero and its part is in `leds`, in the
/// LEDs' own coordinates, where each point touches only its LED's three ([`Linearised::h_full`]
/// takes it to the gauge-free basis).
struct Linearised {
    h: DMatrix<f64>,
    g: DVector<f64>,
    cost: f64,
    pixel_ss: f64,
    leds: Option<LedNormal>,
}

/// The LED model's part of the normal equations in the LEDs' coordinates `δP` (`δP = Bβ`).
struct LedNormal {
    /// `Dⱼ = Σ JⱼᵀJⱼ + I/σ²_prior`, one 3 × 3 block per LED.
    blocks: Vec<pbvs_core::nalgebra::Matrix3<f64>>,
    /// `g_P = Σ Jⱼᵀr + δP/σ²_prior` (3 per LED).
    g: DVector<f64>,
    /// `C = Σ Jⱼᵀ J_x` against the other columns (3 per LED × `outside.len()`).
    cross: DMatrix<f64>,
    /// The layout column of each of `cross`'s columns: every column but the LED model's.
    outside: Vec<usize>,
}

impl Linearised {
    /// `h` with its LED part in the gauge-free basis `B` (columns of the layout): `H_ββ = BᵀDB`,
    /// `H_βx = BᵀC`. O(LEDs · (3·LEDs)²): for the covariance, not for every step.
    fn h_full(&self, basis: &DMatrix<f64>, led: Option<(usize, usize)>) -> DMatrix<f64> {
        let mut h = self.h.clone();
        let (Some(n), Some((ls, len))) = (&self.leds, led) else { return h };
        let mut db = DMatrix::<f64>::zeros(basis.nrows(), len);
        for (j, d) in n.blocks.iter().enumerate() {
            db.rows_mut(3 * j, 3).copy_from(&(d * basis.rows(3 * j, 3)));
        }
        h.view_mut((ls, ls), (len, len)).gemm_tr(1.0, basis, &db, 0.0);
        let x = basis.tr_mul(&n.cross);
        for (c, &col) in n.outside.iter().enumerate() {
            for i in 0..len {
                h[(ls + i, col)] = x[(i, c)];
                h[(col, ls + i)] = x[(i, c)];
            }
        }
        h
    }
}

/// Writes a 2 × 6 block into the two Jacobian rows at column `start`.
fn put(row0: &mut DVector<f64>, row1: &mut DVector<f64>, start: usize, block: &Matrix2x6<f64>) {
    for c in 0..6 {
        row0[start + c] = block[(0, c)];
        row1[start + c] = block[(1, c)];
    }
}

/// The gauge: the `3n × 6` LED corrections that move the LED set rigidly (a translation, a
/// rotation about its centroid).
fn gauge_directions(leds: &[Point3<f64>]) -> DMatrix<f64> {
    let n = leds.len();
    let centroid = leds.iter().map(|p| p.coords).sum::<Vector3<f64>>() / n as f64;
    let mut g = DMatrix::zeros(3 * n, 6);
    for (j, p) in leds.iter().enumerate() {
        let r = skew(&(p.coords - centroid));
        for a in 0..3 {
            g[(3 * j + a, a)] = 1.0;
            for b in 0..3 {
                // δPⱼ = ω × (Pⱼ − c) = −[Pⱼ − c]× ω
                g[(3 * j + a, 3 + b)] = -r[(a, b)];
            }
        }
    }
    g
}

/// An orthonormal basis (`3n × (3n − 6)`) of the LED corrections that move no LED set rigidly.
fn gauge_free_basis(leds: &[Point3<f64>]) -> DMatrix<f64> {
    let n = leds.len();
    let g = gauge_directions(leds);
    // The projector onto the complement, and its unit-eigenvalue eigenvectors.
    let gtg = g.transpose() * &g;
    let Some(inv) = gtg.try_inverse() else { return DMatrix::zeros(3 * n, 0) };
    let projector = DMatrix::identity(3 * n, 3 * n) - &g * inv * g.transpose();
    let eigen = projector.symmetric_eigen();
    let columns: Vec<_> = (0..3 * n)
        .filter(|&i| eigen.eigenvalues[i] > 0.5)
        .map(|i| eigen.eigenvectors.column(i).into_owned())
        .collect();
    DMatrix::from_columns(&columns)
}

impl Problem<'_> {
    fn leds(&self, state: &State) -> Vec<Point3<f64>> {
        let delta = &self.basis * &state.beta;
        self.nominal_leds
            .iter()
            .enumerate()
            .map(|(j, p)| p + Vector3::new(delta[3 * j], delta[3 * j + 1], delta[3 * j + 2]))
            .collect()
    }

    /// The camera motion `Mₖ` from a log's first frame's exposure to frame k's, for every frame.
    fn motions(segment: &Segment, state: &State) -> Vec<Pose> {
        let e_inv = state.e.inverse();
        let mut m = Pose::identity();
        let mut previous = segment.frames[0].t - state.tau;
        segment
            .frames
            .iter()
            .map(|f| {
                let a = f.t - state.tau;
                m = segment.path.motion(previous, a) * m;
                previous = a;
                state.e * m * e_inv
            })
            .collect()
    }

    /// The camera twist held at `t` (camera frame): `Ad(E)·U(t)`, with `ad_e = Ad(E)`.
    fn camera_twist(segment: &Segment, ad_e: &Matrix6<f64>, t: f64) -> Vector6<f64> {
        ad_e * segment.path.twist_at(t).to_vector()
    }

    fn linearise(&self, state: &State, sigma: f64, jacobian: bool) -> Result<Linearised, CalibrationError> {
        let np = self.layout.len;
        let mut h = DMatrix::zeros(if jacobian { np } else { 0 }, if jacobian { np } else { 0 });
        let mut g = DVector::zeros(if jacobian { np } else { 0 });
        let (mut cost, mut pixel_ss) = (0.0, 0.0);
        let leds = self.leds(state);
        let k = &state.k;
        let mut row0 = DVector::zeros(np);
        let mut row1 = DVector::zeros(np);
        // The columns after the logs' starting poses: the models every log shares.
        let shared = 6 * self.layout.segments;
        // The shared columns but the LED model's: a point's rows are non-zero in its log's block,
        // these, and its own LED's three coordinates.
        let led_range = self.layout.led.map_or(0..0, |(s, len)| s..s + len);
        let others: Vec<usize> = (shared..np).filter(|c| !led_range.contains(c)).collect();
        // The LED model's part, accumulated in the LEDs' own coordinates (each point touches only
        // its LED's 3) and taken to the gauge-free basis once, at the end: per LED `Dⱼ = Σ JᵀJ`
        // and `Σ Jᵀr`, and `Cⱼ = Σ Jᵀ row` against the other columns.
        // The blocks against the other shared columns are accumulated compactly (`others` in
        // order) and scattered into `h` once.
        let n_o = others.len();
        let logs = self.layout.segments;
        let (mut h_oo, mut g_o) = (DMatrix::<f64>::zeros(n_o, n_o), DVector::<f64>::zeros(n_o));
        let mut h_log_o = DMatrix::<f64>::zeros(6 * logs, n_o);
        let (mut ro0, mut ro1) = (DVector::<f64>::zeros(n_o), DVector::<f64>::zeros(n_o));
        let leds_n = if jacobian && self.layout.led.is_some() { leds.len() } else { 0 };
        let mut led_h = vec![pbvs_core::nalgebra::Matrix3::<f64>::zeros(); leds_n];
        let mut led_g = DVector::<f64>::zeros(3 * leds_n);
        let mut led_log = DMatrix::<f64>::zeros(3 * leds_n, 6 * logs);
        let mut led_o = DMatrix::<f64>::zeros(3 * leds_n, n_o);
        for (log, segment) in self.segments.iter().enumerate() {
            let motions = Self::motions(segment, state);
            let ad_e = adjoint(&state.e);
            let u0 = Self::camera_twist(segment, &ad_e, segment.frames[0].t - state.tau);
            for (index, (frame, m)) in segment.frames.iter().zip(&motions).enumerate() {
                let t_k = m * state.t0[log];
                let ad = adjoint(m);
                let d_tau = Self::camera_twist(segment, &ad_e, frame.t - state.tau) - ad * u0;
                let rotation = t_k.rotation.to_rotation_matrix();
                for &(j, uv) in &frame.points {
                    let p = t_k * leds[j];
                    if !(p.z > 0.0 && p.z.is_finite()) {
                        return Err(CalibrationError::PointBehindCamera { log, frame: index, id: j as u32 });
                    }
                    let (x, y) = (p.x / p.z, p.y / p.z);
                    // radial distortion: (x, y)·d, d = 1 + k1 r² + k2 r⁴
                    let r2 = x * x + y * y;
                    let [k1, k2] = state.radial;
                    let d = 1.0 + r2 * (k1 + r2 * k2);
                    let (xd, yd) = (x * d, y * d);
                    let r = [(k.fx * xd + k.cx - uv.x) / sigma, (k.fy * yd + k.cy - uv.y) / sigma];
                    pixel_ss += (r[0] * r[0] + r[1] * r[1]) * sigma * sigma;
                    cost += 0.5 * (r[0] * r[0] + r[1] * r[1]);
                    if !jacobian {
                        continue;
                    }
                    let iz = 1.0 / p.z;
                    // ∂(xd, yd)/∂(x, y) = d·I + 2 (∂d/∂r²)·(x, y)(x, y)ᵀ, then ∂(x, y)/∂p
                    let dd = 2.0 * (k1 + 2.0 * k2 * r2);
                    let (axx, axy, ayy) = (d + dd * x * x, dd * x * y, d + dd * y * y);
                    let jp = Matrix2x3::new(
                        k.fx * axx * iz,
                        k.fx * axy * iz,
                        -k.fx * (axx * x + axy * y) * iz,
                        k.fy * axy * iz,
                        k.fy * ayy * iz,
                        -k.fy * (axy * x + ayy * y) * iz,
                    ) / sigma;
                    // ∂π/∂δ for a left perturbation of ᶜTₒ at this frame: Jp·[I  −[p]×]
                    let mut jd = Matrix2x6::zeros();
                    jd.fixed_view_mut::<2, 3>(0, 0).copy_from(&jp);
                    jd.fixed_view_mut::<2, 3>(0, 3).copy_from(&(-jp * skew(&p.coords)));
                    // A point's rows are non-zero in its log's block, the other shared columns
                    // and its LED's (kept apart, below) only.
                    for row in [&mut row0, &mut row1] {
                        row.rows_mut(6 * log, 6).fill(0.0);
                        for &c in &others {
                            row[c] = 0.0;
                        }
                    }
                    put(&mut row0, &mut row1, 6 * log, &(jd * ad));
                    if let Some(s) = self.layout.hand_eye {
                        put(&mut row0, &mut row1, s, &(jd * (Matrix6::identity() - ad)));
                    }
                    if let Some(s) = self.layout.tau {
                        let col = jd * d_tau;
                        row0[s] = col[0];
                        row1[s] = col[1];
                    }
                    if let Some(s) = self.layout.intrinsics {
                        row0[s] = xd / sigma;
                        row0[s + 2] = 1.0 / sigma;
                        row1[s + 1] = yd / sigma;
                        row1[s + 3] = 1.0 / sigma;
                    }
                    if let Some(s) = self.layout.distortion {
                        let (fx, fy) = (k.fx * r2 / sigma, k.fy * r2 / sigma);
                        row0[s] = fx * x;
                        row0[s + 1] = fx * x * r2;
                        row1[s] = fy * y;
                        row1[s + 1] = fy * y * r2;
                    }
                    // The blocks it touches: (log, log), (log, others), (others, others), and its
                    // LED's; O((6 + others)²) a point, not O(all²) (the dense update grew with the
                    // cube of the logs and of the LEDs).
                    let lb = 6 * log;
                    for (ro, row) in [(&mut ro0, &row0), (&mut ro1, &row1)] {
                        for (v, &c) in ro.iter_mut().zip(&others) {
                            *v = row[c];
                        }
                    }
                    let jr = jp * rotation.matrix();
                    for (k, (row, ro, ri)) in
                        [(&row0, &ro0, r[0]), (&row1, &ro1, r[1])].into_iter().enumerate()
                    {
                        let a = row.rows(lb, 6);
                        h.view_mut((lb, lb), (6, 6)).ger(1.0, &a, &a, 1.0);
                        g.rows_mut(lb, 6).axpy(ri, &a, 1.0);
                        h_log_o.view_mut((lb, 0), (6, n_o)).ger(1.0, &a, ro, 1.0);
                        h_oo.ger(1.0, ro, ro, 1.0);
                        g_o.axpy(ri, ro, 1.0);
                        if leds_n > 0 {
                            let l: Vector3<f64> = jr.row(k).transpose();
                            led_h[j] += l * l.transpose();
                            led_g.rows_mut(3 * j, 3).axpy(ri, &l, 1.0);
                            led_log.view_mut((3 * j, lb), (3, 6)).ger(1.0, &l, &a, 1.0);
                            led_o.view_mut((3 * j, 0), (3, n_o)).ger(1.0, &l, ro, 1.0);
                        }
                    }
                }
            }
        }
        if jacobian {
            for (p, &cp) in others.iter().enumerate() {
                g[cp] += g_o[p];
                for (q, &cq) in others.iter().enumerate() {
                    h[(cp, cq)] += h_oo[(p, q)];
                }
                for i in 0..6 * logs {
                    h[(i, cp)] += h_log_o[(i, p)];
                }
            }
        }
        if jacobian {
            // The (shared, log) blocks, by symmetry.
            for log in 0..self.segments.len() {
                let upper = h.view((6 * log, shared), (6, np - shared)).transpose();
                h.view_mut((shared, 6 * log), (np - shared, 6)).copy_from(&upper);
            }
        }
        self.add_priors(state, jacobian, &mut h, &mut g, &mut cost);
        let led_normal = match self.layout.led {
            Some((ls, len)) if leds_n > 0 => {
                // The LED model's prior ½‖β‖²/σ² is ½‖δP‖²/σ² in the LEDs' coordinates (B is
                // orthonormal): I/σ² on each block, δP/σ² on the gradient.
                let w = 1.0 / (self.options.prior.led_m * self.options.prior.led_m);
                led_g.axpy(w, &(&self.basis * &state.beta), 1.0);
                for d in &mut led_h {
                    *d += pbvs_core::nalgebra::Matrix3::identity() * w;
                }
                // g_β = Bᵀ g_P
                g.rows_mut(ls, len).copy_from(&self.basis.tr_mul(&led_g));
                let outside: Vec<usize> = (0..6 * logs).chain(others.iter().copied()).collect();
                let mut cross = DMatrix::<f64>::zeros(3 * leds_n, outside.len());
                cross.columns_mut(0, 6 * logs).copy_from(&led_log);
                cross.columns_mut(6 * logs, n_o).copy_from(&led_o);
                Some(LedNormal { blocks: led_h, g: led_g, cross, outside })
            }
            _ => None,
        };
        Ok(Linearised { h, g, cost, pixel_ss, leds: led_normal })
    }

    /// The priors' residuals `(θ − θ_nominal)/σ_prior`, with their exact Jacobians.
    fn add_priors(
        &self,
        state: &State,
        jacobian: bool,
        h: &mut DMatrix<f64>,
        g: &mut DVector<f64>,
        cost: &mut f64,
    ) {
        let prior = &self.options.prior;
        let mut add = |index: &[usize], r: f64, j: &[f64]| {
            *cost += 0.5 * r * r;
            if jacobian {
                for (a, &ia) in index.iter().enumerate() {
                    g[ia] += j[a] * r;
                    for (b, &ib) in index.iter().enumerate() {
                        h[(ia, ib)] += j[a] * j[b];
                    }
                }
            }
        };
        if let Some(s) = self.layout.hand_eye {
            // translation t_E: ∂t/∂[ρ; φ] = [I  −[t]×];  rotation θu: ∂θu/∂φ = J_l(θu)⁻¹
            let t = state.e.translation.vector;
            let phi = theta_u(&state.e.rotation);
            let tx = skew(&t);
            let jl_inv = so3_left_jacobian_inverse(&phi);
            let idx: Vec<usize> = (s..s + 6).collect();
            for a in 0..3 {
                let mut row = [0.0; 6];
                row[a] = 1.0;
                for b in 0..3 {
                    row[3 + b] = -tx[(a, b)];
                }
                let st = prior.hand_eye_translation_m;
                add(&idx, t[a] / st, &row.map(|v| v / st));
                let mut row = [0.0; 6];
                for b in 0..3 {
                    row[3 + b] = jl_inv[(a, b)];
                }
                let sr = prior.hand_eye_rotation_rad;
                add(&idx, phi[a] / sr, &row.map(|v| v / sr));
            }
        }
        if let Some(s) = self.layout.tau {
            add(&[s], state.tau / prior.time_offset_s, &[1.0 / prior.time_offset_s]);
        }
        // The LED model's prior: its cost here, its gradient and information in the LEDs' own
        // coordinates ([`LedNormal`]).
        if self.layout.led.is_some() {
            add(&[], state.beta.norm() / prior.led_m, &[]);
        }
        if let Some(s) = self.layout.intrinsics {
            let (k, k0) = (&state.k, &self.nominal_k);
            let sf = [prior.focal_fraction * k0.fx, prior.focal_fraction * k0.fy];
            let sp = prior.principal_point_px;
            add(&[s], (k.fx - k0.fx) / sf[0], &[1.0 / sf[0]]);
            add(&[s + 1], (k.fy - k0.fy) / sf[1], &[1.0 / sf[1]]);
            add(&[s + 2], (k.cx - k0.cx) / sp, &[1.0 / sp]);
            add(&[s + 3], (k.cy - k0.cy) / sp, &[1.0 / sp]);
        }
        if let Some(s) = self.layout.distortion {
            let sd = prior.radial_distortion;
            add(&[s], state.radial[0] / sd, &[1.0 / sd]);
            add(&[s + 1], state.radial[1] / sd, &[1.0 / sd]);
        }
    }

    /// `a ⊖ b` in this layout's coordinates (left perturbations for the poses).
    fn difference(&self, a: &State, b: &State) -> DVector<f64> {
        let mut d = DVector::zeros(self.layout.len);
        let mut set = |start: usize, v: &Vector6<f64>| {
            for i in 0..6 {
                d[start + i] = v[i];
            }
        };
        for (s, (x, y)) in a.t0.iter().zip(&b.t0).enumerate() {
            set(6 * s, &Twist::log(&(x * y.inverse())).to_vector());
        }
        if let Some(s) = self.layout.hand_eye {
            set(s, &Twist::log(&(a.e * b.e.inverse())).to_vector());
        }
        if let Some(s) = self.layout.tau {
            d[s] = a.tau - b.tau;
        }
        if let Some((s, len)) = self.layout.led {
            d.rows_mut(s, len).copy_from(&(&a.beta - &b.beta));
        }
        if let Some(s) = self.layout.intrinsics {
            d[s] = a.k.fx - b.k.fx;
            d[s + 1] = a.k.fy - b.k.fy;
            d[s + 2] = a.k.cx - b.k.cx;
            d[s + 3] = a.k.cy - b.k.cy;
        }
        if let Some(s) = self.layout.distortion {
            d[s] = a.radial[0] - b.radial[0];
            d[s + 1] = a.radial[1] - b.radial[1];
        }
        d
    }

    fn apply(&self, state: &State, delta: &DVector<f64>) -> State {
        let mut next = state.clone();
        let six = |s: usize| Vector6::from_fn(|i, _| delta[s + i]);
        for (s, t0) in next.t0.iter_mut().enumerate() {
            *t0 = twist_from_vector(&six(6 * s)).exp(1.0) * *t0;
        }
        if let Some(s) = self.layout.hand_eye {
            next.e = twist_from_vector(&six(s)).exp(1.0) * state.e;
        }
        if let Some(s) = self.layout.tau {
            next.tau += delta[s];
        }
        if let Some((s, len)) = self.layout.led {
            next.beta += delta.rows(s, len);
        }
        if let Some(s) = self.layout.intrinsics {
            next.k.fx += delta[s];
            next.k.fy += delta[s + 1];
            next.k.cx += delta[s + 2];
            next.k.cy += delta[s + 3];
        }
        if let Some(s) = self.layout.distortion {
            next.radial[0] += delta[s];
            next.radial[1] += delta[s + 1];
        }
        next
    }

    /// Levenberg–Marquardt to the minimum at pixel noise `sigma`.
    fn solve(&self, mut state: State, sigma: f64) -> Result<(State, Linearised, usize), CalibrationError> {
        let mut lin = self.linearise(&state, sigma, true)?;
        let mut lambda = 1e-6;
        let mut iterations = 0;
        while iterations < self.options.max_iterations {
            iterations += 1;
            let step = match (&lin.leds, self.layout.led) {
                (Some(leds), Some(led)) => {
                    led_solve(&lin.h, leds, &self.gauge, &self.basis, led, lambda, &lin.g)
                }
                _ => block_arrow_solve(&lin.h, lambda, self.layout.segments, &lin.g)
                    .map(|d| (d.dot(&(&lin.h * &d)), d)),
            };
            let Some((quadratic, delta)) = step else {
                lambda *= 10.0;
                if lambda > 1e12 {
                    return Err(CalibrationError::Singular);
                }
                continue;
            };
            // the step's length in standard deviations: δᵀHδ
            let delta = -delta;
            let candidate = self.apply(&state, &delta);
            match self.linearise(&candidate, sigma, true) {
                Ok(next) if next.cost <= lin.cost => {
                    state = candidate;
                    lin = next;
                    lambda = (lambda * 0.1).max(1e-12);
                    if quadratic < 1e-8 {
                        break;
                    }
                }
                _ => {
                    lambda *= 10.0;
                    if lambda > 1e12 {
                        break;
                    }
                }
            }
        }
        Ok((state, lin, iterations))
    }
}

/// What each kept model moves (module docs, `docs/calibration.md`): with every kept model made an
/// unknown, the estimates' shift for a plausible change of one of its coordinates,
/// `−H_ee⁻¹·H_ek·δk` from the normal equations at the solution, and the findings where a shift is
/// beyond [`KEPT_MODEL_SIGMAS`] of the estimate's σ. Examined: the hand-eye and the estimated
/// intrinsics and distortion (a LED model's shape coordinates have no meaning of their own); for a
/// kept LED model, the worst direction of a [`KEPT_LED_CHANGE_M`] change.
fn depends_on_kept(
    problem: &Problem<'_>,
    options: &CalibrationOptions,
    state: &State,
    sigma: f64,
    layout: &Layout,
    names: &[String],
    std: &dyn Fn(usize) -> f64,
) -> Vec<Finding> {
    let o = options;
    if o.intrinsics && o.distortion && o.leds {
        return Vec::new();
    }
    // τ as a Gauss–Newton unknown here: its co-movement is part of the shift
    let all = CalibrationOptions { intrinsics: true, distortion: true, leds: true, ..*o };
    let basis = if o.leds { problem.basis.clone() } else { gauge_free_basis(&problem.nominal_leds) };
    let wide = Problem {
        layout: Layout::new(&all, basis.ncols(), problem.segments.len()),
        options: &all,
        segments: problem.segments.clone(),
        nominal_leds: problem.nominal_leds.clone(),
        nominal_k: problem.nominal_k,
        gauge: problem.gauge.clone(),
        basis,
    };
    let w = wide.layout;
    let (Some(ki), Some(di), Some((li, ln))) = (w.intrinsics, w.distortion, w.led) else { return Vec::new() };
    let beta = if o.leds { state.beta.clone() } else { DVector::zeros(ln) };
    let Ok(lin) = wide.linearise(&State { beta, ..state.clone() }, sigma, true) else { return Vec::new() };
    // the kept coordinates: (columns, what they are, the change examined, its unit, the option)
    let k = &state.k;
    let mut kept: Vec<(Vec<usize>, String, f64, &'static str, &'static str)> = Vec::new();
    if !o.intrinsics {
        kept.push((vec![ki, ki + 1], "focal length".into(), KEPT_FOCAL_CHANGE, "%", "--intrinsics"));
        kept.push((
            vec![ki + 2],
            "principal point cx".into(),
            KEPT_PRINCIPAL_POINT_CHANGE_PX,
            "px",
            "--intrinsics",
        ));
        kept.push((
            vec![ki + 3],
            "principal point cy".into(),
            KEPT_PRINCIPAL_POINT_CHANGE_PX,
            "px",
            "--intrinsics",
        ));
    }
    if !o.distortion {
        kept.push((vec![di], "radial distortion k1".into(), KEPT_DISTORTION_CHANGE, "", "--distortion"));
        kept.push((vec![di + 1], "radial distortion k2".into(), KEPT_DISTORTION_CHANGE, "", "--distortion"));
    }
    if !o.leds {
        kept.push(((li..li + ln).collect(), "LED model".into(), KEPT_LED_CHANGE_M, "m", "no --no-leds"));
    }
    let kept_columns: Vec<usize> = kept.iter().flat_map(|k| k.0.iter().copied()).collect();
    let estimated: Vec<usize> = (0..w.len).filter(|i| !kept_columns.contains(i)).collect();
    let h = lin.h_full(&wide.basis, w.led);
    let Some(chol) = h.select_rows(&estimated).select_columns(&estimated).cholesky() else {
        return Vec::new();
    };
    // the examined estimates: (row in `estimated`, name and σ's index in the reported layout)
    let position = |col: usize| estimated.iter().position(|&c| c == col);
    let mut examined = Vec::new();
    for (from, to, n) in [
        (w.hand_eye, layout.hand_eye, 6),
        (w.intrinsics, layout.intrinsics, 4),
        (w.distortion, layout.distortion, 2),
    ] {
        if let (Some(f), Some(t)) = (from, to) {
            examined.extend((0..n).filter_map(|i| Some((position(f + i)?, t + i))));
        }
    }
    let mut findings = Vec::new();
    for (columns, what, change, unit, option) in kept {
        // the shift per unit change of each kept coordinate: −H_ee⁻¹ H_ek
        let h_ek = h.select_rows(&estimated).select_columns(&columns);
        let per_unit = -chol.solve(&h_ek);
        for &(row, index) in &examined {
            let shift = if what == "LED model" {
                // the worst direction of the LED model's change: the row's norm
                per_unit.row(row).norm() * change
            } else if what == "focal length" {
                per_unit[(row, 0)] * change * k.fx + per_unit[(row, 1)] * change * k.fy
            } else {
                per_unit[(row, 0)] * change
            };
            let sigmas = (shift / std(index)).abs();
            if sigmas > KEPT_MODEL_SIGMAS {
                let change = match unit {
                    "%" => format!("{:.0} % of the {what}", change * 100.0),
                    "px" => format!("{change} px of the {what}"),
                    "m" => format!("{} mm of the {what} (its worst direction)", change * 1e3),
                    _ => format!("{change} of the {what}"),
                };
                findings.push(Finding::DependsOnKept {
                    parameter: names[index].clone(),
                    kept: what.clone(),
                    change,
                    shift,
                    sigmas,
                    option,
                });
            }
        }
    }
    findings
}

/// Solves the damped normal equations of a calibration with a LED model in the LEDs' own
/// coordinates `δP`, the gauge held by the constraint `Gᵀ δP = 0` (so `δP = Bβ` exactly):
///
/// ```text
/// [A_xx  Cᵀ  0] [δx]   [g_x]      A = H + λ·diag(H) (the LED blocks Dⱼ damped alike)
/// [C     D   G] [δP] = [g_P]      D = blockdiag(Dⱼ): each LED eliminated on its own
/// [0     Gᵀ  0] [μ ]   [0  ]
/// ```
///
/// LED by LED, `Yⱼ = Dⱼ⁻¹[Cⱼ Gⱼ gⱼ]`; then `S = A_xx − ΣCⱼᵀYⱼ` (the other columns), `E = ΣCⱼᵀDⱼ⁻¹Gⱼ`,
/// `W = ΣGⱼᵀDⱼ⁻¹Gⱼ`, and `(S + EW⁻¹Eᵀ)δx = r_x − EW⁻¹r_μ`. O(LEDs · n_x²) for `n_x` other
/// columns, where the dense solve in the gauge-free basis is O(LEDs³). Returns `δᵀHδ` (undamped)
/// and `δ` in the layout (`β = BᵀδP`); `None` when a block is not positive definite.
fn led_solve(
    h: &DMatrix<f64>,
    leds: &LedNormal,
    gauge: &DMatrix<f64>,
    basis: &DMatrix<f64>,
    (ls, len): (usize, usize),
    lambda: f64,
    g: &DVector<f64>,
) -> Option<(f64, DVector<f64>)> {
    use pbvs_core::nalgebra::{Matrix3, SMatrix, Vector6 as V6};
    let outside = &leds.outside;
    let nx = outside.len();
    let damp = |v: f64| v + lambda * v.max(1e-12);
    let h_xx = h.select_rows(outside).select_columns(outside);
    let mut s = h_xx.clone();
    for i in 0..nx {
        s[(i, i)] = damp(h_xx[(i, i)]);
    }
    let mut r_x = DVector::from_fn(nx, |i, _| g[outside[i]]);
    let mut e = DMatrix::<f64>::zeros(nx, 6);
    let (mut w, mut r_mu) = (Matrix6::<f64>::zeros(), V6::<f64>::zeros());
    let mut eliminated = Vec::with_capacity(leds.blocks.len());
    for (j, d) in leds.blocks.iter().enumerate() {
        let mut a: Matrix3<f64> = *d;
        for i in 0..3 {
            a[(i, i)] = damp(d[(i, i)]);
        }
        let chol = a.cholesky()?;
        let c = leds.cross.rows(3 * j, 3);
        let gj: SMatrix<f64, 3, 6> = gauge.fixed_view::<3, 6>(3 * j, 0).into_owned();
        let y_c = chol.solve(&c.into_owned());
        let y_g = chol.solve(&gj);
        let y = chol.solve(&leds.g.fixed_rows::<3>(3 * j).into_owned());
        s -= c.transpose() * &y_c;
        e += c.transpose() * y_g;
        w += gj.transpose() * y_g;
        r_x -= c.transpose() * y;
        r_mu -= gj.transpose() * y;
        eliminated.push((y_c, y_g, y));
    }
    let w_chol = w.cholesky()?;
    let w_inv_et = DMatrix::from_fn(6, nx, |r, c| {
        let col = w_chol.solve(&V6::from_fn(|i, _| e[(c, i)]));
        col[r]
    });
    let m = &s + &e * &w_inv_et;
    let w_inv_rmu = w_chol.solve(&r_mu);
    let rhs = &r_x - &e * DVector::from_column_slice(w_inv_rmu.as_slice());
    let dx = m.cholesky()?.solve(&rhs);
    // μ = −W⁻¹(r_μ + Eᵀδx)
    let et_dx = e.tr_mul(&dx);
    let mu = -w_chol.solve(&(r_mu + V6::from_column_slice(et_dx.as_slice())));
    let mut dp = DVector::<f64>::zeros(3 * eliminated.len());
    let mut quadratic = dx.dot(&(&h_xx * &dx));
    for (j, (y_c, y_g, y)) in eliminated.iter().enumerate() {
        let d: Vector3<f64> = y - y_c * &dx - y_g * mu;
        dp.fixed_rows_mut::<3>(3 * j).copy_from(&d);
        let cdx = leds.cross.rows(3 * j, 3) * &dx;
        quadratic += 2.0 * d.dot(&Vector3::from_column_slice(cdx.as_slice())) + d.dot(&(leds.blocks[j] * d));
    }
    let mut delta = DVector::zeros(h.nrows());
    for (i, &col) in outside.iter().enumerate() {
        delta[col] = dx[i];
    }
    delta.rows_mut(ls, len).copy_from(&basis.tr_mul(&dp));
    Some((quadratic, delta))
}

/// Solves `(H + λ·diag(H))·δ = g` for the block-arrow `H` of a calibration: each log's 6 × 6
/// starting-pose block couples only to the shared models (the last rows), so the logs' blocks are
/// eliminated one by one (the Schur complement of the shared block): O(logs·6²·m + m³) for `m`
/// shared parameters instead of the dense factorisation's O((6·logs + m)³). `None` when a block
/// is not positive definite.
fn block_arrow_solve(h: &DMatrix<f64>, lambda: f64, logs: usize, g: &DVector<f64>) -> Option<DVector<f64>> {
    let n = h.nrows();
    let first = 6 * logs;
    let m = n - first;
    let damped = |i: usize| h[(i, i)] + lambda * h[(i, i)].max(1e-12);
    let mut schur = h.view((first, first), (m, m)).into_owned();
    for i in 0..m {
        schur[(i, i)] = damped(first + i);
    }
    let mut rhs = g.rows(first, m).into_owned();
    let mut eliminated = Vec::with_capacity(logs);
    for log in 0..logs {
        let s = 6 * log;
        let mut a = Matrix6::<f64>::from_fn(|r, c| h[(s + r, s + c)]);
        for i in 0..6 {
            a[(i, i)] = damped(s + i);
        }
        let chol = a.cholesky()?;
        let b = h.view((s, first), (6, m));
        // X = A⁻¹B (6 × m), y = A⁻¹g_log
        let mut x = DMatrix::<f64>::zeros(6, m);
        for c in 0..m {
            let col = chol.solve(&Vector6::from_fn(|r, _| b[(r, c)]));
            x.set_column(c, &col);
        }
        let y = chol.solve(&Vector6::from_fn(|r, _| g[s + r]));
        schur -= b.transpose() * &x;
        rhs -= b.transpose() * y;
        eliminated.push((x, y));
    }
    let shared = if m > 0 { schur.cholesky()?.solve(&rhs) } else { DVector::zeros(0) };
    let mut delta = DVector::zeros(n);
    for (log, (x, y)) in eliminated.iter().enumerate() {
        let d = y - x * &shared;
        delta.rows_mut(6 * log, 6).copy_from(&d);
    }
    delta.rows_mut(first, m).copy_from(&shared);
    Some(delta)
}

/// Calibrates the models of one or more servo logs of a static target, jointly: one starting
/// pose per log, every other model shared.
///
/// Each log's `observations` are its images (labelled LED points, in time order; points with an
/// id the target lacks, repeated ids or non-finite pixels are skipped), its `twists` the
/// commanded camera twists with the instants they were sent (each held until the next), on the
/// images' clock. `intrinsics` and `target` are the nominal models.
///
/// # Errors
/// [`CalibrationError`]: too few usable frames in a log, no commanded motion in any, images out
/// of order, no starting pose, a fit that diverges behind the camera, or a singular information
/// matrix.
pub fn calibrate(
    logs: &[Log<'_>],
    intrinsics: PinholeIntrinsics,
    target: &LedTarget,
    options: &CalibrationOptions,
) -> Result<Calibration, CalibrationError> {
    calibrate_with_progress(logs, intrinsics, target, options, &mut |_, _| {})
}

/// As [`calibrate`], calling `progress(done, expected)` after each solve at a fixed time offset
/// (the profile's points: the scan, the search, the interval's ends; `expected` is an estimate
/// of their number, [`EXPECTED_SOLVES`] with a time offset).
///
/// # Errors
/// As [`calibrate`].
pub fn calibrate_with_progress(
    logs: &[Log<'_>],
    intrinsics: PinholeIntrinsics,
    target: &LedTarget,
    options: &CalibrationOptions,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<Calibration, CalibrationError> {
    if logs.iter().all(|l| l.twists.iter().all(|(_, u)| u.to_vector().norm() == 0.0)) {
        return Err(CalibrationError::NoMotion);
    }
    if let Some(s) = options.pixel_std_px
        && !(s.is_finite() && s > 0.0)
    {
        return Err(CalibrationError::InvalidOption("pixel_std_px must be finite and > 0"));
    }
    let p = &options.prior;
    if ![
        p.led_m,
        p.hand_eye_translation_m,
        p.hand_eye_rotation_rad,
        p.time_offset_s,
        p.focal_fraction,
        p.principal_point_px,
        p.radial_distortion,
    ]
    .iter()
    .all(|v| v.is_finite() && *v > 0.0)
    {
        return Err(CalibrationError::InvalidOption("prior standard deviations must be finite and > 0"));
    }
    let n_leds = target.len();
    let mut skipped = 0;
    let mut segments = Vec::new();
    let mut starts = Vec::new();
    let mut lm = LmPnp::new(intrinsics, target.clone());
    let (mut per_frame_ss, mut per_frame_dof) = (0.0, 0usize);
    for (log, data) in logs.iter().enumerate() {
        if let Some(index) = data.observations.windows(2).position(|w| w[1].stamp < w[0].stamp) {
            return Err(CalibrationError::UnorderedImages { log, index: index + 1 });
        }
        let mut usable = Vec::new();
        for obs in data.observations {
            let mut seen = vec![false; n_leds];
            let mut points = Vec::new();
            for lp in &obs.points {
                match lp.id.map(|id| id as usize) {
                    Some(j) if j < n_leds && !seen[j] && lp.uv.x.is_finite() && lp.uv.y.is_finite() => {
                        seen[j] = true;
                        points.push((j, lp.uv));
                    }
                    _ => skipped += 1,
                }
            }
            if points.len() >= MIN_POINTS {
                usable.push((obs, points));
            } else {
                skipped += points.len();
            }
        }
        if usable.len() < MIN_FRAMES {
            return Err(CalibrationError::TooFewFrames { log, frames: usable.len(), required: MIN_FRAMES });
        }
        // The pixel noise each frame shows on its own (its own pose, the nominal models): what the
        // calibrated models' residual is held against, whatever they got wrong about the motion.
        for (obs, points) in &usable {
            if points.len() > 3
                && let Ok(e) = lm.estimate(obs)
            {
                for (j, uv) in points {
                    if let Some(q) = intrinsics.project(&(e.c_from_o * target.points_in_object()[*j])) {
                        per_frame_ss += (q - uv).norm_squared();
                    }
                }
                per_frame_dof += 2 * points.len() - 6;
            }
        }
        let base = usable[0].0.stamp;
        starts.push(lm.estimate(usable[0].0).map_err(|e| CalibrationError::NoStart(log, e))?.c_from_o);
        let frames = usable
            .iter()
            .map(|(obs, points)| Frame {
                t: (i128::from(obs.stamp.0) - i128::from(base.0)) as f64 * 1e-9,
                points: points.clone(),
            })
            .collect();
        segments.push(Segment { frames, path: CommandPath::new(data.twists, base) });
    }
    let nominal_leds = target.points_in_object().to_vec();
    let basis = if options.leds { gauge_free_basis(&nominal_leds) } else { DMatrix::zeros(3 * n_leds, 0) };
    let layout = Layout::new(options, basis.ncols(), segments.len());
    // τ is not a Gauss–Newton unknown: with images exposed at the instants the commands change
    // (a triggered camera, the ideal simulation), the likelihood has a kink in τ at the truth.
    // The other parameters are solved at fixed τ, and τ found on that profile (docs).
    let fixed_tau_options = CalibrationOptions { time_offset: false, ..*options };
    let solve_layout = Layout::new(&fixed_tau_options, basis.ncols(), segments.len());
    let problem = Problem {
        segments,
        gauge: gauge_directions(&nominal_leds),
        nominal_leds,
        nominal_k: intrinsics,
        basis,
        layout: solve_layout,
        options,
    };
    let start = State {
        t0: starts,
        e: Pose::identity(),
        tau: 0.0,
        beta: DVector::zeros(layout.led.map_or(0, |l| l.1)),
        k: intrinsics,
        radial: [0.0; 2],
    };

    // The nominal models' fit: only the starting poses free.
    let nominal_options = CalibrationOptions {
        leds: false,
        hand_eye: false,
        time_offset: false,
        intrinsics: false,
        distortion: false,
        ..*options
    };
    let nominal_problem = Problem {
        layout: Layout::new(&nominal_options, 0, problem.segments.len()),
        basis: DMatrix::zeros(3 * n_leds, 0),
        gauge: problem.gauge.clone(),
        options: &nominal_options,
        segments: problem.segments.clone(),
        nominal_leds: problem.nominal_leds.clone(),
        nominal_k: intrinsics,
    };
    let nominal_start = State { beta: DVector::zeros(0), ..start.clone() };
    let (nominal_state, nominal_lin, _) =
        nominal_problem.solve(nominal_start, options.pixel_std_px.unwrap_or(1.0))?;
    let points: usize = problem.segments.iter().flat_map(|s| &s.frames).map(|f| f.points.len()).sum();
    let nominal_rms_px = (nominal_lin.pixel_ss / points as f64).sqrt();

    let start = State { t0: nominal_state.t0, ..start };
    let mut iterations = 0;
    let tau_prior = |tau: f64| if options.time_offset { 0.5 * (tau / p.time_offset_s).powi(2) } else { 0.0 };
    // The profile: the cost minimised over every other parameter at a given τ.
    let expected = if options.time_offset { EXPECTED_SOLVES } else { 2 };
    let mut solves = 0;
    let mut profile =
        |from: &State, tau: f64, sigma: f64| -> Result<(f64, State, Linearised), CalibrationError> {
            let (state, lin, n) = problem.solve(State { tau, ..from.clone() }, sigma)?;
            iterations += n;
            solves += 1;
            progress(solves, expected.max(solves));
            Ok((lin.cost + tau_prior(tau), state, lin))
        };
    let sigma0 = options.pixel_std_px.unwrap_or(1.0);
    let (mut best_cost, mut state, mut lin) = profile(&start, 0.0, sigma0)?;
    if options.time_offset {
        // a scan of ±0.2 s in 10 ms, then golden-section search about the best
        let mut from = state.clone();
        let steps = (TIME_OFFSET_SCAN_S / TIME_OFFSET_SCAN_STEP_S).round() as i32;
        for k in (-steps..=steps).filter(|&k| k != 0) {
            let tau = f64::from(k) * TIME_OFFSET_SCAN_STEP_S;
            if let Ok((cost, st, l)) = profile(&from, tau, sigma0) {
                from = st.clone();
                if cost < best_cost {
                    (best_cost, state, lin) = (cost, st, l);
                }
            }
        }
        let g = 0.5 * (5f64.sqrt() - 1.0);
        let (mut a, mut b) = (state.tau - TIME_OFFSET_SCAN_STEP_S, state.tau + TIME_OFFSET_SCAN_STEP_S);
        let from = state.clone();
        while b - a > 1e-6 {
            let (c, d) = (b - g * (b - a), a + g * (b - a));
            let (fc, fd) = (profile(&from, c, sigma0)?.0, profile(&from, d, sigma0)?.0);
            if fc < fd { b = d } else { a = c }
        }
        let (cost, st, l) = profile(&from, 0.5 * (a + b), sigma0)?;
        if cost < best_cost {
            (state, lin) = (st, l);
        }
    }
    let dof = (2 * points).saturating_sub(layout.len).max(1);
    let sigma = match options.pixel_std_px {
        Some(s) => s,
        None => {
            // Re-weigh the data against the priors at the noise the residual shows.
            let s = (lin.pixel_ss / dof as f64).sqrt().max(MIN_PIXEL_STD_PX);
            let (_, st, l) = profile(&state, state.tau, s)?;
            (state, lin) = (st, l);
            s
        }
    };
    let conditional = lin
        .h_full(&problem.basis, problem.layout.led)
        .cholesky()
        .ok_or(CalibrationError::Singular)?
        .inverse();
    let covariance = match layout.tau {
        None => conditional,
        Some(tau_index) => {
            // σ_τ from the profile's likelihood-ratio interval (a cost 0.5 above its minimum, on
            // each side), and the others' marginal covariance by the delta method:
            // Σ = Σ_{|τ} + (∂θ/∂τ) σ_τ² (∂θ/∂τ)ᵀ, with ∂θ/∂τ from the solutions at the ends.
            let (tau, base) = (state.tau, lin.cost + tau_prior(state.tau));
            let mut end = |direction: f64| -> Result<(f64, State), CalibrationError> {
                let (mut inside, mut step) = (0.0f64, 1e-4);
                let mut outside = None;
                while step < 1.0 {
                    let (cost, st, _) = profile(&state, tau + direction * step, sigma)?;
                    if cost - base >= 0.5 {
                        outside = Some((step, st));
                        break;
                    }
                    inside = step;
                    step *= 2.0;
                }
                let Some((mut hi, mut at)) = outside else { return Ok((1.0, state.clone())) };
                let mut lo = inside;
                for _ in 0..12 {
                    let mid = 0.5 * (lo + hi);
                    let (cost, st, _) = profile(&state, tau + direction * mid, sigma)?;
                    if cost - base >= 0.5 {
                        (hi, at) = (mid, st);
                    } else {
                        lo = mid;
                    }
                }
                Ok((0.5 * (lo + hi), at))
            };
            let (up, at_up) = end(1.0)?;
            let (down, at_down) = end(-1.0)?;
            let sigma_tau = 0.5 * (up + down);
            let slope = problem.difference(&at_up, &at_down) / (up + down);
            let n = layout.len;
            let full = |i: usize| if i < tau_index { i } else { i + 1 };
            let mut c = DMatrix::zeros(n, n);
            let s2 = sigma_tau * sigma_tau;
            for i in 0..n - 1 {
                for j in 0..n - 1 {
                    c[(full(i), full(j))] = conditional[(i, j)] + slope[i] * slope[j] * s2;
                }
                c[(full(i), tau_index)] = slope[i] * s2;
                c[(tau_index, full(i))] = slope[i] * s2;
            }
            c[(tau_index, tau_index)] = s2;
            c
        }
    };
    let std = |i: usize| covariance[(i, i)].max(0.0).sqrt();

    let leds = problem.leds(&state);
    let led_cov = layout.led.map(|(s, len)| {
        let c = covariance.view((s, s), (len, len));
        &problem.basis * c * problem.basis.transpose()
    });
    let led_std_m = (0..n_leds)
        .map(|j| match &led_cov {
            Some(c) => Vector3::from_fn(|a, _| c[(3 * j + a, 3 * j + a)].max(0.0).sqrt()),
            None => Vector3::zeros(),
        })
        .collect();

    let mut names: Vec<String> = (0..layout.segments)
        .flat_map(|s| ["ρx", "ρy", "ρz", "φx", "φy", "φz"].map(|c| format!("log {s} T0.{c}")))
        .collect();
    if layout.hand_eye.is_some() {
        names.extend(
            ["hand_eye.ρx", "hand_eye.ρy", "hand_eye.ρz", "hand_eye.φx", "hand_eye.φy", "hand_eye.φz"]
                .map(String::from),
        );
    }
    if layout.tau.is_some() {
        names.push("time_offset".into());
    }
    if let Some((_, len)) = layout.led {
        names.extend((0..len).map(|i| format!("led_shape.{i}")));
    }
    if layout.intrinsics.is_some() {
        names.extend(["fx", "fy", "cx", "cy"].map(String::from));
    }
    if layout.distortion.is_some() {
        names.extend(["k1", "k2"].map(String::from));
    }

    let mut unexcited = Vec::new();
    let mut check = |name: String, posterior: f64, prior: f64| {
        if posterior > UNEXCITED_RATIO * prior {
            unexcited.push(Unexcited { parameter: name, posterior_std: posterior, prior_std: prior });
        }
    };
    if let Some(s) = layout.hand_eye {
        for a in 0..3 {
            check(names[s + a].clone(), std(s + a), p.hand_eye_translation_m);
            check(names[s + 3 + a].clone(), std(s + 3 + a), p.hand_eye_rotation_rad);
        }
    }
    if let Some(s) = layout.tau {
        check(names[s].clone(), std(s), p.time_offset_s);
    }
    if let Some(c) = &led_cov {
        // each LED coordinate against the prior it has after the gauge (σ²·Pᵢᵢ, P the projector)
        let projector = &problem.basis * problem.basis.transpose();
        for j in 0..n_leds {
            for (a, axis) in ["x", "y", "z"].iter().enumerate() {
                let i = 3 * j + a;
                let prior = p.led_m * projector[(i, i)].max(0.0).sqrt();
                check(format!("led {j} {axis}"), c[(i, i)].max(0.0).sqrt(), prior);
            }
        }
    }
    if let Some(s) = layout.intrinsics {
        check("fx".into(), std(s), p.focal_fraction * intrinsics.fx);
        check("fy".into(), std(s + 1), p.focal_fraction * intrinsics.fy);
        check("cx".into(), std(s + 2), p.principal_point_px);
        check("cy".into(), std(s + 3), p.principal_point_px);
    }
    if let Some(s) = layout.distortion {
        check("k1".into(), std(s), p.radial_distortion);
        check("k2".into(), std(s + 1), p.radial_distortion);
    }

    let per_frame_pixel_std_px = (per_frame_ss / per_frame_dof.max(1) as f64).sqrt();
    let mut findings = Vec::new();
    // The residual against the frames' own noise (the calibrated models' σ at the same dof
    // convention).
    let model_std = (lin.pixel_ss / dof as f64).sqrt();
    if per_frame_dof > 0 && model_std > MODEL_RESIDUAL_WARN * per_frame_pixel_std_px.max(MIN_PIXEL_STD_PX) {
        findings.push(Finding::ModelsDoNotExplainImages {
            residual_px: model_std,
            per_frame_px: per_frame_pixel_std_px,
        });
    }
    if layout.tau.is_some() && state.tau.abs() >= TIME_OFFSET_SCAN_S - 0.5 * TIME_OFFSET_SCAN_STEP_S {
        findings.push(Finding::TimeOffsetAtScanEdge { time_offset_s: state.tau, scan_s: TIME_OFFSET_SCAN_S });
    }
    // Estimates far out in their priors: (θ − θ_nominal)/σ_prior.
    let mut far = |parameter: String, z: f64| {
        if z.abs() > FAR_PRIOR_SIGMAS {
            findings.push(Finding::FarFromNominal { parameter, prior_sigmas: z });
        }
    };
    if layout.hand_eye.is_some() {
        let (t, phi) = (state.e.translation.vector, theta_u(&state.e.rotation));
        for (a, axis) in ["x", "y", "z"].iter().enumerate() {
            far(format!("hand_eye.t{axis}"), t[a] / p.hand_eye_translation_m);
            far(format!("hand_eye.θu{axis}"), phi[a] / p.hand_eye_rotation_rad);
        }
    }
    if layout.tau.is_some() {
        far("time_offset".into(), state.tau / p.time_offset_s);
    }
    for (j, (led, nominal)) in leds.iter().zip(target.points_in_object()).enumerate() {
        for (a, axis) in ["x", "y", "z"].iter().enumerate() {
            far(format!("led {j} {axis}"), (led[a] - nominal[a]) / p.led_m);
        }
    }
    if layout.intrinsics.is_some() {
        far("fx".into(), (state.k.fx / intrinsics.fx - 1.0) / p.focal_fraction);
        far("fy".into(), (state.k.fy / intrinsics.fy - 1.0) / p.focal_fraction);
        far("cx".into(), (state.k.cx - intrinsics.cx) / p.principal_point_px);
        far("cy".into(), (state.k.cy - intrinsics.cy) / p.principal_point_px);
    }
    if layout.distortion.is_some() {
        far("k1".into(), state.radial[0] / p.radial_distortion);
        far("k2".into(), state.radial[1] / p.radial_distortion);
    }
    findings.extend(depends_on_kept(&problem, options, &state, sigma, &layout, &names, &std));
    // Pairs the log identifies only jointly (the starting poses left aside: they always are).
    let first_model = 6 * layout.segments;
    for i in first_model..layout.len {
        for j in i + 1..layout.len {
            let r = covariance[(i, j)] / (std(i) * std(j));
            if r.abs() > CONFOUNDED_CORRELATION
                && !(names[i].starts_with("led_shape") && names[j].starts_with("led_shape"))
            {
                findings.push(Finding::Confounded {
                    first: names[i].clone(),
                    second: names[j].clone(),
                    correlation: r,
                });
            }
        }
    }

    Ok(Calibration {
        leds,
        led_std_m,
        time_offset_s: state.tau,
        time_offset_std_s: layout.tau.map_or(0.0, std),
        hand_eye: state.e,
        hand_eye_std: layout.hand_eye.map_or(Vector6::zeros(), |s| Vector6::from_fn(|i, _| std(s + i))),
        intrinsics: state.k,
        intrinsics_std: layout.intrinsics.map(|s| [std(s), std(s + 1), std(s + 2), std(s + 3)]),
        radial_distortion: state.radial,
        radial_distortion_std: layout.distortion.map(|s| [std(s), std(s + 1)]),
        c_from_o_first: state.t0,
        pixel_std_px: sigma,
        pixel_std_estimated: options.pixel_std_px.is_none(),
        reprojection_rms_px: (lin.pixel_ss / points as f64).sqrt(),
        nominal_rms_px,
        iterations,
        frames: problem.segments.iter().map(|s| s.frames.len()).sum(),
        points,
        skipped_points: skipped,
        unexcited,
        per_frame_pixel_std_px,
        findings,
        parameter_names: names,
        covariance,
        led_basis: problem.basis.clone(),
        led_range: layout.led,
    })
}

#[cfg(test)]
mod tests;
