//! The viewer in a real browser: headless Chromium (Debian's, driven by Playwright from
//! `requirements.txt`) opens `GET /` on a real server, runs an example scene and a real WOMD
//! file through the stream to the end, and checks what a person sees (see
//! `tests/scripts/viewer_check.py`), and rolls the example out (a path per rollout and agent,
//! replayed by the slider); an invalid request shows the server's field-naming error;
//! `/docs` renders the whole OpenAPI document and tries a call; a live session is followed as
//! it ticks.
//! The screenshots land in `target/viewer/` (CI keeps them as artefacts).

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point

use amp_test_kit::{
    data::data,
    server::server,
    tools::{self, repository_root},
};

/// Runs the browser check against `base` with `args`; returns what it printed.
fn browse(base: &str, screenshot: &str, args: &[String]) -> String {
    let shots = repository_root().join("target/viewer");
    std::fs::create_dir_all(&shots).unwrap();
    let script = repository_root().join("tests/scripts/viewer_check.py");
    let mut all = vec![script.display().to_string(), base.to_owned()];
    all.push(shots.join(screenshot).display().to_string());
    all.extend(args.iter().cloned());
    let (ok, text) = tools::python3(all, "Playwright");
    assert!(ok, "{text}");
    text
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_viewer_draws_streamed_predictions_and_the_servers_errors() {
    let (server, dir) = server(&[]).await;
    let base = format!("http://{}", server.http_addr);
    let example =
        std::fs::read_to_string(repository_root().join("server/examples/predict.json")).unwrap();
    let mut invalid: serde_json::Value = serde_json::from_str(&example).unwrap();
    invalid["options"] = serde_json::json!({"horizonTokens": 99});
    let invalid_path = dir.path().join("invalid.json");
    std::fs::write(&invalid_path, invalid.to_string()).unwrap();

    let seen = browse(
        &base,
        "example.png",
        &[
            "--example-index=1".into(),
            format!("--invalid={}", invalid_path.display()),
            "--docs".into(),
            "--session".into(),
        ],
    );
    assert!(seen.contains("6 x "), "{seen}");
    assert!(
        seen.contains("3 rollouts x") && seen.contains("replayed to 1.0 s by the slider"),
        "{seen}"
    );
    assert!(
        seen.contains("the page shows the server's error naming options."),
        "{seen}"
    );
    assert!(
        seen.contains("session: followed 12 ticks") && seen.contains("closed, the page says so"),
        "{seen}"
    );

    let womd = data("womd/womd_scenario_input.tfrecord");
    let seen = browse(&base, "womd.png", &[format!("--file={}", womd.display())]);
    assert!(seen.contains("streamed to the end"), "{seen}");
    server.shutdown().await.unwrap();
}
