//! The wire format: one UDP datagram per message, a 20-byte header and a ROS 2 CDR payload.
//!
//! ```text
//! offset  size  field
//! 0       4     magic "PBVS"
//! 4       1     version (1)
//! 5       1     kind: 1 = LED observation, 2 = twist command
//! 6       2     reserved, 0
//! 8       4     sequence number (u32 LE, per sender, wraps)
//! 12      8     sent: the sender's clock when it sent the datagram (u64 LE, ns)
//! 20      …     the message: CDR with its 4-byte encapsulation header, exactly as a ROS 2 bag
//!               (and rmw over DDS) carries it
//! ```
//!
//! * kind 1, camera → servo: `pbvs_msgs/msg/LedObservation` (`std_msgs/Header header`,
//!   `LedPoint[] points` with `int32 id` (−1: unlabeled), `float64 u`, `float64 v`); `header.stamp`
//!   is the exposure instant (mid-exposure) on the camera's clock, points undistorted pixels.
//! * kind 2, servo → robot: `geometry_msgs/msg/TwistStamped`, the camera twist in the camera
//!   frame (`header.frame_id = "camera"`), `header.stamp` the command instant on the servo's
//!   clock. The robot holds it until the next one, and stops by itself without one.
//!
//! A bridge to ROS 2 strips the header and publishes the payload as it is.

use pbvs_core::{LedPoint, Observation, Timestamp, Twist, nalgebra::Point2, nalgebra::Vector3};
use pbvs_datasets::ros2::{CdrReader, encode};

/// The header's length (bytes).
pub const HEADER_LEN: usize = 20;
/// The largest datagram pbvs sends or accepts (bytes): UDP's largest payload over IPv4.
pub const MAX_DATAGRAM: usize = 65_507;

/// The most LEDs one observation datagram carries: its header, CDR encapsulation, stamp and
/// `frame_id` "camera" take 48 bytes, each point 24 (an `int32` id, 4 bytes of padding, two
/// `float64`), so `(65,507 − 48) / 24` = 2,727. A larger observation is refused when sent.
pub const MAX_LEDS: usize = 2727;
const MAGIC: &[u8; 4] = b"PBVS";
const VERSION: u8 = 1;

/// Why a datagram was refused.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum WireError {
    /// Shorter than the header, or not starting with `PBVS`.
    #[error("not a pbvs datagram ({len} bytes)")]
    NotPbvs {
        /// Its length.
        len: usize,
    },
    /// A version this build does not speak.
    #[error("wire version {0}, this build speaks 1")]
    Version(u8),
    /// A message kind this build does not know.
    #[error("unknown message kind {0}")]
    Kind(u8),
    /// The CDR payload is malformed.
    #[error("{kind} payload: {message}")]
    Payload {
        /// The message kind's name.
        kind: &'static str,
        /// What is wrong.
        message: String,
    },
}

/// A decoded message.
#[derive(Clone, Debug, PartialEq)]
pub enum Message {
    /// LED image points, stamped at their exposure on the sender's clock.
    Leds(Observation),
    /// A camera twist command, stamped at its command instant on the sender's clock.
    Twist {
        /// Its command instant.
        stamp: Timestamp,
        /// The twist (camera frame, m/s and rad/s).
        twist: Twist,
    },
}

/// A datagram's header fields and its message.
#[derive(Clone, Debug, PartialEq)]
pub struct Datagram {
    /// The sender's sequence number.
    pub seq: u32,
    /// The sender's clock when it sent it.
    pub sent: Timestamp,
    /// The message.
    pub message: Message,
}

fn header(kind: u8, seq: u32, sent: Timestamp) -> Vec<u8> {
    let mut out = Vec::with_capacity(128);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&[VERSION, kind, 0, 0]);
    out.extend_from_slice(&seq.to_le_bytes());
    out.extend_from_slice(&sent.0.to_le_bytes());
    out
}

/// The datagram of a message.
#[must_use]
pub fn encode_datagram(d: &Datagram) -> Vec<u8> {
    match &d.message {
        Message::Leds(o) => {
            let mut out = header(1, d.seq, d.sent);
            out.extend_from_slice(&encode::led_observation(o.stamp, "camera", &o.points));
            out
        }
        Message::Twist { stamp, twist } => {
            let mut out = header(2, d.seq, d.sent);
            out.extend_from_slice(&encode::twist_stamped(*stamp, "camera", twist));
            out
        }
    }
}

fn payload_error(kind: &'static str) -> impl Fn(pbvs_datasets::ros2::CdrError) -> WireError {
    move |e| WireError::Payload { kind, message: e.to_string() }
}

fn stamp(r: &mut CdrReader<'_>, kind: &'static str) -> Result<Timestamp, WireError> {
    let sec = r.i32().map_err(payload_error(kind))?;
    let nsec = r.u32().map_err(payload_error(kind))?;
    if sec < 0 || nsec >= 1_000_000_000 {
        return Err(WireError::Payload { kind, message: format!("stamp {sec} s {nsec} ns is not a time") });
    }
    r.skip_string().map_err(payload_error(kind))?;
    Ok(Timestamp(sec as u64 * 1_000_000_000 + u64::from(nsec)))
}

fn finite(kind: &'static str, values: &[f64]) -> Result<(), WireError> {
    if values.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(WireError::Payload { kind, message: "a value is not finite".into() })
    }
}

/// Decodes a datagram.
///
/// # Errors
/// [`WireError`]: not pbvs's, another version or kind, a malformed or non-finite payload.
pub fn decode_datagram(bytes: &[u8]) -> Result<Datagram, WireError> {
    if bytes.len() < HEADER_LEN || &bytes[..4] != MAGIC {
        return Err(WireError::NotPbvs { len: bytes.len() });
    }
    if bytes[4] != VERSION {
        return Err(WireError::Version(bytes[4]));
    }
    let seq = u32::from_le_bytes(bytes[8..12].try_into().expect("4 bytes"));
    let sent = Timestamp(u64::from_le_bytes(bytes[12..20].try_into().expect("8 bytes")));
    let payload = &bytes[HEADER_LEN..];
    let message = match bytes[5] {
        1 => {
            let kind = "LedObservation";
            let mut r = CdrReader::new(payload).map_err(payload_error(kind))?;
            let stamp = stamp(&mut r, kind)?;
            // Each point takes at least 20 bytes (an i32 and two f64).
            let n = r.sequence_len(20).map_err(payload_error(kind))?;
            let mut points = Vec::with_capacity(n);
            for _ in 0..n {
                let id = r.i32().map_err(payload_error(kind))?;
                let (u, v) = (r.f64().map_err(payload_error(kind))?, r.f64().map_err(payload_error(kind))?);
                finite(kind, &[u, v])?;
                let id = match id {
                    -1 => None,
                    id => Some(u32::try_from(id).map_err(|_| WireError::Payload {
                        kind,
                        message: format!("LED id {id} (−1 is unlabeled, others ≥ 0)"),
                    })?),
                };
                points.push(LedPoint { id, uv: Point2::new(u, v) });
            }
            Message::Leds(Observation { stamp, points, ground_truth_c_from_o: None })
        }
        2 => {
            let kind = "TwistStamped";
            let mut r = CdrReader::new(payload).map_err(payload_error(kind))?;
            let stamp = stamp(&mut r, kind)?;
            let mut v = [0.0; 6];
            for x in &mut v {
                *x = r.f64().map_err(payload_error(kind))?;
            }
            finite(kind, &v)?;
            Message::Twist {
                stamp,
                twist: Twist::new(Vector3::new(v[0], v[1], v[2]), Vector3::new(v[3], v[4], v[5])),
            }
        }
        k => return Err(WireError::Kind(k)),
    };
    Ok(Datagram { seq, sent, message })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn leds() -> Datagram {
        let points = vec![
            LedPoint { id: Some(0), uv: Point2::new(384.5, 288.25) },
            LedPoint { id: None, uv: Point2::new(-3.0, 1e4) },
        ];
        Datagram {
            seq: 7,
            sent: Timestamp(1_700_000_000_123_456_789),
            message: Message::Leds(Observation {
                stamp: Timestamp(1_700_000_000_100_000_000),
                points,
                ground_truth_c_from_o: None,
            }),
        }
    }

    #[test]
    fn messages_round_trip() {
        let twist = Datagram {
            seq: u32::MAX,
            sent: Timestamp(5),
            message: Message::Twist {
                stamp: Timestamp(3_000_000_007),
                twist: Twist::new(Vector3::new(0.1, -0.2, 0.3), Vector3::new(-0.01, 0.02, 0.5)),
            },
        };
        for d in [leds(), twist] {
            assert_eq!(decode_datagram(&encode_datagram(&d)).unwrap(), d);
        }
    }

    /// The payload after the header is the ROS 2 message's CDR, byte for byte what a bag holds.
    #[test]
    fn the_payload_is_the_ros2_cdr() {
        let d = leds();
        let bytes = encode_datagram(&d);
        let Message::Leds(o) = &d.message else { unreachable!() };
        assert_eq!(&bytes[HEADER_LEN..], &encode::led_observation(o.stamp, "camera", &o.points)[..]);
        assert_eq!(&bytes[..4], b"PBVS");
    }

    #[test]
    fn bad_datagrams_are_refused_with_their_reason() {
        let good = encode_datagram(&leds());
        assert!(matches!(decode_datagram(&good[..10]), Err(WireError::NotPbvs { len: 10 })));
        let mut v = good.clone();
        v[4] = 2;
        assert_eq!(decode_datagram(&v), Err(WireError::Version(2)));
        let mut k = good.clone();
        k[5] = 9;
        assert_eq!(decode_datagram(&k), Err(WireError::Kind(9)));
        // Every truncation is an error, never a panic or a shorter message.
        for n in HEADER_LEN..good.len() {
            assert!(decode_datagram(&good[..n]).is_err(), "{n} bytes accepted");
        }
        // A NaN pixel is refused.
        let mut nan = leds();
        if let Message::Leds(o) = &mut nan.message {
            o.points[0].uv.x = f64::NAN;
        }
        assert!(matches!(decode_datagram(&encode_datagram(&nan)), Err(WireError::Payload { .. })));
    }

    /// [`MAX_LEDS`] points fit the largest datagram, one more does not.
    #[test]
    fn max_leds_is_what_fits() {
        let size = |n: usize| {
            let points = (0..n).map(|i| LedPoint { id: Some(i as u32), uv: Point2::new(1.0, 2.0) }).collect();
            let o = Observation { stamp: Timestamp(1), points, ground_truth_c_from_o: None };
            encode_datagram(&Datagram { seq: 0, sent: Timestamp(2), message: Message::Leds(o) }).len()
        };
        assert_eq!(size(1) - size(0), 24);
        assert!(size(MAX_LEDS) <= MAX_DATAGRAM && size(MAX_LEDS + 1) > MAX_DATAGRAM);
    }
}
