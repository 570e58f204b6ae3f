//! Values no two calls share, in this process or any other: the ids and keys handed to callers
//! (session ids, session affinity keys). Unlike [`crate::seeded`], these come from the clock
//! and the process's random hash keys on purpose.

use std::{
    hash::{BuildHasher, RandomState},
    process,
    sync::atomic::{AtomicU64, Ordering},
    time::SystemTime,
};

/// 128 bits as 32 hex digits that no caller can guess: a count of the calls, the clock and the
/// process id, hashed twice under the process's random SipHash keys (seeded by the operating
/// system).
pub fn unique_hex() -> String {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let count = COUNTER.fetch_add(1, Ordering::Relaxed);
    let nanos = SystemTime::now()
        .duration_since(SystemTime::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    let inputs = (count, nanos, process::id());
    let high = RandomState::new().hash_one(inputs);
    let low = RandomState::new().hash_one((inputs, high));
    format!("{high:016x}{low:016x}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_value_is_new_and_32_hex_digits() {
        let values: std::collections::HashSet<String> = (0..1000).map(|_| unique_hex()).collect();
        assert_eq!(values.len(), 1000);
        assert!(
            values
                .iter()
                .all(|v| v.len() == 32 && v.bytes().all(|b| b.is_ascii_hexdigit()))
        );
    }
}
