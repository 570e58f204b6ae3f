//! The HTTP API's JSON convention: the proto3 JSON mapping of the `amp.v1` messages.
//! lowerCamelCase names on output, both lowerCamelCase and the proto's snake_case names on
//! input, enums by name, int64 as strings or numbers, unknown fields refused.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point

use std::path::PathBuf;

use amp_proto::amp::v1 as pb;
use amp_scene::{PolylineChunking, SceneLimits, StepModes, parse_request};
use amp_womd::{read_scenarios, scenario_to_scene};
use prost::Message;
use serde_json::json;

fn history() -> serde_json::Value {
    (0..11)
        .map(|t| json!({"x": 10.0 + t as f64, "y": 2, "heading": 0, "vx": 10, "vy": 0, "valid": true}))
        .collect()
}

fn curl_request() -> serde_json::Value {
    json!({
        "scene": {
            "sceneId": "json-1",
            "agents": [
                {"id": 1, "type": "AGENT_TYPE_VEHICLE", "length": 4.5, "width": 2, "history": history()},
                {"id": 2, "type": "AGENT_TYPE_PEDESTRIAN", "length": 0.5, "width": 0.5, "history": history()}
            ],
            "map": {"polylines": [
                {"id": "5", "type": "POLYLINE_TYPE_CROSSWALK", "points": [0, 0, 1, 0, 1, 1, 0, 0]},
                {"id": 6, "type": "POLYLINE_TYPE_LANE_SURFACE_STREET", "points": [0, 0, 20, 0]}
            ]},
            "focalAgentIds": [2, 1]
        },
        "options": {"numTrajectories": 3, "horizonTokens": 4, "stepModes": "STEP_MODES_ALL"}
    })
}

#[test]
fn a_curl_style_request_parses_and_validates() {
    let request: pb::PredictRequest = serde_json::from_value(curl_request()).unwrap();
    let amp_scene::ParsedRequest { scene, options, .. } =
        parse_request(&request, &SceneLimits::default()).unwrap();
    assert_eq!(scene.id, "json-1");
    assert_eq!(scene.focal, vec![1, 0]);
    assert_eq!(scene.agents[0].history[10].x, 20.0);
    assert_eq!(
        (
            options.num_trajectories,
            options.horizon_tokens,
            options.step_modes
        ),
        (3, 4, StepModes::All)
    );
}

#[test]
fn snake_case_names_are_accepted_too() {
    let text = curl_request()
        .to_string()
        .replace("sceneId", "scene_id")
        .replace("focalAgentIds", "focal_agent_ids")
        .replace("numTrajectories", "num_trajectories");
    let snake: pb::PredictRequest = serde_json::from_str(&text).unwrap();
    let camel: pb::PredictRequest = serde_json::from_value(curl_request()).unwrap();
    assert_eq!(snake, camel);
}

#[test]
fn unknown_fields_and_enum_names_are_refused_by_name() {
    let text = curl_request().to_string().replace("sceneId", "sceneID");
    let err = serde_json::from_str::<pb::PredictRequest>(&text)
        .unwrap_err()
        .to_string();
    assert!(err.contains("unknown field `sceneID`"), "{err}");
    let text = curl_request()
        .to_string()
        .replace("AGENT_TYPE_PEDESTRIAN", "AGENT_TYPE_HORSE");
    let err = serde_json::from_str::<pb::PredictRequest>(&text)
        .unwrap_err()
        .to_string();
    assert!(err.contains("AGENT_TYPE_HORSE"), "{err}");
}

#[test]
fn nan_in_json_reaches_validation_and_is_refused_with_its_path() {
    let mut request = curl_request();
    request["scene"]["agents"][1]["history"][10]["vx"] = json!("NaN");
    let request: pb::PredictRequest = serde_json::from_value(request).unwrap();
    let err = parse_request(&request, &SceneLimits::default()).unwrap_err();
    assert_eq!(
        err.to_string(),
        "scene.agents[1].history[10].vx: must be finite, got NaN"
    );
}

#[test]
fn output_uses_lower_camel_case_and_enum_names() {
    let event = pb::PredictStreamResponse {
        event: Some(pb::predict_stream_response::Event::Step(pb::StepEvent {
            token_index: 2,
            t_start: 1.0,
            t_end: 1.5,
            agents: vec![pb::AgentStep {
                agent_id: 7,
                modes: vec![],
            }],
            joint: vec![pb::JointModeStep {
                joint_mode: 3,
                score: 0.25,
                agents: vec![],
            }],
        })),
    };
    let value = serde_json::to_value(&event).unwrap();
    assert_eq!(value["step"]["tokenIndex"], 2);
    assert_eq!(value["step"]["tStart"], 1.0);
    assert_eq!(value["step"]["agents"][0]["agentId"], 7);
    assert_eq!(value["step"]["joint"][0]["jointMode"], 3);
    let options = serde_json::to_value(pb::PredictOptions {
        step_modes: pb::StepModes::Top as i32,
        ..Default::default()
    })
    .unwrap();
    assert_eq!(options["stepModes"], "STEP_MODES_TOP");
}

#[test]
fn a_real_scene_survives_json_and_protobuf_alike() {
    let file = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/data/womd/motion_data_one_scenario.tfrecord");
    let scenario = &read_scenarios(&file).unwrap()[0];
    let scene = scenario_to_scene(scenario, &PolylineChunking::default()).unwrap();
    let request = pb::PredictRequest {
        scene: Some(scene.to_proto()),
        options: None,
    };
    let via_json: pb::PredictRequest =
        serde_json::from_slice(&serde_json::to_vec(&request).unwrap()).unwrap();
    let via_proto = pb::PredictRequest::decode(&request.encode_to_vec()[..]).unwrap();
    assert_eq!(via_json, request);
    assert_eq!(via_proto, request);
    assert_eq!(
        parse_request(&via_json, &SceneLimits::default())
            .unwrap()
            .scene,
        scene
    );
}

#[test]
fn the_readme_request_file_is_a_valid_request() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../server/examples/predict.json"
    );
    let text = std::fs::read_to_string(path).unwrap();
    let request: pb::PredictRequest = serde_json::from_str(&text).unwrap();
    let amp_scene::ParsedRequest { scene, options, .. } =
        parse_request(&request, &SceneLimits::default()).unwrap();
    assert_eq!(scene.focal.len(), 2);
    assert_eq!((options.num_trajectories, options.horizon_tokens), (6, 16));
}
