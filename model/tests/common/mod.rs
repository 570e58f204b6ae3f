#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point
#![allow(dead_code)] // each test binary uses its own share of these helpers

//! Paths of the shared real test data. The data must be there: a test that cannot find it
//! fails, it never skips.

use std::path::PathBuf;

use amp_model::{
    scene::{Scene, SceneMap},
    tokens::Pose,
};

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
