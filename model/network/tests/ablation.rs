//! The ablation switches of `AmpConfig::ablation`: each changes what its part touches and
//! nothing else, on the same random weights, teacher-forced on real scenes.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point

use amp_network::TrainingScene;
use amp_scene::{
    Scene,
    config::{Ablation, AmpConfig},
    tokens::Pose,
};
use amp_test_kit::{scenes::tokens_of, tensors::values};
use common::{network, real_scenes};

mod common;

/// Index of the decoder features among [`outputs`]' parts.
const FEATURES: usize = 3;

/// One predicting row: (agent, chunk) and its four outputs.
type Row = ((usize, usize), [Vec<f32>; 4]);

/// Each focal agent standing at its current pose for the whole future (any ground truth does:
/// only the inputs of the future tokens are taken from it).
fn standing(scene: &Scene, config: &AmpConfig) -> Vec<Vec<Pose>> {
    scene
        .focal_agents()
        .map(|a| {
            let s = a.current();
            vec![Pose::new(s.x, s.y, f64::from(s.heading)); config.future_steps()]
        })
        .collect()
}

/// The teacher-forced outputs of `scene` by a network of `config` with the weights of `seed`:
/// per predicting row (agent, chunk), its mode logits, short- and long-term predictions and
/// decoder features (the most sensitive read: random decoders map features to nearly constant
/// predictions).
fn outputs(config: &AmpConfig, scene: &Scene) -> Vec<Row> {
    let (net, device) = network(config, 31);
    let tokens = tokens_of(scene, config);
    let futures = standing(scene, config);
    let rows = tokens.focal.len() * config.future_tokens;
    let modes: Vec<usize> = (0..rows).map(|r| r % config.modes).collect();
    let forced = net.teacher_forced(
        &[TrainingScene {
            tokens: &tokens,
            futures: &futures,
        }],
        &modes,
        &device,
    );
    let per_row = |t: burn::prelude::Tensor<2>| -> Vec<Vec<f32>> {
        let all = values(t);
        all.chunks(all.len() / rows).map(<[f32]>::to_vec).collect()
    };
    let logits = per_row(forced.mode_logits);
    let short = per_row(forced.decoded.short.flatten::<2>(1, 2));
    let long = per_row(forced.decoded.long.flatten::<2>(1, 2));
    let features = per_row(forced.features);
    forced
        .tokens
        .iter()
        .enumerate()
        .map(|(r, t)| {
            (
                (t.agent, t.chunk),
                [
                    logits[r].clone(),
                    short[r].clone(),
                    long[r].clone(),
                    features[r].clone(),
                ],
            )
        })
        .collect()
}

fn without(change: impl Fn(&mut Ablation)) -> AmpConfig {
    let mut config = AmpConfig::tiny();
    change(&mut config.ablation);
    config
}

fn differ(a: &[f32], b: &[f32]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

/// The largest difference of output `part` (0 logits, 1 short, 2 long, 3 features) over the rows `which`
/// selects.
fn largest(a: &[Row], b: &[Row], part: usize, which: impl Fn(usize, usize) -> bool) -> f32 {
    a.iter()
        .zip(b)
        .filter(|(x, _)| which(x.0.0, x.0.1))
        .map(|(x, y)| differ(&x.1[part], &y.1[part]))
        .fold(0.0, f32::max)
}

#[test]
fn every_switch_is_on_by_default_and_old_configs_read_as_the_full_model() {
    let full = AmpConfig::small().ablation;
    assert_eq!(full, Ablation::default());
    assert!(full.relative_pose && full.temporal_embedding && full.rope);
    assert!(full.spatial_attention && full.short_goals && full.extra_targets);
    assert!(full.batch_norm_freeze);
    let mut json = serde_json::to_value(AmpConfig::small()).unwrap();
    json.as_object_mut().unwrap().remove("ablation");
    let old: AmpConfig = serde_json::from_value(json).unwrap();
    assert_eq!(old.ablation, full);
    let partial: Ablation = serde_json::from_str(r#"{"rope": false}"#).unwrap();
    assert_eq!(
        partial,
        Ablation {
            rope: false,
            ..Ablation::default()
        }
    );
}

#[test]
fn without_relative_poses_a_focal_agent_no_longer_sees_where_another_stands() {
    // Two focal agents alone (no map, no context): moving the second one's whole history by
    // 2 m leaves its own tokens as they were (each is in its own frame) and both in each
    // other's lists, so only the pose encoding of the pair carries the move to the first.
    let scene = &real_scenes(3)[2];
    let mut pair = scene.clone();
    pair.agents = scene.focal_agents().take(2).cloned().collect();
    assert_eq!(pair.agents.len(), 2, "the scene needs two focal agents");
    pair.focal = vec![0, 1];
    pair.map = Default::default();
    let mut moved = pair.clone();
    for state in &mut moved.agents[1].history {
        state.x += 2.0;
        state.y -= 1.0;
    }
    for (config, sees) in [
        (AmpConfig::tiny(), true),
        (without(|a| a.relative_pose = false), false),
    ] {
        let before = outputs(&config, &pair);
        let after = outputs(&config, &moved);
        let first = largest(&before, &after, FEATURES, |agent, _| agent == 0);
        assert_eq!(first > 1e-4, sees, "agent 0 changed by {first}");
        if !sees {
            assert!(first < 1e-6, "agent 0 changed by {first}");
        }
    }
}

#[test]
fn without_tpe_only_scenes_with_context_change() {
    let scene = &real_scenes(2)[1];
    let full = outputs(&AmpConfig::tiny(), scene);
    let ablated_config = without(|a| a.temporal_embedding = false);
    let ablated = outputs(&ablated_config, scene);
    assert!(
        largest(&full, &ablated, FEATURES, |_, _| true) > 1e-4,
        "TPE reaches the cross-attentions"
    );
    // Without map and other agents the cross-attentions have nothing to attend to: TPE, which
    // only enters their queries, changes nothing.
    let mut bare = scene.clone();
    bare.agents = scene.focal_agents().cloned().collect();
    bare.focal = (0..bare.agents.len()).collect();
    bare.map = Default::default();
    let full = outputs(&AmpConfig::tiny(), &bare);
    let ablated = outputs(&ablated_config, &bare);
    assert!(largest(&full, &ablated, FEATURES, |_, _| true) < 1e-5);
}

#[test]
fn without_rope_only_tokens_with_earlier_tokens_change() {
    // One observed token: the first prediction attends only to itself, where RoPE's rotation
    // cancels; every later token sees earlier ones at other positions.
    let one = |a: &mut Ablation| a.rope = false;
    let config = AmpConfig {
        history_tokens: 1,
        ..AmpConfig::tiny()
    };
    let ablated_config = AmpConfig {
        history_tokens: 1,
        ..without(one)
    };
    let scene = &real_scenes(2)[1];
    let full = outputs(&config, scene);
    let ablated = outputs(&ablated_config, scene);
    let first = largest(&full, &ablated, FEATURES, |_, chunk| chunk == 0);
    let later = largest(&full, &ablated, FEATURES, |_, chunk| chunk > 0);
    // Random weights make the temporal attention's share of a feature small (3e-5 here); the
    // first token's difference is rounding only.
    assert!(first < 1e-6 && later > 1e-5, "first {first}, later {later}");
}

#[test]
fn without_spatial_attention_focal_agents_no_longer_see_each_other() {
    let scene = &real_scenes(3)[2];
    assert!(scene.focal.len() >= 2, "the scene needs two focal agents");
    // Turning the second agent's history moves no token in or out of any list (those are
    // chosen by distance), so only attention between the focal agents carries it to the first.
    let mut turned = scene.clone();
    let other = turned.focal[1];
    for state in &mut turned.agents[other].history {
        state.heading += 0.3;
    }
    for (config, sees) in [
        (AmpConfig::tiny(), true),
        (without(|a| a.spatial_attention = false), false),
    ] {
        let before = outputs(&config, scene);
        let after = outputs(&config, &turned);
        let change = largest(&before, &after, FEATURES, |agent, _| agent == 0);
        assert_eq!(change > 1e-4, sees, "agent 0 changed by {change}");
    }
}

#[test]
fn without_short_goals_the_goal_classifier_is_untouched_and_the_decoders_change() {
    let scene = &real_scenes(2)[1];
    let full = outputs(&AmpConfig::tiny(), scene);
    let ablated = outputs(&without(|a| a.short_goals = false), scene);
    assert!(
        largest(&full, &ablated, 0, |_, _| true) < 1e-6,
        "mode logits"
    );
    assert!(
        largest(&full, &ablated, 1, |_, _| true) > 1e-4,
        "short-term"
    );
    assert!(largest(&full, &ablated, 2, |_, _| true) > 1e-4, "long-term");
}
