//! What a log gives once read: [`Episode`], and how topics map to what they feed
//! ([`TopicMap`]).

use std::collections::BTreeMap;

use pbvs_core::{LedTarget, Observation, PinholeIntrinsics, Timestamp, Twist, nalgebra::Vector3};

use crate::calibration::{CameraCalibration, CameraModelError, PointModel};
use crate::ingest::Role;
use crate::schema;

/// One topic of a log.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TopicInfo {
    /// Schema name.
    pub schema: String,
    /// Message encoding (`json`, `cdr`, …).
    pub message_encoding: String,
    /// Messages read.
    pub count: usize,
    /// What it feeds, if anything.
    pub role: Option<Role>,
    /// Why it feeds nothing, or what went wrong decoding it.
    pub note: Option<String>,
}

/// Where a truncated log ended.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Truncation {
    /// Byte offset of the first incomplete record.
    pub offset: u64,
    /// Why reading stopped there.
    pub reason: String,
}

/// How a log's topics and frames feed pbvs; the `[topics]` table of a TOML file, or flags.
/// Every field is optional: unset, the reader picks the defaults of `docs/log-format.md`.
#[derive(Clone, Debug, Default, PartialEq, Eq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TopicMap {
    /// The LED points (`pbvs.LedObservation`, `pbvs_msgs/msg/LedObservation`,
    /// `vision_msgs/msg/Detection2DArray`).
    pub leds: Option<String>,
    /// The calibration (`foxglove.CameraCalibration`, `sensor_msgs/msg/CameraInfo`).
    pub calibration: Option<String>,
    /// The target model (`pbvs.LedTarget`, `pbvs_msgs/msg/LedTarget`).
    pub target: Option<String>,
    /// The commanded twist (`pbvs.Twist`, `geometry_msgs/msg/TwistStamped`).
    pub twist: Option<String>,
    /// Ground truth as a pose topic (`foxglove.PoseInFrame`, `geometry_msgs/msg/PoseStamped`):
    /// the object frame's pose in the message's frame.
    pub truth: Option<String>,
    /// Transform topics (`tf2_msgs/msg/TFMessage`); default: every one in the log. A topic
    /// whose name ends in `tf_static` holds static transforms.
    pub tf: Option<Vec<String>>,
    /// A logged estimate (`pbvs.PoseEstimate`, `pbvs_msgs/msg/PoseEstimate`).
    pub estimate: Option<String>,
    /// The camera's frame; default: the LED messages' frame, else the calibration's, else
    /// `camera`.
    pub camera_frame: Option<String>,
    /// The target's frame; default `object`.
    pub object_frame: Option<String>,
    /// The LED points were detected in the rectified image: `P` alone applies, no
    /// undistortion.
    #[serde(default)]
    pub points_rectified: bool,
    /// Camera images (`foxglove.CompressedImage`/`RawImage`, `sensor_msgs/msg/Image`/
    /// `CompressedImage`).
    pub image: Option<String>,
}

impl TopicMap {
    /// The topic mapped to `role` (for [`Role::Transforms`], the first of [`Self::tf`]).
    #[must_use]
    pub fn topic(&self, role: Role) -> Option<&str> {
        match role {
            Role::Leds => self.leds.as_deref(),
            Role::Calibration => self.calibration.as_deref(),
            Role::Target => self.target.as_deref(),
            Role::Twist => self.twist.as_deref(),
            Role::Truth => self.truth.as_deref(),
            Role::Transforms => self.tf.as_ref().and_then(|t| t.first()).map(String::as_str),
            Role::Estimate => self.estimate.as_deref(),
            Role::Image => self.image.as_deref(),
        }
    }
}

/// A camera calibration as logged and what it means for the points.
#[derive(Clone, Debug, PartialEq)]
pub struct LoggedCalibration {
    /// When it was logged.
    pub stamp: Timestamp,
    /// The calibration (the first, in time order).
    pub logged: CameraCalibration,
    /// The points' model, or why the calibration cannot be used (then the observations hold the
    /// points as logged, and [`Episode::intrinsics`] is `None`).
    pub model: Result<PointModel, CameraModelError>,
}

/// Something the reader did about a log that was not tidy. Each is also in `docs/log-format.md`.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub enum ReadWarning {
    /// Messages not in time order in the file: read in time order.
    OutOfOrder {
        /// Topic.
        topic: String,
        /// Messages earlier than one before them in the file.
        count: usize,
    },
    /// Images sharing a stamp: the first logged is kept.
    DuplicateStamps {
        /// Topic.
        topic: String,
        /// Messages dropped.
        count: usize,
        /// Of those, how many had different points from the one kept.
        differing: usize,
    },
    /// A pbvs JSON message whose `timestamp` is more than [`crate::STAMP_TOLERANCE_NS`] from its
    /// `log_time` (the frame time).
    StampMismatch {
        /// Topic.
        topic: String,
        /// Messages.
        count: usize,
        /// The largest difference (ns).
        max_ns: u64,
    },
    /// ROS messages whose `header.stamp` is zero (unset): their `log_time` is used.
    UnsetStamps {
        /// Topic.
        topic: String,
        /// Messages.
        count: usize,
    },
    /// The first calibration comes after these frames; it is applied to them too (one
    /// calibration per log).
    CalibrationLate {
        /// Frames before it.
        frames_before: usize,
    },
    /// The calibration changes during the log. pbvs uses one per log: `evaluate` refuses it.
    CalibrationChanges {
        /// Distinct calibrations after the first.
        count: usize,
        /// Time of the first change (ns).
        first_ns: u64,
    },
    /// The target model changes during the log; the first is used.
    TargetChanges {
        /// Distinct models after the first.
        count: usize,
    },
    /// Points dropped from their frames (each frame is kept with the rest of its points).
    PointsDropped {
        /// Topic.
        topic: String,
        /// Points dropped.
        count: usize,
        /// Why.
        reason: &'static str,
    },
    /// Detection labels that are not LED indices, read as unlabeled points.
    UnreadableIds {
        /// Topic.
        topic: String,
        /// Points.
        count: usize,
    },
    /// Twists expressed in another frame than the camera's.
    TwistFrame {
        /// Topic.
        topic: String,
        /// Their frame.
        frame: String,
        /// Twists.
        count: usize,
        /// What was done.
        action: TwistAction,
    },
    /// Several topics could feed a role and none is mapped or named by default: none is used.
    Ambiguous {
        /// The role.
        role: Role,
        /// The candidate topics.
        candidates: Vec<String>,
    },
    /// The log has transforms or a truth topic but no truth could be looked up.
    NoTruth {
        /// Why.
        reason: String,
    },
    /// Messages that could not be decoded were skipped; the rest of the topic was read.
    Skipped {
        /// Topic.
        topic: String,
        /// Messages skipped.
        count: usize,
        /// Messages on the topic.
        of: usize,
        /// 0-based index of the first.
        index: usize,
        /// What is wrong with it.
        message: String,
    },
    /// A topic of a known type pbvs does not use could not be decoded.
    Undecoded {
        /// Topic.
        topic: String,
        /// 0-based index of the message.
        index: usize,
        /// What is wrong.
        message: String,
    },
}

/// What the reader did with twists in another frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TwistAction {
    /// The frame is rigidly attached to the camera (static transforms only): transformed with
    /// the adjoint of `camera_from_frame`, `ω_c = R ω`, `v_c = R v + p × ω_c`.
    Transformed,
    /// The frame moves relative to the camera (e.g. the robot's base): taken as the camera's
    /// own velocity expressed in that frame's axes (MoveIt Servo's convention) and rotated.
    Rotated,
    /// No transform to the camera: dropped.
    Dropped,
}

impl ReadWarning {
    /// A stable `snake_case` name of the variant.
    #[must_use]
    pub fn kind(&self) -> &'static str {
        match self {
            Self::OutOfOrder { .. } => "out_of_order",
            Self::DuplicateStamps { .. } => "duplicate_stamps",
            Self::StampMismatch { .. } => "stamp_mismatch",
            Self::UnsetStamps { .. } => "unset_stamps",
            Self::CalibrationLate { .. } => "calibration_late",
            Self::CalibrationChanges { .. } => "calibration_changes",
            Self::TargetChanges { .. } => "target_changes",
            Self::PointsDropped { .. } => "points_dropped",
            Self::UnreadableIds { .. } => "unreadable_ids",
            Self::TwistFrame { .. } => "twist_frame",
            Self::Ambiguous { .. } => "ambiguous",
            Self::NoTruth { .. } => "no_truth",
            Self::Undecoded { .. } => "undecoded",
            Self::Skipped { .. } => "skipped",
        }
    }
}

impl std::fmt::Display for ReadWarning {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::OutOfOrder { topic, count } => {
                write!(f, "{topic}: {count} messages out of time order in the file; read in time order")
            }
            Self::DuplicateStamps { topic, count, differing } => write!(
                f,
                "{topic}: {count} images repeat an earlier stamp ({differing} with different points); the first of each stamp is kept"
            ),
            Self::StampMismatch { topic, count, max_ns } => write!(
                f,
                "{topic}: {count} messages have a timestamp more than 1 ms from their log_time (up to {:.3} s); log_time is the frame time",
                *max_ns as f64 * 1e-9
            ),
            Self::UnsetStamps { topic, count } => {
                write!(f, "{topic}: {count} messages have header.stamp = 0; their log_time is used")
            }
            Self::CalibrationLate { frames_before } => write!(
                f,
                "the first calibration comes after {frames_before} frames; it is applied to them (one calibration per log)"
            ),
            Self::CalibrationChanges { count, first_ns } => write!(
                f,
                "the calibration changes {count} times, first at {:.3} s; pbvs uses one calibration per log (split the log)",
                *first_ns as f64 * 1e-9
            ),
            Self::TargetChanges { count } => {
                write!(f, "the target model changes {count} times; the first is used")
            }
            Self::PointsDropped { topic, count, reason } => {
                write!(f, "{topic}: {count} points dropped ({reason})")
            }
            Self::UnreadableIds { topic, count } => {
                write!(f, "{topic}: {count} detection labels are not LED indices; read as unlabeled points")
            }
            Self::TwistFrame { topic, frame, count, action } => match action {
                TwistAction::Transformed => write!(
                    f,
                    "{topic}: {count} twists in frame {frame:?}, rigidly attached to the camera: transformed into the camera frame"
                ),
                TwistAction::Rotated => write!(
                    f,
                    "{topic}: {count} twists in frame {frame:?}, which moves relative to the camera: taken as the camera's velocity in {frame:?} axes and rotated into the camera frame"
                ),
                TwistAction::Dropped => write!(
                    f,
                    "{topic}: {count} twists in frame {frame:?}, which has no transform to the camera at their time: dropped"
                ),
            },
            Self::Ambiguous { role, candidates } => write!(
                f,
                "several topics could be the {role} ({}); none is used: map one (--{role}-topic or [topics] {role} = \"…\")",
                candidates.join(", ")
            ),
            Self::NoTruth { reason } => write!(f, "no ground truth: {reason}"),
            Self::Skipped { topic, count, of, index, message } => write!(
                f,
                "{topic}: {count} of {of} messages not decoded, skipped (the first, message {index}: {message})"
            ),
            Self::Undecoded { topic, index, message } => {
                write!(f, "{topic}: message {index} not decoded ({message}); the topic is not used")
            }
        }
    }
}

/// Everything read from a log, in time order.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Episode {
    /// Metadata records by name.
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// Every topic seen, with its message count and role (unknown topics included, not decoded).
    pub topics: BTreeMap<String, TopicInfo>,
    /// The camera calibration, if logged.
    pub calibration: Option<LoggedCalibration>,
    /// The intrinsics of the points in [`Self::observations`] (after any undistortion).
    pub intrinsics: Option<PinholeIntrinsics>,
    /// The LED target model, if logged.
    pub target: Option<LedTarget>,
    /// Every image's LED points, one per stamp, in time order, with ground truth attached when
    /// the log has it.
    pub observations: Vec<Observation>,
    /// Commanded camera twists in the camera frame, in time order, each held until the next.
    pub twists: Vec<(Timestamp, Twist)>,
    /// Logged estimates, in time order.
    pub estimates: Vec<schema::PoseEstimate>,
    /// The logged true servoing states `(stamp, x, y)` (`/state/true`), in time order.
    pub true_states: Vec<(Timestamp, Vector3<f64>, Vector3<f64>)>,
    /// The logged estimated servoing states (`/state/estimated`), in time order.
    pub estimated_states: Vec<(Timestamp, Vector3<f64>, Vector3<f64>)>,
    /// When the target model was logged.
    pub target_stamp: Option<Timestamp>,
    /// Set when the file ended early: every complete message before is here.
    pub truncated: Option<Truncation>,
    /// What the reader did about an untidy log.
    pub warnings: Vec<ReadWarning>,
    /// Camera images, in time order, one per stamp, kept as logged ([`crate::image`]). A log
    /// with images and no LED points has one frame per image, with no points.
    pub images: Vec<crate::image::LoggedImage>,
    /// The camera and object frames ground truth was looked up between, and how.
    pub frames: Frames,
}

/// Frames of ground truth.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Frames {
    /// The camera's frame.
    pub camera: String,
    /// The target's frame.
    pub object: String,
    /// Where truth came from (`None`: the log has none).
    pub truth_source: Option<String>,
}

impl Episode {
    /// Whether the log carries ground truth.
    #[must_use]
    pub fn has_ground_truth(&self) -> bool {
        self.observations.iter().any(|o| o.ground_truth_c_from_o.is_some())
    }

    /// First and last image times.
    #[must_use]
    pub fn time_span(&self) -> Option<(Timestamp, Timestamp)> {
        Some((self.observations.first()?.stamp, self.observations.last()?.stamp))
    }

    /// The topic feeding `role`.
    #[must_use]
    pub fn topic_of(&self, role: Role) -> Option<&str> {
        self.topics.iter().find(|(_, i)| i.role == Some(role)).map(|(t, _)| t.as_str())
    }
}
