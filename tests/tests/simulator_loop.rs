//! The simulator in the loop end to end: a SUMO city written by `amp_train::sumo::write_city`,
//! a real server, and `client/examples/sumo_in_the_loop.py` driving SUMO through TraCI and
//! calling the server every 0.5 s simulated; its report must show calls without errors and
//! predictions scored against what SUMO then did. And `client/examples/sumo_cosim.py`, SUMO
//! driving its ego among road users the model drives through a session, a short run of it.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point

use amp_test_kit::server as kit;

use std::{path::PathBuf, process::Command};

use amp_train::sumo::{SumoOptions, map::CentreLines, scenes::Cutting, write_city};
use serde_json::Value;

/// A SUMO city of 60 s of demand, checked written.
fn city() -> tempfile::TempDir {
    let city = tempfile::tempdir().unwrap();
    let options = SumoOptions {
        seed: 3,
        split: "city".into(),
        duration: 60.0,
        demand_per_minute: (90.0, 45.0),
        varied: false,
        centre_lines: CentreLines::default(),
        cutting: Cutting::default(),
        bin_dir: None,
    };
    write_city(&options, 0, city.path()).unwrap();
    for file in ["net.net.xml", "routes.rou.xml", "types.add.xml", "map.json"] {
        assert!(city.path().join(file).exists(), "{file} written");
    }
    city
}

/// Runs `client/examples/SCRIPT` with `args`; returns the last line it printed.
async fn example(script: &str, args: Vec<String>) -> String {
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../client/examples")
        .join(script);
    let out = tokio::task::spawn_blocking(move || {
        Command::new("python3").arg(script).args(&args).output()
    })
    .await
    .unwrap()
    .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "the example failed: {stderr}");
    let stdout = String::from_utf8(out.stdout).unwrap();
    stdout.lines().last().unwrap().to_owned()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_simulator_example_predicts_and_scores_a_sumo_city_online() {
    let city = city();
    let map: amp_proto::amp::v1::Map =
        serde_json::from_str(&std::fs::read_to_string(city.path().join("map.json")).unwrap())
            .unwrap();
    assert!(
        map.polylines.len() > 50,
        "a whole city: {} polylines",
        map.polylines.len()
    );

    let (server, _dir) = kit::server(&[]).await;
    let args = vec![
        format!("--city={}", city.path().display()),
        format!("--server=http://{}", server.http_addr),
        "--duration=40".to_owned(),
        "--warmup=15".to_owned(),
        "--json".to_owned(),
    ];
    let report: Value = serde_json::from_str(&example("sumo_in_the_loop.py", args).await).unwrap();
    let calls = report["calls"].as_u64().unwrap();
    assert!(calls >= 10, "one call per 0.5 s tick: {report}");
    assert_eq!(report["ticks"].as_u64().unwrap(), calls);
    assert_eq!(report["errors"].as_object().unwrap().len(), 0, "{report}");
    assert!(
        report["scored_predictions"].as_u64().unwrap() > 0,
        "{report}"
    );
    for key in ["min_ade_m", "min_fde_m", "constant_velocity_fde_m"] {
        let v = report[key].as_f64().unwrap();
        assert!(v.is_finite() && v >= 0.0, "{key}: {report}");
    }
    assert!(report["latency_ms"]["p50"].as_f64().unwrap() > 0.0);
    server.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_cosimulation_example_drives_sumo_traffic_through_a_session() {
    let city = city();
    let (server, _dir) = kit::server(&[]).await;
    let args = vec![
        format!("--city={}", city.path().display()),
        format!("--server={}", server.grpc_addr),
        "--duration=12".to_owned(),
        "--warmup=15".to_owned(),
        "--agents=8".to_owned(),
        "--json".to_owned(),
    ];
    let reports: Vec<Value> = serde_json::from_str(&example("sumo_cosim.py", args).await).unwrap();
    assert_eq!(
        reports.len(),
        2,
        "SUMO's run, then the model's: {reports:?}"
    );
    assert_eq!(reports[0]["driven_by"], "sumo");
    assert_eq!(reports[1]["driven_by"], "model");
    for report in &reports {
        assert_eq!(report["ticks"], 120, "{report}");
        assert_eq!(
            report["agents"], reports[0]["agents"],
            "the same agents in both runs"
        );
        for key in ["collided", "off_road"] {
            let share = report[key].as_f64().unwrap();
            assert!((0.0..=1.0).contains(&share), "{key}: {report}");
        }
        let ego = report["ego_distance_m"].as_f64().unwrap();
        assert!(ego > 0.0, "the ego drove: {report}");
        assert!(report["ms_per_tick"]["p50"].as_f64().unwrap() > 0.0);
    }
    assert!(reports[0]["agents"].as_u64().unwrap() > 0, "{reports:?}");
    assert_eq!(reports[1]["reopened"], 0, "{reports:?}");
    // The city fills up during the run: road users come near the ego and join the session.
    assert!(reports[1]["joined"].as_u64().unwrap() > 0, "{reports:?}");
    assert!(reports[1]["left"].is_u64(), "{reports:?}");
    assert!(reports[1]["session_tick_ms"]["p50"].as_f64().unwrap() > 0.0);
    let metrics = reqwest::get(kit::http_url(&server, "/metrics"))
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    let answered = kit::metric(&metrics, "amp_session_ticks_total", "outcome=\"ok\"");
    assert_eq!(
        answered,
        Some(120.0),
        "every tick of the run through the session"
    );
    server.shutdown().await.unwrap();
}
