//! The simple sim agents: valid submissions, reproducible from their seed, and ranked as they
//! should be by the official metrics.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point

use amp_test_kit::data;
use amp_womd::{
    read_scenarios,
    sim_agents::{
        SimAgentsConfig,
        baseline::SimBaseline,
        compute_sim_agents_metrics,
        submission::{
            decode_sim_agents_submission, merge_sim_agents_submissions, write_sim_agents_submission,
        },
    },
};
use prost::Message;

const CV: SimBaseline = SimBaseline::ConstantVelocity {
    acceleration_sigma: 1.0,
    yaw_rate_sigma: 0.05,
};

#[test]
fn the_same_seed_gives_the_same_rollouts_and_another_seed_others() {
    let scenarios = read_scenarios(&data("womd/sim_agents/scenarios.tfrecord")).unwrap();
    let a = CV.submission(&scenarios[..2], 4, 7);
    assert_eq!(a, CV.submission(&scenarios[..2], 4, 7));
    // Alone or among other scenarios, a scenario's rollouts are the same.
    assert_eq!(a.scenario_rollouts[1], CV.rollouts(&scenarios[1], 4, 7));
    let b = CV.submission(&scenarios[..2], 4, 8);
    assert_ne!(
        a.scenario_rollouts[0].joint_scenes,
        b.scenario_rollouts[0].joint_scenes
    );
    let rollouts = &a.scenario_rollouts[0].joint_scenes;
    assert_ne!(rollouts[0], rollouts[1], "rollouts of one scenario differ");
}

#[test]
fn the_logged_future_outscores_constant_velocity_and_the_file_round_trips() {
    let scenarios = read_scenarios(&data("womd/sim_agents/scenarios.tfrecord")).unwrap();
    let config = SimAgentsConfig::challenge_2025();
    let score = |baseline: SimBaseline| {
        let submission = baseline.submission(&scenarios, 8, 0);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("rollouts.binproto");
        write_sim_agents_submission(&path, &submission).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(
            decode_sim_agents_submission(&bytes, "rollouts").unwrap(),
            submission
        );
        assert_eq!(bytes, submission.encode_to_vec());
        compute_sim_agents_metrics(&config, &scenarios, &submission)
            .unwrap()
            .buckets
    };
    let logged = score(SimBaseline::LoggedWithNoise {
        position_sigma: 0.02,
    });
    let cv = score(CV);
    assert!(
        logged.realism_meta_metric > cv.realism_meta_metric + 0.1,
        "{logged:?} {cv:?}"
    );
    assert!(
        logged.min_ade < 0.5 && cv.min_ade > 1.0,
        "{logged:?} {cv:?}"
    );
}

#[test]
fn a_file_that_is_not_a_submission_is_refused_naming_it() {
    let junk = decode_sim_agents_submission(&[0xff, 0xff, 0xff], "junk.binproto")
        .unwrap_err()
        .to_string();
    assert!(
        junk.contains("junk.binproto") && junk.contains("SimAgentsChallengeSubmission"),
        "{junk}"
    );
    let nameless = amp_womd::pb::SimAgentsChallengeSubmission {
        scenario_rollouts: vec![amp_womd::pb::ScenarioRollouts::default()],
        ..Default::default()
    };
    let error = decode_sim_agents_submission(&nameless.encode_to_vec(), "f")
        .unwrap_err()
        .to_string();
    assert!(
        error.contains("scenario_rollouts[0].scenario_id: missing"),
        "{error}"
    );
}

#[test]
fn shards_merge_into_one_submission_and_a_scenario_twice_is_refused() {
    let scenarios = read_scenarios(&data("womd/sim_agents/scenarios.tfrecord")).unwrap();
    let whole = CV.submission(&scenarios, 2, 3);
    let shards: Vec<_> = (0..3)
        .map(|i| {
            let part: Vec<_> = scenarios.iter().skip(i).step_by(3).cloned().collect();
            CV.submission(&part, 2, 3)
        })
        .collect();
    let names: Vec<String> = (0..3).map(|i| format!("shard{i}")).collect();
    let merged = merge_sim_agents_submissions(shards.clone(), &names).unwrap();
    let mut got: Vec<_> = merged.scenario_rollouts.clone();
    let mut want = whole.scenario_rollouts.clone();
    got.sort_by(|a, b| a.scenario_id.cmp(&b.scenario_id));
    want.sort_by(|a, b| a.scenario_id.cmp(&b.scenario_id));
    assert_eq!(
        got, want,
        "the shards hold exactly the whole set's rollouts"
    );
    let twice = merge_sim_agents_submissions(vec![shards[0].clone(), shards[0].clone()], &names)
        .unwrap_err()
        .to_string();
    assert!(
        twice.contains("shard1") && twice.contains("already rolled out by shard0"),
        "{twice}"
    );
}
