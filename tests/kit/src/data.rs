//! Paths of the shared real test data. The data must be there: a test that cannot find it
//! fails, it never skips.

use std::path::PathBuf;

/// The path of `relative` under `shared/data/`, which must exist.
pub fn data(relative: &str) -> PathBuf {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data")
        .join(relative);
    assert!(
        path.exists(),
        "test data {} is missing: the shared/ folder must sit beside the checkout",
        path.display()
    );
    path
}
