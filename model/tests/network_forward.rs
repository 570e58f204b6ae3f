//! The whole network with random weights: teacher forcing and the inference engine, and the
//! properties the model issue demands of them.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point

mod common;

use amp_model::{
    config::AmpConfig,
    network::{
        detokenizer::Anchors,
        model::AmpNetwork,
        teacher::{TeacherForced, TrainingScene},
    },
    scene::{PolylineChunking, Scene, SceneMap},
    tokens::{Pose, SceneTokens},
    womd::{read_scenarios, scenario_to_scene},
};
use burn::prelude::*;
use common::data;

fn real_scenes(count: usize) -> Vec<Scene> {
    read_scenarios(&data("womd/real6/scenarios.tfrecord"))
        .unwrap()
        .iter()
        .take(count)
        .map(|s| scenario_to_scene(s, &PolylineChunking::default()).unwrap())
        .collect()
}

fn tokens_of(scene: &Scene, config: &AmpConfig) -> SceneTokens {
    let SceneMap::Inline(map) = &scene.map else {
        panic!()
    };
    SceneTokens::new(scene, map, config)
}

/// A plausible future for every focal agent: its current velocity, turning slowly.
fn futures(scene: &Scene, config: &AmpConfig) -> Vec<Vec<Pose>> {
    scene
        .focal_agents()
        .map(|a| {
            let s = a.current();
            let (mut x, mut y, mut h) = (s.x, s.y, f64::from(s.heading));
            let speed = f64::from(s.vx).hypot(f64::from(s.vy)).max(1.0);
            (0..config.future_steps())
                .map(|_| {
                    h += 0.01;
                    x += speed * 0.1 * h.cos();
                    y += speed * 0.1 * h.sin();
                    Pose::new(x, y, h)
                })
                .collect()
        })
        .collect()
}

fn network(config: &AmpConfig, seed: u64) -> (AmpNetwork, Device) {
    let device = Device::flex();
    device.seed(seed);
    (
        AmpNetwork::new(config, &Anchors::spread(config), &device),
        device,
    )
}

fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.try_into_vec_as::<f32>().unwrap()
}

fn max_difference(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

fn forced(
    net: &AmpNetwork,
    tokens: &SceneTokens,
    futures: &[Vec<Pose>],
    device: &Device,
) -> TeacherForced {
    let rows = tokens.focal.len() * net.config().future_tokens;
    let modes: Vec<usize> = (0..rows).map(|r| r % net.config().modes).collect();
    net.teacher_forced(&[TrainingScene { tokens, futures }], &modes, device)
}

/// Per predicting row, its flattened long-term prediction.
fn rows_of(t: &TeacherForced) -> Vec<Vec<f32>> {
    let all = values(t.decoded.long.clone());
    let per = all.len() / t.tokens.len();
    all.chunks(per).map(<[f32]>::to_vec).collect()
}

#[test]
fn a_later_token_never_changes_an_earlier_output() {
    let config = AmpConfig::tiny();
    let (net, device) = network(&config, 11);
    let scene = &real_scenes(1)[0];
    let tokens = tokens_of(scene, &config);
    let truth = futures(scene, &config);
    let base = forced(&net, &tokens, &truth, &device);
    let mut changed = truth.clone();
    for pose in &mut changed[0][25..30] {
        pose.x += 7.0;
        pose.heading -= 0.5;
    }
    let after = forced(&net, &tokens, &changed, &device);
    let (base_rows, after_rows) = (rows_of(&base), rows_of(&after));
    for (i, token) in base.tokens.iter().enumerate() {
        let difference = max_difference(&base_rows[i], &after_rows[i]);
        if token.agent == 0 && token.chunk > 5 {
            if token.chunk == 6 {
                assert!(
                    difference > 1e-4,
                    "chunk 6 of agent 0 should see the change"
                );
            }
        } else {
            assert!(
                difference < 1e-5,
                "agent {} chunk {} changed by {difference}",
                token.agent,
                token.chunk
            );
        }
    }
    assert_eq!(
        base.mode_logits.dims(),
        [tokens.focal.len() * config.future_tokens, config.modes]
    );
}
