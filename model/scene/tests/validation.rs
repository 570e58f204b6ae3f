//! Every validation rule of an incoming request, each with a case that breaks it and the exact
//! field path and limit the error must name.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point

use amp_proto::amp::v1 as pb;
use amp_scene::{Map, PredictOptions, SceneLimits, StepModes, parse_map_id, parse_request};

fn state(t: usize) -> pb::AgentState {
    pb::AgentState {
        x: 100.0 + t as f64,
        y: -50.0,
        heading: 0.1,
        vx: 10.0,
        vy: 0.0,
        valid: true,
    }
}

fn agent(id: i32, kind: pb::AgentType) -> pb::Agent {
    pb::Agent {
        id,
        r#type: kind as i32,
        length: 4.5,
        width: 2.0,
        history: (0..11).map(state).collect(),
    }
}

fn polyline(id: i64, points: usize) -> pb::Polyline {
    pb::Polyline {
        id,
        r#type: pb::PolylineType::LaneSurfaceStreet as i32,
        points: (0..points).flat_map(|i| [i as f64 * 0.5, 2.0]).collect(),
    }
}

/// A valid request: three agents, two focal, a small inline map.
fn base() -> pb::PredictRequest {
    pb::PredictRequest {
        scene: Some(pb::Scene {
            scene_id: "tick-1".into(),
            agents: vec![
                agent(7, pb::AgentType::Vehicle),
                agent(8, pb::AgentType::Cyclist),
                agent(9, pb::AgentType::Other),
            ],
            map_source: Some(pb::scene::MapSource::Map(pb::Map {
                polylines: vec![polyline(1, 20), polyline(2, 2)],
            })),
            focal_agent_ids: vec![7, 8],
        }),
        options: Some(pb::PredictOptions {
            num_trajectories: Some(6),
            horizon_tokens: Some(16),
            step_modes: pb::StepModes::All as i32,
            decode_modes: Some(32),
            joint: Vec::new(),
        }),
    }
}

fn scene(r: &mut pb::PredictRequest) -> &mut pb::Scene {
    r.scene.as_mut().unwrap()
}

fn opts(r: &mut pb::PredictRequest) -> &mut pb::PredictOptions {
    r.options.as_mut().unwrap()
}

fn map(r: &mut pb::PredictRequest) -> &mut pb::Map {
    match &mut scene(r).map_source {
        Some(pb::scene::MapSource::Map(m)) => m,
        _ => unreachable!(),
    }
}

/// Applies `change` to the valid base and asserts the error's field and a piece of its text.
fn rejects(change: impl FnOnce(&mut pb::PredictRequest), field: &str, problem: &str) {
    rejects_with(&SceneLimits::default(), change, field, problem);
}

fn rejects_with(
    limits: &SceneLimits,
    change: impl FnOnce(&mut pb::PredictRequest),
    field: &str,
    problem: &str,
) {
    let mut request = base();
    change(&mut request);
    let err = parse_request(&request, limits).expect_err("the request should be refused");
    assert_eq!(err.field, field, "{err}");
    assert!(err.problem.contains(problem), "{err} (wanted {problem:?})");
}

#[test]
fn the_base_request_is_valid_and_converts_faithfully() {
    let amp_scene::ParsedRequest { scene, options, .. } =
        parse_request(&base(), &SceneLimits::default()).unwrap();
    assert_eq!(scene.id, "tick-1");
    assert_eq!(scene.focal, vec![0, 1]);
    assert_eq!(scene.agents[2].history[10].x, 110.0);
    assert_eq!(scene.map.polylines[0].points[19], [9.5, 2.0]);
    assert_eq!(options.step_modes, StepModes::All);
    assert_eq!(
        parse_request(
            &pb::PredictRequest {
                options: None,
                ..base()
            },
            &SceneLimits::default()
        )
        .unwrap()
        .options,
        PredictOptions::default()
    );
}

#[test]
fn values_of_invalid_states_are_ignored() {
    let mut r = base();
    let s = &mut scene(&mut r).agents[2].history[3];
    *s = pb::AgentState {
        x: f64::NAN,
        heading: f32::INFINITY,
        valid: false,
        ..*s
    };
    let amp_scene::ParsedRequest { scene, .. } =
        parse_request(&r, &SceneLimits::default()).unwrap();
    assert!(!scene.agents[2].history[3].valid);
    assert_eq!(scene.agents[2].history[3].x, 0.0);
}

#[test]
fn headings_are_wrapped() {
    let mut r = base();
    scene(&mut r).agents[0].history[10].heading = 7.0;
    let amp_scene::ParsedRequest { scene, .. } =
        parse_request(&r, &SceneLimits::default()).unwrap();
    let h = scene.agents[0].history[10].heading;
    assert!((h - (7.0 - std::f32::consts::TAU)).abs() < 1e-5, "{h}");
}

#[test]
fn a_request_needs_a_scene() {
    rejects(|r| r.scene = None, "scene", "is required");
}

#[test]
fn history_must_hold_eleven_states() {
    rejects(
        |r| {
            scene(r).agents[1].history.pop();
        },
        "scene.agents[1].history",
        "expected 11 states",
    );
    rejects(
        |r| scene(r).agents[0].history.push(state(11)),
        "scene.agents[0].history",
        "got 12",
    );
    rejects(
        |r| scene(r).agents[2].history.clear(),
        "scene.agents[2].history",
        "got 0",
    );
}

#[test]
fn numbers_must_be_finite() {
    rejects(
        |r| scene(r).agents[1].history[4].x = f64::NAN,
        "scene.agents[1].history[4].x",
        "must be finite, got NaN",
    );
    rejects(
        |r| scene(r).agents[0].history[0].y = f64::NEG_INFINITY,
        "scene.agents[0].history[0].y",
        "must be finite",
    );
    rejects(
        |r| scene(r).agents[0].history[10].heading = f32::NAN,
        "scene.agents[0].history[10].heading",
        "must be finite",
    );
    rejects(
        |r| scene(r).agents[2].history[9].vy = f32::INFINITY,
        "scene.agents[2].history[9].vy",
        "must be finite",
    );
    rejects(
        |r| scene(r).agents[2].width = f32::NAN,
        "scene.agents[2].width",
        "must be finite",
    );
    rejects(
        |r| map(r).polylines[1].points[3] = f64::NAN,
        "scene.map.polylines[1].points[3]",
        "must be finite",
    );
}

#[test]
fn coordinates_speeds_and_sizes_are_bounded() {
    rejects(
        |r| scene(r).agents[0].history[2].x = 2e7,
        "scene.agents[0].history[2].x",
        "at most 10000000 m, got 20000000",
    );
    rejects(
        |r| map(r).polylines[0].points[0] = -1e8,
        "scene.map.polylines[0].points[0]",
        "at most 10000000 m",
    );
    rejects(
        |r| scene(r).agents[1].history[5].vx = 150.0,
        "scene.agents[1].history[5].vx",
        "at most 100 m/s, got 150",
    );
    rejects(
        |r| scene(r).agents[1].length = -1.0,
        "scene.agents[1].length",
        "must be in 0..=100 m, got -1",
    );
    rejects(
        |r| scene(r).agents[1].width = 1000.0,
        "scene.agents[1].width",
        "got 1000",
    );
    let tight = SceneLimits {
        max_abs_coordinate: 50.0,
        ..SceneLimits::default()
    };
    rejects_with(
        &tight,
        |_| {},
        "scene.agents[0].history[0].x",
        "at most 50 m, got 100",
    );
}

#[test]
fn agent_ids_are_unique() {
    rejects(
        |r| scene(r).agents[2].id = 7,
        "scene.agents[2].id",
        "duplicate agent id 7 (first at scene.agents[0])",
    );
}

#[test]
fn an_agent_needs_a_valid_state() {
    rejects(
        |r| {
            scene(r).agents[2]
                .history
                .iter_mut()
                .for_each(|s| s.valid = false)
        },
        "scene.agents[2].history",
        "no valid state",
    );
}

#[test]
fn focal_agents_must_exist_be_valid_now_and_predictable() {
    rejects(
        |r| scene(r).focal_agent_ids[1] = 99,
        "scene.focal_agent_ids[1]",
        "agent 99 is not in scene.agents",
    );
    rejects(
        |r| scene(r).agents[1].history[10].valid = false,
        "scene.focal_agent_ids[1]",
        "agent 8 is not valid at the current step (scene.agents[1].history[10].valid is false)",
    );
    rejects(
        |r| scene(r).focal_agent_ids.push(9),
        "scene.focal_agent_ids[2]",
        "AGENT_TYPE_OTHER",
    );
    rejects(
        |r| scene(r).focal_agent_ids.push(7),
        "scene.focal_agent_ids[2]",
        "agent 7 is already named (scene.focal_agent_ids[0])",
    );
}

#[test]
fn one_to_eight_focal_agents() {
    rejects(
        |r| scene(r).focal_agent_ids.clear(),
        "scene.focal_agent_ids",
        "must name 1 to 8 agents, got 0",
    );
    rejects(
        |r| {
            let s = scene(r);
            s.agents = (0..9).map(|i| agent(i, pb::AgentType::Vehicle)).collect();
            s.focal_agent_ids = (0..9).collect();
        },
        "scene.focal_agent_ids",
        "got 9",
    );
    let one = SceneLimits {
        max_focal_agents: 1,
        ..SceneLimits::default()
    };
    rejects_with(
        &one,
        |_| {},
        "scene.focal_agent_ids",
        "must name 1 to 1 agents, got 2",
    );
}

#[test]
fn counts_are_limited_by_configuration() {
    let limits = SceneLimits {
        max_agents: 2,
        max_polylines: 1,
        max_points_per_polyline: 10,
        max_total_points: 21,
        ..SceneLimits::default()
    };
    rejects_with(
        &limits,
        |_| {},
        "scene.map.polylines",
        "at most 1 polylines, got 2",
    );
    let limits = SceneLimits {
        max_polylines: 2,
        ..limits
    };
    rejects_with(
        &limits,
        |_| {},
        "scene.map.polylines",
        "at most 21 points in all, got 22",
    );
    let limits = SceneLimits {
        max_total_points: 22,
        ..limits
    };
    rejects_with(
        &limits,
        |_| {},
        "scene.map.polylines[0].points",
        "at most 10 points per polyline, got 20",
    );
    let limits = SceneLimits {
        max_points_per_polyline: 20,
        ..limits
    };
    rejects_with(&limits, |_| {}, "scene.agents", "at most 2 agents, got 3");
    let limits = SceneLimits {
        max_agents: 3,
        ..limits
    };
    assert!(parse_request(&base(), &limits).is_ok());
}

#[test]
fn polylines_need_two_points_in_pairs() {
    rejects(
        |r| map(r).polylines[1].points.clear(),
        "scene.map.polylines[1].points",
        "at least 2 points, got 0",
    );
    rejects(
        |r| map(r).polylines[1].points.truncate(2),
        "scene.map.polylines[1].points",
        "at least 2 points, got 1",
    );
    rejects(
        |r| {
            map(r).polylines[0].points.pop();
        },
        "scene.map.polylines[0].points",
        "must hold x, y pairs, got 39 values",
    );
}

#[test]
fn enum_values_must_be_known() {
    rejects(
        |r| scene(r).agents[1].r#type = 17,
        "scene.agents[1].type",
        "unknown agent type 17",
    );
    rejects(
        |r| scene(r).agents[0].r#type = 0,
        "scene.agents[0].type",
        "agent type is required",
    );
    rejects(
        |r| map(r).polylines[0].r#type = 21,
        "scene.map.polylines[0].type",
        "unknown polyline type 21",
    );
    rejects(
        |r| map(r).polylines[0].r#type = -3,
        "scene.map.polylines[0].type",
        "unknown polyline type -3",
    );
    rejects(
        |r| r.options.as_mut().unwrap().step_modes = 3,
        "options.step_modes",
        "unknown step modes value 3",
    );
}

#[test]
fn options_are_in_range() {
    rejects(
        |r| opts(r).num_trajectories = Some(0),
        "options.num_trajectories",
        "must be in 1..=6, got 0",
    );
    rejects(
        |r| opts(r).num_trajectories = Some(7),
        "options.num_trajectories",
        "got 7",
    );
    rejects(
        |r| opts(r).horizon_tokens = Some(0),
        "options.horizon_tokens",
        "must be in 1..=16, got 0",
    );
    rejects(
        |r| opts(r).horizon_tokens = Some(u32::MAX),
        "options.horizon_tokens",
        "got 4294967295",
    );
    rejects(
        |r| opts(r).decode_modes = Some(5),
        "options.decode_modes",
        "must be in 6..=64 (at least num_trajectories), got 5",
    );
    rejects(
        |r| opts(r).decode_modes = Some(65),
        "options.decode_modes",
        "got 65",
    );
    rejects(
        |r| {
            opts(r).num_trajectories = Some(2);
            opts(r).decode_modes = Some(1);
        },
        "options.decode_modes",
        "must be in 2..=64",
    );
}

#[test]
fn decode_modes_from_the_trajectories_asked_for_to_64_pass() {
    for (trajectories, modes) in [(6, 6), (6, 64), (1, 1), (3, 17)] {
        let mut request = base();
        opts(&mut request).num_trajectories = Some(trajectories);
        opts(&mut request).decode_modes = Some(modes);
        let amp_scene::ParsedRequest { options, .. } =
            parse_request(&request, &SceneLimits::default()).unwrap();
        assert_eq!(options.decode_modes, Some(modes as usize));
    }
    let mut request = base();
    opts(&mut request).decode_modes = None;
    let amp_scene::ParsedRequest { options, .. } =
        parse_request(&request, &SceneLimits::default()).unwrap();
    assert_eq!(options.decode_modes, None, "unset is left to the server");
}

fn pair(first_agent_id: i32, second_agent_id: i32) -> pb::AgentPair {
    pb::AgentPair {
        first_agent_id,
        second_agent_id,
    }
}

#[test]
fn a_joint_pair_is_two_different_focal_agents_and_there_is_at_most_one() {
    let mut request = base();
    opts(&mut request).joint = vec![pair(8, 7)];
    let amp_scene::ParsedRequest { options, .. } =
        parse_request(&request, &SceneLimits::default()).unwrap();
    assert_eq!(
        options.joint,
        Some([1, 0]),
        "positions among the focal agents, in pair order"
    );
    rejects(
        |r| opts(r).joint = vec![pair(7, 9)],
        "options.joint[0].second_agent_id",
        "agent 9 is not among scene.focal_agent_ids [7, 8]",
    );
    rejects(
        |r| opts(r).joint = vec![pair(42, 7)],
        "options.joint[0].first_agent_id",
        "agent 42 is not among scene.focal_agent_ids",
    );
    rejects(
        |r| opts(r).joint = vec![pair(7, 7)],
        "options.joint[0].second_agent_id",
        "two different agents, got agent 7 twice",
    );
    rejects(
        |r| opts(r).joint = vec![pair(7, 8), pair(8, 7)],
        "options.joint",
        "at most 1 pair per request, got 2",
    );
}

#[test]
fn scene_and_map_ids_are_bounded() {
    rejects(
        |r| scene(r).scene_id = "x".repeat(257),
        "scene.scene_id",
        "at most 256 bytes, got 257",
    );
    rejects(
        |r| scene(r).map_source = Some(pb::scene::MapSource::MapId(String::new())),
        "scene.map_id",
        "1 to 128 characters, got 0",
    );
    rejects(
        |r| scene(r).map_source = Some(pb::scene::MapSource::MapId("a/b".into())),
        "scene.map_id",
        "got '/'",
    );
    let err = parse_map_id(&"m".repeat(129), "map_id").unwrap_err();
    assert_eq!(
        err.to_string(),
        "map_id: must be 1 to 128 characters, got 129"
    );
    assert_eq!(
        parse_map_id("city-3_v2.1", "map_id").unwrap(),
        "city-3_v2.1"
    );
}

#[test]
fn a_scene_may_name_a_stored_map_or_none() {
    let mut r = base();
    scene(&mut r).map_source = Some(pb::scene::MapSource::MapId("city-3".into()));
    let stored = parse_request(&r, &SceneLimits::default()).unwrap();
    assert_eq!(stored.map_id.as_deref(), Some("city-3"));
    assert_eq!(stored.scene.map, Map::default());
    let err = amp_scene::Scene::from_proto(r.scene.as_ref().unwrap(), &SceneLimits::default())
        .unwrap_err();
    assert_eq!(err.field, "scene.map_id", "{err}");
    scene(&mut r).map_source = None;
    let none = parse_request(&r, &SceneLimits::default()).unwrap();
    assert_eq!((none.map_id, none.scene.map), (None, Map::default()));
}
