//! One decoding step for every active sequence of any number of scenes.

use rayon::prelude::*;

use super::{
    Engine, EngineError, chunks,
    fuse::{fuse_chunk, row_states},
    prefill::values,
    state::{SceneState, StepOutput},
};
use crate::{
    attention::{Arena, HostTable, Table},
    batch::{BatchScene, DecoderBatch, Peer, Token, future_token},
    decoder::ContextTables,
    detokenizer::Anchors,
    int_tensor,
};
use amp_scene::{config::AmpConfig, tokens::Pose};

impl Engine<'_> {
    /// Decodes one more chunk for every unfinished scene in `scenes`, each sequence fed its own
    /// fused prediction. Returns one output per scene that advanced, in order.
    pub fn step(&self, scenes: &mut [&mut SceneState]) -> Result<Vec<StepOutput>, EngineError> {
        self.advance(scenes, None)
    }

    /// Steps every unfinished scene of `states` together until all are finished, for callers
    /// that want only the final states (the steps' outputs are dropped).
    pub fn decode_to_end(&self, states: &mut [SceneState]) -> Result<(), EngineError> {
        loop {
            let mut active: Vec<&mut SceneState> =
                states.iter_mut().filter(|s| !s.is_finished()).collect();
            if active.is_empty() {
                return Ok(());
            }
            self.step(&mut active)?;
        }
    }

    /// Like [`Engine::step`], but every sequence is fed the given chunk instead of its own
    /// prediction (`given[scene][sequence]`, `steps_per_token` poses each): teacher forcing
    /// through the incremental path, to check it against the training forward.
    pub fn step_with(
        &self,
        scenes: &mut [&mut SceneState],
        given: &[Vec<Vec<Pose>>],
    ) -> Result<Vec<StepOutput>, EngineError> {
        self.advance(scenes, Some(given))
    }

    fn advance(
        &self,
        scenes: &mut [&mut SceneState],
        given: Option<&[Vec<Vec<Pose>>]>,
    ) -> Result<Vec<StepOutput>, EngineError> {
        let config = self.network.config();
        if let Some(given) = given {
            for (scene, chunks) in scenes.iter_mut().zip(given) {
                scene.feed(chunks, config.steps_per_token);
            }
        }
        let active: Vec<usize> = (0..scenes.len())
            .filter(|&s| !scenes[s].is_finished())
            .collect();
        if active.is_empty() {
            return Ok(Vec::new());
        }
        let runs: Vec<Vec<(usize, usize)>> =
            active.iter().map(|&s| scenes[s].runs().to_vec()).collect();
        let plan = chunks::plan_runs(&runs, rayon::current_num_threads());
        let states: Vec<&SceneState> = active.iter().map(|&s| &*scenes[s]).collect();
        let decoded: Vec<Chunk> = plan
            .par_iter()
            .map(|pieces| self.decode_chunk(&states, pieces))
            .collect::<Result<_, _>>()?;

        // Each scene's new temporal projections, and where each sequence's new token lies:
        // (chunk, row) per sequence of each active scene.
        let mut at: Vec<Vec<Option<(usize, usize)>>> = active
            .iter()
            .map(|&s| vec![None; scenes[s].sequences.len()])
            .collect();
        for (c, piece, rows) in chunks::placed(&plan) {
            let cache = &mut scenes[active[piece.scene]].cache;
            for (layer, own) in cache.iter_mut().zip(&decoded[c].temporal) {
                layer.temporal.extend(own, rows.clone());
            }
            for (q, r) in piece.sequences.clone().zip(rows) {
                at[piece.scene][q] = Some((c, r));
            }
        }
        for (a, &s) in active.iter().enumerate() {
            read_back(scenes[s], &at[a], &decoded, config);
        }
        Ok(active
            .iter()
            .map(|&s| scenes[s].step_output(config.steps_per_token))
            .collect())
    }

    /// Decodes the next token of the sequences of `pieces` (into `scenes`) in one forward:
    /// each sequence's latest chunk described as its next token, decoded against the member
    /// scenes' caches, and the predictions read back in piece order.
    fn decode_chunk(
        &self,
        scenes: &[&SceneState],
        pieces: &[chunks::Piece],
    ) -> Result<Chunk, EngineError> {
        let network = self.network;
        let config = network.config();
        let device = &self.device;
        let mut members: Vec<usize> = pieces.iter().map(|p| p.scene).collect();
        members.dedup();
        // Each new token sees at most the observed tokens, the earlier future ones and itself.
        let slots = members
            .iter()
            .map(|&s| config.history_tokens + scenes[s].produced())
            .max()
            .unwrap_or(1);
        let mut batch = DecoderBatch::new(
            config,
            slots,
            members.iter().map(|&s| BatchScene {
                context: &scenes[s].context,
                cached: scenes[s].cached_rows(),
            }),
        );
        let mut described = Described::default();
        for piece in pieces {
            let m = members.iter().position(|&s| s == piece.scene).unwrap_or(0);
            described.piece(&mut batch, m, scenes[piece.scene], piece, config);
        }
        let zero = Arena::zeros(1, config.hidden);
        let (context, cached) = cached_tables(scenes, &members, &zero, config);
        let out = batch.forward(network, &context, Some(&cached), device);
        let decoded = network.detokenizer().decode(
            out.features,
            int_tensor(&described.types, device),
            int_tensor(&described.modes, device),
        );
        Ok(Chunk {
            short: values(decoded.short)?,
            long: values(decoded.long)?,
            frames: described.frames,
            temporal: out.temporal.iter().map(|own| Arena::of(own, 0)).collect(),
        })
    }
}

/// What a chunk's queries are, in the order they were pushed: each new token's frame, its
/// agent's type row and its goal mode.
#[derive(Default)]
struct Described {
    frames: Vec<Pose>,
    types: Vec<usize>,
    modes: Vec<usize>,
}

impl Described {
    /// Pushes the next token of every sequence of `piece` (of `scene`, the batch's scene `m`),
    /// each made of its sequence's latest chunk.
    fn piece(
        &mut self,
        batch: &mut DecoderBatch<'_>,
        m: usize,
        scene: &SceneState,
        piece: &chunks::Piece,
        config: &AmpConfig,
    ) {
        let chunk = scene.produced();
        let index = config.history_tokens + chunk - 1;
        // The piece's tokens are made first: a joint pair's tokens see each other's poses.
        let tokens: Vec<_> = piece
            .sequences
            .clone()
            .zip(batch.upcoming(piece.sequences.len()))
            .map(|(q, query)| {
                let sequence = &scene.sequences[q];
                let focal = &scene.focal[sequence.agent];
                let token =
                    future_token(focal, &sequence.states, chunk - 1, config.steps_per_token);
                (q, query, token)
            })
            .collect();
        let peer = |q: usize| {
            tokens
                .iter()
                .find(|t| t.0 == q)
                .map(|&(_, query, (pose, ..))| Peer { query, pose })
        };
        for (q, _, (pose, states, mask)) in &tokens {
            let sequence = &scene.sequences[*q];
            // A joint pair, or a rollout's agents, attend spatially to the group's tokens of
            // this step, their own included, as focal agents do on observed steps (the plan
            // never puts a group in different pieces).
            let spatial: Option<Vec<Peer>> = sequence
                .group
                .clone()
                .map(|group| group.filter_map(peer).collect());
            let token = Token {
                pose: *pose,
                index,
                states,
                mask,
            };
            let mut keys = scene.cached_keys(*q, config.history_tokens);
            batch.push_next(m, token, &mut keys, spatial.as_deref());
            self.frames.push(*pose);
            self.types
                .push(Anchors::type_row(scene.focal[sequence.agent].kind).unwrap_or(0));
            self.modes.push(sequence.mode);
        }
    }
}

/// Reads scene `scene`'s new tokens back from the chunks that decoded them (`at[q]`: sequence
/// `q`'s chunk and row): the states in the scene frame and the fuse, sequence by sequence on
/// every core (a few trigonometric functions per state: serial, this left a core idle for a
/// tenth of a full scene's step).
fn read_back(
    scene: &mut SceneState,
    at: &[Option<(usize, usize)>],
    decoded: &[Chunk],
    config: &AmpConfig,
) {
    let (steps, future) = (config.steps_per_token, config.future_steps());
    // Read before any sequence grows: `produced` counts the first sequence's chunks.
    let produced = scene.produced();
    scene
        .sequences
        .par_iter_mut()
        .zip(at)
        .for_each(|(sequence, at)| {
            let Some((c, r)) = *at else { return };
            let chunk = &decoded[c];
            let frame = chunk.frames[r];
            let short_states = row_states(&chunk.short, r, steps, &frame);
            sequence
                .long
                .push(row_states(&chunk.long, r, future, &frame));
            sequence.token_poses.push(frame);
            let fused = fuse_chunk(&short_states, &sequence.long, produced, config.fuse_tau);
            sequence.states.extend(fused);
        });
}

/// Per layer, the member scenes' tables read in place, in the batch's scene order: their
/// projected contexts (one zero row when none has any, so that padding slots, which point at
/// row 0, always point somewhere) and their temporal caches.
fn cached_tables<'a>(
    scenes: &[&'a SceneState],
    members: &[usize],
    zero: &'a Arena,
    config: &AmpConfig,
) -> (Vec<ContextTables<'a>>, Vec<HostTable<'a>>) {
    let hidden = config.hidden;
    let no_context = members.iter().all(|&s| scenes[s].context.poses.is_empty());
    (0..config.decoder_layers)
        .map(|l| {
            let caches = || members.iter().map(|&s| &scenes[s].cache[l]);
            let context = if no_context {
                ContextTables {
                    map: Table::Host(end_to_end([zero], hidden)),
                    agents: Table::Host(end_to_end([zero], hidden)),
                }
            } else {
                ContextTables {
                    map: Table::Host(end_to_end(caches().map(|c| &c.map), hidden)),
                    agents: Table::Host(end_to_end(caches().map(|c| &c.agents), hidden)),
                }
            };
            (context, end_to_end(caches().map(|c| &c.temporal), hidden))
        })
        .unzip()
}

/// `parts` laid end to end as one table, read in place.
fn end_to_end<'a>(parts: impl IntoIterator<Item = &'a Arena>, width: usize) -> HostTable<'a> {
    let mut table = HostTable::new(width);
    for part in parts {
        table.push(part.view());
    }
    table
}

/// What one chunk's forward produced, its pieces' sequences in order.
struct Chunk {
    /// Short-term predictions, token frames.
    short: Vec<f32>,
    /// Long-term predictions, token frames.
    long: Vec<f32>,
    /// Each sequence's new token frame.
    frames: Vec<Pose>,
    /// Per layer, the new tokens' temporal projections.
    temporal: Vec<Arena>,
}
