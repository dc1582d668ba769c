//! Errors of reading and writing logs.

/// Why a log could not be written or read.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DatasetError {
    /// The MCAP layer failed (bad magic, a corrupt record, an I/O error while writing).
    #[error("mcap: {0}")]
    Mcap(#[from] mcap::McapError),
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
    #[error("required topic {topic} is missing")]
    MissingTopic {
        /// The topic.
        topic: &'static str,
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
    /// Serialising a message failed.
    #[error("json: {0}")]
    Json(#[from] serde_json::Error),
    /// An I/O error.
    #[error("io: {0}")]
    Io(#[from] std::io::Error),
}
