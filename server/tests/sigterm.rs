//! The real binary: under SIGTERM unready at once, new work refused, the in-flight stream
//! completes, exit status 0; its computing threads below the async workers (niced, or under
//! SCHED_IDLE with `--compute-idle`); under `kill -9`, the Rust and the Python clients'
//! sessions go on on another server; and its allocator's figures in `/metrics`.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point

use std::{
    io::{BufRead, BufReader},
    process::{Child, Command, Stdio},
    time::Duration,
};

use amp_network::{AmpNetwork, Anchors, weights};
use amp_proto::amp::v1::{self as pb, motion_predictor_client::MotionPredictorClient};
use amp_scene::{
    config::AmpConfig,
    synthetic::{SceneSize, womd_like_scene},
};
use burn::prelude::*;
use tonic::transport::Channel;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_drains_in_flight_streams_and_refuses_new_ones() {
    let (mut child, mut client, _dir, _, _) = start_server(&[]).await;
    let size = SceneSize {
        focal: 8,
        others: 32,
        polylines: 128,
    };
    let request = request(5, size, None);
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

/// A generated scene's request, decoding `horizon_tokens` (all when `None`).
fn request(seed: u64, size: SceneSize, horizon_tokens: Option<u32>) -> pb::PredictRequest {
    pb::PredictRequest {
        scene: Some(womd_like_scene(seed, size).to_proto()),
        options: horizon_tokens.map(|h| pb::PredictOptions {
            horizon_tokens: Some(h),
            ..Default::default()
        }),
    }
}

/// The binary serving a random `small` model on free ports: the child, a client of it, the
/// directory holding the model and the gRPC endpoint.
async fn start_server(
    flags: &[&str],
) -> (
    Child,
    MotionPredictorClient<Channel>,
    tempfile::TempDir,
    String,
    String,
) {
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
        .args(flags)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
    let ready = lines
        .by_ref()
        .map(Result::unwrap)
        .find(|l| l.contains("ready. gRPC on"))
        .unwrap();
    let after = |label: &str| {
        ready
            .split(label)
            .nth(1)
            .unwrap()
            .split([',', ' '])
            .next()
            .unwrap()
            .to_owned()
    };
    let (grpc_addr, http_addr) = (after("gRPC on "), after("HTTP on "));
    std::thread::spawn(move || for _ in lines {});
    let endpoint = format!("http://{grpc_addr}");
    let client = MotionPredictorClient::connect(endpoint.clone())
        .await
        .unwrap();
    (child, client, dir, endpoint, http_addr)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn metrics_report_the_allocators_live_and_resident_bytes() {
    use std::io::{Read, Write};
    let (mut child, _client, _dir, _, http) = start_server(&[]).await;
    let mut stream = std::net::TcpStream::connect(&http).unwrap();
    stream
        .write_all(b"GET /metrics HTTP/1.0\r\nHost: amp\r\n\r\n")
        .unwrap();
    let mut text = String::new();
    stream.read_to_string(&mut text).unwrap();
    let gauge = |name: &str| -> f64 {
        text.lines()
            .find_map(|l| l.strip_prefix(name)?.trim().parse().ok())
            .unwrap_or_else(|| panic!("{name} not in /metrics:\n{text}"))
    };
    let allocated = gauge("amp_allocator_allocated_bytes");
    let resident = gauge("amp_allocator_resident_bytes");
    gauge("amp_allocator_retained_bytes");
    // The loaded model's weights alone are megabytes, all of them in jemalloc's pages.
    assert!(
        allocated > 1e6 && allocated <= resident,
        "allocated {allocated}, resident {resident}"
    );
    child.kill().unwrap();
    child.wait().unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_session_goes_on_on_another_server_after_its_server_is_killed() {
    let (mut doomed, _c1, _d1, first, _) = start_server(&[]).await;
    let (mut other, _c2, _d2, second, _) = start_server(&[]).await;
    let config = amp_client::ClientConfig::new([first.clone(), second.clone()]);
    let client = amp_client::Client::connect(config).await.unwrap();
    let size = SceneSize {
        focal: 1,
        others: 5,
        polylines: 24,
    };
    let mut scene = womd_like_scene(3, size).to_proto();
    scene.focal_agent_ids.clear();
    let open = pb::OpenSessionRequest {
        scene: Some(scene),
        caller_agent_ids: Vec::new(),
        options: None,
    };
    let mut session = client.open_session(open).await.unwrap();
    assert_eq!(session.endpoint(), first);
    let mut last = Vec::new();
    for _ in 0..7 {
        last = session.tick(Vec::new()).await.unwrap().agents;
    }
    Command::new("kill")
        .args(["-KILL", &doomed.id().to_string()])
        .status()
        .unwrap();
    assert!(!doomed.wait().unwrap().success(), "killed, not exited");
    for t in 8..=15 {
        let answer = session.tick(Vec::new()).await.unwrap();
        assert_eq!(answer.tick, t, "the client numbers on");
        assert_eq!(answer.agents.len(), last.len());
        for (now, before) in answer.agents.iter().zip(&last) {
            let step = (now.x - before.x).hypot(now.y - before.y);
            assert!(
                step < 5.0,
                "tick {t}: agent {} jumped {step} m",
                now.agent_id
            );
        }
        last = answer.agents;
    }
    assert_eq!(session.reopened(), 1);
    assert_eq!(session.endpoint(), second);
    other.kill().unwrap();
    other.wait().unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_python_clients_session_goes_on_on_another_server_after_its_server_is_killed() {
    let (mut doomed, _c1, _d1, first, _) = start_server(&[]).await;
    let (mut other, _c2, _d2, second, _) = start_server(&[]).await;
    let script = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../tests/scripts/python_session_kill.py"
    );
    let out = Command::new("python3")
        .arg(script)
        .args([&first, &second].map(|e| e.trim_start_matches("http://")))
        .arg(doomed.id().to_string())
        .output()
        .expect("python3 runs (the README's test command installs it and the amp-serve client)");
    let text =
        String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{text}");
    assert!(
        text.contains("reopened once on the second server, ticks 8 to 15 answered"),
        "{text}"
    );
    assert!(!doomed.wait().unwrap().success(), "killed, not exited");
    other.kill().unwrap();
    other.wait().unwrap();
}

/// A thread's scheduling: its nice value and policy (`SCHED_OTHER` 0, `SCHED_IDLE` 5).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Scheduling {
    nice: i32,
    policy: u32,
}

const SCHED_OTHER: u32 = 0;
const SCHED_IDLE: u32 = 5;

/// The scheduling of each thread of process `pid`, by thread name.
fn thread_scheduling(pid: u32) -> Vec<(String, Scheduling)> {
    std::fs::read_dir(format!("/proc/{pid}/task"))
        .unwrap()
        .map(|task| {
            let task = task.unwrap().path();
            let name = std::fs::read_to_string(task.join("comm")).unwrap();
            let stat = std::fs::read_to_string(task.join("stat")).unwrap();
            // Fields after the parenthesised name start at the third; nice is the 19th and
            // the policy the 41st.
            let fields: Vec<&str> = stat
                .rsplit_once(')')
                .unwrap()
                .1
                .split_whitespace()
                .collect();
            let scheduling = Scheduling {
                nice: fields[16].parse().unwrap(),
                policy: fields[38].parse().unwrap(),
            };
            (name.trim().to_owned(), scheduling)
        })
        .collect()
}

/// The scheduling of `flags`' server's threads, by thread name, after one prediction (which
/// puts a request decoder, a blocking thread, to work as well).
async fn scheduling_with(flags: &[&str]) -> Vec<(String, Scheduling)> {
    let (mut child, mut client, _dir, _, _) = start_server(flags).await;
    let size = SceneSize {
        focal: 1,
        others: 4,
        polylines: 16,
    };
    client.predict(request(3, size, Some(1))).await.unwrap();
    let threads = thread_scheduling(child.id());
    child.kill().unwrap();
    child.wait().unwrap();
    threads
}

/// The scheduling of the threads whose names start with `prefix`.
fn of(threads: &[(String, Scheduling)], prefix: &str) -> Vec<Scheduling> {
    threads
        .iter()
        .filter(|(n, _)| n.starts_with(prefix))
        .map(|(_, s)| *s)
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn computing_threads_run_below_the_async_workers() {
    let threads = scheduling_with(&[]).await;
    let niced = Scheduling {
        nice: 10,
        policy: SCHED_OTHER,
    };
    let compute = of(&threads, "amp-compute-");
    assert!(!compute.is_empty(), "no amp-compute threads in {threads:?}");
    assert!(compute.iter().all(|&s| s == niced), "{threads:?}");
    assert_eq!(of(&threads, "amp-inference"), vec![niced], "{threads:?}");
    // Async workers stay at 0; the blocking thread that decoded the request is at 10.
    let tokio: Vec<i32> = of(&threads, "tokio-").iter().map(|s| s.nice).collect();
    assert!(tokio.contains(&0) && tokio.contains(&10), "{threads:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn compute_idle_puts_the_computing_threads_under_sched_idle() {
    let threads = scheduling_with(&["--compute-idle"]).await;
    let compute = of(&threads, "amp-compute-");
    assert!(!compute.is_empty(), "no amp-compute threads in {threads:?}");
    assert!(
        compute.iter().all(|s| s.policy == SCHED_IDLE),
        "{threads:?}"
    );
    let inference: Vec<u32> = of(&threads, "amp-inference")
        .iter()
        .map(|s| s.policy)
        .collect();
    assert_eq!(inference, vec![SCHED_IDLE], "{threads:?}");
    // Async workers stay as they were; the decoder's blocking thread is idle too.
    let tokio: Vec<u32> = of(&threads, "tokio-").iter().map(|s| s.policy).collect();
    assert!(
        tokio.contains(&SCHED_OTHER) && tokio.contains(&SCHED_IDLE),
        "{threads:?}"
    );
}
