#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point
#![allow(dead_code)] // each test binary uses its own share of these helpers

//! Paths of the shared real test data. The data must be there: a test that cannot find it
//! fails, it never skips.

use std::path::PathBuf;

use amp_model::{
    config::AmpConfig,
    scene::{Scene, SceneMap},
    tokens::{Pose, SceneTokens},
};
use burn::prelude::*;

pub(crate) fn data(relative: &str) -> PathBuf {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/data")
        .join(relative);
    assert!(
        path.exists(),
        "test data {} is missing: the shared/ folder must sit beside the checkout",
        path.display()
    );
    path
}

/// The scene moved by `motion`: every position, heading and velocity.
pub(crate) fn transformed(scene: &Scene, motion: Pose) -> Scene {
    let mut out = scene.clone();
    let (s, c) = motion.heading.sin_cos();
    for agent in &mut out.agents {
        for state in agent.history.iter_mut().filter(|s| s.valid) {
            [state.x, state.y] = motion.to_world(state.x, state.y);
            state.heading += motion.heading as f32;
            let (vx, vy) = (f64::from(state.vx), f64::from(state.vy));
            state.vx = (c * vx - s * vy) as f32;
            state.vy = (s * vx + c * vy) as f32;
        }
    }
    if let SceneMap::Inline(map) = &mut out.map {
        for p in map.polylines.iter_mut().flat_map(|p| p.points.iter_mut()) {
            *p = motion.to_world(p[0], p[1]);
        }
    }
    out
}

pub(crate) fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.try_into_vec_as::<f32>().unwrap()
}

pub(crate) fn max_difference(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

/// A deterministic shuffle (a fixed-seed Fisher-Yates).
pub(crate) fn shuffle<T>(items: &mut [T], seed: u64) {
    let mut state = seed;
    for i in (1..items.len()).rev() {
        state = state
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        items.swap(i, (state >> 33) as usize % (i + 1));
    }
}

pub(crate) fn tokens_of(scene: &Scene, config: &AmpConfig) -> SceneTokens {
    let SceneMap::Inline(map) = &scene.map else {
        panic!()
    };
    SceneTokens::new(scene, map, config)
}
