//! The observed tokens of a scene's focal agents as decoder queries: the part of the forward
//! that teacher forcing and the engine's prefill share, so that both see exactly the same
//! lists (the consistency of training and inference starts here).

use super::queries::{Key, QueryLists, SceneContext};
use amp_scene::{
    config::AmpConfig,
    tokens::{AGENT_FEATURES, SceneTokens},
};

/// The observed query rows of one scene.
#[derive(Clone, Debug, Default)]
pub(crate) struct ObservedRows {
    /// Per focal agent, per observed token: its key if the token is valid.
    pub keys: Vec<Vec<Option<Key>>>,
    /// `rows x steps_per_token x AGENT_FEATURES` token states.
    pub states: Vec<f32>,
    /// Which states are valid.
    pub mask: Vec<bool>,
}

impl ObservedRows {
    /// Keys of agent `agent`'s valid observed tokens, oldest first.
    pub(crate) fn agent_keys(&self, agent: usize) -> Vec<Key> {
        self.keys[agent].iter().flatten().copied().collect()
    }
}

/// Appends the observed tokens of `tokens`' focal agents (agent-major) to `lists` as rows
/// `first_row..`. A missing token still takes a row (all states masked, posed at the agent's
/// current pose) so that row numbers stay regular, but no other token attends to it.
pub(crate) fn push_observed(
    lists: &mut QueryLists,
    tokens: &SceneTokens,
    context: &SceneContext,
    context_offset: usize,
    first_row: usize,
    config: &AmpConfig,
) -> ObservedRows {
    let steps = config.steps_per_token;
    let mut rows = ObservedRows::default();
    let mut row = first_row;
    for history in &tokens.focal_history {
        let mut keys = Vec::with_capacity(history.len());
        for (t, token) in history.iter().enumerate() {
            match token {
                Some(token) => {
                    rows.states.extend_from_slice(&token.features);
                    rows.mask.extend_from_slice(&token.mask);
                    keys.push(Some(Key {
                        row,
                        pose: token.pose,
                        token: t,
                    }));
                }
                None => {
                    rows.states
                        .extend(std::iter::repeat_n(0.0, steps * AGENT_FEATURES));
                    rows.mask.extend(std::iter::repeat_n(false, steps));
                    keys.push(None);
                }
            }
            row += 1;
        }
        rows.keys.push(keys);
    }
    for (a, focal) in tokens.focal.iter().enumerate() {
        for t in 0..config.history_tokens {
            let pose = rows.keys[a][t].map_or(focal.current, |k| k.pose);
            let temporal: Vec<Key> = rows.keys[a][..=t].iter().flatten().copied().collect();
            let spatial: Vec<Key> = rows.keys.iter().filter_map(|agent| agent[t]).collect();
            lists.push(pose, t, context, context_offset, &temporal, Some(&spatial));
        }
    }
    rows
}
