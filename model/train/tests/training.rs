//! The training loop on SUMO scenarios with the `tiny` network: it learns, it is reproducible,
//! and a resumed run is the uninterrupted run.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point

use amp_network::{AmpNetwork, Anchors};
use amp_scene::config::AmpConfig;
use amp_test_kit::data;
use amp_train::training::{TrainOptions, Trainer, TrainingSample, fit_anchors, training_sample};
use amp_womd::read_scenarios;
use burn::prelude::*;

fn samples(config: &AmpConfig, count: usize) -> Vec<TrainingSample> {
    read_scenarios(&data("womd/metrics/sumo40/scenarios.tfrecord"))
        .unwrap()
        .iter()
        .filter_map(|s| training_sample(s, config, 7).unwrap())
        .take(count)
        .collect()
}

fn options(epochs: usize) -> TrainOptions {
    TrainOptions {
        epochs,
        batch_size: 2,
        learning_rate: 3e-3,
        lr_halvings: vec![3],
        weight_decay: 1e-4,
        grad_clip: 1.0,
        freeze_batch_norm_from: 2,
        dropout_off_last: 1,
        seed: 11,
    }
}

fn trainer(config: &AmpConfig, anchors: &Anchors, epochs: usize) -> Trainer {
    let device = Device::flex();
    device.seed(5);
    let network = AmpNetwork::new(config, anchors, &device);
    Trainer::new(network, options(epochs), &device.autodiff()).unwrap()
}

/// Every parameter value, in module order (the ids of a fresh network differ, its values must
/// not).
fn weights_of(trainer: &Trainer) -> Vec<f32> {
    struct Values(Vec<f32>);
    impl burn::module::ModuleVisitor for Values {
        fn visit_float<const D: usize>(&mut self, param: &burn::module::Param<Tensor<D>>) {
            self.0.extend(param.val().try_into_vec_as::<f32>().unwrap());
        }
    }
    let mut values = Values(Vec::new());
    trainer.network().visit(&mut values);
    values.0
}

#[test]
fn samples_hold_every_target_with_a_full_future() {
    let config = AmpConfig::tiny();
    let all = samples(&config, 40);
    assert!(all.len() >= 30, "{} samples", all.len());
    for s in &all {
        assert!(!s.futures.is_empty() && s.futures.len() <= 8);
        assert_eq!(s.futures.len(), s.tokens.focal.len());
        assert!(s.futures.iter().all(|f| f.len() == config.future_steps()));
        assert_eq!(s.dense.len(), s.tokens.context_agents.len());
    }
    assert!(
        all.iter()
            .any(|s| s.dense.iter().any(|d| d.mask.iter().any(|&m| m)))
    );
    let anchors = fit_anchors(&all, &config, 1);
    assert_eq!(anchors.long.len(), 3 * config.modes * 2);
    assert_eq!(anchors.short.len(), 3 * config.short_modes * 2);
    assert_eq!(fit_anchors(&all, &config, 1), anchors, "seeded");
    // Vehicles travel: their furthest 8 s anchor is tens of metres out.
    let reach = anchors.long[..config.modes * 2]
        .chunks(2)
        .map(|p| p[0].hypot(p[1]))
        .fold(0.0f32, f32::max);
    assert!(reach > 20.0, "vehicle anchors reach {reach} m");
}

#[test]
fn training_lowers_the_loss_reproducibly_and_resumes_exactly() {
    let config = AmpConfig::tiny();
    let train = samples(&config, 4);
    let anchors = fit_anchors(&train, &config, 1);

    let mut straight = trainer(&config, &anchors, 4);
    let before = straight.validate(&train).unwrap().unwrap();
    for _ in 0..4 {
        straight.run_epoch(&train, &train, &mut |_| {}).unwrap();
    }
    let after = straight.validate(&train).unwrap().unwrap();
    assert!(
        after.total < 0.8 * before.total,
        "loss {} -> {}",
        before.total,
        after.total
    );
    assert!(after.reg_long < before.reg_long && after.cls_long < before.cls_long);
    assert_eq!(straight.state().steps, 8);
    assert_eq!(straight.state().curve.len(), 8);
    assert!(
        straight
            .state()
            .curve
            .iter()
            .all(|p| p.train.total.is_finite())
    );

    let mut again = trainer(&config, &anchors, 4);
    for _ in 0..4 {
        again.run_epoch(&train, &train, &mut |_| {}).unwrap();
    }
    assert!(
        weights_of(&again) == weights_of(&straight),
        "same seed, same weights"
    );

    let dir = tempfile::tempdir().unwrap();
    let mut first = trainer(&config, &anchors, 4);
    first.run_epoch(&train, &train, &mut |_| {}).unwrap();
    first.run_epoch(&train, &train, &mut |_| {}).unwrap();
    first.save(dir.path()).unwrap();
    drop(first);
    let device = Device::flex().autodiff();
    let mut resumed = Trainer::resume(dir.path(), options(4), &device).unwrap();
    assert_eq!(resumed.state().epochs_done, 2);
    resumed.run_epoch(&train, &train, &mut |_| {}).unwrap();
    resumed.run_epoch(&train, &train, &mut |_| {}).unwrap();
    assert!(
        weights_of(&resumed) == weights_of(&straight),
        "resumed = uninterrupted"
    );
}
