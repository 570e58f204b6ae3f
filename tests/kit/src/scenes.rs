//! Scenes moved and shuffled, for the equivariance and invariance properties.

use amp_scene::{
    Scene,
    config::AmpConfig,
    tokens::{Pose, SceneTokens},
};

/// The scene moved by `motion`: every position, heading and velocity.
pub fn transformed(scene: &Scene, motion: Pose) -> Scene {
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
    for p in out
        .map
        .polylines
        .iter_mut()
        .flat_map(|p| p.points.iter_mut())
    {
        *p = motion.to_world(p[0], p[1]);
    }
    out
}

/// A deterministic shuffle (a fixed-seed Fisher-Yates).
pub fn shuffle<T>(items: &mut [T], seed: u64) {
    let mut state = seed;
    for i in (1..items.len()).rev() {
        state = state
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        items.swap(i, (state >> 33) as usize % (i + 1));
    }
}

/// The tokens of a scene.
pub fn tokens_of(scene: &Scene, config: &AmpConfig) -> SceneTokens {
    SceneTokens::new(scene, &scene.map, config)
}
