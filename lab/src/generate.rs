//! `pbvs dataset generate`: the shipped logs of `datasets/data/`, reproducible byte for byte
//! from their seeds.

use std::collections::BTreeMap;
use std::path::Path;

use pbvs_core::{
    GroundTruth, LedTarget, Observation, PinholeIntrinsics, Plant, PlantError, Timestamp, Twist,
    sampling::random_c_from_o,
};
use pbvs_datasets::{DatasetError, EpisodeWriter};
use pbvs_plants::SimulatedEyeInHand;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::{EstimatorKind, Scenario, output::AtomicFile, parts, record::Recorder};

/// A plant whose camera loses LEDs on a schedule: `(first frame, last frame, LEDs kept)`.
pub struct Occluding<P> {
    inner: P,
    schedule: Vec<(usize, usize, usize)>,
    frame: usize,
}

impl<P: Plant> Occluding<P> {
    /// Wraps `inner`; frames in `[first, last)` keep only their first `kept` LEDs.
    pub fn new(inner: P, schedule: Vec<(usize, usize, usize)>) -> Self {
        Self { inner, schedule, frame: 0 }
    }
}

impl<P: Plant> Plant for Occluding<P> {
    fn step(&mut self, twist: &Twist, dt_secs: f64) -> Result<Twist, PlantError> {
        self.inner.step(twist, dt_secs)
    }

    fn observe(&mut self) -> Result<Observation, PlantError> {
        let mut obs = self.inner.observe()?;
        if let Some(&(_, _, kept)) = self.schedule.iter().find(|(a, b, _)| (*a..*b).contains(&self.frame)) {
            obs.points.truncate(kept);
        }
        self.frame += 1;
        Ok(obs)
    }

    fn ground_truth(&self) -> Option<GroundTruth> {
        self.inner.ground_truth()
    }

    fn now(&self) -> Option<pbvs_core::Timestamp> {
        self.inner.now()
    }
}

fn invalid(e: impl std::fmt::Display) -> DatasetError {
    DatasetError::Io(std::io::Error::other(e.to_string()))
}

/// Records `scenario` to `path`; with `occlusion`, its simulated plant (every sensor and robot
/// model of the scenario) is wrapped in [`Occluding`].
fn record(
    scenario: &Scenario,
    path: &Path,
    occlusion: Option<Vec<(usize, usize, usize)>>,
) -> Result<(), DatasetError> {
    let mut recorder = Recorder::create(path, scenario, pbvs_datasets::LogFormat::Json)?;
    scenario.validate().map_err(invalid)?;
    // An image sensor's run records its images too.
    let sink = (scenario.sensor.model == crate::SensorKind::Image).then(crate::imaging::ImageSink::default);
    let plant: Box<dyn Plant> = match (&sink, occlusion) {
        (Some(sink), _) => {
            Box::new(parts::image_plant(scenario).map_err(invalid)?.with_image_sink(sink.clone()))
        }
        (None, None) => Box::new(parts::plant(scenario).map_err(invalid)?),
        (None, Some(schedule)) => {
            Box::new(Occluding::new(parts::plant(scenario).map_err(invalid)?, schedule))
        }
    };
    scenario.build_with_plant(plant).run_streaming(scenario.stop_rule(), |s| {
        recorder.step(&s, sink.as_ref().and_then(crate::imaging::ImageSink::take));
        std::ops::ControlFlow::Continue(())
    });
    recorder.finish()
}

/// 200 images of the target at seeded random poses (0.4–1.5 m, rotations up to 40°), one per
/// 80 ms, no motion between them, with σ-px noise.
fn static_poses(path: &Path, sigma: f64, seed: u64) -> Result<(), DatasetError> {
    let k = PinholeIntrinsics::default();
    let target = LedTarget::default();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut file = AtomicFile::create(path)?;
    let handle = file.take_file().ok_or_else(|| invalid("no file"))?;
    let mut w = EpisodeWriter::options().create(handle)?;
    let mut meta = BTreeMap::new();
    meta.insert("pbvs_version".into(), env!("CARGO_PKG_VERSION").into());
    meta.insert("generator".into(), format!("static random poses, 0.4–1.5 m, ≤ 40°, σ = {sigma} px"));
    meta.insert("seed".into(), seed.to_string());
    w.write_metadata("pbvs", meta)?;
    w.write_calibration(&k, Timestamp(0))?;
    w.write_target(&target, Timestamp(0))?;
    for frame in 0..200u64 {
        let c_from_o = random_c_from_o(&mut rng, 40.0);
        let mut plant =
            SimulatedEyeInHand::new(k, target.clone(), c_from_o, ChaCha8Rng::seed_from_u64(rng.next_u64()))
                .noise_std_px(sigma);
        let mut obs = plant.observe().map_err(invalid)?;
        obs.stamp = Timestamp(frame * 80_000_000);
        w.write_observation(&obs)?;
    }
    w.finish()?;
    Ok(file.commit()?)
}

/// The shipped datasets: `(file name, what it holds)`.
pub const DATASETS: [(&str, &str); 10] = [
    ("exp1-0px.mcap", "experiment 1, POSIT + non-linear law, ideal sensor, 200 iterations"),
    ("exp1-0.5px.mcap", "experiment 1, 0.5 px noise (seed 1)"),
    ("exp2-0px.mcap", "experiment 2 (the reverse motion), ideal sensor"),
    ("exp2-0.5px.mcap", "experiment 2, 0.5 px noise (seed 2)"),
    ("static-0.1px.mcap", "200 static random poses at 0.4–1.5 m, ≤ 40°, 0.1 px (seed 10)"),
    ("static-0.5px.mcap", "the same poses' kind at 0.5 px (seed 11)"),
    ("static-1px.mcap", "the same at 1 px (seed 12)"),
    ("occlusion.mcap", "experiment 1 with the EKF, 0.5 px; LEDs drop to 3, 2, 1, 0 for frames 40–79"),
    ("unlabeled.mcap", "experiment 1 with identical LEDs (ids null), 0.5 px, matched (seed 3)"),
    (
        "images-exp1.mcap",
        "experiment 1 through rendered 768 × 576 8-bit images (PNG) and the detector, first 30 frames (seed 5)",
    ),
];

/// Writes every dataset of [`DATASETS`] into `dir`.
///
/// # Errors
/// A file cannot be written.
pub fn generate(dir: &Path) -> Result<(), DatasetError> {
    crate::output::check_dir(dir).map_err(invalid)?;
    std::fs::create_dir_all(dir)?;
    let exp = |n: u8, noise: f64, seed: u64| {
        let mut s = if n == 1 { Scenario::experiment_1() } else { Scenario::experiment_2() };
        s.iterations = 200;
        s.sensor.noise_px = noise;
        s.sensor.seed = seed;
        s
    };
    record(&exp(1, 0.0, 0), &dir.join(DATASETS[0].0), None)?;
    record(&exp(1, 0.5, 1), &dir.join(DATASETS[1].0), None)?;
    record(&exp(2, 0.0, 0), &dir.join(DATASETS[2].0), None)?;
    record(&exp(2, 0.5, 2), &dir.join(DATASETS[3].0), None)?;
    static_poses(&dir.join(DATASETS[4].0), 0.1, 10)?;
    static_poses(&dir.join(DATASETS[5].0), 0.5, 11)?;
    static_poses(&dir.join(DATASETS[6].0), 1.0, 12)?;
    let mut occluded = exp(1, 0.5, 4);
    occluded.estimator.kind = EstimatorKind::Ekf;
    record(
        &occluded,
        &dir.join(DATASETS[7].0),
        Some(vec![(40, 50, 3), (50, 60, 2), (60, 70, 1), (70, 80, 0)]),
    )?;
    let mut unlabeled = exp(1, 0.5, 3);
    unlabeled.sensor.unlabeled = true;
    record(&unlabeled, &dir.join(DATASETS[8].0), None)?;
    let mut images = exp(1, 0.0, 5);
    images.sensor.model = crate::SensorKind::Image;
    images.iterations = 30;
    record(&images, &dir.join(DATASETS[9].0), None)?;
    Ok(())
}
