//! The served `Rollout` call: closed-loop rollouts of every simulated agent over gRPC (unary and
//! streamed) and HTTP (JSON and SSE), equal to `amp-model rollouts` on the same seed, the same
//! in a batch with other calls, and refused with the field and the limit when too large.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point

use amp_client::{Client, ClientConfig, RolloutEvent, rollout_from_scenario};
use amp_network::weights;
use amp_proto::amp::v1 as pb;
use amp_scene::PolylineChunking;
use amp_test_kit::{
    data::data,
    server::{grpc_endpoint, http_url, metric, request, server, sse_events},
};
use amp_train::evaluation::rollouts::{RolloutMode, RolloutSettings, rollout_scenarios};
use amp_womd::{read_scenarios, scenario_to_scene};
use burn::prelude::*;
use futures::StreamExt;

const ROLLOUTS: u32 = 3;
const SEED: u64 = 5;

/// One of the sim-agents fixture's real scenes: every agent valid now, some of no model type.
fn scenario() -> amp_womd::pb::Scenario {
    read_scenarios(&data("womd/sim_agents/scenarios.tfrecord"))
        .unwrap()
        .swap_remove(6)
}

fn rollout_request() -> pb::RolloutRequest {
    rollout_from_scenario(
        &scenario(),
        Some(pb::RolloutOptions {
            rollouts: Some(ROLLOUTS),
            seed: SEED,
            ..Default::default()
        }),
    )
    .unwrap()
}

async fn client(server: &amp_server::RunningServer) -> Client {
    Client::connect(ClientConfig::new([grpc_endpoint(server)]))
        .await
        .unwrap()
}

/// The largest position difference between two results' rollouts (same agents, same modes).
fn difference(a: &pb::RolloutResult, b: &pb::RolloutResult) -> f64 {
    assert_eq!(a.rollouts.len(), b.rollouts.len());
    let mut worst = 0.0f64;
    for (x, y) in a.rollouts.iter().zip(&b.rollouts) {
        assert_eq!(x.rollout, y.rollout);
        for (p, q) in x.agents.iter().zip(&y.agents) {
            assert_eq!((p.agent_id, p.mode), (q.agent_id, q.mode));
            assert_eq!(p.states.len(), q.states.len());
            for (s, t) in p.states.iter().zip(&q.states) {
                worst = worst.max((s.x - t.x).abs()).max((s.y - t.y).abs());
            }
        }
    }
    worst
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn served_rollouts_stream_each_token_and_equal_the_offline_rollouts() {
    let (server, dir) = server(&[]).await;
    let client = client(&server).await;
    let mut stream = client.rollout_stream(rollout_request()).await.unwrap();
    let mut steps = Vec::new();
    let mut result = None;
    while let Some(event) = stream.next().await {
        match event.unwrap() {
            RolloutEvent::Step(step) => steps.push(step),
            RolloutEvent::Result(r) => result = Some(r),
        }
    }
    let result = result.expect("the stream ends with the rollouts");
    assert_eq!(steps.len(), 16, "one step per token");
    assert_eq!(result.rollouts.len(), ROLLOUTS as usize);
    let agents = result.rollouts[0].agents.len();
    // Every drivable agent of the scene is simulated, in scene order, and no other.
    let scene = scenario_to_scene(&scenario(), &PolylineChunking::default()).unwrap();
    let drivable: Vec<i32> = scene
        .agents
        .iter()
        .filter(|a| a.is_drivable())
        .map(|a| a.id)
        .collect();
    for rollout in &result.rollouts {
        let ids: Vec<i32> = rollout.agents.iter().map(|a| a.agent_id).collect();
        assert_eq!(ids, drivable);
    }
    for (k, step) in steps.iter().enumerate() {
        assert_eq!(step.token_index as usize, k);
        assert!((step.t_end - 0.5 * (k + 1) as f32).abs() < 1e-6);
        for (r, rollout) in step.rollouts.iter().enumerate() {
            for (a, agent) in rollout.agents.iter().enumerate() {
                let whole = &result.rollouts[r].agents[a];
                assert_eq!((agent.agent_id, agent.mode), (whole.agent_id, whole.mode));
                assert_eq!(agent.states[..], whole.states[5 * k..5 * (k + 1)]);
            }
        }
    }

    // The same scene through `amp-model rollouts`' code, on the same weights and seed.
    let device = Device::flex();
    let network = weights::load(&dir.path().join("tiny.ampw"), &device).unwrap();
    let settings = RolloutSettings {
        rollouts: ROLLOUTS as usize,
        seed: SEED,
        temperature: 1.0,
        horizon: 16,
        batch: 1,
        mode: RolloutMode::Cached,
        window_tokens: 1,
    };
    let offline = rollout_scenarios(&network, &device, &[scenario()], settings, &mut |_| {})
        .unwrap()
        .remove(0);
    let mut compared = 0;
    for (served, joint) in result.rollouts.iter().zip(&offline.joint_scenes) {
        for agent in &served.agents {
            let track = joint
                .simulated_trajectories
                .iter()
                .find(|t| t.object_id() == agent.agent_id)
                .expect("the submission holds every simulated agent");
            for (k, state) in agent.states.iter().enumerate() {
                let (dx, dy) = (
                    state.x - f64::from(track.center_x[k]),
                    state.y - f64::from(track.center_y[k]),
                );
                assert!(dx.hypot(dy) < 1e-3, "agent {}: {dx}, {dy}", agent.agent_id);
                compared += 1;
            }
        }
    }
    assert_eq!(compared, ROLLOUTS as usize * agents * 80);

    // Alone and among predictions: the same rollouts. The predictions are sent once the
    // rollout has streamed its first step, and each streams 16 steps, so they decode in the
    // same batch as the rollout's remaining 15.
    let alone = client.rollout(rollout_request()).await.unwrap();
    assert!(difference(&alone, &result) < 1e-4);
    let mut stream = client.rollout_stream(rollout_request()).await.unwrap();
    let first = stream.next().await.unwrap().unwrap();
    assert!(matches!(first, RolloutEvent::Step(_)));
    let others: Vec<_> = (0..4)
        .map(|seed| {
            let client = client.clone();
            tokio::spawn(async move { client.predict(request(seed, 3)).await.unwrap() })
        })
        .collect();
    let mut mixed = None;
    while let Some(event) = stream.next().await {
        if let RolloutEvent::Result(r) = event.unwrap() {
            mixed = Some(r);
        }
    }
    for other in others {
        other.await.unwrap();
    }
    assert!(
        difference(&mixed.unwrap(), &result) < 1e-4,
        "the batch changes nothing"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rollouts_over_http_and_their_refusals_name_the_field_and_the_limit() {
    let (server, _dir) = server(&["--max-active-sequences=512"]).await;
    let http = reqwest::Client::new();
    let mut body: serde_json::Value = serde_json::to_value(rollout_request()).unwrap();
    body["options"]["rollouts"] = 2.into();
    body["options"]["horizonTokens"] = 3.into();
    let response = http
        .post(http_url(&server, "/v1/rollout/stream"))
        .json(&body)
        .send()
        .await
        .unwrap();
    assert_eq!(response.status(), 200);
    let events = sse_events(&response.text().await.unwrap());
    let names: Vec<&str> = events.iter().map(|(e, _)| e.as_str()).collect();
    assert_eq!(names, ["step", "step", "step", "rollout"]);
    let result: pb::RolloutResult = serde_json::from_str(&events[3].1).unwrap();
    assert_eq!(result.rollouts.len(), 2);
    assert!(
        result.rollouts[0]
            .agents
            .iter()
            .all(|a| a.states.len() == 15)
    );
    let unary: pb::RolloutResult = http
        .post(http_url(&server, "/v1/rollout"))
        .json(&body)
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert!(difference(&unary, &result) < 1e-4);
    // The documented example: the README's three agents, 4 rollouts.
    let example = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../server/examples/rollout.json"
    ))
    .unwrap();
    let example: pb::RolloutResult = http
        .post(http_url(&server, "/v1/rollout"))
        .header("content-type", "application/json")
        .body(example)
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(example.rollouts.len(), 4);
    assert!(example.rollouts.iter().all(|r| r.agents.len() == 3));

    let refused = |body: serde_json::Value| {
        let http = http.clone();
        let url = http_url(&server, "/v1/rollout");
        async move {
            let response = http.post(url).json(&body).send().await.unwrap();
            let status = response.status().as_u16();
            let error: serde_json::Value = response.json().await.unwrap();
            (status, error["error"].clone())
        }
    };
    let mut hostile = body.clone();
    hostile["options"]["rollouts"] = 65.into();
    let (status, error) = refused(hostile).await;
    assert_eq!(status, 422);
    assert_eq!(error["field"], "options.rollouts");
    assert!(error["message"].as_str().unwrap().contains("1..=64"));
    let mut hostile = body.clone();
    hostile["options"]["temperature"] = "NaN".into();
    let (status, error) = refused(hostile).await;
    assert_eq!(
        (status, error["field"].as_str()),
        (422, Some("options.temperature"))
    );
    let mut hostile = body.clone();
    hostile["scene"]["focalAgentIds"] = serde_json::json!([123_456_789]);
    let (status, error) = refused(hostile).await;
    assert_eq!(status, 422);
    assert_eq!(error["field"], "scene.focalAgentIds[0]");
    // 64 rollouts of every agent: more sequences than this server decodes at once.
    let mut large = body.clone();
    large["options"]["rollouts"] = 64.into();
    let (status, error) = refused(large).await;
    assert_eq!(status, 422);
    assert_eq!(error["field"], "options.rollouts");
    assert!(
        error["message"]
            .as_str()
            .unwrap()
            .contains("--max-active-sequences 512"),
        "{error}"
    );
    let info: serde_json::Value = http
        .get(http_url(&server, "/v1/model"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(info["limits"]["maxSimulatedAgents"], 128);
    let metrics = http
        .get(http_url(&server, "/metrics"))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    // This test's three queued calls, 2 + 2 + 4 rollouts (the other test of this binary may
    // add its own to the process's recorder, never take any away).
    assert!(
        metric(&metrics, "amp_rollouts_total", "").unwrap_or(0.0) >= 8.0,
        "the three calls' rollouts are counted"
    );
    assert!(metric(&metrics, "amp_rollout_sequences_count", "").unwrap_or(0.0) >= 3.0);
}
