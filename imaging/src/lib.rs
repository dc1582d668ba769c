//! # pbvs_imaging — from pixels to LED points, and back
//!
//! The image level of pbvs, usable on its own:
//!
//! * [`Renderer`]: forms a camera's image of the LED target, deterministic from a seed —
//!   radiometry (each LED an emitter of given intensity and `cos^m` pattern, irradiance falling
//!   with the square of the distance, aperture, exposure, quantum efficiency, gain), optics (a
//!   Gaussian PSF with defocus, Brown–Conrady distortion, optional vignetting), motion (the
//!   exposure integrated along the camera's true motion, optionally as two interlaced fields)
//!   and the sensor (shot noise, read noise, dark level, full-well saturation, 8- or 12-bit
//!   quantisation, background light, distractor blobs).
//! * [`LedDetector`]: finds the LED blobs of an image, full frame or tracking windows around
//!   predicted points, with a sub-pixel centroid and a Gaussian-fit refinement, and returns
//!   them as an unlabelled [`pbvs_core::Observation`] (the matcher labels them).
//! * [`crb`]: the Cramér–Rao bound of a spot's centre, what no unbiased detector can beat.
//!
//! The physics and the detector's method are in `docs/led-imaging.md`.

pub mod crb;
mod detect;
mod error;
mod image;
pub mod psf;
mod render;
pub mod sensor;

pub use detect::{Blob, Detection, DetectorConfig, FIT_STEP_TOLERANCE_PX, LedDetector, Mode, Threshold};
pub use error::{DetectError, ImageError, RenderError};
pub use image::{GrayImage, MAX_PIXELS, max_value};
pub use render::{
    Distractor, EmitterConfig, ExposureConfig, LedTruth, MeanImage, OpticsConfig, RenderConfig, Rendered,
    Renderer,
};
pub use sensor::PixelSensor;
