//! What tests run outside Rust: the README's command blocks, and the Python tools of
//! `requirements.txt` (a missing tool fails the test with how to install it, never skips it).

use std::{ffi::OsStr, path::PathBuf, process::Command};

/// The repository's root.
pub fn repository_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The commands (non-empty lines) of the first `sh` block after `heading` in the README.
pub fn readme_block(heading: &str) -> Vec<String> {
    doc_block("README.md", heading)
}

/// The commands (non-empty lines) of the first `sh` block after `heading` in `doc`, a path
/// from the repository's root.
pub fn doc_block(doc: &str, heading: &str) -> Vec<String> {
    let text = std::fs::read_to_string(repository_root().join(doc)).unwrap();
    let section = text
        .split(heading)
        .nth(1)
        .unwrap_or_else(|| panic!("{doc} has no {heading:?} section"));
    let block = section
        .split("```sh")
        .nth(1)
        .and_then(|b| b.split("```").next())
        .unwrap_or_else(|| panic!("{doc}'s {heading:?} section has no sh block"));
    block
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .map(str::to_owned)
        .collect()
}

/// Runs `python3 ARGS` (`what` names the tools it needs); returns whether it succeeded and its
/// stdout and stderr together. A missing module fails here, saying how to install it.
pub fn python3<S: AsRef<OsStr>>(args: impl IntoIterator<Item = S>, what: &str) -> (bool, String) {
    let out = Command::new("python3")
        .args(args)
        .output()
        .expect("python3 runs");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        !text.contains("No module named"),
        "{what} is missing: run `bash tests/setup.sh` (or `python3 -m pip install -r requirements.txt`)\n{text}"
    );
    (out.status.success(), text)
}
