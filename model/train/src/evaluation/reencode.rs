//! The re-encoding mode of closed-loop rollouts, as served traffic models run today: every
//! 0.5 s each rollout's history window is rebuilt from what it simulated so far and the
//! network re-run from scratch on it (observed tokens, map encoding, first-token heads) to
//! decode one token. The measured ablation of the engine's KV-cached rollouts, which encode
//! the observed prefix and the map once and each simulated token once.
//!
//! With [`RolloutSettings::window_tokens`] above 1 each window decodes that many tokens before
//! it is rebuilt: what a session's re-anchor does every 16 tokens, so the same code measures
//! what a re-anchor costs in realism (a window of the whole horizon is the cached rollout).
//!
//! Rollout `r` is one scene of its own at every window (its history differs from the other
//! rollouts' after the first token), decoded with [`DecodePlan::from_rollout`] so that its
//! draws use rollout `r`'s generator: a window re-draws the goal mode from its own
//! probabilities with the same uniform, so the mode changes only where they moved. The map is
//! tokenized once per scene (geometry, not the network); non-simulated agents hold their pose
//! (as in the submission), or stay unobserved.

use amp_network::engine::{DecodePlan, DecodeRequest, Engine, SceneState, Trajectory};
use amp_scene::{
    AgentState, HISTORY_STEPS, Map, Scene,
    config::AmpConfig,
    tokens::{EncodedMap, STEP_SECONDS, SceneTokens, future_states},
    wrap_angle,
};

use super::{EvalError, rollouts::RolloutSettings};

/// Per scene, per rollout, every focal agent's `settings.horizon` tokens of states (request
/// order): [`SceneState::finish_rollouts`]'s shape. Scenes without focal agents get none.
pub fn reencoded_rollouts(
    engine: &Engine<'_>,
    config: &AmpConfig,
    scenes: &[Scene],
    settings: RolloutSettings,
) -> Result<Vec<Vec<Vec<Trajectory>>>, EvalError> {
    let count = settings.rollouts.max(1);
    let maps: Vec<EncodedMap> = scenes
        .iter()
        .map(|s| EncodedMap::new(&s.map, config))
        .collect();
    // One window per (scene, rollout) with focal agents, scene-major.
    let mut windows: Vec<(usize, usize, Scene)> = Vec::new();
    for (s, scene) in scenes.iter().enumerate() {
        if scene.focal.is_empty() {
            continue;
        }
        let agents_only = Scene {
            id: scene.id.clone(),
            agents: scene.agents.clone(),
            map: Map::default(),
            focal: scene.focal.clone(),
        };
        windows.extend((0..count).map(|r| (s, r, agents_only.clone())));
    }
    let mut rolled: Vec<Vec<Trajectory>> = windows
        .iter()
        .map(|(_, _, w)| {
            w.focal
                .iter()
                .map(|_| Trajectory {
                    mode: 0,
                    probability: 0.0,
                    states: Vec::new(),
                })
                .collect()
        })
        .collect();
    let horizon = settings.horizon.clamp(1, config.future_tokens.max(1));
    let mut done = 0;
    while done < horizon {
        let chunk = settings.window_tokens.clamp(1, horizon - done);
        let tokens: Vec<SceneTokens> = windows
            .iter()
            .map(|(s, _, w)| SceneTokens::with_encoded_map(w, &maps[*s], config))
            .collect();
        let requests: Vec<DecodeRequest<'_>> = windows
            .iter()
            .zip(&tokens)
            .map(|((_, r, _), t)| DecodeRequest {
                plan: settings
                    .plan(DecodePlan::new(config, t, chunk), 1)
                    .from_rollout(*r),
                tokens: t,
            })
            .collect();
        let mut states: Vec<SceneState> = engine
            .prefill(&requests)?
            .into_iter()
            .map(|(s, _)| s)
            .collect();
        engine.decode_to_end(&mut states)?;
        for ((window, state), out) in windows.iter_mut().zip(&states).zip(&mut rolled) {
            let decoded = state
                .finish_rollouts()
                .into_iter()
                .next()
                .unwrap_or_default();
            for (agent, trajectory) in out.iter_mut().zip(&decoded) {
                if done == 0 {
                    agent.mode = trajectory.mode;
                    agent.probability = trajectory.probability;
                }
                agent.states.extend_from_slice(&trajectory.states);
            }
            advance(&mut window.2, &decoded);
        }
        done += chunk;
    }
    let mut out: Vec<Vec<Vec<Trajectory>>> = vec![Vec::new(); scenes.len()];
    for ((s, _, _), agents) in windows.iter().zip(rolled) {
        out[*s].push(agents);
    }
    Ok(out)
}

/// Slides `scene`'s history window over the states just decoded: each focal agent's history
/// gains them (velocities by differences), every other agent holds its current pose if it
/// has one.
fn advance(scene: &mut Scene, decoded: &[Trajectory]) {
    let Scene { agents, focal, .. } = scene;
    for (a, agent) in agents.iter_mut().enumerate() {
        let new: Vec<AgentState> = match focal.iter().position(|&f| f == a) {
            Some(k) => {
                let poses = decoded.get(k).map_or(&[][..], |t| &t.states[..]);
                future_states(agent.current_pose(), poses, STEP_SECONDS)
                    .into_iter()
                    .map(|state| AgentState {
                        heading: wrap_angle(state.heading),
                        ..state
                    })
                    .collect()
            }
            None => {
                let held = AgentState {
                    vx: 0.0,
                    vy: 0.0,
                    ..*agent.current()
                };
                let steps = decoded.first().map_or(0, |t| t.states.len());
                vec![held; steps]
            }
        };
        let shift = new.len().min(HISTORY_STEPS);
        agent.history.rotate_left(shift);
        agent.history[HISTORY_STEPS - shift..].copy_from_slice(&new[new.len() - shift..]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use amp_scene::{
        synthetic::{SceneSize, womd_like_scene},
        tokens::Pose,
    };

    #[test]
    fn the_window_slides_over_the_decoded_states() {
        let mut scene = womd_like_scene(
            3,
            SceneSize {
                focal: 1,
                others: 2,
                polylines: 4,
            },
        );
        let focal = scene.focal[0];
        let held = (0..scene.agents.len()).find(|&a| a != focal).unwrap();
        let before = scene.agents[focal].current().to_owned();
        let other = scene.agents[held].clone();
        let states: Vec<Pose> = (1..=5)
            .map(|k| Pose::new(before.x + k as f64, before.y, 0.5))
            .collect();
        advance(
            &mut scene,
            &[Trajectory {
                mode: 0,
                probability: 1.0,
                states,
            }],
        );
        let agent = &scene.agents[focal];
        assert_eq!(agent.history[HISTORY_STEPS - 6], before);
        assert!((agent.current().x - (before.x + 5.0)).abs() < 1e-9);
        assert!((agent.current().vx - 10.0).abs() < 1e-3, "1 m per 0.1 s");
        assert_eq!(agent.current().heading, 0.5);
        let kept = &scene.agents[held];
        assert_eq!(kept.history[..HISTORY_STEPS - 5], other.history[5..]);
        if other.current().valid {
            assert_eq!(
                (kept.current().x, kept.current().vx),
                (other.current().x, 0.0)
            );
        }
    }
}
