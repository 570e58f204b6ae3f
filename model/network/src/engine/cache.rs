//! A scene's cache: how it is cut from the prefill forward, and where each future token's
//! projection lies in it.

use std::ops::Range;

use crate::{
    attention::{Arena, KeyValues},
    decoder::ContextKeyValues,
};

/// One decoder layer's cache for a scene, on the host: its context projected for the
/// cross-attentions, and the temporal attention's projection of every token so far. Each token
/// is projected once, when it is produced, into an arena reserved at admission for the whole
/// decode; a step reads the arenas in place, however many chunks it splits the scene over.
#[derive(Clone, Debug)]
pub(super) struct LayerCache {
    /// The scene's context table projected for the map cross-attention.
    pub map: Arena,
    /// The same for the non-focal agent cross-attention.
    pub agents: Arena,
    /// The observed tokens (`focal agents * history_tokens` rows, once per agent), then per
    /// decoded future token one row per sequence.
    pub temporal: Arena,
    /// How many leading rows of `temporal` are observed tokens.
    pub observed: usize,
}

/// What a prefill forward projected, from which an admitted scene's cache is cut.
#[derive(Clone, Debug)]
pub(super) struct Projected<'a> {
    /// Per layer, the temporal projection of every query of the forward.
    pub temporal: &'a [KeyValues],
    /// Per layer, the projected context table of the forward.
    pub context: &'a [ContextKeyValues],
    /// The scene's rows of that context table.
    pub context_rows: Range<usize>,
}

impl LayerCache {
    /// Every layer's cache of one scene, cut from what its prefill forward `projected`: the
    /// scene's context rows, and its observed queries `observed` (in order), with room for
    /// `future_rows` more.
    pub(super) fn cut(
        projected: &Projected<'_>,
        observed: Range<usize>,
        future_rows: usize,
    ) -> Vec<Self> {
        projected
            .temporal
            .iter()
            .zip(projected.context)
            .map(|(own, context)| {
                let context = context.rows(projected.context_rows.clone());
                Self {
                    map: Arena::of(&context.map, 0),
                    agents: Arena::of(&context.agents, 0),
                    temporal: Arena::of(&own.rows(observed.clone()), future_rows),
                    observed: observed.len(),
                }
            })
            .collect()
    }
}

/// The row of a cache of `observed` observed rows that holds future token `token` (0 = the
/// first) of sequence `sequence`, in a scene of `sequences` sequences.
pub(super) fn future_row(
    observed: usize,
    sequences: usize,
    token: usize,
    sequence: usize,
) -> usize {
    observed + token * sequences + sequence
}
