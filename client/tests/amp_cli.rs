//! The `amp` binary against a real server on loopback: `info`, `predict` (unary and stream,
//! JSON), `rollout`, `put-map`, `session` (both loops), a short `amp load` run whose counts
//! add up, and precise errors.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point

use amp_test_kit::server as kit;

use std::{path::PathBuf, process::Command};

use amp_proto::amp::v1 as pb;
use serde_json::Value;

fn scenarios() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/data/womd/real6/scenarios.tfrecord")
}

/// Runs `amp` with `args` against `endpoint`; returns (success, stdout, stderr).
fn amp(endpoint: &str, args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_amp"))
        .arg(format!("--endpoint={endpoint}"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8(out.stdout).unwrap(),
        String::from_utf8(out.stderr).unwrap(),
    )
}

/// `command FILE_FLAG FILE rest...`.
fn with_file<'a>(
    command: &'a str,
    file_flag: &'a str,
    file: &'a str,
    rest: &[&'a str],
) -> Vec<&'a str> {
    let mut args = vec![command, file_flag, file];
    args.extend_from_slice(rest);
    args
}

/// `command` for scenario 2 of the real file, then `flags`.
fn third<'a>(command: &'a str, file: &'a str, flags: &[&'a str]) -> Vec<&'a str> {
    with_file(
        command,
        "--scenario",
        file,
        &[&["--index", "2"], flags].concat(),
    )
}

async fn blocking(endpoint: &str, args: &[&str]) -> (bool, String, String) {
    let endpoint = endpoint.to_owned();
    let args: Vec<String> = args.iter().map(|a| (*a).to_owned()).collect();
    tokio::task::spawn_blocking(move || {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        amp(&endpoint, &args)
    })
    .await
    .unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn predict_info_and_put_map_work_and_errors_are_precise() {
    let (server, _dir) = kit::server(&[]).await;
    let endpoint = kit::grpc_endpoint(&server);
    let file = scenarios().display().to_string();

    let (ok, out, err) = blocking(&endpoint, &["info", "--json"]).await;
    assert!(ok, "{err}");
    let info: pb::ModelInfo = serde_json::from_str(&out).unwrap();
    assert_eq!(
        info.modes as usize,
        amp_scene::config::AmpConfig::tiny().modes
    );

    let (ok, out, err) = blocking(&endpoint, &third("predict", &file, &["--json"])).await;
    assert!(ok, "{err}");
    let unary: pb::Prediction = serde_json::from_str(out.trim()).unwrap();
    assert!(!unary.agents.is_empty());
    assert!(unary.agents.iter().all(|a| a.trajectories.len() == 6));

    let (ok, out, err) = blocking(
        &endpoint,
        &third(
            "predict",
            &file,
            &["--stream", "--json", "--horizon-tokens", "4"],
        ),
    )
    .await;
    assert!(ok, "{err}");
    let lines: Vec<Value> = out
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 5, "4 steps, then the prediction");
    assert!(
        lines[..4]
            .iter()
            .all(|l| l.get("tEnd").is_some() && l.get("agents").is_some())
    );
    let short: pb::Prediction = serde_json::from_value(lines[4].clone()).unwrap();
    assert!(
        short.agents[0].trajectories[0].states.len() == 20,
        "4 tokens of 5 states"
    );

    // --joint A,B: B is not focal in the file; the CLI makes it so and the pair comes back.
    let scene = amp_client::requests_from_file(&scenarios(), None).unwrap()[2]
        .scene
        .clone()
        .unwrap();
    let first = scene.focal_agent_ids[0];
    let second = scene
        .agents
        .iter()
        .find(|a| {
            !scene.focal_agent_ids.contains(&a.id)
                && a.r#type == pb::AgentType::Vehicle as i32
                && a.history[10].valid
        })
        .unwrap()
        .id;
    let pair = format!("{first},{second}");
    let (ok, out, err) = blocking(
        &endpoint,
        &third(
            "predict",
            &file,
            &["--joint", &pair, "--json", "--horizon-tokens", "2"],
        ),
    )
    .await;
    assert!(ok, "{err}");
    let joint: pb::Prediction = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(joint.agents.len(), scene.focal_agent_ids.len() + 1);
    let asked = joint.joint[0].pair.unwrap();
    assert_eq!(
        [asked.first_agent_id, asked.second_agent_id],
        [first, second]
    );
    assert_eq!(joint.joint[0].trajectories.len(), 6);
    let (ok, out, err) = blocking(&endpoint, &third("predict", &file, &["--joint", &pair])).await;
    assert!(ok, "{err}");
    assert!(out.contains(&format!("joint {first} + {second}")), "{out}");

    let (ok, out, err) = blocking(&endpoint, &third("put-map", &file, &["--id", "city-2"])).await;
    assert!(ok, "{err}");
    assert!(out.contains("map city-2 stored"), "{out}");
    let (ok, out, err) = blocking(
        &endpoint,
        &third("predict", &file, &["--map-id", "city-2", "--json"]),
    )
    .await;
    assert!(ok, "{err}");
    let by_id: pb::Prediction = serde_json::from_str(out.trim()).unwrap();
    assert!(
        kit::difference(&unary, &by_id) < 1e-9,
        "a stored map predicts like the inline one"
    );

    let twice = format!("{first},{first}");
    for (endpoint, args, needles) in [
        (
            endpoint.as_str(),
            vec!["predict", "--scenario", &file, "--index", "99"],
            vec!["--index 99 is out of range", "6 scenarios"],
        ),
        (
            endpoint.as_str(),
            vec!["predict", "--scenario", &file, "--horizon-tokens", "40"],
            vec!["InvalidArgument", "16"],
        ),
        (
            endpoint.as_str(),
            vec!["predict", "--scenario", &file, "--joint", "7"],
            vec!["--joint", "expected two agent ids as A,B"],
        ),
        (
            endpoint.as_str(),
            third("predict", &file, &["--joint", &twice]),
            vec!["InvalidArgument", "options.joint[0].second_agent_id"],
        ),
        (
            "http://127.0.0.1:1",
            vec!["--retries=1", "info"],
            vec!["Unavailable"],
        ),
        (
            endpoint.as_str(),
            vec!["--connections", "0", "info"],
            vec!["--connections", "0 is not in 1..=1024"],
        ),
    ] {
        let (ok, _, err) = blocking(endpoint, &args).await;
        assert!(
            !ok && needles.iter().all(|n| err.contains(n)),
            "{args:?}: {err}"
        );
    }
    server.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rollouts_stream_every_token_and_bad_options_are_named() {
    let (server, _dir) = kit::server(&[]).await;
    let endpoint = kit::grpc_endpoint(&server);
    let file = scenarios().display().to_string();
    let flags = [
        "--stream",
        "--json",
        "--rollouts",
        "2",
        "--horizon-tokens",
        "3",
        "--seed",
        "9",
    ];
    let (ok, out, err) = blocking(&endpoint, &third("rollout", &file, &flags)).await;
    assert!(ok, "{err}");
    let lines: Vec<&str> = out.lines().collect();
    assert_eq!(lines.len(), 4, "3 steps, then the rollouts");
    let step: pb::RolloutStep = serde_json::from_str(lines[0]).unwrap();
    assert_eq!(step.rollouts.len(), 2);
    let result: pb::RolloutResult = serde_json::from_str(lines[3]).unwrap();
    assert_eq!(result.rollouts.len(), 2);
    assert!(result.rollouts[0].agents.len() > 1, "every drivable agent");
    assert!(
        result.rollouts[1]
            .agents
            .iter()
            .all(|a| a.states.len() == 15)
    );
    let (ok, out, err) = blocking(&endpoint, &third("rollout", &file, &flags[1..])).await;
    assert!(ok, "{err}");
    let unary: pb::RolloutResult = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(
        unary.rollouts[1].agents[0].states, result.rollouts[1].agents[0].states,
        "the seed decides the rollouts"
    );
    let first = result.rollouts[0].agents[0].agent_id.to_string();
    let (ok, out, err) = blocking(
        &endpoint,
        &third("rollout", &file, &["--rollouts", "1", "--agents", &first]),
    )
    .await;
    assert!(ok && out.contains("1 agents x 80 states"), "{out}{err}");
    for (flags, needles) in [
        (
            vec!["--rollouts", "0"],
            vec!["InvalidArgument", "options.rollouts"],
        ),
        (
            vec!["--temperature", "0"],
            vec!["InvalidArgument", "options.temperature"],
        ),
        (
            vec!["--agents=-5"],
            vec!["InvalidArgument", "scene.focal_agent_ids[0]"],
        ),
    ] {
        let (ok, _, err) = blocking(&endpoint, &third("rollout", &file, &flags)).await;
        assert!(
            !ok && needles.iter().all(|n| err.contains(n)),
            "{flags:?}: {err}"
        );
    }
    server.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sessions_tick_every_tick_and_so_does_the_stateless_loop() {
    let (server, _dir) = kit::server(&[]).await;
    let endpoint = kit::grpc_endpoint(&server);
    let file = scenarios().display().to_string();
    let pid = std::process::id().to_string();
    let run = |extra: &'static [&'static str]| {
        let mut flags = vec!["--ticks", "12", "--hz", "0", "--json", "--server-pid", &pid];
        flags.extend_from_slice(extra);
        third("session", &file, &flags)
    };
    let (ok, out, err) = blocking(&endpoint, &run(&["--sessions", "2"])).await;
    assert!(ok, "{err}");
    let report: Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(report["mode"], "session");
    assert_eq!(report["ticks_answered"], 24, "{report}");
    assert_eq!(report["errors"], 0);
    assert_eq!(
        report["on_boundary_ms"]["count"], 4,
        "ticks 5 and 10 of each session"
    );
    assert_eq!(report["off_boundary_ms"]["count"], 20);
    assert!(report["server_cpu_ms_per_tick"].as_f64().unwrap() > 0.0);
    let (ok, out, err) = blocking(&endpoint, &run(&["--stateless"])).await;
    assert!(ok, "{err}");
    let report: Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(report["mode"], "stateless");
    assert_eq!(report["ticks_answered"], 12);
    assert_eq!(
        report["on_boundary_ms"]["count"], 12,
        "every tick runs the model"
    );
    let (ok, _, err) = blocking(&endpoint, &third("session", &file, &["--drive=-5"])).await;
    assert!(!ok && err.contains("--drive -5"), "{err}");
    server.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_short_load_run_has_no_errors_and_its_counts_add_up() {
    let (server, _dir) = kit::server(&[]).await;
    let endpoint = kit::grpc_endpoint(&server);
    let file = scenarios().display().to_string();
    let (ok, out, err) = blocking(
        &endpoint,
        &with_file(
            "load",
            "--scenarios",
            &file,
            &["--rate", "2", "--duration", "3", "--json"],
        ),
    )
    .await;
    assert!(ok, "{err}");
    let report: Value = serde_json::from_str(&out).unwrap();
    let count = |k: &str| report[k].as_u64().unwrap();
    assert!(count("sent") >= 1, "{report}");
    assert_eq!(count("failed"), 0, "{report}");
    assert_eq!(count("sent"), count("ok") + count("failed"));
    assert_eq!(report["errors"].as_object().unwrap().len(), 0);
    assert_eq!(report["latency_ms"]["count"].as_u64().unwrap(), count("ok"));
    assert_eq!(
        report["first_step_ms"]["count"].as_u64().unwrap(),
        count("ok")
    );
    assert_eq!(
        report["inter_step_ms"]["count"].as_u64().unwrap(),
        15 * count("ok"),
        "15 gaps between 16 steps per prediction"
    );
    let p50 = |k: &str| report[k]["p50"].as_f64().unwrap();
    assert!(
        p50("latency_ms") >= p50("first_step_ms"),
        "a prediction ends after its first step"
    );

    // Three connections for three callers: the counts are the same as over one.
    let flags = [
        "--connections",
        "3",
        "--every",
        "2",
        "--concurrency",
        "3",
        "--requests",
        "6",
        "--json",
    ];
    let (ok, out, err) =
        blocking(&endpoint, &with_file("load", "--scenarios", &file, &flags)).await;
    assert!(ok, "{err}");
    let report: Value = serde_json::from_str(&out).unwrap();
    assert_eq!(
        (report["sent"].as_u64(), report["ok"].as_u64()),
        (Some(6), Some(6))
    );

    // Rollout calls, timed the same way: 3 tokens, so 2 gaps each.
    let flags = [
        "--rollouts",
        "2",
        "--horizon-tokens",
        "3",
        "--concurrency",
        "2",
        "--requests",
        "4",
        "--json",
    ];
    let (ok, out, err) =
        blocking(&endpoint, &with_file("load", "--scenarios", &file, &flags)).await;
    assert!(ok, "{err}");
    let report: Value = serde_json::from_str(&out).unwrap();
    assert_eq!(
        (report["sent"].as_u64(), report["ok"].as_u64()),
        (Some(4), Some(4)),
        "{report}"
    );
    assert_eq!(report["inter_step_ms"]["count"].as_u64(), Some(8));

    // Two simulators ticking at 4 Hz for 2 s send a tick each per period, no more.
    let flags = [
        "--concurrency",
        "2",
        "--tick-hz",
        "4",
        "--horizon-tokens",
        "2",
        "--duration",
        "2",
        "--json",
    ];
    let (ok, out, err) =
        blocking(&endpoint, &with_file("load", "--scenarios", &file, &flags)).await;
    assert!(ok, "{err}");
    let report: Value = serde_json::from_str(&out).unwrap();
    let sent = report["sent"].as_u64().unwrap();
    assert!((2..=2 * 4 * 2).contains(&sent), "{report}");
    assert_eq!(report["ok"].as_u64(), Some(sent), "{report}");
    assert_eq!(report["tick_hz"].as_f64(), Some(4.0));

    for (flag, message) in [
        ("--rate=-1", "--rate must be a positive"),
        ("--tick-hz=0", "--tick-hz must be from 0.001 to 1000"),
        ("--tick-hz=1e-300", "--tick-hz must be from 0.001 to 1000"),
        ("--tick-hz=NaN", "--tick-hz must be from 0.001 to 1000"),
    ] {
        let (ok, _, err) =
            blocking(&endpoint, &with_file("load", "--scenarios", &file, &[flag])).await;
        assert!(!ok && err.contains(message), "{err}");
    }
    server.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_reader_that_stops_early_ends_amp_quietly() {
    let (server, _dir) = kit::server(&[]).await;
    let endpoint = kit::grpc_endpoint(&server);
    let file = scenarios().display().to_string();
    let args = third("predict", &file, &["--json"]);
    let (ok, whole, err) = blocking(&endpoint, &args).await;
    assert!(ok, "{err}");
    // More than a pipe holds (64 KiB on Linux), so the writes after the reader left fail.
    assert!(whole.len() > 128 * 1024, "{} bytes", whole.len());

    let args: Vec<String> = args.iter().map(|a| (*a).to_owned()).collect();
    let out = tokio::task::spawn_blocking(move || {
        use std::io::Read;
        let mut child = Command::new(env!("CARGO_BIN_EXE_amp"))
            .arg(format!("--endpoint={endpoint}"))
            .args(&args)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let mut head = [0u8; 100];
        child.stdout.take().unwrap().read_exact(&mut head).unwrap();
        child.wait_with_output().unwrap()
    })
    .await
    .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{:?}: {stderr}", out.status);
    assert!(stderr.is_empty(), "{stderr}");
    server.shutdown().await.unwrap();
}
