//! Projected key tables on the host: the inference engine's cache arenas and the views that
//! a forward reads them through in place.

use std::ops::Range;

use burn::prelude::*;

use super::{KeyValues, host};

/// Rows of a projected key table: keys and values, `width` floats a row.
#[derive(Clone, Copy, Debug)]
pub(crate) struct HostRows<'a> {
    /// `[rows, width]`.
    pub key: &'a [f32],
    /// `[rows, width]`.
    pub value: &'a [f32],
}

/// A key table made of parts laid end to end (several scenes' caches, then a step's own new
/// rows), read where the parts lie: nothing is concatenated.
#[derive(Clone, Debug)]
pub(crate) struct HostTable<'a> {
    width: usize,
    parts: Vec<HostRows<'a>>,
    /// First row of each part, then the total.
    starts: Vec<usize>,
}

impl<'a> HostTable<'a> {
    /// An empty table of `width`-wide rows.
    pub(crate) fn new(width: usize) -> Self {
        Self {
            width,
            parts: Vec::new(),
            starts: vec![0],
        }
    }

    /// Appends a part.
    pub(crate) fn push(&mut self, rows: HostRows<'a>) {
        let total = self.rows() + rows.key.len() / self.width.max(1);
        self.parts.push(rows);
        self.starts.push(total);
    }

    /// Rows in all.
    pub(crate) fn rows(&self) -> usize {
        self.starts.last().copied().unwrap_or(0)
    }

    /// Key and value of row `row` (which must be below [`Self::rows`]).
    #[inline(always)]
    pub(crate) fn row(&self, row: usize) -> (&'a [f32], &'a [f32]) {
        let part = self.starts.partition_point(|&s| s <= row) - 1;
        let at = (row - self.starts[part]) * self.width;
        let rows = self.parts[part];
        (
            &rows.key[at..][..self.width],
            &rows.value[at..][..self.width],
        )
    }

    /// The whole table as tensors on `device` (for a forward that gradients flow through).
    pub(crate) fn to_tensors(&self, device: &Device) -> KeyValues {
        let gather = |of: fn(&HostRows<'a>) -> &'a [f32]| {
            let values: Vec<f32> = self
                .parts
                .iter()
                .flat_map(|p| of(p).iter().copied())
                .collect();
            Tensor::<2>::from_data(TensorData::new(values, [self.rows(), self.width]), device)
        };
        KeyValues {
            key: gather(|p| p.key),
            value: gather(|p| p.value),
        }
    }
}

/// Projected rows owned on the host, grown in place: one scene's cache of one layer, reserved
/// for the whole decode at admission and freed with the scene.
#[derive(Clone, Debug, Default)]
pub(crate) struct Arena {
    width: usize,
    key: Vec<f32>,
    value: Vec<f32>,
}

impl Arena {
    /// The rows of `table`, with room reserved for `more` rows.
    pub(crate) fn of(table: &KeyValues, more: usize) -> Self {
        let width = table.key.dims()[1];
        let mut arena = Self {
            width,
            key: host(table.key.clone()),
            value: host(table.value.clone()),
        };
        arena.key.reserve(more * width);
        arena.value.reserve(more * width);
        arena
    }

    /// `rows` rows of zeros.
    pub(crate) fn zeros(rows: usize, width: usize) -> Self {
        Self {
            width,
            key: vec![0.0; rows * width],
            value: vec![0.0; rows * width],
        }
    }

    /// Bytes it holds, reserved room included.
    pub(crate) fn bytes(&self) -> usize {
        (self.key.capacity() + self.value.capacity()) * std::mem::size_of::<f32>()
    }

    /// Rows held.
    pub(crate) fn rows(&self) -> usize {
        self.key.len() / self.width.max(1)
    }

    /// Appends `rows` of another arena of the same width.
    pub(crate) fn extend(&mut self, from: &Arena, rows: Range<usize>) {
        let w = from.width;
        let range = rows.start * w..rows.end * w;
        self.key.extend_from_slice(&from.key[range.clone()]);
        self.value.extend_from_slice(&from.value[range]);
    }

    /// A view of every row.
    pub(crate) fn view(&self) -> HostRows<'_> {
        HostRows {
            key: &self.key,
            value: &self.value,
        }
    }
}
