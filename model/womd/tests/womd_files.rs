//! The WOMD readers and writers against real files written by the official tools.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point

use std::collections::BTreeMap;

use amp_scene::{PolylineChunking, Scene, SceneLimits};
use amp_test_kit::data;
use amp_womd::{
    WomdError, read_scenarios, scenario_to_scene,
    submission::{decode_submission, read_submission, write_submission},
    summary::ScenarioSummary,
    tfrecord::{self, TfRecordReader},
};
use prost::Message;

/// Every real scenario file.
pub const SCENARIO_FILES: &[&str] = &[
    "womd/motion_data_one_scenario.tfrecord",
    "womd/womd_scenario_input.tfrecord",
    "womd/metrics/real/scenarios.tfrecord",
    "womd/metrics/sumo40/scenarios.tfrecord",
    "womd/real6/scenarios.tfrecord",
];

#[test]
fn every_real_file_parses_with_checksums_verified() {
    let mut counts = BTreeMap::new();
    for file in SCENARIO_FILES {
        let scenarios = read_scenarios(&data(file)).unwrap_or_else(|e| panic!("{e}"));
        counts.insert(*file, scenarios.len());
    }
    assert_eq!(counts["womd/motion_data_one_scenario.tfrecord"], 1);
    assert_eq!(counts["womd/womd_scenario_input.tfrecord"], 1);
    assert_eq!(counts["womd/metrics/real/scenarios.tfrecord"], 2);
    assert_eq!(counts["womd/metrics/sumo40/scenarios.tfrecord"], 40);
    assert_eq!(counts["womd/real6/scenarios.tfrecord"], 6);
}

#[test]
fn summaries_match_the_published_counts() {
    let one = read_scenarios(&data("womd/motion_data_one_scenario.tfrecord")).unwrap();
    let s = ScenarioSummary::of(&one[0]);
    assert_eq!(s.scenario_id, "637f20cafde22ff8");
    assert_eq!(
        (
            s.tracks,
            s.map_features,
            s.tracks_to_predict,
            s.current_time_index
        ),
        (83, 301, 3, 10)
    );
    let kinds: Vec<(&str, usize)> = s.kinds.into_iter().collect();
    assert_eq!(
        kinds,
        [
            ("crosswalk", 4),
            ("lane", 199),
            ("road_edge", 28),
            ("road_line", 59),
            ("speed_bump", 3),
            ("stop_sign", 8)
        ]
    );
    let other = read_scenarios(&data("womd/womd_scenario_input.tfrecord")).unwrap();
    let s = ScenarioSummary::of(&other[0]);
    assert_eq!(
        (s.scenario_id.as_str(), s.tracks),
        ("ee519cf571686d19", 257)
    );

    let expected: serde_json::Value =
        serde_json::from_slice(&std::fs::read(data("womd/real6/inspect_expected.json")).unwrap())
            .unwrap();
    let got: Vec<serde_json::Value> = read_scenarios(&data("womd/real6/scenarios.tfrecord"))
        .unwrap()
        .iter()
        .map(|s| serde_json::to_value(ScenarioSummary::of(s)).unwrap())
        .collect();
    assert_eq!(serde_json::Value::Array(got), expected["real_womd"]);
}

#[test]
fn write_then_read_is_byte_identical() {
    let dir = tempfile::tempdir().unwrap();
    for file in SCENARIO_FILES {
        let original = std::fs::read(data(file)).unwrap();
        let records = tfrecord::read_file(&data(file)).unwrap();
        let copy = dir.path().join("copy.tfrecord");
        tfrecord::write_file(&copy, records.iter().map(|r| r.data.as_slice())).unwrap();
        assert!(
            std::fs::read(&copy).unwrap() == original,
            "{file} changed in a round trip"
        );
        assert_eq!(tfrecord::read_file(&copy).unwrap(), records);
    }
}

#[test]
fn scenarios_survive_decode_encode_decode() {
    for scenario in read_scenarios(&data("womd/real6/scenarios.tfrecord")).unwrap() {
        let again = amp_womd::decode_scenario(&scenario.encode_to_vec(), "mem", 0).unwrap();
        assert_eq!(again, scenario);
    }
}

#[test]
fn a_flipped_byte_is_a_checksum_error_at_its_record() {
    let path = data("womd/real6/scenarios.tfrecord");
    let original = std::fs::read(&path).unwrap();
    let records = tfrecord::read_file(&path).unwrap();
    let third = records[2].offset as usize;
    for (flip, part) in [
        (third + 3, "length"),
        (third + 12 + 1000, "data"),
        (third + 12 + records[2].data.len() + 2, "data"),
    ] {
        let mut bytes = original.clone();
        bytes[flip] ^= 0x10;
        let err = TfRecordReader::new(&bytes[..], "flipped.tfrecord")
            .collect::<Result<Vec<_>, _>>()
            .unwrap_err();
        match &err {
            WomdError::Crc {
                offset, part: p, ..
            } => {
                assert_eq!((*offset as usize, *p), (third, part), "flip at {flip}");
            }
            other => panic!("flip at {flip}: expected a CRC error, got {other}"),
        }
        let message = err.to_string();
        assert!(
            message.starts_with("flipped.tfrecord: bad CRC32C"),
            "{message}"
        );
        assert!(message.contains(&format!("at byte {third}")), "{message}");
    }
}

#[test]
fn a_truncated_file_is_a_clear_error() {
    let path = data("womd/motion_data_one_scenario.tfrecord");
    let original = std::fs::read(&path).unwrap();
    for (cut, part) in [
        (5, "header"),
        (12 + 100, "data"),
        (original.len() - 2, "data checksum"),
    ] {
        let err = TfRecordReader::new(&original[..cut], "cut.tfrecord")
            .read_record()
            .unwrap_err();
        assert!(
            matches!(err, WomdError::Truncated { offset: 0, part: p, .. } if p == part),
            "{err}"
        );
        let message = err.to_string();
        assert!(
            message.starts_with("cut.tfrecord: truncated record at byte 0"),
            "{message}"
        );
    }
    let dir = tempfile::tempdir().unwrap();
    let cut = dir.path().join("cut.tfrecord");
    std::fs::write(&cut, &original[..original.len() / 2]).unwrap();
    let message = read_scenarios(&cut).unwrap_err().to_string();
    assert!(
        message.contains("cut.tfrecord: truncated record at byte 0"),
        "{message}"
    );
}

#[test]
fn every_real_scenario_becomes_a_valid_scene() {
    let chunking = PolylineChunking::default();
    for file in SCENARIO_FILES {
        for scenario in read_scenarios(&data(file)).unwrap() {
            let scene = scenario_to_scene(&scenario, &chunking).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(scene.focal.len(), scenario.tracks_to_predict.len());
            for (agent, required) in scene.focal_agents().zip(&scenario.tracks_to_predict) {
                assert_eq!(
                    agent.id,
                    scenario.tracks[required.track_index() as usize].id()
                );
                assert!(agent.current().valid);
            }
            let map = &scene.map;
            assert!(
                map.polylines
                    .iter()
                    .all(|p| (2..=20).contains(&p.points.len()))
            );
            // Every map feature with geometry yields at least one polyline.
            let ids: std::collections::HashSet<i64> = map.polylines.iter().map(|p| p.id).collect();
            let with_points = scenario
                .map_features
                .iter()
                .filter(|f| has_geometry(f))
                .count();
            assert!(
                ids.len() >= with_points * 95 / 100,
                "{}: {} of {with_points} features",
                scene.id,
                ids.len()
            );
            // What a client would send validates back to the same scene.
            let again = Scene::from_proto(&scene.to_proto(), &SceneLimits::default())
                .unwrap_or_else(|e| panic!("{}: {e}", scene.id));
            assert!(
                again == scene,
                "{}: the scene changed in a round trip",
                scene.id
            );
        }
    }
}

/// A NaN or an infinity in a valid state, or a non-finite map point that would reach the model,
/// is refused, naming where it is; one in a state that is not valid is ignored like the rest of
/// that state. (An infinitely far point of a lane is cut off at the gap, like any far point.)
#[test]
fn non_finite_numbers_in_a_scenario_are_named() {
    use amp_womd::pb::map_feature::FeatureData;
    let scenario = &read_scenarios(&data("womd/real6/scenarios.tfrecord")).unwrap()[0];
    let chunking = PolylineChunking::default();
    let track = scenario.tracks_to_predict[0].track_index() as usize;
    let refused = |edit: &dyn Fn(&mut amp_womd::pb::Scenario)| {
        let mut edited = scenario.clone();
        edit(&mut edited);
        scenario_to_scene(&edited, &chunking)
            .map(|_| ())
            .map_err(|e| e.to_string())
    };
    let error = refused(&|s| s.tracks[track].states[7].center_x = Some(f64::NAN)).unwrap_err();
    assert!(
        error.contains(&format!(
            "tracks[{track}].states[7].center_x is not a finite number"
        )),
        "{error}"
    );
    let error =
        refused(&|s| s.tracks[track].states[10].velocity_y = Some(f32::INFINITY)).unwrap_err();
    assert!(
        error.contains(&format!("tracks[{track}].states[10].velocity_y")),
        "{error}"
    );
    let error = refused(&|s| s.tracks[track].states[3].length = Some(f32::NAN)).unwrap_err();
    assert!(
        error.contains(&format!("tracks[{track}].states[3].length")),
        "{error}"
    );
    refused(&|s| {
        let state = &mut s.tracks[track].states[7];
        state.valid = Some(false);
        state.center_x = Some(f64::NAN);
    })
    .unwrap();
    let lane = scenario
        .map_features
        .iter()
        .position(
            |f| matches!(&f.feature_data, Some(FeatureData::Lane(l)) if l.polyline.len() >= 2),
        )
        .unwrap();
    let error = refused(&|s| {
        if let Some(FeatureData::Lane(l)) = &mut s.map_features[lane].feature_data {
            l.polyline[1].y = Some(f64::NAN);
        }
    })
    .unwrap_err();
    let id = scenario.map_features[lane].id();
    assert!(
        error.contains(&format!(
            "map feature {id} has a point that is not a finite number"
        )),
        "{error}"
    );
}

fn has_geometry(feature: &amp_womd::pb::MapFeature) -> bool {
    use amp_womd::pb::map_feature::FeatureData;
    match &feature.feature_data {
        Some(FeatureData::Lane(l)) => l.polyline.len() >= 2,
        Some(FeatureData::RoadLine(l)) => l.polyline.len() >= 2,
        Some(FeatureData::RoadEdge(l)) => l.polyline.len() >= 2,
        Some(FeatureData::StopSign(s)) => s.position.is_some(),
        Some(FeatureData::Crosswalk(p)) => p.polygon.len() >= 2,
        Some(FeatureData::SpeedBump(p)) => p.polygon.len() >= 2,
        Some(FeatureData::Driveway(p)) => p.polygon.len() >= 2,
        None => false,
    }
}

#[test]
fn submissions_parse_match_their_scenarios_and_round_trip() {
    use amp_womd::pb::challenge_scenario_predictions::PredictionSet;
    let dir = tempfile::tempdir().unwrap();
    for set in ["real", "sumo40"] {
        let path = data(&format!("womd/metrics/{set}/submission.binproto"));
        let submission = read_submission(&path).unwrap_or_else(|e| panic!("{e}"));
        let scenarios =
            read_scenarios(&data(&format!("womd/metrics/{set}/scenarios.tfrecord"))).unwrap();
        assert_eq!(submission.scenario_predictions.len(), scenarios.len());
        for (predictions, scenario) in submission.scenario_predictions.iter().zip(&scenarios) {
            assert_eq!(predictions.scenario_id(), scenario.scenario_id());
            let Some(PredictionSet::SinglePredictions(single)) = &predictions.prediction_set else {
                panic!("{set}: single predictions expected");
            };
            let wanted: Vec<i32> = scenario
                .tracks_to_predict
                .iter()
                .map(|r| scenario.tracks[r.track_index() as usize].id())
                .collect();
            let got: Vec<i32> = single.predictions.iter().map(|p| p.object_id()).collect();
            assert_eq!(got, wanted);
            assert!(single.predictions.iter().all(|p| p.trajectories.len() == 6));
        }
        let copy = dir.path().join("copy.binproto");
        write_submission(&copy, &submission).unwrap();
        assert_eq!(read_submission(&copy).unwrap(), submission);
        assert!(
            std::fs::read(&copy).unwrap() == std::fs::read(&path).unwrap(),
            "{set}: bytes changed"
        );
    }
    let garbage = decode_submission(b"\xff\xff\xff", "garbage.binproto")
        .unwrap_err()
        .to_string();
    assert!(garbage.starts_with("garbage.binproto: record at byte 0 is not a valid waymo.open_dataset.MotionChallengeSubmission"), "{garbage}");
}
