//! Tokenization of real WOMD scenes: the properties the network's equivariance and
//! permutation invariance stand on.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point

use amp_scene::{
    AgentState, HISTORY_STEPS, PolylineChunking, Scene,
    config::AmpConfig,
    tokens::{AgentToken, MapToken, Pose, SceneTokens},
};
use amp_test_kit::{
    data,
    scenes::{shuffle, transformed},
};
use amp_womd::{read_scenarios, scenario_to_scene};

fn real_scenes() -> Vec<Scene> {
    [
        "womd/motion_data_one_scenario.tfrecord",
        "womd/real6/scenarios.tfrecord",
    ]
    .iter()
    .flat_map(|f| read_scenarios(&data(f)).unwrap())
    .map(|s| scenario_to_scene(&s, &PolylineChunking::default()).unwrap())
    .collect()
}

fn close(a: &[f32], b: &[f32], tolerance: f32) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(u, v)| (u - v).abs() <= tolerance)
}

fn relative_poses(poses: &[Pose]) -> Vec<f32> {
    poses
        .iter()
        .flat_map(|a| poses.iter().flat_map(move |b| a.relative(b)))
        .collect()
}

fn map_poses(tokens: &SceneTokens) -> Vec<Pose> {
    tokens.map.iter().map(|t| t.pose).collect()
}

#[test]
fn token_features_and_relative_poses_are_se2_invariant() {
    let config = AmpConfig::small();
    let motions = [
        Pose::new(731.0, -402.5, 2.4),
        Pose::new(-999.0, 12.0, -1.3),
        Pose::new(0.0, 500.0, 3.1),
    ];
    for scene in real_scenes() {
        let tokens = SceneTokens::new(&scene, &scene.map, &config);
        for motion in motions {
            let moved_scene = transformed(&scene, motion);
            let moved = SceneTokens::new(&moved_scene, &moved_scene.map, &config);
            assert_eq!(moved.map.len(), tokens.map.len(), "{}", scene.id);
            for (i, (a, b)) in tokens.map.iter().zip(&moved.map).enumerate() {
                assert!(
                    close(&a.features, &b.features, 1e-3),
                    "{}: map token {i} features changed: {} {} {:?} {:?}",
                    scene.id,
                    a.distance,
                    b.distance,
                    &a.features[..8],
                    &b.features[..8]
                );
                assert!((a.distance - b.distance).abs() < 1e-6);
            }
            assert_eq!(moved.context_agents.len(), tokens.context_agents.len());
            let pairs = tokens.context_agents.iter().zip(&moved.context_agents);
            for (a, b) in pairs.chain(
                tokens
                    .focal_history
                    .iter()
                    .flatten()
                    .flatten()
                    .zip(moved.focal_history.iter().flatten().flatten()),
            ) {
                assert_eq!((a.agent, a.step, &a.mask), (b.agent, b.step, &b.mask));
                assert!(
                    close(&a.features, &b.features, 1e-3),
                    "{}: agent token features changed",
                    scene.id
                );
            }
            let (r, rm) = (
                relative_poses(&map_poses(&tokens)[..40]),
                relative_poses(&map_poses(&moved)[..40]),
            );
            assert!(close(&r, &rm, 1e-3), "{}: relative poses changed", scene.id);
        }
    }
}

fn agent_ids(scene: &Scene, tokens: &[AgentToken]) -> Vec<(i32, usize)> {
    tokens
        .iter()
        .map(|t| (scene.agents[t.agent].id, t.step))
        .collect()
}

#[test]
fn tokens_do_not_depend_on_the_order_of_agents_and_polylines() {
    let config = AmpConfig::small();
    for (n, scene) in real_scenes().into_iter().enumerate() {
        let tokens = SceneTokens::new(&scene, &scene.map, &config);
        let mut shuffled = scene.clone();
        let focal_ids: Vec<i32> = scene.focal_agents().map(|a| a.id).collect();
        shuffle(&mut shuffled.agents, n as u64 + 1);
        shuffled.focal = focal_ids
            .iter()
            .map(|id| shuffled.agents.iter().position(|a| a.id == *id).unwrap())
            .collect();
        shuffle(&mut shuffled.map.polylines, n as u64 + 100);
        let again = SceneTokens::new(&shuffled, &shuffled.map, &config);
        assert!(
            again.map == tokens.map,
            "{}: map tokens depend on polyline order",
            scene.id
        );
        assert_eq!(
            agent_ids(&shuffled, &again.context_agents),
            agent_ids(&scene, &tokens.context_agents)
        );
        let strip = |t: &AgentToken| (t.pose, t.features.clone(), t.mask.clone(), t.step);
        let (a, b): (Vec<_>, Vec<_>) = (
            tokens.context_agents.iter().map(strip).collect(),
            again.context_agents.iter().map(strip).collect(),
        );
        assert!(a == b, "{}: context tokens depend on agent order", scene.id);
    }
}

#[test]
fn selection_keeps_the_nearest_within_budget() {
    let config = AmpConfig {
        max_map_tokens: 50,
        max_context_agents: 5,
        ..AmpConfig::small()
    };
    let all = AmpConfig {
        max_map_tokens: usize::MAX,
        max_context_agents: usize::MAX,
        ..AmpConfig::small()
    };
    for scene in real_scenes() {
        let kept = SceneTokens::new(&scene, &scene.map, &config);
        let every = SceneTokens::new(&scene, &scene.map, &all);
        assert_eq!(kept.map.len(), 50.min(every.map.len()));
        assert!(
            kept.map == every.map[..kept.map.len()],
            "{}: the kept tokens are the nearest",
            scene.id
        );
        assert!(kept.map.windows(2).all(|w| w[0].distance <= w[1].distance));
        let agents: std::collections::BTreeSet<usize> =
            kept.context_agents.iter().map(|t| t.agent).collect();
        assert!(agents.len() <= 5);
        assert!(agents.iter().all(|a| !scene.focal.contains(a)));
        for history in &kept.focal_history {
            assert_eq!(history.len(), config.history_tokens);
            assert!(
                history.last().unwrap().is_some(),
                "{}: a focal agent lacks its current token",
                scene.id
            );
        }
        assert!(
            kept.map
                .iter()
                .all(|t: &MapToken| (2..=config.map_points).contains(&t.points))
        );
    }
}

/// Every agent of `scene` walking straight at 1.3 m/s into where it is now, so that states
/// interpolated between two of its states are exactly the ones it had.
fn walking(scene: &Scene) -> Scene {
    let mut walking = scene.clone();
    for agent in &mut walking.agents {
        let now = *agent.current();
        let (vx, vy) = (1.2_f32, -0.5_f32);
        agent.history = std::array::from_fn(|t| {
            let back = (HISTORY_STEPS - 1 - t) as f64 * 0.1;
            AgentState {
                x: now.x - f64::from(vx) * back,
                y: now.y - f64::from(vy) * back,
                heading: vy.atan2(vx),
                vx,
                vy,
                valid: true,
            }
        });
    }
    walking
}

fn without_states(scene: &Scene, steps: std::ops::Range<usize>) -> Scene {
    let mut holed = scene.clone();
    for agent in &mut holed.agents {
        for state in &mut agent.history[steps.clone()] {
            *state = AgentState::default();
        }
    }
    holed
}

#[test]
fn states_missing_between_observed_ones_are_bridged_and_earlier_ones_stay_missing() {
    let config = AmpConfig::small();
    for scene in real_scenes() {
        let walking = walking(&scene);
        let map = &scene.map;
        let seen = SceneTokens::new(&walking, map, &config);
        let holed = SceneTokens::new(&without_states(&walking, 2..9), map, &config);
        let same = |a: &AgentToken, b: &AgentToken| {
            a.agent == b.agent
                && a.step == b.step
                && a.mask == b.mask
                && close(&a.pose.relative(&b.pose), &[0.0; 3], 1e-6)
                && close(&a.features, &b.features, 1e-4)
        };
        assert!(!seen.context_agents.is_empty(), "{}", scene.id);
        assert_eq!(holed.context_agents.len(), seen.context_agents.len());
        assert!(
            holed
                .context_agents
                .iter()
                .zip(&seen.context_agents)
                .all(|(a, b)| same(a, b)),
            "{}: a bridged context agent reads as one seen throughout",
            scene.id
        );
        for (holed, seen) in holed.focal_history.iter().zip(&seen.focal_history) {
            for (a, b) in holed.iter().zip(seen) {
                assert!(
                    same(a.as_ref().unwrap(), b.as_ref().unwrap()),
                    "{}",
                    scene.id
                );
            }
        }
        // States missing before the first observed one are not made up: no extrapolation
        // backwards (the bridge itself is checked above).
        let late = SceneTokens::new(&without_states(&walking, 0..6), map, &config);
        for history in &late.focal_history {
            assert!(
                history[0].is_none(),
                "{}: nothing was seen in the first interval",
                scene.id
            );
            assert!(history[1].as_ref().unwrap().mask.iter().all(|&m| m));
        }
        assert!(
            !late.context_agents.is_empty() && late.context_agents.iter().all(|t| t.step == 1),
            "{}: a context agent kept a token of the interval nobody was seen in",
            scene.id
        );
    }
}
