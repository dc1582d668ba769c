//! The episode writer.

use std::collections::{BTreeMap, HashMap};
use std::io::{Seek, Write};

use pbvs_core::{
    EstimateError, LedTarget, Observation, PbvsState, PinholeIntrinsics, PoseEstimate, Timestamp, Twist,
};
use serde::Serialize;

use crate::{DatasetError, convert, schema, topics};

/// Options of an [`EpisodeWriter`] (mcap's `WriteOptions` style: build, then `create`).
#[derive(Clone, Copy, Debug)]
#[must_use]
pub struct EpisodeWriterOptions {
    chunk_size: u64,
    flush_every: u32,
    compressed: bool,
    annotations: bool,
}

impl Default for EpisodeWriterOptions {
    fn default() -> Self {
        Self { chunk_size: 256 * 1024, flush_every: 25, compressed: true, annotations: true }
    }
}

impl EpisodeWriterOptions {
    /// Target chunk size (bytes). Default: 256 KiB.
    pub fn chunk_size(mut self, bytes: u64) -> Self {
        self.chunk_size = bytes.max(1024);
        self
    }

    /// Close the current chunk every `frames` observations, so a killed run loses at most that
    /// many frames. Default: 25 (2 s at 80 ms). 0 never flushes early.
    pub fn flush_every(mut self, frames: u32) -> Self {
        self.flush_every = frames;
        self
    }

    /// zstd compression of chunks. Default: on.
    pub fn compressed(mut self, on: bool) -> Self {
        self.compressed = on;
        self
    }

    /// Also write each image's LED points as `foxglove.ImageAnnotations` on
    /// `/camera/leds/annotations` (circles and ids, for Foxglove's Image panel). Default: on.
    pub fn annotations(mut self, on: bool) -> Self {
        self.annotations = on;
        self
    }

    /// Starts a log on `w`.
    ///
    /// # Errors
    /// The MCAP header cannot be written.
    pub fn create<W: Write + Seek>(self, w: W) -> Result<EpisodeWriter<W>, DatasetError> {
        let inner = mcap::WriteOptions::new()
            .compression(self.compressed.then_some(mcap::Compression::Zstd))
            // Single-threaded zstd: the same bytes on any machine (the shipped datasets are
            // compared byte for byte), and no worker hand-off per chunk.
            .compression_threads(0)
            .chunk_size(Some(self.chunk_size))
            .profile("")
            .library(concat!("pbvs ", env!("CARGO_PKG_VERSION")))
            .create(w)?;
        Ok(EpisodeWriter {
            inner,
            channels: HashMap::new(),
            sequences: HashMap::new(),
            options: self,
            frames: 0,
        })
    }
}

/// Writes one episode as MCAP (see the crate docs and `docs/log-format.md`).
pub struct EpisodeWriter<W: Write + Seek> {
    inner: mcap::Writer<W>,
    channels: HashMap<&'static str, u16>,
    sequences: HashMap<u16, u32>,
    options: EpisodeWriterOptions,
    frames: u32,
}

impl EpisodeWriter<std::fs::File> {
    /// The default options; `create` then writes to any `Write + Seek` (the `File` here only
    /// gives the call a type).
    pub fn options() -> EpisodeWriterOptions {
        EpisodeWriterOptions::default()
    }
}

impl<W: Write + Seek> EpisodeWriter<W> {
    fn channel(&mut self, topic: &'static str) -> Result<u16, DatasetError> {
        if let Some(&id) = self.channels.get(topic) {
            return Ok(id);
        }
        let schema_name =
            topics::ALL.iter().find(|(t, _)| *t == topic).map(|(_, s)| *s).expect("known topic");
        let schema = schema::json_schema(schema_name).expect("schema of a known topic");
        let schema_id = self.inner.add_schema(schema_name, "jsonschema", schema.as_bytes())?;
        let id = self.inner.add_channel(schema_id, topic, "json", &BTreeMap::new())?;
        self.channels.insert(topic, id);
        Ok(id)
    }

    fn write_json<T: Serialize>(
        &mut self,
        topic: &'static str,
        stamp: Timestamp,
        message: &T,
    ) -> Result<(), DatasetError> {
        if stamp.0 > schema::Time::MAX_NANOS {
            return Err(DatasetError::StampOutOfRange { stamp_ns: stamp.0, max_ns: schema::Time::MAX_NANOS });
        }
        let channel_id = self.channel(topic)?;
        let sequence = self.sequences.entry(channel_id).or_insert(0);
        *sequence += 1;
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: *sequence,
            log_time: stamp.0,
            publish_time: stamp.0,
        };
        self.inner.write_to_known_channel(&header, &serde_json::to_vec(message)?)?;
        Ok(())
    }

    /// A metadata record (e.g. `pbvs` with the scenario, seed and version).
    ///
    /// # Errors
    /// MCAP write errors.
    pub fn write_metadata(
        &mut self,
        name: &str,
        entries: BTreeMap<String, String>,
    ) -> Result<(), DatasetError> {
        self.inner.write_metadata(&mcap::records::Metadata { name: name.to_owned(), metadata: entries })?;
        Ok(())
    }

    /// The camera calibration.
    ///
    /// # Errors
    /// MCAP write errors.
    pub fn write_calibration(&mut self, k: &PinholeIntrinsics, stamp: Timestamp) -> Result<(), DatasetError> {
        self.write_json(topics::CALIBRATION, stamp, &convert::calibration(k, stamp))
    }

    /// The LED target model.
    ///
    /// # Errors
    /// MCAP write errors.
    pub fn write_target(&mut self, target: &LedTarget, stamp: Timestamp) -> Result<(), DatasetError> {
        self.write_json(topics::TARGET, stamp, &convert::target(target))
    }

    /// One image's LED points, and its ground truth when the observation has one.
    ///
    /// # Errors
    /// MCAP write errors; [`DatasetError::StampOutOfRange`] for a stamp the schema's `u32`
    /// seconds cannot hold (the same for every `write_*`).
    pub fn write_observation(&mut self, obs: &Observation) -> Result<(), DatasetError> {
        let message = schema::LedObservation {
            timestamp: convert::time(obs.stamp),
            frame_id: "camera".into(),
            points: obs.points.iter().map(|p| schema::LedPoint { id: p.id, u: p.uv.x, v: p.uv.y }).collect(),
        };
        self.write_json(topics::LEDS, obs.stamp, &message)?;
        if self.options.annotations {
            self.write_json(topics::ANNOTATIONS, obs.stamp, &convert::annotations(obs))?;
        }
        if let Some(truth) = &obs.ground_truth_c_from_o {
            let pose = schema::PoseInFrame {
                timestamp: convert::time(obs.stamp),
                frame_id: "camera".into(),
                pose: convert::pose(truth),
            };
            self.write_json(topics::TRUTH, obs.stamp, &pose)?;
            self.write_json(topics::TF, obs.stamp, &convert::frame_transform(truth, "object", obs.stamp))?;
        }
        self.frames += 1;
        if self.options.flush_every > 0 && self.frames.is_multiple_of(self.options.flush_every) {
            self.inner.flush()?;
        }
        Ok(())
    }

    /// The estimator's (filtered) output for an image, or its error.
    ///
    /// # Errors
    /// MCAP write errors.
    pub fn write_estimate(
        &mut self,
        stamp: Timestamp,
        estimator: &str,
        estimate: Option<&PoseEstimate>,
        error: Option<&EstimateError>,
    ) -> Result<(), DatasetError> {
        let message = schema::PoseEstimate {
            timestamp: convert::time(stamp),
            estimator: estimator.to_owned(),
            c_from_o: estimate.map(|e| convert::pose(&e.c_from_o)),
            covariance: estimate.and_then(|e| e.covariance).map(|c| c.transpose().iter().copied().collect()),
            reprojection_rms_px: estimate.map(|e| e.reprojection_rms_px),
            iterations: estimate.map(|e| e.iterations),
            error: error.map(ToString::to_string),
        };
        self.write_json(topics::ESTIMATE, stamp, &message)?;
        if let Some(e) = estimate {
            let pose = schema::PoseInFrame {
                timestamp: convert::time(stamp),
                frame_id: "camera".into(),
                pose: convert::pose(&e.c_from_o),
            };
            self.write_json(topics::ESTIMATE_POSE, stamp, &pose)?;
            self.write_json(
                topics::TF,
                stamp,
                &convert::frame_transform(&e.c_from_o, "object_estimated", stamp),
            )?;
        }
        Ok(())
    }

    /// The commanded camera twist.
    ///
    /// # Errors
    /// MCAP write errors.
    pub fn write_twist(&mut self, stamp: Timestamp, twist: &Twist) -> Result<(), DatasetError> {
        self.write_json(topics::TWIST, stamp, &convert::twist(twist, stamp))
    }

    /// The state `X`, true (`estimated = false`) or estimated.
    ///
    /// # Errors
    /// MCAP write errors.
    pub fn write_state(
        &mut self,
        stamp: Timestamp,
        state: &PbvsState,
        estimated: bool,
    ) -> Result<(), DatasetError> {
        let message = schema::State {
            timestamp: convert::time(stamp),
            x: convert::vec3(&state.x),
            y: convert::vec3(&state.y),
        };
        self.write_json(if estimated { topics::STATE_ESTIMATED } else { topics::STATE_TRUE }, stamp, &message)
    }

    /// Writes the summary and the end magic.
    ///
    /// # Errors
    /// MCAP write errors.
    pub fn finish(mut self) -> Result<(), DatasetError> {
        self.inner.finish()?;
        Ok(())
    }
}
