//! Message types of the log and their JSON schemas (`docs/log-format.md`).
//!
//! Foxglove's well-known schemas are used where one fits (`foxglove.CameraCalibration`,
//! `foxglove.PoseInFrame`), so the log opens in Foxglove with no plugin; the LED observations,
//! the target model, the twist, the state `X` and the estimator outputs are pbvs's own.

use serde::{Deserialize, Serialize};

/// A time as Foxglove writes it: seconds and nanoseconds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Time {
    /// Whole seconds.
    pub sec: u32,
    /// Nanoseconds, `< 1e9`.
    pub nsec: u32,
}

impl Time {
    /// The last time the schema can hold: `sec` is a `u32`, so 2³² s − 1 ns (year 2106 as Unix
    /// time).
    pub const MAX_NANOS: u64 = (u32::MAX as u64 + 1) * 1_000_000_000 - 1;

    /// From nanoseconds; `None` beyond [`Time::MAX_NANOS`] (the seconds would not fit).
    #[must_use]
    pub fn from_nanos(ns: u64) -> Option<Self> {
        let sec = u32::try_from(ns / 1_000_000_000).ok()?;
        Some(Self { sec, nsec: (ns % 1_000_000_000) as u32 })
    }

    /// To nanoseconds.
    #[must_use]
    pub fn nanos(&self) -> u64 {
        u64::from(self.sec) * 1_000_000_000 + u64::from(self.nsec)
    }
}

/// `{x, y, z}`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

/// `{x, y, z, w}` (Foxglove's order; never a bare array).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

/// `foxglove.Pose`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct Pose {
    pub position: Vector3,
    pub orientation: Quaternion,
}

/// `foxglove.PoseInFrame`: the object pose in `frame_id` ("camera").
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct PoseInFrame {
    pub timestamp: Time,
    pub frame_id: String,
    pub pose: Pose,
}

/// `foxglove.CameraCalibration` (undistorted pinhole: `D` empty).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs, non_snake_case)]
pub struct CameraCalibration {
    pub timestamp: Time,
    pub frame_id: String,
    pub width: u32,
    pub height: u32,
    pub distortion_model: String,
    pub D: Vec<f64>,
    pub K: [f64; 9],
    pub R: [f64; 9],
    pub P: [f64; 12],
}

/// One LED point: `id` is `null` for identical LEDs; `u`, `v` in pixels (undistorted).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct LedPoint {
    #[serde(default)]
    pub id: Option<u32>,
    pub u: f64,
    pub v: f64,
}

/// `pbvs.LedObservation`: the LEDs visible in one image, stamped at exposure.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct LedObservation {
    pub timestamp: Time,
    pub frame_id: String,
    pub points: Vec<LedPoint>,
}

/// `pbvs.LedTarget`: LED positions in the object frame (m), id = index.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct LedTarget {
    pub frame_id: String,
    pub points: Vec<Vector3>,
}

/// `pbvs.Twist`: the commanded camera twist, camera frame (m/s, rad/s).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct Twist {
    pub timestamp: Time,
    pub frame_id: String,
    pub linear: Vector3,
    pub angular: Vector3,
}

/// `pbvs.State`: the paper's `X = (x, y)` of `cd_from_c` (m, dimensionless).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct State {
    pub timestamp: Time,
    pub x: Vector3,
    pub y: Vector3,
}

/// `pbvs.PoseEstimate`: an estimator's output for one image, or its error.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct PoseEstimate {
    pub timestamp: Time,
    pub estimator: String,
    #[serde(default)]
    pub c_from_o: Option<Pose>,
    /// Row-major 6×6, `[ρ; φ]` left perturbation in the camera frame, when known.
    #[serde(default)]
    pub covariance: Option<Vec<f64>>,
    #[serde(default)]
    pub reprojection_rms_px: Option<f64>,
    #[serde(default)]
    pub iterations: Option<u32>,
    #[serde(default)]
    pub error: Option<String>,
}

/// `foxglove.FrameTransform`: `child_frame_id`'s pose in `parent_frame_id`, for Foxglove's 3D
/// panel (`camera` → `object` from the truth, `camera` → `object_estimated` from the estimate).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct FrameTransform {
    pub timestamp: Time,
    pub parent_frame_id: String,
    pub child_frame_id: String,
    pub translation: Vector3,
    pub rotation: Quaternion,
}

/// `{x, y}` in pixels (Foxglove's `Point2`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct Point2 {
    pub x: f64,
    pub y: f64,
}

/// RGBA in `[0, 1]` (Foxglove's `Color`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct Color {
    pub r: f64,
    pub g: f64,
    pub b: f64,
    pub a: f64,
}

/// Foxglove's `CircleAnnotation`: a circle on the image, pixels.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct CircleAnnotation {
    pub timestamp: Time,
    pub position: Point2,
    pub diameter: f64,
    pub thickness: f64,
    pub fill_color: Color,
    pub outline_color: Color,
}

/// Foxglove's `TextAnnotation`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct TextAnnotation {
    pub timestamp: Time,
    pub position: Point2,
    pub text: String,
    pub font_size: f64,
    pub text_color: Color,
    pub background_color: Color,
}

/// `foxglove.CompressedImage`: a camera image as PNG (base64 in JSON).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct CompressedImage {
    pub timestamp: Time,
    pub frame_id: String,
    pub data: String,
    pub format: String,
}

/// `foxglove.RawImage`: an uncompressed camera image (base64 in JSON).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct RawImage {
    pub timestamp: Time,
    pub frame_id: String,
    pub width: u32,
    pub height: u32,
    pub encoding: String,
    pub step: u32,
    pub data: String,
}

/// `foxglove.ImageAnnotations`: the LED centroids as circles and their ids as text, drawn over
/// the camera image in Foxglove's Image panel. For viewing only: pbvs does not read it back.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct ImageAnnotations {
    pub circles: Vec<CircleAnnotation>,
    /// Foxglove's `PointsAnnotation`s (none written).
    pub points: Vec<serde_json::Value>,
    pub texts: Vec<TextAnnotation>,
}

const TIME: &str = r#"{"type":"object","properties":{"sec":{"type":"integer","minimum":0},"nsec":{"type":"integer","minimum":0,"maximum":999999999}},"required":["sec","nsec"]}"#;
const VEC3: &str = r#"{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"}},"required":["x","y","z"]}"#;

fn pose_schema() -> String {
    format!(
        r#"{{"type":"object","properties":{{"position":{VEC3},"orientation":{{"type":"object","properties":{{"x":{{"type":"number"}},"y":{{"type":"number"}},"z":{{"type":"number"}},"w":{{"type":"number"}}}},"required":["x","y","z","w"]}}}},"required":["position","orientation"]}}"#
    )
}

/// The JSON schema (`jsonschema` encoding) of each schema name the log uses.
#[must_use]
pub fn json_schema(name: &str) -> Option<String> {
    let pose = pose_schema();
    Some(match name {
        "foxglove.PoseInFrame" => format!(
            r#"{{"title":"foxglove.PoseInFrame","type":"object","properties":{{"timestamp":{TIME},"frame_id":{{"type":"string"}},"pose":{pose}}},"required":["timestamp","frame_id","pose"]}}"#
        ),
        "foxglove.CameraCalibration" => format!(
            r#"{{"title":"foxglove.CameraCalibration","type":"object","properties":{{"timestamp":{TIME},"frame_id":{{"type":"string"}},"width":{{"type":"integer"}},"height":{{"type":"integer"}},"distortion_model":{{"type":"string"}},"D":{{"type":"array","items":{{"type":"number"}}}},"K":{{"type":"array","items":{{"type":"number"}},"minItems":9,"maxItems":9}},"R":{{"type":"array","items":{{"type":"number"}},"minItems":9,"maxItems":9}},"P":{{"type":"array","items":{{"type":"number"}},"minItems":12,"maxItems":12}}}},"required":["timestamp","frame_id","width","height","distortion_model","D","K","R","P"]}}"#
        ),
        "pbvs.LedObservation" => format!(
            r#"{{"title":"pbvs.LedObservation","description":"LED centroids in one image, pixels, undistorted; log_time = exposure time","type":"object","properties":{{"timestamp":{TIME},"frame_id":{{"type":"string"}},"points":{{"type":"array","items":{{"type":"object","properties":{{"id":{{"type":["integer","null"],"minimum":0}},"u":{{"type":"number"}},"v":{{"type":"number"}}}},"required":["u","v"]}}}}}},"required":["timestamp","frame_id","points"]}}"#
        ),
        "pbvs.LedTarget" => format!(
            r#"{{"title":"pbvs.LedTarget","description":"LED positions in the object frame, metres; id = index","type":"object","properties":{{"frame_id":{{"type":"string"}},"points":{{"type":"array","items":{VEC3}}}}},"required":["frame_id","points"]}}"#
        ),
        "pbvs.Twist" => format!(
            r#"{{"title":"pbvs.Twist","description":"commanded camera twist, camera frame, m/s and rad/s","type":"object","properties":{{"timestamp":{TIME},"frame_id":{{"type":"string"}},"linear":{VEC3},"angular":{VEC3}}},"required":["timestamp","frame_id","linear","angular"]}}"#
        ),
        "pbvs.State" => format!(
            r#"{{"title":"pbvs.State","description":"X = (x, y) of cd_from_c: x in metres, y = vee((R^T - R)/2)","type":"object","properties":{{"timestamp":{TIME},"x":{VEC3},"y":{VEC3}}},"required":["timestamp","x","y"]}}"#
        ),
        "pbvs.PoseEstimate" => format!(
            r#"{{"title":"pbvs.PoseEstimate","type":"object","properties":{{"timestamp":{TIME},"estimator":{{"type":"string"}},"c_from_o":{{"oneOf":[{pose},{{"type":"null"}}]}},"covariance":{{"type":["array","null"],"items":{{"type":"number"}}}},"reprojection_rms_px":{{"type":["number","null"]}},"iterations":{{"type":["integer","null"]}},"error":{{"type":["string","null"]}}}},"required":["timestamp","estimator"]}}"#
        ),
        "foxglove.FrameTransform" => format!(
            r#"{{"title":"foxglove.FrameTransform","type":"object","properties":{{"timestamp":{TIME},"parent_frame_id":{{"type":"string"}},"child_frame_id":{{"type":"string"}},"translation":{VEC3},"rotation":{{"type":"object","properties":{{"x":{{"type":"number"}},"y":{{"type":"number"}},"z":{{"type":"number"}},"w":{{"type":"number"}}}},"required":["x","y","z","w"]}}}},"required":["timestamp","parent_frame_id","child_frame_id","translation","rotation"]}}"#
        ),
        "foxglove.CompressedImage" => format!(
            r#"{{"title":"foxglove.CompressedImage","description":"a compressed camera image; log_time = exposure time","type":"object","properties":{{"timestamp":{TIME},"frame_id":{{"type":"string"}},"data":{{"type":"string","contentEncoding":"base64"}},"format":{{"type":"string"}}}},"required":["timestamp","frame_id","data","format"]}}"#
        ),
        "foxglove.RawImage" => format!(
            r#"{{"title":"foxglove.RawImage","description":"an uncompressed camera image; log_time = exposure time","type":"object","properties":{{"timestamp":{TIME},"frame_id":{{"type":"string"}},"width":{{"type":"integer","minimum":0}},"height":{{"type":"integer","minimum":0}},"encoding":{{"type":"string"}},"step":{{"type":"integer","minimum":0}},"data":{{"type":"string","contentEncoding":"base64"}}}},"required":["timestamp","frame_id","width","height","encoding","step","data"]}}"#
        ),
        "foxglove.ImageAnnotations" => {
            let p2 = r#"{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"}},"required":["x","y"]}"#;
            let color = r#"{"type":"object","properties":{"r":{"type":"number"},"g":{"type":"number"},"b":{"type":"number"},"a":{"type":"number"}},"required":["r","g","b","a"]}"#;
            format!(
                r#"{{"title":"foxglove.ImageAnnotations","type":"object","properties":{{"circles":{{"type":"array","items":{{"type":"object","properties":{{"timestamp":{TIME},"position":{p2},"diameter":{{"type":"number"}},"thickness":{{"type":"number"}},"fill_color":{color},"outline_color":{color}}}}}}},"points":{{"type":"array","items":{{"type":"object","properties":{{"timestamp":{TIME},"type":{{"type":"integer"}},"points":{{"type":"array","items":{p2}}},"outline_color":{color},"outline_colors":{{"type":"array","items":{color}}},"fill_color":{color},"thickness":{{"type":"number"}}}}}}}},"texts":{{"type":"array","items":{{"type":"object","properties":{{"timestamp":{TIME},"position":{p2},"text":{{"type":"string"}},"font_size":{{"type":"number"}},"text_color":{color},"background_color":{color}}}}}}}}},"required":["circles","points","texts"]}}"#
            )
        }
        _ => return None,
    })
}
