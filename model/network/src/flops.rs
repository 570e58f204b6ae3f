//! Analytic floating-point operation counts of a scene's prediction, mirroring the engine's
//! structure (what is projected per token, per table row and per pair), so the benchmark can say
//! how close each phase runs to the machine's peak. A multiply-add counts as two operations;
//! activations, norms and softmax are left out (they are a few percent).

use amp_scene::config::AmpConfig;

/// Sizes of one scene as the engine sees them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SceneShape {
    /// Map tokens kept.
    pub map_tokens: usize,
    /// Context agent tokens kept.
    pub agent_tokens: usize,
    /// Focal agents.
    pub focal: usize,
    /// Goal modes decoded per focal agent (at most the model's modes).
    pub decode_modes: usize,
}

/// Operations of one scene.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SceneFlops {
    /// Context encoding, observed tokens and the first future token.
    pub prefill: f64,
    /// The decode steps after it, all together.
    pub steps: f64,
}

impl SceneFlops {
    /// Both phases.
    pub fn total(&self) -> f64 {
        self.prefill + self.steps
    }
}

/// Multiply-adds of an MLP with `layers` linear layers.
fn mlp(d_in: usize, d_hidden: usize, d_out: usize, layers: usize) -> f64 {
    let macs = if layers <= 1 {
        d_in * d_out
    } else {
        d_in * d_hidden + (layers - 2) * d_hidden * d_hidden + d_hidden * d_out
    };
    macs as f64
}

struct Counter<'a> {
    c: &'a AmpConfig,
}

impl Counter<'_> {
    fn pose_pairs(&self, pairs: usize) -> f64 {
        // Both directions of every pair, Fourier features then the two-layer MLP.
        2.0 * pairs as f64
            * mlp(
                6 * self.c.fourier_bands + 2,
                self.c.pose_hidden,
                self.c.pose_hidden,
                2,
            )
    }

    /// One attention call: query and output projections per query, key and value projections
    /// of the `projected` table rows it projects itself (cached rows cost nothing), pose
    /// projections and the dot products per pair.
    fn attention(&self, queries: usize, projected: usize, k: usize) -> f64 {
        let (h, p) = (self.c.hidden as f64, self.c.pose_hidden as f64);
        queries as f64 * 2.0 * h * h
            + projected as f64 * 2.0 * h * h
            + (queries * k) as f64 * (3.0 * p * h + 2.0 * h)
    }

    fn pointnet(&self, tokens: usize, points: usize, features: usize) -> f64 {
        let h = self.c.hidden;
        (tokens * points) as f64 * mlp(features, h, h, 3) + tokens as f64 * mlp(h, h, h, 2)
    }

    /// The decoder stack over `queries`, projecting `context` rows of the context table (the
    /// engine does so once per scene, at admission) and the queries themselves for the temporal
    /// attention.
    fn decoder(&self, queries: usize, context: usize, temporal_k: usize, spatial: usize) -> f64 {
        let c = self.c;
        let per_layer = self.attention(queries, context, c.decoder_map_neighbors)
            + self.attention(queries, context, c.decoder_agent_neighbors)
            + self.attention(queries, queries, temporal_k)
            + self.attention(spatial, queries, amp_scene::MAX_FOCAL_AGENTS)
            + queries as f64 * mlp(5 * c.hidden, 2 * c.hidden, c.hidden, 2);
        let pairs = queries * (c.decoder_map_neighbors + c.decoder_agent_neighbors + temporal_k)
            + spatial * amp_scene::MAX_FOCAL_AGENTS;
        c.decoder_layers as f64 * per_layer + self.pose_pairs(pairs)
    }

    fn detokenize(&self, rows: usize, scored: usize) -> f64 {
        let c = self.c;
        let h = c.hidden;
        let goals = 3 * c.modes;
        let score = scored as f64 * (mlp(h, h, h, 2) + (h * goals) as f64);
        let decode = rows as f64
            * (mlp(2 * h, h, c.short_modes, 2)
                + (c.short_modes * h) as f64
                + mlp(3 * h, h, h, 2)
                + mlp(h, h, c.steps_per_token * 4, 2)
                + mlp(h, h, c.future_steps() * 4, 2));
        score + decode + goals as f64 * mlp(2, h, h, 2)
    }
}

/// The operations one scene of `shape` costs to predict over `horizon` chunks.
pub fn scene_flops(config: &AmpConfig, shape: SceneShape, horizon: usize) -> SceneFlops {
    let count = Counter { c: config };
    let h = config.hidden;
    let rows = shape.map_tokens + shape.agent_tokens;
    let future = 2 * config.future_steps();
    let encoder = count.pointnet(
        shape.map_tokens,
        config.map_points,
        amp_scene::tokens::MAP_FEATURES,
    ) + count.pointnet(
        shape.agent_tokens,
        config.steps_per_token,
        amp_scene::tokens::AGENT_FEATURES,
    ) + config.encoder_layers as f64
        * (count.attention(rows, rows, config.encoder_neighbors)
            + rows as f64 * mlp(h, 2 * h, h, 2))
        + count.pose_pairs(rows * config.encoder_neighbors)
        + shape.agent_tokens as f64 * (mlp(h, h, future, 2) + mlp(h + future, h, h, 2));
    let observed = shape.focal * config.history_tokens;
    let sequences = shape.focal * shape.decode_modes.clamp(1, config.modes);
    let prefill = encoder
        + count.pointnet(
            observed,
            config.steps_per_token,
            amp_scene::tokens::AGENT_FEATURES,
        )
        + count.decoder(observed, rows, config.history_tokens, observed)
        + count.detokenize(sequences, shape.focal);
    let steps: f64 = (1..horizon.min(config.future_tokens))
        .map(|chunk| {
            count.pointnet(
                sequences,
                config.steps_per_token,
                amp_scene::tokens::AGENT_FEATURES,
            ) + count.decoder(sequences, 0, config.history_tokens + chunk, 0)
                + count.detokenize(sequences, 0)
        })
        .sum();
    SceneFlops {
        prefill: 2.0 * prefill,
        steps: 2.0 * steps,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_grow_with_what_they_count() {
        let shape = SceneShape {
            map_tokens: 256,
            agent_tokens: 128,
            focal: 8,
            decode_modes: 64,
        };
        let small = scene_flops(&AmpConfig::small(), shape, 16);
        assert!(
            small.steps > small.prefill,
            "decoding 8 x 64 sequences dominates"
        );
        let fewer = scene_flops(
            &AmpConfig::small(),
            SceneShape {
                decode_modes: 32,
                ..shape
            },
            16,
        );
        assert!(fewer.steps < small.steps * 0.6);
        let short = scene_flops(&AmpConfig::small(), shape, 4);
        assert!(short.steps < small.steps / 3.0 && short.prefill == small.prefill);
        let paper = scene_flops(
            &AmpConfig::paper(),
            SceneShape {
                map_tokens: 768,
                ..shape
            },
            16,
        );
        assert!(paper.total() > 10.0 * small.total());
        // The design card's estimate for the small shape is about 76 GFLOP per scene.
        assert!((20e9..200e9).contains(&small.total()), "{}", small.total());
    }
}
