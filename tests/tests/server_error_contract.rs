//! The error contract at the edges the handlers do not see: bodies and messages the protocol
//! layers refuse before any handler runs (malformed, truncated, oversized), values that do not
//! fit their JSON field, and a malformed `grpc-timeout`. Client mistakes are INVALID_ARGUMENT or
//! RESOURCE_EXHAUSTED (never INTERNAL) and 4xx JSON errors that name the field.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point

use amp_proto::amp::v1::{self as pb, motion_predictor_client::MotionPredictorClient};
use amp_test_kit::server::{grpc, grpc_frame as frame, http_url, raw_grpc, request, server};
use prost::Message;
use serde_json::Value;

const INVALID_ARGUMENT: i32 = 3;
const RESOURCE_EXHAUSTED: i32 = 8;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn grpc_refusals_before_the_handler_are_client_errors() {
    let (server, _dir) = server(&["--max-request-bytes=32768"]).await;

    // The raw path reaches the handler: a request without a scene fails validation.
    let empty = frame(&[], 0);
    let (status, message) = raw_grpc(&server, empty, &[]).await;
    assert_eq!(status, INVALID_ARGUMENT, "{message}");
    assert!(message.contains("scene"), "{message}");

    let garbage = [0xff, 0xff, 0xff, 0x0f, 0x01];
    let (status, message) = raw_grpc(&server, frame(&garbage, garbage.len()), &[]).await;
    assert_eq!(status, INVALID_ARGUMENT, "malformed protobuf: {message}");

    let mut small = request(1, 1);
    small.scene.as_mut().unwrap().map_source = None;
    let whole = small.encode_to_vec();
    assert!(whole.len() < 32768, "{}", whole.len());
    let half = &whole[..whole.len() / 2];
    let (status, message) = raw_grpc(&server, frame(half, half.len()), &[]).await;
    assert_eq!(status, INVALID_ARGUMENT, "truncated message: {message}");
    let (status, message) = raw_grpc(&server, frame(half, whole.len()), &[]).await;
    assert_eq!(status, INVALID_ARGUMENT, "truncated frame: {message}");

    let mut big = request(2, 3);
    let agents = big.scene.as_ref().unwrap().agents.clone();
    for copy in 1..10 {
        big.scene
            .as_mut()
            .unwrap()
            .agents
            .extend(agents.iter().map(|a| {
                let mut a = a.clone();
                a.id += 1000 * copy;
                a
            }));
    }
    let big = big.encode_to_vec();
    assert!(big.len() > 32768, "{}", big.len());
    let (status, message) = raw_grpc(&server, frame(&big, big.len()), &[]).await;
    assert_eq!(status, RESOURCE_EXHAUSTED, "oversized: {message}");

    for timeout in ["abc", "5", "123456789S", "10x", "-1S"] {
        let (status, message) = raw_grpc(
            &server,
            frame(&whole, whole.len()),
            &[("grpc-timeout", timeout)],
        )
        .await;
        assert_eq!(
            status, INVALID_ARGUMENT,
            "grpc-timeout {timeout}: {message}"
        );
        assert!(message.contains("grpc-timeout"), "{message}");
    }
    server.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn http_refusals_are_json_errors_naming_the_field_and_the_limit() {
    let (server, _dir) = server(&["--max-request-bytes=32768"]).await;
    let http = reqwest::Client::new();
    let post = |content_type: Option<&str>, body: Vec<u8>| {
        let mut post = http.post(http_url(&server, "/v1/predict")).body(body);
        if let Some(content_type) = content_type {
            post = post.header("content-type", content_type);
        }
        async move { post.send().await.unwrap() }
    };
    const JSON: Option<&str> = Some("application/json");
    let error = |r: reqwest::Response| async move { r.json::<Value>().await.unwrap() };

    let r = post(JSON, vec![b' '; 40_000]).await;
    assert_eq!(r.status(), 413);
    let body = error(r).await;
    assert_eq!(body["error"]["code"], "RESOURCE_EXHAUSTED", "{body}");
    assert!(
        body["error"]["message"].as_str().unwrap().contains("32768"),
        "{body}"
    );

    let mut small = request(1, 1);
    small.scene.as_mut().unwrap().map_source = None;
    let valid = serde_json::to_value(&small).unwrap();
    let with_options = |options: Value| {
        let mut bad = valid.clone();
        bad["options"] = options;
        serde_json::to_vec(&bad).unwrap()
    };
    for horizon in [serde_json::json!(-1), serde_json::json!(1u64 << 40)] {
        let r = post(
            JSON,
            with_options(serde_json::json!({ "horizonTokens": horizon })),
        )
        .await;
        assert_eq!(r.status(), 400, "horizon {horizon}");
        let body = error(r).await;
        assert_eq!(body["error"]["field"], "options.horizonTokens", "{body}");
        assert!(
            !body["error"]["message"]
                .as_str()
                .unwrap()
                .contains("untagged"),
            "{body}"
        );
    }
    // Only JSON and protobuf are read: a cross-origin form or text/plain post must not predict.
    let valid_bytes = serde_json::to_vec(&valid).unwrap();
    for content_type in [
        Some("text/plain"),
        Some("application/x-www-form-urlencoded"),
        None,
    ] {
        let r = post(content_type, valid_bytes.clone()).await;
        assert_eq!(r.status(), 415, "{content_type:?}");
        let body = error(r).await;
        assert_eq!(body["error"]["code"], "INVALID_ARGUMENT", "{body}");
    }
    let charset = post(Some("application/json; charset=utf-8"), valid_bytes).await;
    assert_ne!(charset.status(), 415, "JSON with a charset is JSON");

    // A field of the wrong type names its path as written.
    let r = post(
        JSON,
        with_options(serde_json::json!({ "horizon_tokens": "soon" })),
    )
    .await;
    assert_eq!(r.status(), 400);
    let body = error(r).await;
    assert_eq!(body["error"]["field"], "options.horizonTokens", "{body}");
    assert_eq!(body["error"]["code"], "INVALID_ARGUMENT", "{body}");
    server.shutdown().await.unwrap();
}

/// An error answer's envelope, checked whole: `{"error": {"code", "status", "message",
/// "field"}}` with `status`, `code`, and a message that says `says`.
async fn envelope(r: reqwest::Response, status: u16, code: &str, says: &str) -> Value {
    assert_eq!(r.status(), status, "{says}");
    assert_eq!(r.headers()["content-type"], "application/json", "{says}");
    let body: Value = r.json().await.unwrap();
    assert_eq!(body["error"]["code"], code, "{body}");
    assert_eq!(body["error"]["status"], status, "{body}");
    let message = body["error"]["message"].as_str().unwrap();
    assert!(message.contains(says), "{body}");
    body
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_http_error_is_the_envelope_and_unknown_maps_are_not_found() {
    let (server, _dir) = server(&[]).await;
    let http = reqwest::Client::new();
    use reqwest::Method;
    for (method, path, status, code, says) in [
        (
            Method::GET,
            "/v1/nothing",
            404,
            "NOT_FOUND",
            "no route GET /v1/nothing",
        ),
        (
            Method::GET,
            "/v1/predict",
            405,
            "UNIMPLEMENTED",
            "/v1/predict does not take GET",
        ),
        (
            Method::DELETE,
            "/v1/model",
            405,
            "UNIMPLEMENTED",
            "/v1/model does not take DELETE",
        ),
        // Deleting a map that is not stored.
        (
            Method::DELETE,
            "/v1/maps/never-uploaded",
            404,
            "NOT_FOUND",
            "\"never-uploaded\"",
        ),
    ] {
        let r = http
            .request(method, http_url(&server, path))
            .send()
            .await
            .unwrap();
        envelope(r, status, code, says).await;
    }

    // The same on gRPC: NOT_FOUND; a stored map deletes once.
    let mut client = grpc(&server).await;
    let unknown = delete_map(&mut client, "never-uploaded").await.unwrap_err();
    assert_eq!(unknown.code(), tonic::Code::NotFound, "{unknown:?}");
    let mut scene = request(3, 1);
    let map = amp_test_kit::server::by_map_id(&mut scene, "stored");
    let map_id = "stored".to_owned();
    let stored = pb::PutMapRequest {
        map_id,
        map: Some(map),
    };
    client.put_map(stored).await.unwrap();
    assert!(delete_map(&mut client, "stored").await.unwrap().deleted);
    let again = delete_map(&mut client, "stored").await.unwrap_err();
    assert_eq!(again.code(), tonic::Code::NotFound, "deleted once only");

    // A validation error names the field as proto3 JSON does, however the request spelled it.
    let mut valid = serde_json::to_value(request(1, 1)).unwrap();
    for spelling in ["horizonTokens", "horizon_tokens"] {
        valid["options"] = serde_json::json!({ spelling: 10_000 });
        let r = http
            .post(http_url(&server, "/v1/predict"))
            .json(&valid)
            .send()
            .await
            .unwrap();
        let body = envelope(r, 422, "INVALID_ARGUMENT", "options.horizonTokens: ").await;
        assert_eq!(body["error"]["field"], "options.horizonTokens", "{body}");
    }
    server.shutdown().await.unwrap();
}

/// `DeleteMap` of map `id` over gRPC.
async fn delete_map(
    client: &mut MotionPredictorClient<tonic::transport::Channel>,
    id: &str,
) -> Result<pb::DeleteMapResponse, tonic::Status> {
    let map_id = id.to_owned();
    let answer = client.delete_map(pb::DeleteMapRequest { map_id }).await;
    answer.map(tonic::Response::into_inner)
}
