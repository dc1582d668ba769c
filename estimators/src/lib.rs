//! # pbvs_estimators — pose estimators and pose filters
//!
//! * [`Posit`]: DeMenthon & Davis' POSIT for non-coplanar points, iterated to convergence.
//! * [`CoplanarPosit`]: Oberkampf, DeMenthon & Davis' POSIT for planar targets, both poses.
//! * [`LmPnp`]: Levenberg–Marquardt PnP on SE(3), from 4 points, POSIT or warm start.
//! * [`FeatureEkf`]: a Wilson-style 12-state EKF over the LEDs' pixels, error-state on SE(3).
//! * [`LedMatcher`], [`Matched`]: LED correspondence for identical (unlabeled) LEDs.
//! * [`TruthEstimator`]: returns the ground truth an observation carries (ideal-sensor runs).
//! * [`Passthrough`]: the identity [`PoseFilter`](pbvs_core::PoseFilter).
//! * [`CvKalman`]: a constant-velocity Kalman filter on SE(3) over pose estimates.
//! * [`project_with_jacobian`]: a pixel and its Jacobian for a left SE(3) perturbation.
//! * [`PixelNoiseEstimate`]: a log's pixel noise σ from per-frame fits.
//!
//! Frames: `c` camera, `o` object (the LED target). Estimates are ᶜTₒ (`c_from_o`).
//!
//! ```
//! use pbvs_core::{LedPoint, LedTarget, Observation, PinholeIntrinsics, PoseEstimator, Situation};
//! use pbvs_estimators::Posit;
//!
//! let intrinsics = PinholeIntrinsics::default();
//! let target = LedTarget::tetrahedron(0.10);
//! let c_from_o = Situation::new(0.05, -0.02, 0.8, 10.0, -20.0, 30.0).to_pose();
//! let points = target.points_in_object().iter().enumerate().map(|(id, p)| LedPoint {
//!     id: Some(id as u32),
//!     uv: intrinsics.project(&(c_from_o * p)).unwrap(),
//! });
//! let observation = Observation { points: points.collect(), ..Default::default() };
//! let estimate = Posit::new(intrinsics, target).estimate(&observation)?;
//! assert!((estimate.c_from_o.translation.vector - c_from_o.translation.vector).norm() < 1e-9);
//! # Ok::<(), pbvs_core::EstimateError>(())
//! ```

mod cv_kalman;
mod feature;
mod lm_pnp;
mod matcher;
mod noise;
mod passthrough;
mod posit;
mod posit_coplanar;
mod projection;
pub use projection::project_with_jacobian;
mod se3_cv;
mod small_linalg;
mod truth;

pub use cv_kalman::CvKalman;
pub use feature::{EkfUpdate, FeatureEkf, IEKF_DEFAULT_MAX_ITERATIONS, UnscentedParams};
pub use lm_pnp::{LmInit, LmPnp};
pub use matcher::{LedMatcher, MAX_EXHAUSTIVE_LEDS, MatchReport, Matched, MirrorPose};
pub use noise::{OUTLIER_FRAME_FACTOR, PixelNoiseEstimate};
pub use passthrough::Passthrough;
pub use pbvs_core::ProcessNoise;
pub use posit::Posit;
pub use posit_coplanar::{CoplanarPosit, CoplanarSolutions};
pub use truth::TruthEstimator;
