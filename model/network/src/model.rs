//! The whole AMP network and the two halves of its forward that training and inference share:
//! context encoding, and the stack of decoder layers over a set of queried focal tokens.

use burn::{module::Param, nn::Initializer, prelude::*};

use super::{
    attention::{Arena, HostTable, KeyValues, Table},
    context_batch::ContextBatch,
    decoder::{ContextKeyValues, ContextTables, DecoderLayer, DecoderNeighbors},
    detokenizer::{Anchors, Detokenizer},
    encoder::ContextEncoder,
    int_tensor,
    map_cache::MapTokenCache,
    pointnet::PointIndex,
    pose_encoding::{PoseEncoding, PoseEncodingConfig},
    queries::{QueryLists, SceneContext},
};
use amp_scene::{
    config::AmpConfig,
    tokens::{AGENT_FEATURES, SceneTokens},
    trajectory::Confidence,
};

/// The AMP network.
#[derive(Module, Debug)]
pub struct AmpNetwork {
    pose: PoseEncoding,
    context: ContextEncoder,
    decoder: Vec<DecoderLayer>,
    temporal_embedding: Param<Tensor<2>>,
    detokenizer: Detokenizer,
    #[module(skip)]
    config: AmpConfig,
}

/// Touches every float parameter, which runs its pending initialiser.
struct Materialize;

impl burn::module::ModuleVisitor for Materialize {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let _ = param.val();
    }
}

/// The output of the decoder stack.
#[derive(Clone, Debug)]
pub(crate) struct DecoderOutput {
    /// `[queries, hidden]` after the last layer.
    pub features: Tensor<2>,
    /// Per layer, the temporal attention's projection of the queries: what later tokens of
    /// their sequences attend to (the paper's KV-cache, eq. 7), projected once.
    pub temporal: Vec<KeyValues>,
}

impl AmpNetwork {
    /// A network with fresh weights around `anchors`.
    /// Parameters are drawn from the device's generator here, at construction: burn
    /// initialises lazily, on first use, and a draw that happens whenever some later code first
    /// touches a weight would make a seeded network depend on what ran in between.
    pub fn new(config: &AmpConfig, anchors: &Anchors, device: &Device) -> Self {
        let tokens = config.history_tokens + config.future_tokens;
        let network = Self {
            pose: PoseEncodingConfig::new(config.fourier_bands, config.pose_hidden)
                .with_relative(config.ablation.relative_pose)
                .init(device),
            context: ContextEncoder::new(config, device),
            decoder: (0..config.decoder_layers)
                .map(|_| DecoderLayer::new(config, device))
                .collect(),
            temporal_embedding: Initializer::Normal {
                mean: 0.0,
                std: 0.1,
            }
            .init([tokens, config.hidden], device),
            detokenizer: Detokenizer::new(config, anchors, device),
            config: config.clone(),
        };
        network.visit(&mut Materialize);
        network
    }

    /// The hyper-parameters.
    pub fn config(&self) -> &AmpConfig {
        &self.config
    }

    /// The same weights with another fuse exponent (eq. 10): the fuse is not learned, so
    /// trying another needs no retraining.
    pub fn with_fuse_tau(mut self, tau: f64) -> Self {
        self.config.fuse_tau = tau;
        self
    }

    /// The same weights with another NMS distance between the final trajectories' end
    /// points: picked after decoding, so also tried without retraining.
    pub fn with_nms_distance(mut self, metres: f64) -> Self {
        self.config.nms_distance = metres;
        self
    }

    /// The same weights with another learned confidence for the final trajectories (`None`:
    /// the first token's scores rank them): fitted after training, on the model's rollouts.
    pub fn with_confidence(mut self, confidence: Option<Confidence>) -> Self {
        self.config.confidence = confidence;
        self
    }

    /// The detokenizer.
    pub fn detokenizer(&self) -> &Detokenizer {
        &self.detokenizer
    }

    /// Encodes the context of several scenes in one batch and hands back each scene's part;
    /// map tokens through `map_cache` when given (inference only).
    pub(crate) fn encode_context(
        &self,
        scenes: &[&SceneTokens],
        map_cache: Option<&MapTokenCache>,
        device: &Device,
    ) -> Vec<SceneContext> {
        self.encode_context_with_dense(scenes, map_cache, device).0
    }

    /// [`Self::encode_context`], plus the dense future head's output: `[context agent tokens,
    /// future_steps * 2]`, scene-major in each scene's `context_agents` order (`None` when no
    /// scene has a context agent). Training regresses it; inference has no use for it.
    pub(crate) fn encode_context_with_dense(
        &self,
        scenes: &[&SceneTokens],
        map_cache: Option<&MapTokenCache>,
        device: &Device,
    ) -> (Vec<SceneContext>, Option<Tensor<2>>) {
        let batch = ContextBatch::new(scenes, &self.config);
        let encoded = self.context.forward(&batch, &self.pose, map_cache, device);
        let contexts = batch
            .scenes
            .iter()
            .map(|rows| {
                let table: Vec<usize> = rows.map.clone().chain(rows.agents.clone()).collect();
                let features = if table.is_empty() {
                    Tensor::zeros([0, self.config.hidden], device)
                } else {
                    encoded
                        .features
                        .clone()
                        .select(0, int_tensor(&table, device))
                };
                SceneContext {
                    features,
                    poses: table.iter().map(|&r| batch.poses[r]).collect(),
                    map_rows: rows.map.len(),
                }
            })
            .collect();
        (contexts, encoded.dense_future)
    }

    /// Encodes agent tokens (`tokens x steps_per_token x AGENT_FEATURES` states and their mask)
    /// with the PointNet all agents share.
    pub(crate) fn agent_tokens(&self, states: &[f32], mask: &[bool], device: &Device) -> Tensor<2> {
        let rows = states.len() / AGENT_FEATURES;
        let points = Tensor::<2>::from_data(
            TensorData::new(states.to_vec(), [rows, AGENT_FEATURES]),
            device,
        );
        self.context.agent_tokens(
            points,
            &PointIndex::from_mask(mask, self.config.steps_per_token),
        )
    }

    /// The queries' neighbour lists as tensors.
    pub(crate) fn neighbors(&self, lists: &QueryLists, device: &Device) -> DecoderNeighbors {
        lists.to_device(
            &self.pose,
            self.temporal_embedding.val(),
            self.config.ablation,
            device,
        )
    }

    /// Every decoder layer's projection of a context table (`[rows, hidden]`).
    pub(crate) fn context_key_values(&self, context: Tensor<2>) -> Vec<ContextKeyValues> {
        self.decoder
            .iter()
            .map(|layer| layer.context_key_values(context.clone()))
            .collect()
    }

    /// Runs the decoder stack over `queries` against the layers' context tables. The temporal
    /// lists of a layer point into `cached[layer]` followed by the queries' own projection at
    /// that layer, or, without `cached`, into the queries' own projection alone.
    pub(crate) fn decode(
        &self,
        queries: Tensor<2>,
        context: &[ContextTables<'_>],
        neighbors: &DecoderNeighbors,
        cached: Option<&[HostTable<'_>]>,
    ) -> DecoderOutput {
        let mut x = queries;
        let mut temporal = Vec::with_capacity(self.decoder.len());
        for (l, (layer, context)) in self.decoder.iter().zip(context).enumerate() {
            let own = layer.temporal_key_values(x.clone());
            x = match cached {
                None => layer.forward(x, context, &Table::Tensors(&own), neighbors),
                Some(cached) => {
                    let arena = Arena::of(&own, 0);
                    let mut table = cached
                        .get(l)
                        .cloned()
                        .unwrap_or_else(|| HostTable::new(self.config.hidden));
                    table.push(arena.view());
                    layer.forward(x, context, &Table::Host(table), neighbors)
                }
            };
            temporal.push(own);
        }
        DecoderOutput {
            features: x,
            temporal,
        }
    }
}
