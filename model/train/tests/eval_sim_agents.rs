//! `amp-model eval --sim-agents` end to end on the sim-agents fixture: the model's rollouts and
//! the simple sim agents scored side by side with intervals, the noise fitted on a tuning file,
//! and the model's submission written as an official one.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point

use std::process::Command;

use amp_network::{AmpNetwork, Anchors, weights};
use amp_scene::config::AmpConfig;
use amp_test_kit::data;
use amp_womd::sim_agents::submission::read_sim_agents_submission;
use burn::prelude::*;

#[test]
fn eval_sim_agents_scores_the_model_next_to_the_baselines() {
    let dir = tempfile::tempdir().unwrap();
    let config = AmpConfig::tiny();
    let device = Device::flex();
    device.seed(3);
    let model = dir.path().join("tiny.ampw");
    weights::save(
        &AmpNetwork::new(&config, &Anchors::spread(&config), &device),
        &model,
    )
    .unwrap();
    let scenarios = data("womd/sim_agents/scenarios.tfrecord");
    let out = dir.path().join("eval");
    let status = Command::new(env!("CARGO_BIN_EXE_amp-model"))
        .args(["eval", "--sim-agents", "--independent", "--every", "4"])
        .args(["--rollouts", "2", "--bootstrap", "40", "--seed", "1"])
        .arg("--model")
        .arg(&model)
        .arg("--scenarios")
        .arg(&scenarios)
        .arg("--tune-noise")
        .arg(&scenarios)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&status.stderr);
    assert!(status.status.success(), "{stderr}");
    assert_eq!(
        stderr.matches("noise fit:").count(),
        25,
        "the whole grid is tried: {stderr}"
    );

    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("sim_agents.json")).unwrap())
            .unwrap();
    assert_eq!(report["scenarios"], 2);
    let names: Vec<&str> = report["methods"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m["name"].as_str().unwrap())
        .collect();
    assert_eq!(
        names,
        [
            "amp",
            "amp_independent",
            "cv_noise",
            "ctrv_noise",
            "log_noise"
        ]
    );
    let realism = |m: usize| &report["methods"][m]["figures"][0];
    for m in 0..names.len() {
        let figure = realism(m);
        assert_eq!(figure["name"], "realism");
        let mean = figure["mean"].as_f64().unwrap();
        let (low, high) = (
            figure["interval"]["low"].as_f64().unwrap(),
            figure["interval"]["high"].as_f64().unwrap(),
        );
        assert!(
            low <= mean && mean <= high && (0.0..1.0).contains(&mean),
            "{figure}"
        );
        assert_eq!(figure["minus_model"].is_null(), m == 0, "{figure}");
    }
    let logged = realism(4)["mean"].as_f64().unwrap();
    assert!(
        logged > realism(2)["mean"].as_f64().unwrap()
            && logged > realism(0)["mean"].as_f64().unwrap(),
        "the logged future is the upper reference"
    );

    let submission = read_sim_agents_submission(&out.join("amp.binproto")).unwrap();
    assert_eq!(submission.unique_method_name(), "amp");
    assert_eq!(submission.scenario_rollouts.len(), 2);
    assert!(
        submission
            .scenario_rollouts
            .iter()
            .all(|s| s.joint_scenes.len() == 2)
    );
}
