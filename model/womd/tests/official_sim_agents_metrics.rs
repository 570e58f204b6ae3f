//! `amp_womd::sim_agents` against the outputs of the official Waymo `sim_agents_metrics` op
//! (waymo-open-dataset 1.6.7, 2025 configuration) on `../shared/data/womd/sim_agents/`.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point

use amp_test_kit::data;
use amp_womd::{
    pb, read_scenarios,
    sim_agents::{
        SimAgentMetrics, SimAgentsConfig, SimAgentsReport, compute_sim_agents_metrics,
        submission::read_sim_agents_submission,
    },
};
use serde_json::Value;

/// Per-field tolerance: float32 features decide histogram bins, so a value on a bin edge may
/// fall on the other side of it here.
const TOLERANCE: f32 = 2e-3;

fn fixture() -> (Vec<pb::Scenario>, pb::SimAgentsChallengeSubmission, Value) {
    let scenarios = read_scenarios(&data("womd/sim_agents/scenarios.tfrecord")).unwrap();
    let submission =
        read_sim_agents_submission(&data("womd/sim_agents/submission.binproto")).unwrap();
    let text = std::fs::read_to_string(data("womd/sim_agents/expected.json")).unwrap();
    (scenarios, submission, serde_json::from_str(&text).unwrap())
}

fn compute(
    scenarios: &[pb::Scenario],
    submission: &pb::SimAgentsChallengeSubmission,
) -> SimAgentsReport {
    compute_sim_agents_metrics(&SimAgentsConfig::challenge_2025(), scenarios, submission).unwrap()
}

/// Every field of `got` more than the tolerance away from `want`'s.
fn differences(label: &str, got: &[(&str, f32)], want: &Value) -> Vec<String> {
    got.iter()
        .filter_map(|(name, value)| {
            let official = want[*name]
                .as_f64()
                .unwrap_or_else(|| panic!("{label}: no {name}")) as f32;
            ((value - official).abs() > TOLERANCE)
                .then(|| format!("{label} {name}: computed {value}, official {official}"))
        })
        .collect()
}

#[test]
fn every_scenario_field_the_aggregate_and_the_buckets_match_the_official_op() {
    let (scenarios, submission, expected) = fixture();
    let report = compute(&scenarios, &submission);
    let official = expected["scenarios"].as_array().unwrap();
    assert_eq!(report.scenarios.len(), official.len());
    let mut failures = Vec::new();
    for (got, want) in report.scenarios.iter().zip(official) {
        assert_eq!(got.scenario_id, want["scenario_id"].as_str().unwrap());
        failures.extend(differences(&got.scenario_id, &got.fields(), want));
    }
    failures.extend(differences(
        "aggregate",
        &report.aggregate.fields(),
        &expected["aggregate"],
    ));
    let b = &report.buckets;
    let buckets = [
        ("realism_meta_metric", b.realism_meta_metric),
        ("kinematic_metrics", b.kinematic_metrics),
        ("interactive_metrics", b.interactive_metrics),
        ("map_based_metrics", b.map_based_metrics),
        ("min_ade", b.min_ade),
        ("simulated_collision_rate", b.simulated_collision_rate),
        ("simulated_offroad_rate", b.simulated_offroad_rate),
        (
            "simulated_traffic_light_violation_rate",
            b.simulated_traffic_light_violation_rate,
        ),
    ];
    failures.extend(differences("buckets", &buckets, &expected["buckets"]));
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn the_logged_future_scores_higher_than_wild_driving() {
    let (scenarios, submission, _) = fixture();
    let report = compute(&scenarios, &submission);
    let by_id = |id: &str| -> &SimAgentMetrics {
        report
            .scenarios
            .iter()
            .find(|s| s.scenario_id == id)
            .unwrap()
    };
    // The fixture's generators: sumo_000000 follows the log with noise, sumo_000004 is wild.
    assert!(by_id("sumo_000000").metametric > by_id("sumo_000004").metametric + 0.2);
    assert!(by_id("sumo_000000").min_average_displacement_error < 0.5);
}

#[test]
fn malformed_rollouts_are_refused_naming_the_field() {
    let (scenarios, submission, _) = fixture();
    let config = SimAgentsConfig::challenge_2025();
    let refused = |edit: &dyn Fn(&mut pb::SimAgentsChallengeSubmission)| {
        let mut bad = submission.clone();
        edit(&mut bad);
        compute_sim_agents_metrics(&config, &scenarios, &bad)
            .unwrap_err()
            .to_string()
    };
    let short = refused(&|s| {
        s.scenario_rollouts[0].joint_scenes[3].simulated_trajectories[1]
            .center_x
            .pop();
    });
    assert!(
        short.contains("joint_scenes[3]")
            && short.contains("simulated_trajectories[1].center_x has 79 values"),
        "{short}"
    );
    let nan = refused(&|s| {
        s.scenario_rollouts[1].joint_scenes[0].simulated_trajectories[0].heading[7] = f32::NAN;
    });
    assert!(nan.contains("heading[7] is not a finite number"), "{nan}");
    let missing = refused(&|s| {
        s.scenario_rollouts[0].joint_scenes[0]
            .simulated_trajectories
            .pop();
    });
    assert!(
        missing.contains("valid at the current step but not simulated"),
        "{missing}"
    );
    let twice = refused(&|s| {
        let first = s.scenario_rollouts[0].joint_scenes[0].simulated_trajectories[0].clone();
        s.scenario_rollouts[0].joint_scenes[0].simulated_trajectories[1] = first;
    });
    assert!(twice.contains("simulated twice"), "{twice}");
    let stranger = refused(&|s| {
        s.scenario_rollouts[0].joint_scenes[0].simulated_trajectories[0].object_id = Some(-77);
    });
    assert!(
        stranger.contains("object_id -77 is not an agent"),
        "{stranger}"
    );
    let empty = refused(&|s| s.scenario_rollouts[2].joint_scenes.clear());
    assert!(empty.contains("joint_scenes is empty"), "{empty}");
    let unknown = refused(&|s| s.scenario_rollouts[0].scenario_id = Some("nowhere".into()));
    assert!(
        unknown.contains("nowhere") && unknown.contains("not among the scenarios"),
        "{unknown}"
    );
}
