//! Map tokens encoded once, kept across requests.
//!
//! A map token's PointNet encoding depends only on its own points, which are seen from the
//! token's first point (translation- and rotation-free) and cut from whole polylines: a
//! simulator that sends the same roads tick after tick, or tenants sharing an uploaded map,
//! send the same tokens again and again. In evaluation mode (BatchNorm's running statistics,
//! no dropout) the encoding is a function of the token alone, so a cached encoding is exactly
//! the one the PointNet would compute. The key is the token's points and their count, compared
//! in full (a hash collision is a miss, never a wrong token). Training never uses the cache:
//! there the PointNet's weights and statistics change every step.

use std::{
    collections::HashMap,
    sync::{Mutex, PoisonError},
};

use burn::prelude::*;

use crate::int_tensor;

/// Least-recently-used map token encodings, up to a fixed number of tokens. The engine's
/// prefill groups run on several threads at once: a lock around lookups and inserts, never
/// around the PointNet.
pub struct MapTokenCache {
    capacity: usize,
    inner: Mutex<Inner>,
}

/// What a cache has done since it was made.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct MapCacheStats {
    /// Tokens found.
    pub hits: u64,
    /// Tokens not found, so encoded.
    pub misses: u64,
    /// Tokens held now.
    pub tokens: usize,
}

/// Its size and counts, not its thousands of entries.
impl std::fmt::Debug for MapTokenCache {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MapTokenCache")
            .field("capacity", &self.capacity)
            .field("stats", &self.stats())
            .finish()
    }
}

#[derive(Default)]
struct Inner {
    entries: HashMap<u64, Entry>,
    clock: u64,
    hits: u64,
    misses: u64,
}

struct Entry {
    points: usize,
    features: Box<[u32]>,
    encoding: Box<[f32]>,
    used: u64,
}

/// One map token as the PointNet reads it: its `points x features` grid (zero-padded) and how
/// many of its points are real.
#[derive(Clone, Copy, Debug)]
pub(crate) struct MapTokenKey<'a> {
    pub features: &'a [f32],
    pub points: usize,
}

impl MapTokenKey<'_> {
    fn hash(&self) -> u64 {
        // Multiply-rotate over the bits (FxHash's mix): collisions only cost a miss.
        let mix = |h: u64, word: u64| (h.rotate_left(5) ^ word).wrapping_mul(0x517c_c1b7_2722_0a95);
        self.features
            .iter()
            .fold(mix(0, self.points as u64), |h, f| {
                mix(h, u64::from(f.to_bits()))
            })
    }

    fn matches(&self, entry: &Entry) -> bool {
        entry.points == self.points
            && entry.features.len() == self.features.len()
            && entry
                .features
                .iter()
                .zip(self.features)
                .all(|(&a, b)| a == b.to_bits())
    }
}

impl MapTokenCache {
    /// A cache of at most `capacity` tokens (about 2.5 KiB each with `small`: the 20 x 24
    /// point grid it is keyed by and the 128-wide encoding).
    pub fn new(capacity: usize) -> Self {
        Self {
            capacity,
            inner: Mutex::default(),
        }
    }

    /// Hits, misses and size so far.
    pub fn stats(&self) -> MapCacheStats {
        let inner = self.lock();
        MapCacheStats {
            hits: inner.hits,
            misses: inner.misses,
            tokens: inner.entries.len(),
        }
    }

    /// The `[tokens, width]` encodings of `tokens`: cached ones copied, the others computed
    /// by `encode` (given the positions of the missing tokens in `tokens`, it returns their
    /// `[missing, width]` encodings in that order) and kept.
    pub(crate) fn encode(
        &self,
        tokens: &[MapTokenKey<'_>],
        width: usize,
        device: &Device,
        encode: impl FnOnce(&[usize]) -> Tensor<2>,
    ) -> Tensor<2> {
        let hashes: Vec<u64> = tokens.iter().map(MapTokenKey::hash).collect();
        let (found, cached) = self.lookup(tokens, &hashes, width);
        let missing: Vec<usize> = (0..tokens.len()).filter(|&t| !found[t]).collect();
        let hits = tokens.len() - missing.len();
        let mut parts = Vec::with_capacity(2);
        if hits > 0 {
            parts.push(Tensor::<2>::from_data(
                TensorData::new(cached, [hits, width]),
                device,
            ));
        }
        if !missing.is_empty() {
            let computed = encode(&missing);
            // A device that cannot read back only loses the caching, not the answer.
            if let Ok(values) = computed.clone().try_into_vec_as::<f32>() {
                self.insert(tokens, &hashes, &missing, &values, width);
            }
            parts.push(computed);
        }
        if parts.len() < 2 {
            return parts
                .pop()
                .unwrap_or_else(|| Tensor::zeros([0, width], device));
        }
        // Rows of `parts` are the hits in order, then the misses in order.
        let (mut hit, mut miss) = (0, hits);
        let order: Vec<usize> = found
            .iter()
            .map(|&f| {
                let row = if f { &mut hit } else { &mut miss };
                *row += 1;
                *row - 1
            })
            .collect();
        Tensor::cat(parts, 0).select(0, int_tensor(&order, device))
    }

    /// Which of `tokens` are held, and the encodings of those that are, in order (copied
    /// under the lock: a row is `width` floats).
    fn lookup(
        &self,
        tokens: &[MapTokenKey<'_>],
        hashes: &[u64],
        width: usize,
    ) -> (Vec<bool>, Vec<f32>) {
        let mut inner = self.lock();
        inner.clock += 1;
        let clock = inner.clock;
        let mut cached = Vec::with_capacity(tokens.len() * width);
        let found: Vec<bool> = tokens
            .iter()
            .zip(hashes)
            .map(|(token, hash)| {
                let entry = inner.entries.get_mut(hash).filter(|e| token.matches(e));
                entry
                    .map(|entry| {
                        entry.used = clock;
                        cached.extend_from_slice(&entry.encoding);
                    })
                    .is_some()
            })
            .collect();
        let hits = found.iter().filter(|&&f| f).count() as u64;
        inner.hits += hits;
        inner.misses += tokens.len() as u64 - hits;
        (found, cached)
    }

    fn insert(
        &self,
        tokens: &[MapTokenKey<'_>],
        hashes: &[u64],
        missing: &[usize],
        values: &[f32],
        width: usize,
    ) {
        if self.capacity == 0 {
            return;
        }
        let mut inner = self.lock();
        let clock = inner.clock;
        for (&t, encoding) in missing.iter().zip(values.chunks_exact(width)) {
            let token = &tokens[t];
            inner.entries.insert(
                hashes[t],
                Entry {
                    points: token.points,
                    features: token.features.iter().map(|f| f.to_bits()).collect(),
                    encoding: encoding.into(),
                    used: clock,
                },
            );
        }
        if inner.entries.len() > self.capacity {
            inner.evict(self.capacity);
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Inner> {
        // The state is counters and finished entries: a panic elsewhere leaves it whole.
        self.inner.lock().unwrap_or_else(PoisonError::into_inner)
    }
}

impl Inner {
    /// Drops the least recently used entries down to three quarters of `capacity`, so that
    /// the sort is paid once per quarter of the cache, not once per insert.
    fn evict(&mut self, capacity: usize) {
        let keep = capacity - capacity / 4;
        let mut ages: Vec<(u64, u64)> = self.entries.iter().map(|(&k, e)| (e.used, k)).collect();
        let cut = ages.len().saturating_sub(keep);
        if cut == 0 {
            return;
        }
        ages.select_nth_unstable(cut - 1);
        for (_, key) in &ages[..cut] {
            self.entries.remove(key);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn token(seed: f32) -> Vec<f32> {
        (0..6).map(|i| seed + i as f32).collect()
    }

    /// Encodes `tokens` (of `points` real points each) through `cache` with an "encoder" that
    /// maps a token to its first feature doubled and negated; returns the encodings and which
    /// tokens the encoder was asked for.
    fn encode(cache: &MapTokenCache, tokens: &[Vec<f32>], points: usize) -> (Vec<f32>, Vec<usize>) {
        let device = Device::flex();
        let keys: Vec<MapTokenKey<'_>> = tokens
            .iter()
            .map(|features| MapTokenKey { features, points })
            .collect();
        let mut asked = Vec::new();
        let out = cache.encode(&keys, 2, &device, |missing| {
            asked.extend_from_slice(missing);
            let values: Vec<f32> = missing
                .iter()
                .flat_map(|&t| [2.0 * tokens[t][0], -tokens[t][0]])
                .collect();
            Tensor::from_data(TensorData::new(values, [missing.len(), 2]), &device)
        });
        let values = out.try_into_vec_as::<f32>().expect("flex reads back");
        (values, asked)
    }

    #[test]
    fn encodes_only_what_it_has_not_seen_and_keeps_the_order() {
        let cache = MapTokenCache::new(16);
        let (out, asked) = encode(&cache, &[token(1.0), token(2.0)], 3);
        assert_eq!(out, [2.0, -1.0, 4.0, -2.0]);
        assert_eq!(asked, [0, 1]);
        let (out, asked) = encode(&cache, &[token(3.0), token(2.0), token(1.0)], 3);
        assert_eq!(out, [6.0, -3.0, 4.0, -2.0, 2.0, -1.0]);
        assert_eq!(asked, [0], "only the new token is encoded");
        let stats = cache.stats();
        assert_eq!((stats.hits, stats.misses, stats.tokens), (2, 3, 3));
    }

    #[test]
    fn a_token_differing_in_one_bit_or_its_point_count_is_not_a_hit() {
        let cache = MapTokenCache::new(16);
        encode(&cache, &[token(1.0)], 3);
        let mut nudged = token(1.0);
        nudged[5] = f32::from_bits(nudged[5].to_bits() + 1);
        for other in [nudged, vec![-0.0; 6], vec![0.0; 6]] {
            assert_eq!(encode(&cache, &[other], 3).1, [0], "+0 is not -0 either");
        }
        assert_eq!(encode(&cache, &[token(1.0)], 2).1, [0]);
        assert!(encode(&cache, &[token(1.0)], 3).1.is_empty());
    }

    #[test]
    fn holds_at_most_its_capacity_and_evicts_the_least_recently_used() {
        let cache = MapTokenCache::new(8);
        encode(&cache, &[token(100.0)], 3);
        for round in 0..10 {
            let tokens: Vec<Vec<f32>> = (0..3).map(|i| token((round * 3 + i) as f32)).collect();
            encode(&cache, &tokens, 3);
            assert!(cache.stats().tokens <= 8);
        }
        let recent = [token(27.0), token(28.0), token(29.0)];
        assert!(
            encode(&cache, &recent, 3).1.is_empty(),
            "the last lookup's tokens are kept"
        );
        assert_eq!(
            encode(&cache, &[token(100.0)], 3).1,
            [0],
            "the oldest was evicted"
        );
    }

    #[test]
    fn a_cache_of_no_tokens_encodes_everything_every_time() {
        let cache = MapTokenCache::new(0);
        for _ in 0..2 {
            assert_eq!(encode(&cache, &[token(1.0)], 3).1, [0]);
        }
        assert_eq!(cache.stats().tokens, 0);
    }
}
