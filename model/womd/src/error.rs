//! The one error of the WOMD layer. Every variant names the file it came from and, where the
//! problem sits at a place in the file, the byte offset, so a bad shard can be found and cut.

use std::io;

/// A WOMD file that cannot be read or does not hold what it should.
#[derive(Debug, thiserror::Error)]
pub enum WomdError {
    /// The file could not be opened, read or written.
    #[error("{file}: {source}")]
    Io {
        /// The file.
        file: String,
        /// What the OS said.
        #[source]
        source: io::Error,
    },
    /// A record's length or data does not match its stored checksum.
    #[error(
        "{file}: bad CRC32C of the record {part} at byte {offset}: stored {stored:#010x}, computed {computed:#010x}"
    )]
    Crc {
        /// The file.
        file: String,
        /// Offset of the record's first byte.
        offset: u64,
        /// `length` or `data`.
        part: &'static str,
        /// The checksum in the file.
        stored: u32,
        /// The checksum of the bytes read.
        computed: u32,
    },
    /// The file ends inside a record.
    #[error(
        "{file}: truncated record at byte {offset}: its {part} needs {expected} bytes, the file has {available} left"
    )]
    Truncated {
        /// The file.
        file: String,
        /// Offset of the record's first byte.
        offset: u64,
        /// Which part of the record was cut: `header`, `data` or `data checksum`.
        part: &'static str,
        /// Bytes that part needs.
        expected: u64,
        /// Bytes that were left.
        available: u64,
    },
    /// A record declares a length beyond what any WOMD record needs.
    #[error("{file}: record at byte {offset} declares {length} bytes, above the limit of {limit}")]
    TooLarge {
        /// The file.
        file: String,
        /// Offset of the record's first byte.
        offset: u64,
        /// The declared length.
        length: u64,
        /// The reader's limit.
        limit: u64,
    },
    /// A record's bytes are not the protobuf message they should be.
    #[error("{file}: record at byte {offset} is not a valid {message}: {source}")]
    Decode {
        /// The file.
        file: String,
        /// Offset of the record (0 for a file that is one message).
        offset: u64,
        /// The expected message type.
        message: &'static str,
        /// What the decoder said.
        #[source]
        source: prost::DecodeError,
    },
    /// A scenario that decodes but breaks the dataset's invariants.
    #[error("scenario {scenario_id}: {problem}")]
    Scenario {
        /// The scenario's id.
        scenario_id: String,
        /// What is wrong.
        problem: String,
    },
    /// A submission that decodes but breaks the challenge's format.
    #[error("{file}: {field}: {problem}")]
    Submission {
        /// The file.
        file: String,
        /// Path of the offending field.
        field: String,
        /// What is wrong.
        problem: String,
    },
}

impl WomdError {
    pub(crate) fn io(file: &str, source: io::Error) -> Self {
        Self::Io {
            file: file.to_owned(),
            source,
        }
    }
}
