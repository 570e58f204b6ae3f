//! Large bodies are decoded off the async workers: while ten maximal JSON bodies decode,
//! `/health` keeps answering. (Decoded on the async workers, ten 30 MB bodies kept it waiting
//! for 6.2 s; the liveness probe gives up after 1 s.) The bound asserted is loose, so a loaded
//! machine does not fail it; the figure is printed.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point

use std::{
    fmt::Write,
    time::{Duration, Instant},
};

use amp_test_kit::server::{http_url, server};

/// A JSON prediction request of about `bytes` bytes: one map polyline with very many points
/// (refused by validation, but only after the whole body is decoded).
fn large_body(bytes: usize) -> String {
    let mut body = String::with_capacity(bytes + 200);
    body.push_str(r#"{"scene": {"sceneId": "large", "map": {"polylines": [{"id": 1, "points": ["#);
    let mut i = 0u64;
    while body.len() < bytes {
        if i > 0 {
            body.push(',');
        }
        write!(body, "{}.{}", i % 1000, i % 97).unwrap();
        i += 1;
    }
    body.push_str("]}]}}}");
    body
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn health_answers_while_large_bodies_decode() {
    let (server, _dir) = server(&["--max-request-bytes=8000000"]).await;
    let body = large_body(6_000_000);
    let http = reqwest::Client::new();
    let uploads: Vec<_> = (0..10)
        .map(|_| {
            let request = http
                .post(http_url(&server, "/v1/predict"))
                .header("content-type", "application/json")
                .body(body.clone());
            tokio::spawn(async move { request.send().await.unwrap().status() })
        })
        .collect();

    let mut latencies = Vec::new();
    while !uploads.iter().all(|u| u.is_finished()) {
        let asked = Instant::now();
        let health = http.get(http_url(&server, "/health")).send().await.unwrap();
        latencies.push(asked.elapsed());
        assert_eq!(health.status(), 200);
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    for upload in uploads {
        assert_eq!(upload.await.unwrap(), 422, "the large bodies were decoded");
    }
    latencies.sort();
    let worst = *latencies.last().unwrap();
    let p50 = latencies[latencies.len() / 2];
    eprintln!(
        "/health during 10 large decodes: {} samples, p50 {p50:?}, max {worst:?}",
        latencies.len()
    );
    assert!(latencies.len() >= 5, "the decodes took {latencies:?}");
    assert!(
        worst < Duration::from_millis(200),
        "/health waited {worst:?} while bodies decoded"
    );
    server.shutdown().await.unwrap();
}
