//! Evaluation on real scenarios with a random `tiny` network: every track to predict gets six
//! 8 s trajectories in both flavours, the submission scores, and the picture is well-formed SVG.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point

use amp_network::{AmpNetwork, Anchors};
use amp_scene::config::AmpConfig;
use amp_test_kit::data;
use amp_train::evaluation::{Decoding, predict_scenarios, render::render_svg, to_submission};
use amp_womd::{
    metrics::{MetricsConfig, compute_metrics},
    read_scenarios,
};
use burn::prelude::*;

#[test]
fn predictions_cover_every_target_score_and_render() {
    let config = AmpConfig::tiny();
    let device = Device::flex();
    device.seed(2);
    let network = AmpNetwork::new(&config, &Anchors::spread(&config), &device);
    let scenarios = read_scenarios(&data("womd/metrics/real/scenarios.tfrecord")).unwrap();
    let mut seen = Vec::new();
    let decoding = Decoding {
        batch: 2,
        decode_modes: usize::MAX,
    };
    let predictions = predict_scenarios(&network, &device, &scenarios, decoding, &mut |n| {
        seen.push(n)
    })
    .unwrap();
    assert_eq!(seen, vec![2]);
    assert_eq!(predictions.len(), scenarios.len());
    for (scenario, prediction) in scenarios.iter().zip(&predictions) {
        assert_eq!(prediction.scenario_id, scenario.scenario_id());
        assert_eq!(prediction.objects.len(), scenario.tracks_to_predict.len());
        for object in &prediction.objects {
            for set in [&object.fused, &object.independent] {
                assert_eq!(set.len(), 6);
                assert!(
                    set.iter()
                        .all(|(_, states)| states.len() == config.future_steps())
                );
                let total: f32 = set.iter().map(|(p, _)| p).sum();
                assert!((total - 1.0).abs() < 1e-4, "probabilities sum to {total}");
            }
        }
        let svg = render_svg(scenario, prediction);
        let doc = roxmltree::Document::parse(&svg).unwrap();
        let red = doc
            .descendants()
            .filter(|n| n.has_tag_name("polyline") && n.attribute("stroke") == Some("#d62728"))
            .count();
        assert_eq!(red, 6 * prediction.objects.len());
    }
    for independent in [false, true] {
        let submission = to_submission(&predictions, "test", independent);
        let report = compute_metrics(&MetricsConfig::challenge(), &scenarios, &submission).unwrap();
        assert!(report.metrics["TYPE_VEHICLE_15"].min_fde > 0.0);
    }
}
