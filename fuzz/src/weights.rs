//! The weights loader.

use amp_network::weights::{MAGIC, from_bytes};
use burn::prelude::Device;

use crate::Outcome;

pub(crate) fn weights(data: &[u8]) -> Outcome {
    let mut bytes = data.to_vec();
    set_checksum(&mut bytes);
    from_bytes(&bytes, "fuzz", &Device::flex())
        .map(|_| ())
        .map_err(|e| e.to_string())
}

/// Writes the right CRC32C into a file whose header parses far enough to say where the
/// checksum is (layout in `amp_network::weights`): a mutation that only breaks the checksum
/// would stop at that check, and the config and payload readers behind it would never run.
fn set_checksum(bytes: &mut [u8]) {
    let field = |at: usize, n: usize| bytes.get(at..at + n);
    let Some(config_len) = field(8, 4).and_then(|b| b.try_into().ok()) else {
        return;
    };
    let header_end = 12 + u32::from_le_bytes(config_len) as usize + 8;
    if bytes.get(..4) != Some(MAGIC.as_slice()) || bytes.len() < header_end + 4 {
        return;
    }
    let (header, rest) = bytes.split_at_mut(header_end);
    let (stored, payload) = rest.split_at_mut(4);
    let crc = crc32c::crc32c_append(crc32c::crc32c(header), payload);
    stored.copy_from_slice(&crc.to_le_bytes());
}
