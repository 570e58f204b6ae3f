//! Every committed seed and every regression input through its fuzz target, as the AFL++
//! driver runs them: none may panic, each target's seeds must reach the end of its path (else
//! the fuzzer would only ever explore refusals), and each input that once crashed a target
//! must now be refused with a reason.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point

use std::{fs, path::Path};

use amp_fuzz::Target;

fn inputs(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let Ok(entries) = fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut inputs: Vec<(String, Vec<u8>)> = entries
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_file())
        .map(|p| (p.display().to_string(), fs::read(&p).unwrap()))
        .collect();
    inputs.sort();
    inputs
}

#[test]
fn every_target_accepts_some_of_its_seeds() {
    for target in Target::ALL {
        let seeds = inputs(&target.corpus());
        assert!(
            !seeds.is_empty(),
            "{}: no seeds in {}",
            target.name(),
            target.corpus().display()
        );
        let accepted = seeds
            .iter()
            .filter(|(_, bytes)| target.run(bytes).is_ok())
            .count();
        assert!(
            accepted > 0,
            "{}: none of its {} seeds passes the whole path",
            target.name(),
            seeds.len()
        );
    }
}

#[test]
fn inputs_that_crashed_a_target_are_refused() {
    let mut replayed = 0;
    for target in Target::ALL {
        for (name, bytes) in inputs(&target.regressions()) {
            let outcome = target.run(&bytes);
            assert!(outcome.is_err(), "{name}: accepted by {}", target.name());
            replayed += 1;
        }
    }
    assert!(
        replayed > 0,
        "no regression inputs found under fuzz/regressions"
    );
}

#[test]
fn damaged_seeds_are_refused_or_accepted_without_panicking() {
    for target in Target::ALL {
        for (_, bytes) in inputs(&target.corpus()) {
            for cut in [
                0,
                1,
                bytes.len() / 3,
                bytes.len() / 2,
                bytes.len().saturating_sub(1),
            ] {
                let _ = target.run(&bytes[..cut]);
            }
            let mut flipped = bytes.clone();
            for i in (0..flipped.len()).step_by(97) {
                flipped[i] ^= 0x5a;
            }
            let _ = target.run(&flipped);
        }
    }
}
