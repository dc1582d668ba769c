//! What the reader takes from each message, whatever its encoding: pbvs's JSON topics and the
//! ROS 2 types of [`crate::ros2::types`] decode to the same [`Item`]s ([`crate::item`]).

use pbvs_core::{LedPoint, Twist};

use crate::calibration::CameraCalibration;
use crate::item::Item;
use crate::ros2::types::Ros2Kind;
use crate::{convert, schema};

/// A pbvs JSON schema the reader knows.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum JsonKind {
    Leds,
    Calibration,
    Target,
    Twist,
    Pose,
    Estimate,
    State,
    CompressedImage,
    RawImage,
    /// For viewers: counted, not decoded.
    Viewing,
}

impl JsonKind {
    pub(crate) fn of(schema: &str) -> Option<Self> {
        Some(match schema {
            "pbvs.LedObservation" => Self::Leds,
            "foxglove.CameraCalibration" => Self::Calibration,
            "pbvs.LedTarget" => Self::Target,
            "pbvs.Twist" => Self::Twist,
            "foxglove.PoseInFrame" => Self::Pose,
            "pbvs.PoseEstimate" => Self::Estimate,
            "pbvs.State" => Self::State,
            "foxglove.CompressedImage" => Self::CompressedImage,
            "foxglove.RawImage" => Self::RawImage,
            "foxglove.ImageAnnotations" | "foxglove.FrameTransform" => Self::Viewing,
            _ => return None,
        })
    }
}

/// A channel's message type, as the reader sees it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Kind {
    Json(JsonKind),
    Ros2(Ros2Kind),
}

/// What a topic feeds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
#[non_exhaustive]
pub enum Role {
    /// The LED image points (one message per image).
    Leds,
    /// The camera calibration.
    Calibration,
    /// The LED target model.
    Target,
    /// The commanded camera twist.
    Twist,
    /// Ground truth: the object's pose in a frame of the transform tree.
    Truth,
    /// Transforms (`/tf`, `/tf_static`): ground truth and twist frames by frame names.
    Transforms,
    /// A logged estimate.
    Estimate,
    /// Camera images (an image log: `pbvs detect` turns it into LED points).
    Image,
}

impl Role {
    /// Every role, in the order `inspect` prints them.
    pub const ALL: [Self; 8] = [
        Self::Leds,
        Self::Calibration,
        Self::Target,
        Self::Twist,
        Self::Truth,
        Self::Transforms,
        Self::Estimate,
        Self::Image,
    ];

    /// The role's name in `[topics]` and in flags (`--leds-topic`).
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Leds => "leds",
            Self::Calibration => "calibration",
            Self::Target => "target",
            Self::Twist => "twist",
            Self::Truth => "truth",
            Self::Transforms => "tf",
            Self::Estimate => "estimate",
            Self::Image => "image",
        }
    }
}

impl std::fmt::Display for Role {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl Kind {
    /// The role a channel of this kind can feed.
    pub(crate) fn role(self) -> Option<Role> {
        Some(match self {
            Self::Json(JsonKind::Leds) | Self::Ros2(Ros2Kind::Detections | Ros2Kind::LedObservation) => {
                Role::Leds
            }
            Self::Json(JsonKind::Calibration) | Self::Ros2(Ros2Kind::CameraInfo) => Role::Calibration,
            Self::Json(JsonKind::Target) | Self::Ros2(Ros2Kind::LedTarget) => Role::Target,
            Self::Json(JsonKind::Twist) | Self::Ros2(Ros2Kind::TwistStamped) => Role::Twist,
            Self::Json(JsonKind::Pose) | Self::Ros2(Ros2Kind::PoseStamped) => Role::Truth,
            Self::Ros2(Ros2Kind::TfMessage) => Role::Transforms,
            Self::Json(JsonKind::Estimate) | Self::Ros2(Ros2Kind::PoseEstimate) => Role::Estimate,
            Self::Json(JsonKind::CompressedImage | JsonKind::RawImage)
            | Self::Ros2(Ros2Kind::Image | Ros2Kind::CompressedImage) => Role::Image,
            Self::Json(JsonKind::State | JsonKind::Viewing) | Self::Ros2(Ros2Kind::State) => return None,
        })
    }
}

fn json<'a, T: serde::Deserialize<'a>>(data: &'a [u8]) -> Result<T, String> {
    serde_json::from_slice(data).map_err(|e| e.to_string())
}

/// A message `timestamp`, checked against what the schema promises (`nsec` < 1e9).
fn time(t: schema::Time) -> Result<u64, String> {
    if t.nsec >= 1_000_000_000 {
        return Err(format!("timestamp.nsec = {} is not below 1e9", t.nsec));
    }
    Ok(t.nanos())
}

/// `pbvs.LedObservation` decoded straight into core points: the checks of
/// [`schema::LedObservation`] (the same fields, required and typed alike) without its
/// intermediate vector. Replay is dominated by this message.
#[derive(serde::Deserialize)]
struct LedObservationIn<'a> {
    timestamp: schema::Time,
    #[allow(dead_code)]
    #[serde(borrow)]
    frame_id: std::borrow::Cow<'a, str>,
    points: PointsIn,
}

struct PointsIn(Vec<LedPoint>);

impl<'de> serde::Deserialize<'de> for PointsIn {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Visitor;
        impl<'de> serde::de::Visitor<'de> for Visitor {
            type Value = PointsIn;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("an array of LED points")
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(self, mut seq: A) -> Result<PointsIn, A::Error> {
                let mut points = Vec::with_capacity(seq.size_hint().unwrap_or(4).min(64));
                while let Some(p) = seq.next_element::<schema::LedPoint>()? {
                    points.push(LedPoint { id: p.id, uv: pbvs_core::nalgebra::Point2::new(p.u, p.v) });
                }
                Ok(PointsIn(points))
            }
        }
        d.deserialize_seq(Visitor)
    }
}

/// Decodes a pbvs JSON message: its `timestamp` (ns) and what it gives.
pub(crate) fn decode_json(kind: JsonKind, data: &[u8]) -> Result<(Option<u64>, Item), String> {
    Ok(match kind {
        JsonKind::Leds => {
            let (t, points) = match crate::fast_json::led_observation(data) {
                Some(fast) => fast,
                None => {
                    let m: LedObservationIn<'_> = json(data)?;
                    (m.timestamp, m.points.0)
                }
            };
            (Some(time(t)?), Item::Leds { points, unreadable_ids: 0 })
        }
        JsonKind::Calibration => {
            let m: schema::CameraCalibration = json(data)?;
            let c = CameraCalibration {
                frame_id: m.frame_id,
                width: m.width,
                height: m.height,
                distortion_model: m.distortion_model,
                d: m.D,
                k: m.K,
                r: m.R,
                p: m.P,
                binning: (1, 1),
                roi: (0, 0, 0, 0),
            };
            (Some(time(m.timestamp)?), Item::Calibration(Box::new(c)))
        }
        JsonKind::Target => {
            let m: schema::LedTarget = json(data)?;
            if let Some(p) =
                m.points.iter().find(|p| !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite()))
            {
                return Err(format!("an LED position is not finite: {p:?}"));
            }
            (None, Item::Target(convert::from_target(&m)))
        }
        JsonKind::Twist => {
            let m: schema::Twist = json(data)?;
            let twist = Twist::new(convert::from_vec3(&m.linear), convert::from_vec3(&m.angular));
            (Some(time(m.timestamp)?), Item::Twist { frame_id: m.frame_id.into(), twist })
        }
        JsonKind::Pose => {
            let m: schema::PoseInFrame = json(data)?;
            let pose = convert::from_pose(&m.pose).ok_or("pose is not finite or its quaternion is zero")?;
            (Some(time(m.timestamp)?), Item::Pose { frame_id: m.frame_id.into(), pose })
        }
        JsonKind::Estimate => {
            let m: schema::PoseEstimate = json(data)?;
            (Some(time(m.timestamp)?), Item::Estimate(Box::new(m)))
        }
        JsonKind::State => {
            let m: schema::State = json(data)?;
            (Some(time(m.timestamp)?), Item::State(convert::from_vec3(&m.x), convert::from_vec3(&m.y)))
        }
        JsonKind::CompressedImage => {
            let m: schema::CompressedImage = json(data)?;
            let bytes = crate::image::base64_decode(&m.data)?;
            let data = if m.format.eq_ignore_ascii_case("png") {
                crate::image::ImageData::Png(bytes)
            } else {
                crate::image::ImageData::Compressed { format: m.format, data: bytes }
            };
            (Some(time(m.timestamp)?), Item::Image { frame_id: m.frame_id, data })
        }
        JsonKind::RawImage => {
            let m: schema::RawImage = json(data)?;
            let bytes = crate::image::base64_decode(&m.data)?;
            let raw = crate::image::ImageData::Raw {
                width: m.width,
                height: m.height,
                encoding: m.encoding,
                step: m.step,
                big_endian: false,
                data: bytes,
            };
            (Some(time(m.timestamp)?), Item::Image { frame_id: m.frame_id, data: raw })
        }
        JsonKind::Viewing => (None, Item::Checked),
    })
}
