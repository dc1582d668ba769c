//! The episode writer.

use std::collections::{BTreeMap, HashMap};
use std::io::{Seek, Write};

use pbvs_core::{
    EstimateError, LedTarget, Observation, PbvsState, PinholeIntrinsics, PoseEstimate, Timestamp, Twist,
    nalgebra::Vector3,
};
use serde::Serialize;

use crate::calibration::CameraCalibration;
use crate::ros2::{encode, types};
use crate::{DatasetError, convert, schema, topics};

/// The encoding of a log pbvs writes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum LogFormat {
    /// pbvs's JSON topics with JSON Schemas (`docs/log-format.md`): opens in Foxglove with no
    /// plugin, readable with any JSON library.
    #[default]
    Json,
    /// A ROS 2 bag: the `ros2` profile, CDR messages, `ros2msg` schemas, standard types wherever
    /// one exists, `offered_qos_profiles` on every channel; plays with `ros2 bag play`.
    Ros2,
}

impl LogFormat {
    /// `json` or `ros2`.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Json => "json",
            Self::Ros2 => "ros2",
        }
    }
}

/// The last stamp a ROS 2 `builtin_interfaces/Time` (int32 seconds) holds.
const ROS2_MAX_NANOS: u64 = (i32::MAX as u64 + 1) * 1_000_000_000 - 1;

/// The QoS a channel was offered with, as rosbag2 records it (its integer form, which every
/// ROS 2 release reads): reliable, keep last `depth`, volatile or (`latched`) transient local,
/// no deadline, lifespan or lease.
fn qos_yaml(latched: bool) -> String {
    let infinite = "\n    sec: 9223372036\n    nsec: 854775807";
    format!(
        "- history: 1\n  depth: {}\n  reliability: 1\n  durability: {}\n  deadline:{infinite}\n  lifespan:{infinite}\n  liveliness: 1\n  liveliness_lease_duration:{infinite}\n  avoid_ros_namespace_conventions: false",
        if latched { 1 } else { 10 },
        if latched { 1 } else { 2 },
    )
}

/// Options of an [`EpisodeWriter`] (mcap's `WriteOptions` style: build, then `create`).
#[derive(Clone, Copy, Debug)]
#[must_use]
pub struct EpisodeWriterOptions {
    chunk_size: u64,
    flush_every: u32,
    compressed: bool,
    annotations: bool,
    format: LogFormat,
}

impl Default for EpisodeWriterOptions {
    fn default() -> Self {
        Self {
            chunk_size: 256 * 1024,
            flush_every: 25,
            compressed: true,
            annotations: true,
            format: LogFormat::Json,
        }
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

    /// The log's encoding. Default: [`LogFormat::Json`].
    pub fn format(mut self, format: LogFormat) -> Self {
        self.format = format;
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
            .profile(match self.format {
                LogFormat::Json => "",
                LogFormat::Ros2 => "ros2",
            })
            .library(concat!("pbvs ", env!("CARGO_PKG_VERSION")))
            .create(w)?;
        Ok(EpisodeWriter {
            inner,
            channels: HashMap::new(),
            schemas: HashMap::new(),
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
    schemas: HashMap<&'static str, u16>,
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
        let id = match self.options.format {
            LogFormat::Json => {
                let name =
                    topics::ALL.iter().find(|(t, _)| *t == topic).map(|(_, s)| *s).expect("known topic");
                let schema = schema::json_schema(name).expect("schema of a known topic");
                let schema_id = self.inner.add_schema(name, "jsonschema", schema.as_bytes())?;
                self.inner.add_channel(schema_id, topic, "json", &BTreeMap::new())?
            }
            LogFormat::Ros2 => {
                let name =
                    topics::ROS2.iter().find(|(t, _)| *t == topic).map(|(_, s)| *s).expect("known topic");
                let schema_id = match self.schemas.get(name) {
                    Some(&id) => id,
                    None => {
                        let id =
                            self.inner.add_schema(name, "ros2msg", types::schema_text(name).as_bytes())?;
                        self.schemas.insert(name, id);
                        id
                    }
                };
                let latched = matches!(topic, topics::CAMERA_INFO | topics::TARGET);
                let metadata = BTreeMap::from([("offered_qos_profiles".to_owned(), qos_yaml(latched))]);
                self.inner.add_channel(schema_id, topic, "cdr", &metadata)?
            }
        };
        self.channels.insert(topic, id);
        Ok(id)
    }

    fn write_bytes(
        &mut self,
        topic: &'static str,
        stamp: Timestamp,
        bytes: &[u8],
    ) -> Result<(), DatasetError> {
        let max_ns = match self.options.format {
            LogFormat::Json => schema::Time::MAX_NANOS,
            LogFormat::Ros2 => ROS2_MAX_NANOS,
        };
        if stamp.0 > max_ns {
            return Err(DatasetError::StampOutOfRange { stamp_ns: stamp.0, max_ns });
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
        self.inner.write_to_known_channel(&header, bytes)?;
        Ok(())
    }

    fn write_json<T: Serialize>(
        &mut self,
        topic: &'static str,
        stamp: Timestamp,
        message: &T,
    ) -> Result<(), DatasetError> {
        let bytes = serde_json::to_vec(message)?;
        self.write_bytes(topic, stamp, &bytes)
    }

    fn ros2(&self) -> bool {
        self.options.format == LogFormat::Ros2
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
        if self.ros2() {
            let bytes = encode::camera_info(stamp, &CameraCalibration::pinhole(k, "camera"));
            return self.write_bytes(topics::CAMERA_INFO, stamp, &bytes);
        }
        self.write_json(topics::CALIBRATION, stamp, &convert::calibration(k, stamp))
    }

    /// The LED target model.
    ///
    /// # Errors
    /// MCAP write errors.
    pub fn write_target(&mut self, target: &LedTarget, stamp: Timestamp) -> Result<(), DatasetError> {
        if self.ros2() {
            return self.write_bytes(topics::TARGET, stamp, &encode::led_target(stamp, "object", target));
        }
        self.write_json(topics::TARGET, stamp, &convert::target(target))
    }

    /// One image's LED points, and its ground truth when the observation has one.
    ///
    /// # Errors
    /// MCAP write errors; [`DatasetError::StampOutOfRange`] for a stamp the schema's `u32`
    /// seconds cannot hold (the same for every `write_*`).
    pub fn write_observation(&mut self, obs: &Observation) -> Result<(), DatasetError> {
        if self.ros2() {
            self.write_bytes(
                topics::LEDS,
                obs.stamp,
                &encode::led_observation(obs.stamp, "camera", &obs.points),
            )?;
            self.write_bytes(
                topics::DETECTIONS,
                obs.stamp,
                &encode::detections(obs.stamp, "camera", &obs.points, 14.0),
            )?;
            if let Some(truth) = &obs.ground_truth_c_from_o {
                self.write_bytes(
                    topics::TRUTH,
                    obs.stamp,
                    &encode::pose_stamped(obs.stamp, "camera", truth),
                )?;
                self.write_bytes(
                    topics::TF,
                    obs.stamp,
                    &encode::tf_message(obs.stamp, "camera", "object", truth),
                )?;
            }
        } else {
            let message = schema::LedObservation {
                timestamp: convert::time(obs.stamp),
                frame_id: "camera".into(),
                points: obs
                    .points
                    .iter()
                    .map(|p| schema::LedPoint { id: p.id, u: p.uv.x, v: p.uv.y })
                    .collect(),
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
                self.write_json(
                    topics::TF,
                    obs.stamp,
                    &convert::frame_transform(truth, "object", obs.stamp),
                )?;
            }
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
        self.write_estimate_message(stamp, &message)
    }

    /// A logged estimate message as it is (what `pbvs dataset convert` copies).
    ///
    /// # Errors
    /// MCAP write errors; [`DatasetError::Schema`] for a pose that is not a rotation.
    pub fn write_estimate_message(
        &mut self,
        stamp: Timestamp,
        message: &schema::PoseEstimate,
    ) -> Result<(), DatasetError> {
        let pose = match &message.c_from_o {
            Some(p) => Some(convert::from_pose(p).ok_or_else(|| DatasetError::Schema {
                topic: topics::ESTIMATE.into(),
                index: 0,
                message: "the estimate's pose is not finite or its quaternion is zero".into(),
            })?),
            None => None,
        };
        if self.ros2() {
            self.write_bytes(topics::ESTIMATE, stamp, &encode::pose_estimate(stamp, message, pose.as_ref()))?;
            if let Some(p) = &pose {
                self.write_bytes(topics::ESTIMATE_POSE, stamp, &encode::pose_stamped(stamp, "camera", p))?;
                self.write_bytes(
                    topics::TF,
                    stamp,
                    &encode::tf_message(stamp, "camera", "object_estimated", p),
                )?;
            }
            return Ok(());
        }
        self.write_json(topics::ESTIMATE, stamp, message)?;
        if let Some(p) = &pose {
            let in_frame = schema::PoseInFrame {
                timestamp: convert::time(stamp),
                frame_id: "camera".into(),
                pose: convert::pose(p),
            };
            self.write_json(topics::ESTIMATE_POSE, stamp, &in_frame)?;
            self.write_json(topics::TF, stamp, &convert::frame_transform(p, "object_estimated", stamp))?;
        }
        Ok(())
    }

    /// The commanded camera twist.
    ///
    /// # Errors
    /// MCAP write errors.
    pub fn write_twist(&mut self, stamp: Timestamp, twist: &Twist) -> Result<(), DatasetError> {
        if self.ros2() {
            return self.write_bytes(topics::TWIST, stamp, &encode::twist_stamped(stamp, "camera", twist));
        }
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
        self.write_state_vectors(stamp, &state.x, &state.y, estimated)
    }

    /// The state `X = (x, y)` from its vectors (what `pbvs dataset convert` copies).
    ///
    /// # Errors
    /// MCAP write errors.
    pub fn write_state_vectors(
        &mut self,
        stamp: Timestamp,
        x: &Vector3<f64>,
        y: &Vector3<f64>,
        estimated: bool,
    ) -> Result<(), DatasetError> {
        let topic = if estimated { topics::STATE_ESTIMATED } else { topics::STATE_TRUE };
        if self.ros2() {
            return self.write_bytes(topic, stamp, &encode::state(stamp, x, y));
        }
        let message =
            schema::State { timestamp: convert::time(stamp), x: convert::vec3(x), y: convert::vec3(y) };
        self.write_json(topic, stamp, &message)
    }

    /// One camera image, PNG-compressed: `foxglove.CompressedImage` on
    /// [`topics::IMAGE`], or `sensor_msgs/msg/CompressedImage` on [`topics::IMAGE_COMPRESSED`]
    /// in a ROS 2 bag (format `mono8; png compressed` or `mono16; png compressed`).
    ///
    /// # Errors
    /// MCAP write errors; an image that cannot be encoded ([`DatasetError::Schema`]).
    pub fn write_image(
        &mut self,
        stamp: Timestamp,
        image: &crate::image::DecodedImage,
    ) -> Result<(), DatasetError> {
        let png = crate::image::encode_png(image).map_err(|e| DatasetError::Schema {
            topic: topics::IMAGE.into(),
            index: 0,
            message: e.to_string(),
        })?;
        self.write_png(stamp, "camera", image.bit_depth, &png)
    }

    /// An image as a log holds it: a PNG as it is, raw pixels PNG-compressed (losslessly).
    fn write_logged_image(&mut self, image: &crate::image::LoggedImage) -> Result<(), DatasetError> {
        match &image.data {
            crate::image::ImageData::Png(png) => {
                // The bit depth from the PNG header (byte 24 of the IHDR chunk).
                let bits = png.get(24).copied().unwrap_or(8);
                self.write_png(image.stamp, &image.frame_id, bits, png)
            }
            crate::image::ImageData::Raw { .. } | crate::image::ImageData::Compressed { .. } => {
                let decoded = image.decode().map_err(|e| DatasetError::Schema {
                    topic: topics::IMAGE.into(),
                    index: 0,
                    message: e.to_string(),
                })?;
                self.write_image(image.stamp, &decoded)
            }
        }
    }

    fn write_png(
        &mut self,
        stamp: Timestamp,
        frame_id: &str,
        bit_depth: u8,
        png: &[u8],
    ) -> Result<(), DatasetError> {
        if self.ros2() {
            let format = if bit_depth <= 8 { "mono8; png compressed" } else { "mono16; png compressed" };
            let bytes = encode::compressed_image(stamp, frame_id, format, png);
            return self.write_bytes(topics::IMAGE_COMPRESSED, stamp, &bytes);
        }
        let message = schema::CompressedImage {
            timestamp: convert::time(stamp),
            frame_id: frame_id.to_owned(),
            data: crate::image::base64_encode(png),
            format: "png".into(),
        };
        self.write_json(topics::IMAGE, stamp, &message)
    }

    /// Writes a whole episode read from a log (`pbvs dataset convert`): its metadata, its
    /// calibration (the pinhole intrinsics of its points: points undistorted when read are
    /// written undistorted, with zero distortion — except in a log with camera images, whose
    /// calibration still describes them: it is written as logged, with the
    /// [`POINTS_METADATA`](crate::POINTS_METADATA) record saying the points are corrected), its
    /// target model, and every image, frame, estimate, twist and state in time order, as one run
    /// records them.
    ///
    /// # Errors
    /// MCAP write errors; [`DatasetError::Schema`] for an episode whose calibration could not be
    /// used (its points are not pinhole points), or, in pbvs's JSON format, whose images' calibration
    /// has binning or a region of interest (a ROS 2 bag can hold it).
    pub fn write_episode(&mut self, e: &crate::Episode) -> Result<(), DatasetError> {
        for (name, entries) in e.metadata.iter().filter(|(name, _)| name.as_str() != crate::POINTS_METADATA) {
            self.write_metadata(name, entries.clone())?;
        }
        if let Some(c) = &e.calibration {
            // Images are the camera's: a calibration that corrects points still describes them,
            // so it is written as logged, with the record that says the points are corrected.
            let corrects_images = c.logged.point_model(false).is_ok_and(|m| m.correction.is_some());
            if !e.images.is_empty() && c.model.is_ok() && corrects_images {
                self.write_image_calibration(&c.logged, c.stamp)?;
                return self.write_frames(e);
            }
            let k = match (&c.model, e.intrinsics) {
                (Ok(_), Some(k)) => k,
                (Err(err), _) => {
                    return Err(DatasetError::Schema {
                        topic: e.topic_of(crate::Role::Calibration).unwrap_or(topics::CALIBRATION).to_owned(),
                        index: 0,
                        message: format!(
                            "the calibration cannot be used, so the points cannot be converted: {err}"
                        ),
                    });
                }
                (Ok(m), None) => m.intrinsics,
            };
            self.write_calibration(&k, c.stamp)?;
        }
        self.write_frames(e)
    }

    /// A whole camera calibration (distortion, rectification, projection), for a log whose
    /// images it describes; [`Self::write_calibration`] writes pinhole intrinsics.
    ///
    /// # Errors
    /// MCAP write errors; in pbvs's JSON format, a calibration with binning or a region of
    /// interest, which `foxglove.CameraCalibration` cannot hold ([`DatasetError::Schema`]).
    pub fn write_camera_calibration(
        &mut self,
        c: &crate::calibration::CameraCalibration,
        stamp: Timestamp,
    ) -> Result<(), DatasetError> {
        if self.ros2() {
            return self.write_bytes(topics::CAMERA_INFO, stamp, &encode::camera_info(stamp, c));
        }
        let message = convert::logged_calibration(c, stamp).ok_or_else(|| DatasetError::Schema {
            topic: topics::CALIBRATION.into(),
            index: 0,
            message: "a calibration with binning or a region of interest, which \
                      foxglove.CameraCalibration cannot hold, describes the images: write a ROS 2 bag"
                .into(),
        })?;
        self.write_json(topics::CALIBRATION, stamp, &message)
    }

    /// The calibration of a log's camera images, whose LED points are logged already corrected:
    /// the calibration as [`Self::write_camera_calibration`] writes it, then the
    /// [`POINTS_METADATA`](crate::POINTS_METADATA) record that tells a reader not to undistort the
    /// points again.
    ///
    /// # Errors
    /// As [`Self::write_camera_calibration`].
    pub fn write_image_calibration(
        &mut self,
        c: &crate::calibration::CameraCalibration,
        stamp: Timestamp,
    ) -> Result<(), DatasetError> {
        self.write_camera_calibration(c, stamp)?;
        self.write_metadata(crate::POINTS_METADATA, [("rectified".to_owned(), "true".to_owned())].into())
    }

    /// The target model and every image, frame, estimate, twist and state, in time order.
    fn write_frames(&mut self, e: &crate::Episode) -> Result<(), DatasetError> {
        if let Some(t) = &e.target {
            self.write_target(t, e.target_stamp.unwrap_or(Timestamp(0)))?;
        }
        // The models in a chunk of their own, as the recorder closes it: a log written again is
        // the recording byte for byte.
        self.flush()?;
        // (time, order within a step, index): a step writes its image, estimate, twist, states.
        let mut items: Vec<(u64, u8, usize)> = Vec::new();
        items.extend(e.images.iter().enumerate().map(|(i, m)| (m.stamp.0, 0, i)));
        items.extend(e.observations.iter().enumerate().map(|(i, o)| (o.stamp.0, 1, i)));
        items.extend(e.estimates.iter().enumerate().map(|(i, m)| (m.timestamp.nanos(), 2, i)));
        items.extend(e.twists.iter().enumerate().map(|(i, (t, _))| (t.0, 3, i)));
        items.extend(e.true_states.iter().enumerate().map(|(i, (t, ..))| (t.0, 4, i)));
        items.extend(e.estimated_states.iter().enumerate().map(|(i, (t, ..))| (t.0, 5, i)));
        items.sort_by_key(|&(t, rank, _)| (t, rank));
        for (t, rank, i) in items {
            let stamp = Timestamp(t);
            match rank {
                0 => self.write_logged_image(&e.images[i])?,
                1 => self.write_observation(&e.observations[i])?,
                2 => self.write_estimate_message(stamp, &e.estimates[i])?,
                3 => self.write_twist(stamp, &e.twists[i].1)?,
                4 => self.write_state_vectors(stamp, &e.true_states[i].1, &e.true_states[i].2, false)?,
                _ => {
                    self.write_state_vectors(stamp, &e.estimated_states[i].1, &e.estimated_states[i].2, true)?
                }
            }
        }
        Ok(())
    }

    /// Writes the summary and the end magic.
    ///
    /// # Errors
    /// MCAP write errors.
    pub fn finish(self) -> Result<(), DatasetError> {
        self.finish_into().map(|_| ())
    }

    /// As [`EpisodeWriter::finish`], handing back the sink (a [`crate::CrashSafeFile`] is then
    /// told the log is complete).
    ///
    /// # Errors
    /// As [`EpisodeWriter::finish`].
    pub fn finish_into(mut self) -> Result<W, DatasetError> {
        self.inner.finish()?;
        Ok(self.inner.into_inner())
    }

    /// Closes the current chunk and flushes the sink (a [`crate::CrashSafeFile`] then holds a
    /// complete file).
    ///
    /// # Errors
    /// The sink's error.
    pub fn flush(&mut self) -> Result<(), DatasetError> {
        self.inner.flush()?;
        Ok(())
    }
}
