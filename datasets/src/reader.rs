//! The tolerant linear reader.
//!
//! It never reads the summary section (whose lengths the mcap crate trusts: a 919-byte file can
//! make it reserve 3.4 GB). Instead it walks the top-level records
//! itself, checking every declared length against the bytes that remain and every chunk's
//! uncompressed size against what its compression can physically produce from its compressed
//! size ([`max_chunk_expansion`]) and [`MAX_CHUNK_BYTES`], then hands the checked prefix to
//! mcap's linear reader with `IgnoreEndMagic`.

use std::collections::{BTreeMap, HashMap};

use crate::assemble::{Channel, Event, assemble};
use crate::episode::{Episode, TopicInfo, TopicMap, Truncation};
use crate::ingest::{JsonKind, Kind, decode_json};
use crate::item::Item;
use crate::ros2::types::{Ros2Channel, Ros2Kind};
use crate::{DatasetError, topics};

/// zstd's largest expansion: an RLE block of a 3-byte header and one byte stands for up to
/// 128 KiB (the format's largest block), 4 bytes for 131,072: 32,768:1. A dark camera's frames
/// really compress that far.
pub const MAX_ZSTD_EXPANSION: u64 = 32_768;

/// lz4's largest expansion: a match's length grows by 255 for every further length byte, so no
/// lz4 stream expands beyond 255:1 (256 with its tokens' slack).
pub const MAX_LZ4_EXPANSION: u64 = 256;

/// The largest uncompressed chunk the reader accepts (1 GiB), whatever its compression: the
/// reader holds one decompressed chunk in memory at a time.
pub const MAX_CHUNK_BYTES: u64 = 1 << 30;

/// The largest ratio of uncompressed to compressed size a chunk with this MCAP `compression`
/// can have (`None`: a compression the reader does not know; it is refused by the decoder).
/// Uncompressed chunks hold exactly their records.
#[must_use]
pub fn max_chunk_expansion(compression: &str) -> Option<u64> {
    match compression {
        "" => Some(1),
        "zstd" => Some(MAX_ZSTD_EXPANSION),
        "lz4" => Some(MAX_LZ4_EXPANSION),
        _ => None,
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
            let (compression, compressed) = check_chunk_records(body)?;
            // An unknown compression is the decoder's to refuse; bound it as zstd meanwhile.
            let ratio = max_chunk_expansion(compression).unwrap_or(MAX_ZSTD_EXPANSION);
            let limit = compressed.saturating_mul(ratio).saturating_add(1 << 10).min(MAX_CHUNK_BYTES);
            if uncompressed > limit {
                return Err(DatasetError::TooLarge { offset: offset as u64, claimed: uncompressed, limit });
            }
        }
        offset += 9 + length as usize;
        if opcode == OP_FOOTER {
            return Ok((offset, None));
        }
    }
}

/// A chunk's header fits it, and, for an uncompressed chunk, so does every record inside (mcap's
/// linear reader subtracts an inner record's length from the chunk's remaining bytes unchecked:
/// an overflow panic in debug builds, found by `cargo fuzz`). Returns the chunk's compression
/// and the length of its (compressed) records.
fn check_chunk_records(body: &[u8]) -> Result<(&str, u64), DatasetError> {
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
    // A name that is not UTF-8 is no compression the decoder knows.
    let compression = std::str::from_utf8(&body[32..after_name]).unwrap_or("?");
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
    Ok((compression, records_len))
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

/// Collects every record of a log: schemas, channels, decoded messages, metadata.
#[derive(Default)]
struct Collector {
    schemas: HashMap<u16, (String, String, Vec<u8>)>,
    /// Channel id → index in `channels`.
    ids: HashMap<u16, usize>,
    channels: Vec<Channel>,
    metadata: BTreeMap<String, BTreeMap<String, String>>,
}

/// A channel's kind from its encodings and schema name, or a note saying why it is not read.
fn kind_of(
    encoding: &str,
    schema_encoding: &str,
    schema: &str,
    text: &[u8],
) -> Result<(Kind, Option<Ros2Channel>), String> {
    match encoding {
        "json" => JsonKind::of(schema)
            .map(|k| (Kind::Json(k), None))
            .ok_or_else(|| format!("JSON schema {schema:?} is not one pbvs reads")),
        "cdr" => {
            let Some(kind) = Ros2Kind::of(schema) else {
                return Err(format!("type {schema} is not one pbvs reads"));
            };
            if schema_encoding != "ros2msg" {
                return Err(format!(
                    "its schema encoding is {schema_encoding:?}; pbvs reads ros2msg (rosbag2's default)"
                ));
            }
            let text = std::str::from_utf8(text).map_err(|_| "its ros2msg schema is not UTF-8".to_owned())?;
            let ch = Ros2Channel::new(kind, schema, text)?;
            Ok((Kind::Ros2(kind), Some(ch)))
        }
        other => Err(format!("message encoding {other:?} is not read (pbvs reads json and cdr)")),
    }
}

impl Collector {
    fn record(&mut self, record: mcap::records::Record<'_>) -> Result<(), DatasetError> {
        use mcap::records::Record;
        match record {
            Record::Schema { header, data } => {
                self.schemas.insert(header.id, (header.name, header.encoding, data.into_owned()));
            }
            Record::Channel(c) => {
                let (schema, schema_encoding, text) =
                    self.schemas.get(&c.schema_id).cloned().unwrap_or_default();
                let pbvs_topic = topics::ALL.iter().find(|(t, _)| *t == c.topic).map(|(_, s)| *s);
                if let Some(expected) = pbvs_topic
                    && c.message_encoding != "cdr"
                    && (schema != expected || c.message_encoding != "json")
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
                if let Some(&i) = self.channels.iter().position(|ch| ch.topic == c.topic).as_ref() {
                    let known = &self.channels[i].info;
                    if known.schema != schema || known.message_encoding != c.message_encoding {
                        return Err(DatasetError::Schema {
                            topic: c.topic.clone(),
                            index: 0,
                            message: format!(
                                "declared twice, as {} ({}) and as {schema} ({})",
                                known.schema, known.message_encoding, c.message_encoding
                            ),
                        });
                    }
                    self.ids.insert(c.id, i);
                    return Ok(());
                }
                let (kind, ros2, note, problem) =
                    match kind_of(&c.message_encoding, &schema_encoding, &schema, &text) {
                        Ok((k, r)) => (Some(k), r, None, None),
                        // A known ROS type whose schema cannot be used: a problem if the topic is used.
                        Err(e) if Ros2Kind::of(&schema).is_some() && c.message_encoding == "cdr" => (
                            Some(Kind::Ros2(Ros2Kind::of(&schema).expect("checked"))),
                            None,
                            None,
                            Some((0, e)),
                        ),
                        Err(e) => (None, None, Some(e), None),
                    };
                self.ids.insert(c.id, self.channels.len());
                self.channels.push(Channel {
                    strict: pbvs_topic.is_some() && c.message_encoding == "json",
                    topic: c.topic,
                    info: TopicInfo {
                        schema,
                        message_encoding: c.message_encoding,
                        count: 0,
                        role: None,
                        note,
                    },
                    kind,
                    ros2,
                    problem,
                    skipped: 0,
                    first_skipped: None,
                    events: Vec::new(),
                    frame_id: None,
                });
            }
            Record::Message { header, data } => {
                let Some(&i) = self.ids.get(&header.channel_id) else {
                    return Err(DatasetError::Schema {
                        topic: format!("<channel {}>", header.channel_id),
                        index: 0,
                        message: "message on a channel never declared".into(),
                    });
                };
                let ch = &mut self.channels[i];
                let index = ch.info.count;
                ch.info.count += 1;
                if ch.problem.is_some() {
                    return Ok(());
                }
                let decoded = match (ch.kind, ch.ros2.as_mut()) {
                    (None, _) => return Ok(()),
                    (Some(Kind::Json(k)), _) => {
                        if k == JsonKind::Leds && ch.frame_id.is_none() {
                            ch.frame_id = json_frame_id(&data);
                        }
                        decode_json(k, &data)
                    }
                    (Some(Kind::Ros2(_)), Some(r)) => {
                        let want = ch.frame_id.is_none();
                        r.decode(&data, want).map(|(stamp, frame, item)| {
                            if want {
                                ch.frame_id = frame;
                            }
                            (stamp, item)
                        })
                    }
                    (Some(Kind::Ros2(_)), None) => return Ok(()),
                };
                match decoded {
                    Ok((_, Item::Checked)) => {}
                    Ok((stamp, item)) => ch.events.push(Event { log_time: header.log_time, stamp, item }),
                    Err(message) => {
                        // Skipped and counted; the messages after it are decoded.
                        ch.skipped += 1;
                        ch.first_skipped.get_or_insert((index, message));
                    }
                }
            }
            Record::Metadata(m) => {
                self.metadata.insert(m.name, m.metadata);
            }
            _ => {}
        }
        Ok(())
    }
}

/// The `frame_id` of a pbvs JSON message (the first LED message's names the camera frame).
fn json_frame_id(data: &[u8]) -> Option<String> {
    #[derive(serde::Deserialize)]
    struct Frame {
        frame_id: String,
    }
    serde_json::from_slice::<Frame>(data).ok().map(|f| f.frame_id)
}

/// Reads a whole log held in memory, with the default topic map.
///
/// # Errors
/// See [`read_episode_with`].
pub fn read_episode(bytes: &[u8]) -> Result<Episode, DatasetError> {
    read_episode_with(bytes, &TopicMap::default())
}

/// Reads a whole log held in memory: a pbvs log (JSON) or a ROS 2 bag (CDR, `ros2msg`
/// schemas), topics mapped to roles by `map` and the defaults of `docs/log-format.md`.
///
/// # Errors
/// * [`DatasetError::Mcap`] for a file that is not MCAP, or a corrupt record before any truncation;
/// * [`DatasetError::TooLarge`] for a chunk claiming an absurd uncompressed size;
/// * [`DatasetError::Schema`] for a message that breaks its schema on a topic pbvs uses (topic
///   and 0-based index named), or a pbvs topic logged with the wrong schema or encoding;
/// * [`DatasetError::Mapping`] for a mapped topic that is absent or cannot feed its role;
/// * [`DatasetError::MissingTopic`] when a complete log has no LED points.
pub fn read_episode_with(bytes: &[u8], map: &TopicMap) -> Result<Episode, DatasetError> {
    let (checked, truncated) = check_framing(bytes)?;
    let mut collector = Collector::default();
    // Every record, inside chunks too, is bounded: a corrupt length inside a chunk would
    // otherwise make the decompressor reserve whatever it claims.
    let limit =
        (checked as u64).saturating_mul(MAX_ZSTD_EXPANSION).saturating_add(1 << 20).min(MAX_CHUNK_BYTES)
            as usize;
    let mut reader = mcap::sans_io::LinearReader::new_with_options(
        mcap::sans_io::LinearReaderOptions::default()
            .with_skip_end_magic(true)
            .with_validate_chunk_crcs(true)
            .with_record_length_limit(limit),
    );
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
                    collector.record(mcap::parse_record(opcode, data)?)?;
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
    let episode = Episode { metadata: collector.metadata, truncated, ..Episode::default() };
    assemble(collector.channels, map, episode)
}
