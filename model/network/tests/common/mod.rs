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

/// Held while a network is drawn: the device's generator is the process's, so two tests
/// drawing at once (the test harness runs them on threads) would interleave their draws.
static DRAWING: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// A network of `config` with random weights drawn from `seed`, on the flex device.
pub(crate) fn network(config: &AmpConfig, seed: u64) -> (AmpNetwork, Device) {
    let _drawing = DRAWING
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    let device = Device::flex();
    device.seed(seed);
    (
        AmpNetwork::new(config, &Anchors::spread(config), &device),
        device,
    )
}
