//! Closed-loop rollouts of every focal agent through the engine, with random weights: goal
//! modes drawn by the seed, first chunks as prefill decodes them, agents of one rollout seeing
//! each other afterwards, and the same rollouts alone and in a mixed batch split between the
//! cores.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point

use amp_network::engine::{
    DecodePlan, DecodeRequest, Engine, SceneState, Selection, StepOutput, Trajectory,
};
use amp_scene::{
    config::AmpConfig,
    synthetic::{SceneSize, womd_like_scene},
    tokens::SceneTokens,
};
use amp_test_kit::scenes::tokens_of;
use common::{network, real_scenes};

mod common;

const HORIZON: usize = 5;
const AGENTS: usize = 5;
const ROLLOUTS: usize = 6;

fn scene(seed: u64, config: &AmpConfig) -> SceneTokens {
    let size = SceneSize {
        focal: AGENTS,
        others: 6,
        polylines: 20,
    };
    tokens_of(&womd_like_scene(seed, size), config)
}

/// Admits `tokens`, each with rollouts of its seed (`None`: all marginal modes).
fn admit(
    engine: &Engine<'_>,
    tokens: &[&SceneTokens],
    seeds: &[Option<u64>],
) -> Vec<(SceneState, StepOutput)> {
    let config = engine.network().config();
    let requests: Vec<DecodeRequest<'_>> = tokens
        .iter()
        .zip(seeds)
        .map(|(t, seed)| {
            let request = DecodeRequest::new(config, t, HORIZON);
            match seed {
                Some(seed) => DecodeRequest {
                    plan: request.plan.with_rollouts(ROLLOUTS, *seed, 1.0),
                    ..request
                },
                None => request,
            }
        })
        .collect();
    engine.prefill(&requests).unwrap()
}

fn rolled_out(engine: &Engine<'_>, tokens: &SceneTokens, seed: u64) -> Vec<Vec<Trajectory>> {
    let (state, _) = admit(engine, &[tokens], &[Some(seed)]).remove(0);
    let mut states = vec![state];
    engine.decode_to_end(&mut states).unwrap();
    states[0].finish_rollouts()
}

#[test]
fn rollouts_draw_their_modes_and_their_agents_see_each_other() {
    let config = AmpConfig::tiny();
    let (net, device) = network(&config, 41);
    let engine = Engine::new(&net, device);
    let tokens = scene(3, &config);
    let (marginal, _) = admit(&engine, &[&tokens], &[None]).remove(0);
    let (state, first) = admit(&engine, &[&tokens], &[Some(9)]).remove(0);
    assert_eq!(state.sequences(), AGENTS * ROLLOUTS);
    assert_eq!(first.rollouts.len(), ROLLOUTS);
    assert!(first.rollouts.iter().all(|r| r.len() == AGENTS));
    assert!(
        first.agents.iter().all(Vec::is_empty),
        "no marginal modes in a rollout plan"
    );

    let mut states = vec![marginal, state];
    engine.decode_to_end(&mut states).unwrap();
    let [marginal, state] = <[SceneState; 2]>::try_from(states).unwrap();
    let every = Selection {
        nms_distance: 0.0,
        confidence: None,
    };
    let marginals = marginal.finish(config.modes, &every);
    let rollouts = state.finish_rollouts();
    assert_eq!(rollouts.len(), ROLLOUTS);
    let steps = config.steps_per_token;
    let mut moved = 0.0f64;
    for rollout in &rollouts {
        assert_eq!(rollout.len(), AGENTS);
        for (agent, trajectory) in rollout.iter().enumerate() {
            assert_eq!(trajectory.states.len(), HORIZON * steps);
            let alone = marginals[agent]
                .trajectories
                .iter()
                .find(|t| t.mode == trajectory.mode)
                .unwrap();
            // The first chunk is the agent's own first chunk of its drawn mode.
            assert_eq!(trajectory.states[..steps], alone.states[..steps]);
            for (p, q) in trajectory.states.iter().zip(&alone.states).skip(steps) {
                moved = moved.max((p.x - q.x).abs().max((p.y - q.y).abs()));
            }
        }
    }
    assert!(moved > 1e-3, "a rollout's agents see each other: {moved} m");
    let modes = |r: &[Vec<Trajectory>]| -> Vec<Vec<usize>> {
        r.iter()
            .map(|a| a.iter().map(|t| t.mode).collect())
            .collect()
    };
    assert!(
        modes(&rollouts).windows(2).any(|w| w[0] != w[1]),
        "rollouts draw different modes"
    );
    assert_eq!(modes(&rolled_out(&engine, &tokens, 9)), modes(&rollouts));
    assert_ne!(modes(&rolled_out(&engine, &tokens, 10)), modes(&rollouts));

    // The independent ablation draws the same modes, and each agent then decodes as alone.
    let (blind, _) = admit_with(&engine, &tokens, |plan| {
        plan.with_rollouts(ROLLOUTS, 9, 1.0).independent()
    });
    let mut states = vec![blind];
    engine.decode_to_end(&mut states).unwrap();
    let independent = states[0].finish_rollouts();
    assert_eq!(modes(&independent), modes(&rollouts));
    for rollout in &independent {
        for (agent, trajectory) in rollout.iter().enumerate() {
            let alone = marginals[agent]
                .trajectories
                .iter()
                .find(|t| t.mode == trajectory.mode)
                .unwrap();
            for (p, q) in trajectory.states.iter().zip(&alone.states) {
                let d = (p.x - q.x).abs().max((p.y - q.y).abs());
                assert!(d < 1e-5, "an independent agent decodes as alone: {d} m");
            }
        }
    }
}

/// Admits `tokens` alone with the plan `edit` makes of its default one.
fn admit_with(
    engine: &Engine<'_>,
    tokens: &SceneTokens,
    edit: impl Fn(DecodePlan) -> DecodePlan,
) -> (SceneState, StepOutput) {
    let request = DecodeRequest::new(engine.network().config(), tokens, HORIZON);
    let request = DecodeRequest {
        plan: edit(request.plan),
        ..request
    };
    engine.prefill(&[request]).unwrap().remove(0)
}

#[test]
fn the_same_seed_rolls_out_the_same_alone_and_in_a_mixed_batch() {
    // Two workers, as on the CI machine, so the batch's step is cut between them.
    rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap()
        .install(alone_and_in_a_mixed_batch);
}

fn alone_and_in_a_mixed_batch() {
    let config = AmpConfig::tiny();
    let (net, device) = network(&config, 42);
    let engine = Engine::new(&net, device);
    let real = tokens_of(&real_scenes(1).remove(0), &config);
    let tokens: Vec<SceneTokens> = vec![real, scene(1, &config), scene(2, &config)];
    let refs: Vec<&SceneTokens> = tokens.iter().collect();
    let reference = rolled_out(&engine, &tokens[1], 5);

    // Scene 1 rolled out between a real scene's marginal modes and another scene's rollouts.
    let mut batch: Vec<SceneState> = admit(&engine, &refs, &[None, Some(5), Some(6)])
        .into_iter()
        .map(|(s, _)| s)
        .collect();
    engine.decode_to_end(&mut batch).unwrap();
    let batched = batch[1].finish_rollouts();
    assert_eq!(batched.len(), reference.len());
    for (a, b) in batched.iter().flatten().zip(reference.iter().flatten()) {
        assert_eq!(a.mode, b.mode);
        assert!((a.probability - b.probability).abs() < 1e-6);
        for (p, q) in a.states.iter().zip(&b.states) {
            let d = (p.x - q.x).abs().max((p.y - q.y).abs());
            assert!(d < 1e-5, "{d} m apart in the batch");
        }
    }
}

#[test]
fn a_rollout_of_more_agents_than_the_model_learned_with_does_not_depend_on_their_order() {
    // 12 agents: each attends spatially to its nearest 8 of the rollout (itself among them),
    // whatever order the request lists them in. Near-zero temperature: the most likely mode
    // of each agent, whatever its position.
    let config = AmpConfig::tiny();
    let (net, device) = network(&config, 43);
    let engine = Engine::new(&net, device);
    let mut scene = womd_like_scene(
        5,
        SceneSize {
            focal: 12,
            others: 4,
            polylines: 20,
        },
    );
    scene.focal = (0..12).collect();
    let forward = tokens_of(&scene, &config);
    scene.focal.reverse();
    let backward = tokens_of(&scene, &config);
    let rolled = |tokens: &SceneTokens| {
        let request = DecodeRequest::new(config_of(&engine), tokens, HORIZON);
        let plan = request.plan.with_rollouts(1, 0, 1e-3);
        let (state, _) = engine
            .prefill(&[DecodeRequest { plan, ..request }])
            .unwrap()
            .remove(0);
        let mut states = vec![state];
        engine.decode_to_end(&mut states).unwrap();
        states[0].finish_rollouts().remove(0)
    };
    let (a, b) = (rolled(&forward), rolled(&backward));
    assert_eq!(a.len(), 12);
    let mut worst = 0.0f64;
    for (p, trajectory) in a.iter().enumerate() {
        let other = &b[11 - p];
        assert_eq!(trajectory.mode, other.mode, "agent {p}");
        for (s, t) in trajectory.states.iter().zip(&other.states) {
            worst = worst.max((s.x - t.x).abs()).max((s.y - t.y).abs());
        }
    }
    assert!(worst < 1e-4, "the order moved an agent {worst} m");
}

fn config_of<'a>(engine: &'a Engine<'_>) -> &'a AmpConfig {
    engine.network().config()
}
