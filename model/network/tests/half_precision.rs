//! Half precision: the shipped weights file (f32) loaded on a flex device computing in f16
//! holds f16 parameters and predicts what the same file predicts in f32 on the ndarray device,
//! every end point within 0.25 m after 8 s (0.08 m measured with the shipped model). Its own
//! test file: a device's float type is set once per process, before its first tensor, and flex
//! is one device for the whole process.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point

use amp_network::{
    AmpNetwork,
    devices::{DeviceChoice, Precision},
    engine::{DecodeRequest, Engine, Selection, Trajectory},
    weights,
};
use amp_scene::PolylineChunking;
use amp_test_kit::{data, scenes::tokens_of};
use amp_womd::{read_scenarios, scenario_to_scene};
use burn::{module::ModuleVisitor, prelude::*, tensor::DType};

/// Every returned trajectory of every focal agent of a real scene, decoded on `device`.
fn predict(net: &AmpNetwork, device: &Device) -> Vec<Vec<Trajectory>> {
    predict_on(&Engine::new(net, device.clone()))
}

/// [`predict`] through `engine`.
fn predict_on(engine: &Engine<'_>) -> Vec<Vec<Trajectory>> {
    let net = engine.network();
    let scenarios = read_scenarios(&data("womd/real6/scenarios.tfrecord")).unwrap();
    let scene = scenario_to_scene(&scenarios[1], &PolylineChunking::default()).unwrap();
    let tokens = tokens_of(&scene, net.config());
    let request =
        DecodeRequest::new(net.config(), &tokens, net.config().future_tokens).with_decode_modes(16);
    let (mut state, _) = engine.prefill(&[request]).unwrap().remove(0);
    while !state.is_finished() {
        engine.step(&mut [&mut state]).unwrap();
    }
    state
        .finish(6, &Selection::of(net.config()))
        .into_iter()
        .map(|a| a.trajectories)
        .collect()
}

struct Dtypes(Vec<DType>);

impl ModuleVisitor for Dtypes {
    fn visit_float<const D: usize>(&mut self, param: &burn::module::Param<Tensor<D>>) {
        self.0.push(param.val().dtype());
    }
}

#[test]
fn f16_on_flex_predicts_what_f32_predicts() {
    let half = Precision::F16.device(DeviceChoice::Flex).unwrap();
    let full = Precision::F32.device(DeviceChoice::Ndarray).unwrap();
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../weights/small.ampw");
    let on_half = weights::load(&path, &half).unwrap();
    let on_full = weights::load(&path, &full).unwrap();
    let mut dtypes = Dtypes(Vec::new());
    on_half.visit(&mut dtypes);
    assert!(!dtypes.0.is_empty() && dtypes.0.iter().all(|d| *d == DType::F16));
    let again = Precision::Bf16.device(DeviceChoice::Flex).unwrap_err();
    assert!(
        again.contains("AlreadyInitialized"),
        "the type is set once: {again}"
    );

    let expected = predict(&on_full, &full);
    let got = predict(&on_half, &half);
    assert_eq!(got.len(), expected.len());
    // Each f32 trajectory's end against the nearest f16 end of the same agent: the modes
    // kept may swap places where two scores tie within f16's rounding.
    let mut worst = 0.0f64;
    for (g, e) in got.iter().zip(&expected) {
        assert_eq!(g.len(), e.len());
        for t in e {
            let end = t.states.last().unwrap();
            let nearest = g
                .iter()
                .map(|u| {
                    let other = u.states.last().unwrap();
                    (other.x - end.x).hypot(other.y - end.y)
                })
                .fold(f64::INFINITY, f64::min);
            worst = worst.max(nearest);
        }
    }
    eprintln!("worst end-point difference {worst} m");
    assert!(worst < 0.25, "f16 and f32 end points differ by {worst} m");

    // Map tokens cached in f16 (found as f32 host values, made f16 again) change nothing.
    let cached = Engine::new(&on_half, half.clone()).with_map_cache(4096);
    assert_eq!(predict_on(&cached), got);
    assert_eq!(predict_on(&cached), got);
    let stats = cached.map_cache_stats().unwrap();
    assert!(stats.hits > 0 && stats.hits == stats.misses, "{stats:?}");
}
