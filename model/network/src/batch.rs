//! One decoder forward's queries, described token by token. The builder owns the row
//! numbering of a batch, so that teacher forcing, prefill and the decode step only say what
//! they decode:
//!
//! - the context table is every scene's context rows laid end to end, in the order the scenes
//!   were described (then one zero row, so that padding slots always point somewhere);
//! - the temporal key table is every scene's cached temporal rows laid end to end in that same
//!   order, then the queries' own projections, one row per query in the order they were
//!   pushed;
//! - a temporal [`Key`] names its row as a [`Row`] of its own scene's cache or of this batch's
//!   queries, and the builder resolves it; a spatial [`Peer`] is always a query of this batch
//!   (spatial attention reads the queries' own features).
//!
//! What goes into a batch and what comes out of it are read by query number: [`DecoderBatch::push`]
//! returns it, and [`Observed`] says where a scene's observed tokens went.

use std::ops::Range;

use burn::prelude::*;

use super::{
    attention::HostTable,
    decoder::{ContextKeyValues, ContextTables},
    model::{AmpNetwork, DecoderOutput},
    queries::{QueryLists, SceneContext, TableKey},
};
use amp_scene::{
    config::AmpConfig,
    tokens::{AGENT_FEATURES, FocalAgent, Pose, SceneTokens},
};

/// Where a key's projection lies.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Row {
    /// Row `n` of its scene's cached temporal rows.
    Cached(usize),
    /// Query `n` of this batch.
    Query(usize),
}

/// A token a query's temporal or spatial attention can see.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Key {
    /// Where its projection lies.
    pub row: Row,
    /// The key token's pose.
    pub pose: Pose,
    /// The key token's index in its sequence (for RoPE).
    pub token: usize,
}

/// A token a query's spatial attention can see: another query of the same batch.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Peer {
    /// Its query number.
    pub query: usize,
    /// Its pose.
    pub pose: Pose,
}

/// One scene of a batch.
#[derive(Clone, Copy, Debug)]
pub(crate) struct BatchScene<'a> {
    /// Its encoded context.
    pub context: &'a SceneContext,
    /// How many temporal rows it has cached (none in a fresh forward).
    pub cached: usize,
}

impl<'a> BatchScene<'a> {
    /// A scene with nothing cached, as teacher forcing and prefill see it.
    pub(crate) fn fresh(context: &'a SceneContext) -> Self {
        Self { context, cached: 0 }
    }
}

/// A scene as placed in the batch's tables.
#[derive(Clone, Copy, Debug)]
struct Placed<'a> {
    context: &'a SceneContext,
    context_offset: usize,
    cache_offset: usize,
}

/// A token to query: its frame, index in its sequence, and its states.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Token<'t> {
    /// Its frame.
    pub pose: Pose,
    /// Its index in its sequence (observed tokens first).
    pub index: usize,
    /// `steps_per_token x AGENT_FEATURES` states.
    pub states: &'t [f32],
    /// Which states are valid.
    pub mask: &'t [bool],
}

/// The queries of one decoder forward, being described.
#[derive(Debug)]
pub(crate) struct DecoderBatch<'a> {
    config: &'a AmpConfig,
    lists: QueryLists,
    states: Vec<f32>,
    mask: Vec<bool>,
    scenes: Vec<Placed<'a>>,
    cached: usize,
}

impl<'a> DecoderBatch<'a> {
    /// An empty batch over `scenes`, whose temporal lists hold at most `temporal_slots` keys
    /// (every slot costs work in every layer: a decode step needs only as many as its longest
    /// sequence has tokens so far).
    pub(crate) fn new(
        config: &'a AmpConfig,
        temporal_slots: usize,
        scenes: impl IntoIterator<Item = BatchScene<'a>>,
    ) -> Self {
        let (mut context, mut cached) = (0, 0);
        let scenes = scenes
            .into_iter()
            .map(|scene| {
                let placed = Placed {
                    context: scene.context,
                    context_offset: context,
                    cache_offset: cached,
                };
                context += scene.context.poses.len();
                cached += scene.cached;
                placed
            })
            .collect();
        Self {
            config,
            lists: QueryLists::with_temporal_slots(config, temporal_slots),
            states: Vec::new(),
            mask: Vec::new(),
            scenes,
            cached,
        }
    }

    /// The numbers the next `n` pushed queries get: what tokens pushed together name each
    /// other by (a joint pair's tokens attend spatially to each other).
    pub(crate) fn upcoming(&self, n: usize) -> Range<usize> {
        self.lists.len()..self.lists.len() + n
    }

    /// Rows of scene `scene`'s context in the context table.
    pub(crate) fn context_rows(&self, scene: usize) -> Range<usize> {
        let placed = &self.scenes[scene];
        placed.context_offset..placed.context_offset + placed.context.poses.len()
    }

    /// Appends a query of scene `scene`: `token`, attending temporally to `temporal` (its own
    /// sequence up to itself) and spatially to `spatial` where it has spatial attention.
    /// Returns its query number.
    pub(crate) fn push(
        &mut self,
        scene: usize,
        token: Token<'_>,
        temporal: &[Key],
        spatial: Option<&[Peer]>,
    ) -> usize {
        let placed = self.scenes[scene];
        let temporal: Vec<TableKey> = temporal
            .iter()
            .map(|k| TableKey {
                row: match k.row {
                    Row::Cached(n) => placed.cache_offset + n,
                    Row::Query(n) => self.cached + n,
                },
                pose: k.pose,
                token: k.token,
            })
            .collect();
        let spatial: Option<Vec<(usize, Pose)>> =
            spatial.map(|peers| peers.iter().map(|p| (p.query, p.pose)).collect());
        let query = self.lists.len();
        self.lists.push(
            token.pose,
            token.index,
            placed.context,
            placed.context_offset,
            &temporal,
            spatial.as_deref(),
        );
        self.states.extend_from_slice(token.states);
        self.mask.extend_from_slice(token.mask);
        query
    }

    /// Appends the next token of a sequence of scene `scene`: [`Self::push`] with `earlier`
    /// (the keys of the sequence's tokens before it) and itself as its temporal keys. Its own
    /// key is appended to `earlier`, for the token after it.
    pub(crate) fn push_next(
        &mut self,
        scene: usize,
        token: Token<'_>,
        earlier: &mut Vec<Key>,
        spatial: Option<&[Peer]>,
    ) -> usize {
        earlier.push(Key {
            row: Row::Query(self.lists.len()),
            pose: token.pose,
            token: token.index,
        });
        self.push(scene, token, earlier, spatial)
    }

    /// Appends the observed tokens of scene `scene` (`tokens`), agent-major. A missing token
    /// still takes a query (all states masked, posed at the agent's current pose) so that the
    /// layout stays regular, but no other token attends to it. Each valid token attends
    /// temporally to its agent's valid tokens up to itself, and spatially to every focal
    /// agent's valid token of its step.
    pub(crate) fn observed(&mut self, scene: usize, tokens: &SceneTokens) -> Observed {
        let history = self.config.history_tokens;
        let first = self.upcoming(1).start;
        let query = |a: usize, t: usize| first + a * history + t;
        let keys: Vec<Vec<Option<Key>>> = tokens
            .focal_history
            .iter()
            .enumerate()
            .map(|(a, agent)| {
                agent
                    .iter()
                    .enumerate()
                    .map(|(t, token)| {
                        token.as_ref().map(|token| Key {
                            row: Row::Query(query(a, t)),
                            pose: token.pose,
                            token: t,
                        })
                    })
                    .collect()
            })
            .collect();
        let missing_states = vec![0.0; self.config.steps_per_token * AGENT_FEATURES];
        let missing_mask = vec![false; self.config.steps_per_token];
        for (a, focal) in tokens.focal.iter().enumerate() {
            for t in 0..history {
                let observed = tokens.focal_history[a][t].as_ref();
                let token = Token {
                    pose: keys[a][t].map_or(focal.current, |k| k.pose),
                    index: t,
                    states: observed.map_or(&missing_states, |o| &o.features),
                    mask: observed.map_or(&missing_mask, |o| &o.mask),
                };
                let temporal: Vec<Key> = keys[a][..=t].iter().flatten().copied().collect();
                let spatial: Vec<Peer> = (0..keys.len())
                    .filter_map(|b| {
                        keys[b][t].map(|k| Peer {
                            query: query(b, t),
                            pose: k.pose,
                        })
                    })
                    .collect();
                self.push(scene, token, &temporal, Some(&spatial));
            }
        }
        Observed {
            first,
            history,
            keys,
        }
    }

    /// The forward of a batch with nothing cached: the scenes' contexts are laid out and
    /// projected for every layer here. Returns the decoder's output and the projected context
    /// table (its rows as [`Self::context_rows`] says).
    pub(crate) fn forward_fresh(
        self,
        network: &AmpNetwork,
        device: &Device,
    ) -> (DecoderOutput, Vec<ContextKeyValues>) {
        let mut parts: Vec<Tensor<2>> = self
            .scenes
            .iter()
            .filter(|s| !s.context.poses.is_empty())
            .map(|s| s.context.features.clone())
            .collect();
        parts.push(Tensor::zeros([1, self.config.hidden], device));
        let context = network.context_key_values(Tensor::cat(parts, 0));
        let tables: Vec<_> = context.iter().map(ContextKeyValues::tables).collect();
        let out = self.forward(network, &tables, None, device);
        (out, context)
    }

    /// The forward against per-layer context tables and, when given, per-layer cached
    /// temporal tables (the scenes' cached rows end to end, in the batch's scene order).
    pub(crate) fn forward(
        self,
        network: &AmpNetwork,
        context: &[ContextTables<'_>],
        cached: Option<&[HostTable<'_>]>,
        device: &Device,
    ) -> DecoderOutput {
        let x = network.agent_tokens(&self.states, &self.mask, device);
        let neighbors = network.neighbors(&self.lists, device);
        network.decode(x, context, &neighbors, cached)
    }
}

/// Where a scene's observed tokens went in a batch: `history_tokens` queries per focal agent,
/// agent-major.
#[derive(Clone, Debug)]
pub(crate) struct Observed {
    first: usize,
    history: usize,
    /// Per focal agent, per observed token: its key if the token is valid.
    keys: Vec<Vec<Option<Key>>>,
}

impl Observed {
    /// Keys of agent `agent`'s valid observed tokens, oldest first, as queries of the batch.
    pub(crate) fn agent_keys(&self, agent: usize) -> Vec<Key> {
        self.keys[agent].iter().flatten().copied().collect()
    }

    /// The same keys as rows of a cache that holds the scene's observed queries from its row 0
    /// (in [`Self::queries`] order).
    pub(crate) fn cached_keys(&self, agent: usize) -> Vec<Key> {
        self.agent_keys(agent)
            .into_iter()
            .map(|k| Key {
                row: match k.row {
                    Row::Query(n) => Row::Cached(n - self.first),
                    cached => cached,
                },
                ..k
            })
            .collect()
    }

    /// The query of agent `agent`'s last observed token (always valid: focal agents are valid
    /// now), whose output predicts the first future token.
    pub(crate) fn last_query(&self, agent: usize) -> usize {
        self.first + (agent + 1) * self.history - 1
    }

    /// The scene's observed queries.
    pub(crate) fn queries(&self) -> Range<usize> {
        self.first..self.first + self.keys.len() * self.history
    }
}

/// The future token made of chunk `chunk` of `states` (10 Hz, the first 0.1 s after now),
/// following the state before it (the agent's current one for the first chunk): the input of
/// the decoder step after that chunk, whether the states are predicted or the ground truth.
pub(crate) fn future_token(
    focal: &FocalAgent,
    states: &[Pose],
    chunk: usize,
    steps_per_token: usize,
) -> (Pose, Vec<f32>, Vec<bool>) {
    let start = chunk * steps_per_token;
    let previous = match start.checked_sub(1) {
        Some(before) => states[before],
        None => focal.current,
    };
    focal.future_token(previous, &states[start..start + steps_per_token])
}
