//! The real binary under SIGTERM: unready at once, new work refused, the in-flight stream
//! completes, exit status 0.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point

use std::{
    io::{BufRead, BufReader},
    process::{Command, Stdio},
    time::Duration,
};

use amp_network::{AmpNetwork, Anchors, weights};
use amp_proto::amp::v1::{self as pb, motion_predictor_client::MotionPredictorClient};
use amp_scene::{
    config::AmpConfig,
    synthetic::{SceneSize, womd_like_scene},
};
use burn::prelude::*;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_drains_in_flight_streams_and_refuses_new_ones() {
    let dir = tempfile::tempdir().unwrap();
    let config = AmpConfig::small();
    let network = AmpNetwork::new(&config, &Anchors::spread(&config), &Device::flex());
    let model = dir.path().join("small.ampw");
    weights::save(&network, &model).unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_amp-server"))
        .args([
            &format!("--model={}", model.display()),
            "--grpc-addr=127.0.0.1:0",
            "--http-addr=127.0.0.1:0",
        ])
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
    let ready = lines
        .by_ref()
        .map(Result::unwrap)
        .find(|l| l.contains("ready. gRPC on"))
        .unwrap();
    let grpc_addr = ready
        .split("gRPC on ")
        .nth(1)
        .unwrap()
        .split(',')
        .next()
        .unwrap()
        .to_owned();
    std::thread::spawn(move || for _ in lines {});
    let mut client = MotionPredictorClient::connect(format!("http://{grpc_addr}"))
        .await
        .unwrap();
    let scene = womd_like_scene(
        5,
        SceneSize {
            focal: 8,
            others: 32,
            polylines: 128,
        },
    );
    let request = pb::PredictRequest {
        scene: Some(scene.to_proto()),
        options: None,
    };
    let mut stream = client
        .predict_stream(request.clone())
        .await
        .unwrap()
        .into_inner();
    assert!(
        stream.message().await.unwrap().is_some(),
        "the first step arrived"
    );

    Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;
    let refused = client.predict(request.clone()).await.unwrap_err();
    assert_eq!(refused.code(), tonic::Code::Unavailable, "{refused:?}");

    let mut steps = 1;
    let mut finished = false;
    while let Some(item) = stream.message().await.unwrap() {
        match item.event.unwrap() {
            pb::predict_stream_response::Event::Step(_) => steps += 1,
            pb::predict_stream_response::Event::Prediction(p) => {
                assert_eq!(p.agents.len(), 8);
                finished = true;
            }
        }
    }
    assert_eq!(
        (steps, finished),
        (16, true),
        "the in-flight stream ran to completion"
    );
    let status = child.wait().unwrap();
    assert!(status.success(), "exit status {status}");
}
