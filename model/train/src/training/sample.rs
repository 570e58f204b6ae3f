//! Training samples: a WOMD scenario cut into the tokens the network reads and the ground
//! truth its losses compare with.
//!
//! The targets are the scenario's tracks to predict plus, as in the paper's recipe, non-static
//! non-focal agents (moving more than 1 m over the horizon), up to the decoder's focal limit.
//! Every target must be valid over the whole horizon: teacher forcing feeds its future back as
//! tokens, and a hole would be a token of nothing.

use std::collections::HashMap;

use amp_scene::{
    MAX_FOCAL_AGENTS, PolylineChunking,
    config::AmpConfig,
    tokens::{Pose, SceneTokens},
};
use amp_support::seeded::mix;
use amp_womd::{WomdError, pb, scenario_to_scene};

/// A non-focal agent must move at least this far over the horizon to become a target, metres.
const MIN_EXTRA_TARGET_MOTION: f64 = 1.0;

/// The dense-future ground truth of one context agent token.
#[derive(Clone, Debug, PartialEq)]
pub struct DenseTarget {
    /// `future_steps * 2` positions in the token's frame (zero where invalid).
    pub positions: Vec<f32>,
    /// Which of the `future_steps` positions are real.
    pub mask: Vec<bool>,
}

/// One scenario, ready for the teacher-forced forward and the losses.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainingSample {
    /// The scenario id.
    pub id: String,
    /// Its tokens with the targets as focal agents.
    pub tokens: SceneTokens,
    /// Per target, its `future_steps` ground-truth poses (10 Hz, first 0.1 s after now).
    pub futures: Vec<Vec<Pose>>,
    /// Per context agent token (in `tokens.context_agents` order), its dense target; only the
    /// tokens that end at the current step carry one, the others are fully masked.
    pub dense: Vec<DenseTarget>,
}

/// Cuts a scenario into a sample; `None` when no target is valid over the whole horizon.
/// `seed` decides which extra targets are taken when there are more than fit.
pub fn training_sample(
    scenario: &pb::Scenario,
    config: &AmpConfig,
    seed: u64,
) -> Result<Option<TrainingSample>, WomdError> {
    let chunking = PolylineChunking {
        max_points: config.map_points,
        ..PolylineChunking::default()
    };
    let mut scene = scenario_to_scene(scenario, &chunking)?;
    let current = usize::try_from(scenario.current_time_index()).unwrap_or(0);
    let horizon = config.future_steps();
    let tracks: HashMap<i32, &pb::Track> = scenario.tracks.iter().map(|t| (t.id(), t)).collect();
    let future_of = |agent: usize| -> Option<Vec<Pose>> {
        let track = tracks.get(&scene.agents[agent].id)?;
        track
            .states
            .get(current + 1..=current + horizon)?
            .iter()
            .map(|s| {
                s.valid()
                    .then(|| Pose::new(s.center_x(), s.center_y(), f64::from(s.heading())))
            })
            .collect()
    };

    let mut targets: Vec<(usize, Vec<Pose>)> = scene
        .focal
        .iter()
        .filter_map(|&a| future_of(a).map(|f| (a, f)))
        .collect();
    let mut extras: Vec<(u64, usize, Vec<Pose>)> = (0..scene.agents.len())
        .filter(|a| config.ablation.extra_targets && !scene.focal.contains(a))
        .filter(|&a| {
            let agent = &scene.agents[a];
            agent.is_drivable()
        })
        .filter_map(|a| {
            let future = future_of(a)?;
            let now = scene.agents[a].current();
            let end = future.last()?;
            ((end.x - now.x).hypot(end.y - now.y) > MIN_EXTRA_TARGET_MOTION)
                .then(|| (mix(seed ^ u64::from(scene.agents[a].id as u32)), a, future))
        })
        .collect();
    extras.sort_by_key(|(key, a, _)| (*key, *a));
    for (_, a, future) in extras {
        if targets.len() >= MAX_FOCAL_AGENTS {
            break;
        }
        targets.push((a, future));
    }
    targets.truncate(MAX_FOCAL_AGENTS);
    if targets.is_empty() {
        return Ok(None);
    }
    scene.focal = targets.iter().map(|(a, _)| *a).collect();
    let tokens = SceneTokens::new(&scene, &scene.map, config);
    let dense = tokens
        .context_agents
        .iter()
        .map(|token| {
            let mut positions = vec![0.0; horizon * 2];
            let mut mask = vec![false; horizon];
            let last = token.step + 1 == config.history_tokens;
            let agent = &scene.agents[token.agent];
            if let (true, true, Some(track)) = (last, agent.current().valid, tracks.get(&agent.id))
            {
                let future = track.states.iter().skip(current + 1).take(horizon);
                for (t, state) in future.enumerate().filter(|(_, s)| s.valid()) {
                    let [x, y] = token.pose.to_local(state.center_x(), state.center_y());
                    positions[2 * t] = x as f32;
                    positions[2 * t + 1] = y as f32;
                    mask[t] = true;
                }
            }
            DenseTarget { positions, mask }
        })
        .collect();
    Ok(Some(TrainingSample {
        id: scenario.scenario_id().to_owned(),
        tokens,
        futures: targets.into_iter().map(|(_, f)| f).collect(),
        dense,
    }))
}
