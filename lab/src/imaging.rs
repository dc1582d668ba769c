//! `--sensor image`: the simulated camera forms an image of the LED target and a detector finds
//! the LEDs in it, so the loop runs render → detect → match → estimate.
//!
//! [`ImagingPlant`] wraps the simulated robot and camera ([`SimulatedEyeInHand`]): it steps the
//! robot as the plain plant does, and for each observation renders the exposure that ended at
//! `now − latency` along the true motion (with the true camera and the true LED positions), then
//! detects the blobs — in tracking windows around the previous image's blobs when it had one per
//! LED, else in the whole frame — undoes the lens distortion with the camera's calibration, and
//! returns the points without ids, stamped at mid-exposure. The matcher labels them.

use pbvs_core::{GroundTruth, Observation, Plant, PlantError, Timestamp, Twist, nalgebra::Point2};
use pbvs_datasets::image::DecodedImage;
use pbvs_imaging::{DetectorConfig, LedDetector, Mode, RenderConfig, Renderer};
use pbvs_plants::SimulatedEyeInHand;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// `[image]`: the image sensor's renderer and detector (used with `[sensor] model = "image"`).
#[derive(Clone, Debug, PartialEq, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImageSensorConfig {
    /// The camera's image formation: LEDs, lens, exposure, sensor.
    pub render: RenderConfig,
    /// The LED detector.
    pub detector: DetectorConfig,
    /// Render only windows of this half-size (px) around the LEDs once they are tracked (the
    /// rest of the frame is the background's median grey level): the same detections at a
    /// fraction of the cost, for long studies. Default `None`: every pixel.
    pub windows_px: Option<f64>,
}

/// Where an [`ImagingPlant`] leaves each image it renders (the latest only), for a recorder.
#[derive(Clone, Debug, Default)]
pub struct ImageSink(std::sync::Arc<std::sync::Mutex<Option<(Timestamp, DecodedImage)>>>);

impl ImageSink {
    /// The latest image, taken out.
    #[must_use]
    pub fn take(&self) -> Option<(Timestamp, DecodedImage)> {
        self.0.lock().ok().and_then(|mut s| s.take())
    }

    fn put(&self, stamp: Timestamp, image: &pbvs_imaging::GrayImage) {
        if let Ok(mut s) = self.0.lock() {
            *s = Some((
                stamp,
                DecodedImage {
                    width: image.width(),
                    height: image.height(),
                    bit_depth: image.bit_depth(),
                    pixels: image.pixels().to_vec(),
                },
            ));
        }
    }
}

/// How the detector did over a run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DetectorCounts {
    /// Images.
    pub images: usize,
    /// Images searched in tracking windows.
    pub tracked: usize,
    /// Images where tracking lost a blob and the full frame was searched.
    pub fell_back: usize,
    /// Blobs found in all.
    pub blobs: usize,
}

/// The simulated robot with an image sensor.
pub struct ImagingPlant {
    inner: SimulatedEyeInHand<ChaCha8Rng>,
    renderer: Renderer,
    detector: LedDetector,
    rng: ChaCha8Rng,
    previous: Vec<Point2<f64>>,
    counts: DetectorCounts,
    windows_px: Option<f64>,
    sink: Option<ImageSink>,
}

impl ImagingPlant {
    /// The image sensor on `inner` (whose sensor model gives the latency; its point-noise
    /// settings are not used), its noise drawn from `seed`.
    ///
    /// # Errors
    /// A renderer or detector setting out of range, named.
    pub fn new(
        inner: SimulatedEyeInHand<ChaCha8Rng>,
        config: &ImageSensorConfig,
        seed: u64,
    ) -> Result<Self, String> {
        let renderer =
            Renderer::new(config.render.clone(), *inner.true_intrinsics(), inner.true_target().clone())
                .map_err(|e| e.to_string())?;
        let mut detector_config = config.detector;
        // The detector weighs its fit by the sensor's shot noise when it knows the gain.
        detector_config.gain_dn_per_e = detector_config.gain_dn_per_e.or(Some(config.render.sensor.gain()));
        let detector = LedDetector::new(detector_config).map_err(|e| e.to_string())?;
        // The image noise has its own stream, so that the plant's other draws stay as they were.
        let rng = ChaCha8Rng::seed_from_u64(seed ^ 0x1A6E_5E75_0D17_C0DE);
        if let Some(r) = config.windows_px
            && !(r >= config.detector.search_radius_px + 4.0 && r <= 1e4)
        {
            return Err(format!(
                "image.windows_px = {r} must exceed the detector's search radius by 4 px at least (and be at most 1e4)"
            ));
        }
        Ok(Self {
            inner,
            renderer,
            detector,
            rng,
            previous: Vec::new(),
            counts: DetectorCounts::default(),
            windows_px: config.windows_px,
            sink: None,
        })
    }

    /// Leaves each rendered image in `sink` (what `pbvs run --sensor image --record` writes).
    #[must_use]
    pub fn with_image_sink(mut self, sink: ImageSink) -> Self {
        self.sink = Some(sink);
        self
    }

    /// How the detector did so far.
    #[must_use]
    pub fn counts(&self) -> DetectorCounts {
        self.counts
    }
}

impl Plant for ImagingPlant {
    fn step(&mut self, camera_twist: &Twist, dt_secs: f64) -> Result<Twist, PlantError> {
        self.inner.step(camera_twist, dt_secs)
    }

    fn observe(&mut self) -> Result<Observation, PlantError> {
        let exposure = &self.renderer.config().exposure;
        let t_end = self.inner.time_secs() - self.inner.sensor_model().latency_s;
        let t_start = t_end - exposure.duration_s;
        let mid = 0.5 * (t_start + t_end) + 0.5 * exposure.interlace_offset_s.unwrap_or(0.0);
        let inner = &self.inner;
        let leds = inner.true_target().len();
        let tracking = self.previous.len() == leds;
        let pose_at = |t: f64| inner.true_c_from_o_at(t);
        let rendered = match self.windows_px {
            Some(r) if tracking => self.renderer.render_windows(&pose_at, t_start, r, &mut self.rng),
            _ => self.renderer.render(&pose_at, t_start, &mut self.rng),
        };
        let detection = if tracking {
            self.detector.track(&rendered.image, &self.previous)
        } else {
            self.detector.detect(&rendered.image)
        }
        .map_err(|e| PlantError::Sensor { message: e.to_string() })?;
        self.counts.images += 1;
        self.counts.blobs += detection.blobs.len();
        match detection.mode {
            Mode::Tracked => self.counts.tracked += 1,
            Mode::FellBack { .. } => self.counts.fell_back += 1,
            Mode::Full => {}
        }
        self.previous = detection.blobs.iter().map(|b| b.uv_px).collect();
        let distortion = self.renderer.config().optics.distortion;
        let stamp = Timestamp::from_secs(mid.max(0.0));
        if let Some(sink) = &self.sink {
            sink.put(stamp, &rendered.image);
        }
        let mut obs = detection.observation(stamp, self.inner.intrinsics(), Some(&distortion));
        obs.ground_truth_c_from_o = Some(self.inner.true_c_from_o_at(mid));
        Ok(obs)
    }

    fn ground_truth(&self) -> Option<GroundTruth> {
        Some(self.inner.truth())
    }

    fn now(&self) -> Option<Timestamp> {
        self.inner.now()
    }
}
