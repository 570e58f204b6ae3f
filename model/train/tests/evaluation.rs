//! Evaluation on real scenarios with a random `tiny` network: every track to predict gets six
//! 8 s trajectories in both flavours, the submission scores, and the picture is well-formed SVG;
//! closed-loop rollouts (cached and re-encoded) make a valid sim-agents submission, and
//! `amp-model eval --sim-agents` scores them next to the simple sim agents.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point

use amp_network::{AmpNetwork, Anchors};
use amp_scene::config::AmpConfig;
use amp_test_kit::data;
use amp_train::evaluation::{
    Decoding, Predicted, predict_scenarios, render::render_svg, to_joint_submission, to_submission,
};
use amp_womd::{
    metrics::{MetricsConfig, compute_metrics},
    read_scenarios,
};
use burn::prelude::*;

/// Held by each test for its whole run: the device's random generator is the process's, so
/// tests that seed it and then draw from it (alone they always pass) must not interleave.
static SEEDED: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// A random tiny network, seeded, and the real scenarios with official metric outputs; the
/// guard keeps the other seeding tests out until it is dropped.
fn network_and_scenarios(
    seed: u64,
) -> (
    std::sync::MutexGuard<'static, ()>,
    AmpConfig,
    AmpNetwork,
    Device,
    Vec<amp_womd::pb::Scenario>,
) {
    let guard = SEEDED
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    let config = AmpConfig::tiny();
    let device = Device::flex();
    device.seed(seed);
    let network = AmpNetwork::new(&config, &Anchors::spread(&config), &device);
    let scenarios = read_scenarios(&data("womd/metrics/real/scenarios.tfrecord")).unwrap();
    (guard, config, network, device, scenarios)
}

#[test]
fn predictions_cover_every_target_score_and_render() {
    let (_seeded, config, network, device, scenarios) = network_and_scenarios(2);
    let mut seen = Vec::new();
    let decoding = Decoding {
        batch: 2,
        decode_modes: usize::MAX,
        joint_rollout: None,
    };
    let predictions = predict_scenarios(&network, &device, &scenarios, decoding, &mut |n| {
        seen.push(n)
    })
    .unwrap();
    assert_eq!(seen, vec![2]);
    assert_eq!(predictions.len(), scenarios.len());
    for (scenario, prediction) in scenarios.iter().zip(&predictions) {
        assert_eq!(prediction.scenario_id, scenario.scenario_id());
        assert!(prediction.joint.is_empty(), "no joint rollout asked for");
        assert_eq!(prediction.objects.len(), scenario.tracks_to_predict.len());
        for object in &prediction.objects {
            for set in [&object.fused, &object.independent] {
                assert_eq!(set.len(), 6);
                assert!(
                    set.iter()
                        .all(|(_, states)| states.len() == config.future_steps())
                );
                let total: f32 = set.iter().map(|(p, _)| p).sum();
                assert!((total - 1.0).abs() < 1e-4, "probabilities sum to {total}");
            }
        }
        let svg = render_svg(scenario, prediction);
        let doc = roxmltree::Document::parse(&svg).unwrap();
        let red = doc
            .descendants()
            .filter(|n| n.has_tag_name("polyline") && n.attribute("stroke") == Some("#d62728"))
            .count();
        assert_eq!(red, 6 * prediction.objects.len());
    }
    for output in [Predicted::Served, Predicted::FirstToken, Predicted::OneShot] {
        let submission = to_submission(&predictions, "test", output);
        let report = compute_metrics(&MetricsConfig::challenge(), &scenarios, &submission).unwrap();
        assert!(report.metrics["TYPE_VEHICLE_15"].min_fde > 0.0);
    }
}

#[test]
fn pruned_one_shot_predictions_are_the_kept_modes_first_long_predictions() {
    use amp_network::engine::{DecodeRequest, Engine};
    use amp_scene::{PolylineChunking, tokens::SceneTokens};
    let (_seeded, config, network, device, scenarios) = network_and_scenarios(3);
    let scenarios = &scenarios[..1];
    let decoding = Decoding {
        batch: 1,
        decode_modes: 6,
        joint_rollout: None,
    };
    let predictions =
        predict_scenarios(&network, &device, scenarios, decoding, &mut |_| {}).unwrap();

    let chunking = PolylineChunking {
        max_points: config.map_points,
        ..PolylineChunking::default()
    };
    let scene = amp_womd::scenario_to_scene(&scenarios[0], &chunking).unwrap();
    let tokens = SceneTokens::new(&scene, &scene.map, &config);
    let engine = Engine::new(&network, device.clone());
    let request = DecodeRequest::new(&config, &tokens, config.future_tokens).with_decode_modes(6);
    let (state, first) = engine.prefill(&[request]).unwrap().remove(0);
    for (a, object) in predictions[0].objects.iter().enumerate() {
        // Six candidates for six trajectories: NMS keeps them all, whatever the order.
        let mut expected: Vec<[f32; 2]> = first.agents[a]
            .iter()
            .map(|m| {
                let end = state.long_prediction(a, m.mode, 0).unwrap().last().unwrap();
                [end.x as f32, end.y as f32]
            })
            .collect();
        let mut got: Vec<[f32; 2]> = object
            .independent
            .iter()
            .map(|(_, states)| *states.last().unwrap())
            .collect();
        expected.sort_by(|p, q| p[0].total_cmp(&q[0]));
        got.sort_by(|p, q| p[0].total_cmp(&q[0]));
        for (e, g) in expected.iter().zip(&got) {
            assert!(
                (e[0] - g[0]).abs() < 1e-3 && (e[1] - g[1]).abs() < 1e-3,
                "{e:?} vs {g:?}"
            );
        }
    }
}

#[test]
fn the_models_predictions_of_a_pair_combine_into_scored_joint_modes() {
    use amp_womd::{
        joint::{JointRule, joint_of_marginal},
        pb,
    };
    let (_seeded, _, network, device, _) = network_and_scenarios(3);
    let scenarios: Vec<_> = read_scenarios(&data("womd/metrics/joint/scenarios.tfrecord"))
        .unwrap()
        .into_iter()
        .step_by(12)
        .collect();
    let decoding = Decoding {
        batch: 2,
        decode_modes: usize::MAX,
        joint_rollout: Some(12),
    };
    let predictions =
        predict_scenarios(&network, &device, &scenarios, decoding, &mut |_| {}).unwrap();
    // The joint rollout: 6 scored joint futures of the pair per scenario, scored jointly.
    let rollout = to_joint_submission(&predictions, "joint_rollout_test");
    assert_eq!(rollout.scenario_predictions.len(), scenarios.len());
    for (scenario, prediction) in rollout.scenario_predictions.iter().zip(&predictions) {
        let Some(pb::challenge_scenario_predictions::PredictionSet::JointPrediction(joint)) =
            &scenario.prediction_set
        else {
            panic!("a joint prediction per pair");
        };
        assert_eq!(joint.joint_trajectories.len(), 6);
        let total: f32 = joint
            .joint_trajectories
            .iter()
            .map(|t| t.confidence())
            .sum();
        assert!((total - 1.0).abs() < 1e-5, "{total}");
        for mode in &joint.joint_trajectories {
            let ids: Vec<i32> = mode.trajectories.iter().map(|t| t.object_id()).collect();
            let pair: Vec<i32> = prediction.objects[..2]
                .iter()
                .map(|o| o.object_id)
                .collect();
            assert_eq!(ids, pair);
        }
    }
    let scored = compute_metrics(&MetricsConfig::challenge(), &scenarios, &rollout).unwrap();
    assert_eq!(scored.num_scenarios, scenarios.len());
    let marginal = to_submission(&predictions, "test", Predicted::Served);
    let joint = joint_of_marginal(&marginal, &scenarios, JointRule::Product, "joint_test");
    for (single, combined) in marginal
        .scenario_predictions
        .iter()
        .zip(&joint.scenario_predictions)
    {
        let (
            Some(pb::challenge_scenario_predictions::PredictionSet::SinglePredictions(single)),
            Some(pb::challenge_scenario_predictions::PredictionSet::JointPrediction(combined)),
        ) = (&single.prediction_set, &combined.prediction_set)
        else {
            panic!("single in, joint out");
        };
        assert_eq!(single.predictions.len(), 2, "the pair");
        assert_eq!(combined.joint_trajectories.len(), 6);
        // The best joint mode is the pair's best modes together, scored by their product.
        let best: Vec<f32> = single
            .predictions
            .iter()
            .map(|p| {
                p.trajectories
                    .iter()
                    .map(|t| t.confidence())
                    .fold(0.0, f32::max)
            })
            .collect();
        let top = &combined.joint_trajectories[0];
        assert!((top.confidence() - best[0] * best[1]).abs() < 1e-6);
        for (object, prediction) in top.trajectories.iter().zip(&single.predictions) {
            assert_eq!(object.object_id, prediction.object_id);
        }
    }
    let report = compute_metrics(&MetricsConfig::challenge(), &scenarios, &joint).unwrap();
    assert_eq!(report.num_scenarios, scenarios.len());
    assert!(report.metrics.values().any(|b| b.min_fde > 0.0));
}

#[test]
fn closed_loop_rollouts_are_a_valid_sim_agents_submission() {
    use amp_train::evaluation::rollouts::{RolloutMode, RolloutSettings, rollout_scenarios};
    use amp_womd::sim_agents::{SimAgentsConfig, compute_sim_agents_metrics, simulated_tracks};
    let (_guard, _, network, device, _) = network_and_scenarios(17);
    // The fixture's two real scenes: every agent valid now, a few of them of no model type.
    let scenarios: Vec<_> = read_scenarios(&data("womd/sim_agents/scenarios.tfrecord"))
        .unwrap()
        .split_off(6);
    let settings = RolloutSettings {
        rollouts: 3,
        seed: 4,
        temperature: 1.0,
        horizon: 16,
        batch: 2,
        mode: RolloutMode::Cached,
        window_tokens: 1,
    };
    let mut done = Vec::new();
    let rollouts = rollout_scenarios(&network, &device, &scenarios, settings, &mut |n| {
        done.push(n)
    })
    .unwrap();
    assert_eq!(done, [2]);
    for (scenario, scene) in scenarios.iter().zip(&rollouts) {
        assert_eq!(scene.scenario_id(), scenario.scenario_id());
        assert_eq!(scene.joint_scenes.len(), 3);
        let agents = simulated_tracks(scenario).len();
        assert!(
            scene
                .joint_scenes
                .iter()
                .all(|j| j.simulated_trajectories.len() == agents)
        );
        assert_ne!(
            scene.joint_scenes[0], scene.joint_scenes[1],
            "rollouts differ"
        );
    }
    let again =
        rollout_scenarios(&network, &device, &scenarios[1..], settings, &mut |_| {}).unwrap();
    assert_eq!(
        again[0], rollouts[1],
        "the seed decides the rollouts, not the batch"
    );
    let submission = amp_womd::pb::SimAgentsChallengeSubmission {
        scenario_rollouts: rollouts,
        ..Default::default()
    };
    let report =
        compute_sim_agents_metrics(&SimAgentsConfig::challenge_2025(), &scenarios, &submission)
            .unwrap();
    assert!(report.aggregate.metametric > 0.0 && report.aggregate.metametric < 1.0);
    let reencoded = rollout_scenarios(
        &network,
        &device,
        &scenarios,
        RolloutSettings {
            mode: RolloutMode::Reencoded,
            ..settings
        },
        &mut |_| {},
    )
    .unwrap();
    // How far apart two submissions' rollout `r` is over its first `steps` states.
    let apart = |a: &amp_womd::pb::ScenarioRollouts,
                 b: &amp_womd::pb::ScenarioRollouts,
                 r: usize,
                 steps: usize| {
        let leading = |s: &amp_womd::pb::ScenarioRollouts| -> Vec<f32> {
            s.joint_scenes[r]
                .simulated_trajectories
                .iter()
                .flat_map(|t| {
                    t.center_x[..steps]
                        .iter()
                        .chain(&t.center_y[..steps])
                        .copied()
                })
                .collect()
        };
        let (a, b) = (leading(a), leading(b));
        assert_eq!(a.len(), b.len());
        a.iter()
            .zip(&b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max)
    };
    // The first token is decoded from the same window with the same draw either way; later
    // ones from re-encoded windows with modes drawn again.
    for (cached, rebuilt) in submission.scenario_rollouts.iter().zip(&reencoded) {
        assert_eq!(rebuilt.joint_scenes.len(), 3);
        for r in 0..3 {
            let worst = apart(cached, rebuilt, r, 5);
            assert!(worst < 1e-3, "rollout {r}: first token {worst} m apart");
        }
        assert!(
            rebuilt.joint_scenes[0]
                .simulated_trajectories
                .iter()
                .all(|t| t.center_x.len() == 80 && t.center_x.iter().all(|x| x.is_finite()))
        );
    }
    // A window of the whole horizon is the cached rollout; one of 8 tokens is the cached
    // rollout up to its rebuild at 4 s (where a session would re-anchor).
    for (window_tokens, same_steps) in [(16, 80), (8, 40)] {
        let rebuilt = rollout_scenarios(
            &network,
            &device,
            &scenarios,
            RolloutSettings {
                mode: RolloutMode::Reencoded,
                window_tokens,
                ..settings
            },
            &mut |_| {},
        )
        .unwrap();
        for (cached, rebuilt) in submission.scenario_rollouts.iter().zip(&rebuilt) {
            for r in 0..3 {
                let worst = apart(cached, rebuilt, r, same_steps);
                assert!(
                    worst < 1e-3,
                    "window of {window_tokens} tokens, rollout {r}: {worst} m from the cached one in its first {same_steps} steps"
                );
            }
        }
    }
}

#[test]
fn eval_sim_agents_scores_the_model_next_to_the_baselines() {
    // `amp-model eval --sim-agents` end to end on the sim-agents fixture: the model's rollouts
    // and the simple sim agents scored side by side with intervals, the noise fitted on a
    // tuning file, and the model's submission written as an official one.
    let (_seeded, _, network, _, _) = network_and_scenarios(3);
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("tiny.ampw");
    amp_network::weights::save(&network, &model).unwrap();
    let scenarios = data("womd/sim_agents/scenarios.tfrecord");
    let out = dir.path().join("eval");
    let status = std::process::Command::new(env!("CARGO_BIN_EXE_amp-model"))
        .args(["eval", "--sim-agents", "--independent", "--every", "4"])
        .args(["--reencoded-every", "8"])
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
    // The noise kept is a tried pair of the highest realism the fit printed (4 decimals: any
    // pair printing that value).
    let tries: Vec<(f64, f64, f64)> = stderr
        .lines()
        .filter_map(|l| {
            let l = l.strip_prefix("noise fit: acceleration ")?;
            let (acceleration, rest) = l.split_once(", yaw rate ")?;
            let (yaw, realism) = rest.split_once(": realism ")?;
            Some((
                realism.parse::<f64>().ok()?,
                acceleration.parse::<f64>().ok()?,
                yaw.parse::<f64>().ok()?,
            ))
        })
        .collect();
    let best = tries.iter().map(|t| t.0).fold(f64::NEG_INFINITY, f64::max);
    let kept = (
        report["noise"][0].as_f64().unwrap(),
        report["noise"][1].as_f64().unwrap(),
    );
    assert!(
        tries.iter().any(|t| t.0 == best && (t.1, t.2) == kept),
        "kept {kept:?}, best printed {best}: {stderr}"
    );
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
            "amp_reencoded_8",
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
    let logged = realism(5)["mean"].as_f64().unwrap();
    assert!(
        logged > realism(3)["mean"].as_f64().unwrap()
            && logged > realism(0)["mean"].as_f64().unwrap(),
        "the logged future is the upper reference"
    );

    let submission =
        amp_womd::sim_agents::submission::read_sim_agents_submission(&out.join("amp.binproto"))
            .unwrap();
    assert_eq!(submission.unique_method_name(), "amp");
    assert_eq!(submission.scenario_rollouts.len(), 2);
    assert!(
        submission
            .scenario_rollouts
            .iter()
            .all(|s| s.joint_scenes.len() == 2)
    );
}
