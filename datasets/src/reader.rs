//! The tolerant linear reader.
//!
//! It never reads the summary section (whose lengths the mcap crate trusts: a 919-byte file can
//! make it reserve 3.4 GB). Instead it walks the top-level records
//! itself, checking every declared length against the bytes that remain and every chunk's
//! uncompressed size against [`MAX_CHUNK_EXPANSION`] × its compressed size, then hands the checked
//! prefix to mcap's linear reader with `IgnoreEndMagic`.

use std::collections::{BTreeMap, HashMap};

use pbvs_core::{
    LedPoint, LedTarget, Observation, PinholeIntrinsics, Pose, Timestamp, Twist, nalgebra::Point2,
};

use crate::{DatasetError, convert, schema, topics};

/// The largest accepted ratio of a chunk's uncompressed to compressed size (plus 1 MiB).
pub const MAX_CHUNK_EXPANSION: u64 = 64;

/// One topic of a log.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TopicInfo {
    /// Schema name.
    pub schema: String,
    /// Message encoding.
    pub message_encoding: String,
    /// Messages read.
    pub count: usize,
}

/// Where a truncated log ended.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Truncation {
    /// Byte offset of the first incomplete record.
    pub offset: u64,
    /// Why reading stopped there.
    pub reason: String,
}

/// Everything read from a log.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Episode {
    /// Metadata records by name.
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// Every topic seen, with its message count (unknown topics included, not decoded).
    pub topics: BTreeMap<String, TopicInfo>,
    /// The camera calibration, if logged.
    pub intrinsics: Option<PinholeIntrinsics>,
    /// The LED target model, if logged.
    pub target: Option<LedTarget>,
    /// Every image's LED points, in log order, with ground truth attached when logged.
    pub observations: Vec<Observation>,
    /// Commanded twists.
    pub twists: Vec<(Timestamp, Twist)>,
    /// Logged estimates.
    pub estimates: Vec<schema::PoseEstimate>,
    /// Set when the file ended early: every complete message before is here.
    pub truncated: Option<Truncation>,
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
}

const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";
const OP_FOOTER: u8 = 0x02;
const OP_CHUNK: u8 = 0x06;

/// Walks the top-level records; returns the length of the checked prefix and, if the file ends
/// early, where.
fn check_framing(bytes: &[u8]) -> Result<(usize, Option<Truncation>), DatasetError> {
    if bytes.len() < MAGIC.len() || &bytes[..MAGIC.len()] != MAGIC {
        return Err(mcap::McapError::BadMagic.into());
    }
    let mut offset = MAGIC.len();
    loop {
        let remaining = bytes.len() - offset;
        if remaining == 0 {
            return Ok((
                offset,
                Some(Truncation { offset: offset as u64, reason: "file ends without a footer".into() }),
            ));
        }
        if remaining < 9 {
            return Ok((
                offset,
                Some(Truncation { offset: offset as u64, reason: "file ends inside a record header".into() }),
            ));
        }
        let opcode = bytes[offset];
        let length = u64::from_le_bytes(bytes[offset + 1..offset + 9].try_into().expect("8 bytes"));
        if length > (remaining - 9) as u64 {
            return Ok((
                offset,
                Some(Truncation {
                    offset: offset as u64,
                    reason: format!(
                        "record (opcode {opcode:#04x}) claims {length} bytes, {} remain",
                        remaining - 9
                    ),
                }),
            ));
        }
        let body = &bytes[offset + 9..offset + 9 + length as usize];
        if opcode == OP_CHUNK && body.len() >= 24 {
            let uncompressed = u64::from_le_bytes(body[16..24].try_into().expect("8 bytes"));
            let limit = (body.len() as u64).saturating_mul(MAX_CHUNK_EXPANSION).saturating_add(1 << 20);
            if uncompressed > limit {
                return Err(DatasetError::TooLarge { offset: offset as u64, claimed: uncompressed, limit });
            }
            check_chunk_records(body)?;
        }
        offset += 9 + length as usize;
        if opcode == OP_FOOTER {
            return Ok((offset, None));
        }
    }
}

/// A chunk's header fits it, and, for an uncompressed chunk, so does every record inside (mcap's
/// linear reader subtracts an inner record's length from the chunk's remaining bytes unchecked:
/// an overflow panic in debug builds, found by `cargo fuzz`).
fn check_chunk_records(body: &[u8]) -> Result<(), DatasetError> {
    let corrupt = |claimed: u64, available: usize| DatasetError::CorruptRecord {
        opcode: OP_CHUNK,
        claimed,
        available: available as u64,
    };
    let u32_at = |at: usize| body.get(at..at + 4).map(|b| u32::from_le_bytes(b.try_into().expect("4 bytes")));
    let u64_at = |at: usize| body.get(at..at + 8).map(|b| u64::from_le_bytes(b.try_into().expect("8 bytes")));
    // start, end, uncompressed size (8 each), crc (4), then the compression name
    let name_len = u64::from(u32_at(28).ok_or_else(|| corrupt(32, body.len()))?);
    let after_name = 32u64.saturating_add(name_len);
    if after_name.saturating_add(8) > body.len() as u64 {
        return Err(corrupt(after_name.saturating_add(8), body.len()));
    }
    let after_name = after_name as usize;
    let compression_is_none = name_len == 0;
    let records_len = u64_at(after_name).expect("checked above");
    let records = &body[after_name + 8..];
    if records_len > records.len() as u64 {
        return Err(corrupt(records_len, records.len()));
    }
    if compression_is_none {
        let mut rest = &records[..records_len as usize];
        while !rest.is_empty() {
            if rest.len() < 9 {
                return Err(corrupt(9, rest.len()));
            }
            let len = u64::from_le_bytes(rest[1..9].try_into().expect("8 bytes"));
            if len > (rest.len() - 9) as u64 {
                return Err(corrupt(len, rest.len() - 9));
            }
            rest = &rest[9 + len as usize..];
        }
    }
    Ok(())
}

struct ChannelInfo {
    topic: String,
    schema: String,
    encoding: String,
}

/// `pbvs.LedObservation` decoded straight into core points: the checks of
/// [`schema::LedObservation`] (the same fields, required and typed alike) without its
/// intermediate vector and its `frame_id` string. Replay is dominated by this message.
#[derive(serde::Deserialize)]
struct LedObservationIn<'a> {
    #[allow(dead_code)]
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
                    points.push(LedPoint { id: p.id, uv: Point2::new(p.u, p.v) });
                }
                Ok(PointsIn(points))
            }
        }
        d.deserialize_seq(Visitor)
    }
}

fn decode<'a, T: serde::Deserialize<'a>>(
    topic: &str,
    index: usize,
    data: &'a [u8],
) -> Result<T, DatasetError> {
    serde_json::from_slice(data).map_err(|e| DatasetError::Schema {
        topic: topic.to_owned(),
        index,
        message: e.to_string(),
    })
}

/// Checks the length prefixes inside a Schema, Channel, Message or Metadata record against the
/// record's size; `Err((claimed, available))` for the first that does not fit.
fn inner_lengths_fit(opcode: u8, data: &[u8]) -> Result<(), (u64, u64)> {
    use mcap::records::op;
    struct Walk<'a>(&'a [u8]);
    impl Walk<'_> {
        fn skip(&mut self, n: u64) -> Result<(), (u64, u64)> {
            let available = self.0.len() as u64;
            if n > available {
                return Err((n, available));
            }
            self.0 = &self.0[n as usize..];
            Ok(())
        }
        fn len_prefixed(&mut self) -> Result<(), (u64, u64)> {
            let available = self.0.len() as u64;
            let Some(prefix) = self.0.get(..4) else { return Err((4, available)) };
            let n = u64::from(u32::from_le_bytes(prefix.try_into().expect("4 bytes")));
            self.skip(4)?;
            self.skip(n)
        }
        /// `Map<String, String>`: a byte length, then key/value strings within it.
        fn string_map(&mut self) -> Result<(), (u64, u64)> {
            let available = self.0.len() as u64;
            let Some(prefix) = self.0.get(..4) else { return Err((4, available)) };
            let n = u64::from(u32::from_le_bytes(prefix.try_into().expect("4 bytes")));
            self.skip(4)?;
            let Some(body) = self.0.get(..n as usize).filter(|_| n <= self.0.len() as u64) else {
                return Err((n, self.0.len() as u64));
            };
            let mut inner = Walk(body);
            while !inner.0.is_empty() {
                inner.len_prefixed()?;
                inner.len_prefixed()?;
            }
            self.skip(n)
        }
    }
    let mut w = Walk(data);
    match opcode {
        op::SCHEMA => {
            w.skip(2)?;
            w.len_prefixed()?;
            w.len_prefixed()?;
            w.len_prefixed()
        }
        op::CHANNEL => {
            w.skip(4)?;
            w.len_prefixed()?;
            w.len_prefixed()?;
            w.string_map()
        }
        op::MESSAGE => w.skip(2 + 4 + 8 + 8),
        op::METADATA => {
            w.len_prefixed()?;
            w.string_map()
        }
        _ => Ok(()),
    }
}

/// Reads a whole log held in memory.
///
/// # Errors
/// * [`DatasetError::Mcap`] for a file that is not MCAP, or a corrupt record before any truncation;
/// * [`DatasetError::TooLarge`] for a chunk claiming an absurd uncompressed size;
/// * [`DatasetError::Schema`] for a message that breaks its schema (topic and index named), or a
///   known topic logged with the wrong schema or encoding;
/// * [`DatasetError::MissingTopic`] when a complete log has no `/camera/leds` channel.
pub fn read_episode(bytes: &[u8]) -> Result<Episode, DatasetError> {
    let (checked, truncated) = check_framing(bytes)?;
    let mut episode = Episode::default();
    let mut schemas: HashMap<u16, String> = HashMap::new();
    let mut channels: HashMap<u16, ChannelInfo> = HashMap::new();
    let mut truth: HashMap<u64, Pose> = HashMap::new();
    // Every record, inside chunks too, is bounded: a corrupt length inside a chunk would
    // otherwise make the decompressor reserve whatever it claims.
    let limit =
        (checked as u64).saturating_mul(MAX_CHUNK_EXPANSION).saturating_add(1 << 20).min(1 << 30) as usize;
    let mut reader = mcap::sans_io::LinearReader::new_with_options(
        mcap::sans_io::LinearReaderOptions::default()
            .with_skip_end_magic(true)
            .with_validate_chunk_crcs(true)
            .with_record_length_limit(limit),
    );
    let mut handle = |record: mcap::records::Record<'_>, episode: &mut Episode| -> Result<(), DatasetError> {
        use mcap::records::Record;
        match record {
            Record::Schema { header, .. } => {
                schemas.insert(header.id, header.name);
            }
            Record::Channel(c) => {
                let schema = schemas.get(&c.schema_id).cloned().unwrap_or_default();
                if let Some((_, expected)) = topics::ALL.iter().find(|(t, _)| *t == c.topic)
                    && (schema != *expected || c.message_encoding != "json")
                {
                    return Err(DatasetError::Schema {
                        topic: c.topic.clone(),
                        index: 0,
                        message: format!(
                            "expected schema {expected} with json encoding, got {schema:?} / {:?}",
                            c.message_encoding
                        ),
                    });
                }
                episode.topics.entry(c.topic.clone()).or_insert(TopicInfo {
                    schema: schema.clone(),
                    message_encoding: c.message_encoding.clone(),
                    count: 0,
                });
                channels.insert(c.id, ChannelInfo { topic: c.topic, schema, encoding: c.message_encoding });
            }
            Record::Message { header, data } => {
                let Some(channel) = channels.get(&header.channel_id) else {
                    return Err(DatasetError::Schema {
                        topic: format!("<channel {}>", header.channel_id),
                        index: 0,
                        message: "message on a channel never declared".into(),
                    });
                };
                let info = episode.topics.get_mut(&channel.topic).expect("declared");
                let index = info.count;
                info.count += 1;
                let _ = (&channel.schema, &channel.encoding);
                let topic = channel.topic.as_str();
                match topic {
                    topics::LEDS => {
                        let points = match crate::fast_json::led_points(&data) {
                            Some(points) => points,
                            None => decode::<LedObservationIn<'_>>(topic, index, &data)?.points.0,
                        };
                        episode.observations.push(Observation {
                            stamp: Timestamp(header.log_time),
                            points,
                            ground_truth_c_from_o: None,
                        });
                    }
                    topics::TRUTH => {
                        let m: schema::PoseInFrame = decode(topic, index, &data)?;
                        let pose = convert::from_pose(&m.pose).ok_or_else(|| DatasetError::Schema {
                            topic: topic.to_owned(),
                            index,
                            message: "pose is not finite or its quaternion is zero".into(),
                        })?;
                        truth.insert(header.log_time, pose);
                    }
                    topics::CALIBRATION => {
                        let m: schema::CameraCalibration = decode(topic, index, &data)?;
                        episode.intrinsics =
                            Some(convert::from_calibration(&m).ok_or_else(|| DatasetError::Schema {
                                topic: topic.to_owned(),
                                index,
                                message: "K must have positive focal lengths and the image a size".into(),
                            })?);
                    }
                    topics::TARGET => {
                        let m: schema::LedTarget = decode(topic, index, &data)?;
                        episode.target = Some(convert::from_target(&m));
                    }
                    topics::TWIST => {
                        let m: schema::Twist = decode(topic, index, &data)?;
                        episode.twists.push((
                            Timestamp(header.log_time),
                            Twist::new(convert::from_vec3(&m.linear), convert::from_vec3(&m.angular)),
                        ));
                    }
                    topics::ESTIMATE => episode.estimates.push(decode(topic, index, &data)?),
                    // checked against their schemas, kept only as counts
                    topics::ANNOTATIONS | topics::TF => {} // for viewers: counted, not decoded
                    topics::ESTIMATE_POSE => {
                        let _: schema::PoseInFrame = decode(topic, index, &data)?;
                    }
                    topics::STATE_TRUE | topics::STATE_ESTIMATED => {
                        let _: schema::State = decode(topic, index, &data)?;
                    }
                    _ => {} // unknown topic: counted, not decoded
                }
            }
            Record::Metadata(m) => {
                episode.metadata.insert(m.name, m.metadata);
            }
            _ => {}
        }
        Ok(())
    };
    let mut input = &bytes[..checked];
    loop {
        let need = match reader.next_event() {
            None => break,
            Some(Ok(mcap::sans_io::LinearReadEvent::ReadRequest(need))) => need,
            Some(Ok(mcap::sans_io::LinearReadEvent::Record { data, opcode })) => {
                use mcap::records::op;
                // Only the records the reader uses are parsed, and only once every length prefix
                // inside them fits the record: mcap reserves a string's declared length before
                // reading it (a fuzzed 1.4 kB file made it ask for 4 GB).
                if matches!(opcode, op::SCHEMA | op::CHANNEL | op::MESSAGE | op::METADATA) {
                    if let Err((claimed, available)) = inner_lengths_fit(opcode, data) {
                        return Err(DatasetError::CorruptRecord { opcode, claimed, available });
                    }
                    handle(mcap::parse_record(opcode, data)?, &mut episode)?;
                }
                continue;
            }
            // The checked prefix of a truncated file ends at a record boundary, without a footer:
            // the reader's complaint about that end is the truncation already noted.
            Some(Err(_)) if truncated.is_some() => break,
            Some(Err(e)) => return Err(e.into()),
        };
        let len = need.min(input.len());
        reader.insert(len).copy_from_slice(&input[..len]);
        reader.notify_read(len);
        input = &input[len..];
    }
    // A complete log without LED observations is an error; a truncated one may have been cut
    // before its first, and is returned (empty) with its truncation.
    if truncated.is_none() && !episode.topics.contains_key(topics::LEDS) {
        return Err(DatasetError::MissingTopic { topic: topics::LEDS });
    }
    for obs in &mut episode.observations {
        obs.ground_truth_c_from_o = truth.get(&obs.stamp.0).copied();
    }
    episode.truncated = truncated;
    Ok(episode)
}
