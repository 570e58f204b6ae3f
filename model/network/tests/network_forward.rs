//! The whole network with random weights: teacher forcing and the inference engine, and the
//! properties the model issue demands of them.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point

use amp_network::{AmpNetwork, TeacherForced, TrainingScene};
use amp_scene::{
    Scene,
    config::AmpConfig,
    tokens::{Pose, SceneTokens},
};
use amp_test_kit::{
    scenes::{shuffle, tokens_of, transformed},
    tensors::{max_difference, values},
};
use burn::prelude::*;
use common::{network, real_scenes};

mod common;

/// A plausible future for every focal agent: its current velocity, turning slowly.
fn futures(scene: &Scene, config: &AmpConfig) -> Vec<Vec<Pose>> {
    scene
        .focal_agents()
        .map(|a| {
            let s = a.current();
            let (mut x, mut y, mut h) = (s.x, s.y, f64::from(s.heading));
            let speed = f64::from(s.vx).hypot(f64::from(s.vy)).max(1.0);
            (0..config.future_steps())
                .map(|_| {
                    h += 0.01;
                    x += speed * 0.1 * h.cos();
                    y += speed * 0.1 * h.sin();
                    Pose::new(x, y, h)
                })
                .collect()
        })
        .collect()
}

fn forced(
    net: &AmpNetwork,
    tokens: &SceneTokens,
    futures: &[Vec<Pose>],
    device: &Device,
) -> TeacherForced {
    let rows = tokens.focal.len() * net.config().future_tokens;
    let modes: Vec<usize> = (0..rows).map(|r| r % net.config().modes).collect();
    net.teacher_forced(&[TrainingScene { tokens, futures }], &modes, device)
}

/// Per predicting row, its flattened long-term prediction.
fn rows_of(t: &TeacherForced) -> Vec<Vec<f32>> {
    let all = values(t.decoded.long.clone());
    let per = all.len() / t.tokens.len();
    all.chunks(per).map(<[f32]>::to_vec).collect()
}

#[test]
fn a_later_token_never_changes_an_earlier_output() {
    let config = AmpConfig::tiny();
    let (net, device) = network(&config, 11);
    let scene = &real_scenes(1)[0];
    let tokens = tokens_of(scene, &config);
    let truth = futures(scene, &config);
    let base = forced(&net, &tokens, &truth, &device);
    let mut changed = truth.clone();
    for pose in &mut changed[0][25..30] {
        pose.x += 7.0;
        pose.heading -= 0.5;
    }
    let after = forced(&net, &tokens, &changed, &device);
    let (base_rows, after_rows) = (rows_of(&base), rows_of(&after));
    for (i, token) in base.tokens.iter().enumerate() {
        let difference = max_difference(&base_rows[i], &after_rows[i]);
        if token.agent == 0 && token.chunk > 5 {
            if token.chunk == 6 {
                assert!(
                    difference > 1e-4,
                    "chunk 6 of agent 0 should see the change"
                );
            }
        } else {
            assert!(
                difference < 1e-5,
                "agent {} chunk {} changed by {difference}",
                token.agent,
                token.chunk
            );
        }
    }
    assert_eq!(
        base.mode_logits.dims(),
        [tokens.focal.len() * config.future_tokens, config.modes]
    );
}

use amp_network::engine::{AgentTrajectories, DecodeRequest, Engine, SceneState, Selection};

/// Runs scenes through the engine to the full horizon; returns states and final predictions.
fn predict(
    net: &AmpNetwork,
    device: &Device,
    tokens: &[&SceneTokens],
) -> Vec<(SceneState, Vec<AgentTrajectories>)> {
    decode_to_end(&Engine::new(net, device.clone()), tokens)
}

/// [`predict`] on `engine`.
fn decode_to_end(
    engine: &Engine<'_>,
    tokens: &[&SceneTokens],
) -> Vec<(SceneState, Vec<AgentTrajectories>)> {
    let net = engine.network();
    let horizon = net.config().future_tokens;
    let admitted: Vec<DecodeRequest<'_>> = tokens
        .iter()
        .map(|t| DecodeRequest::new(net.config(), t, horizon))
        .collect();
    let mut states: Vec<SceneState> = engine
        .prefill(&admitted)
        .unwrap()
        .into_iter()
        .map(|(s, _)| s)
        .collect();
    engine.decode_to_end(&mut states).unwrap();
    states
        .into_iter()
        .map(|s| {
            let done = s.finish(6, &Selection::of(net.config()));
            (s, done)
        })
        .collect()
}

fn flatten(predictions: &[AgentTrajectories]) -> Vec<f32> {
    predictions
        .iter()
        .flat_map(|a| a.trajectories.iter())
        .flat_map(|t| {
            std::iter::once(t.probability)
                .chain(t.states.iter().flat_map(|p| [p.x as f32, p.y as f32]))
        })
        .collect()
}

#[test]
fn the_engine_reproduces_teacher_forcing_on_ground_truth() {
    let config = AmpConfig::tiny();
    let (net, device) = network(&config, 12);
    let scene = &real_scenes(2)[1];
    let tokens = tokens_of(scene, &config);
    let truth = futures(scene, &config);
    let mode = 5;
    let rows = tokens.focal.len() * config.future_tokens;
    let teacher = net.teacher_forced(
        &[TrainingScene {
            tokens: &tokens,
            futures: &truth,
        }],
        &vec![mode; rows],
        &device,
    );
    let teacher_long = rows_of(&teacher);

    let engine = Engine::new(&net, device.clone());
    let (mut state, _) = engine
        .prefill(&[DecodeRequest::new(&config, &tokens, config.future_tokens)])
        .unwrap()
        .remove(0);
    for chunk in 1..config.future_tokens {
        let steps = config.steps_per_token;
        let given: Vec<Vec<Pose>> = (0..state.sequences())
            .map(|q| truth[q / config.modes][(chunk - 1) * steps..chunk * steps].to_vec())
            .collect();
        engine.step_with(&mut [&mut state], &[given]).unwrap();
    }
    let mut worst = 0.0f64;
    for (r, token) in teacher.tokens.iter().enumerate() {
        let engine_long = state
            .long_prediction(token.agent, mode, token.chunk)
            .unwrap();
        for (j, p) in engine_long.iter().enumerate() {
            let v = &teacher_long[r][j * 4..j * 4 + 4];
            let [x, y] = token.pose.to_world(f64::from(v[0]), f64::from(v[1]));
            worst = worst.max((x - p.x).abs()).max((y - p.y).abs());
        }
    }
    assert!(
        worst < 1e-3,
        "engine and teacher forcing differ by {worst} m"
    );
}

#[test]
fn a_scene_predicts_the_same_alone_and_in_a_mixed_batch() {
    use amp_scene::synthetic::{SceneSize, womd_like_scene};
    let config = AmpConfig::tiny();
    let (net, device) = network(&config, 13);
    let mut scenes = real_scenes(6);
    for (seed, focal) in [(1, 2), (2, 8)] {
        scenes.push(womd_like_scene(
            seed,
            SceneSize {
                focal,
                others: 10 * focal,
                polylines: 30 * focal,
            },
        ));
    }
    let tokens: Vec<SceneTokens> = scenes.iter().map(|s| tokens_of(s, &config)).collect();
    let alone = predict(&net, &device, &[&tokens[1]]);

    // Scene 1 joins 7 others of different sizes: two already some chunks ahead, the rest
    // admitted with it, with different horizons.
    let engine = Engine::new(&net, device.clone());
    let mut ahead: Vec<SceneState> = engine
        .prefill(&[
            DecodeRequest::new(&config, &tokens[0], 16),
            DecodeRequest::new(&config, &tokens[6], 12),
        ])
        .unwrap()
        .into_iter()
        .map(|(s, _)| s)
        .collect();
    for _ in 0..3 {
        let mut refs: Vec<&mut SceneState> = ahead.iter_mut().collect();
        engine.step(&mut refs).unwrap();
    }
    let joining: Vec<DecodeRequest<'_>> = vec![
        DecodeRequest::new(&config, &tokens[2], 5),
        DecodeRequest::new(&config, &tokens[1], 16),
        DecodeRequest::new(&config, &tokens[3], 9),
        DecodeRequest::new(&config, &tokens[4], 16),
        DecodeRequest::new(&config, &tokens[5], 2),
        DecodeRequest::new(&config, &tokens[7], 11),
    ];
    let mut states: Vec<SceneState> = engine
        .prefill(&joining)
        .unwrap()
        .into_iter()
        .map(|(s, _)| s)
        .collect();
    states.extend(ahead);
    engine.decode_to_end(&mut states).unwrap();
    assert_eq!(states.len(), 8);
    let batched = states[1].finish(6, &Selection::of(&config));
    let difference = max_difference(&flatten(&alone[0].1), &flatten(&batched));
    assert!(
        difference < 1e-5,
        "batched predictions differ by {difference}"
    );
    assert_eq!(states[0].produced(), 5);
    assert_eq!(states[4].produced(), 2);
}

#[test]
fn observed_tokens_are_cached_once_per_agent_not_per_mode() {
    let config = AmpConfig::tiny();
    let (net, device) = network(&config, 14);
    let scene = &real_scenes(1)[0];
    let tokens = tokens_of(scene, &config);
    let engine = Engine::new(&net, device.clone());
    let (mut state, first) = engine
        .prefill(&[DecodeRequest::new(&config, &tokens, 4)])
        .unwrap()
        .remove(0);
    let agents = tokens.focal.len();
    assert_eq!(first.agents.len(), agents);
    assert_eq!(first.agents[0].len(), config.modes);
    for _ in 0..3 {
        engine.step(&mut [&mut state]).unwrap();
    }
    assert!(state.is_finished());
    for layer in 0..config.decoder_layers {
        assert_eq!(
            state.observed_cache_rows(layer),
            agents * config.history_tokens
        );
        assert_eq!(state.future_cache_rows(layer), agents * config.modes * 3);
    }
    let done = state.finish(6, &Selection::of(&config));
    for agent in &done {
        assert_eq!(agent.trajectories.len(), 6);
        assert!(
            agent
                .trajectories
                .iter()
                .all(|t| t.states.len() == 4 * config.steps_per_token)
        );
        let total: f32 = agent.trajectories.iter().map(|t| t.probability).sum();
        assert!((total - 1.0).abs() < 1e-4);
    }
}

#[test]
fn predictions_move_with_the_scene() {
    let config = AmpConfig::tiny();
    let (net, device) = network(&config, 15);
    let scene = &real_scenes(1)[0];
    let motion = Pose::new(812.0, -455.0, 2.6);
    let moved = transformed(scene, motion);
    let base = predict(&net, &device, &[&tokens_of(scene, &config)])
        .remove(0)
        .1;
    let turned = predict(&net, &device, &[&tokens_of(&moved, &config)])
        .remove(0)
        .1;
    let mut worst = 0.0f64;
    for (a, b) in base.iter().zip(&turned) {
        for (ta, tb) in a.trajectories.iter().zip(&b.trajectories) {
            assert_eq!(ta.mode, tb.mode);
            assert!((ta.probability - tb.probability).abs() < 1e-4);
            for (pa, pb) in ta.states.iter().zip(&tb.states) {
                let [x, y] = motion.to_world(pa.x, pa.y);
                worst = worst.max((x - pb.x).abs()).max((y - pb.y).abs());
            }
        }
    }
    assert!(
        worst < 1e-3,
        "predictions off by {worst} m after a rigid motion"
    );
}

#[test]
fn predictions_do_not_depend_on_input_order() {
    let config = AmpConfig::tiny();
    let (net, device) = network(&config, 16);
    let scene = &real_scenes(3)[2];
    let mut shuffled = scene.clone();
    let focal_ids: Vec<i32> = scene.focal_agents().map(|a| a.id).collect();
    shuffle(&mut shuffled.agents, 7);
    shuffled.focal = focal_ids
        .iter()
        .map(|id| shuffled.agents.iter().position(|a| a.id == *id).unwrap())
        .collect();
    shuffle(&mut shuffled.map.polylines, 8);
    let base = predict(&net, &device, &[&tokens_of(scene, &config)])
        .remove(0)
        .1;
    let again = predict(&net, &device, &[&tokens_of(&shuffled, &config)])
        .remove(0)
        .1;
    let difference = max_difference(&flatten(&base), &flatten(&again));
    assert!(
        difference < 1e-5,
        "shuffling the input changed predictions by {difference}"
    );
}

#[test]
fn flex_and_ndarray_agree() {
    let config = AmpConfig::tiny();
    let (net, device) = network(&config, 17);
    let scene = &real_scenes(1)[0];
    let tokens = tokens_of(scene, &config);
    #[allow(deprecated)]
    let ndarray = Device::ndarray();
    let net_nd = net.clone().to_device(&ndarray);
    let flex = predict(&net, &device, &[&tokens]).remove(0).1;
    let nd = predict(&net_nd, &ndarray, &[&tokens]).remove(0).1;
    let difference = max_difference(&flatten(&flex), &flatten(&nd));
    assert!(difference < 1e-4, "devices differ by {difference}");
}

#[test]
fn saved_weights_reload_bit_identical_and_damage_is_refused() {
    use amp_network::weights::{self, WeightsError};
    let config = AmpConfig::tiny();
    let (net, device) = network(&config, 18);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("tiny.ampw");
    weights::save(&net, &path).unwrap();
    let loaded = weights::load(&path, &device).unwrap();
    assert_eq!(loaded.config(), net.config());
    assert_eq!(
        loaded.detokenizer().anchors().unwrap(),
        net.detokenizer().anchors().unwrap()
    );
    let scene = &real_scenes(1)[0];
    let tokens = tokens_of(scene, &config);
    let before = flatten(&predict(&net, &device, &[&tokens]).remove(0).1);
    let after = flatten(&predict(&loaded, &device, &[&tokens]).remove(0).1);
    assert!(before == after, "reloaded weights predict differently");

    let bytes = std::fs::read(&path).unwrap();
    let load = |b: &[u8]| {
        weights::from_bytes(b, "w.ampw", &device)
            .map(|_| ())
            .unwrap_err()
    };
    for cut in [0, 3, 9, 40, bytes.len() / 2, bytes.len() - 1] {
        let err = load(&bytes[..cut]);
        assert!(
            matches!(
                err,
                WeightsError::Corrupt { .. } | WeightsError::Foreign { .. }
            ),
            "cut at {cut}: {err}"
        );
    }
    let mut flipped = bytes.clone();
    let last = flipped.len() - 10;
    flipped[last] ^= 0x40;
    assert!(
        load(&flipped)
            .to_string()
            .contains("CRC32C of the header, config and payload")
    );
    assert!(matches!(
        load(b"\x0a\x0b not weights at all"),
        WeightsError::Foreign { .. }
    ));
    let mut newer = bytes.clone();
    newer[4] = 9;
    assert_eq!(
        load(&newer).to_string(),
        "w.ampw: weights format version 9; this build reads version 2"
    );

    // Every header field edited is refused: the checksum covers the header and the config.
    let config_len = u32::from_le_bytes(bytes[8..12].try_into().unwrap()) as usize;
    let payload_len_at = 12 + config_len;
    let edit = |at: usize, to: u8| {
        let mut edited = bytes.clone();
        assert_ne!(edited[at], to, "byte {at} is already {to}");
        edited[at] = to;
        load(&edited)
    };
    // The first digit of a config field's value, and another digit to put there.
    let digit_of = |field: &[u8]| {
        let value = 12 + find(&bytes[12..payload_len_at], field) + field.len();
        let at = (value..payload_len_at)
            .find(|&i| bytes[i].is_ascii_digit())
            .unwrap();
        (
            at,
            if bytes[at] == b'9' {
                b'8'
            } else {
                bytes[at] + 1
            },
        )
    };
    let (digit, other_digit) = digit_of(b"\"nms_distance\":");
    let (context_digit, other_context) = digit_of(b"\"max_context_agents\":");
    for (field, at, to) in [
        ("magic", 0, b'X'),
        ("config length", 8, bytes[8].wrapping_add(1)),
        ("config: nms_distance", digit, other_digit),
        ("config: max_context_agents", context_digit, other_context),
        (
            "payload length",
            payload_len_at,
            bytes[payload_len_at].wrapping_add(1),
        ),
        (
            "checksum",
            payload_len_at + 8,
            bytes[payload_len_at + 8] ^ 1,
        ),
    ] {
        let err = edit(at, to);
        assert!(
            matches!(
                err,
                WeightsError::Corrupt { .. } | WeightsError::Foreign { .. }
            ),
            "{field} edited: {err}"
        );
    }

    // A header that claims another shape than the payload holds, with a checksum to match.
    let small = serde_json::to_vec(&AmpConfig::small()).unwrap();
    let mut mismatched = bytes[..8].to_vec();
    mismatched.extend_from_slice(&(small.len() as u32).to_le_bytes());
    mismatched.extend_from_slice(&small);
    mismatched.extend_from_slice(&bytes[payload_len_at..payload_len_at + 8]);
    let payload = &bytes[payload_len_at + 12..];
    let resealed = crc32c::crc32c_append(crc32c::crc32c(&mismatched), payload);
    mismatched.extend_from_slice(&resealed.to_le_bytes());
    mismatched.extend_from_slice(payload);
    let err = load(&mismatched);
    assert!(matches!(err, WeightsError::Mismatch { .. }), "{err}");
}

/// Where `needle` first occurs in `haystack`.
fn find(haystack: &[u8], needle: &[u8]) -> usize {
    haystack
        .windows(needle.len())
        .position(|w| w == needle)
        .expect("the config names the field")
}

#[test]
fn a_scene_with_no_map_and_no_other_agents_still_predicts() {
    let config = AmpConfig::tiny();
    let (net, device) = network(&config, 19);
    let mut scene = real_scenes(1).remove(0);
    let focal: Vec<_> = scene.focal_agents().cloned().collect();
    scene.agents = focal;
    scene.focal = (0..scene.agents.len()).collect();
    scene.map = Default::default();
    let tokens = tokens_of(&scene, &config);
    assert!(tokens.map.is_empty() && tokens.context_agents.is_empty());
    let predictions = predict(&net, &device, &[&tokens]).remove(0).1;
    let values = flatten(&predictions);
    assert!(!values.is_empty() && values.iter().all(|v| v.is_finite()));
}

/// Modes are scored once, by the first future token: every later step streams the same
/// scores, and the returned probabilities are those scores renormalised over the kept modes.
/// (Re-scoring by each sequence's own last token made NMS keep arbitrary modes: the classifier
/// rates whatever mode a sequence follows as near-certain.)
#[test]
fn modes_keep_the_first_tokens_scores_to_the_end() {
    let config = AmpConfig::tiny();
    let (net, device) = network(&config, 17);
    let tokens = tokens_of(&real_scenes(2)[1], &config);
    let engine = Engine::new(&net, device.clone());
    let (mut state, first) = engine
        .prefill(&[DecodeRequest::new(&config, &tokens, config.future_tokens)])
        .unwrap()
        .remove(0);
    let scores = |step: &amp_network::engine::StepOutput| -> Vec<Vec<f32>> {
        step.agents
            .iter()
            .map(|modes| modes.iter().map(|m| m.score).collect())
            .collect()
    };
    let first_scores = scores(&first);
    let mut last = first;
    while !state.is_finished() {
        last = engine.step(&mut [&mut state]).unwrap().remove(0);
    }
    assert_eq!(last.chunk, config.future_tokens - 1);
    assert_eq!(
        scores(&last),
        first_scores,
        "the streamed scores never change"
    );
    for (agent, kept) in state.finish(6, &Selection::of(&config)).iter().enumerate() {
        let total: f32 = kept
            .trajectories
            .iter()
            .map(|t| first_scores[agent][t.mode])
            .sum();
        for t in &kept.trajectories {
            let expected = first_scores[agent][t.mode] / total;
            assert!(
                (t.probability - expected).abs() < 1e-5,
                "agent {agent} mode {}: {} vs {expected}",
                t.mode,
                t.probability
            );
        }
    }
}

/// Runs one scene to `horizon` decoding `decode_modes` modes; returns the final state.
fn decode_alone(
    net: &AmpNetwork,
    device: &Device,
    tokens: &SceneTokens,
    horizon: usize,
    decode_modes: usize,
) -> (SceneState, Vec<amp_network::engine::StepOutput>) {
    let engine = Engine::new(net, device.clone());
    let request = DecodeRequest::new(net.config(), tokens, horizon).with_decode_modes(decode_modes);
    let (mut state, first) = engine.prefill(&[request]).unwrap().remove(0);
    let mut steps = vec![first];
    while !state.is_finished() {
        steps.extend(engine.step(&mut [&mut state]).unwrap());
    }
    (state, steps)
}

#[test]
fn pruned_decoding_keeps_the_best_modes_and_their_exact_trajectories() {
    let config = AmpConfig::tiny();
    let (net, device) = network(&config, 21);
    let scene = &real_scenes(3)[2];
    let tokens = tokens_of(scene, &config);
    let horizon = 6;
    let (full, full_steps) = decode_alone(&net, &device, &tokens, horizon, config.modes);
    let (all, all_steps) = decode_alone(&net, &device, &tokens, horizon, usize::MAX);
    assert_eq!(
        full_steps, all_steps,
        "every mode, however asked for, is the same decode"
    );
    let selection = Selection::of(&config);
    assert_eq!(full.finish(6, &selection), all.finish(6, &selection));

    let keep = 6;
    let (pruned, pruned_steps) = decode_alone(&net, &device, &tokens, horizon, keep);
    assert_eq!(pruned.sequences(), tokens.focal.len() * keep);
    for (agent, modes) in pruned_steps[0].agents.iter().enumerate() {
        assert_eq!(modes.len(), keep);
        // The kept modes are the best by the first token's scores, which pruning leaves as
        // they are (probabilities among all modes).
        let mut ranked: Vec<&amp_network::engine::ModeStep> =
            full_steps[0].agents[agent].iter().collect();
        ranked.sort_by(|a, b| b.score.total_cmp(&a.score).then(a.mode.cmp(&b.mode)));
        let mut best: Vec<usize> = ranked[..keep].iter().map(|m| m.mode).collect();
        best.sort_unstable();
        assert_eq!(modes.iter().map(|m| m.mode).collect::<Vec<_>>(), best);
        for m in modes {
            assert_eq!(m.score, full_steps[0].agents[agent][m.mode].score);
            for chunk in 0..horizon {
                let kept = pruned.long_prediction(agent, m.mode, chunk).unwrap();
                let reference = full.long_prediction(agent, m.mode, chunk).unwrap();
                let worst = kept
                    .iter()
                    .zip(reference)
                    .map(|(p, q)| (p.x - q.x).abs().max((p.y - q.y).abs()))
                    .fold(0.0, f64::max);
                assert!(
                    worst < 1e-4,
                    "mode {} chunk {chunk} moved by {worst} m",
                    m.mode
                );
            }
        }
    }
    for step in &pruned_steps[1..] {
        assert!(step.agents.iter().all(|modes| modes.len() == keep));
    }
    let pruned_done = pruned.finish(6, &selection);
    assert!(pruned_done.iter().all(|a| a.trajectories.len() == 6));
    assert!(pruned.long_prediction(0, usize::MAX, 0).is_none());
}

#[test]
fn thirty_two_mixed_scenes_predict_as_each_alone() {
    use amp_scene::synthetic::{SceneSize, womd_like_scene};
    let config = AmpConfig::tiny();
    let (net, device) = network(&config, 22);
    let mut scenes = real_scenes(6);
    for seed in 0..26 {
        let focal = 1 + (seed as usize % 8);
        scenes.push(womd_like_scene(
            seed,
            SceneSize {
                focal,
                others: 3 * focal,
                polylines: 6 + 4 * focal,
            },
        ));
    }
    let tokens: Vec<SceneTokens> = scenes.iter().map(|s| tokens_of(s, &config)).collect();
    let refs: Vec<&SceneTokens> = tokens.iter().collect();
    let batched = predict(&net, &device, &refs);
    assert_eq!(batched.len(), 32);
    for (i, t) in tokens.iter().enumerate().step_by(5) {
        let alone = predict(&net, &device, &[t]);
        let difference = max_difference(&flatten(&alone[0].1), &flatten(&batched[i].1));
        assert!(
            difference < 1e-5,
            "scene {i} differs by {difference} in a batch of 32"
        );
    }
}

#[test]
fn a_learned_confidence_ranks_the_rollouts_and_first_token_weights_change_nothing() {
    use amp_scene::trajectory::Confidence;
    let config = AmpConfig::tiny();
    let (net, device) = network(&config, 23);
    let tokens = tokens_of(&real_scenes(3)[2], &config);
    let (state, _) = decode_alone(&net, &device, &tokens, 6, usize::MAX);
    let plain = state.finish(6, &Selection::of(&config));
    let with = |confidence: Confidence| Selection {
        confidence: Some(confidence),
        ..Selection::of(&config)
    };
    let unchanged = state.finish(6, &with(Confidence::first_token(2.0)));
    for (a, b) in plain.iter().zip(&unchanged) {
        for (p, q) in a.trajectories.iter().zip(&b.trajectories) {
            assert_eq!((p.mode, &p.states), (q.mode, &q.states));
            assert!((p.probability - q.probability).abs() < 1e-5);
        }
    }
    let density = Confidence {
        weights: vec![[0.0, 1.0, 0.0, 0.0]; 3],
        bandwidth: 2.0,
    };
    let calibrated = net.clone().with_confidence(Some(density.clone()));
    let bytes = amp_network::weights::to_bytes(&calibrated, "calibrated.ampw").unwrap();
    let reloaded = amp_network::weights::from_bytes(&bytes, "calibrated.ampw", &device).unwrap();
    assert_eq!(
        reloaded.config().confidence.as_ref(),
        Some(&density),
        "the confidence travels in the weights file"
    );
    let ranked = state.finish(6, &Selection::of(reloaded.config()));
    for (agent, kept) in ranked.iter().enumerate() {
        let kind = tokens.focal[agent].kind;
        let scores = density.scores(kind, &state.candidates(agent));
        let best = (0..scores.len())
            .max_by(|&i, &j| scores[i].total_cmp(&scores[j]).then(j.cmp(&i)))
            .unwrap();
        assert_eq!(kept.trajectories[0].mode, best, "agent {agent}");
        let total: f32 = kept.trajectories.iter().map(|t| scores[t.mode]).sum();
        for t in &kept.trajectories {
            assert!((t.probability - scores[t.mode] / total).abs() < 1e-5);
            let end = t.states.last().unwrap();
            assert_eq!(
                [end.x, end.y],
                state.candidates(agent)[t.mode].end,
                "a kept trajectory is the rollout of its mode"
            );
        }
    }
}

#[test]
fn cached_map_tokens_predict_exactly_as_encoded_ones() {
    let config = AmpConfig::tiny();
    let (net, device) = network(&config, 21);
    let scenes = real_scenes(3);
    let tokens: Vec<SceneTokens> = scenes.iter().map(|s| tokens_of(s, &config)).collect();
    let [a, b, c] = [&tokens[0], &tokens[1], &tokens[2]];
    let plain = |t: &[&SceneTokens]| -> Vec<Vec<f32>> {
        predict(&net, &device, t)
            .iter()
            .map(|(_, p)| flatten(p))
            .collect()
    };
    let expected = plain(&[a, b, c]);
    let map_tokens = |t: &SceneTokens| t.map.len() as u64;
    assert!(map_tokens(a) > 0 && map_tokens(c) > 0);

    let cached = Engine::new(&net, device.clone()).with_map_cache(4096);
    let first = decode_to_end(&cached, &[a, b]);
    let stats = cached.map_cache_stats().expect("a cache");
    assert_eq!(stats.hits + stats.misses, map_tokens(a) + map_tokens(b));
    // Now a is all found and c new, in one batch (two scenes' identical chunks would also be
    // found: hence at least).
    let mixed = decode_to_end(&cached, &[c, a]);
    let after = cached.map_cache_stats().expect("a cache");
    assert!(
        after.hits - stats.hits >= map_tokens(a),
        "every token of a is found"
    );
    assert_eq!(
        after.hits + after.misses,
        2 * map_tokens(a) + map_tokens(b) + map_tokens(c)
    );
    for (got, want) in [
        (&first[0], &expected[0]),
        (&first[1], &expected[1]),
        (&mixed[0], &expected[2]),
        (&mixed[1], &expected[0]),
    ] {
        assert_eq!(&flatten(&got.1), want);
    }

    // None on an autodiff device, where BatchNorm normalises by the batch.
    let training = Engine::new(&net, device.clone().autodiff()).with_map_cache(4096);
    assert!(training.map_cache_stats().is_none());

    // A cache smaller than one scene's map evicts as it goes and still changes nothing.
    let small = Engine::new(&net, device.clone()).with_map_cache(8);
    for _ in 0..2 {
        let again = decode_to_end(&small, &[a, c]);
        assert_eq!(flatten(&again[0].1), expected[0]);
        assert_eq!(flatten(&again[1].1), expected[2]);
        assert!(small.map_cache_stats().expect("a cache").tokens <= 8);
    }
}
