//! The training loop on SUMO scenarios with the `tiny` network: it learns, it is reproducible,
//! and a resumed run is the uninterrupted run.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point

use amp_network::{AmpNetwork, Anchors};
use amp_scene::config::AmpConfig;
use amp_test_kit::data;
use amp_train::training::{TrainOptions, Trainer, TrainingSample, fit_anchors, training_sample};
use amp_womd::read_scenarios;
use burn::prelude::*;

/// Held by each test that seeds the device's random generator for its whole run: the
/// generator is the process's, so two such tests running at once interleave their draws (and
/// the reproducibility test then fails).
static SEEDED: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn seeded() -> std::sync::MutexGuard<'static, ()> {
    SEEDED
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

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
    let _seeded = seeded();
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

/// Every gradient of `trainer`'s parameters in `grads`, in module order.
fn gradients_of(trainer: &Trainer, grads: &burn::optim::GradientsParams) -> Vec<f32> {
    struct Values<'a>(&'a burn::optim::GradientsParams, Vec<f32>);
    impl burn::module::ModuleVisitor for Values<'_> {
        fn visit_float<const D: usize>(&mut self, param: &burn::module::Param<Tensor<D>>) {
            if let Some(g) = self.0.get::<D>(param.id) {
                self.1.extend(g.try_into_vec_as::<f32>().unwrap());
            }
        }
    }
    let mut values = Values(grads, Vec::new());
    trainer.network().visit(&mut values);
    values.1
}

#[test]
fn a_batch_split_across_devices_has_the_whole_batch_gradient() {
    let _seeded = seeded();
    let config = AmpConfig::tiny();
    let train = samples(&config, 5);
    let anchors = fit_anchors(&train, &config, 1);
    let refs: Vec<&TrainingSample> = train.iter().collect();
    // BatchNorm frozen and dropout off from the start: nothing but the split differs.
    let frozen = TrainOptions {
        freeze_batch_norm_from: 0,
        dropout_off_last: 4,
        ..options(4)
    };
    let build = || {
        let device = Device::flex();
        device.seed(5);
        let network = AmpNetwork::new(&config, &anchors, &device);
        Trainer::new(network, frozen.clone(), &device.autodiff()).unwrap()
    };
    let alone = build();
    let (whole, whole_loss) = alone.gradients(&refs).unwrap();
    // Shards of 2, 2 and 1 scenes: flex, the ndarray device (another backend: the gradients
    // cross devices) and a second worker on flex.
    #[allow(deprecated)]
    let others = [Device::ndarray().autodiff(), Device::flex().autodiff()];
    let mut split = build().with_replicas(&others);
    let (parts, split_loss) = split.gradients(&refs).unwrap();

    let expected = gradients_of(&alone, &whole);
    let got = gradients_of(&split, &parts);
    assert_eq!(got.len(), expected.len());
    assert!(
        expected.len() > weights_of(&alone).len() / 2,
        "the trained parameters' gradients"
    );
    let scale = expected.iter().fold(0.0f32, |m, g| m.max(g.abs()));
    assert!(scale > 0.0);
    let worst = got
        .iter()
        .zip(&expected)
        .fold(0.0f32, |m, (a, b)| m.max((a - b).abs()));
    assert!(
        worst <= 1e-3 * scale,
        "gradients differ by {worst} (largest {scale})"
    );
    let relative = (split_loss.total - whole_loss.total).abs() / whole_loss.total;
    assert!(
        relative < 1e-5,
        "loss {} vs {}",
        split_loss.total,
        whole_loss.total
    );
    assert!((split_loss.reg_dense - whole_loss.reg_dense).abs() < 1e-4 * whole_loss.total);

    // A batch smaller than the devices leaves some idle; training goes on.
    let (_, one) = split.gradients(&refs[..1]).unwrap();
    let (_, one_alone) = alone.gradients(&refs[..1]).unwrap();
    assert!((one.total - one_alone.total).abs() < 1e-5 * one_alone.total);
    split.run_epoch(&train, &train, &mut |_| {}).unwrap();
    assert_eq!(split.state().steps, 3);
    assert!(
        split
            .state()
            .curve
            .iter()
            .all(|p| p.train.total.is_finite())
    );
}

#[test]
fn the_ablation_switches_of_training_leave_out_extra_targets_and_the_short_classifier() {
    let full = AmpConfig::tiny();
    let mut ablated = AmpConfig::tiny();
    ablated.ablation.extra_targets = false;
    ablated.ablation.short_goals = false;
    // Real scenes: few tracks to predict among many moving agents (the SUMO scenes already
    // predict up to 8, which leaves extras no room).
    let scenarios = read_scenarios(&data("womd/real6/scenarios.tfrecord")).unwrap();
    let (mut with_extras, mut without) = (0, 0);
    for scenario in &scenarios {
        let asked: Vec<i32> = amp_womd::tracks_to_predict(scenario)
            .map(|t| t.id())
            .collect();
        if let Some(sample) = training_sample(scenario, &ablated, 7).unwrap() {
            let scene = sample.tokens.focal.len();
            without += scene;
            assert!(scene <= asked.len(), "only the tracks to predict");
        }
        if let Some(sample) = training_sample(scenario, &full, 7).unwrap() {
            with_extras += sample.tokens.focal.len();
        }
    }
    assert!(
        with_extras > without && without > 0,
        "{with_extras} targets with extras, {without} without"
    );
    let _seeded = seeded();
    let loss = |config: &AmpConfig| {
        let samples = samples(config, 4);
        let anchors = fit_anchors(&samples, config, 1);
        trainer(config, &anchors, 1)
            .validate(&samples)
            .unwrap()
            .unwrap()
    };
    let on = loss(&full);
    let off = loss(&ablated);
    assert!(on.cls_short > 0.0);
    assert_eq!(off.cls_short, 0.0, "the classifier is not trained");
    let others = off.reg_short + off.reg_long + off.cls_long + off.reg_dense;
    assert!((off.total - others).abs() < 1e-4 * off.total.abs().max(1.0));
}

#[test]
fn without_the_batch_norm_freeze_the_statistics_follow_the_data_after_the_freeze_epoch() {
    let _seeded = seeded();
    // Learning rate 0 and the freeze from the first epoch: only BatchNorm's running statistics
    // can change what validation (which reads them) sees.
    for (freeze, moves) in [(true, false), (false, true)] {
        let mut config = AmpConfig::tiny();
        config.ablation.batch_norm_freeze = freeze;
        let train = samples(&config, 4);
        let anchors = fit_anchors(&train, &config, 1);
        let device = Device::flex();
        device.seed(5);
        let network = AmpNetwork::new(&config, &anchors, &device);
        let frozen_at_once = TrainOptions {
            learning_rate: 0.0,
            freeze_batch_norm_from: 0,
            ..options(1)
        };
        let mut trainer = Trainer::new(network, frozen_at_once, &device.autodiff()).unwrap();
        let before = trainer.validate(&train).unwrap().unwrap().total;
        trainer.run_epoch(&train, &train, &mut |_| {}).unwrap();
        let after = trainer.validate(&train).unwrap().unwrap().total;
        assert_eq!(
            (after - before).abs() > 1e-6 * before.abs(),
            moves,
            "freeze {freeze}: validation loss {before} -> {after}"
        );
    }
}
