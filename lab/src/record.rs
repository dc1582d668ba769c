//! `pbvs run --record`: stream every step of a run into an MCAP log as it happens.

use std::collections::BTreeMap;
use std::path::Path;

use pbvs_control::StepRecord;
use pbvs_core::Timestamp;
use pbvs_datasets::{BackgroundWriter, CrashSafeFile, DatasetError, EpisodeWriter, LogFormat, StepMessages};

use crate::{Kind, Scenario};

/// Writes a run to an MCAP log at its path, step by step, on a background thread at most 32
/// steps behind the loop. Every 25 frames a chunk is closed and the file ends with a provisional
/// footer ([`pbvs_datasets::CrashSafeFile`]): a run killed at any instant, `kill -9` included,
/// leaves a valid MCAP file of every frame to the last closed chunk, which any MCAP reader opens.
/// [`Recorder::finish`] writes the summary in the provisional footer's place.
pub struct Recorder {
    writer: BackgroundWriter,
    error: Option<DatasetError>,
}

impl Recorder {
    /// Creates the log and writes its metadata (`pbvs`: version, scenario as TOML, seed), the
    /// camera calibration and the target model.
    ///
    /// # Errors
    /// The file cannot be created or written, or the scenario cannot be written as TOML.
    pub fn create(path: &Path, scenario: &Scenario, format: LogFormat) -> Result<Self, DatasetError> {
        let file = CrashSafeFile::new(std::fs::File::create(path)?)?;
        let mut writer = EpisodeWriter::options().format(format).create(file)?;
        let toml = scenario.to_toml().map_err(|e| DatasetError::Io(std::io::Error::other(e.to_string())))?;
        let mut meta = BTreeMap::new();
        meta.insert("pbvs_version".to_owned(), env!("CARGO_PKG_VERSION").to_owned());
        meta.insert("scenario_name".to_owned(), scenario.name.clone());
        meta.insert("seed".to_owned(), scenario.sensor.seed.to_string());
        meta.insert("scenario_toml".to_owned(), toml);
        writer.write_metadata("pbvs", meta)?;
        // Rendered images are distorted by the lens: their calibration says how.
        let distortion = &scenario.image.render.optics.distortion;
        if scenario.sensor.model == crate::SensorKind::Image && !distortion.is_zero() {
            let c = pbvs_datasets::CameraCalibration::distorted(
                &scenario.loop_intrinsics(),
                distortion,
                "camera",
            );
            // The loop's points, logged on the LED topic, are already undistorted.
            writer.write_image_calibration(&c, Timestamp(0))?;
        } else {
            writer.write_calibration(&scenario.loop_intrinsics(), Timestamp(0))?;
        }
        writer.write_target(&scenario.loop_target(), Timestamp(0))?;
        // A valid file from the start: the models, then a provisional footer.
        writer.flush()?;
        let estimator = scenario.estimator.kind.name().to_owned();
        let complete = |mut f: CrashSafeFile| f.complete().map_err(DatasetError::Io);
        Ok(Self { writer: BackgroundWriter::spawn_with(writer, estimator, 32, complete)?, error: None })
    }

    /// Records one step, with the camera image it came from when there is one; the first error
    /// is kept and returned by [`Recorder::finish`].
    pub fn step(&mut self, s: &StepRecord, image: Option<(Timestamp, pbvs_datasets::image::DecodedImage)>) {
        if self.error.is_some() {
            return;
        }
        let step = StepMessages {
            stamp: s.command_stamp,
            observation: (!s.repeated_image).then(|| s.observation.clone()),
            estimate: s.estimate.clone(),
            error: s.estimator_error.clone(),
            twist: s.twist,
            true_state: s.true_state,
            estimated_state: s.estimated_state,
            image,
        };
        if let Err(e) = self.writer.send(step) {
            self.error = Some(e);
        }
    }

    /// Closes the log: its summary and footer in place of the provisional one.
    ///
    /// # Errors
    /// The first write error of the run, or the summary's; the file then holds every chunk
    /// closed before it.
    pub fn finish(self) -> Result<(), DatasetError> {
        // The thread's own error explains a failed send better than the send does.
        let result = self.writer.finish();
        match (result, self.error) {
            (Err(e), _) | (Ok(()), Some(e)) => Err(e),
            (Ok(()), None) => Ok(()),
        }
    }
}

/// The scenario a pbvs log was recorded from (its `pbvs.scenario_toml` metadata), if it has one
/// that reads.
#[must_use]
pub fn recorded_scenario(log: &pbvs_datasets::Episode) -> Option<Scenario> {
    log.metadata.get("pbvs").and_then(|m| m.get("scenario_toml")).and_then(|t| Scenario::from_toml(t).ok())
}
