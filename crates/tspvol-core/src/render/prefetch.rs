//! Read-ahead: a background thread that reads the bricks the next frames will need into the
//! renderer's cache (Cox and Ellsworth's demand paging, with read-ahead).

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use super::image_cache::{lock, read_brick, CacheKey, SharedCache};
use super::transfer::Classifier;
use crate::brick::{BrickSource, LeafBox};
use crate::tsp::{Kind, Tree, ViewOrder};

/// What the prefetcher should read: the bricks that DATA items at `steps` will need.
pub(super) struct PrefetchJob {
    pub steps: Vec<usize>,
    pub spatial_tol: f64,
    pub temporal_tol: f64,
    pub order: ViewOrder,
    pub classifier: Arc<Classifier>,
}

/// A background thread that reads bricks into the shared cache ahead of the frames that will
/// need them (Cox and Ellsworth's demand paging, with read-ahead). Only the newest job is
/// worked on; the cache's budget bounds what it keeps, as for everything else.
pub(super) struct Prefetcher {
    jobs: Option<std::sync::mpsc::Sender<PrefetchJob>>,
    thread: Option<std::thread::JoinHandle<()>>,
    loaded: Arc<AtomicU64>,
}

impl Prefetcher {
    pub(super) fn start(tree: Arc<Tree>, source: Arc<dyn BrickSource>, cache: SharedCache) -> Prefetcher {
        let (tx, rx) = std::sync::mpsc::channel::<PrefetchJob>();
        let loaded = Arc::new(AtomicU64::new(0));
        let counter = loaded.clone();
        let thread = std::thread::Builder::new()
            .name("tspvol-prefetch".into())
            .spawn(move || {
                while let Ok(mut job) = rx.recv() {
                    // Skip to the newest request: older ones are for steps already shown.
                    while let Ok(newer) = rx.try_recv() {
                        job = newer;
                    }
                    // A job reads whole steps, within half the budget: beyond it, what it
                    // reads would evict the bricks and images of the frame on screen (or its
                    // own first reads) before the next frame asks for them, and every brick
                    // would be read twice.
                    let allowance = lock(&cache).budget() / 2;
                    let mut taken = 0;
                    for &t in &job.steps {
                        let Ok(items) = tree.select(t, job.spatial_tol, job.temporal_tol, job.order) else {
                            continue;
                        };
                        let wanted: Vec<(usize, u32)> = items
                            .iter()
                            .filter(|i| i.kind == Kind::Data)
                            .map(|i| (tree.octree.nodes[i.node as usize].leaf as usize, i.a))
                            .filter(|&(leaf, a)| {
                                let [lo, hi] = tree.padded_range(leaf, a as usize);
                                !job.classifier.transparent_samples(lo, hi)
                                    && !lock(&cache).contains(&CacheKey::Brick { leaf: leaf as u32, step: a })
                            })
                            .collect();
                        let bytes: usize = wanted.iter().map(|&(leaf, _)| brick_bytes(&tree, leaf)).sum();
                        taken += bytes;
                        if taken > allowance {
                            break;
                        }
                        for (leaf, a) in wanted {
                            // A brick that fails to read is left for the frame that needs it,
                            // which reports the error.
                            if let Ok((brick, _)) = read_brick(source.as_ref(), leaf, a as usize) {
                                lock(&cache).insert(CacheKey::Brick { leaf: leaf as u32, step: a }, brick);
                                counter.fetch_add(1, Ordering::Relaxed);
                            }
                        }
                    }
                }
            })
            .expect("a thread can be started");
        Prefetcher { jobs: Some(tx), thread: Some(thread), loaded }
    }

    /// Queues a job; the thread skips to the newest one it has.
    pub(super) fn request(&self, job: PrefetchJob) {
        if let Some(jobs) = &self.jobs {
            let _ = jobs.send(job);
        }
    }

    /// Bricks read so far.
    pub(super) fn loaded(&self) -> u64 {
        self.loaded.load(Ordering::Relaxed)
    }
}

/// The bytes a leaf's brick takes in the cache, near enough: its padded voxels.
fn brick_bytes(tree: &Tree, leaf: usize) -> usize {
    let node = &tree.octree.nodes[tree.octree.leaves[leaf] as usize];
    let (_, dims) = LeafBox { lo: node.lo, hi: node.hi }.padded();
    dims.iter().product::<usize>() * std::mem::size_of::<f32>()
}

impl Drop for Prefetcher {
    fn drop(&mut self) {
        self.jobs.take(); // closes the channel; the thread ends after its current brick
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
