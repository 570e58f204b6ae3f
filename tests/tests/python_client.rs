//! The Python client (`client/python`, installed by `tests/setup.sh` from `requirements.txt`)
//! against a real server: predictions, rollouts, their streams, a stored map and a refusal
//! naming its field (`tests/scripts/python_client_check.py`).

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point

use amp_test_kit::{
    server::server,
    tools::{self, repository_root},
};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_python_client_predicts_rolls_out_and_reports_refusals() {
    let (server, _dir) = server(&[]).await;
    let script = repository_root().join("tests/scripts/python_client_check.py");
    let target = server.grpc_addr.to_string();
    let (ok, text) = tokio::task::spawn_blocking(move || {
        tools::python3(
            [script.display().to_string(), target],
            "the Python client (amp-serve)",
        )
    })
    .await
    .unwrap();
    assert!(ok, "{text}");
    for line in [
        "predict: 2 agents x 6 trajectories; the stream: 16 steps",
        "rollout: 4 rollouts x 3 agents x 80 states; the stream: 16 steps, then the same rollouts",
        "map: stored",
        "refused: INVALID_ARGUMENT: options.rollouts",
    ] {
        assert!(text.contains(line), "{line:?} not in\n{text}");
    }
    server.shutdown().await.unwrap();
}
