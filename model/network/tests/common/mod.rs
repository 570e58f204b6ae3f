//! What the network's test files share: real scenes and a seeded random network.

use amp_network::{AmpNetwork, Anchors};
use amp_scene::{PolylineChunking, Scene, config::AmpConfig};
use amp_test_kit::data;
use amp_womd::{read_scenarios, scenario_to_scene};
use burn::prelude::*;

/// The first `count` real WOMD scenes of the shared data.
pub(crate) fn real_scenes(count: usize) -> Vec<Scene> {
    read_scenarios(&data("womd/real6/scenarios.tfrecord"))
        .unwrap()
        .iter()
        .take(count)
        .map(|s| scenario_to_scene(s, &PolylineChunking::default()).unwrap())
        .collect()
}

/// A network of `config` with random weights drawn from `seed`, on the flex device.
pub(crate) fn network(config: &AmpConfig, seed: u64) -> (AmpNetwork, Device) {
    let device = Device::flex();
    device.seed(seed);
    (
        AmpNetwork::new(config, &Anchors::spread(config), &device),
        device,
    )
}
