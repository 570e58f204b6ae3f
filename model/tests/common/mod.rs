#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point

//! Paths of the shared real test data. The data must be there: a test that cannot find it
//! fails, it never skips.

use std::path::PathBuf;

pub(crate) fn data(relative: &str) -> PathBuf {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/data")
        .join(relative);
    assert!(
        path.exists(),
        "test data {} is missing: the shared/ folder must sit beside the checkout",
        path.display()
    );
    path
}
