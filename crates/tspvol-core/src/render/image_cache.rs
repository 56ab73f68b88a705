//! The renderer's one cache and what it holds: bricks under (leaf, step), partial images under
//! (settings hash, node, representation, span), whole frames under (settings hash, the keys of
//! their items), all weighed by the same byte budget. An image is
//! reused only under the settings it was made with: their hash is part of its key.

use std::collections::hash_map::DefaultHasher;
use std::hash::{Hash, Hasher};
use std::sync::{Arc, Mutex};

use super::camera::Projection;
use super::composite::PartialImage;
use super::renderer::RenderSettings;
use crate::brick::cache::{ByteLru, Weigh};
use crate::brick::macrocell::Macrocells;
use crate::brick::{Brick, BrickSource};
use crate::error::Result;
use crate::tsp::Kind;

impl RenderSettings {
    /// A hash of every field, so that cached images are only reused under equal settings.
    pub(super) fn key(&self) -> u64 {
        let mut h = DefaultHasher::new();
        (self.width, self.height).hash(&mut h);
        let c = &self.camera;
        for v in c.position.iter().chain(&c.look_at).chain(&c.up) {
            v.to_bits().hash(&mut h);
        }
        match c.projection {
            Projection::Orthographic { height } => (0u8, height.map(f64::to_bits)).hash(&mut h),
            Projection::Perspective { fov } => (1u8, fov.to_bits()).hash(&mut h),
        }
        let t = &self.transfer;
        for c in t.colors.iter().flatten() {
            c.to_bits().hash(&mut h);
        }
        t.range.map(|r| r.map(f64::to_bits)).hash(&mut h);
        t.scale.hash(&mut h);
        t.unit.map(f64::to_bits).hash(&mut h);
        self.mode.hash(&mut h);
        for p in t.opacity.iter().flatten() {
            p.to_bits().hash(&mut h);
        }
        self.step.to_bits().hash(&mut h);
        self.shading.map(|s| [s.ambient, s.diffuse, s.specular, s.shininess].map(f32::to_bits)).hash(&mut h);
        self.termination.to_bits().hash(&mut h);
        h.finish()
    }
}

impl RenderSettings {
    /// A hash of the opacity points, all that decides which samples are transparent.
    pub(super) fn opacity_key(&self) -> u64 {
        let mut h = DefaultHasher::new();
        for p in self.transfer.opacity.iter().flatten() {
            p.to_bits().hash(&mut h);
        }
        h.finish()
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub(super) enum CacheKey {
    Brick {
        leaf: u32,
        step: u32,
    },
    /// (node, DATA, a) stores b = a: a DATA image depends on step a only.
    Image {
        settings: u64,
        node: u32,
        kind: Kind,
        a: u32,
        b: u32,
    },
    /// A whole frame (straight alpha) of the items whose keys `items` hashes.
    Frame {
        settings: u64,
        items: u64,
    },
}

pub(super) enum Cached {
    Brick(CachedBrick),
    Image(PartialImage),
    Frame(Vec<f32>),
}

/// A brick in the cache, with its macrocells (computed once, when it is read) and the
/// macrocell distances of the last opacity function it was drawn with.
pub(super) struct CachedBrick {
    pub brick: Brick,
    pub cells: Macrocells,
    distances: Mutex<Option<(u64, Arc<[u8]>)>>,
}

impl CachedBrick {
    /// `Macrocells::distances` for the opacity function whose hash is `opacity` (see
    /// `RenderSettings::opacity_key`), remembered until another one asks.
    pub fn distances(&self, opacity: u64, visible: impl Fn([f32; 2]) -> bool) -> Arc<[u8]> {
        let mut memo = self.distances.lock().unwrap_or_else(|e| e.into_inner());
        match memo.as_ref() {
            Some((key, d)) if *key == opacity => d.clone(),
            _ => {
                let d: Arc<[u8]> = self.cells.distances(visible).into();
                *memo = Some((opacity, d.clone()));
                d
            }
        }
    }
}

impl Weigh for Cached {
    fn bytes(&self) -> usize {
        match self {
            // The distances take a byte a macrocell.
            Cached::Brick(b) => b.brick.bytes() + b.cells.bytes() + b.cells.len(),
            Cached::Image(i) => i.bytes(),
            Cached::Frame(f) => f.len() * std::mem::size_of::<f32>(),
        }
    }
}

/// Reads the brick of `leaf` at `step` from `source` as a cache entry; also the bytes read.
pub(super) fn read_brick(source: &dyn BrickSource, leaf: usize, step: usize) -> Result<(Arc<Cached>, usize)> {
    let (brick, bytes) = source.brick(leaf, step)?;
    let cells = Macrocells::new(&brick);
    Ok((Arc::new(Cached::Brick(CachedBrick { brick, cells, distances: Mutex::new(None) })), bytes))
}

pub(super) type SharedCache = Arc<Mutex<ByteLru<CacheKey, Cached>>>;

pub(super) fn lock(cache: &Mutex<ByteLru<CacheKey, Cached>>) -> std::sync::MutexGuard<'_, ByteLru<CacheKey, Cached>> {
    // A panic while holding the lock leaves a consistent cache (every operation completes its
    // accounting before returning), so a poisoned lock is safe to reuse.
    cache.lock().unwrap_or_else(|e| e.into_inner())
}
