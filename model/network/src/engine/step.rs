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
    decoder::ContextTables,
    detokenizer::Anchors,
    int_tensor,
    queries::{Key, QueryLists, context_offsets},
};
use amp_scene::tokens::Pose;

impl Engine<'_> {
    /// Decodes one more chunk for every unfinished scene in `scenes`, each sequence fed its own
    /// fused prediction. Returns one output per scene that advanced, in order.
    pub fn step(&self, scenes: &mut [&mut SceneState]) -> Result<Vec<StepOutput>, EngineError> {
        self.advance(scenes, None)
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
        let network = self.network;
        let config = network.config();
        let steps = config.steps_per_token;
        if let Some(given) = given {
            for (scene, chunks) in scenes.iter_mut().zip(given) {
                let chunk = scene.produced() - 1;
                for (sequence, poses) in scene.sequences.iter_mut().zip(chunks) {
                    sequence.states.truncate(chunk * steps);
                    sequence.states.extend_from_slice(poses);
                }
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

        // Each scene's new temporal projections, its pieces' rows in sequence order.
        for (pieces, chunk) in plan.iter().zip(&decoded) {
            let mut row = 0;
            for piece in pieces {
                let rows = row..row + piece.sequences.len();
                let cache = &mut scenes[active[piece.scene]].cache;
                for (layer, own) in cache.iter_mut().zip(&chunk.temporal) {
                    layer.temporal.extend(own, rows.clone());
                }
                row = rows.end;
            }
        }

        // Where each sequence's new token lies: (chunk, row) per sequence of each scene.
        let mut rows: Vec<Vec<Option<(usize, usize)>>> = active
            .iter()
            .map(|&s| vec![None; scenes[s].sequences.len()])
            .collect();
        for (c, pieces) in plan.iter().enumerate() {
            let mut r = 0;
            for piece in pieces {
                for q in piece.sequences.clone() {
                    rows[piece.scene][q] = Some((c, r));
                    r += 1;
                }
            }
        }
        let future = config.future_steps();
        // The states in the scene frame and the fuse, sequence by sequence on every core (a
        // few trigonometric functions per state: serial, this left a core idle for a tenth
        // of a full scene's step).
        for (a, &s) in active.iter().enumerate() {
            // Read before any sequence grows: `produced` counts the first sequence's chunks.
            let produced = scenes[s].produced();
            scenes[s]
                .sequences
                .par_iter_mut()
                .zip(&rows[a])
                .for_each(|(sequence, at)| {
                    let Some((c, r)) = *at else { return };
                    let chunk = &decoded[c];
                    let frame = chunk.frames[r];
                    let short_states = row_states(&chunk.short, r, steps, &frame);
                    sequence
                        .long
                        .push(row_states(&chunk.long, r, future, &frame));
                    sequence.token_poses.push(frame);
                    let fused =
                        fuse_chunk(&short_states, &sequence.long, produced, config.fuse_tau);
                    sequence.states.extend(fused);
                });
        }
        Ok(active
            .iter()
            .map(|&s| scenes[s].step_output(steps))
            .collect())
    }

    /// Decodes the next token of the sequences of `pieces` (into `scenes`) in one forward.
    fn decode_chunk(
        &self,
        scenes: &[&SceneState],
        pieces: &[chunks::Piece],
    ) -> Result<Chunk, EngineError> {
        let network = self.network;
        let config = network.config();
        let device = &self.device;
        let steps = config.steps_per_token;
        let mut members: Vec<usize> = pieces.iter().map(|p| p.scene).collect();
        members.dedup();
        let contexts: Vec<_> = members.iter().map(|&s| &scenes[s].context).collect();
        let context_offsets = context_offsets(&contexts);

        // The temporal key table of every layer: each member scene's observed then future
        // caches, then the new tokens themselves.
        let mut cache_offsets = Vec::with_capacity(members.len());
        let mut cached = 0;
        for &s in &members {
            let scene = scenes[s];
            let observed = scene.observed_cache_rows(0);
            let future: Vec<usize> = (0..scene.produced() - 1)
                .scan(cached + observed, |at, _| {
                    let start = *at;
                    *at += scene.sequences.len();
                    Some(start)
                })
                .collect();
            cache_offsets.push((cached, future));
            cached += observed + scene.sequences.len() * (scene.produced() - 1);
        }

        // Each new token sees at most the observed tokens, the earlier future ones and itself.
        let slots = members
            .iter()
            .map(|&s| config.history_tokens + scenes[s].produced())
            .max()
            .unwrap_or(1);
        let mut lists = QueryLists::with_temporal_slots(config, slots);
        let mut states = Vec::new();
        let mut mask = Vec::new();
        let mut frames = Vec::new();
        let mut types = Vec::new();
        let mut modes = Vec::new();
        for piece in pieces {
            let m = members.iter().position(|&s| s == piece.scene).unwrap_or(0);
            let scene = scenes[piece.scene];
            let chunk = scene.produced();
            let token = config.history_tokens + chunk - 1;
            let (observed_offset, future_offsets) = &cache_offsets[m];
            // Every new token of the piece first: a joint pair's tokens see each other's poses.
            let inputs: Vec<_> = piece
                .sequences
                .clone()
                .map(|q| {
                    let sequence = &scene.sequences[q];
                    let focal = &scene.focal[sequence.agent];
                    let last = &sequence.states[(chunk - 1) * steps..chunk * steps];
                    let previous = if chunk == 1 {
                        focal.current
                    } else {
                        sequence.states[(chunk - 1) * steps - 1]
                    };
                    focal.future_token(previous, last)
                })
                .collect();
            let first_row = lists.len();
            for (q, (pose, token_states, token_mask)) in piece.sequences.clone().zip(&inputs) {
                let sequence = &scene.sequences[q];
                let agent = sequence.agent;
                let focal = &scene.focal[agent];
                let pose = *pose;
                let mut keys: Vec<Key> = scene.observed[agent]
                    .iter()
                    .map(|k| Key {
                        row: observed_offset + k.row,
                        ..*k
                    })
                    .collect();
                for (u, &at) in future_offsets.iter().enumerate() {
                    keys.push(Key {
                        row: at + q,
                        pose: sequence.token_poses[u],
                        token: config.history_tokens + u,
                    });
                }
                keys.push(Key {
                    row: cached + lists.len(),
                    pose,
                    token,
                });
                // A joint pair attends spatially to itself, both tokens of this step, as focal
                // agents do on observed steps (rows of this forward's queries; the plan never
                // puts the two in different pieces).
                let spatial: Option<Vec<Key>> = sequence.partner.map(|partner| {
                    let here = |q: usize| Key {
                        row: first_row + q - piece.sequences.start,
                        pose: inputs[q - piece.sequences.start].0,
                        token,
                    };
                    vec![here(q.min(partner)), here(q.max(partner))]
                });
                lists.push(
                    pose,
                    token,
                    &scene.context,
                    context_offsets[m],
                    &keys,
                    spatial.as_deref(),
                );
                states.extend_from_slice(token_states);
                mask.extend_from_slice(token_mask);
                frames.push(pose);
                types.push(Anchors::type_row(focal.kind).unwrap_or(0));
                modes.push(sequence.mode);
            }
        }

        let x = network.agent_tokens(&states, &mask, device);
        let neighbors = network.neighbors(&lists, device);
        // Per layer, the member scenes' tables read in place: their projected contexts (one
        // zero row when none has any, so that padding slots, which point at row 0, always point
        // somewhere) and their temporal caches.
        let zero = Arena::zeros(1, config.hidden);
        let no_context = contexts.iter().all(|c| c.poses.is_empty());
        let hidden = config.hidden;
        let context: Vec<ContextTables> = (0..config.decoder_layers)
            .map(|l| {
                let caches = || members.iter().map(|&s| &scenes[s].cache[l]);
                let (map, agents) = if no_context {
                    (end_to_end([&zero], hidden), end_to_end([&zero], hidden))
                } else {
                    (
                        end_to_end(caches().map(|c| &c.map), hidden),
                        end_to_end(caches().map(|c| &c.agents), hidden),
                    )
                };
                ContextTables {
                    map: Table::Host(map),
                    agents: Table::Host(agents),
                }
            })
            .collect();
        let cached: Vec<HostTable> = (0..config.decoder_layers)
            .map(|l| {
                end_to_end(
                    members.iter().map(|&s| &scenes[s].cache[l].temporal),
                    hidden,
                )
            })
            .collect();
        let out = network.decode(x, &context, &neighbors, Some(&cached));
        let decoded = network.detokenizer().decode(
            out.features,
            int_tensor(&types, device),
            int_tensor(&modes, device),
        );
        Ok(Chunk {
            short: values(decoded.short)?,
            long: values(decoded.long)?,
            frames,
            temporal: out.temporal.iter().map(|own| Arena::of(own, 0)).collect(),
        })
    }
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
