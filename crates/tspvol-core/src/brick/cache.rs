//! A least-recently-used cache with a byte budget. The renderer keeps bricks and partial images
//! in one of these, so that one number bounds what a session holds.

use std::collections::HashMap;
use std::hash::Hash;
use std::sync::Arc;

/// Something whose memory the cache accounts for.
pub trait Weigh {
    fn bytes(&self) -> usize;
}

struct Entry<V> {
    value: Arc<V>,
    bytes: usize,
    tick: u64,
}

/// LRU by access tick; eviction scans for the oldest tick, which is cheap at the sizes held
/// here (hundreds to a few thousand entries) and is only paid on insertion over budget.
pub struct ByteLru<K, V> {
    entries: HashMap<K, Entry<V>>,
    budget: usize,
    used: usize,
    tick: u64,
    pub hits: u64,
    pub misses: u64,
    pub evictions: u64,
}

impl<K: Hash + Eq + Clone, V: Weigh> ByteLru<K, V> {
    pub fn new(budget: usize) -> Self {
        ByteLru { entries: HashMap::new(), budget, used: 0, tick: 0, hits: 0, misses: 0, evictions: 0 }
    }

    pub fn budget(&self) -> usize {
        self.budget
    }

    pub fn used(&self) -> usize {
        self.used
    }

    pub fn len(&self) -> usize {
        self.entries.len()
    }

    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    pub fn get(&mut self, key: &K) -> Option<Arc<V>> {
        self.tick += 1;
        match self.entries.get_mut(key) {
            Some(e) => {
                e.tick = self.tick;
                self.hits += 1;
                Some(e.value.clone())
            }
            None => {
                self.misses += 1;
                None
            }
        }
    }

    pub fn contains(&self, key: &K) -> bool {
        self.entries.contains_key(key)
    }

    /// Inserts `value`, evicting the least recently used entries until it fits. A value larger
    /// than the whole budget is not kept (the caller still has its `Arc`).
    pub fn insert(&mut self, key: K, value: Arc<V>) {
        let bytes = value.bytes();
        if let Some(old) = self.entries.remove(&key) {
            self.used -= old.bytes;
        }
        if bytes > self.budget {
            return;
        }
        while self.used + bytes > self.budget {
            self.evict_oldest();
        }
        self.tick += 1;
        self.used += bytes;
        self.entries.insert(key, Entry { value, bytes, tick: self.tick });
        debug_assert!(self.used <= self.budget);
    }

    fn evict_oldest(&mut self) {
        let oldest = self.entries.iter().min_by_key(|(_, e)| e.tick).map(|(k, _)| k.clone());
        if let Some(k) = oldest {
            let e = self.entries.remove(&k).expect("key just found");
            self.used -= e.bytes;
            self.evictions += 1;
        }
    }

    /// Drops every entry for which `keep` is false.
    pub fn retain(&mut self, mut keep: impl FnMut(&K) -> bool) {
        let mut freed = 0;
        self.entries.retain(|k, e| {
            let k_ = keep(k);
            if !k_ {
                freed += e.bytes;
            }
            k_
        });
        self.used -= freed;
    }

    pub fn clear(&mut self) {
        self.entries.clear();
        self.used = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Blob(usize);
    impl Weigh for Blob {
        fn bytes(&self) -> usize {
            self.0
        }
    }

    #[test]
    fn evicts_least_recently_used_within_budget() {
        let mut c = ByteLru::new(100);
        c.insert(1, Arc::new(Blob(40)));
        c.insert(2, Arc::new(Blob(40)));
        assert!(c.get(&1).is_some()); // 2 is now the oldest
        c.insert(3, Arc::new(Blob(40)));
        assert!(c.contains(&1) && !c.contains(&2) && c.contains(&3));
        assert_eq!(c.used(), 80);
        c.insert(4, Arc::new(Blob(200))); // larger than the budget: not kept
        assert!(!c.contains(&4));
        assert!(c.used() <= c.budget());
        c.retain(|k| *k != 1);
        assert_eq!(c.used(), 40);
    }
}
