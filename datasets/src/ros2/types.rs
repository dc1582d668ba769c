//! The ROS 2 message types pbvs reads and writes: their `.msg` texts (standard types as the
//! ROS interfaces define them, and pbvs's own `pbvs_msgs`, a ROS package in `datasets/ros2/`),
//! the `ros2msg` schema text rosbag2 would embed for each, and what pbvs takes from a message.
//!
//! Fields are found by path in the schema the bag embeds, not assumed: `vision_msgs`'
//! `Detection2D` keeps its centre at `bbox.center.position` since Humble and at `bbox.center`
//! (a `geometry_msgs/Pose2D`) in Foxy and Galactic, and its LED id at
//! `results[0].hypothesis.class_id` or `results[0].id`; both read.

use pbvs_core::{
    LedPoint, LedTarget, Pose, Twist,
    nalgebra::{Point2, Point3, Quaternion, Translation3, UnitQuaternion, Vector3},
};

use super::msgdef::{self, Definitions, normalise};
use super::value::{Decoder, Interest, Value, resolve_path, uniform_offset};
use crate::calibration::CameraCalibration;
use crate::item::{Item, Transform};

macro_rules! msg {
    ($($name:literal => $path:literal),* $(,)?) => {
        &[$(($name, include_str!(concat!("../../ros2/", $path)))),*]
    };
}

/// Every `.msg` text pbvs knows, by `pkg/msg/Type`.
pub const MESSAGES: &[(&str, &str)] = msg! {
    "builtin_interfaces/msg/Time" => "standard/builtin_interfaces/msg/Time.msg",
    "std_msgs/msg/Header" => "standard/std_msgs/msg/Header.msg",
    "sensor_msgs/msg/CameraInfo" => "standard/sensor_msgs/msg/CameraInfo.msg",
    "sensor_msgs/msg/RegionOfInterest" => "standard/sensor_msgs/msg/RegionOfInterest.msg",
    "sensor_msgs/msg/Image" => "standard/sensor_msgs/msg/Image.msg",
    "sensor_msgs/msg/CompressedImage" => "standard/sensor_msgs/msg/CompressedImage.msg",
    "geometry_msgs/msg/Vector3" => "standard/geometry_msgs/msg/Vector3.msg",
    "geometry_msgs/msg/Point" => "standard/geometry_msgs/msg/Point.msg",
    "geometry_msgs/msg/Quaternion" => "standard/geometry_msgs/msg/Quaternion.msg",
    "geometry_msgs/msg/Pose" => "standard/geometry_msgs/msg/Pose.msg",
    "geometry_msgs/msg/PoseStamped" => "standard/geometry_msgs/msg/PoseStamped.msg",
    "geometry_msgs/msg/PoseWithCovariance" => "standard/geometry_msgs/msg/PoseWithCovariance.msg",
    "geometry_msgs/msg/Twist" => "standard/geometry_msgs/msg/Twist.msg",
    "geometry_msgs/msg/TwistStamped" => "standard/geometry_msgs/msg/TwistStamped.msg",
    "geometry_msgs/msg/Transform" => "standard/geometry_msgs/msg/Transform.msg",
    "geometry_msgs/msg/TransformStamped" => "standard/geometry_msgs/msg/TransformStamped.msg",
    "tf2_msgs/msg/TFMessage" => "standard/tf2_msgs/msg/TFMessage.msg",
    "vision_msgs/msg/Detection2DArray" => "standard/vision_msgs/msg/Detection2DArray.msg",
    "vision_msgs/msg/Detection2D" => "standard/vision_msgs/msg/Detection2D.msg",
    "vision_msgs/msg/ObjectHypothesisWithPose" => "standard/vision_msgs/msg/ObjectHypothesisWithPose.msg",
    "vision_msgs/msg/ObjectHypothesis" => "standard/vision_msgs/msg/ObjectHypothesis.msg",
    "vision_msgs/msg/BoundingBox2D" => "standard/vision_msgs/msg/BoundingBox2D.msg",
    "vision_msgs/msg/Pose2D" => "standard/vision_msgs/msg/Pose2D.msg",
    "vision_msgs/msg/Point2D" => "standard/vision_msgs/msg/Point2D.msg",
    "pbvs_msgs/msg/LedPoint" => "pbvs_msgs/msg/LedPoint.msg",
    "pbvs_msgs/msg/LedObservation" => "pbvs_msgs/msg/LedObservation.msg",
    "pbvs_msgs/msg/LedTarget" => "pbvs_msgs/msg/LedTarget.msg",
    "pbvs_msgs/msg/PoseEstimate" => "pbvs_msgs/msg/PoseEstimate.msg",
    "pbvs_msgs/msg/State" => "pbvs_msgs/msg/State.msg",
};

/// The `.msg` text of `name` (`pkg/msg/Type` or `pkg/Type`).
#[must_use]
pub fn message_text(name: &str) -> Option<&'static str> {
    let key = normalise(name);
    MESSAGES.iter().find(|(n, _)| normalise(n) == key).map(|(_, text)| *text)
}

/// The `ros2msg` schema text of `name` as rosbag2 writes it: its `.msg` text, then each
/// dependency (depth first, each once) after a line of 80 `=` and `MSG: pkg/msg/Type`.
///
/// # Panics
/// If `name` or a dependency is not in [`MESSAGES`] (a defect of this table, caught by its test).
#[must_use]
pub fn schema_text(name: &str) -> String {
    fn visit(name: &str, seen: &mut Vec<String>, order: &mut Vec<String>) {
        let text = message_text(name).unwrap_or_else(|| panic!("{name} is not in the table"));
        for dep in msgdef::referenced_types(name, text).expect("the table's texts parse") {
            if !seen.contains(&dep) {
                seen.push(dep.clone());
                order.push(dep.clone());
                visit(&dep, seen, order);
            }
        }
    }
    let (mut seen, mut order) = (vec![normalise(name)], Vec::new());
    visit(name, &mut seen, &mut order);
    let mut out = message_text(name).expect("checked").to_owned();
    for dep in order {
        let (pkg, ty) = dep.split_once('/').expect("pkg/Type");
        out.push_str(&"=".repeat(80));
        out.push_str(&format!("\nMSG: {pkg}/msg/{ty}\n"));
        out.push_str(message_text(&dep).expect("visited"));
    }
    out
}

/// Decodes messages of one ROS 2 type pbvs reads, as the log reader does (its schema parsed
/// once, its fields found by path, the fields pbvs uses extracted and checked). An entry point
/// for tools and fuzzers; the reader keeps one per channel.
#[derive(Clone, Debug)]
pub struct MessageReader(Ros2Channel);

impl MessageReader {
    /// A reader of `schema_name` messages whose `ros2msg` schema is `schema_text`.
    ///
    /// # Errors
    /// A type pbvs does not read, a schema that does not parse or lacks a field pbvs uses.
    pub fn new(schema_name: &str, schema_text: &str) -> Result<Self, String> {
        let kind =
            Ros2Kind::of(schema_name).ok_or_else(|| format!("type {schema_name} is not one pbvs reads"))?;
        Ros2Channel::new(kind, schema_name, schema_text).map(Self)
    }

    /// What pbvs takes from one message (its stamp and content, in `Debug` form) and its frame.
    /// `first`: decoded as the first message of its topic is (which names the frame; later ones
    /// skip the frame name of LED messages).
    ///
    /// # Errors
    /// The payload is not a valid message of the type.
    pub fn read(&mut self, payload: &[u8], first: bool) -> Result<(String, Option<String>), String> {
        let kind = self.0.kind;
        let (stamp, frame, item) = self.0.decode(payload, first)?;
        Ok((format!("{kind:?} at {stamp:?}: {item:?}"), frame))
    }
}

/// [`MessageReader::read`] of one message (feature `fuzzing`: for the fuzz targets and the
/// property tests that replay them).
///
/// # Errors
/// As [`MessageReader::new`] and [`MessageReader::read`].
#[cfg(feature = "fuzzing")]
pub fn read_message(
    schema_name: &str,
    schema_text: &str,
    payload: &[u8],
    first: bool,
) -> Result<(String, Option<String>), String> {
    MessageReader::new(schema_name, schema_text)?.read(payload, first)
}

/// The ROS 2 types pbvs reads (topics of other types are listed by `inspect` and skipped).
pub const READ: [&str; 11] = [
    "sensor_msgs/msg/CameraInfo",
    "vision_msgs/msg/Detection2DArray",
    "pbvs_msgs/msg/LedObservation",
    "pbvs_msgs/msg/LedTarget",
    "geometry_msgs/msg/TwistStamped",
    "geometry_msgs/msg/PoseStamped",
    "tf2_msgs/msg/TFMessage",
    "pbvs_msgs/msg/PoseEstimate",
    "pbvs_msgs/msg/State",
    "sensor_msgs/msg/Image",
    "sensor_msgs/msg/CompressedImage",
];

/// A ROS 2 type pbvs reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Ros2Kind {
    CameraInfo,
    Detections,
    LedObservation,
    LedTarget,
    TwistStamped,
    PoseStamped,
    TfMessage,
    PoseEstimate,
    State,
    Image,
    CompressedImage,
}

impl Ros2Kind {
    pub(crate) fn of(schema_name: &str) -> Option<Self> {
        Some(match normalise(schema_name).as_str() {
            "sensor_msgs/CameraInfo" => Self::CameraInfo,
            "vision_msgs/Detection2DArray" => Self::Detections,
            "pbvs_msgs/LedObservation" => Self::LedObservation,
            "pbvs_msgs/LedTarget" => Self::LedTarget,
            "geometry_msgs/TwistStamped" => Self::TwistStamped,
            "geometry_msgs/PoseStamped" => Self::PoseStamped,
            "tf2_msgs/TFMessage" => Self::TfMessage,
            "pbvs_msgs/PoseEstimate" => Self::PoseEstimate,
            "pbvs_msgs/State" => Self::State,
            "sensor_msgs/Image" => Self::Image,
            "sensor_msgs/CompressedImage" => Self::CompressedImage,
            _ => return None,
        })
    }
}

/// Field paths of a Detection2DArray schema, resolved once.
#[derive(Clone, Debug)]
struct DetectionPaths {
    detections: usize,
    u: Vec<usize>,
    v: Vec<usize>,
    /// `results` within a detection, then the id within one hypothesis.
    id: Option<(usize, Vec<usize>)>,
    /// When `bbox` is a uniform type (it is in every vision_msgs release): its field index and
    /// the byte offsets of the centre's x and y in it, read in place.
    bbox: Option<(usize, usize, usize)>,
}

/// One channel's decoder: its definitions, a reused buffer, resolved paths.
#[derive(Clone, Debug)]
pub(crate) struct Ros2Channel {
    pub(crate) kind: Ros2Kind,
    defs: Definitions,
    decoder: Decoder,
    /// What is decoded of each message, and of the first (which also names the frame).
    interest: (Interest, Interest),
    stamp: (Vec<usize>, Vec<usize>),
    frame: Vec<usize>,
    detections: Option<DetectionPaths>,
    /// A TwistStamped's `twist.linear` and `twist.angular`.
    twist: Option<(Vec<usize>, Vec<usize>)>,
    /// The last frame name read, shared by the items that name it (no allocation per message).
    last_frame: Option<std::sync::Arc<str>>,
}

/// A message pbvs could not take.
pub(crate) type Problem = String;

fn required(defs: &Definitions, ty: usize, path: &str) -> Result<Vec<usize>, Problem> {
    resolve_path(defs, ty, path)
        .map(|(p, _)| p)
        .ok_or_else(|| format!("the schema {} has no field {path}", defs.types[ty].name))
}

fn first_of(defs: &Definitions, ty: usize, paths: &[&str]) -> Result<Vec<usize>, Problem> {
    paths.iter().find_map(|p| resolve_path(defs, ty, p).map(|(p, _)| p)).ok_or_else(|| {
        format!("the schema {} has none of the fields {}", defs.types[ty].name, paths.join(", "))
    })
}

/// The type index of a message field at `path` from `ty` (for arrays: of the elements).
fn type_at(defs: &Definitions, ty: usize, path: &str) -> Result<usize, Problem> {
    resolve_path(defs, ty, path)
        .and_then(|(_, t)| t)
        .ok_or_else(|| format!("the schema {} has no message field {path}", defs.types[ty].name))
}

impl Ros2Channel {
    /// A decoder for a channel of `kind` whose schema is `text`.
    pub(crate) fn new(kind: Ros2Kind, schema_name: &str, text: &str) -> Result<Self, Problem> {
        let defs = Definitions::parse(schema_name, text).map_err(|e| format!("its ros2msg schema: {e}"))?;
        let header = if kind == Ros2Kind::TfMessage { None } else { Some(()) };
        let (stamp, frame) = match header {
            Some(()) => (
                (required(&defs, 0, "header.stamp.sec")?, required(&defs, 0, "header.stamp.nanosec")?),
                required(&defs, 0, "header.frame_id")?,
            ),
            None => ((Vec::new(), Vec::new()), Vec::new()),
        };
        let detections = if kind == Ros2Kind::Detections {
            let det = type_at(&defs, 0, "detections")?;
            let u = first_of(&defs, det, &["bbox.center.position.x", "bbox.center.x"])?;
            let v = first_of(&defs, det, &["bbox.center.position.y", "bbox.center.y"])?;
            let id = match resolve_path(&defs, det, "results") {
                Some((r, Some(hyp))) => {
                    let inner = first_of(&defs, hyp, &["hypothesis.class_id", "id"])?;
                    Some((r[0], inner))
                }
                _ => None,
            };
            let bbox = resolve_path(&defs, det, "bbox").and_then(|(k, t)| {
                let t = t?;
                let off = |paths: [&str; 2]| paths.iter().find_map(|p| uniform_offset(&defs, t, p));
                Some((k[0], off(["center.position.x", "center.x"])?, off(["center.position.y", "center.y"])?))
            });
            Some(DetectionPaths { detections: required(&defs, 0, "detections")?[0], u, v, id, bbox })
        } else {
            None
        };
        // A detection's pose and covariance (344 bytes) and its box size are skipped on the wire.
        let interest = match kind {
            Ros2Kind::Detections | Ros2Kind::LedObservation => {
                let mut paths = vec![
                    "header.stamp",
                    "points",
                    "detections.bbox.center",
                    "detections.results.hypothesis.class_id",
                    "detections.results.id",
                ];
                let every = Interest::of(&defs, &paths);
                paths.push("header.frame_id");
                (every, Interest::of(&defs, &paths))
            }
            _ => (Interest::all(&defs), Interest::all(&defs)),
        };
        let twist = if kind == Ros2Kind::TwistStamped {
            Some((required(&defs, 0, "twist.linear")?, required(&defs, 0, "twist.angular")?))
        } else {
            None
        };
        let ch = Self {
            kind,
            defs,
            decoder: Decoder::new(),
            interest,
            stamp,
            frame,
            detections,
            twist,
            last_frame: None,
        };
        ch.check_fields()?;
        Ok(ch)
    }

    /// The fields each kind reads exist (so a message never fails for a schema reason).
    fn check_fields(&self) -> Result<(), Problem> {
        let need: &[&str] = match self.kind {
            Ros2Kind::CameraInfo => &["height", "width", "distortion_model", "d", "k", "r", "p"],
            Ros2Kind::Detections => &[],
            Ros2Kind::LedObservation => &["points"],
            Ros2Kind::LedTarget => &["points"],
            Ros2Kind::TwistStamped => &["twist.linear.x", "twist.angular.z"],
            Ros2Kind::PoseStamped => &["pose.position.x", "pose.orientation.w"],
            Ros2Kind::TfMessage => &["transforms"],
            Ros2Kind::PoseEstimate => &["estimator", "valid", "c_from_o.position.x", "covariance", "error"],
            Ros2Kind::State => &["x.x", "y.z"],
            Ros2Kind::Image => &["height", "width", "encoding", "is_bigendian", "step", "data"],
            Ros2Kind::CompressedImage => &["format", "data"],
        };
        for path in need {
            required(&self.defs, 0, path)?;
        }
        Ok(())
    }

    /// Decodes one message: its header stamp (ns; `None` when zero, i.e. unset), its frame id
    /// (only if `want_frame`) and what pbvs takes from it.
    pub(crate) fn decode(
        &mut self,
        data: &[u8],
        want_frame: bool,
    ) -> Result<(Option<u64>, Option<String>, Item), Problem> {
        let kind = self.kind;
        let interest = if want_frame { &self.interest.1 } else { &self.interest.0 };
        let m = self.decoder.decode_with(&self.defs, data, interest).map_err(|e| e.to_string())?;
        let (stamp, frame) = if kind == Ros2Kind::TfMessage {
            (None, None)
        } else {
            let stamp = time(m.at(&self.stamp.0), m.at(&self.stamp.1))?;
            let frame = if want_frame || kind != Ros2Kind::Detections && kind != Ros2Kind::LedObservation {
                m.at(&self.frame).and_then(|v| v.as_str())
            } else {
                None
            };
            (stamp, frame)
        };
        let shared = |last: &mut Option<std::sync::Arc<str>>| -> std::sync::Arc<str> {
            let name = frame.unwrap_or("");
            match last {
                Some(a) if **a == *name => a.clone(),
                _ => {
                    let a: std::sync::Arc<str> = name.into();
                    *last = Some(a.clone());
                    a
                }
            }
        };
        let item = match kind {
            Ros2Kind::Detections => detections(&m, self.detections.as_ref().expect("set for this kind"))?,
            Ros2Kind::LedObservation => led_observation(&m)?,
            Ros2Kind::CameraInfo => {
                Item::Calibration(Box::new(camera_info(&m, frame.unwrap_or("").to_owned())?))
            }
            Ros2Kind::LedTarget => {
                let points = m.field("points").ok_or("no points")?;
                let points = points.elements().map(|p| point3(Some(p))).collect::<Result<Vec<_>, _>>()?;
                Item::Target(LedTarget::from_points(points))
            }
            Ros2Kind::TwistStamped => {
                let (linear, angular) = self.twist.as_ref().expect("set for this kind");
                Item::Twist {
                    frame_id: shared(&mut self.last_frame),
                    twist: Twist::new(vector3(m.at(linear))?, vector3(m.at(angular))?),
                }
            }
            Ros2Kind::PoseStamped => {
                Item::Pose { frame_id: shared(&mut self.last_frame), pose: pose(m.field("pose"))? }
            }
            Ros2Kind::TfMessage => {
                let transforms = m.field("transforms").ok_or("no transforms")?;
                let mut out = Vec::with_capacity(transforms.count().unwrap_or(0));
                for t in transforms.elements() {
                    let stamp = time(t.path("header.stamp.sec"), t.path("header.stamp.nanosec"))?;
                    let parent =
                        t.path("header.frame_id").and_then(|v| v.as_str()).ok_or("no header.frame_id")?;
                    let child =
                        t.field("child_frame_id").and_then(|v| v.as_str()).ok_or("no child_frame_id")?;
                    let tr = t.field("transform");
                    let p = vector3(tr.and_then(|x| x.field("translation")))?;
                    let q = quaternion(tr.and_then(|x| x.field("rotation")))?;
                    out.push(Transform {
                        parent: parent.trim_start_matches('/').to_owned(),
                        child: child.trim_start_matches('/').to_owned(),
                        stamp,
                        parent_from_child: Pose::from_parts(Translation3::from(p), q),
                    });
                }
                Item::Transforms(out)
            }
            Ros2Kind::PoseEstimate => pose_estimate(&m, stamp)?,
            Ros2Kind::State => Item::State(vector3(m.field("x"))?, vector3(m.field("y"))?),
            Ros2Kind::Image => {
                let u32_of = |f: &str| {
                    m.field(f)
                        .and_then(|v| v.as_i64())
                        .and_then(|v| u32::try_from(v).ok())
                        .ok_or(format!("no {f}"))
                };
                let data = m.field("data").and_then(|v| v.bytes()).ok_or("no data")?;
                Item::Image {
                    frame_id: frame.unwrap_or("").to_owned(),
                    data: crate::image::ImageData::Raw {
                        width: u32_of("width")?,
                        height: u32_of("height")?,
                        encoding: m.field("encoding").and_then(|v| v.as_str()).unwrap_or("").to_owned(),
                        step: u32_of("step")?,
                        big_endian: u32_of("is_bigendian")? != 0,
                        data: data.to_vec(),
                    },
                }
            }
            Ros2Kind::CompressedImage => {
                let format = m.field("format").and_then(|v| v.as_str()).unwrap_or("");
                let data = m.field("data").and_then(|v| v.bytes()).ok_or("no data")?;
                // image_transport's `ORIG_PIXFMT; CODEC compressed`, or the bare codec.
                let data = if format.to_ascii_lowercase().contains("png") {
                    crate::image::ImageData::Png(data.to_vec())
                } else {
                    crate::image::ImageData::Compressed { format: format.to_owned(), data: data.to_vec() }
                };
                Item::Image { frame_id: frame.unwrap_or("").to_owned(), data }
            }
        };
        Ok((stamp, frame.map(str::to_owned), item))
    }
}

/// A header time in ns: `None` for the unset time 0; an error for a negative second or
/// `nanosec` ≥ 1e9 (both outside `builtin_interfaces/Time`'s meaning).
fn time(sec: Option<Value<'_>>, nsec: Option<Value<'_>>) -> Result<Option<u64>, Problem> {
    let (sec, nsec) = (
        sec.and_then(|v| v.as_i64()).ok_or("no stamp.sec")?,
        nsec.and_then(|v| v.as_i64()).ok_or("no stamp.nanosec")?,
    );
    if sec < 0 {
        return Err(format!("stamp.sec = {sec} is negative"));
    }
    if !(0..1_000_000_000).contains(&nsec) {
        return Err(format!("stamp.nanosec = {nsec} is not below 1e9"));
    }
    let ns = (sec as u64) * 1_000_000_000 + nsec as u64;
    Ok((ns != 0).then_some(ns))
}

fn num(v: Option<Value<'_>>, what: &str) -> Result<f64, Problem> {
    v.and_then(|v| v.as_f64()).ok_or_else(|| format!("no number {what}"))
}

/// A `geometry_msgs` vector or point: its fields `x`, `y`, `z` (in this order in every version).
fn vector3(v: Option<Value<'_>>) -> Result<Vector3<f64>, Problem> {
    let v = v.ok_or("no vector")?;
    let by_index = v.message_def().is_some_and(|d| {
        d.fields.len() == 3 && d.fields.iter().zip(["x", "y", "z"]).all(|(f, n)| f.name == n)
    });
    let get = |k: usize, name: &str| if by_index { v.field_at(k) } else { v.field(name) };
    let out = Vector3::new(num(get(0, "x"), "x")?, num(get(1, "y"), "y")?, num(get(2, "z"), "z")?);
    if out.iter().all(|c| c.is_finite()) { Ok(out) } else { Err(format!("a vector is not finite: {out:?}")) }
}

fn point3(v: Option<Value<'_>>) -> Result<Point3<f64>, Problem> {
    vector3(v).map(Point3::from)
}

fn quaternion(v: Option<Value<'_>>) -> Result<UnitQuaternion<f64>, Problem> {
    let v = v.ok_or("no quaternion")?;
    let q = Quaternion::new(
        num(v.field("w"), "w")?,
        num(v.field("x"), "x")?,
        num(v.field("y"), "y")?,
        num(v.field("z"), "z")?,
    );
    let n = q.norm();
    if n.is_finite() && n > 1e-6 {
        Ok(crate::convert::unit(q))
    } else {
        Err("the quaternion is not finite or is zero".into())
    }
}

fn pose(v: Option<Value<'_>>) -> Result<Pose, Problem> {
    let v = v.ok_or("no pose")?;
    Ok(Pose::from_parts(
        Translation3::from(vector3(v.field("position"))?),
        quaternion(v.field("orientation"))?,
    ))
}

fn detections(m: &Value<'_>, paths: &DetectionPaths) -> Result<Item, Problem> {
    let list = m.field_at(paths.detections).ok_or("no detections")?;
    let mut points = Vec::with_capacity(list.count().unwrap_or(0));
    let mut bad_ids = 0;
    for d in list.elements() {
        let fast = paths.bbox.and_then(|(k, ou, ov)| {
            let b = d.field_at(k)?;
            Some((b.inline_f64(ou)?, b.inline_f64(ov)?))
        });
        let (u, v) = match fast {
            Some(uv) => uv,
            None => (num(d.at(&paths.u), "bbox centre x")?, num(d.at(&paths.v), "bbox centre y")?),
        };
        let id = match &paths.id {
            Some((results, inner)) => {
                match d.field_at(*results).and_then(|r| r.element(0)).and_then(|h| h.at(inner)) {
                    Some(class) => {
                        let text = class.as_str().unwrap_or("");
                        match text.trim().parse::<u32>() {
                            Ok(id) => Some(id),
                            Err(_) => {
                                bad_ids += usize::from(!text.trim().is_empty());
                                None
                            }
                        }
                    }
                    None => None,
                }
            }
            None => None,
        };
        points.push(LedPoint { id, uv: Point2::new(u, v) });
    }
    Ok(Item::Leds { points, unreadable_ids: bad_ids })
}

fn led_observation(m: &Value<'_>) -> Result<Item, Problem> {
    let list = m.field("points").ok_or("no points")?;
    let mut points = Vec::with_capacity(list.count().unwrap_or(0));
    for p in list.elements() {
        let id = p.field("id").and_then(|v| v.as_i64()).ok_or("no point id")?;
        let id = match id {
            -1 => None,
            0.. => Some(u32::try_from(id).map_err(|_| format!("LED id {id} is out of range"))?),
            _ => return Err(format!("LED id {id} is neither an index nor UNLABELED (-1)")),
        };
        points.push(LedPoint { id, uv: Point2::new(num(p.field("u"), "u")?, num(p.field("v"), "v")?) });
    }
    Ok(Item::Leds { points, unreadable_ids: 0 })
}

fn fixed<const N: usize>(v: Option<Value<'_>>, what: &str) -> Result<[f64; N], Problem> {
    let v = v.ok_or_else(|| format!("no {what}"))?;
    let mut out = [0.0; N];
    if v.count() != Some(N) {
        return Err(format!("{what} has {:?} elements, not {N}", v.count()));
    }
    for (o, x) in out.iter_mut().zip(v.floats()) {
        *o = x;
    }
    Ok(out)
}

fn camera_info(m: &Value<'_>, frame_id: String) -> Result<CameraCalibration, Problem> {
    let u32_of = |path: &str| -> Result<u32, Problem> {
        m.path(path)
            .and_then(|v| v.as_i64())
            .and_then(|v| u32::try_from(v).ok())
            .ok_or_else(|| format!("no {path}"))
    };
    let roi = |f: &str| u32_of(&format!("roi.{f}")).unwrap_or(0);
    Ok(CameraCalibration {
        frame_id,
        width: u32_of("width")?,
        height: u32_of("height")?,
        distortion_model: m.field("distortion_model").and_then(|v| v.as_str()).unwrap_or("").to_owned(),
        d: m.field("d").map(|d| d.floats().collect()).unwrap_or_default(),
        k: fixed(m.field("k"), "k")?,
        r: fixed(m.field("r"), "r")?,
        p: fixed(m.field("p"), "p")?,
        binning: (u32_of("binning_x").unwrap_or(0), u32_of("binning_y").unwrap_or(0)),
        roi: (roi("x_offset"), roi("y_offset"), roi("width"), roi("height")),
    })
}

fn pose_estimate(m: &Value<'_>, stamp: Option<u64>) -> Result<Item, Problem> {
    use crate::schema;
    let valid = m.field("valid").and_then(|v| v.as_f64()).ok_or("no valid")? != 0.0;
    let has_cov = m.field("has_covariance").and_then(|v| v.as_f64()).unwrap_or(0.0) != 0.0;
    let text = |f: &str| m.field(f).and_then(|v| v.as_str()).unwrap_or("").to_owned();
    let c_from_o = if valid { Some(crate::convert::pose(&pose(m.field("c_from_o"))?)) } else { None };
    let error = text("error");
    Ok(Item::Estimate(Box::new(schema::PoseEstimate {
        timestamp: crate::convert::time(pbvs_core::Timestamp(stamp.unwrap_or(0))),
        estimator: text("estimator"),
        c_from_o,
        covariance: has_cov.then(|| m.field("covariance").map(|c| c.floats().collect()).unwrap_or_default()),
        reprojection_rms_px: if valid {
            m.field("reprojection_rms_px").and_then(|v| v.as_f64())
        } else {
            None
        },
        iterations: if valid {
            m.field("iterations").and_then(|v| v.as_i64()).and_then(|v| u32::try_from(v).ok())
        } else {
            None
        },
        error: (!error.is_empty()).then_some(error),
    })))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_table_type_composes_and_parses() {
        for (name, _) in MESSAGES {
            let text = schema_text(name);
            let defs = Definitions::parse(name, &text).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(defs.root().name, normalise(name));
        }
        let info = schema_text("sensor_msgs/msg/CameraInfo");
        assert!(
            info.contains("\nMSG: std_msgs/msg/Header\n")
                && info.contains("\nMSG: builtin_interfaces/msg/Time\n")
        );
        assert_eq!(info.matches(&"=".repeat(80)).count(), 3, "Header, Time, RegionOfInterest, each once");
    }

    #[test]
    fn the_list_of_read_types_is_the_reader_s() {
        for name in READ {
            assert!(Ros2Kind::of(name).is_some(), "{name}");
        }
        let read = MESSAGES.iter().filter(|(n, _)| Ros2Kind::of(n).is_some()).count();
        assert_eq!(read, READ.len());
    }

    #[test]
    fn every_kind_finds_its_fields_in_the_standard_schemas() {
        for (name, _) in MESSAGES {
            if let Some(kind) = Ros2Kind::of(name) {
                Ros2Channel::new(kind, name, &schema_text(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
            }
        }
    }

    #[test]
    fn foxy_detections_read_the_centre_and_id_where_foxy_keeps_them() {
        let sep = "=".repeat(80);
        let foxy = format!(
            "std_msgs/Header header\nDetection2D[] detections\n{sep}\nMSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n\
             {sep}\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n\
             {sep}\nMSG: vision_msgs/Detection2D\nstd_msgs/Header header\nObjectHypothesisWithPose[] results\nBoundingBox2D bbox\nbool is_tracking\nstring tracking_id\n\
             {sep}\nMSG: vision_msgs/ObjectHypothesisWithPose\nstring id\nfloat64 score\n\
             {sep}\nMSG: vision_msgs/BoundingBox2D\ngeometry_msgs/Pose2D center\nfloat64 size_x\nfloat64 size_y\n\
             {sep}\nMSG: geometry_msgs/Pose2D\nfloat64 x\nfloat64 y\nfloat64 theta\n"
        );
        let mut ch =
            Ros2Channel::new(Ros2Kind::Detections, "vision_msgs/msg/Detection2DArray", &foxy).unwrap();
        let mut w = super::super::cdr::CdrWriter::new();
        w.i32(3);
        w.u32(40);
        w.string("cam");
        w.sequence_len(1);
        w.i32(3);
        w.u32(40);
        w.string("cam");
        w.sequence_len(1);
        w.string("2");
        w.f64(1.0);
        for x in [410.5, 290.25, 0.0, 4.0, 4.0] {
            w.f64(x);
        }
        w.bool(false);
        w.string("");
        let (stamp, frame, item) = ch.decode(&w.finish(), true).unwrap();
        assert_eq!((stamp, frame.as_deref()), (Some(3_000_000_040), Some("cam")));
        match item {
            Item::Leds { points, unreadable_ids } => {
                assert_eq!(unreadable_ids, 0);
                assert_eq!(points, vec![LedPoint { id: Some(2), uv: Point2::new(410.5, 290.25) }]);
            }
            other => panic!("{other:?}"),
        }
    }
}
