//! The README's `amp` commands (its "Clients, load tests, deployment" block), run as written
//! from the repository root on what a fresh clone holds, with this build's `amp` standing in
//! for `cargo run --release -p amp-client --` and the test server's port added. A missing file
//! is reported once, naming it.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point

use amp_test_kit::{
    server as kit,
    tools::{readme_block, repository_root},
};

use std::process::Command;

const CARGO_RUN: &str = "cargo run --release -p amp-client --";

/// Runs `command` from the repository root: (success, stdout, stderr).
fn run(command: &str, endpoint: &str) -> (bool, String, String) {
    let amp = format!("{} --endpoint={endpoint}", env!("CARGO_BIN_EXE_amp"));
    let out = Command::new("sh")
        .args(["-c", &command.replace(CARGO_RUN, &amp)])
        .current_dir(repository_root())
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8(out.stdout).unwrap(),
        String::from_utf8(out.stderr).unwrap(),
    )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_readme_client_commands_run_as_written() {
    let (server, _dir) = kit::server(&[]).await;
    let endpoint = kit::grpc_endpoint(&server);
    let commands = readme_block("## Clients, load tests, deployment");
    assert_eq!(commands.len(), 3, "{commands:?}");
    assert!(
        commands.iter().all(|c| c.starts_with(CARGO_RUN)),
        "{commands:?}"
    );
    let outputs: Vec<_> = tokio::task::spawn_blocking({
        let endpoint = endpoint.clone();
        move || commands.iter().map(|c| run(c, &endpoint)).collect()
    })
    .await
    .unwrap();
    for (ok, out, err) in &outputs {
        assert!(ok, "stdout: {out}\nstderr: {err}");
    }
    assert!(outputs[0].1.contains("modes"), "info: {}", outputs[0].1);
    assert!(
        outputs[1].1.contains("80 states"),
        "predict: {}",
        outputs[1].1
    );
    let load = &outputs[2].1;
    assert!(load.contains(" ok, 0 failed, 0 lost"), "load: {load}");

    let (ok, _, err) = tokio::task::spawn_blocking(move || {
        run(
            &format!("{CARGO_RUN} load --scenarios missing.tfrecord"),
            &endpoint,
        )
    })
    .await
    .unwrap();
    assert!(!ok);
    assert_eq!(err.matches("No such file").count(), 1, "{err}");
    assert!(err.contains("missing.tfrecord"), "{err}");
    server.shutdown().await.unwrap();
}
