//! Attention with relative pose encodings concatenated into queries, keys and values (eqs. 3-6),
//! over neighbours gathered through an index table.
//!
//! `W [tok; pos] = W_t tok + W_p pos`: the token parts are projected once per token (keys and
//! values before the gather), so only the small pose part costs work per pair. Queries attend to
//! a ragged set of neighbours given as `[queries, k]` indices into one key table shared by every
//! scene of a batch, with a mask for the unused slots; no scene is padded to another's size.
//!
//! Two implementations of the same function: tensor operations, which gradients flow through
//! (training), and a fused host pass ([`fused`]) for lists built off an autodiff device.

mod fused;
mod table;

use std::sync::Arc;

use burn::{
    nn::{Linear, LinearConfig},
    prelude::*,
    tensor::{Bool, Int, activation::softmax},
};

pub(crate) use fused::{Positions, Slots};
pub(crate) use table::{Arena, HostTable};

/// A projected key table as an attention reads it.
#[derive(Clone, Debug)]
pub(crate) enum Table<'a> {
    /// Tensors (training, and tables projected within the same forward).
    Tensors(&'a KeyValues),
    /// Rows on the host, read in place (the inference engine's caches).
    Host(HostTable<'a>),
}

/// Shape of a [`RelativeAttention`].
#[derive(Config, Debug)]
pub(crate) struct RelativeAttentionConfig {
    /// Token width.
    pub d_model: usize,
    /// Width of the relative pose encodings.
    pub d_pose: usize,
    /// Attention heads.
    pub heads: usize,
}

/// Multi-head attention whose query, key and value each carry the pair's relative pose.
#[derive(Module, Debug)]
pub(crate) struct RelativeAttention {
    query: Linear,
    query_pose: Linear,
    key: Linear,
    key_pose: Linear,
    value: Linear,
    value_pose: Linear,
    output: Linear,
    heads: usize,
}

/// Who each query attends to.
#[derive(Clone, Debug)]
pub(crate) struct Neighbors {
    /// `[queries, k]` rows of the key table; unused slots may hold any valid row.
    pub index: Tensor<2, Int>,
    /// `[queries, k]`: true for a real neighbour.
    pub mask: Tensor<2, Bool>,
    /// Both pose encodings of every slot.
    pub(crate) poses: PoseEncodings,
}

/// Where a list's pose encodings are: tensors on an autodiff device (training), on the host
/// off one, for the fused pass (the tensor path, taken there only by tests, makes tensors of
/// them when it needs them).
#[derive(Clone, Debug)]
pub(crate) enum PoseEncodings {
    /// `[queries, k, d_pose]` each: `Pos(i; j)`, the neighbour seen from the query, and
    /// `Pos(j; i)`, the query seen from the neighbour.
    Tensors(Box<[Tensor<3>; 2]>),
    /// The lists and both encodings on the host.
    Host(Arc<Slots>),
}

impl Neighbors {
    /// The host copy of the lists, for the fused pass.
    pub(crate) fn host(&self) -> Option<&Arc<Slots>> {
        match &self.poses {
            PoseEncodings::Host(slots) => Some(slots),
            PoseEncodings::Tensors(_) => None,
        }
    }

    /// Both pose encodings as tensors on `device`.
    fn pose_tensors(&self, device: &Device) -> (Tensor<3>, Tensor<3>) {
        match &self.poses {
            PoseEncodings::Tensors(poses) => {
                let [query, key] = poses.as_ref().clone();
                (query, key)
            }
            PoseEncodings::Host(slots) => {
                let [n, k] = self.index.dims();
                let tensor = |values: &[f32]| {
                    Tensor::<3>::from_data(
                        TensorData::new(values.to_vec(), [n, k, slots.d_pose]),
                        device,
                    )
                };
                (tensor(&slots.pose_query), tensor(&slots.pose_key))
            }
        }
    }

    /// The lists without their host copy: attention over them takes the tensor path.
    #[cfg(test)]
    pub(crate) fn tensors_only(mut self) -> Self {
        let (query, key) = self.pose_tensors(&self.index.device());
        self.poses = PoseEncodings::Tensors(Box::new([query, key]));
        self
    }
}

/// Rotary position embedding angles: the temporal position of each query and each neighbour.
#[derive(Clone, Debug)]
pub(crate) struct Rotary {
    /// `[queries, k]`, token index of the query (repeated along k).
    pub query_position: Tensor<2>,
    /// `[queries, k]`, token index of each neighbour.
    pub key_position: Tensor<2>,
    /// The same positions on the host, for the fused pass; `None` on an autodiff device.
    pub(crate) host: Option<Arc<Positions>>,
}

impl Rotary {
    /// Positions of `[queries, k]` slots (`query_position` repeats each query's along its row).
    pub(crate) fn new(
        query_position: Vec<f32>,
        key_position: Vec<f32>,
        [n, k]: [usize; 2],
        device: &Device,
    ) -> Self {
        let host = (!device.is_autodiff()).then(|| {
            Arc::new(Positions {
                query: query_position.iter().step_by(k.max(1)).copied().collect(),
                key: key_position.clone(),
            })
        });
        let tensor =
            |values: Vec<f32>| Tensor::<2>::from_data(TensorData::new(values, [n, k]), device);
        Self {
            query_position: tensor(query_position),
            key_position: tensor(key_position),
            host,
        }
    }
}

impl RelativeAttentionConfig {
    /// Builds the attention on `device`.
    pub(crate) fn init(&self, device: &Device) -> RelativeAttention {
        let token = || LinearConfig::new(self.d_model, self.d_model).init(device);
        let pose = || {
            LinearConfig::new(self.d_pose, self.d_model)
                .with_bias(false)
                .init(device)
        };
        RelativeAttention {
            query: token(),
            query_pose: pose(),
            key: token(),
            key_pose: pose(),
            value: token(),
            value_pose: pose(),
            output: token(),
            heads: self.heads,
        }
    }
}

/// The token parts of a key table's keys and values (`W_t tok + b`), projected once: what
/// the decoder caches per token instead of re-projecting every cached token at every step.
#[derive(Clone, Debug)]
pub(crate) struct KeyValues {
    /// `[rows, d_model]`.
    pub key: Tensor<2>,
    /// `[rows, d_model]`.
    pub value: Tensor<2>,
}

impl KeyValues {
    /// Rows `range` of both tables.
    pub(crate) fn rows(&self, range: std::ops::Range<usize>) -> Self {
        Self {
            key: self.key.clone().slice_dim(0, range.clone()),
            value: self.value.clone().slice_dim(0, range),
        }
    }
}

impl RelativeAttention {
    /// The token parts of keys and values of the table `keys` (`[m, d_model]`).
    pub(crate) fn key_values(&self, keys: Tensor<2>) -> KeyValues {
        KeyValues {
            key: self.key.forward(keys.clone()),
            value: self.value.forward(keys),
        }
    }

    /// # Shapes
    /// - `queries`: `[n, d_model]`; `query_bias` (the temporal embedding TPE): `[n, d_model]`
    /// - `keys`: `[m, d_model]`, the table `neighbors.index` points into
    /// - returns `[n, d_model]`; a query with no real neighbour gets the output bias only
    pub(crate) fn forward(
        &self,
        queries: Tensor<2>,
        query_bias: Option<Tensor<2>>,
        keys: Tensor<2>,
        neighbors: &Neighbors,
        rotary: Option<&Rotary>,
    ) -> Tensor<2> {
        let table = self.key_values(keys);
        self.attend(
            queries,
            query_bias,
            &Table::Tensors(&table),
            neighbors,
            rotary,
        )
    }

    /// [`Self::forward`] over a table whose token parts are already projected.
    pub(crate) fn attend(
        &self,
        queries: Tensor<2>,
        query_bias: Option<Tensor<2>>,
        table: &Table,
        neighbors: &Neighbors,
        rotary: Option<&Rotary>,
    ) -> Tensor<2> {
        let mut q = self.query.forward(queries);
        if let Some(bias) = query_bias {
            q = q + bias;
        }
        let fused = match (neighbors.host(), rotary.map(|r| &r.host)) {
            (Some(slots), None) => Some((slots, None)),
            (Some(slots), Some(Some(positions))) => Some((slots, Some(positions.as_ref()))),
            _ => None,
        };
        let mixed = match (fused, table) {
            (Some((slots, positions)), Table::Host(rows)) => {
                self.mix_fused(q, rows, slots, positions)
            }
            (Some((slots, positions)), Table::Tensors(tensors)) => {
                let arena = Arena::of(tensors, 0);
                let mut rows = HostTable::new(q.dims()[1]);
                rows.push(arena.view());
                self.mix_fused(q, &rows, slots, positions)
            }
            (None, Table::Tensors(tensors)) => self.mix(q, tensors, neighbors, rotary),
            (None, Table::Host(rows)) => {
                let tensors = rows.to_tensors(&q.device());
                self.mix(q, &tensors, neighbors, rotary)
            }
        };
        self.output.forward(mixed)
    }

    /// The attention-mixed values (before the output projection) by tensor operations.
    fn mix(
        &self,
        q: Tensor<2>,
        table: &KeyValues,
        neighbors: &Neighbors,
        rotary: Option<&Rotary>,
    ) -> Tensor<2> {
        let [n, k] = neighbors.index.dims();
        let d = q.dims()[1];
        let head = d / self.heads;
        let (pose_query, pose_key) = neighbors.pose_tensors(&q.device());
        let q = q.unsqueeze_dim::<3>(1) + self.query_pose.forward(pose_query);
        let rows = neighbors.index.clone().reshape([n * k]);
        let gather = |table: Tensor<2>| table.select(0, rows.clone()).reshape([n, k, d]);
        let key = gather(table.key.clone()) + self.key_pose.forward(pose_key.clone());
        let value = gather(table.value.clone()) + self.value_pose.forward(pose_key);

        let (mut q, mut key) = (
            q.reshape([n, k, self.heads, head]),
            key.reshape([n, k, self.heads, head]),
        );
        if let Some(rotary) = rotary {
            q = rotate(q, rotary.query_position.clone());
            key = rotate(key, rotary.key_position.clone());
        }
        let logits = (q * key).sum_dim(3).squeeze_dim::<3>(3) / (head as f64).sqrt();
        let mask = neighbors
            .mask
            .clone()
            .unsqueeze_dim::<3>(2)
            .expand([n, k, self.heads]);
        let weights = softmax(logits.mask_fill(mask.clone().bool_not(), -1e9), 1) * mask.float();
        let mixed =
            (weights.unsqueeze_dim::<4>(3) * value.reshape([n, k, self.heads, head])).sum_dim(1);
        mixed.reshape([n, d])
    }

    /// [`Self::mix`] by the fused host pass.
    fn mix_fused(
        &self,
        q: Tensor<2>,
        table: &HostTable,
        slots: &Slots,
        positions: Option<&Positions>,
    ) -> Tensor<2> {
        let shape = q.dims();
        let device = q.device();
        let weights = fused::PoseWeights {
            query: host(self.query_pose.weight.val()),
            key: host(self.key_pose.weight.val()),
            value: host(self.value_pose.weight.val()),
        };
        let mixed = fused::attend(
            &fused::Inputs {
                heads: self.heads,
                queries: &host(q),
                table,
                slots,
                rotary: positions,
            },
            &weights,
        );
        Tensor::from_data(TensorData::new(mixed, shape), &device)
    }
}

/// A float tensor's values on the host.
pub(crate) fn host<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    let data = t.into_data();
    match data.as_slice::<f32>() {
        Ok(values) => values.to_vec(),
        Err(_) => data.iter::<f32>().collect(),
    }
}

/// RoPE within each head: the two halves of a head's dimensions form the rotated pairs, each
/// pair turned by `position * 10000^(-2i/head)`.
fn rotate(x: Tensor<4>, position: Tensor<2>) -> Tensor<4> {
    let [n, k, heads, head] = x.dims();
    let half = head / 2;
    let device = x.device();
    let inverse: Vec<f32> = (0..half)
        .map(|i| 10000f32.powf(-(2.0 * i as f32) / head as f32))
        .collect();
    let inverse =
        Tensor::<1>::from_data(TensorData::new(inverse, [half]), &device).reshape([1, 1, 1, half]);
    let angle = position.reshape([n, k, 1, 1]) * inverse;
    let (cos, sin) = (angle.clone().cos(), angle.sin());
    let (a, b) = (
        x.clone().slice_dim(3, 0..half),
        x.slice_dim(3, half..2 * half),
    );
    let turned = [
        a.clone() * cos.clone() - b.clone() * sin.clone(),
        a * sin + b * cos,
    ];
    let out = Tensor::cat(turned.to_vec(), 3);
    debug_assert_eq!(out.dims(), [n, k, heads, 2 * half]);
    out
}
