//! End-to-end tests of AMP Serve live in `tests/`; this library is empty on purpose, it only
//! gives them a crate to belong to.
