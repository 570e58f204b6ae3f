//! The gathered relative attention of [`super::RelativeAttention`] as one pass over each query's
//! neighbours on the host, for forwards that no gradient flows through (the inference engine).
//!
//! The tensor formulation materialises `[queries, k, d_model]` tables (the three pose
//! projections, the gathered keys and values, their sums and products) and spends most of its
//! time allocating and copying them. Here a task of queries keeps its pairs in scratch rows, and
//! the pose terms are split so that the only per-pair product left is one `d_pose x heads
//! d_pose` matrix, computed for all of the task's pairs as one blocked matrix product:
//!
//! `(q + W_q p_q)·(k + W_k p_k) = q·k + p_q·(W_qᵀ k) + (W_kᵀ q + W_qᵀ W_k p_q)·p_k` per head,
//! where `W_qᵀ k` is computed once per key row and `W_kᵀ q` once per query; and
//! `Σ w (v + W_v p_k) = Σ w v + W_v (Σ w p_k)`. RoPE rotates whole pose-projected vectors, so
//! rotary attention projects both poses per pair instead (its lists are the short ones).

use rayon::prelude::*;

use super::table::HostTable;
use crate::kernels::{add, axpy, dot, dots, matmul};

/// Queries handled by one parallel task: enough to amortise the task, few enough to spread.
const QUERIES_PER_TASK: usize = 16;

/// The host inputs of one attention call.
#[derive(Debug)]
pub(crate) struct Inputs<'a> {
    /// Attention heads.
    pub heads: usize,
    /// `[n, d]`: projected queries, bias and temporal embedding included.
    pub queries: &'a [f32],
    /// The token parts of the keys and values.
    pub table: &'a HostTable<'a>,
    /// The neighbour lists.
    pub slots: &'a Slots,
    /// RoPE positions, for temporal attention.
    pub rotary: Option<&'a Positions>,
}

/// Neighbour lists and both pose encodings of every slot, on the host.
#[derive(Clone, Debug, Default)]
pub(crate) struct Slots {
    /// Slots per query.
    pub k: usize,
    /// `[n, k]` key rows.
    pub index: Vec<usize>,
    /// `[n, k]`: true for a real neighbour.
    pub mask: Vec<bool>,
    /// Width of a pose encoding.
    pub d_pose: usize,
    /// `[n, k, d_pose]`: `Pos(i; j)`.
    pub pose_query: Vec<f32>,
    /// `[n, k, d_pose]`: `Pos(j; i)`.
    pub pose_key: Vec<f32>,
}

/// RoPE positions on the host.
#[derive(Clone, Debug, Default)]
pub(crate) struct Positions {
    /// `[n]`: each query's token index.
    pub query: Vec<f32>,
    /// `[n, k]`: each neighbour's token index.
    pub key: Vec<f32>,
}

/// The pose projections of one attention, `[d_pose, d]` row-major as burn's `Linear` stores
/// them (`x W`).
#[derive(Debug)]
pub(crate) struct PoseWeights {
    /// `W_q`.
    pub query: Vec<f32>,
    /// `W_k`.
    pub key: Vec<f32>,
    /// `W_v`.
    pub value: Vec<f32>,
}

/// Sizes shared by every query of a call.
#[derive(Clone, Copy, Debug)]
struct Shape {
    d: usize,
    heads: usize,
    head: usize,
    p: usize,
    k: usize,
    scale: f32,
}

/// The attention-mixed values of every query, `[n, d]`, before the output projection; a query
/// with no real neighbour gets zeros.
pub(crate) fn attend(inputs: &Inputs, weights: &PoseWeights) -> Vec<f32> {
    let slots = inputs.slots;
    let n = slots.mask.len() / slots.k.max(1);
    if n == 0 {
        return Vec::new();
    }
    let d = inputs.queries.len() / n;
    let head = d / inputs.heads;
    let shape = Shape {
        d,
        heads: inputs.heads,
        head,
        p: slots.d_pose,
        k: slots.k,
        scale: 1.0 / (head as f32).sqrt(),
    };
    let split = inputs
        .rotary
        .is_none()
        .then(|| Split::new(inputs, weights, shape));
    let angles = inputs.rotary.map(|positions| Angles::new(positions, shape));
    let mut out = vec![0.0; n * d];
    let arch = pulp::Arch::new();
    out.par_chunks_mut(d * QUERIES_PER_TASK)
        .enumerate()
        .for_each_init(
            // Once per piece of work rayon hands a thread, not per task: the per-pair rows
            // are large enough that allocating them per task had the kernel zeroing fresh
            // pages for a tenth of a decode step.
            || Scratch::new(shape, angles.is_some()),
            |scratch, (task, rows)| {
                arch.dispatch(Task {
                    first: task * QUERIES_PER_TASK,
                    rows,
                    scratch,
                    inputs,
                    weights,
                    shape,
                    split: split.as_ref(),
                    angles: angles.as_ref(),
                })
            },
        );
    out
}

/// The queries of one parallel task, run under the widest vector instructions the CPU has
/// (everything they call is inlined into [`pulp::WithSimd::with_simd`] for that).
struct Task<'a> {
    first: usize,
    rows: &'a mut [f32],
    scratch: &'a mut Scratch,
    inputs: &'a Inputs<'a>,
    weights: &'a PoseWeights,
    shape: Shape,
    split: Option<&'a Split>,
    angles: Option<&'a Angles>,
}

impl pulp::WithSimd for Task<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) {
        let scratch = self.scratch;
        let Shape { d, heads, p, k, .. } = self.shape;
        let slots = self.inputs.slots;
        let pairs = self.rows.len() / d * k;
        let task_poses = self.first * k * p..(self.first * k + pairs) * p;
        match (self.split, self.angles) {
            (Some(split), _) => matmul(
                &mut scratch.pair_query,
                &slots.pose_query[task_poses],
                &split.pose_pose,
                heads * p,
            ),
            (None, Some(_)) => {
                matmul(
                    &mut scratch.pair_query,
                    &slots.pose_query[task_poses.clone()],
                    &self.weights.query,
                    d,
                );
                matmul(
                    &mut scratch.pair_key,
                    &slots.pose_key[task_poses],
                    &self.weights.key,
                    d,
                );
            }
            (None, None) => {}
        }
        for (r, row) in self.rows.chunks_mut(self.shape.d).enumerate() {
            let query = Query {
                i: self.first + r,
                inputs: self.inputs,
                weights: self.weights,
                shape: self.shape,
            };
            match (self.split, self.angles) {
                (Some(split), _) => query.logits_split(split, r, scratch),
                (None, Some(angles)) => query.logits_rotary(angles, r, scratch),
                (None, None) => {}
            }
            query.mix(row, scratch);
        }
    }
}

/// What the split formulation precomputes per call.
#[derive(Debug)]
struct Split {
    /// `[d_pose, heads * d_pose]`: `W_q,hᵀ W_k,h` of every head side by side.
    pose_pose: Vec<f32>,
    /// `[rows, heads * d_pose]`: `W_q,hᵀ k_h` of every key row.
    key_pose: Vec<f32>,
    /// `[d, d_pose]`: `W_k` transposed, to project each query's heads.
    key_transposed: Vec<f32>,
}

impl Split {
    fn new(inputs: &Inputs, weights: &PoseWeights, shape: Shape) -> Self {
        let Shape {
            d, heads, head, p, ..
        } = shape;
        let hp = heads * p;
        let mut pose_pose = vec![0.0; p * hp];
        for a in 0..p {
            for h in 0..heads {
                let wq = &weights.query[a * d + h * head..][..head];
                for b in 0..p {
                    let wk = &weights.key[b * d + h * head..][..head];
                    pose_pose[a * hp + h * p + b] = dot(wq, wk);
                }
            }
        }
        let query_transposed = transpose(&weights.query, p, d);
        // Only the rows some query attends to: a few sequences of one agent read a small part
        // of a scene's context.
        let table = inputs.table;
        let mut needed = vec![false; table.rows()];
        for (&row, &real) in inputs.slots.index.iter().zip(&inputs.slots.mask) {
            if real && let Some(flag) = needed.get_mut(row) {
                *flag = true;
            }
        }
        let mut key_pose = vec![0.0; table.rows() * hp];
        key_pose
            .par_chunks_mut(hp * QUERIES_PER_TASK)
            .enumerate()
            .for_each(|(task, out)| {
                pulp::Arch::new().dispatch(KeyPoses {
                    first: task * QUERIES_PER_TASK,
                    out,
                    needed: &needed,
                    table,
                    transposed: &query_transposed,
                    shape,
                })
            });
        Self {
            pose_pose,
            key_pose,
            key_transposed: transpose(&weights.key, p, d),
        }
    }
}

/// `W_qᵀ k` of a run of key rows (those that are needed), vectorised like [`Task`].
struct KeyPoses<'a> {
    first: usize,
    out: &'a mut [f32],
    needed: &'a [bool],
    table: &'a HostTable<'a>,
    transposed: &'a [f32],
    shape: Shape,
}

impl pulp::WithSimd for KeyPoses<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) {
        let hp = self.shape.heads * self.shape.p;
        for (r, out) in self.out.chunks_mut(hp).enumerate() {
            let row = self.first + r;
            if self.needed[row] {
                project_heads(out, self.table.row(row).0, self.transposed, self.shape);
            }
        }
    }
}

/// `out[h * p + a] = Σ_c w[a, h * head + c] x[h * head + c]`: `x`'s heads seen through a
/// `[d_pose, d]` pose projection, given as its `[d, d_pose]` transpose (so that the loop runs
/// along rows).
#[inline(always)]
fn project_heads(out: &mut [f32], x: &[f32], transposed: &[f32], shape: Shape) {
    let Shape { head, p, .. } = shape;
    out.fill(0.0);
    for (c, &v) in x.iter().enumerate() {
        let h = c / head;
        axpy(&mut out[h * p..][..p], v, &transposed[c * p..][..p]);
    }
}

/// A `[rows, columns]` row-major matrix transposed.
fn transpose(m: &[f32], rows: usize, columns: usize) -> Vec<f32> {
    let mut out = vec![0.0; m.len()];
    for r in 0..rows {
        for c in 0..columns {
            out[c * rows + r] = m[r * columns + c];
        }
    }
    out
}

/// The RoPE cosines and sines of every position a call uses.
#[derive(Debug)]
struct Angles {
    /// Distinct positions, sorted.
    positions: Vec<f32>,
    /// `[positions, head / 2]`.
    cos: Vec<f32>,
    /// `[positions, head / 2]`.
    sin: Vec<f32>,
    half: usize,
}

impl Angles {
    fn new(positions: &Positions, shape: Shape) -> Self {
        let half = shape.head / 2;
        let mut distinct: Vec<f32> = positions
            .query
            .iter()
            .chain(&positions.key)
            .copied()
            .collect();
        distinct.sort_by(f32::total_cmp);
        distinct.dedup();
        let inverse: Vec<f32> = (0..half)
            .map(|i| 10000f32.powf(-(2.0 * i as f32) / shape.head as f32))
            .collect();
        let (mut cos, mut sin) = (Vec::new(), Vec::new());
        for &position in &distinct {
            for &f in &inverse {
                let angle = position * f;
                cos.push(angle.cos());
                sin.push(angle.sin());
            }
        }
        Self {
            positions: distinct,
            cos,
            sin,
            half,
        }
    }

    /// Turns each head of `x` by `position` (the pairs are the two halves of a head).
    #[inline(always)]
    fn rotate(&self, x: &mut [f32], position: f32, shape: Shape) {
        let at = self
            .positions
            .binary_search_by(|p| p.total_cmp(&position))
            .unwrap_or(0);
        let half = self.half;
        let (cos, sin) = (
            &self.cos[at * half..][..half],
            &self.sin[at * half..][..half],
        );
        for h in x.chunks_mut(shape.head).take(shape.heads) {
            let (a, b) = h.split_at_mut(half);
            for c in 0..half {
                let (x0, x1) = (a[c], b[c]);
                a[c] = x0 * cos[c] - x1 * sin[c];
                b[c] = x0 * sin[c] + x1 * cos[c];
            }
        }
    }
}

/// Scratch rows of one worker, reused task after task and query after query.
struct Scratch {
    /// `[k, heads]` logits, then weights.
    logits: Vec<f32>,
    /// `[heads * d_pose]`: `W_kᵀ q`.
    query_pose: Vec<f32>,
    /// `[heads * d_pose]`: the attention-weighted key poses.
    pair: Vec<f32>,
    /// `[d]` each: pose-projected query and key of a rotary pair.
    query: Vec<f32>,
    key: Vec<f32>,
    /// Per pair of the task: `Pos(i; j) W_q,hᵀ W_k,h` of every head (`[pairs, heads * d_pose]`)
    /// for the split formulation, `Pos(i; j) W_q` (`[pairs, d]`) for rotary attention.
    pair_query: Vec<f32>,
    /// Rotary attention only: `Pos(j; i) W_k` per pair, `[pairs, d]`.
    pair_key: Vec<f32>,
}

impl Scratch {
    #[inline(always)]
    fn new(shape: Shape, rotary: bool) -> Self {
        let hp = shape.heads * shape.p;
        let pairs = QUERIES_PER_TASK * shape.k;
        Self {
            logits: vec![0.0; shape.k * shape.heads],
            query_pose: vec![0.0; hp],
            pair: vec![0.0; hp],
            query: vec![0.0; shape.d],
            key: vec![0.0; shape.d],
            pair_query: vec![0.0; pairs * hp.max(shape.d)],
            pair_key: vec![0.0; if rotary { pairs * shape.d } else { 0 }],
        }
    }
}

/// One query of a call.
struct Query<'a> {
    i: usize,
    inputs: &'a Inputs<'a>,
    weights: &'a PoseWeights,
    shape: Shape,
}

impl Query<'_> {
    #[inline(always)]
    fn q(&self) -> &[f32] {
        &self.inputs.queries[self.i * self.shape.d..][..self.shape.d]
    }

    /// The slot's key row, if it is a real neighbour.
    #[inline(always)]
    fn neighbor(&self, s: usize) -> Option<usize> {
        let at = self.i * self.shape.k + s;
        self.inputs.slots.mask[at].then(|| self.inputs.slots.index[at])
    }

    #[inline(always)]
    fn poses(&self, s: usize) -> (&[f32], &[f32]) {
        let p = self.shape.p;
        let at = (self.i * self.shape.k + s) * p;
        let slots = self.inputs.slots;
        (&slots.pose_query[at..][..p], &slots.pose_key[at..][..p])
    }

    /// Logits of the split formulation; `r`: the query's row in its task.
    #[inline(always)]
    fn logits_split(&self, split: &Split, r: usize, scratch: &mut Scratch) {
        let Shape {
            heads,
            head,
            p,
            k,
            scale,
            ..
        } = self.shape;
        let hp = heads * p;
        let q = self.q();
        project_heads(
            &mut scratch.query_pose,
            q,
            &split.key_transposed,
            self.shape,
        );
        for s in 0..k {
            let Some(j) = self.neighbor(s) else { continue };
            let (pq, pk) = self.poses(s);
            let pair = &scratch.pair_query[(r * k + s) * hp..][..hp];
            let (key, _) = self.inputs.table.row(j);
            let key_pose = &split.key_pose[j * hp..][..hp];
            for h in 0..heads {
                let part = h * p..(h + 1) * p;
                let logit = dots([
                    (&q[h * head..][..head], &key[h * head..][..head]),
                    (pq, &key_pose[part.clone()]),
                    (&scratch.query_pose[part.clone()], pk),
                    (&pair[part], pk),
                ]);
                scratch.logits[s * heads + h] = logit * scale;
            }
        }
    }

    /// Logits of rotary attention; `r`: the query's row in its task.
    #[inline(always)]
    fn logits_rotary(&self, angles: &Angles, r: usize, scratch: &mut Scratch) {
        let Shape {
            d,
            heads,
            head,
            k,
            scale,
            ..
        } = self.shape;
        let Some(positions) = self.inputs.rotary else {
            return;
        };
        for s in 0..k {
            let Some(j) = self.neighbor(s) else { continue };
            let pair = (r * k + s) * d..(r * k + s + 1) * d;
            add(
                &mut scratch.query,
                self.q(),
                &scratch.pair_query[pair.clone()],
            );
            add(
                &mut scratch.key,
                self.inputs.table.row(j).0,
                &scratch.pair_key[pair],
            );
            angles.rotate(&mut scratch.query, positions.query[self.i], self.shape);
            angles.rotate(&mut scratch.key, positions.key[self.i * k + s], self.shape);
            for h in 0..heads {
                let logit = dot(
                    &scratch.query[h * head..][..head],
                    &scratch.key[h * head..][..head],
                );
                scratch.logits[s * heads + h] = logit * scale;
            }
        }
    }

    /// Softmax over the real neighbours per head, then the weighted values into `row`.
    #[inline(always)]
    fn mix(&self, row: &mut [f32], scratch: &mut Scratch) {
        let Shape {
            d,
            heads,
            head,
            p,
            k,
            ..
        } = self.shape;
        for h in 0..heads {
            let mut max = f32::NEG_INFINITY;
            for s in 0..k {
                if self.neighbor(s).is_some() {
                    max = max.max(scratch.logits[s * heads + h]);
                }
            }
            let mut total = 0.0;
            for s in 0..k {
                let w = if self.neighbor(s).is_some() {
                    (scratch.logits[s * heads + h] - max).exp()
                } else {
                    0.0
                };
                scratch.logits[s * heads + h] = w;
                total += w;
            }
            if total > 0.0 {
                for s in 0..k {
                    scratch.logits[s * heads + h] /= total;
                }
            }
        }
        // `Σ_s w_s p_k,s` per head, then through `W_v`.
        let weighted_pose = &mut scratch.pair[..heads * p];
        weighted_pose.fill(0.0);
        for s in 0..k {
            let Some(j) = self.neighbor(s) else { continue };
            let (_, pk) = self.poses(s);
            let (_, value) = self.inputs.table.row(j);
            for h in 0..heads {
                let w = scratch.logits[s * heads + h];
                axpy(&mut row[h * head..][..head], w, &value[h * head..][..head]);
                axpy(&mut weighted_pose[h * p..][..p], w, pk);
            }
        }
        for h in 0..heads {
            for b in 0..p {
                let z = weighted_pose[h * p + b];
                axpy(
                    &mut row[h * head..][..head],
                    z,
                    &self.weights.value[b * d + h * head..][..head],
                );
            }
        }
    }
}
