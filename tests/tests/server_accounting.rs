//! `amp_requests_total` counts every prediction call exactly once, with the outcome it had, on
//! both protocols: refusals before any handler, validation errors, deadlines, and streams the
//! client abandoned (counted `cancelled`, which they were not at all before). Alone in its test
//! binary: the metrics recorder is the process's.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point

use std::{collections::BTreeMap, time::Duration};

use amp_proto::amp::v1 as pb;
use amp_server::RunningServer;
use amp_test_kit::server::{grpc, grpc_frame, http_url, raw_grpc, request, server};
use futures::StreamExt;

/// `amp_requests_total` by (protocol, outcome).
async fn counts(server: &RunningServer) -> BTreeMap<(String, String), u64> {
    let text = reqwest::get(http_url(server, "/metrics"))
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    let mut counts = BTreeMap::new();
    for line in text.lines() {
        let Some(rest) = line.strip_prefix("amp_requests_total{") else {
            continue;
        };
        let (labels, value) = rest.split_once("} ").unwrap();
        let label = |name: &str| {
            labels
                .split(',')
                .find_map(|l| l.strip_prefix(&format!("{name}=\"")))
                .unwrap()
                .trim_end_matches('"')
                .to_owned()
        };
        counts.insert(
            (label("protocol"), label("outcome")),
            value.parse().unwrap(),
        );
    }
    counts
}

/// The counts after the calls, less those before: waits for abandoned streams to be noticed.
async fn settled(
    server: &RunningServer,
    before: &BTreeMap<(String, String), u64>,
    expected: &BTreeMap<(String, String), u64>,
) -> BTreeMap<(String, String), u64> {
    let mut delta = BTreeMap::new();
    for _ in 0..100 {
        delta = counts(server)
            .await
            .into_iter()
            .map(|(k, v)| {
                let was = before.get(&k).copied().unwrap_or(0);
                (k, v - was)
            })
            .filter(|(_, v)| *v > 0)
            .collect();
        if &delta == expected {
            break;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    delta
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_prediction_call_is_counted_once_with_its_outcome() {
    let (server, _dir) = server(&["--max-request-bytes=1000000"]).await;
    let before = counts(&server).await;
    let mut client = grpc(&server).await;
    let http = reqwest::Client::new();
    let mut small = request(1, 1);
    small.scene.as_mut().unwrap().map_source = None;

    // gRPC: ok, abandoned mid-stream, refused by validation, refused before the handler.
    client.predict(request(1, 2)).await.unwrap();
    let mut stream = client
        .predict_stream(request(2, 2))
        .await
        .unwrap()
        .into_inner();
    stream.next().await.unwrap().unwrap();
    drop(stream);
    let status = client
        .predict(pb::PredictRequest::default())
        .await
        .unwrap_err();
    assert_eq!(status.code(), tonic::Code::InvalidArgument);
    let garbage = [0xff, 0xff, 0xff, 0x0f, 0x01];
    assert_eq!(raw_grpc(&server, grpc_frame(&garbage, 5), &[]).await.0, 3);

    // HTTP: ok, abandoned mid-stream, past its deadline, too large, bad deadline header.
    let ok = http
        .post(http_url(&server, "/v1/predict"))
        .json(&request(3, 1))
        .send()
        .await
        .unwrap();
    assert_eq!(ok.status(), 200);
    let mut sse = http
        .post(http_url(&server, "/v1/predict/stream"))
        .json(&request(4, 2))
        .send()
        .await
        .unwrap()
        .bytes_stream();
    sse.next().await.unwrap().unwrap();
    drop(sse);
    let late = http
        .post(http_url(&server, "/v1/predict"))
        .header("x-timeout-ms", "0")
        .json(&small)
        .send()
        .await
        .unwrap();
    assert_eq!(late.status(), 504);
    // Refused as soon as its headers arrive: the client may still be writing the body when the
    // server answers and closes, and then sees a reset instead of the 413. Counted either way.
    let big = http
        .post(http_url(&server, "/v1/predict"))
        .header("content-type", "application/json")
        .body(vec![b' '; 2_000_000])
        .send()
        .await;
    if let Ok(big) = big {
        assert_eq!(big.status(), 413);
    }
    let bad = http
        .post(http_url(&server, "/v1/predict"))
        .header("x-timeout-ms", "soon")
        .json(&small)
        .send()
        .await
        .unwrap();
    assert_eq!(bad.status(), 400);

    let count = |protocol: &str, outcome: &str, n: u64| ((protocol.into(), outcome.into()), n);
    let expected = BTreeMap::from([
        count("grpc", "ok", 1),
        count("grpc", "cancelled", 1),
        count("grpc", "invalid", 2),
        count("http", "ok", 1),
        count("http", "cancelled", 1),
        count("http", "deadline", 1),
        count("http", "invalid", 2),
    ]);
    assert_eq!(settled(&server, &before, &expected).await, expected);
    server.shutdown().await.unwrap();
}
