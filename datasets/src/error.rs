//! Errors of reading and writing logs.
//!
//! A variant that wraps another error says it in its message and has no `source()`, so a chain
//! printed in full (`anyhow`'s `{:#}`) names each cause once.

/// Why a log could not be written or read.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DatasetError {
    /// The MCAP layer failed (bad magic, a corrupt record, an I/O error while writing).
    #[error("mcap: {}", chain(.0))]
    Mcap(mcap::McapError),
    /// A message does not match its schema.
    #[error("topic {topic}, message {index}: {message}")]
    Schema {
        /// Topic of the message.
        topic: String,
        /// Its index among that topic's messages (0-based).
        index: usize,
        /// What is wrong.
        message: String,
    },
    /// A topic the reader needs is absent.
    #[error(
        "no LED points: no topic {topic} and no other pbvs.LedObservation, pbvs_msgs/msg/LedObservation \
         or vision_msgs/msg/Detection2DArray topic (map one with --leds-topic)"
    )]
    MissingTopic {
        /// The default topic.
        topic: &'static str,
    },
    /// A topic mapped to a role (flags, `[topics]`) that cannot feed it.
    #[error("{role} topic {topic}: {message}")]
    Mapping {
        /// The role.
        role: crate::Role,
        /// The topic (or, for an ambiguous role, the candidates).
        topic: String,
        /// What is wrong.
        message: String,
    },
    /// A record or chunk claims more bytes than the file can hold.
    #[error("record at byte {offset} claims {claimed} bytes; limit {limit}")]
    TooLarge {
        /// Byte offset of the record.
        offset: u64,
        /// Its declared size.
        claimed: u64,
        /// The bound it broke.
        limit: u64,
    },
    /// A length prefix inside a record (a string, a map, a byte array) claims more bytes than
    /// the record holds. Refused before anything is allocated for it.
    #[error("a record (opcode {opcode:#04x}) holds a field claiming {claimed} bytes with {available} left")]
    CorruptRecord {
        /// The record's MCAP opcode.
        opcode: u8,
        /// The field's declared length.
        claimed: u64,
        /// Bytes left in the record.
        available: u64,
    },
    /// A tracks CSV that does not follow its format ([`crate::parse_led_tracks`]).
    #[error("line {line}: {message}")]
    Csv {
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// A timestamp beyond what the messages' `{sec: u32, nsec}` time can hold: written, it would
    /// wrap around silently.
    #[error("timestamp {stamp_ns} ns is beyond the log format's last time ({max_ns} ns: u32 seconds)")]
    StampOutOfRange {
        /// The stamp (ns).
        stamp_ns: u64,
        /// The largest stamp the format holds (ns).
        max_ns: u64,
    },
    /// Serialising a message failed.
    #[error("json: {0}")]
    Json(serde_json::Error),
    /// An I/O error.
    #[error("io: {0}")]
    Io(std::io::Error),
}

/// An error and its causes, `a: b: c` (mcap's errors keep their cause out of their message).
fn chain(e: &dyn std::error::Error) -> String {
    let mut out = e.to_string();
    let mut source = e.source();
    while let Some(s) = source {
        out += &format!(": {s}");
        source = s.source();
    }
    out
}

impl DatasetError {
    /// A stable `snake_case` name of the variant.
    #[must_use]
    pub fn kind(&self) -> &'static str {
        match self {
            Self::Mcap(_) => "mcap",
            Self::Schema { .. } => "schema",
            Self::MissingTopic { .. } => "missing_topic",
            Self::Mapping { .. } => "mapping",
            Self::TooLarge { .. } => "too_large",
            Self::CorruptRecord { .. } => "corrupt_record",
            Self::Csv { .. } => "csv",
            Self::StampOutOfRange { .. } => "stamp_out_of_range",
            Self::Json(_) => "json",
            Self::Io(_) => "io",
        }
    }
}

impl From<mcap::McapError> for DatasetError {
    fn from(e: mcap::McapError) -> Self {
        Self::Mcap(e)
    }
}

impl From<serde_json::Error> for DatasetError {
    fn from(e: serde_json::Error) -> Self {
        Self::Json(e)
    }
}

impl From<std::io::Error> for DatasetError {
    fn from(e: std::io::Error) -> Self {
        Self::Io(e)
    }
}
