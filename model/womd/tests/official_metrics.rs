//! `amp_womd::metrics` against the outputs of the official Waymo `motion_metrics` op.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point

use amp_test_kit::data;
use amp_womd::{
    metrics::{MetricsConfig, MetricsReport, compute_metrics},
    pb, read_scenarios,
    submission::read_submission,
};

fn expected(set: &str) -> MetricsReport {
    let text = std::fs::read_to_string(data(&format!("womd/metrics/{set}/expected.json"))).unwrap();
    serde_json::from_str(&text).unwrap()
}

fn computed(set: &str) -> MetricsReport {
    let scenarios =
        read_scenarios(&data(&format!("womd/metrics/{set}/scenarios.tfrecord"))).unwrap();
    let submission =
        read_submission(&data(&format!("womd/metrics/{set}/submission.binproto"))).unwrap();
    compute_metrics(&MetricsConfig::challenge(), &scenarios, &submission).unwrap()
}

/// Every metric of every breakdown that is more than 1e-4 off the official value.
fn differences(
    label: &str,
    got: &std::collections::BTreeMap<String, amp_womd::metrics::Breakdown>,
    want: &std::collections::BTreeMap<String, amp_womd::metrics::Breakdown>,
) -> Vec<String> {
    let mut failures = Vec::new();
    for (name, w) in want {
        let Some(g) = got.get(name) else {
            failures.push(format!("{label} {name}: missing"));
            continue;
        };
        for (metric, gv, wv) in [
            ("minADE", g.min_ade, w.min_ade),
            ("minFDE", g.min_fde, w.min_fde),
            ("MissRate", g.miss_rate, w.miss_rate),
            ("OverlapRate", g.overlap_rate, w.overlap_rate),
            ("mAP", g.map, w.map),
        ] {
            if (gv - wv).abs() > 1e-4 {
                failures.push(format!(
                    "{label} {name} {metric}: computed {gv}, official {wv}"
                ));
            }
        }
    }
    failures
}

fn assert_reproduces(set: &str) {
    let (want, got) = (expected(set), computed(set));
    assert_eq!(got.config, want.config, "the challenge configuration");
    assert_eq!(got.scenario_ids, want.scenario_ids);
    assert_eq!(got.metrics.len(), want.metrics.len());
    let failures = differences(set, &got.metrics, &want.metrics);
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn reproduces_the_official_metrics_on_real_scenarios() {
    assert_reproduces("real");
}

#[test]
fn reproduces_the_official_metrics_on_sumo_scenarios() {
    assert_reproduces("sumo40");
}

#[test]
fn reproduces_the_official_joint_metrics_on_interacting_pairs() {
    assert_reproduces("joint");
}

fn real_inputs() -> (Vec<pb::Scenario>, pb::MotionChallengeSubmission) {
    (
        read_scenarios(&data("womd/metrics/real/scenarios.tfrecord")).unwrap(),
        read_submission(&data("womd/metrics/real/submission.binproto")).unwrap(),
    )
}

fn single_predictions(
    submission: &mut pb::MotionChallengeSubmission,
    scenario: usize,
) -> &mut pb::PredictionSet {
    match submission.scenario_predictions[scenario]
        .prediction_set
        .as_mut()
    {
        Some(pb::challenge_scenario_predictions::PredictionSet::SinglePredictions(set)) => set,
        other => panic!("expected single predictions, got {other:?}"),
    }
}

fn error_of(scenarios: &[pb::Scenario], submission: &pb::MotionChallengeSubmission) -> String {
    compute_metrics(&MetricsConfig::challenge(), scenarios, submission)
        .unwrap_err()
        .to_string()
}

#[test]
fn a_submission_a_kilometre_off_misses_everything() {
    let (scenarios, mut submission) = real_inputs();
    for scenario in 0..submission.scenario_predictions.len() {
        for prediction in &mut single_predictions(&mut submission, scenario).predictions {
            for scored in &mut prediction.trajectories {
                let t = scored.trajectory.as_mut().unwrap();
                t.center_x.iter_mut().for_each(|x| *x += 1000.0);
            }
        }
    }
    let shifted = compute_metrics(&MetricsConfig::challenge(), &scenarios, &submission).unwrap();
    let official = expected("real");
    for (name, b) in &official.metrics {
        if b.min_fde >= 0.0 {
            let s = shifted.metrics[name];
            assert!(s.min_fde > 950.0 && s.min_ade > 950.0, "{name}: {s:?}");
            assert_eq!((s.miss_rate, s.map), (1.0, 0.0), "{name}");
        }
    }
}

#[test]
fn submissions_that_do_not_fit_their_scenarios_are_refused_by_name() {
    let (scenarios, submission) = real_inputs();

    let mut missing = submission.clone();
    let dropped = single_predictions(&mut missing, 0)
        .predictions
        .remove(0)
        .object_id();
    let err = error_of(&scenarios, &missing);
    assert!(
        err.contains("637f20cafde22ff8")
            && err.contains(&format!(
                "no prediction for the tracks to predict [{dropped}]"
            )),
        "{err}"
    );

    let mut stranger = submission.clone();
    single_predictions(&mut stranger, 0).predictions[0].object_id = Some(-7);
    let err = error_of(&scenarios, &stranger);
    assert!(
        err.contains("predictions[0] is for object -7, which is not a track to predict"),
        "{err}"
    );

    let mut short = submission.clone();
    let t = single_predictions(&mut short, 1).predictions[0].trajectories[2]
        .trajectory
        .as_mut()
        .unwrap();
    t.center_y.pop();
    let err = error_of(&scenarios, &short);
    assert!(
        err.contains("predictions[0].trajectories[2] has 16 x and 15 y positions, expected 16"),
        "{err}"
    );

    let err = error_of(&scenarios[..1], &submission);
    assert!(
        err.contains("ee519cf571686d19: is not among the scored scenarios"),
        "{err}"
    );

    let mut bad_index = scenarios.clone();
    bad_index[0].tracks_to_predict[1].track_index = Some(100_000);
    let err = error_of(&bad_index, &submission);
    assert!(
        err.contains("tracks_to_predict[1].track_index 100000 is outside the 83 tracks"),
        "{err}"
    );
}

#[test]
fn the_joint_baselines_predict_the_pair_and_spread_beats_copies() {
    use amp_womd::baseline::Baseline;
    let scenarios = read_scenarios(&data("womd/metrics/joint/scenarios.tfrecord")).unwrap();
    let config = MetricsConfig::challenge();
    let [copies, spread] = Baseline::all().map(|baseline| {
        let submission = baseline.joint_submission(&scenarios);
        for scenario in &submission.scenario_predictions {
            let Some(pb::challenge_scenario_predictions::PredictionSet::JointPrediction(joint)) =
                &scenario.prediction_set
            else {
                panic!("{}: not a joint prediction", scenario.scenario_id());
            };
            let scores: Vec<f32> = joint
                .joint_trajectories
                .iter()
                .map(|m| m.confidence())
                .collect();
            assert_eq!(scores.len(), 6, "{}", scenario.scenario_id());
            assert!(
                scores.windows(2).all(|w| w[0] >= w[1]),
                "best first: {scores:?}"
            );
            assert!(
                joint
                    .joint_trajectories
                    .iter()
                    .all(|m| m.trajectories.len() == 2)
            );
        }
        // Scored as written to a file and read back.
        let bytes = prost::Message::encode_to_vec(&submission);
        let read = amp_womd::submission::decode_submission(&bytes, "joint").unwrap();
        compute_metrics(&config, &scenarios, &read).unwrap()
    });
    assert_eq!(copies.num_scenarios, 47);
    let map = |r: &MetricsReport| r.mean_over_types(15, |b| b.map).unwrap();
    assert!(
        map(&spread) > map(&copies),
        "ctr6 {} vs cv_x6 {}",
        map(&spread),
        map(&copies)
    );
}

fn joint_prediction(submission: &mut pb::MotionChallengeSubmission) -> &mut pb::JointPrediction {
    match submission.scenario_predictions[0].prediction_set.as_mut() {
        Some(pb::challenge_scenario_predictions::PredictionSet::JointPrediction(j)) => j,
        other => panic!("expected a joint prediction, got {other:?}"),
    }
}

#[test]
fn joint_submissions_that_do_not_fit_their_pair_are_refused_by_name() {
    let scenarios = read_scenarios(&data("womd/metrics/joint/scenarios.tfrecord")).unwrap();
    let submission = read_submission(&data("womd/metrics/joint/submission.binproto")).unwrap();
    let refusal = |edit: &dyn Fn(&mut pb::JointPrediction)| {
        let mut edited = submission.clone();
        edit(joint_prediction(&mut edited));
        error_of(&scenarios, &edited)
    };

    let err = refusal(&|j| {
        j.joint_trajectories[0].trajectories.pop();
    });
    assert!(
        err.contains("sumo_000000") && err.contains("the tracks to predict are"),
        "{err}"
    );
    let err = refusal(&|j| j.joint_trajectories[0].trajectories.clear());
    assert!(
        err.contains("joint_trajectories[0] has no trajectories"),
        "{err}"
    );
    let err = refusal(&|j| j.joint_trajectories[2].trajectories.reverse());
    assert!(err.contains("joint_trajectories[2] is of objects"), "{err}");
    let err = refusal(&|j| j.joint_trajectories[0].trajectories[1].object_id = Some(-7));
    assert!(
        err.contains("object -7, which is not a track to predict"),
        "{err}"
    );
    let err = refusal(&|j| {
        let t = j.joint_trajectories[1].trajectories[0]
            .trajectory
            .as_mut()
            .unwrap();
        t.center_x.pop();
    });
    assert!(
        err.contains("joint_trajectories[1].trajectories[0] has 15 x and 16 y positions"),
        "{err}"
    );
    let err = refusal(&|j| j.joint_trajectories.clear());
    assert!(
        err.contains("joint_prediction has no joint_trajectories"),
        "{err}"
    );

    // The reader checks joint trajectories as it checks single ones.
    let mut poisoned = submission.clone();
    let t = joint_prediction(&mut poisoned).joint_trajectories[0].trajectories[1]
        .trajectory
        .as_mut()
        .unwrap();
    t.center_y[3] = f32::NAN;
    let bytes = prost::Message::encode_to_vec(&poisoned);
    let err = amp_womd::submission::decode_submission(&bytes, "sub.binproto")
        .unwrap_err()
        .to_string();
    assert!(
        err.contains(
            "joint_prediction.joint_trajectories[0].trajectories[1].trajectory.center_y[3]"
        ) && err.contains("must be finite"),
        "{err}"
    );
}

#[derive(serde::Deserialize)]
struct OfficialBaseline {
    official: std::collections::BTreeMap<String, amp_womd::metrics::Breakdown>,
}

#[derive(serde::Deserialize)]
struct OfficialBaselines {
    baselines: std::collections::BTreeMap<String, OfficialBaseline>,
}

#[test]
fn both_baselines_score_as_the_official_op_scored_them() {
    use amp_womd::baseline::Baseline;
    let official: OfficialBaselines = serde_json::from_str(
        &std::fs::read_to_string(data("womd/real6/baselines_official.json")).unwrap(),
    )
    .unwrap();
    let scenarios = read_scenarios(&data("womd/real6/scenarios.tfrecord")).unwrap();
    let mut failures = Vec::new();
    for baseline in Baseline::all() {
        let submission = baseline.submission(&scenarios);
        let got = compute_metrics(&MetricsConfig::challenge(), &scenarios, &submission).unwrap();
        let want = &official.baselines[baseline.name].official;
        assert_eq!(got.metrics.len(), want.len());
        failures.extend(differences(baseline.name, &got.metrics, want));
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
