//! # pbvs_datasets — MCAP episode logs
//!
//! One MCAP file per episode, JSON-encoded channels with `jsonschema` schemas, so any MCAP tool
//! can decode them and Foxglove opens them with no plugin. The format is documented in
//! `docs/log-format.md`; [`topics`] names every topic and its schema.
//!
//! * [`EpisodeWriter`]: chunked, zstd-compressed, flushed every `flush_every` frames so a run
//!   killed half way leaves a file whose complete chunks all read back.
//! * [`BackgroundWriter`]: the same writer on its own thread, so recording costs the control
//!   loop a copy and a send.
//! * [`read_episode`]: a linear reader that never trusts a length it has not checked against the
//!   file (no summary-section reads), keeps every complete message of a truncated file with a
//!   warning saying where it ended, tolerates unknown topics, and names the topic and message
//!   index of a message that breaks its schema.
//! * [`parse_led_tracks`]: LED pixel tracks from a CSV (`stamp_ns,led_id,u_px,v_px`), to bring
//!   data from another tracker.
//!
//! ```
//! use pbvs_core::{LedPoint, Observation, Timestamp, nalgebra::Point2};
//! use pbvs_datasets::{EpisodeWriter, read_episode};
//!
//! let mut bytes = std::io::Cursor::new(Vec::new());
//! let mut w = EpisodeWriter::options().create(&mut bytes)?;
//! let obs = Observation {
//!     stamp: Timestamp(80_000_000),
//!     points: vec![LedPoint { id: Some(0), uv: Point2::new(400.0, 300.0) }],
//!     ground_truth_c_from_o: None,
//! };
//! w.write_observation(&obs)?;
//! w.finish()?;
//! let episode = read_episode(bytes.get_ref())?;
//! assert_eq!(episode.observations, vec![obs]);
//! # Ok::<(), pbvs_datasets::DatasetError>(())
//! ```

mod assemble;
mod background;
pub mod calibration;
mod convert;
mod crash_safe;
mod csv;
mod episode;
mod error;
mod fast_json;
pub mod image;
mod ingest;
mod item;
mod reader;
pub mod ros2;
pub mod schema;
pub mod tf;
mod writer;

pub use assemble::STAMP_TOLERANCE_NS;
pub use background::{BackgroundWriter, StepMessages};
pub use calibration::{CameraCalibration, CameraModelError, PointModel};
pub use crash_safe::CrashSafeFile;
pub use csv::{CSV_COLUMNS, parse_led_tracks};
pub use episode::{
    Episode, Frames, LoggedCalibration, ReadWarning, TopicInfo, TopicMap, Truncation, TwistAction,
};
pub use error::DatasetError;
pub use ingest::Role;
pub use reader::{
    MAX_CHUNK_BYTES, MAX_LZ4_EXPANSION, MAX_ZSTD_EXPANSION, max_chunk_expansion, read_episode,
    read_episode_with,
};
pub use writer::{EpisodeWriter, EpisodeWriterOptions, LogFormat};

/// The MCAP metadata record that says a log's LED points are already undistorted and rectified
/// (its calibration's `P`, else `K`, alone applies to them), while its calibration still
/// describes its camera images. [`EpisodeWriter::write_episode`] writes it for a log with images
/// whose calibration corrects points; the reader honours it as `points_rectified`.
pub const POINTS_METADATA: &str = "pbvs.points";

/// Topic names and their schema names.
pub mod topics {
    /// `foxglove.CameraCalibration`, once, before the first image.
    pub const CALIBRATION: &str = "/camera/calibration";
    /// `pbvs.LedTarget`, once.
    pub const TARGET: &str = "/target/model";
    /// `pbvs.LedObservation`, one per image: the only required topic.
    pub const LEDS: &str = "/camera/leds";
    /// `foxglove.ImageAnnotations`, the LED points drawn for Foxglove's Image panel (viewing
    /// only; optional, not read back).
    pub const ANNOTATIONS: &str = "/camera/leds/annotations";
    /// `foxglove.FrameTransform`: `camera` → `object` (truth) and `camera` → `object_estimated`,
    /// for Foxglove's 3D panel (viewing only; not read back).
    pub const TF: &str = "/tf";
    /// `foxglove.PoseInFrame`, the true ᶜTₒ (optional: a real robot has none).
    pub const TRUTH: &str = "/truth/c_from_o";
    /// `pbvs.PoseEstimate`, what the loop's estimator (after its filter) returned.
    pub const ESTIMATE: &str = "/estimate";
    /// `foxglove.PoseInFrame`, the estimated ᶜTₒ, for viewing.
    pub const ESTIMATE_POSE: &str = "/estimate/c_from_o";
    /// `pbvs.Twist`, the commanded camera twist.
    pub const TWIST: &str = "/control/twist";
    /// `pbvs.State`, the true `X`.
    pub const STATE_TRUE: &str = "/state/true";
    /// `pbvs.State`, the estimated `X`.
    pub const STATE_ESTIMATED: &str = "/state/estimated";
    /// `foxglove.CompressedImage` (PNG), the camera image of an image sensor (optional).
    pub const IMAGE: &str = "/camera/image";
    /// `sensor_msgs/msg/CompressedImage` (PNG) in a ROS 2 bag, as `image_transport` names it.
    pub const IMAGE_COMPRESSED: &str = "/camera/image/compressed";

    /// `(topic, schema name)` for every topic pbvs writes.
    pub const ALL: [(&str, &str); 12] = [
        (CALIBRATION, "foxglove.CameraCalibration"),
        (TARGET, "pbvs.LedTarget"),
        (LEDS, "pbvs.LedObservation"),
        (ANNOTATIONS, "foxglove.ImageAnnotations"),
        (TF, "foxglove.FrameTransform"),
        (TRUTH, "foxglove.PoseInFrame"),
        (ESTIMATE, "pbvs.PoseEstimate"),
        (ESTIMATE_POSE, "foxglove.PoseInFrame"),
        (TWIST, "pbvs.Twist"),
        (STATE_TRUE, "pbvs.State"),
        (STATE_ESTIMATED, "pbvs.State"),
        (IMAGE, "foxglove.CompressedImage"),
    ];

    /// `sensor_msgs/msg/CameraInfo` in a ROS 2 bag (once, before the first image).
    pub const CAMERA_INFO: &str = "/camera/camera_info";
    /// `vision_msgs/msg/Detection2DArray` in a ROS 2 bag: the LED points as detections, for
    /// tools that know the standard type (pbvs reads `/camera/leds` first).
    pub const DETECTIONS: &str = "/camera/leds/detections";

    /// `(topic, ROS 2 type)` for every topic of a ROS 2 bag pbvs writes.
    pub const ROS2: [(&str, &str); 12] = [
        (CAMERA_INFO, "sensor_msgs/msg/CameraInfo"),
        (TARGET, "pbvs_msgs/msg/LedTarget"),
        (LEDS, "pbvs_msgs/msg/LedObservation"),
        (DETECTIONS, "vision_msgs/msg/Detection2DArray"),
        (TF, "tf2_msgs/msg/TFMessage"),
        (TRUTH, "geometry_msgs/msg/PoseStamped"),
        (ESTIMATE, "pbvs_msgs/msg/PoseEstimate"),
        (ESTIMATE_POSE, "geometry_msgs/msg/PoseStamped"),
        (TWIST, "geometry_msgs/msg/TwistStamped"),
        (STATE_TRUE, "pbvs_msgs/msg/State"),
        (STATE_ESTIMATED, "pbvs_msgs/msg/State"),
        (IMAGE_COMPRESSED, "sensor_msgs/msg/CompressedImage"),
    ];
}
