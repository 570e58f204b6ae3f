//! The binaries share their dependencies' builds: for every crate that `amp-server`,
//! `amp-client` (`amp`) and `amp-train` (`amp-model`) all build, cargo resolves the same
//! features, so the README's commands, run one after another, compile each shared crate once.
//! `workspace-hack/Cargo.toml` holds the feature set; this test finds any dependency whose
//! features drift apart.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point

use std::{
    collections::{BTreeMap, BTreeSet},
    path::PathBuf,
    process::Command,
};

/// The packages whose binaries the README builds one after another.
const BINARY_PACKAGES: [&str; 3] = ["amp-server", "amp-client", "amp-train"];

/// Every crate (name and version) that a build of `package` compiles, with the feature set of
/// each of its builds: a crate that build scripts or proc macros use as well as the binary is
/// built once per distinct set, and a set that differs between packages is built again.
fn resolved(package: &str) -> BTreeMap<String, BTreeSet<BTreeSet<String>>> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(cargo)
        .args(["tree", "--offline", "--locked", "-e", "normal,build"])
        .args(["-p", package, "--prefix", "none", "-f", "{p}|{f}"])
        .current_dir(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(".."))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "cargo tree -p {package}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mut crates: BTreeMap<String, BTreeSet<BTreeSet<String>>> = BTreeMap::new();
    for line in String::from_utf8(out.stdout).unwrap().lines() {
        let Some((name, features)) = line.trim_end_matches(" (*)").split_once('|') else {
            continue;
        };
        let name = name.split(" (").next().unwrap_or(name).to_owned();
        crates.entry(name).or_default().insert(
            features
                .split(',')
                .filter(|f| !f.is_empty())
                .map(str::to_owned)
                .collect(),
        );
    }
    crates
}

#[test]
fn the_binaries_resolve_every_shared_dependency_alike() {
    let builds: Vec<_> = BINARY_PACKAGES.iter().map(|p| resolved(p)).collect();
    assert!(
        builds
            .iter()
            .all(|b| b.keys().any(|k| k.starts_with("tokio "))),
        "every binary builds tokio"
    );
    let mut differing = Vec::new();
    for (i, first) in builds.iter().enumerate() {
        for (j, second) in builds.iter().enumerate().skip(i + 1) {
            for (name, features) in first {
                if let Some(other) = second.get(name)
                    && other != features
                {
                    let only: Vec<_> = features.symmetric_difference(other).collect();
                    differing.push(format!(
                        "{name}: {} and {} differ in the builds {only:?}",
                        BINARY_PACKAGES[i], BINARY_PACKAGES[j]
                    ));
                }
            }
        }
    }
    assert!(
        differing.is_empty(),
        "add these features to workspace-hack/Cargo.toml:\n{}",
        differing.join("\n")
    );
}
