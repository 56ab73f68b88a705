//! The TSP renderer: traversal picks the items, each item is rendered into a partial image over
//! its screen footprint (or found in the cache), and the partial images are composited front to
//! back. Bricks and partial images share one byte-budgeted LRU cache.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use rayon::prelude::*;

use super::camera::{Camera, View};
use super::composite::{
    composite_frame, composite_into, joint_footprint, maximum, maximum_into, mip_image, straight_alpha, PartialImage,
    NO_SAMPLE,
};
use super::image_cache::{lock, read_brick, CacheKey, Cached, SharedCache};
use super::prefetch::{PrefetchJob, Prefetcher};
use super::quality::{colour_errors, footprints, seen, Quality, QualityState, Work};
use super::raycast::{ConstantRun, March, OwnedBox, Skip, Taken};
use super::reference::render_reference;
use super::settings::Mode;
use super::transfer::{Classifier, Shading, TransferFunction};
use crate::brick::cache::ByteLru;
use crate::brick::{Brick, BrickSource};
use crate::cancel::Cancel;
use crate::error::{Error, Result};
use crate::tsp::colour::check_summaries;
use crate::tsp::plan::{self, Cache, Footprint, StepErrors};
use crate::tsp::target::Target;
use crate::tsp::traverse::check_step;
use crate::tsp::{Item, Kind, Tree};

/// Every setting that changes pixels, validated together in `Renderer::new` and `set_settings`.
#[derive(Clone, Debug, PartialEq)]
pub struct RenderSettings {
    pub width: usize,
    pub height: usize,
    pub camera: Camera,
    pub transfer: TransferFunction,
    /// Sample step in voxel lengths (the smallest spacing): `step * l` in world units.
    pub step: f64,
    pub shading: Option<Shading>,
    /// Accumulated opacity at which a ray stops.
    pub termination: f64,
    pub mode: Mode,
}

pub const DEFAULT_MEMORY_BUDGET: usize = 512 << 20;
pub const DEFAULT_TERMINATION: f64 = 0.999999;

/// Statistics of one frame.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FrameStats {
    pub ms: f64,
    pub traverse_ms: f64,
    pub render_ms: f64,
    pub composite_ms: f64,
    pub items_mean: u64,
    pub items_data: u64,
    pub items_skipped: u64,
    pub images_reused: u64,
    pub images_rendered: u64,
    pub bricks_loaded: u64,
    pub bytes_read: u64,
    pub cache_hits: u64,
    /// Milliseconds spent waiting on brick reads, summed over the workers that waited.
    pub stall_ms: f64,
    /// Samples interpolated and classified.
    pub samples: u64,
    /// Samples jumped over in macrocells whose values the opacity maps to zero: with
    /// `samples`, every sample the reference renderer takes.
    pub samples_skipped: u64,
    pub cache_bytes: u64,
    /// The predicted PSNR (dB) of the frame against the exact one: +inf for an exact frame,
    /// NaN where it is not predicted (tolerances against the build's statistics) or cannot be
    /// (a tree without value summaries, MIP).
    pub predicted_psnr: f64,
    /// For a target, the time the plan expected the frame to take (ms); NaN otherwise.
    pub planned_ms: f64,
}

pub struct Frame {
    pub width: usize,
    pub height: usize,
    /// `height * width * 4` floats, RGBA, straight alpha.
    pub image: Vec<f32>,
    pub stats: FrameStats,
}

struct Prepared {
    view: View,
    classifier: Arc<Classifier>,
    key: u64,
    opacity_key: u64,
    dt: f32,
    termination: f32,
}

pub struct Renderer {
    tree: Arc<Tree>,
    source: Arc<dyn BrickSource>,
    settings: RenderSettings,
    prepared: Prepared,
    cache: SharedCache,
    pool: Option<rayon::ThreadPool>,
    prefetcher: Option<Prefetcher>,
    /// Whether rays jump over transparent macrocells (on; off only to test that it changes
    /// nothing).
    skipping: bool,
    /// Colour errors under the current settings and the costs measured so far.
    quality: QualityState,
    /// The selections of the last frames composited and not kept (`RecentFrames`).
    recent: Mutex<RecentFrames>,
}

/// The selections (hashes of their image keys) of the last `RECENT_FRAMES` frames that were
/// composited but not kept. A frame is kept in the cache the second time its selection is
/// composited: keeping every frame copied 1.4 MB a frame at 300 x 300 (0.4 to 1 ms, most of it
/// faulting in fresh pages), more than compositing costs, for frames that a step through time
/// at a tolerance seldom sees again; a selection that repeats (a plan kept over steps, a loop
/// of an animation, a viewer asking again) costs one composite more.
#[derive(Default)]
struct RecentFrames(std::collections::VecDeque<u64>);

/// Selections `RecentFrames` remembers.
const RECENT_FRAMES: usize = 64;

impl RecentFrames {
    /// Whether `selection` was composited before (then forgotten: its frame is about to be
    /// kept); if not, it is remembered.
    fn seen_again(&mut self, selection: u64) -> bool {
        if let Some(i) = self.0.iter().position(|&s| s == selection) {
            self.0.remove(i);
            return true;
        }
        if self.0.len() == RECENT_FRAMES {
            self.0.pop_front();
        }
        self.0.push_back(selection);
        false
    }
}

fn prepare(tree: &Tree, s: &RenderSettings) -> Result<Prepared> {
    s.validate()?;
    let view = View::new(&s.camera, &tree.grid, s.width, s.height)?;
    // The step is in voxel lengths, the opacity per `unit` world units (a voxel length unless
    // the transfer function says otherwise): an image of data in metres is the image of the
    // same data on a unit grid.
    let l = tree.grid.voxel_length();
    let dt = s.step * l;
    let classifier = s.transfer.classifier(tree.value_range, dt / s.transfer.unit.unwrap_or(l))?;
    Ok(Prepared {
        view,
        classifier: Arc::new(classifier),
        key: s.key(),
        opacity_key: s.opacity_key(),
        dt: dt as f32,
        termination: s.termination as f32,
    })
}

impl Renderer {
    /// `threads`: None uses the global rayon pool; Some(n) a pool of n threads (1 = serial).
    pub fn new(
        tree: Arc<Tree>,
        source: Arc<dyn BrickSource>,
        settings: RenderSettings,
        memory_budget: usize,
        threads: Option<usize>,
    ) -> Result<Renderer> {
        if source.grid().dims != tree.grid.dims
            || source.steps() != tree.steps
            || source.layout() != &tree.octree.layout()
        {
            return Err(Error::Shape("the brick source does not match the tree".into()));
        }
        let prepared = prepare(&tree, &settings)?;
        let pool = match threads {
            None => None,
            Some(0) => return Err(Error::parameter("renderer threads", "must be at least 1")),
            Some(n) => Some(
                rayon::ThreadPoolBuilder::new()
                    .num_threads(n)
                    .build()
                    .map_err(|e| Error::parameter("renderer threads", e.to_string()))?,
            ),
        };
        let cache = Arc::new(Mutex::new(ByteLru::new(memory_budget)));
        Ok(Renderer {
            tree,
            source,
            settings,
            prepared,
            cache,
            pool,
            prefetcher: None,
            skipping: true,
            quality: QualityState::default(),
            recent: Mutex::default(),
        })
    }

    pub fn tree(&self) -> &Arc<Tree> {
        &self.tree
    }

    /// The renderer's own thread pool (None: it renders in rayon's global pool).
    pub fn pool(&self) -> Option<&rayon::ThreadPool> {
        self.pool.as_ref()
    }

    /// Threads a frame is rendered with.
    pub fn threads(&self) -> usize {
        self.pool.as_ref().map_or_else(rayon::current_num_threads, |p| p.current_num_threads())
    }

    pub fn settings(&self) -> &RenderSettings {
        &self.settings
    }

    /// Replaces the settings. Partial images made under other settings can never be reused, so
    /// they are dropped; bricks stay.
    pub fn set_settings(&mut self, settings: RenderSettings) -> Result<()> {
        let prepared = prepare(&self.tree, &settings)?;
        let key = prepared.key;
        self.settings = settings;
        self.prepared = prepared;
        self.lock_cache().retain(|k| match k {
            CacheKey::Image { settings, .. } | CacheKey::Frame { settings, .. } => *settings == key,
            CacheKey::Brick { .. } => true,
        });
        Ok(())
    }

    /// (bytes used, budget, entries) of the cache.
    pub fn cache_usage(&self) -> (usize, usize, usize) {
        let c = self.lock_cache();
        (c.used(), c.budget(), c.len())
    }

    pub fn clear_cache(&self) {
        self.lock_cache().clear();
    }

    fn lock_cache(&self) -> std::sync::MutexGuard<'_, ByteLru<CacheKey, Cached>> {
        lock(&self.cache)
    }

    /// Turns the macrocell skip on or off (on by default). Frames are the same bit for bit
    /// either way; off, every sample is interpolated.
    pub fn set_skipping(&mut self, on: bool) {
        self.skipping = on;
    }

    /// Turns read-ahead on or off: after each frame at step t, a background thread reads the
    /// bricks that steps t + 1 and t - 1 will need at the same tolerances.
    pub fn set_prefetch(&mut self, on: bool) {
        match (on, self.prefetcher.is_some()) {
            (true, false) => {
                self.prefetcher = Some(Prefetcher::start(self.tree.clone(), self.source.clone(), self.cache.clone()))
            }
            (false, true) => self.prefetcher = None,
            _ => {}
        }
    }

    pub fn prefetch(&self) -> bool {
        self.prefetcher.is_some()
    }

    /// Bricks the read-ahead thread has read so far.
    pub fn bricks_prefetched(&self) -> u64 {
        self.prefetcher.as_ref().map_or(0, Prefetcher::loaded)
    }

    fn install<R: Send>(&self, f: impl FnOnce() -> R + Send) -> R {
        match &self.pool {
            Some(pool) => pool.install(f),
            None => f(),
        }
    }

    /// The frame at step `t` with the given tolerances (against the build's statistics).
    pub fn render(&self, t: i64, spatial_tol: f64, temporal_tol: f64) -> Result<Frame> {
        self.render_for(t, Quality::tolerances(spatial_tol, temporal_tol))
    }

    /// The frame at step `t` rendered for `quality` (`render::quality`).
    pub fn render_for(&self, t: i64, quality: Quality) -> Result<Frame> {
        self.render_cancellable(t, quality, &Cancel::new())
    }

    /// `render_for` that stops with `Error::Interrupted` once `cancel` is set (read before each
    /// item and each tile of an item's image). A stopped frame leaves no image of it in
    /// the cache (the bricks it read stay: they are whole).
    pub fn render_cancellable(&self, t: i64, quality: Quality, cancel: &Cancel) -> Result<Frame> {
        let t = check_step(&self.tree, t)?;
        quality.check()?;
        if quality.colour() {
            check_summaries(&self.tree, quality.parameter())?;
            if self.settings.mode == Mode::Mip {
                return Err(Error::parameter(
                    quality.parameter(),
                    "colour errors and quality targets are for mode=\"composite\"; use tolerances in MIP mode",
                ));
            }
        }
        let frame = self.install(|| self.render_frame(t, quality, cancel))?;
        if let Some(prefetcher) = &self.prefetcher {
            let steps = [t + 1, t.wrapping_sub(1)].into_iter().filter(|&s| s < self.tree.steps).collect();
            let p = &self.prepared;
            // Read ahead what the data metric selects; for colour errors and targets, what an
            // exact frame needs.
            let (spatial_tol, temporal_tol) = match quality {
                Quality::Tolerances { spatial, temporal, colour: false } => (spatial, temporal),
                _ => (0.0, 0.0),
            };
            prefetcher.request(PrefetchJob {
                steps,
                spatial_tol,
                temporal_tol,
                order: p.view.order(),
                classifier: p.classifier.clone(),
            });
        }
        Ok(frame)
    }

    /// The items of the frame at step `t` for `quality`, with what the prediction knows.
    fn choose(&self, t: usize, quality: Quality) -> Result<Chosen> {
        let p = &self.prepared;
        let tree = &self.tree;
        let exact = !quality.approximate();
        let predictable = tree.summary.is_some() && self.settings.mode == Mode::Composite;
        // Frames at tolerances against the build's statistics are not predicted: the
        // prediction (footprints, a coarse march, every leaf's errors at the step) costs about
        // 3 ms a frame over 512 leaves, more than a frame that reuses its images takes.
        if !predictable || !quality.colour() {
            let (ts, tt) = match quality {
                Quality::Tolerances { spatial, temporal, .. } => (spatial, temporal),
                _ => (0.0, 0.0),
            };
            let predicted = if exact { f64::INFINITY } else { f64::NAN };
            return Ok(Chosen {
                items: tree.select(t, ts, tt, p.view.order())?,
                predicted,
                planned_ms: f64::NAN,
                footprints: None,
            });
        }
        let s = &self.settings;
        let errors = self.quality.errors(p.key, || colour_errors(tree, &s.transfer, s.step, quality.parameter()))?;
        let l = tree.grid.voxel_length();
        let unit = s.transfer.unit.unwrap_or(l);
        let fp = self.quality.footprints(p.key, || footprints(tree, &s.camera, &p.view, unit, p.dt as f64));
        let pixels = p.view.width * p.view.height;
        let per_unit = p.dt as f64 / unit;
        // The last frame's items for this PSNR, while they can be drawn at t and are predicted
        // to meet the target there: their images are in the cache (the frame too when nothing
        // else changed), so no other choice is cheaper. The check takes step t's leaf bins and
        // what the view adds over the span the items share (one coarse march for the span),
        // a fraction of planning.
        if let Quality::Psnr(db) = quality {
            let kept = self.quality.kept(p.key, db, t, |items, shared| {
                let seen = self.quality.kept_seen(p.key, shared, || {
                    seen(tree, &s.camera, &p.view, errors.table(), shared, per_unit, unit)
                });
                let error = plan::frame_error(&StepErrors::new(&errors, t, Some(&seen)), items, &fp);
                (plan::psnr(error, pixels) >= db).then_some(error)
            });
            if let Some((items, error)) = kept {
                let predicted = plan::psnr(error, pixels);
                return Ok(Chosen { items, predicted, planned_ms: f64::NAN, footprints: Some(fp) });
            }
        }
        let (seen, ()) = rayon::join(
            || seen(tree, &s.camera, &p.view, errors.table(), tree.time.leaf_of(t), per_unit, unit),
            || StepErrors::prepare(&errors, t),
        );
        let step = StepErrors::new(&errors, t, Some(&seen));
        let order = p.view.order();
        // The cheapest frame predicted to meet a PSNR, or the best within a time; a plan made
        // for a PSNR is kept for the next frames.
        let planned = |quality: Quality| {
            let measured = *self.quality.measured.lock().unwrap_or_else(|e| e.into_inner());
            let threads = self.threads() as f64;
            let target = match quality {
                Quality::Psnr(db) => Target::Error(plan::error_budget(db, pixels)),
                Quality::Ms(ms) => Target::Cost((ms - measured.overhead_ms).max(0.0) * threads),
                Quality::Tolerances { .. } => unreachable!("tolerances are not planned"),
            };
            let cache = self.lock_cache();
            let state = CacheState { renderer: self, cache: &cache };
            let chosen = plan::plan(&step, order, &fp, &measured.costs, &state, target);
            if let (Quality::Psnr(db), true) = (quality, chosen.met) {
                self.quality.keep(p.key, db, &chosen.items);
            }
            (chosen.items, chosen.error, measured.overhead_ms + chosen.cost / threads)
        };
        let (items, error, planned_ms) = match quality {
            Quality::Tolerances { spatial, temporal, colour } => {
                let items = if colour {
                    tree.select_by(t, spatial, temporal, order, &*errors)?
                } else {
                    tree.select(t, spatial, temporal, order)?
                };
                let error = plan::frame_error(&step, &items, &fp);
                (items, error, f64::NAN)
            }
            Quality::Psnr(db) if db.is_infinite() => (tree.select(t, 0.0, 0.0, order)?, 0.0, f64::NAN),
            Quality::Psnr(_) | Quality::Ms(_) => planned(quality),
        };
        Ok(Chosen { items, predicted: plan::psnr(error, pixels), planned_ms, footprints: Some(fp) })
    }

    /// The reference renderer's frame at step `t`.
    pub fn render_reference(&self, t: i64) -> Result<Frame> {
        self.render_reference_cancellable(t, &Cancel::new())
    }

    /// `render_reference` that stops with `Error::Interrupted` once `cancel` is set (read per ray).
    pub fn render_reference_cancellable(&self, t: i64, cancel: &Cancel) -> Result<Frame> {
        let t = check_step(&self.tree, t)?;
        self.install(|| {
            let start = Instant::now();
            let p = &self.prepared;
            let whole = Brick::whole(&self.tree.grid, &self.source.step(t)?);
            let r = render_reference(
                &self.tree.grid,
                &whole,
                &p.view,
                &p.classifier,
                self.settings.shading.as_ref(),
                p.dt,
                p.termination,
                self.settings.mode,
                cancel,
            )?;
            let image = match self.settings.mode {
                Mode::Composite => straight_alpha(r.pixels),
                Mode::Mip => mip_image(r.pixels, &p.classifier),
            };
            let ms = start.elapsed().as_secs_f64() * 1e3;
            let stats = FrameStats {
                ms,
                render_ms: ms,
                samples: r.samples,
                predicted_psnr: f64::INFINITY,
                planned_ms: f64::NAN,
                ..Default::default()
            };
            Ok(Frame { width: p.view.width, height: p.view.height, image, stats })
        })
    }

    fn render_frame(&self, t: usize, quality: Quality, cancel: &Cancel) -> Result<Frame> {
        let start = Instant::now();
        let p = &self.prepared;
        let Chosen { items, predicted, planned_ms, footprints } = self.choose(t, quality)?;
        let traverse_ms = ms_since(start);

        let mut stats = FrameStats { traverse_ms, predicted_psnr: predicted, planned_ms, ..Default::default() };
        let mip = self.settings.mode == Mode::Mip;
        let visible = self.visible(items, &mut stats);

        let render_start = Instant::now();
        let keys: Vec<CacheKey> = visible.iter().map(|item| self.image_key(item)).collect();
        // Frames that can reuse images (a tolerance above zero) are kept when their selection
        // repeats (`RecentFrames`): the whole selection unchanged is the frame made last time.
        // (Composites of subtrees, kept under the keys of their items so that a frame would
        // cost what changed, did not pay: over the shock at temporal tolerance 0.01 a step
        // changes items all over the tree, so most subtrees were composited again, and the
        // extra passes cost more than they saved.)
        let reusing = quality.approximate();
        let selection = hash_keys(&keys);
        let frame_key = CacheKey::Frame { settings: p.key, items: selection };
        if reusing {
            let kept = self.lock_cache().get(&frame_key);
            if let Some(frame) = kept {
                let Cached::Frame(image) = frame.as_ref() else { unreachable!("frame keys hold frames") };
                stats.images_reused = visible.len() as u64;
                stats.cache_hits = stats.images_reused;
                stats.render_ms = ms_since(render_start);
                let image = image.clone();
                stats.cache_bytes = self.lock_cache().used() as u64;
                stats.ms = ms_since(start);
                return Ok(Frame { width: p.view.width, height: p.view.height, image, stats });
            }
        }
        let (images, rendered) = self.item_images(&visible, &keys, &mut stats, cancel)?;
        stats.render_ms = ms_since(render_start);

        let composite_start = Instant::now();
        let partials: Vec<&PartialImage> = images.iter().map(|c| image_of(c)).collect();
        let image = if mip {
            let mut pixels = vec![[NO_SAMPLE, 0.0, 0.0, 0.0]; p.view.width * p.view.height];
            maximum(&mut pixels, p.view.width, &partials);
            mip_image(pixels, &p.classifier)
        } else {
            composite_frame(p.view.width, p.view.height, &partials)
        };
        if reusing && self.recent.lock().unwrap_or_else(|e| e.into_inner()).seen_again(selection) {
            self.lock_cache().insert(frame_key, Arc::new(Cached::Frame(image.clone())));
        }
        stats.cache_bytes = self.lock_cache().used() as u64;
        stats.composite_ms = ms_since(composite_start);
        stats.ms = ms_since(start);
        if let Some(fp) = &footprints {
            self.learn(&stats, &visible, &rendered, fp);
        }
        Ok(Frame { width: p.view.width, height: p.view.height, image, stats })
    }

    /// The items that draw something (DESIGN.md's skip test), counted into `stats`.
    fn visible(&self, items: Vec<Item>, stats: &mut FrameStats) -> Vec<Item> {
        let selected = items.len();
        let mip = self.settings.mode == Mode::Mip;
        let visible: Vec<Item> = items.into_iter().filter(|item| !self.skipped(item, mip)).collect();
        stats.items_skipped += (selected - visible.len()) as u64;
        for item in &visible {
            match item.kind {
                Kind::Mean => stats.items_mean += 1,
                Kind::Data => stats.items_data += 1,
            }
        }
        visible
    }

    /// The partial image of each of `visible` (cache keys `keys`): from the cache, or
    /// rendered (in parallel) and cached; what it cost goes into `stats`. Beside the images,
    /// the index in `visible` of each item rendered and its time in ms.
    fn item_images(
        &self,
        visible: &[Item],
        keys: &[CacheKey],
        stats: &mut FrameStats,
        cancel: &Cancel,
    ) -> Result<(Vec<Arc<Cached>>, Vec<(usize, f64)>)> {
        let mut images: Vec<Option<Arc<Cached>>> = {
            let mut cache = self.lock_cache();
            keys.iter().map(|k| cache.get(k)).collect()
        };
        stats.images_reused = images.iter().filter(|i| i.is_some()).count() as u64;
        let missing: Vec<usize> = (0..visible.len()).filter(|&i| images[i].is_none()).collect();
        let counters = Counters::default();
        let rendered: Vec<(Arc<Cached>, f64)> = missing
            .par_iter()
            .map(|&i| {
                cancel.check()?;
                let began = Instant::now();
                let image = self.render_item(&visible[i], &counters, cancel)?;
                Ok((Arc::new(Cached::Image(image)), ms_since(began)))
            })
            .collect::<Result<_>>()?;
        let mut times = Vec::with_capacity(missing.len());
        {
            let mut cache = self.lock_cache();
            for (&i, (image, ms)) in missing.iter().zip(rendered) {
                cache.insert(keys[i], image.clone());
                images[i] = Some(image);
                times.push((i, ms));
            }
        }
        stats.images_rendered = missing.len() as u64;
        stats.samples = counters.samples.load(Ordering::Relaxed);
        stats.samples_skipped = counters.skipped.load(Ordering::Relaxed);
        stats.bricks_loaded = counters.bricks_loaded.load(Ordering::Relaxed);
        stats.bytes_read = counters.bytes_read.load(Ordering::Relaxed);
        stats.cache_hits = stats.images_reused + counters.brick_hits.load(Ordering::Relaxed);
        stats.stall_ms = counters.stall_us.load(Ordering::Relaxed) as f64 / 1e3;
        let images = images.into_iter().map(|i| i.expect("every visible item has an image by now")).collect();
        Ok((images, times))
    }

    /// Renders a run of `items`, consecutive in visibility order as `Tree::select` gives them
    /// (one subtree's, say), each from the caches or rendered and cached as `render` does, and
    /// composites them front to back (in MIP mode: by maximum) into one partial image over
    /// their joint footprint: the unit of work of sort-last rendering. The partial images of
    /// a frame's consecutive runs, composited in order by `composite_partials`, give `render`'s
    /// frame (to float rounding, as compositing is regrouped). Its stats count the run's items,
    /// images, bricks and samples; `composite_ms` the run's own compositing.
    pub fn render_items(&self, items: &[Item]) -> Result<(PartialImage, FrameStats)> {
        self.render_items_cancellable(items, &Cancel::new())
    }

    /// `render_items` that stops with `Error::Interrupted` once `cancel` is set, as
    /// `render_cancellable` does.
    pub fn render_items_cancellable(&self, items: &[Item], cancel: &Cancel) -> Result<(PartialImage, FrameStats)> {
        let tree = &self.tree;
        for item in items {
            let node = tree.octree.nodes.get(item.node as usize);
            let span = (item.span as usize) < tree.time.len();
            let fits = match (node, span) {
                (Some(n), true) => {
                    let s = tree.time.span(item.span as usize);
                    (s.a, s.b) == (item.a, item.b) && (item.kind == Kind::Mean || n.is_leaf())
                }
                _ => false,
            };
            if !fits {
                return Err(Error::parameter(
                    "items",
                    format!("({}, [{}, {}], {:?}) is not an item of this tree", item.node, item.a, item.b, item.kind),
                ));
            }
        }
        self.install(|| {
            let start = Instant::now();
            let mut stats = FrameStats::default();
            let visible = self.visible(items.to_vec(), &mut stats);
            let keys: Vec<CacheKey> = visible.iter().map(|item| self.image_key(item)).collect();
            let (images, _) = self.item_images(&visible, &keys, &mut stats, cancel)?;
            stats.render_ms = ms_since(start);
            let composite_start = Instant::now();
            let partials: Vec<&PartialImage> = images.iter().map(|c| image_of(c)).collect();
            let [x0, y0, x1, y1] = joint_footprint(&partials);
            let (width, height) = (x1 - x0, y1 - y0);
            let mip = self.settings.mode == Mode::Mip;
            let mut image =
                PartialImage::filled(x0, y0, width, height, if mip { [NO_SAMPLE, 0.0, 0.0, 0.0] } else { [0.0; 4] });
            if width > 0 {
                if mip {
                    maximum_into(&mut image.pixels, [x0, y0], width, &partials);
                } else {
                    composite_into(&mut image.pixels, [x0, y0], width, &partials);
                }
            }
            stats.cache_bytes = self.lock_cache().used() as u64;
            stats.composite_ms = ms_since(composite_start);
            stats.ms = ms_since(start);
            Ok((image, stats))
        })
    }

    /// The frame's image (`height * width * 4` floats, straight alpha) from the partial
    /// images of its runs in visibility order (`render_items`), composited front to back (in
    /// MIP mode: by maximum, then coloured).
    pub fn composite_partials(&self, partials: &[PartialImage]) -> Result<Vec<f32>> {
        let p = &self.prepared;
        let (w, h) = (p.view.width, p.view.height);
        if let Some(i) = partials.iter().find(|i| i.x0 + i.width > w || i.y0 + i.height > h) {
            return Err(Error::parameter(
                "partial images",
                format!("an image at ({}, {}) of {} x {} leaves the {w} x {h} frame", i.x0, i.y0, i.width, i.height),
            ));
        }
        let partials: Vec<&PartialImage> = partials.iter().collect();
        Ok(self.install(|| {
            if self.settings.mode == Mode::Mip {
                let mut pixels = vec![[NO_SAMPLE, 0.0, 0.0, 0.0]; w * h];
                maximum(&mut pixels, w, &partials);
                mip_image(pixels, &p.classifier)
            } else {
                composite_frame(w, h, &partials)
            }
        }))
    }

    /// Updates the measured costs from a frame: the render time over the items rendered (split
    /// between DATA and MEAN by their own times), brick reads, compositing, the rest.
    fn learn(&self, stats: &FrameStats, visible: &[Item], rendered: &[(usize, f64)], fp: &[Footprint]) {
        let threads = self.threads() as f64;
        let mut w = Work::default();
        let (mut data, mut mean) = (0.0, 0.0);
        for &(i, ms) in rendered {
            let f = &fp[visible[i].node as usize];
            match visible[i].kind {
                Kind::Data => {
                    data += ms;
                    w.data_samples += f.samples;
                }
                Kind::Mean => {
                    mean += ms;
                    w.mean_pixels += f.rect;
                }
            }
        }
        let work = (stats.render_ms * threads - stats.stall_ms).max(0.0);
        if data + mean > 0.0 {
            w.data_ms = work * data / (data + mean);
            w.mean_ms = work * mean / (data + mean);
        }
        w.bricks = stats.bricks_loaded as f64;
        w.brick_ms = stats.stall_ms;
        w.composite_ms = stats.composite_ms * threads;
        w.composite_pixels = visible.iter().map(|i| fp[i.node as usize].rect).sum();
        w.overhead_ms = (stats.ms - stats.render_ms - stats.composite_ms).max(0.0);
        self.quality.measured.lock().unwrap_or_else(|e| e.into_inner()).learn(&w);
    }

    fn image_key(&self, item: &Item) -> CacheKey {
        let b = if item.kind == Kind::Data { item.a } else { item.b };
        CacheKey::Image { settings: self.prepared.key, node: item.node, kind: item.kind, a: item.a, b }
    }

    /// DESIGN.md's skip test: an item with no finite voxel (a NaN range) draws nothing in
    /// either mode; in composite mode, neither does one whose every readable value has zero
    /// opacity (for DATA, every value interpolated from its brick's voxels). A MIP pixel's value
    /// is the largest of all its samples, visible or not, so no other item can be left out there.
    fn skipped(&self, item: &Item, mip: bool) -> bool {
        let tree = &self.tree;
        let classifier = &self.prepared.classifier;
        let (lo, hi) = match item.kind {
            Kind::Mean => {
                let m = tree.stat(item.node as usize, item.span as usize).mean as f32;
                (m, m)
            }
            Kind::Data => {
                let leaf = tree.octree.nodes[item.node as usize].leaf as usize;
                let [lo, hi] = tree.padded_range(leaf, item.a as usize);
                (lo, hi)
            }
        };
        if !(lo <= hi) {
            return true;
        }
        match (mip, item.kind) {
            (true, _) => false,
            (false, Kind::Mean) => classifier.transparent(lo, hi),
            (false, Kind::Data) => classifier.transparent_samples(lo, hi),
        }
    }

    fn brick(&self, leaf: usize, step: usize, counters: &Counters) -> Result<Arc<Cached>> {
        let key = CacheKey::Brick { leaf: leaf as u32, step: step as u32 };
        if let Some(b) = self.lock_cache().get(&key) {
            counters.brick_hits.fetch_add(1, Ordering::Relaxed);
            return Ok(b);
        }
        let started = Instant::now();
        let (cached, bytes) = read_brick(self.source.as_ref(), leaf, step)?;
        counters.stall_us.fetch_add(started.elapsed().as_micros() as u64, Ordering::Relaxed);
        counters.bricks_loaded.fetch_add(1, Ordering::Relaxed);
        counters.bytes_read.fetch_add(bytes as u64, Ordering::Relaxed);
        self.lock_cache().insert(key, cached.clone());
        Ok(cached)
    }

    fn march<'a>(&'a self, brick: &'a Brick, skip: Option<Skip<'a>>) -> March<'a> {
        let p = &self.prepared;
        March {
            block: brick.block(),
            classifier: &p.classifier,
            shading: self.settings.shading.as_ref(),
            inv_spacing: self.tree.grid.spacing.map(|s| (1.0 / s) as f32),
            dt: p.dt,
            termination: p.termination,
            skip,
            ceilings: None,
        }
    }

    fn render_item(&self, item: &Item, counters: &Counters, cancel: &Cancel) -> Result<PartialImage> {
        let p = &self.prepared;
        let tree = &self.tree;
        let node = &tree.octree.nodes[item.node as usize];
        let bounds = OwnedBox::new(node.lo, node.hi, tree.grid.dims);
        let (lo, hi) = bounds.corners();
        let [x0, x1, y0, y1] = p.view.footprint(lo, hi);
        let (width, height) = (x1.saturating_sub(x0), y1.saturating_sub(y0));
        let mip = self.settings.mode == Mode::Mip;
        let empty = if mip { [NO_SAMPLE, 0.0, 0.0, 0.0] } else { [0.0; 4] };
        let mut image = PartialImage::filled(x0, y0, width, height, empty);
        if width == 0 || height == 0 {
            return Ok(image);
        }
        match item.kind {
            Kind::Mean => {
                // In closed form from each ray's count of samples in the box (`ConstantRun`);
                // in MIP mode the constant is the largest value of every ray that samples it.
                let mean = tree.stat(item.node as usize, item.span as usize).mean as f32;
                let run = ConstantRun::new(p.classifier.classify(mean).unwrap_or([0.0; 4]), p.termination);
                tiles(&mut image.pixels, width, cancel, |q, y, out, rows| {
                    let (k0, k1) = bounds.samples8(&p.view.rays8(x0 + q, y0 + y), p.dt);
                    for l in (0..8).filter(|&l| in_tile(l, q, width, rows) && k0[l] <= k1[l]) {
                        let px = &mut out[(l / 4) * width + q + l % 4];
                        if mip {
                            px[0] = mean;
                        } else {
                            *px = run.of(k1[l] - k0[l] + 1);
                        }
                    }
                    Taken::default()
                });
            }
            Kind::Data if mip => {
                let cached = self.brick(node.leaf as usize, item.a as usize, counters)?;
                let Cached::Brick(entry) = cached.as_ref() else { unreachable!("brick keys hold bricks") };
                // Samples whose macrocell cannot raise the maximum so far are passed over.
                let march = March { ceilings: self.skipping.then_some(&entry.cells), ..self.march(&entry.brick, None) };
                let taken: Taken = tiles(&mut image.pixels, width, cancel, |q, y, out, rows| {
                    let inside = |l: usize| in_tile(l, q, width, rows);
                    let rays = p.view.rays8(x0 + q, y0 + y);
                    let (mut k0, mut k1) = bounds.samples8(&rays, p.dt);
                    let mut max = [NO_SAMPLE; 8];
                    for l in 0..8 {
                        if !inside(l) {
                            (k0[l], k1[l]) = (1, 0);
                        }
                    }
                    let taken = march.run_max8(&rays, k0, k1, &mut max);
                    for l in (0..8).filter(|&l| inside(l)) {
                        out[(l / 4) * width + q + l % 4][0] = max[l];
                    }
                    taken
                });
                counters.samples.fetch_add(taken.samples, Ordering::Relaxed);
                counters.skipped.fetch_add(taken.skipped, Ordering::Relaxed);
            }
            Kind::Data => {
                let cached = self.brick(node.leaf as usize, item.a as usize, counters)?;
                let Cached::Brick(entry) = cached.as_ref() else { unreachable!("brick keys hold bricks") };
                // Rays jump over the macrocells whose samples cannot show, where there are any.
                let classifier = &p.classifier;
                let distances = entry.distances(p.opacity_key, |[lo, hi]| !classifier.transparent_samples(lo, hi));
                let skip =
                    (self.skipping && distances.iter().any(|&d| d > 0)).then(|| Skip::new(&entry.cells, &distances));
                let march = self.march(&entry.brick, skip);
                let taken: Taken = tiles(&mut image.pixels, width, cancel, |q, y, out, rows| {
                    let inside = |l: usize| in_tile(l, q, width, rows);
                    let rays = p.view.rays8(x0 + q, y0 + y);
                    let (mut k0, mut k1) = bounds.samples8(&rays, p.dt);
                    let mut acc = [[0.0f32; 4]; 8];
                    for l in 0..8 {
                        if !inside(l) {
                            (k0[l], k1[l]) = (1, 0);
                        }
                    }
                    let taken = march.run8(&rays, k0, k1, &mut acc);
                    for l in (0..8).filter(|&l| inside(l)) {
                        out[(l / 4) * width + q + l % 4] = acc[l];
                    }
                    taken
                });
                counters.samples.fetch_add(taken.samples, Ordering::Relaxed);
                counters.skipped.fetch_add(taken.skipped, Ordering::Relaxed);
            }
        }
        // A row skipped for a cancel leaves the image unfinished: it must not be kept.
        cancel.check()?;
        Ok(image)
    }
}

/// Whether lane `l` of the tile at column `q` (`tiles`) is a pixel of an image `width` wide
/// whose row pair has `rows` rows.
#[inline]
fn in_tile(l: usize, q: usize, width: usize, rows: usize) -> bool {
    q + l % 4 < width && l / 4 < rows
}

/// An item's rays go eight at a time in tiles of 4 x 2 pixels: neighbours in both directions
/// enter and leave the box at nearly the same sample, so fewer lanes idle than in a row of
/// eight. `tile(q, y, out, rows)` marches the tile at column q of the row pair from row y,
/// `out` the pair's pixels (`rows` of them, 2 or, for a last single row, 1); the last tile of a
/// row is partial too: lanes beyond the image march an empty run. In parallel over row pairs;
/// once `cancel` is set the tiles not begun are left as they are (the caller checks it). A
/// tile, not a row pair, is the unit: at the smallest step a tile's eight rays may take
/// millions of samples each.
fn tiles(
    pixels: &mut [[f32; 4]],
    width: usize,
    cancel: &Cancel,
    tile: impl Fn(usize, usize, &mut [[f32; 4]], usize) -> Taken + Sync,
) -> Taken {
    pixels
        .par_chunks_mut(2 * width)
        .enumerate()
        .map(|(pair, out)| {
            let rows = out.len() / width;
            (0..width)
                .step_by(4)
                .map(|q| if cancel.is_set() { Taken::default() } else { tile(q, 2 * pair, &mut *out, rows) })
                .sum::<Taken>()
        })
        .sum()
}

/// The items a frame draws and what its prediction says.
struct Chosen {
    items: Vec<Item>,
    predicted: f64,
    planned_ms: f64,
    /// The nodes' footprints, when the frame's error was predicted.
    footprints: Option<Arc<Vec<Footprint>>>,
}

/// What the renderer's cache holds, as the planning of a target sees it.
struct CacheState<'a> {
    renderer: &'a Renderer,
    cache: &'a ByteLru<CacheKey, Cached>,
}

impl Cache for CacheState<'_> {
    fn has_image(&self, item: &Item) -> bool {
        self.cache.contains(&self.renderer.image_key(item))
    }

    fn has_brick(&self, leaf: usize, step: usize) -> bool {
        self.cache.contains(&CacheKey::Brick { leaf: leaf as u32, step: step as u32 })
    }

    fn skipped(&self, item: &Item) -> bool {
        self.renderer.skipped(item, false)
    }
}

fn image_of(c: &Cached) -> &PartialImage {
    match c {
        Cached::Image(img) => img,
        _ => unreachable!("image keys hold images"),
    }
}

/// One hash of a run of cache keys, in order.
fn hash_keys(keys: &[CacheKey]) -> u64 {
    use std::hash::{Hash, Hasher};
    let mut h = std::collections::hash_map::DefaultHasher::new();
    keys.hash(&mut h);
    h.finish()
}

#[derive(Default)]
struct Counters {
    samples: AtomicU64,
    skipped: AtomicU64,
    bricks_loaded: AtomicU64,
    bytes_read: AtomicU64,
    brick_hits: AtomicU64,
    /// Microseconds spent waiting on brick reads, summed over workers.
    stall_us: AtomicU64,
}

fn ms_since(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::transfer::Scale;
    use crate::tsp::build::{build, BuildOptions};
    use crate::tsp::Metric;
    use crate::volume::{Grid, MemorySeries};

    fn setup(dims: [usize; 3], steps: usize) -> (Arc<Tree>, Arc<dyn BrickSource>) {
        setup_moving(dims, steps, 0)
    }

    /// The field of `setup`, moving over time only where x >= `still` (the rest is the same at
    /// every step).
    fn setup_moving(dims: [usize; 3], steps: usize, still: usize) -> (Arc<Tree>, Arc<dyn BrickSource>) {
        let mut data = Vec::new();
        for t in 0..steps {
            for z in 0..dims[2] {
                for y in 0..dims[1] {
                    for x in 0..dims[0] {
                        let t = if x < still { 0 } else { t };
                        let (fx, fy, fz) = (x as f32 * 0.3, y as f32 * 0.4, z as f32 * 0.25 + t as f32 * 0.2);
                        data.push(1.5 + fx.sin() * fy.cos() + 0.5 * fz.sin());
                    }
                }
            }
        }
        let grid = Grid::new(dims, [1.0, 1.2, 0.9], [0.5, -1.0, 2.0]).unwrap();
        let series = MemorySeries::new(grid, steps, data).unwrap();
        let (tree, bricks) = build(&series, BuildOptions { brick: 8, metric: Metric::Range }, &|_, _| {}).unwrap();
        (Arc::new(tree), Arc::new(bricks))
    }

    fn settings(tree: &Tree, fov: Option<f64>, azimuth: f64, shading: bool) -> RenderSettings {
        RenderSettings {
            width: 37,
            height: 29,
            camera: Camera::orbit(&tree.grid, azimuth, 25.0, 1.1, fov).unwrap(),
            transfer: TransferFunction {
                colors: vec![[0.1, 0.2, 0.9], [0.9, 0.8, 0.1], [1.0, 0.2, 0.2]],
                range: None,
                scale: Scale::Linear,
                opacity: vec![[0.8, 0.0], [1.5, 0.05], [2.5, 0.3]],
                unit: None,
            },
            step: 0.5,
            shading: shading.then(Shading::default),
            termination: DEFAULT_TERMINATION,
            mode: Mode::Composite,
        }
    }

    fn max_diff(a: &[f32], b: &[f32]) -> f32 {
        a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
    }

    /// Runs of consecutive items rendered apart (as the workers of a cluster do), composited
    /// in order, give the frame; the runs' counts add up to the frame's.
    #[test]
    fn runs_of_items_composited_in_order_give_the_frame() {
        let (tree, bricks) = setup([29, 21, 18], 4);
        for (mode, shading, ts, tt) in
            [(Mode::Composite, true, 0.0, 0.0), (Mode::Composite, false, 0.02, 0.05), (Mode::Mip, false, 0.0, 0.0)]
        {
            let s = RenderSettings { mode, ..settings(&tree, Some(35.0), 40.0, shading) };
            let whole = Renderer::new(tree.clone(), bricks.clone(), s.clone(), 1 << 28, None).unwrap();
            let parts = Renderer::new(tree.clone(), bricks.clone(), s.clone(), 1 << 28, Some(1)).unwrap();
            let view = View::new(&s.camera, &tree.grid, s.width, s.height).unwrap();
            for t in 0..4 {
                let frame = whole.render(t as i64, ts, tt).unwrap();
                let items = tree.select(t, ts, tt, view.order()).unwrap();
                assert!(items.len() > 4);
                let mut images = Vec::new();
                let mut counts = FrameStats::default();
                for run in items.chunks(3) {
                    let (image, st) = parts.render_items(run).unwrap();
                    assert!(image.x0 + image.width <= s.width && image.y0 + image.height <= s.height);
                    counts.items_mean += st.items_mean;
                    counts.items_data += st.items_data;
                    counts.items_skipped += st.items_skipped;
                    counts.samples += st.samples;
                    images.push(image);
                }
                let image = parts.composite_partials(&images).unwrap();
                assert!(max_diff(&image, &frame.image) <= 1e-6, "{mode:?} t {t}: {}", max_diff(&image, &frame.image));
                let f = &frame.stats;
                assert_eq!(
                    (counts.items_mean, counts.items_data, counts.items_skipped),
                    (f.items_mean, f.items_data, f.items_skipped)
                );
                if ts == 0.0 && tt == 0.0 && t == 0 {
                    assert_eq!(counts.samples, f.samples);
                }
            }
        }
        let (image, stats) =
            Renderer::new(tree.clone(), bricks.clone(), settings(&tree, None, 0.0, false), 1 << 20, None)
                .unwrap()
                .render_items(&[])
                .unwrap();
        assert_eq!((image.width, image.height, stats.items_data), (0, 0, 0));
        let wrong = Item { node: 0, span: 0, a: 0, b: 0, kind: Kind::Data };
        let r = Renderer::new(tree.clone(), bricks, settings(&tree, None, 0.0, false), 1 << 20, None).unwrap();
        assert!(r
            .render_items(&[wrong])
            .err()
            .expect("node 0 is no leaf")
            .to_string()
            .contains("not an item of this tree"));
    }

    #[test]
    fn tolerance_zero_equals_the_reference_renderer() {
        let (tree, series) = setup([21, 17, 13], 3);
        for fov in [None, Some(40.0)] {
            for azimuth in [0.0, 100.0, 200.0, 290.0] {
                for shading in [false, true] {
                    let r = Renderer::new(
                        tree.clone(),
                        series.clone(),
                        settings(&tree, fov, azimuth, shading),
                        1 << 28,
                        None,
                    )
                    .unwrap();
                    let frame = r.render(1, 0.0, 0.0).unwrap();
                    let reference = r.render_reference(1).unwrap();
                    assert!(frame.image.iter().any(|&v| v > 0.01), "the frame must not be blank");
                    let d = max_diff(&frame.image, &reference.image);
                    assert!(d < 1e-5, "fov {fov:?} azimuth {azimuth} shading {shading}: max diff {d}");
                    assert_eq!(frame.stats.samples, reference.stats.samples);
                }
            }
        }
    }

    /// Rays that jump over transparent macrocells give the frame of rays that interpolate
    /// every sample, bit for bit, and the two kinds of samples add up to the reference
    /// renderer's; on odd extents and spacing other than 1 (missing voxels are the march
    /// tests' and the macrocells').
    #[test]
    fn skipping_transparent_macrocells_changes_no_pixel() {
        let dims = [45, 23, 30];
        let mut data = Vec::new();
        for z in 0..dims[2] {
            for y in 0..dims[1] {
                for x in 0..dims[0] {
                    // A blob in every brick of 16 voxels (so that no item is skipped whole) and a
                    // large one, over a background the opacity hides.
                    let blob = |c: [f32; 3], r2: f32| {
                        let d = [x as f32 - c[0], y as f32 - c[1], z as f32 - c[2]];
                        (-(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]) / r2).exp()
                    };
                    let lattice =
                        blob([(x / 16 * 16 + 7) as f32, (y / 16 * 16 + 5) as f32, (z / 16 * 16 + 6) as f32], 4.0);
                    let v = 0.3 + 2.5 * blob([30.0, 9.0, 14.0], 60.0) + 1.5 * lattice + 0.05 * (x as f32 * 0.4).sin();
                    data.push(v);
                }
            }
        }
        let grid = Grid::new(dims, [1.0, 1.3, 0.8], [0.0; 3]).unwrap();
        let series = MemorySeries::new(grid, 1, data).unwrap();
        let (tree, bricks) = build(&series, BuildOptions { brick: 16, metric: Metric::Range }, &|_, _| {}).unwrap();
        let (tree, bricks): (Arc<Tree>, Arc<dyn BrickSource>) = (Arc::new(tree), Arc::new(bricks));
        let mut jumped = 0;
        for (fov, shading, step) in [(None, false, 0.5), (Some(35.0), true, 1.0), (None, true, 0.37)] {
            let mut s = settings(&tree, fov, 40.0, shading);
            s.step = step;
            s.transfer.opacity = vec![[0.6, 0.0], [1.5, 0.2], [2.8, 0.5]];
            let mut plain = Renderer::new(tree.clone(), bricks.clone(), s.clone(), 1 << 28, None).unwrap();
            plain.set_skipping(false);
            let skipping = Renderer::new(tree.clone(), bricks.clone(), s, 1 << 28, None).unwrap();
            let (a, b) = (plain.render(0, 0.0, 0.0).unwrap(), skipping.render(0, 0.0, 0.0).unwrap());
            assert!(a.image.iter().any(|&v| v > 0.01), "the frame must not be blank");
            assert_eq!(
                a.image.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                b.image.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
            );
            assert_eq!(a.stats.samples_skipped, 0);
            assert_eq!(b.stats.samples + b.stats.samples_skipped, a.stats.samples);
            // With no item skipped whole and no ray stopped early, every sample of the
            // reference renderer is taken or jumped.
            assert_eq!(a.stats.items_skipped, 0);
            assert_eq!(a.stats.samples, skipping.render_reference(0).unwrap().stats.samples);
            jumped += b.stats.samples_skipped;
        }
        assert!(jumped > 10_000, "{jumped} samples jumped");
    }

    /// A set token stops a frame (and a reference frame) with `Error::Interrupted`, before it
    /// starts or while it renders, and no image of the stopped frame stays in the cache: the
    /// next frame is the reference renderer's.
    #[test]
    fn a_cancelled_frame_stops_and_keeps_no_image() {
        let (tree, series) = setup([32, 32, 32], 2);
        let mut slow = settings(&tree, None, 30.0, false);
        (slow.width, slow.height, slow.step) = (64, 64, 1.0 / 4096.0);
        let r = Renderer::new(tree.clone(), series.clone(), slow, 1 << 28, Some(2)).unwrap();
        let order = r.prepared.view.order();
        let items = tree.select(0, 0.0, 0.0, order).unwrap();
        let no_image = |r: &Renderer| items.iter().all(|item| !r.lock_cache().contains(&r.image_key(item)));

        let set = Cancel::new();
        set.set();
        assert_eq!(r.render_cancellable(0, Quality::tolerances(0.0, 0.0), &set).err(), Some(Error::Interrupted));
        assert_eq!(r.render_reference_cancellable(0, &set).err(), Some(Error::Interrupted));
        assert_eq!(r.cache_usage().2, 0, "a frame stopped before it began read nothing");

        for approximate in [false, true] {
            let cancel = Cancel::new();
            let started = Instant::now();
            let later = cancel.clone();
            let stopper = std::thread::spawn(move || {
                std::thread::sleep(std::time::Duration::from_millis(30));
                later.set();
            });
            let tol = if approximate { 0.01 } else { 0.0 };
            let got = r.render_cancellable(0, Quality::tolerances(tol, tol), &cancel);
            stopper.join().unwrap();
            assert_eq!(got.err(), Some(Error::Interrupted), "after {:?}", started.elapsed());
            assert!(no_image(&r), "a stopped frame left an image in the cache");
        }
        let cancel = Cancel::new();
        let later = cancel.clone();
        let stopper = std::thread::spawn(move || {
            std::thread::sleep(std::time::Duration::from_millis(30));
            later.set();
        });
        assert_eq!(r.render_reference_cancellable(0, &cancel).err(), Some(Error::Interrupted));
        stopper.join().unwrap();

        // The same renderer, and a small fast one, give the reference frame afterwards.
        let mut fast = settings(&tree, None, 30.0, false);
        (fast.width, fast.height) = (64, 64);
        let mut r = r;
        r.set_settings(fast).unwrap();
        let frame = r.render(0, 0.0, 0.0).unwrap();
        let reference = r.render_reference(0).unwrap();
        assert!(max_diff(&frame.image, &reference.image) < 1e-5);
    }

    /// Whatever a renderer kept from earlier steps (images, frames), a step's frame is the
    /// frame of a renderer that kept nothing, bit for bit; on an odd image size (partial tiles).
    #[test]
    fn warm_cache_gives_the_same_pixels_as_a_cold_one() {
        let (tree, series) = setup_moving([40, 24, 20], 16, 24);
        for (ts, tt) in [(0.01, 0.05), (0.0, 0.02)] {
            let warm =
                Renderer::new(tree.clone(), series.clone(), settings(&tree, None, 30.0, false), 1 << 28, None).unwrap();
            let mut reused = 0;
            for t in 0..16 {
                let a = warm.render(t, ts, tt).unwrap();
                let cold =
                    Renderer::new(tree.clone(), series.clone(), settings(&tree, None, 30.0, false), 1 << 28, None)
                        .unwrap();
                let b = cold.render(t, ts, tt).unwrap();
                assert_eq!(a.image, b.image, "step {t}, tolerances {ts} {tt}");
                reused += a.stats.images_reused;
            }
            assert!(reused > 0, "no image reused");
        }
    }

    /// A frame that may reuse images and whose selection has not changed is the one made
    /// before, bit for bit, rendering nothing, and is kept from its second time on; the first
    /// is the frame of tolerance 0.
    #[test]
    fn a_kept_frame_is_the_frame_made_before() {
        let (tree, series) = setup([20, 12, 10], 5);
        for (fov, mode) in [(None, Mode::Composite), (Some(30.0), Mode::Mip)] {
            let s = RenderSettings { mode, ..settings(&tree, fov, 30.0, true) };
            let exact = Renderer::new(tree.clone(), series.clone(), s.clone(), 1 << 28, None).unwrap();
            let kept = Renderer::new(tree.clone(), series.clone(), s, 1 << 28, None).unwrap();
            for t in 0..5 {
                // A temporal tolerance no error reaches: the same items as tolerance 0.
                let (flat, by_subtree) = (exact.render(t, 0.0, 0.0).unwrap(), kept.render(t, 0.0, 1e-30).unwrap());
                assert_eq!(flat.stats.images_rendered, by_subtree.stats.images_rendered);
                assert_eq!(flat.image, by_subtree.image, "step {t}, {mode:?}");
                // The second time the selection is composited, its frame is kept (one entry
                // more in the cache); the third time it is that frame.
                let entries = kept.cache_usage().2;
                let again = kept.render(t, 0.0, 1e-30).unwrap();
                assert_eq!(again.image, by_subtree.image);
                assert_eq!((again.stats.images_rendered, again.stats.samples), (0, 0));
                assert_eq!(kept.cache_usage().2, entries + 1, "the frame kept");
                let third = kept.render(t, 0.0, 1e-30).unwrap();
                assert_eq!(third.image, by_subtree.image);
                assert_eq!(kept.cache_usage().2, entries + 1);
            }
        }
    }

    #[test]
    fn prefetch_reads_ahead_without_changing_pixels() {
        let (tree, series) = setup([20, 12, 10], 5);
        let s = settings(&tree, None, 30.0, false);
        let plain = Renderer::new(tree.clone(), series.clone(), s.clone(), 1 << 28, None).unwrap();
        let mut ahead = Renderer::new(tree.clone(), series.clone(), s, 1 << 28, None).unwrap();
        ahead.set_prefetch(true);
        for t in 0..5 {
            assert_eq!(plain.render(t, 0.0, 0.0).unwrap().image, ahead.render(t, 0.0, 0.0).unwrap().image);
        }
        // Joining the thread makes the count final.
        let prefetched = ahead.bricks_prefetched();
        ahead.set_prefetch(false);
        assert!(prefetched > 0);
    }

    #[test]
    fn prefetch_reads_nothing_ahead_that_the_budget_cannot_keep() {
        // A budget of a few bricks: a step's bricks never fit beside the frame on screen, so
        // reading them ahead would only read every brick twice.
        let (tree, series) = setup([20, 12, 10], 5);
        let s = settings(&tree, None, 30.0, false);
        let budget = 3 * 11 * 11 * 11 * 4;
        let plain = Renderer::new(tree.clone(), series.clone(), s.clone(), budget, None).unwrap();
        let mut ahead = Renderer::new(tree.clone(), series.clone(), s, budget, None).unwrap();
        ahead.set_prefetch(true);
        let (mut read, mut read_ahead) = (0, 0);
        for t in 0..5 {
            let (a, b) = (plain.render(t, 0.0, 0.0).unwrap(), ahead.render(t, 0.0, 0.0).unwrap());
            assert_eq!(a.image, b.image);
            (read, read_ahead) = (read + a.stats.bricks_loaded, read_ahead + b.stats.bricks_loaded);
        }
        let prefetched = ahead.bricks_prefetched();
        ahead.set_prefetch(false);
        assert_eq!((prefetched, read_ahead), (0, read));
    }

    #[test]
    fn serial_equals_parallel() {
        let (tree, series) = setup([20, 12, 10], 2);
        let s = settings(&tree, Some(30.0), 60.0, true);
        let serial = Renderer::new(tree.clone(), series.clone(), s.clone(), 1 << 28, Some(1)).unwrap();
        let parallel = Renderer::new(tree.clone(), series.clone(), s, 1 << 28, Some(3)).unwrap();
        assert_eq!(serial.render(1, 0.0, 0.0).unwrap().image, parallel.render(1, 0.0, 0.0).unwrap().image);
    }
}
