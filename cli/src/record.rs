//! `pbvs run --record`: stream every step of a run into an MCAP log as it happens.

use std::collections::BTreeMap;
use std::path::Path;

use pbvs_control::StepRecord;
use pbvs_core::{LedTarget, Timestamp};
use pbvs_datasets::{DatasetError, EpisodeWriter};

use crate::Scenario;

/// Writes a run to an MCAP log, step by step (flushed every 25 frames).
pub struct Recorder {
    writer: EpisodeWriter<std::fs::File>,
    estimator: String,
    error: Option<DatasetError>,
}

impl Recorder {
    /// Creates the log and writes its metadata (`pbvs`: version, scenario as TOML, seed), the
    /// camera calibration and the target model.
    ///
    /// # Errors
    /// The file cannot be created or written.
    pub fn create(path: &Path, scenario: &Scenario) -> Result<Self, DatasetError> {
        let mut writer = EpisodeWriter::options().create(std::fs::File::create(path)?)?;
        let mut meta = BTreeMap::new();
        meta.insert("pbvs_version".to_owned(), env!("CARGO_PKG_VERSION").to_owned());
        meta.insert("scenario_name".to_owned(), scenario.name.clone());
        meta.insert("seed".to_owned(), scenario.sensor.seed.to_string());
        meta.insert("scenario_toml".to_owned(), scenario.to_toml());
        writer.write_metadata("pbvs", meta)?;
        writer.write_calibration(&scenario.intrinsics(), Timestamp(0))?;
        writer.write_target(&LedTarget::tetrahedron(scenario.target.edge_m), Timestamp(0))?;
        let estimator = crate::report::value_name(scenario.estimator.kind);
        Ok(Self { writer, estimator, error: None })
    }

    /// Records one step; the first error is kept and returned by [`Recorder::finish`].
    pub fn step(&mut self, s: &StepRecord) {
        if self.error.is_some() {
            return;
        }
        let w = &mut self.writer;
        let result = w
            .write_observation(&s.observation)
            .and_then(|()| {
                w.write_estimate(s.stamp, &self.estimator, s.estimate.as_ref(), s.estimator_error.as_ref())
            })
            .and_then(|()| w.write_twist(s.stamp, &s.twist))
            .and_then(|()| w.write_state(s.stamp, &s.true_state, false))
            .and_then(|()| s.estimated_state.as_ref().map_or(Ok(()), |e| w.write_state(s.stamp, e, true)));
        if let Err(e) = result {
            self.error = Some(e);
        }
    }

    /// Closes the log.
    ///
    /// # Errors
    /// The first write error of the run, or the summary's.
    pub fn finish(self) -> Result<(), DatasetError> {
        if let Some(e) = self.error {
            return Err(e);
        }
        self.writer.finish()
    }
}
