//! Read-ahead: a background thread that reads the bricks the next frames will need into the
//! renderer's cache (Cox and Ellsworth's demand paging, with read-ahead).

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use super::image_cache::{lock, read_brick, CacheKey, SharedCache};
use super::transfer::Classifier;
use crate::brick::BrickSource;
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
                    for &t in &job.steps {
                        let Ok(items) = tree.select(t, job.spatial_tol, job.temporal_tol, job.order) else {
                            continue;
                        };
                        for item in items.iter().filter(|i| i.kind == Kind::Data) {
                            let leaf = tree.octree.nodes[item.node as usize].leaf as usize;
                            let [lo, hi] = tree.padded_range(leaf, item.a as usize);
                            if job.classifier.transparent_samples(lo, hi) {
                                continue;
                            }
                            let key = CacheKey::Brick { leaf: leaf as u32, step: item.a };
                            if lock(&cache).contains(&key) {
                                continue;
                            }
                            // A brick that fails to read is left for the frame that needs it,
                            // which reports the error.
                            if let Ok((brick, _)) = read_brick(source.as_ref(), leaf, item.a as usize) {
                                lock(&cache).insert(key, brick);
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

impl Drop for Prefetcher {
    fn drop(&mut self) {
        self.jobs.take(); // closes the channel; the thread ends after its current brick
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
