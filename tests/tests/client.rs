//! The client library against real servers on loopback: unary and stream agree, a restarted
//! server is found again by retries (with its map re-uploaded), calls are balanced over two
//! servers and over the connections to each, and a full queue's RESOURCE_EXHAUSTED is retried
//! after its Retry-After.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point

use std::time::Duration;

use amp_client::{Client, ClientConfig, RetryPolicy, StreamEvent, requests_from_file};
use amp_proto::amp::v1 as pb;
use amp_test_kit::server::{by_map_id, difference, grpc_endpoint, request, seeded_server, server};
use futures::StreamExt;

fn config(endpoints: &[String]) -> ClientConfig {
    ClientConfig {
        retry: RetryPolicy {
            max_attempts: 40,
            initial_backoff: Duration::from_millis(20),
            max_backoff: Duration::from_millis(200),
        },
        ..ClientConfig::new(endpoints.iter().cloned())
    }
}

/// Whether two predictions are the same (modes kept and states within 1e-9 m); unlike
/// `difference`, answers for predictions that differ in their modes too.
fn same(a: &pb::Prediction, b: &pb::Prediction) -> bool {
    a.agents.len() == b.agents.len()
        && a.agents.iter().zip(&b.agents).all(|(x, y)| {
            x.trajectories.len() == y.trajectories.len()
                && x.trajectories.iter().zip(&y.trajectories).all(|(s, t)| {
                    s.mode == t.mode
                        && s.states
                            .iter()
                            .zip(&t.states)
                            .all(|(p, q)| (p.x - q.x).abs() < 1e-9 && (p.y - q.y).abs() < 1e-9)
                })
        })
}

async fn collect(stream: amp_client::PredictionStream) -> (usize, pb::Prediction) {
    let events: Vec<StreamEvent> = stream.map(Result::unwrap).collect().await;
    let steps = events
        .iter()
        .take_while(|e| matches!(e, StreamEvent::Step(_)))
        .count();
    assert_eq!(steps + 1, events.len(), "steps, then only the prediction");
    let Some(StreamEvent::Prediction(prediction)) = events.last().cloned() else {
        panic!("the stream ends with the prediction");
    };
    (steps, prediction)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn unary_and_stream_agree_and_real_scenarios_are_predicted() {
    let (server, _dir) = server(&[]).await;
    let client = Client::connect(config(&[grpc_endpoint(&server)]))
        .await
        .unwrap();
    let request = request(3, 2);
    let unary = client.predict(request.clone()).await.unwrap();
    let (steps, streamed) = collect(client.predict_stream(request).await.unwrap()).await;
    assert_eq!(steps, 16);
    assert!(difference(&unary, &streamed) < 1e-9);

    let file = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/data/womd/real6/scenarios.tfrecord");
    let scenes = requests_from_file(&file, None).unwrap();
    assert_eq!(scenes.len(), 6);
    let prediction = client.predict(scenes[0].clone()).await.unwrap();
    let focal = scenes[0].scene.as_ref().unwrap().focal_agent_ids.clone();
    let predicted: Vec<i32> = prediction.agents.iter().map(|a| a.agent_id).collect();
    assert_eq!(predicted, focal, "every track to predict, in order");

    let info = client.model_info().await.unwrap();
    let tiny = amp_scene::config::AmpConfig::tiny();
    assert_eq!(
        (info.modes as usize, info.max_horizon_tokens as usize),
        (tiny.modes, tiny.future_tokens)
    );

    let bad = pb::PredictRequest {
        scene: None,
        options: None,
    };
    let error = client.predict(bad).await.unwrap_err();
    assert_eq!(error.code(), Some(tonic::Code::InvalidArgument), "{error}");
    server.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn retries_find_a_restarted_server_and_put_its_map_again() {
    let (first, _dir) = server(&[]).await;
    let address = first.grpc_addr.to_string();
    let client = Client::connect(config(&[grpc_endpoint(&first)]))
        .await
        .unwrap();
    let mut by_id = request(4, 2);
    let map = by_map_id(&mut by_id, "city-1");
    client.put_map("city-1", map).await.unwrap();
    let before = client.predict(by_id.clone()).await.unwrap();
    first.shutdown().await.unwrap();

    // The call starts while nothing listens; the server comes back on the same port without
    // the map, and the client retries, uploads the map again and gets its answer.
    let pending = tokio::spawn({
        let client = client.clone();
        let by_id = by_id.clone();
        async move { client.predict(by_id).await }
    });
    tokio::time::sleep(Duration::from_millis(400)).await;
    assert!(
        !pending.is_finished(),
        "nothing answers while the server is down"
    );
    let (second, _dir2) = seeded_server(7, &address, &[]).await;
    let after = pending.await.unwrap().unwrap();
    assert!(
        difference(&before, &after) < 1e-9,
        "same model, same answer"
    );
    second.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn calls_are_balanced_over_two_servers() {
    // Different weights, so each answer tells which server gave it.
    let (a, _da) = seeded_server(7, "127.0.0.1:0", &[]).await;
    let (b, _db) = seeded_server(8, "127.0.0.1:0", &[]).await;
    let request = request(5, 1);
    let alone = |server: &amp_server::RunningServer| {
        let (endpoint, request) = (grpc_endpoint(server), request.clone());
        async move {
            let client = Client::connect(config(&[endpoint])).await.unwrap();
            client.predict(request).await.unwrap()
        }
    };
    let (alone_a, alone_b) = (alone(&a).await, alone(&b).await);
    assert!(!same(&alone_a, &alone_b), "the servers differ");

    let both = Client::connect(ClientConfig {
        connections: 2,
        ..config(&[grpc_endpoint(&a), grpc_endpoint(&b)])
    })
    .await
    .unwrap();
    let (mut from_a, mut from_b) = (0, 0);
    for _ in 0..6 {
        let answer = both.predict(request.clone()).await.unwrap();
        if same(&answer, &alone_a) {
            from_a += 1;
        } else if same(&answer, &alone_b) {
            from_b += 1;
        } else {
            panic!("an answer from neither server");
        }
    }
    assert_eq!((from_a, from_b), (3, 3), "round-robin");
    for server in [&a, &b] {
        let port = grpc_endpoint(server)
            .rsplit(':')
            .next()
            .unwrap()
            .parse()
            .unwrap();
        eventually_connected(port, 2).await;
    }

    // One server down: every call still succeeds, on the other.
    b.shutdown().await.unwrap();
    for _ in 0..4 {
        let answer = both.predict(request.clone()).await.unwrap();
        assert!(same(&answer, &alone_a));
    }
    a.shutdown().await.unwrap();
}

/// Waits up to 5 s for exactly `expected` established connections to local `port` from this
/// machine (`/proc/net/tcp*`, client ends only: their remote port is `port`).
async fn eventually_connected(port: u16, expected: usize) {
    let count = || {
        ["/proc/net/tcp", "/proc/net/tcp6"]
            .iter()
            .filter_map(|table| std::fs::read_to_string(table).ok())
            .flat_map(|text| text.lines().skip(1).map(str::to_owned).collect::<Vec<_>>())
            .filter(|line| {
                let fields: Vec<&str> = line.split_whitespace().collect();
                let remote_port = fields[2].rsplit(':').next().unwrap();
                u16::from_str_radix(remote_port, 16).unwrap() == port && fields[3] == "01"
            })
            .count()
    };
    let mut seen = count();
    for _ in 0..50 {
        if seen == expected {
            return;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
        seen = count();
    }
    panic!("{seen} connections to port {port}, expected {expected}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn no_connection_per_endpoint_is_refused() {
    let error = Client::connect(ClientConfig {
        connections: 0,
        ..ClientConfig::new(["http://127.0.0.1:1"])
    })
    .await
    .unwrap_err();
    assert!(
        matches!(error, amp_client::ClientError::NoConnection),
        "{error}"
    );
    assert!(
        error.to_string().contains("connections per endpoint"),
        "{error}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_full_queue_is_retried_after_retry_after_and_every_call_completes() {
    let (server, _dir) = server(&["--queue-capacity=1", "--retry-after-s=1"]).await;
    let patient = Client::connect(ClientConfig {
        retry: RetryPolicy {
            max_attempts: 30,
            initial_backoff: Duration::from_millis(10),
            max_backoff: Duration::from_secs(1),
        },
        ..ClientConfig::new([grpc_endpoint(&server)])
    })
    .await
    .unwrap();
    let impatient = Client::connect(ClientConfig {
        retry: RetryPolicy {
            max_attempts: 1,
            ..RetryPolicy::default()
        },
        ..ClientConfig::new([grpc_endpoint(&server)])
    })
    .await
    .unwrap();
    // One burst of 32 calls, alternating between the two clients: the queue of 1 cannot hold
    // them, so both see refusals; the patient ones retry until all are answered.
    let calls: Vec<_> = (0..32u64)
        .map(|seed| {
            let client = if seed % 2 == 0 { &patient } else { &impatient }.clone();
            tokio::spawn(async move { client.predict(request(seed, 4)).await })
        })
        .collect();
    let mut refused = 0;
    for (seed, call) in calls.into_iter().enumerate() {
        match (seed % 2, call.await.unwrap()) {
            (0, answer) => assert_eq!(answer.unwrap().agents.len(), 4, "patient call {seed}"),
            (_, Ok(answer)) => assert_eq!(answer.agents.len(), 4),
            (_, Err(error)) => {
                assert_eq!(
                    error.code(),
                    Some(tonic::Code::ResourceExhausted),
                    "{error}"
                );
                refused += 1;
            }
        }
    }
    assert!(refused > 0, "the burst overflowed the queue");
    server.shutdown().await.unwrap();
}
