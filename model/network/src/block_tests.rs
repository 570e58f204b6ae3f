//! The network's building blocks and the context encoder, with random weights: the
//! invariances every later property (equivariance, batch invariance, device parity) rests on.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point

use amp_scene::{
    PolylineChunking,
    config::AmpConfig,
    tokens::{Pose, SceneTokens},
};
use amp_test_kit::{
    data,
    scenes::{tokens_of, transformed},
    tensors::{max_difference, values},
};
use amp_womd::{read_scenarios, scenario_to_scene};
use burn::prelude::*;

use crate::{
    attention::{RelativeAttentionConfig, Rotary},
    context_batch::ContextBatch,
    encoder::ContextEncoder,
    neighbors::HostNeighbors,
    pointnet::{PointIndex, PointNetConfig},
    pose_encoding::{PoseEncoding, PoseEncodingConfig},
};

fn random(shape: [usize; 2], device: &Device) -> Tensor<2> {
    Tensor::random(shape, burn::tensor::Distribution::Normal(0.0, 1.0), device)
}

#[test]
fn pointnet_ignores_padding_point_order_and_batch_mates() {
    let device = Device::flex();
    device.seed(1);
    let net = PointNetConfig::new(6, 16, 8).init(&device);
    let (tokens, points) = (3, 5);
    let grid = random([tokens * points, 6], &device);
    let mask = [
        true, true, true, false, false, true, false, false, false, false, true, true, true, true,
        true,
    ];
    let out = values(net.forward(grid.clone(), &PointIndex::from_mask(&mask, points)));
    // Garbage in the padding slots changes nothing.
    let noisy = grid
        .clone()
        .slice_assign([3..5, 0..6], random([2, 6], &device) * 100.0);
    let again = values(net.forward(noisy, &PointIndex::from_mask(&mask, points)));
    assert!(max_difference(&out, &again) < 1e-6);
    // Reversing the points of token 2 changes nothing (max-pool).
    let data = values(grid.clone());
    let mut reversed = data.clone();
    for p in 0..points {
        let (src, dst) = ((10 + p) * 6, (14 - p) * 6);
        reversed[dst..dst + 6].copy_from_slice(&data[src..src + 6]);
    }
    let reversed = Tensor::<2>::from_data(TensorData::new(reversed, [tokens * points, 6]), &device);
    let flipped = values(net.forward(reversed, &PointIndex::from_mask(&mask, points)));
    assert!(max_difference(&out[16..], &flipped[16..]) < 1e-5);
    // Token 0 alone gives what it gives in the batch.
    let alone = values(net.forward(
        grid.slice_dim(0, 0..points),
        &PointIndex::from_mask(&mask[..5], points),
    ));
    assert!(max_difference(&alone, &out[..8]) < 1e-6);
}

/// Neighbour lists over a few random poses, `k` slots of which `used` are real.
fn host_neighbors(queries: &[Pose], keys: &[Pose], k: usize, used: usize) -> HostNeighbors {
    let mut host = HostNeighbors::new(k);
    let candidates: Vec<(usize, Pose)> = keys.iter().copied().enumerate().collect();
    for q in queries {
        host.push_nearest(q, &candidates[..used.min(candidates.len())]);
    }
    host
}

fn poses(n: usize, seed: f64) -> Vec<Pose> {
    (0..n)
        .map(|i| {
            let a = i as f64 * 1.37 + seed;
            Pose::new(a.sin() * 30.0, (a * 0.7).cos() * 30.0, a * 2.1)
        })
        .collect()
}

#[test]
fn attention_ignores_masked_slots_and_slot_order() {
    let device = Device::flex();
    device.seed(2);
    let pose = PoseEncodingConfig::new(4, 8).init(&device);
    let attention = RelativeAttentionConfig::new(16, 8, 2).init(&device);
    let (queries, keys) = (poses(4, 0.0), poses(10, 5.0));
    let q = random([4, 16], &device);
    let table = random([10, 16], &device);
    let host = host_neighbors(&queries, &keys, 8, 6);
    let out = values(attention.forward(
        q.clone(),
        None,
        table.clone(),
        &host.to_device(&pose, &device),
        None,
    ));

    let mut scrambled = host.clone();
    for (slot, valid) in scrambled.mask.iter().enumerate() {
        if !*valid {
            scrambled.index[slot] = 9 - slot % 3;
            scrambled.relative_query[slot * 3] = 55.0;
            scrambled.relative_key[slot * 3 + 1] = -13.0;
        }
    }
    let masked = values(attention.forward(
        q.clone(),
        None,
        table.clone(),
        &scrambled.to_device(&pose, &device),
        None,
    ));
    assert!(max_difference(&out, &masked) < 1e-6, "masked slots leaked");

    let mut reversed = HostNeighbors::new(8);
    for row in 0..4 {
        for slot in (0..8).rev() {
            let i = row * 8 + slot;
            reversed.index.push(host.index[i]);
            reversed.mask.push(host.mask[i]);
            reversed
                .relative_query
                .extend_from_slice(&host.relative_query[i * 3..i * 3 + 3]);
            reversed
                .relative_key
                .extend_from_slice(&host.relative_key[i * 3..i * 3 + 3]);
        }
    }
    let reordered =
        values(attention.forward(q, None, table, &reversed.to_device(&pose, &device), None));
    assert!(
        max_difference(&out, &reordered) < 1e-5,
        "slot order mattered"
    );
}

#[test]
fn rotary_embedding_depends_only_on_temporal_gaps() {
    let device = Device::flex();
    device.seed(3);
    let pose = PoseEncodingConfig::new(4, 8).init(&device);
    let attention = RelativeAttentionConfig::new(16, 8, 2).init(&device);
    let (queries, keys) = (poses(3, 1.0), poses(6, 2.0));
    let neighbors = host_neighbors(&queries, &keys, 6, 6).to_device(&pose, &device);
    let q = random([3, 16], &device);
    let table = random([6, 16], &device);
    let rotary = |shift: f32| {
        let query: Vec<f32> = (0..18).map(|i| (i / 6) as f32 + 10.0 + shift).collect();
        let key: Vec<f32> = (0..18).map(|i| (i % 6) as f32 + shift).collect();
        Rotary::new(query, key, [3, 6], &device)
    };
    let run =
        |r: &Rotary| values(attention.forward(q.clone(), None, table.clone(), &neighbors, Some(r)));
    let (base, shifted) = (run(&rotary(0.0)), run(&rotary(7.0)));
    assert!(
        max_difference(&base, &shifted) < 1e-4,
        "a common shift changed the output"
    );
    let plain = values(attention.forward(q.clone(), None, table.clone(), &neighbors, None));
    assert!(max_difference(&base, &plain) > 1e-3, "rotary had no effect");
}

#[test]
fn fused_attention_equals_tensor_attention() {
    let device = Device::flex();
    device.seed(4);
    for (d, p, heads) in [(16, 8, 2), (128, 32, 4)] {
        let pose = PoseEncodingConfig::new(4, p).init(&device);
        let attention = RelativeAttentionConfig::new(d, p, heads).init(&device);
        let (queries, keys) = (poses(5, 0.5), poses(12, 3.0));
        let q = random([5, d], &device);
        let bias = random([5, d], &device);
        let table = random([12, d], &device);
        let mut host = host_neighbors(&queries, &keys, 8, 6);
        // The last query has no real neighbour at all.
        host.mask[32..40].fill(false);
        let fused = host.to_device(&pose, &device);
        assert!(
            fused.host().is_some(),
            "lists off autodiff have no host copy"
        );
        let tensors = fused.clone().tensors_only();
        let query: Vec<f32> = (0..40).map(|i| (i / 8 + 3) as f32).collect();
        let key: Vec<f32> = (0..40).map(|i| (i % 8) as f32).collect();
        let rotary = Rotary::new(query, key, [5, 8], &device);
        for rotary in [None, Some(&rotary)] {
            let run = |neighbors| {
                values(attention.forward(
                    q.clone(),
                    Some(bias.clone()),
                    table.clone(),
                    neighbors,
                    rotary,
                ))
            };
            let (a, b) = (run(&fused), run(&tensors));
            let gap = max_difference(&a, &b);
            assert!(gap < 1e-4, "d {d}, rotary {}: gap {gap}", rotary.is_some());
        }
    }
}

fn real_tokens(config: &AmpConfig) -> Vec<SceneTokens> {
    read_scenarios(&data("womd/real6/scenarios.tfrecord"))
        .unwrap()
        .iter()
        .take(4)
        .map(|s| {
            let scene = scenario_to_scene(s, &PolylineChunking::default()).unwrap();
            tokens_of(&scene, config)
        })
        .collect()
}

fn encode(
    encoder: &ContextEncoder,
    pose: &PoseEncoding,
    scenes: &[&SceneTokens],
    config: &AmpConfig,
    device: &Device,
) -> (ContextBatch, Vec<f32>) {
    let batch = ContextBatch::new(scenes, config);
    let features = values(encoder.forward(&batch, pose, None, device).features);
    (batch, features)
}

/// One scene's rows of an encoded table, map rows then agent rows.
fn scene_rows(batch: &ContextBatch, features: &[f32], scene: usize, h: usize) -> Vec<f32> {
    let rows = &batch.scenes[scene];
    rows.map
        .clone()
        .chain(rows.agents.clone())
        .flat_map(|r| features[r * h..(r + 1) * h].to_vec())
        .collect()
}

#[test]
fn context_encoding_is_batch_invariant_and_device_independent() {
    let config = AmpConfig::tiny();
    let device = Device::flex();
    device.seed(4);
    let encoder = ContextEncoder::new(&config, &device);
    let pose = PoseEncodingConfig::new(config.fourier_bands, config.pose_hidden).init(&device);
    let tokens = real_tokens(&config);
    let h = config.hidden;
    let (alone_batch, alone) = encode(&encoder, &pose, &[&tokens[2]], &config, &device);
    let alone = scene_rows(&alone_batch, &alone, 0, h);
    let (batch, together) = encode(
        &encoder,
        &pose,
        &[&tokens[0], &tokens[1], &tokens[2], &tokens[3]],
        &config,
        &device,
    );
    assert!(
        max_difference(&alone, &scene_rows(&batch, &together, 2, h)) < 1e-5,
        "batch mates changed a scene"
    );

    #[allow(deprecated)]
    let ndarray = Device::ndarray();
    let (encoder_nd, pose_nd) = (
        encoder.clone().to_device(&ndarray),
        pose.clone().to_device(&ndarray),
    );
    let (nd_batch, nd) = encode(&encoder_nd, &pose_nd, &[&tokens[2]], &config, &ndarray);
    assert!(
        max_difference(&alone, &scene_rows(&nd_batch, &nd, 0, h)) < 1e-4,
        "flex and ndarray disagree"
    );
}

#[test]
fn context_features_are_se2_invariant() {
    let config = AmpConfig::tiny();
    let device = Device::flex();
    device.seed(5);
    let encoder = ContextEncoder::new(&config, &device);
    let pose = PoseEncodingConfig::new(config.fourier_bands, config.pose_hidden).init(&device);
    let scenario = &read_scenarios(&data("womd/motion_data_one_scenario.tfrecord")).unwrap()[0];
    let scene = scenario_to_scene(scenario, &PolylineChunking::default()).unwrap();
    let moved = transformed(&scene, Pose::new(-640.0, 910.0, 2.2));
    let (_, base) = encode(
        &encoder,
        &pose,
        &[&tokens_of(&scene, &config)],
        &config,
        &device,
    );
    let (_, turned) = encode(
        &encoder,
        &pose,
        &[&tokens_of(&moved, &config)],
        &config,
        &device,
    );
    assert!(
        max_difference(&base, &turned) < 1e-3,
        "context features moved with the frame"
    );
}

#[test]
fn detokenizer_scores_every_mode_and_decodes_the_chosen_ones() {
    use crate::detokenizer::{Anchors, Detokenizer, STATE_VALUES};
    use burn::tensor::Int;
    let config = AmpConfig::tiny();
    let device = Device::flex();
    device.seed(6);
    let anchors = Anchors::spread(&config);
    let detokenizer = Detokenizer::new(&config, &anchors, &device);
    assert_eq!(
        detokenizer.anchors().unwrap(),
        anchors,
        "anchors travel with the module"
    );
    let tokens = random([5, config.hidden], &device);
    let types = Tensor::<1, Int>::from_data(TensorData::new(vec![0i64, 1, 2, 0, 2], [5]), &device);
    let logits = detokenizer.mode_logits(tokens.clone(), types.clone());
    assert_eq!(logits.dims(), [5, config.modes]);
    let modes = Tensor::<1, Int>::from_data(TensorData::new(vec![3i64, 0, 15, 7, 1], [5]), &device);
    let decoded = detokenizer.decode(tokens.clone(), types.clone(), modes);
    assert_eq!(
        decoded.short.dims(),
        [5, config.steps_per_token, STATE_VALUES]
    );
    assert_eq!(
        decoded.long.dims(),
        [5, config.future_steps(), STATE_VALUES]
    );
    assert_eq!(decoded.short_logits.dims(), [5, config.short_modes]);
    // Row 3 alone decodes as it does among the others.
    let one = |t: Tensor<2>| t.slice_dim(0, 3..4);
    let alone = detokenizer.decode(
        one(tokens),
        types.slice_dim(0, 3..4),
        Tensor::<1, Int>::from_data(TensorData::new(vec![7i64], [1]), &device),
    );
    let long = |t: Tensor<3>| t.try_into_vec_as::<f32>().unwrap();
    let all = long(decoded.long);
    let per_row = config.future_steps() * STATE_VALUES;
    assert!(max_difference(&long(alone.long), &all[3 * per_row..4 * per_row]) < 1e-5);
    // The spread anchors fan out forwards and grow with the type's reach.
    let reach = |kind: usize| {
        anchors.long[kind * 2 * config.modes..(kind + 1) * 2 * config.modes]
            .chunks(2)
            .map(|p| p[0].hypot(p[1]))
            .fold(0.0f32, f32::max)
    };
    assert!(reach(0) > reach(2) && reach(2) > reach(1));
    assert!(anchors.long.chunks(2).all(|p| p[0] >= -1e-4));
}
