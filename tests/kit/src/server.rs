//! A real server on loopback (random `tiny` weights, so predictions are quick) and the clients
//! the end-to-end tests talk to it with.

use std::path::PathBuf;

use amp_network::{AmpNetwork, Anchors, weights};
use amp_proto::amp::v1::{self as pb, motion_predictor_client::MotionPredictorClient};
use amp_scene::{
    config::AmpConfig,
    synthetic::{SceneSize, womd_like_scene},
};
use amp_server::{RunningServer, config::ServerConfig, start};
use burn::prelude::*;
use clap::Parser;

/// A tiny random model file (the same weights for every call).
pub fn tiny_model(dir: &std::path::Path) -> PathBuf {
    seeded_tiny_model(dir, 7)
}

/// A tiny random model file with the weights of `seed`.
pub fn seeded_tiny_model(dir: &std::path::Path, seed: u64) -> PathBuf {
    let config = AmpConfig::tiny();
    let device = Device::flex();
    device.seed(seed);
    let network = AmpNetwork::new(&config, &Anchors::spread(&config), &device);
    let path = dir.join("tiny.ampw");
    weights::save(&network, &path).unwrap();
    path
}

/// Starts a server on free loopback ports with `extra` flags.
pub async fn server(extra: &[&str]) -> (RunningServer, tempfile::TempDir) {
    seeded_server(7, "127.0.0.1:0", extra).await
}

/// Starts a server with the tiny model of `seed`, gRPC on `grpc_addr`, HTTP on a free port.
pub async fn seeded_server(
    seed: u64,
    grpc_addr: &str,
    extra: &[&str],
) -> (RunningServer, tempfile::TempDir) {
    let (config, dir) = config(seed, grpc_addr, extra);
    (start(config).await.unwrap(), dir)
}

/// Why a server with `extra` flags (which parse) refuses to start.
pub async fn start_error(extra: &[&str]) -> String {
    let (config, _dir) = config(7, "127.0.0.1:0", extra);
    start(config).await.unwrap_err().to_string()
}

/// The flags of a server with the tiny model of `seed`, and the directory holding the model.
fn config(seed: u64, grpc_addr: &str, extra: &[&str]) -> (ServerConfig, tempfile::TempDir) {
    let dir = tempfile::tempdir().unwrap();
    let model = seeded_tiny_model(dir.path(), seed);
    let mut args = vec![
        "amp-server".to_owned(),
        format!("--model={}", model.display()),
        format!("--grpc-addr={grpc_addr}"),
        "--http-addr=127.0.0.1:0".to_owned(),
    ];
    args.extend(extra.iter().map(|s| (*s).to_owned()));
    (ServerConfig::try_parse_from(args).unwrap(), dir)
}

/// A generated scene as a request.
pub fn request(seed: u64, focal: usize) -> pb::PredictRequest {
    let scene = womd_like_scene(
        seed,
        SceneSize {
            focal,
            others: 12,
            polylines: 48,
        },
    );
    pb::PredictRequest {
        scene: Some(scene.to_proto()),
        options: None,
    }
}

/// The server's gRPC endpoint as a URL.
pub fn grpc_endpoint(server: &RunningServer) -> String {
    format!("http://{}", server.grpc_addr)
}

/// Takes the inline map out of `request` and names it `id` instead; returns the map.
pub fn by_map_id(request: &mut pb::PredictRequest, id: &str) -> pb::Map {
    let scene = request.scene.as_mut().expect("requests carry a scene");
    let Some(pb::scene::MapSource::Map(map)) = scene.map_source.take() else {
        panic!("generated scenes carry their map");
    };
    scene.map_source = Some(pb::scene::MapSource::MapId(id.to_owned()));
    map
}

/// A gRPC client of the server.
pub async fn grpc(server: &RunningServer) -> MotionPredictorClient<tonic::transport::Channel> {
    MotionPredictorClient::connect(grpc_endpoint(server))
        .await
        .unwrap()
}

/// One `Predict` call over raw HTTP/2 with `frame` as the whole request body (see
/// [`grpc_frame`]) and extra `headers`: the answer's `grpc-status` and `grpc-message` (spaces
/// decoded), which must come trailers-only, as every refusal before a handler does.
pub async fn raw_grpc(
    server: &RunningServer,
    frame: Vec<u8>,
    headers: &[(&str, &str)],
) -> (i32, String) {
    let client = reqwest::Client::builder()
        .http2_prior_knowledge()
        .build()
        .unwrap();
    let mut call = client
        .post(format!(
            "http://{}/amp.v1.MotionPredictor/Predict",
            server.grpc_addr
        ))
        .header("content-type", "application/grpc")
        .header("te", "trailers")
        .body(frame);
    for (name, value) in headers {
        call = call.header(*name, *value);
    }
    let response = call.send().await.unwrap();
    assert_eq!(response.status(), 200);
    let header = |name: &str| {
        response
            .headers()
            .get(name)
            .map(|v| v.to_str().unwrap().replace("%20", " "))
    };
    let status = header("grpc-status")
        .unwrap_or_else(|| panic!("no grpc-status among {:?}", response.headers()))
        .parse()
        .unwrap();
    (status, header("grpc-message").unwrap_or_default())
}

/// A gRPC length-prefixed message frame holding `message` but declaring `declared` bytes.
pub fn grpc_frame(message: &[u8], declared: usize) -> Vec<u8> {
    let mut frame = vec![0u8];
    frame.extend_from_slice(&(declared as u32).to_be_bytes());
    frame.extend_from_slice(message);
    frame
}

/// The URL of `path` on the server's HTTP port.
pub fn http_url(server: &RunningServer, path: &str) -> String {
    format!("http://{}{path}", server.http_addr)
}

/// The largest coordinate difference between two predictions (same agents, same modes).
pub fn difference(a: &pb::Prediction, b: &pb::Prediction) -> f64 {
    assert_eq!(a.agents.len(), b.agents.len());
    let mut worst = 0.0f64;
    for (x, y) in a.agents.iter().zip(&b.agents) {
        assert_eq!(x.agent_id, y.agent_id);
        assert_eq!(x.trajectories.len(), y.trajectories.len());
        for (s, t) in x.trajectories.iter().zip(&y.trajectories) {
            assert_eq!(s.mode, t.mode, "same modes kept");
            worst = worst.max(f64::from((s.probability - t.probability).abs()));
            for (p, q) in s.states.iter().zip(&t.states) {
                worst = worst.max((p.x - q.x).abs()).max((p.y - q.y).abs());
            }
        }
    }
    worst
}

/// Parses an SSE body into (event, data) pairs.
pub fn sse_events(body: &str) -> Vec<(String, String)> {
    body.split("\n\n")
        .filter(|block| !block.trim().is_empty())
        .map(|block| {
            let mut event = String::new();
            let mut data = String::new();
            for line in block.lines() {
                if let Some(v) = line.strip_prefix("event:") {
                    event = v.trim().to_owned();
                } else if let Some(v) = line.strip_prefix("data:") {
                    data.push_str(v.trim_start());
                }
            }
            (event, data)
        })
        .collect()
}

/// The value of a Prometheus sample line `name{labels} value` (labels matched as a substring).
pub fn metric(text: &str, name: &str, labels: &str) -> Option<f64> {
    text.lines()
        .filter(|l| !l.starts_with('#'))
        .find(|l| {
            l.starts_with(name) && l[name.len()..].starts_with(['{', ' ']) && l.contains(labels)
        })
        .and_then(|l| l.rsplit(' ').next())
        .and_then(|v| v.parse().ok())
}
