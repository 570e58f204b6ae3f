//! Random and mutated bytes fed to every decoder that reads outside input: the TFRecord reader,
//! the `Scenario` and submission decoders, and the API's protobuf and JSON request decoders
//! followed by validation. None may panic; where one accepts its input, what it returns must
//! keep the scene invariants.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point

use amp_proto::amp::v1 as pb;
use amp_scene::{MAX_FOCAL_AGENTS, PolylineChunking, Scene, SceneLimits, parse_request};
use amp_test_kit::data;
use amp_womd::{
    decode_scenario, read_scenarios, scenario_to_scene,
    submission::decode_submission,
    tfrecord::{TfRecordReader, TfRecordWriter},
};
use proptest::prelude::*;
use prost::Message;
use std::sync::LazyLock;

/// One edit of a byte string.
#[derive(Clone, Debug)]
enum Edit {
    Flip(usize, u8),
    Insert(usize, Vec<u8>),
    Delete(usize, usize),
    Truncate(usize),
}

fn edits() -> impl Strategy<Value = Vec<Edit>> {
    let edit = prop_oneof![
        4 => (any::<usize>(), 1..=255u8).prop_map(|(at, x)| Edit::Flip(at, x)),
        2 => (any::<usize>(), prop::collection::vec(any::<u8>(), 1..16)).prop_map(|(at, b)| Edit::Insert(at, b)),
        2 => (any::<usize>(), 1..64usize).prop_map(|(at, n)| Edit::Delete(at, n)),
        1 => any::<usize>().prop_map(Edit::Truncate),
    ];
    prop::collection::vec(edit, 1..6)
}

fn apply(bytes: &[u8], edits: &[Edit]) -> Vec<u8> {
    let mut out = bytes.to_vec();
    for edit in edits {
        let len = out.len().max(1);
        match edit {
            Edit::Flip(at, x) => {
                if let Some(b) = out.get_mut(at % len) {
                    *b ^= x;
                }
            }
            Edit::Insert(at, b) => {
                let at = at % (out.len() + 1);
                out.splice(at..at, b.iter().copied());
            }
            Edit::Delete(at, n) => {
                let at = at % len;
                let end = (at + n).min(out.len());
                out.drain(at.min(end)..end);
            }
            Edit::Truncate(at) => out.truncate(at % len),
        }
    }
    out
}

static SCENARIO_RECORD: LazyLock<Vec<u8>> = LazyLock::new(|| {
    amp_womd::tfrecord::read_file(&data("womd/motion_data_one_scenario.tfrecord"))
        .unwrap()
        .remove(0)
        .data
});

static SUBMISSION: LazyLock<Vec<u8>> =
    LazyLock::new(|| std::fs::read(data("womd/metrics/real/submission.binproto")).unwrap());

/// A real request: the first real scenario's scene, cut down so that a case stays cheap.
static REQUEST: LazyLock<pb::PredictRequest> = LazyLock::new(|| {
    let scenario = &read_scenarios(&data("womd/motion_data_one_scenario.tfrecord")).unwrap()[0];
    let mut scene = scenario_to_scene(scenario, &PolylineChunking::default())
        .unwrap()
        .to_proto();
    let keep: Vec<i32> = scene.focal_agent_ids.clone();
    scene
        .agents
        .retain(|a| keep.contains(&a.id) || a.id % 10 == 0);
    if let Some(pb::scene::MapSource::Map(map)) = &mut scene.map_source {
        map.polylines.truncate(40);
    }
    pb::PredictRequest {
        scene: Some(scene),
        options: Some(pb::PredictOptions {
            num_trajectories: Some(3),
            horizon_tokens: Some(4),
            step_modes: 2,
            decode_modes: Some(16),
            joint: Vec::new(),
        }),
    }
});

static REQUEST_JSON: LazyLock<Vec<u8>> = LazyLock::new(|| serde_json::to_vec(&*REQUEST).unwrap());

fn framed(data: &[u8]) -> Vec<u8> {
    let mut writer = TfRecordWriter::new(Vec::new());
    writer.write_record(data).unwrap();
    writer.finish().unwrap()
}

/// What an accepted scene must always satisfy.
fn check_invariants(scene: &Scene, limits: &SceneLimits) {
    assert!(!scene.focal.is_empty() && scene.focal.len() <= MAX_FOCAL_AGENTS);
    assert!(scene.agents.len() <= limits.max_agents);
    for agent in scene.focal_agents() {
        assert!(agent.is_drivable());
    }
    for agent in &scene.agents {
        assert!(agent.history.iter().any(|s| s.valid));
        for s in agent.history.iter().filter(|s| s.valid) {
            assert!(
                s.x.abs() <= limits.max_abs_coordinate && s.y.abs() <= limits.max_abs_coordinate
            );
            assert!(
                s.heading.is_finite()
                    && s.vx.abs() <= limits.max_speed
                    && s.vy.abs() <= limits.max_speed
            );
        }
    }
}

fn decode_request(bytes: &[u8]) {
    let limits = SceneLimits::default();
    if let Ok(request) = pb::PredictRequest::decode(bytes)
        && let Ok(amp_scene::ParsedRequest { scene, .. }) = parse_request(&request, &limits)
    {
        check_invariants(&scene, &limits);
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 4096, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn tfrecord_reader_on_random_bytes(bytes in prop::collection::vec(any::<u8>(), 0..2048)) {
        let read: Vec<_> = TfRecordReader::new(&bytes[..], "random").collect();
        prop_assert!(read.iter().filter(|r| r.is_err()).count() <= 1);
    }

    #[test]
    fn api_protobuf_decoder_on_random_bytes(bytes in prop::collection::vec(any::<u8>(), 0..2048)) {
        decode_request(&bytes);
    }

    #[test]
    fn api_protobuf_decoder_on_mutated_requests(edits in edits()) {
        decode_request(&apply(&REQUEST.encode_to_vec(), &edits));
    }

    #[test]
    fn api_json_decoder_on_mutated_requests(edits in edits()) {
        let limits = SceneLimits::default();
        let text = apply(&REQUEST_JSON, &edits);
        if let Ok(request) = serde_json::from_slice::<pb::PredictRequest>(&text)
            && let Ok(amp_scene::ParsedRequest { scene, .. }) = parse_request(&request, &limits)
        {
            check_invariants(&scene, &limits);
        }
    }

    #[test]
    fn submission_decoder_on_mutated_files(edits in edits()) {
        let _ = decode_submission(&apply(&SUBMISSION, &edits), "mutated");
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, failure_persistence: None, ..ProptestConfig::default() })]

    /// Mutations inside a scenario record, re-framed with fresh checksums so they reach the
    /// protobuf decoder and the scene conversion instead of stopping at the CRC.
    #[test]
    fn scenario_decoder_and_conversion_on_mutated_records(edits in edits()) {
        let bytes = framed(&apply(&SCENARIO_RECORD, &edits));
        for record in TfRecordReader::new(&bytes[..], "mutated") {
            let record = record.unwrap();
            if let Ok(scenario) = decode_scenario(&record.data, "mutated", record.offset)
                && let Ok(scene) = scenario_to_scene(&scenario, &PolylineChunking::default())
            {
                let _ = Scene::from_proto(&scene.to_proto(), &SceneLimits::default());
            }
        }
    }

    /// Mutations of the framing itself: every error must be reported, never a panic.
    #[test]
    fn tfrecord_reader_on_mutated_files(edits in edits()) {
        let bytes = apply(&framed(&SCENARIO_RECORD), &edits);
        let read: Vec<_> = TfRecordReader::new(&bytes[..], "mutated").collect();
        prop_assert!(read.iter().filter(|r| r.is_err()).count() <= 1);
    }
}

/// Structured requests with hostile values in every numeric field.
fn hostile_f64() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => -200.0..200.0f64,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(-1e300),
        1 => Just(9.99e6),
    ]
}

fn hostile_f32() -> impl Strategy<Value = f32> {
    prop_oneof![
        4 => -30.0..30.0f32,
        1 => Just(f32::NAN),
        1 => Just(f32::NEG_INFINITY),
        1 => Just(1e30),
    ]
}

fn hostile_state() -> impl Strategy<Value = pb::AgentState> {
    (
        hostile_f64(),
        hostile_f64(),
        hostile_f32(),
        hostile_f32(),
        hostile_f32(),
        prop::bool::weighted(0.8),
    )
        .prop_map(|(x, y, heading, vx, vy, valid)| pb::AgentState {
            x,
            y,
            heading,
            vx,
            vy,
            valid,
        })
}

fn hostile_agent() -> impl Strategy<Value = pb::Agent> {
    (
        0..12i32,
        -1..6i32,
        hostile_f32(),
        hostile_f32(),
        prop::collection::vec(hostile_state(), 9..13),
    )
        .prop_map(|(id, kind, length, width, history)| pb::Agent {
            id,
            r#type: kind,
            length,
            width,
            history,
        })
}

fn hostile_polyline() -> impl Strategy<Value = pb::Polyline> {
    (
        any::<i64>(),
        -1..22i32,
        prop::collection::vec(hostile_f64(), 0..12),
    )
        .prop_map(|(id, kind, points)| pb::Polyline {
            id,
            r#type: kind,
            points,
        })
}

fn hostile_request() -> impl Strategy<Value = pb::PredictRequest> {
    (
        prop::collection::vec(hostile_agent(), 0..12),
        prop::collection::vec(hostile_polyline(), 0..6),
        prop::collection::vec(-1..12i32, 0..10),
        prop::option::of((
            prop::option::of(0..9u32),
            prop::option::of(0..20u32),
            -1..4i32,
            prop::option::of(prop_oneof![0..70u32, Just(u32::MAX)]),
            prop::collection::vec((-1..12i32, -1..12i32), 0..3),
        )),
    )
        .prop_map(|(agents, polylines, focal, options)| pb::PredictRequest {
            scene: Some(pb::Scene {
                scene_id: "hostile".into(),
                agents,
                map_source: Some(pb::scene::MapSource::Map(pb::Map { polylines })),
                focal_agent_ids: focal,
            }),
            options: options.map(|(n, h, m, d, pairs)| pb::PredictOptions {
                num_trajectories: n,
                horizon_tokens: h,
                step_modes: m,
                decode_modes: d,
                joint: pairs
                    .into_iter()
                    .map(|(first_agent_id, second_agent_id)| pb::AgentPair {
                        first_agent_id,
                        second_agent_id,
                    })
                    .collect(),
            }),
        })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 4096, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn validation_of_hostile_structured_requests(request in hostile_request()) {
        let limits = SceneLimits::default();
        match parse_request(&request, &limits) {
            Ok(amp_scene::ParsedRequest { scene, options, .. }) => {
                check_invariants(&scene, &limits);
                prop_assert!((1..=6).contains(&options.num_trajectories));
                prop_assert!((1..=16).contains(&options.horizon_tokens));
                if let Some([a, b]) = options.joint {
                    prop_assert!(a != b && a < scene.focal.len() && b < scene.focal.len());
                }
            }
            Err(e) => prop_assert!(e.field.starts_with("scene") || e.field.starts_with("options"), "{e}"),
        }
        // The wire format carries the hostile values unchanged (NaN included: compare bytes).
        let bytes = request.encode_to_vec();
        prop_assert_eq!(pb::PredictRequest::decode(&bytes[..]).unwrap().encode_to_vec(), bytes);
    }
}
