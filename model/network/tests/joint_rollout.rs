//! Joint rollouts of a pair through the engine, with random weights: the joint modes start from
//! the pair's own first chunks, the two agents then see each other, a batch (split between the
//! cores) decodes them as alone, and the joint futures are distinct and scored.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point

use amp_network::engine::{DecodeRequest, Engine, SceneState, Selection, StepOutput};
use amp_scene::{config::AmpConfig, tokens::SceneTokens};
use amp_test_kit::scenes::tokens_of;
use common::{network, real_scenes};

mod common;

const HORIZON: usize = 6;

/// Admits `tokens`, scene `joint` (if any) with a joint rollout of `pair` decoding `decode`.
fn admit(
    engine: &Engine<'_>,
    tokens: &[&SceneTokens],
    modes: usize,
    joint: Option<(usize, [usize; 2], usize)>,
) -> Vec<(SceneState, StepOutput)> {
    let requests: Vec<DecodeRequest<'_>> = tokens
        .iter()
        .enumerate()
        .map(|(s, t)| {
            let request =
                DecodeRequest::new(engine.network().config(), t, HORIZON).with_decode_modes(modes);
            match joint {
                Some((scene, pair, decode)) if scene == s => {
                    request.with_joint_rollout(pair, decode)
                }
                _ => request,
            }
        })
        .collect();
    engine.prefill(&requests).unwrap()
}

#[test]
fn joint_modes_start_from_the_pairs_own_chunks_then_see_each_other() {
    let config = AmpConfig::tiny();
    let (net, device) = network(&config, 31);
    let engine = Engine::new(&net, device);
    let scene = real_scenes(3)
        .into_iter()
        .find(|s| s.focal.len() >= 2)
        .expect("a real scene with two focal agents");
    let tokens = tokens_of(&scene, &config);
    let nms = config.nms_distance as f32;
    let pair = [1, 0];
    let (marginal, _) = admit(&engine, &[&tokens], 8, None).remove(0);
    let (state, first) = admit(&engine, &[&tokens], 8, Some((0, pair, 5))).remove(0);
    assert_eq!(
        state.sequences(),
        marginal.sequences() + 10,
        "5 joint modes of 2 agents after the marginal ones"
    );
    assert_eq!(first.joint.len(), 5);
    for (k, step) in first.joint.iter().enumerate() {
        assert_eq!(step.joint_mode, k);
        assert!((step.score - step.agents[0].score * step.agents[1].score).abs() < 1e-9);
    }
    let mut states = vec![marginal, state];
    engine.decode_to_end(&mut states).unwrap();
    let [marginal, state] = <[SceneState; 2]>::try_from(states).unwrap();
    let every_end = Selection {
        nms_distance: 0.0,
        confidence: None,
    };
    let nms_of_all = |s: &SceneState| s.finish(8, &every_end);
    assert_eq!(
        nms_of_all(&marginal),
        nms_of_all(&state),
        "a joint rollout changes no marginal trajectory"
    );
    let futures = state.finish_joint(3, nms);
    assert_eq!(futures.len(), 3);
    let total: f32 = futures.iter().map(|f| f.probability).sum();
    assert!((total - 1.0).abs() < 1e-5, "{total}");
    assert!(
        futures
            .windows(2)
            .all(|w| w[0].probability >= w[1].probability)
    );
    let steps = config.steps_per_token;
    let mut moved = 0.0f64;
    for future in &futures {
        for (k, trajectory) in future.agents.iter().enumerate() {
            assert_eq!(trajectory.states.len(), HORIZON * steps);
            let agent = pair[k];
            // Chunk 0 is the agent's own first chunk of that mode, as prefill decoded it.
            let own = first.agents[agent]
                .iter()
                .find(|m| m.mode == trajectory.mode)
                .unwrap();
            assert_eq!(trajectory.states[..steps], own.states[..]);
            // Later chunks attend to the partner: they differ from the marginal decode.
            let marginal_states = &nms_of_all(&marginal)
                .swap_remove(agent)
                .trajectories
                .into_iter()
                .find(|t| t.mode == trajectory.mode)
                .unwrap()
                .states;
            for (p, q) in trajectory.states.iter().zip(marginal_states).skip(steps) {
                moved = moved.max((p.x - q.x).abs().max((p.y - q.y).abs()));
            }
        }
    }
    assert!(moved > 1e-3, "the pair's tokens see each other: {moved} m");
    let picks: Vec<[usize; 2]> = futures
        .iter()
        .map(|f| [f.agents[0].mode, f.agents[1].mode])
        .collect();
    for (i, a) in picks.iter().enumerate() {
        assert!(
            !picks[i + 1..].contains(a),
            "distinct joint modes: {picks:?}"
        );
    }
}

#[test]
fn a_joint_rollout_decodes_the_same_alone_and_in_a_batch_split_between_the_cores() {
    // Two workers, as on the CI machine: the cut below is worked out for two chunks.
    rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap()
        .install(alone_and_in_a_split_batch);
}

fn alone_and_in_a_split_batch() {
    use amp_scene::synthetic::{SceneSize, womd_like_scene};
    let config = AmpConfig::tiny();
    let (net, device) = network(&config, 32);
    let engine = Engine::new(&net, device);
    let nms = config.nms_distance as f32;
    let scenes: Vec<_> = (0..6)
        .map(|seed| {
            womd_like_scene(
                seed,
                SceneSize {
                    focal: 8,
                    others: 10,
                    polylines: 30,
                },
            )
        })
        .collect();
    let tokens: Vec<SceneTokens> = scenes.iter().map(|s| tokens_of(s, &config)).collect();
    let refs: Vec<&SceneTokens> = tokens.iter().collect();

    let (alone, _) = admit(&engine, &refs[2..3], config.modes, Some((0, [2, 5], 7))).remove(0);
    let mut states = vec![alone];
    engine.decode_to_end(&mut states).unwrap();
    let reference = states[0].finish_joint(6, nms);

    // Six scenes of 8 x 16 marginal sequences, the third with 7 joint pairs after its own: a
    // step of 782 sequences cut for the two cores in the middle, which falls among the pairs
    // (units 384..391 of 775).
    let mut batch: Vec<SceneState> = admit(&engine, &refs, config.modes, Some((2, [2, 5], 7)))
        .into_iter()
        .map(|(s, _)| s)
        .collect();
    engine.decode_to_end(&mut batch).unwrap();
    let batched = batch[2].finish_joint(6, nms);
    assert_eq!(batched.len(), reference.len());
    for (a, b) in batched.iter().zip(&reference) {
        assert!((a.probability - b.probability).abs() < 1e-6);
        for (x, y) in a.agents.iter().zip(&b.agents) {
            assert_eq!(x.mode, y.mode);
            for (p, q) in x.states.iter().zip(&y.states) {
                let d = (p.x - q.x).abs().max((p.y - q.y).abs());
                assert!(d < 1e-5, "{d} m apart in the batch");
            }
        }
    }
}
