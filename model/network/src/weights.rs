//! Weights files: the network's parameters (anchors included) with the config they belong to,
//! in one file with a format version and a checksum, so that a file is either loaded whole and
//! right or refused with the reason.
//!
//! Layout: `b"AMPW"`, format version (u32 LE), config length (u32 LE), the config as JSON,
//! payload length (u64 LE), checksum (u32 LE), payload (burn's burnpack record). The checksum
//! is the CRC32C of every byte before it followed by the payload, so an edited config (say a
//! changed `nms_distance`, which would load and serve silently otherwise) is refused like a
//! damaged payload. Version 1 checked the payload only.

use std::path::Path;

use burn::{
    module::Module,
    prelude::Device,
    store::ModuleRecord,
    tensor::{Bytes, DType},
};

use crate::{detokenizer::Anchors, model::AmpNetwork};
use amp_scene::config::AmpConfig;

/// The first bytes of every weights file.
pub const MAGIC: &[u8; 4] = b"AMPW";
/// The layout version this build writes and reads.
pub const FORMAT_VERSION: u32 = 2;

/// Why a weights file could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum WeightsError {
    /// The file could not be read or written.
    #[error("{file}: {source}")]
    Io {
        /// The file.
        file: String,
        /// What the OS said.
        #[source]
        source: std::io::Error,
    },
    /// The file does not start with the AMP weights header.
    #[error("{file}: not an AMP weights file (it does not start with \"AMPW\")")]
    Foreign {
        /// The file.
        file: String,
    },
    /// Written by an incompatible build.
    #[error("{file}: weights format version {found}; this build reads version {FORMAT_VERSION}")]
    Version {
        /// The file.
        file: String,
        /// The version in the file.
        found: u32,
    },
    /// The file ends early or its contents do not match its checksum.
    #[error("{file}: corrupt weights file: {problem}")]
    Corrupt {
        /// The file.
        file: String,
        /// What is wrong.
        problem: String,
    },
    /// The config is unreadable or inconsistent.
    #[error("{file}: bad model config: {problem}")]
    Config {
        /// The file.
        file: String,
        /// What is wrong.
        problem: String,
    },
    /// The parameters do not fit the network the config describes.
    #[error("{file}: weights do not fit the model config: {problem}")]
    Mismatch {
        /// The file.
        file: String,
        /// What burn reported.
        problem: String,
    },
}

/// Writes `network` to `path`, replacing any file there.
pub fn save(network: &AmpNetwork, path: &Path) -> Result<(), WeightsError> {
    let file = path.display().to_string();
    let bytes = to_bytes(network, &file)?;
    std::fs::write(path, bytes).map_err(|source| WeightsError::Io { file, source })
}

/// Reads a network from `path` onto `device`.
pub fn load(path: &Path, device: &Device) -> Result<AmpNetwork, WeightsError> {
    let file = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|source| WeightsError::Io {
        file: file.clone(),
        source,
    })?;
    from_bytes(&bytes, &file, device)
}

/// The bytes of a weights file; `file` names it in errors.
pub fn to_bytes(network: &AmpNetwork, file: &str) -> Result<Vec<u8>, WeightsError> {
    let config = serde_json::to_vec(network.config()).map_err(|e| WeightsError::Config {
        file: file.to_owned(),
        problem: e.to_string(),
    })?;
    let payload =
        network
            .clone()
            .into_record()
            .into_bytes()
            .map_err(|e| WeightsError::Mismatch {
                file: file.to_owned(),
                problem: e.to_string(),
            })?;
    let payload: &[u8] = &payload;
    let mut out = Vec::with_capacity(payload.len() + config.len() + 32);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    out.extend_from_slice(&(config.len() as u32).to_le_bytes());
    out.extend_from_slice(&config);
    out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    out.extend_from_slice(&checksum(&out, payload).to_le_bytes());
    out.extend_from_slice(payload);
    Ok(out)
}

/// A network from the bytes of a weights file.
pub fn from_bytes(bytes: &[u8], file: &str, device: &Device) -> Result<AmpNetwork, WeightsError> {
    let corrupt = |problem: String| WeightsError::Corrupt {
        file: file.to_owned(),
        problem,
    };
    let mut reader = Fields { bytes, at: 0 };
    if reader.take(4).ok() != Some(MAGIC.as_slice()) {
        return Err(WeightsError::Foreign {
            file: file.to_owned(),
        });
    }
    let version = reader.u32().map_err(corrupt)?;
    if version != FORMAT_VERSION {
        return Err(WeightsError::Version {
            file: file.to_owned(),
            found: version,
        });
    }
    let config_len = reader.u32().map_err(corrupt)? as usize;
    let config = reader.take(config_len).map_err(corrupt)?;
    let payload_len = usize::try_from(reader.u64().map_err(corrupt)?)
        .map_err(|_| corrupt("payload length does not fit in memory".into()))?;
    let header = &bytes[..reader.at];
    let stored = reader.u32().map_err(corrupt)?;
    let payload = reader.take(payload_len).map_err(corrupt)?;
    if reader.at != bytes.len() {
        return Err(corrupt(format!(
            "{} bytes after the payload",
            bytes.len() - reader.at
        )));
    }
    let computed = checksum(header, payload);
    if computed != stored {
        return Err(corrupt(format!(
            "CRC32C of the header, config and payload is {computed:#010x}, the file says {stored:#010x}"
        )));
    }
    let config: AmpConfig = serde_json::from_slice(config).map_err(|e| WeightsError::Config {
        file: file.to_owned(),
        problem: e.to_string(),
    })?;
    config.validate().map_err(|problem| WeightsError::Config {
        file: file.to_owned(),
        problem,
    })?;
    only_f32(payload).map_err(corrupt)?;
    let record = ModuleRecord::from_bytes(Bytes::from_bytes_vec(payload.to_vec()))
        .map_err(|e| corrupt(format!("payload: {e}")))?;
    // The parameters take the device's float type (f32, or half precision where the device
    // was configured so), whatever the file stores.
    AmpNetwork::new(&config, &Anchors::spread(&config), device)
        .try_load_record(record.cast_to_module_dtype())
        .map_err(|e| WeightsError::Mismatch {
            file: file.to_owned(),
            problem: e.to_string(),
        })
}

/// Refuses a payload with a tensor that is not f32, which is all the network holds: burn 0.22
/// panics on loading such a record ("Expected float dtype, got I32", found by the `weights`
/// fuzz target) instead of returning its error.
fn only_f32(payload: &[u8]) -> Result<(), String> {
    let tensors = burn_pack::Reader::from_bytes(Bytes::from_bytes_vec(payload.to_vec()))
        .and_then(burn_pack::Reader::into_tensors)
        .map_err(|e| format!("payload: {e}"))?;
    match tensors.iter().find(|t| t.dtype != DType::F32) {
        Some(t) => Err(format!(
            "payload: tensor {} is {:?}; the network's parameters are F32",
            t.name, t.dtype
        )),
        None => Ok(()),
    }
}

/// The checksum of a file whose bytes before the checksum field are `header`.
fn checksum(header: &[u8], payload: &[u8]) -> u32 {
    crc32c::crc32c_append(crc32c::crc32c(header), payload)
}

/// Reads the header fields in order, refusing to run past the end.
struct Fields<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> Fields<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8], String> {
        let end = self
            .at
            .checked_add(n)
            .filter(|&e| e <= self.bytes.len())
            .ok_or_else(|| {
                format!(
                    "file ends at byte {} but {n} more bytes are needed at byte {}",
                    self.bytes.len(),
                    self.at
                )
            })?;
        let slice = &self.bytes[self.at..end];
        self.at = end;
        Ok(slice)
    }

    fn u32(&mut self) -> Result<u32, String> {
        let b = self.take(4)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    fn u64(&mut self) -> Result<u64, String> {
        let b = self.take(8)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(b);
        Ok(u64::from_le_bytes(a))
    }
}
