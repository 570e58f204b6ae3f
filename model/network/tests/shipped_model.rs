//! The model the repository ships loads with this build (the README's first command serves it).

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point

use std::path::PathBuf;

use amp_network::weights;
use burn::{module::Module, prelude::*};

#[test]
fn the_shipped_model_loads_as_the_small_config() {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../weights/small.ampw");
    let network = weights::load(&path, &Device::flex())
        .unwrap_or_else(|e| panic!("the shipped model does not load: {e}"));
    assert_eq!(network.config().name, "small");
    let small = amp_scene::config::AmpConfig::small();
    let shipped = network.config();
    assert_eq!(
        (
            shipped.hidden,
            shipped.encoder_layers,
            shipped.decoder_layers,
            shipped.modes
        ),
        (
            small.hidden,
            small.encoder_layers,
            small.decoder_layers,
            small.modes
        )
    );
    assert!(network.num_params() > 1_000_000, "{}", network.num_params());
}
