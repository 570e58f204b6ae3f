//! Uploaded maps, pre-encoded into their tokens, in a memory-bounded least-recently-used cache:
//! a simulator sends its map once and then only its agents every tick.

use std::{collections::HashMap, sync::Arc};

use amp_scene::tokens::EncodedMap;

/// The cache.
#[derive(Debug)]
pub struct MapStore {
    maps: HashMap<String, (Arc<EncodedMap>, usize, u64)>,
    bytes: usize,
    capacity: usize,
    clock: u64,
}

impl MapStore {
    /// An empty cache of `capacity` bytes.
    pub fn new(capacity: usize) -> Self {
        Self {
            maps: HashMap::new(),
            bytes: 0,
            capacity,
            clock: 0,
        }
    }

    /// Stores `map` under `id` (replacing any), evicting the least recently used maps until
    /// it fits. Returns false if the map alone exceeds the capacity (nothing is stored).
    pub fn insert(&mut self, id: String, map: EncodedMap) -> bool {
        let size = map.heap_bytes() + id.len();
        if size > self.capacity {
            return false;
        }
        self.remove(&id);
        while self.bytes + size > self.capacity {
            let Some(oldest) = self
                .maps
                .iter()
                .min_by_key(|(_, v)| v.2)
                .map(|(k, _)| k.clone())
            else {
                break;
            };
            self.remove(&oldest);
        }
        self.clock += 1;
        self.bytes += size;
        self.maps.insert(id, (Arc::new(map), size, self.clock));
        true
    }

    /// The map stored under `id`, marked as just used.
    pub fn get(&mut self, id: &str) -> Option<Arc<EncodedMap>> {
        self.clock += 1;
        let clock = self.clock;
        self.maps.get_mut(id).map(|entry| {
            entry.2 = clock;
            entry.0.clone()
        })
    }

    /// Removes `id`; whether it was there.
    pub fn remove(&mut self, id: &str) -> bool {
        match self.maps.remove(id) {
            Some((_, size, _)) => {
                self.bytes -= size;
                true
            }
            None => false,
        }
    }

    /// Bytes held.
    pub fn bytes(&self) -> usize {
        self.bytes
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use amp_scene::{Map, Polyline, PolylineType, config::AmpConfig};

    fn map(points: usize) -> EncodedMap {
        let polyline = Polyline {
            id: 1,
            kind: PolylineType::LaneSurfaceStreet,
            points: (0..points).map(|i| [i as f64, 0.0]).collect(),
        };
        EncodedMap::new(
            &Map {
                polylines: vec![polyline],
            },
            &AmpConfig::tiny(),
        )
    }

    #[test]
    fn the_least_recently_used_map_goes_first() {
        let size = map(40).heap_bytes() + 1;
        let mut store = MapStore::new(2 * size + 1);
        assert!(store.insert("a".into(), map(40)));
        assert!(store.insert("b".into(), map(40)));
        assert!(store.get("a").is_some());
        assert!(store.insert("c".into(), map(40)));
        assert!(store.get("b").is_none(), "b was least recently used");
        assert!(store.get("a").is_some() && store.get("c").is_some());
        assert!(store.bytes() <= 2 * size + 1);
        assert!(
            !store.insert("huge".into(), map(4000)),
            "larger than the whole cache"
        );
        assert!(store.remove("a") && !store.remove("a"));
    }
}
