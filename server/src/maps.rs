//! Uploaded maps, pre-encoded into their tokens, in memory-bounded least-recently-used caches,
//! one per tenant: a simulator sends its map once and then only its agents every tick, and no
//! tenant can read, replace, delete or evict another's maps. And the maps sent inline to open
//! sessions, one copy of each however many sessions hold it.

use std::{
    collections::HashMap,
    sync::{Arc, Weak},
};

use amp_scene::tokens::EncodedMap;

use crate::auth::Tenant;

/// Every tenant's maps, each tenant within the same capacity.
#[derive(Debug)]
pub(crate) struct MapStore {
    tenants: HashMap<Tenant, Lru>,
    capacity: usize,
}

impl MapStore {
    /// No maps yet; each tenant may hold `capacity` bytes.
    pub(crate) fn new(capacity: usize) -> Self {
        Self {
            tenants: HashMap::new(),
            capacity,
        }
    }

    /// Stores `tenant`'s `map` under `id` (replacing any), evicting that tenant's least
    /// recently used maps until it fits. Returns false if the map alone exceeds the capacity.
    pub(crate) fn insert(&mut self, tenant: &Tenant, id: String, map: EncodedMap) -> bool {
        let capacity = self.capacity;
        self.tenants
            .entry(tenant.clone())
            .or_insert_with(|| Lru::new(capacity))
            .insert(id, map)
    }

    /// `tenant`'s map `id`, marked as just used.
    pub(crate) fn get(&mut self, tenant: &Tenant, id: &str) -> Option<Arc<EncodedMap>> {
        self.tenants.get_mut(tenant)?.get(id)
    }

    /// Removes `tenant`'s map `id`; whether it was there.
    pub(crate) fn remove(&mut self, tenant: &Tenant, id: &str) -> bool {
        self.tenants
            .get_mut(tenant)
            .is_some_and(|maps| maps.remove(id))
    }

    /// Bytes `tenant` holds.
    #[cfg(test)]
    pub(crate) fn bytes(&self, tenant: &Tenant) -> usize {
        self.tenants.get(tenant).map_or(0, |maps| maps.bytes)
    }
}

/// The maps that open sessions were sent inline, one copy per tenant and content. Simulators
/// open many sessions of one scene (a seed or a variant each), and each would otherwise hold
/// its own encoding of the same map: about half of what a session of a real WOMD scene holds
/// (an open session of real45's scene 0 fell from 4.9 to 2.5 MiB of RSS when they shared it).
/// Holds only weak references, so a map lives exactly as long as a session holds it.
#[derive(Debug, Default)]
pub(crate) struct SharedMaps {
    maps: HashMap<(Tenant, u64), Vec<Weak<EncodedMap>>>,
}

impl SharedMaps {
    /// The copy of `map` (whose [`EncodedMap::fingerprint`] is `fingerprint`, hashed by the
    /// caller before it takes the lock) already held for `tenant`, or else `map` itself, from
    /// now on shared.
    pub(crate) fn share(
        &mut self,
        tenant: &Tenant,
        map: EncodedMap,
        fingerprint: u64,
    ) -> Arc<EncodedMap> {
        self.maps.retain(|_, held| {
            held.retain(|m| m.strong_count() > 0);
            !held.is_empty()
        });
        let held = self.maps.entry((tenant.clone(), fingerprint)).or_default();
        if let Some(found) = held.iter().filter_map(Weak::upgrade).find(|m| **m == map) {
            return found;
        }
        let map = Arc::new(map);
        held.push(Arc::downgrade(&map));
        map
    }

    /// Distinct maps held.
    #[cfg(test)]
    fn len(&self) -> usize {
        self.maps.values().map(Vec::len).sum()
    }
}

/// One tenant's cache.
#[derive(Debug)]
struct Lru {
    maps: HashMap<String, (Arc<EncodedMap>, usize, u64)>,
    bytes: usize,
    capacity: usize,
    clock: u64,
}

impl Lru {
    /// An empty cache of `capacity` bytes.
    fn new(capacity: usize) -> Self {
        Self {
            maps: HashMap::new(),
            bytes: 0,
            capacity,
            clock: 0,
        }
    }

    fn insert(&mut self, id: String, map: EncodedMap) -> bool {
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

    fn get(&mut self, id: &str) -> Option<Arc<EncodedMap>> {
        self.clock += 1;
        let clock = self.clock;
        self.maps.get_mut(id).map(|entry| {
            entry.2 = clock;
            entry.0.clone()
        })
    }

    fn remove(&mut self, id: &str) -> bool {
        match self.maps.remove(id) {
            Some((_, size, _)) => {
                self.bytes -= size;
                true
            }
            None => false,
        }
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
        let t = Tenant::anonymous();
        assert!(store.insert(&t, "a".into(), map(40)));
        assert!(store.insert(&t, "b".into(), map(40)));
        assert!(store.get(&t, "a").is_some());
        assert!(store.insert(&t, "c".into(), map(40)));
        assert!(store.get(&t, "b").is_none(), "b was least recently used");
        assert!(store.get(&t, "a").is_some() && store.get(&t, "c").is_some());
        assert!(store.bytes(&t) <= 2 * size + 1);
        assert!(
            !store.insert(&t, "huge".into(), map(4000)),
            "larger than the whole cache"
        );
        assert!(store.remove(&t, "a") && !store.remove(&t, "a"));
    }

    #[test]
    fn equal_maps_of_one_tenant_share_one_copy_while_held() {
        let share = |shared: &mut SharedMaps, tenant: &Tenant, points: usize| {
            let map = map(points);
            let fingerprint = map.fingerprint();
            shared.share(tenant, map, fingerprint)
        };
        let mut shared = SharedMaps::default();
        let (a, b) = (Tenant::named("a"), Tenant::named("b"));
        let first = share(&mut shared, &a, 40);
        let second = share(&mut shared, &a, 40);
        assert!(Arc::ptr_eq(&first, &second), "an equal map was copied");
        let other = share(&mut shared, &a, 41);
        assert!(!Arc::ptr_eq(&first, &other), "a different map was shared");
        let theirs = share(&mut shared, &b, 40);
        assert!(
            !Arc::ptr_eq(&first, &theirs),
            "another tenant's copy was shared"
        );
        assert_eq!(shared.len(), 3);
        drop((first, second, other));
        let again = share(&mut shared, &b, 20);
        assert_eq!(shared.len(), 2, "maps no session holds were kept");
        assert!(Arc::ptr_eq(&theirs, &share(&mut shared, &b, 40)) && again.tokens() > 0);
    }

    #[test]
    fn tenants_see_replace_delete_and_evict_only_their_own() {
        let size = map(40).heap_bytes() + 1;
        let mut store = MapStore::new(2 * size + 1);
        let (a, b) = (Tenant::named("a"), Tenant::named("b"));
        assert!(store.insert(&a, "m".into(), map(40)));
        assert!(store.get(&b, "m").is_none(), "b reads a's map");
        assert!(!store.remove(&b, "m"), "b deletes a's map");
        assert!(store.insert(&b, "m".into(), map(20)));
        for i in 0..5 {
            assert!(store.insert(&b, format!("b{i}"), map(40)));
        }
        let kept = store
            .get(&a, "m")
            .expect("b's uploads evicted or replaced a's map");
        assert_eq!(kept.heap_bytes(), map(40).heap_bytes());
        assert!(
            store.get(&b, "m").is_none(),
            "b's own oldest map was evicted"
        );
    }
}
