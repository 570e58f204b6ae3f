//! One real server on loopback, every protocol: gRPC unary and stream, HTTP JSON and SSE agree;
//! maps upload once; hostile and late requests get the right error and leave the server well.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point

use std::time::{Duration, Instant};

use amp_proto::amp::v1::{self as pb, predict_stream_response::Event, scene::MapSource};
use amp_test_kit::server::{difference, grpc, http_url, request, server, sse_events};

async fn http_predict(
    http: &reqwest::Client,
    server: &amp_server::RunningServer,
    body: &pb::PredictRequest,
) -> pb::Prediction {
    let response = post_json(http, server, "/v1/predict", body).await;
    assert_eq!(response.status(), 200, "{}", response.text().await.unwrap());
    response.json().await.unwrap()
}

async fn post_json<T: serde::Serialize>(
    http: &reqwest::Client,
    server: &amp_server::RunningServer,
    path: &str,
    body: &T,
) -> reqwest::Response {
    http.post(http_url(server, path))
        .json(body)
        .send()
        .await
        .unwrap()
}

async fn get(
    http: &reqwest::Client,
    server: &amp_server::RunningServer,
    path: &str,
) -> reqwest::Response {
    http.get(http_url(server, path)).send().await.unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_protocol_gives_the_same_prediction_and_bad_input_the_right_error() {
    let (server, _dir) = server(&[]).await;
    let mut client = grpc(&server).await;
    let http = reqwest::Client::new();
    let req = request(3, 3);

    // gRPC unary.
    let unary = client.predict(req.clone()).await.unwrap().into_inner();
    assert_eq!(unary.agents.len(), 3);
    assert!(
        unary
            .agents
            .iter()
            .all(|a| a.trajectories.len() == 6 && a.trajectories[0].states.len() == 80)
    );

    // gRPC stream: 16 steps one by one, then the prediction.
    let mut stream = client
        .predict_stream(req.clone())
        .await
        .unwrap()
        .into_inner();
    let mut steps = Vec::new();
    let mut last = None;
    while let Some(item) = stream.message().await.unwrap() {
        match item.event.unwrap() {
            Event::Step(step) => {
                assert!(last.is_none(), "no step after the prediction");
                steps.push(step.token_index);
            }
            Event::Prediction(p) => last = Some(p),
        }
    }
    assert_eq!(steps, (0..16).collect::<Vec<_>>());
    let streamed = last.unwrap();

    // HTTP JSON and SSE.
    let json = http_predict(&http, &server, &req).await;
    let sse = post_json(&http, &server, "/v1/predict/stream", &req).await;
    assert_eq!(sse.status(), 200);
    assert!(
        sse.headers()["content-type"]
            .to_str()
            .unwrap()
            .starts_with("text/event-stream")
    );
    let events = sse_events(&sse.text().await.unwrap());
    assert_eq!(events.len(), 17);
    assert!(events[..16].iter().all(|(e, _)| e == "step"));
    let step: pb::StepEvent = serde_json::from_str(&events[3].1).unwrap();
    assert_eq!(step.token_index, 3);
    assert_eq!(step.agents[0].modes.len(), 6, "top modes by default");
    assert_eq!(events[16].0, "prediction");
    let sse_prediction: pb::Prediction = serde_json::from_str(&events[16].1).unwrap();

    for other in [&streamed, &json, &sse_prediction] {
        assert!(difference(&unary, other) < 1e-9, "protocols disagree");
    }

    // A map uploaded once predicts like the same map inline.
    let Some(MapSource::Map(map)) = req.scene.clone().unwrap().map_source else {
        panic!("generated scenes carry their map inline")
    };
    let put = http
        .put(http_url(&server, "/v1/maps/town-1"))
        .json(&map)
        .send()
        .await
        .unwrap();
    assert_eq!(put.status(), 200);
    let put: pb::PutMapResponse = put.json().await.unwrap();
    assert!(put.tokens > 0);
    let mut by_id = req.clone();
    by_id.scene.as_mut().unwrap().map_source = Some(MapSource::MapId("town-1".into()));
    let stored = client.predict(by_id.clone()).await.unwrap().into_inner();
    assert!(difference(&unary, &stored) < 1e-9);

    // Unknown map: 404 / NOT_FOUND.
    let mut unknown = by_id.clone();
    unknown.scene.as_mut().unwrap().map_source = Some(MapSource::MapId("nowhere".into()));
    let status = client.predict(unknown.clone()).await.unwrap_err();
    assert_eq!(status.code(), tonic::Code::NotFound);
    assert!(status.message().contains("nowhere"));
    let r = post_json(&http, &server, "/v1/predict", &unknown).await;
    assert_eq!(r.status(), 404);

    // Validation: 422 / INVALID_ARGUMENT naming the field, before any streamed byte.
    let mut nan_json = serde_json::to_value(&req).unwrap();
    nan_json["scene"]["agents"][1]["history"][4]["x"] = serde_json::json!("NaN");
    let r = post_json(&http, &server, "/v1/predict/stream", &nan_json).await;
    let status = r.status();
    let text = r.text().await.unwrap();
    assert_eq!(status, 422, "{text}");
    let body: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(body["error"]["code"], "INVALID_ARGUMENT");
    assert!(
        body["error"]["field"]
            .as_str()
            .unwrap()
            .starts_with("scene.agents[1]"),
        "{body}"
    );
    let mut nan = req.clone();
    nan.scene.as_mut().unwrap().agents[1].history[4].x = f64::NAN;
    let status = client.predict_stream(nan).await.unwrap_err();
    assert_eq!(status.code(), tonic::Code::InvalidArgument);

    let mut crowd = req.clone();
    let first = crowd.scene.as_ref().unwrap().agents[0].clone();
    crowd.scene.as_mut().unwrap().agents = (0..5000)
        .map(|i| pb::Agent {
            id: i + 100,
            ..first.clone()
        })
        .collect();
    let r = post_json(&http, &server, "/v1/predict", &crowd).await;
    assert_eq!(r.status(), 422);
    assert!(
        r.text().await.unwrap().contains("1024"),
        "the limit is named"
    );

    // Malformed bodies: 400.
    let r = http
        .post(http_url(&server, "/v1/predict"))
        .header("content-type", "application/json")
        .body("{\"scene\": [")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 400);
    let r = http
        .post(http_url(&server, "/v1/predict"))
        .header("content-type", "application/x-protobuf")
        .body(vec![0xff, 0xff, 0xff, 0x0f, 0x01])
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 400);
    let r = http
        .post(http_url(&server, "/v1/predict"))
        .header("content-type", "application/json")
        .body("{\"unknownField\": 1}")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 400);

    // 100 MB body: 413, at once.
    let started = Instant::now();
    let r = http
        .post(http_url(&server, "/v1/predict"))
        .header("content-type", "application/json")
        .body(vec![b' '; 100 * 1024 * 1024])
        .send()
        .await;
    if let Ok(r) = r {
        assert_eq!(r.status(), 413);
    }
    assert!(started.elapsed() < Duration::from_secs(30));

    // Deadlines: 504 / DEADLINE_EXCEEDED.
    let r = http
        .post(http_url(&server, "/v1/predict"))
        .header("x-timeout-ms", "1")
        .json(&request(11, 8))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 504);
    let body: serde_json::Value = r.json().await.unwrap();
    let message = body["error"]["message"].as_str().unwrap();
    assert!(message.starts_with("deadline of 1 ms exceeded"), "{body}");
    // A whole body that arrives at once, and a deadline well inside the prediction's time: the
    // server answers it, before tonic's own timer would cancel the call.
    let long = request(12, 8);
    let started = Instant::now();
    client.predict(long.clone()).await.unwrap();
    let full = started.elapsed();
    let mut late = tonic::Request::new(long);
    late.set_timeout(full / 3);
    let status = client.predict(late).await.unwrap_err();
    assert_eq!(status.code(), tonic::Code::DeadlineExceeded);
    assert!(status.message().starts_with("deadline of "), "{status:?}");

    // Still healthy and still right.
    assert_eq!(get(&http, &server, "/health").await.status(), 200);
    assert_eq!(get(&http, &server, "/ready").await.status(), 200);
    let again = client.predict(req.clone()).await.unwrap().into_inner();
    assert!(difference(&unary, &again) < 1e-9);

    // Model info, OpenAPI, docs, metrics.
    let raw: serde_json::Value = get(&http, &server, "/v1/model").await.json().await.unwrap();
    assert_eq!(
        raw["config"]["name"], "tiny",
        "the config is a JSON object: {raw}"
    );
    assert_eq!(raw["config"]["hidden"], 32, "{raw}");
    // The full model: nothing ablated (proto3 JSON leaves the empty list out).
    assert!(raw["config"]["ablated"].is_null(), "{raw}");
    let info: pb::ModelInfo = serde_json::from_value(raw).unwrap();
    assert_eq!(info.modes, 16);
    assert_eq!(info.config.unwrap().decoder_layers, 1);
    let openapi: serde_json::Value = get(&http, &server, "/openapi.json")
        .await
        .json()
        .await
        .unwrap();
    assert!(openapi["paths"]["/v1/predict/stream"]["post"].is_object());
    let docs = get(&http, &server, "/docs").await.text().await.unwrap();
    assert!(docs.contains("fetch('/openapi.json')"), "{docs}");
    let metrics = get(&http, &server, "/metrics").await.text().await.unwrap();
    assert!(metrics.contains("amp_step_seconds_bucket"), "{metrics}");
    assert!(metrics.contains("amp_map_cache_total"));

    server.shutdown().await.unwrap();
}
