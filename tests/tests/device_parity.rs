//! Device parity: the same weights file, loaded on burn's wgpu device (here Mesa's lavapipe, a
//! Vulkan driver that runs on the CPU, which `tests/setup.sh` installs), predicts what the flex
//! CPU device predicts, to 1e-3 m. It shows the network, the engine and the weights file work on
//! a GPU backend's kernels (shaders compiled by CubeCL); it says nothing of GPU speed, since
//! lavapipe is a CPU emulation. This crate's tests turn amp-network's `wgpu` feature on (a
//! dev-dependency), so the test build has it and the default build does not.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point

use amp_network::{
    AmpNetwork, Anchors,
    engine::{DecodeRequest, Engine, SceneState, Selection},
    weights,
};
use amp_scene::{PolylineChunking, config::AmpConfig};
use amp_test_kit::{data, scenes::tokens_of};
use amp_womd::{read_scenarios, scenario_to_scene};
use burn::{prelude::*, tensor::DeviceKind};

/// Every returned trajectory of a scene decoded to `horizon` on `device`: (probability, x, y).
fn decode(net: &amp_network::AmpNetwork, device: &Device, horizon: usize) -> Vec<[f64; 3]> {
    let scenarios = read_scenarios(&data("womd/real6/scenarios.tfrecord")).unwrap();
    let scene = scenario_to_scene(&scenarios[1], &PolylineChunking::default()).unwrap();
    let tokens = tokens_of(&scene, net.config());
    let engine = Engine::new(net, device.clone());
    let request = DecodeRequest::new(net.config(), &tokens, horizon)
        .with_decode_modes(8)
        .with_joint_rollout([0, 1], 4);
    let (mut state, _) = engine.prefill(&[request]).unwrap().remove(0);
    while !state.is_finished() {
        engine.step(&mut [&mut state]).unwrap();
    }
    assert!(
        !state.finish_joint(3, 1.0).is_empty(),
        "the scene has a pair: the joint path is compared too"
    );
    flatten(&state, &Selection::of(net.config()))
}

fn flatten(state: &SceneState, selection: &Selection) -> Vec<[f64; 3]> {
    let marginal = state
        .finish(6, selection)
        .into_iter()
        .flat_map(|a| a.trajectories);
    let joint = state
        .finish_joint(3, selection.nms_distance)
        .into_iter()
        .flat_map(|j| j.agents);
    marginal
        .chain(joint)
        .flat_map(|t| {
            let p = f64::from(t.probability);
            t.states.into_iter().map(move |s| [p, s.x, s.y])
        })
        .collect()
}

#[test]
fn the_wgpu_device_predicts_what_the_cpu_predicts() {
    let config = AmpConfig::tiny();
    let cpu = Device::flex();
    cpu.seed(41);
    let net = AmpNetwork::new(&config, &Anchors::spread(&config), &cpu);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("tiny.ampw");
    weights::save(&net, &path).unwrap();
    let gpu = Device::wgpu(DeviceKind::DefaultDevice);
    let on_gpu = weights::load(&path, &gpu).unwrap();
    assert_eq!(on_gpu.config(), net.config());

    let expected = decode(&net, &cpu, 4);
    let got = decode(&on_gpu, &gpu, 4);
    assert_eq!(got.len(), expected.len());
    let worst = got
        .iter()
        .zip(&expected)
        .flat_map(|(g, e)| g.iter().zip(e).map(|(a, b)| (a - b).abs()))
        .fold(0.0, f64::max);
    assert!(worst < 1e-3, "wgpu and flex differ by {worst}");
}
