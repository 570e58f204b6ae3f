//! TFRecord framing: each record is
//! `u64 length (LE) | u32 masked CRC32C of the length bytes | data | u32 masked CRC32C of data`.
//!
//! The length's checksum is verified before the data is read, so a corrupt length never makes
//! the reader allocate or skip gigabytes; data is read through `take`, so even a valid but
//! oversized length allocates only what the file really holds.

use std::{
    fs::File,
    io::{BufReader, BufWriter, Read, Write},
    path::Path,
};

use super::WomdError;

/// Bytes of the header before a record's data: length and its checksum.
const HEADER_BYTES: usize = 12;
/// Bytes of the data checksum after a record's data.
const FOOTER_BYTES: usize = 4;
/// The largest record a reader accepts unless told otherwise. WOMD scenarios are about 1 MB.
pub const DEFAULT_MAX_RECORD_BYTES: u64 = 256 << 20;

/// The checksum TFRecord stores: CRC32C, rotated and offset so that checksums of data that
/// itself holds checksums stay well distributed.
pub fn masked_crc32c(bytes: &[u8]) -> u32 {
    let crc = crc32c::crc32c(bytes);
    crc.rotate_right(15).wrapping_add(0xa282_ead8)
}

/// One record and where it starts in its file.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Record {
    /// Byte offset of the record's header.
    pub offset: u64,
    /// The payload.
    pub data: Vec<u8>,
}

/// Reads records one at a time, verifying both checksums of each.
#[derive(Debug)]
pub struct TfRecordReader<R> {
    inner: R,
    file: String,
    offset: u64,
    max_record_bytes: u64,
    failed: bool,
}

impl TfRecordReader<BufReader<File>> {
    /// Opens a TFRecord file.
    pub fn open(path: &Path) -> Result<Self, WomdError> {
        let name = path.display().to_string();
        let file = File::open(path).map_err(|e| WomdError::io(&name, e))?;
        Ok(Self::new(BufReader::new(file), name))
    }
}

impl<R: Read> TfRecordReader<R> {
    /// Reads records from `inner`; `file` names the source in errors.
    pub fn new(inner: R, file: impl Into<String>) -> Self {
        Self {
            inner,
            file: file.into(),
            offset: 0,
            max_record_bytes: DEFAULT_MAX_RECORD_BYTES,
            failed: false,
        }
    }

    /// Sets the largest record length accepted.
    pub fn with_max_record_bytes(mut self, limit: u64) -> Self {
        self.max_record_bytes = limit;
        self
    }

    /// Reads the next record: `Ok(None)` at a clean end of file.
    pub fn read_record(&mut self) -> Result<Option<Record>, WomdError> {
        let start = self.offset;
        let mut header = [0u8; HEADER_BYTES];
        let got = self.fill(&mut header)?;
        if got == 0 {
            return Ok(None);
        }
        if got < HEADER_BYTES {
            return Err(self.truncated(start, "header", HEADER_BYTES, got));
        }
        let (length_bytes, crc_bytes) = header.split_at(8);
        let stored = u32::from_le_bytes([crc_bytes[0], crc_bytes[1], crc_bytes[2], crc_bytes[3]]);
        self.check_crc(start, "length", length_bytes, stored)?;
        let mut length = [0u8; 8];
        length.copy_from_slice(length_bytes);
        let length = u64::from_le_bytes(length);
        if length > self.max_record_bytes {
            return Err(WomdError::TooLarge {
                file: self.file.clone(),
                offset: start,
                length,
                limit: self.max_record_bytes,
            });
        }

        let mut data = Vec::new();
        (&mut self.inner)
            .take(length)
            .read_to_end(&mut data)
            .map_err(|e| WomdError::io(&self.file, e))?;
        self.offset += data.len() as u64;
        if (data.len() as u64) < length {
            return Err(WomdError::Truncated {
                file: self.file.clone(),
                offset: start,
                part: "data",
                expected: length,
                available: data.len() as u64,
            });
        }
        let mut footer = [0u8; FOOTER_BYTES];
        let got = self.fill(&mut footer)?;
        if got < FOOTER_BYTES {
            return Err(self.truncated(start, "data checksum", FOOTER_BYTES, got));
        }
        self.check_crc(start, "data", &data, u32::from_le_bytes(footer))?;
        Ok(Some(Record {
            offset: start,
            data,
        }))
    }

    /// Reads into `buf` until it is full or the input ends; returns the bytes read.
    fn fill(&mut self, buf: &mut [u8]) -> Result<usize, WomdError> {
        let mut got = 0;
        while got < buf.len() {
            match self.inner.read(&mut buf[got..]) {
                Ok(0) => break,
                Ok(n) => got += n,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(WomdError::io(&self.file, e)),
            }
        }
        self.offset += got as u64;
        Ok(got)
    }

    fn check_crc(
        &self,
        offset: u64,
        part: &'static str,
        bytes: &[u8],
        stored: u32,
    ) -> Result<(), WomdError> {
        let computed = masked_crc32c(bytes);
        if computed == stored {
            Ok(())
        } else {
            Err(WomdError::Crc {
                file: self.file.clone(),
                offset,
                part,
                stored,
                computed,
            })
        }
    }

    fn truncated(&self, offset: u64, part: &'static str, expected: usize, got: usize) -> WomdError {
        WomdError::Truncated {
            file: self.file.clone(),
            offset,
            part,
            expected: expected as u64,
            available: got as u64,
        }
    }
}

/// Yields records until the end of the input or the first error (after which it stops: past a
/// bad record the framing cannot be trusted).
impl<R: Read> Iterator for TfRecordReader<R> {
    type Item = Result<Record, WomdError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.failed {
            return None;
        }
        let next = self.read_record().transpose();
        self.failed = matches!(next, Some(Err(_)));
        next
    }
}

/// Writes records with both checksums.
#[derive(Debug)]
pub struct TfRecordWriter<W: Write> {
    inner: W,
}

impl<W: Write> TfRecordWriter<W> {
    /// Writes records to `inner`.
    pub fn new(inner: W) -> Self {
        Self { inner }
    }

    /// Appends one record.
    pub fn write_record(&mut self, data: &[u8]) -> std::io::Result<()> {
        let length = (data.len() as u64).to_le_bytes();
        self.inner.write_all(&length)?;
        self.inner
            .write_all(&masked_crc32c(&length).to_le_bytes())?;
        self.inner.write_all(data)?;
        self.inner.write_all(&masked_crc32c(data).to_le_bytes())
    }

    /// Flushes and returns the inner writer.
    pub fn finish(mut self) -> std::io::Result<W> {
        self.inner.flush()?;
        Ok(self.inner)
    }
}

/// Reads every record of a file.
pub fn read_file(path: &Path) -> Result<Vec<Record>, WomdError> {
    TfRecordReader::open(path)?.collect()
}

/// Writes `records` as a new TFRecord file, replacing any file at `path`.
pub fn write_file<'a>(
    path: &Path,
    records: impl IntoIterator<Item = &'a [u8]>,
) -> Result<(), WomdError> {
    let name = path.display().to_string();
    let io = |e| WomdError::io(&name, e);
    let mut writer = TfRecordWriter::new(BufWriter::new(File::create(path).map_err(io)?));
    for record in records {
        writer.write_record(record).map_err(io)?;
    }
    writer.finish().map_err(io)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn encode(records: &[&[u8]]) -> Vec<u8> {
        let mut writer = TfRecordWriter::new(Vec::new());
        for r in records {
            writer.write_record(r).unwrap();
        }
        writer.finish().unwrap()
    }

    #[test]
    fn records_round_trip_with_offsets() {
        let bytes = encode(&[b"first", b"", b"third record"]);
        let records: Vec<Record> = TfRecordReader::new(&bytes[..], "mem")
            .collect::<Result<_, _>>()
            .unwrap();
        assert_eq!(records.len(), 3);
        assert_eq!(records[0].data, b"first");
        assert_eq!(records[1].offset, 16 + 5);
        assert_eq!(records[1].data, b"");
        assert_eq!(records[2].offset, 16 + 5 + 16);
        assert_eq!(records[2].data, b"third record");
    }

    #[test]
    fn an_oversized_length_is_refused_before_reading() {
        let bytes = encode(&[&[7u8; 100]]);
        let err = TfRecordReader::new(&bytes[..], "mem")
            .with_max_record_bytes(99)
            .read_record()
            .unwrap_err();
        assert!(
            matches!(
                err,
                WomdError::TooLarge {
                    length: 100,
                    limit: 99,
                    ..
                }
            ),
            "{err}"
        );
    }

    #[test]
    fn the_iterator_stops_after_an_error() {
        let mut bytes = encode(&[b"ok", b"bad"]);
        let last = bytes.len() - 1;
        bytes[last] ^= 1;
        let mut reader = TfRecordReader::new(&bytes[..], "mem");
        assert!(reader.next().unwrap().is_ok());
        assert!(reader.next().unwrap().is_err());
        assert!(reader.next().is_none());
    }
}
