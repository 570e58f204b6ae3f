//! Bearer tokens on both ports (`--api-keys`): a call without a valid token is refused with 401
//! / UNAUTHENTICATED, the probes stay open, and each tenant's uploaded maps are its own (another
//! tenant can neither use, replace nor delete them).

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point

use amp_proto::amp::v1 as pb;
use amp_server::RunningServer;
use amp_test_kit::server::{by_map_id, grpc, http_url, request, server};
use serde_json::Value;

const ALPHA: &str = "alpha-token";
const BETA: &str = "beta-token";

/// SHA-256 digests of the two tokens, as `sha256sum` prints them.
const KEYS: &str = "# tenant digest\n\
    alpha a336d9b1d8b8647875238537ca5087b0ea335afd2032936aecdffc3e4b13f720\n\
    beta 863d63c0bd3a94bfca84ed2063a7355a226faff82ca50b90158bf183aa1a9e61\n";

async fn secured(extra: &[&str]) -> (RunningServer, tempfile::TempDir, tempfile::TempDir) {
    let keys = tempfile::tempdir().unwrap();
    let path = keys.path().join("keys");
    std::fs::write(&path, KEYS).unwrap();
    let mut flags = vec![format!("--api-keys={}", path.display())];
    flags.extend(extra.iter().map(|f| (*f).to_owned()));
    let flags: Vec<&str> = flags.iter().map(String::as_str).collect();
    let (server, dir) = server(&flags).await;
    (server, dir, keys)
}

fn call(
    http: &reqwest::Client,
    method: reqwest::Method,
    server: &RunningServer,
    path: &str,
    token: Option<&str>,
) -> reqwest::RequestBuilder {
    let builder = http.request(method, http_url(server, path));
    match token {
        Some(token) => builder.bearer_auth(token),
        None => builder,
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn calls_without_a_valid_token_are_refused_on_both_ports() {
    let (server, _dir, _keys) = secured(&[]).await;
    let http = reqwest::Client::new();
    let body = request(1, 1);
    for token in [None, Some("wrong"), Some("")] {
        let r = call(&http, reqwest::Method::POST, &server, "/v1/predict", token)
            .json(&body)
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 401, "token {token:?}");
        assert_eq!(r.headers()["www-authenticate"], "Bearer");
        // The body was never read: the connection closes, and says so, so the next call
        // opens a new one instead of failing on this one.
        assert_eq!(r.headers()["connection"], "close");
        let error: Value = r.json().await.unwrap();
        assert_eq!(error["error"]["code"], "UNAUTHENTICATED");
    }
    for open in ["/health", "/ready", "/"] {
        let r = call(&http, reqwest::Method::GET, &server, open, None)
            .send()
            .await
            .unwrap();
        assert_eq!(
            r.status(),
            200,
            "{open} is open (the probes, the viewer's page)"
        );
    }
    // Only those paths exactly: the viewer's data and everything else need the token.
    for closed in [
        "/metrics",
        "/v1/examples",
        "/v1/examples/readme",
        "/healthz",
        "/readyz",
    ] {
        let r = call(&http, reqwest::Method::GET, &server, closed, None)
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 401, "{closed} needs a token");
    }

    let mut client = grpc(&server).await;
    let status = client.predict(body.clone()).await.unwrap_err();
    assert_eq!(status.code(), tonic::Code::Unauthenticated);
    let mut with_token = tonic::Request::new(body);
    with_token
        .metadata_mut()
        .insert("authorization", format!("Bearer {ALPHA}").parse().unwrap());
    let prediction = client.predict(with_token).await.unwrap().into_inner();
    assert_eq!(prediction.agents.len(), 1);
    server.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_tenant_cannot_use_replace_or_delete_another_tenants_map() {
    let (server, _dir, _keys) = secured(&[]).await;
    let http = reqwest::Client::new();
    let mut scene = request(2, 2);
    let map = by_map_id(&mut scene, "shared-name");
    let put = |token: &'static str, map: &pb::Map| {
        call(
            &http,
            reqwest::Method::PUT,
            &server,
            "/v1/maps/shared-name",
            Some(token),
        )
        .json(map)
        .send()
    };
    let predict = |token: &'static str| {
        call(
            &http,
            reqwest::Method::POST,
            &server,
            "/v1/predict",
            Some(token),
        )
        .json(&scene)
        .send()
    };
    let delete = |token: &'static str| {
        call(
            &http,
            reqwest::Method::DELETE,
            &server,
            "/v1/maps/shared-name",
            Some(token),
        )
        .send()
    };

    assert_eq!(put(ALPHA, &map).await.unwrap().status(), 200);
    assert_eq!(predict(ALPHA).await.unwrap().status(), 200);
    assert_eq!(
        predict(BETA).await.unwrap().status(),
        404,
        "beta used alpha's map"
    );
    assert_eq!(
        delete(BETA).await.unwrap().status(),
        404,
        "beta deleted alpha's map"
    );
    assert_eq!(predict(ALPHA).await.unwrap().status(), 200);

    // Beta's map of the same name is beta's; alpha deleting its own leaves beta's.
    let mut other = map.clone();
    other.polylines.truncate(3);
    let stored: Value = put(BETA, &other).await.unwrap().json().await.unwrap();
    let alpha_again: Value = put(ALPHA, &map).await.unwrap().json().await.unwrap();
    assert_ne!(
        stored["tokens"], alpha_again["tokens"],
        "the two tenants' maps differ"
    );
    assert_eq!(delete(ALPHA).await.unwrap().status(), 200);
    assert_eq!(predict(ALPHA).await.unwrap().status(), 404);
    assert_eq!(predict(BETA).await.unwrap().status(), 200);
    server.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn metrics_move_to_the_admin_port_without_a_token() {
    let (server, _dir, _keys) = secured(&["--admin-addr=127.0.0.1:0"]).await;
    let admin = server.admin_addr.expect("an admin port was asked for");
    let http = reqwest::Client::new();
    let scraped = http
        .get(format!("http://{admin}/metrics"))
        .send()
        .await
        .unwrap();
    assert_eq!(scraped.status(), 200);
    assert!(scraped.text().await.unwrap().contains("amp_"));
    let api = call(
        &http,
        reqwest::Method::GET,
        &server,
        "/metrics",
        Some(ALPHA),
    )
    .send()
    .await
    .unwrap();
    assert_eq!(api.status(), 404, "metrics left the API port");
    let predict = http
        .post(format!("http://{admin}/v1/predict"))
        .json(&request(1, 1))
        .send()
        .await
        .unwrap();
    assert_eq!(predict.status(), 404, "the admin port serves no API");
    server.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_client_library_sends_its_token() {
    let (server, _dir, _keys) = secured(&[]).await;
    let endpoint = amp_test_kit::server::grpc_endpoint(&server);
    let config = |token: Option<&str>| amp_client::ClientConfig {
        token: token.map(str::to_owned),
        ..amp_client::ClientConfig::new([endpoint.clone()])
    };
    let with = amp_client::Client::connect(config(Some(BETA)))
        .await
        .unwrap();
    let prediction = with.predict(request(5, 1)).await.unwrap();
    assert_eq!(prediction.agents.len(), 1);
    let without = amp_client::Client::connect(config(None)).await.unwrap();
    let refused = without.predict(request(5, 1)).await.unwrap_err();
    assert_eq!(refused.code(), Some(tonic::Code::Unauthenticated));
    let unsendable = amp_client::Client::connect(config(Some("line\nbreak"))).await;
    assert!(matches!(unsendable, Err(amp_client::ClientError::Token)));
    server.shutdown().await.unwrap();
}

async fn preflight(
    http: &reqwest::Client,
    server: &RunningServer,
    origin: &str,
) -> reqwest::Response {
    http.request(reqwest::Method::OPTIONS, http_url(server, "/v1/predict"))
        .header("origin", origin)
        .header("access-control-request-method", "POST")
        .header(
            "access-control-request-headers",
            "authorization,content-type",
        )
        .send()
        .await
        .unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn browsers_may_call_cross_origin_only_from_the_configured_origins() {
    let http = reqwest::Client::new();
    let (closed, _dir, _keys) = secured(&[]).await;
    let denied = preflight(&http, &closed, "https://viewer.example").await;
    assert!(
        denied
            .headers()
            .get("access-control-allow-origin")
            .is_none(),
        "no origin is allowed unless configured"
    );
    closed.shutdown().await.unwrap();

    let (open, _dir, _keys) = secured(&["--cors-origins=https://viewer.example"]).await;
    let allowed = preflight(&http, &open, "https://viewer.example").await;
    assert_eq!(allowed.status(), 200, "the preflight needs no token");
    assert_eq!(
        allowed.headers()["access-control-allow-origin"],
        "https://viewer.example"
    );
    let headers = allowed.headers()["access-control-allow-headers"]
        .to_str()
        .unwrap()
        .to_ascii_lowercase();
    assert!(headers.contains("authorization"), "{headers}");
    let other = preflight(&http, &open, "https://evil.example").await;
    assert!(other.headers().get("access-control-allow-origin").is_none());
    let call = http
        .post(http_url(&open, "/v1/predict"))
        .header("origin", "https://viewer.example")
        .bearer_auth(ALPHA)
        .json(&request(6, 1))
        .send()
        .await
        .unwrap();
    assert_eq!(call.status(), 200);
    assert_eq!(
        call.headers()["access-control-allow-origin"],
        "https://viewer.example"
    );
    open.shutdown().await.unwrap();

    let error = amp_test_kit::server::start_error(&["--cors-origins=viewer.example/path"]).await;
    assert!(error.contains("--cors-origins"), "{error}");
}
