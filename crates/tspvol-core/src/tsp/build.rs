//! Building a tree, the same way in memory and into a store (`Builder`): each step is checked
//! and cut into padded leaf bricks as it comes, parallel over bricks; then one pass over each
//! leaf's bricks, parallel over leaves, and an upward aggregation of the per-leaf moments give
//! the statistics (no voxel is read twice).
//!
//! Per leaf, the time tree is walked in postorder. A step's voxels start per-voxel moments
//! (mean = value, M2 = 0); an inner span merges its two children's per-voxel moments with Chan's
//! formulas, which gives every voxel's mean and deviation over the span and so the temporal error
//! sum. Spatial moments per span are the merge of the per-step brick moments. At most one
//! per-voxel moment array per level of the time tree is alive, so memory per worker is
//! O(brick voxels * log T) whatever the number of steps.
//!
//! NaN marks a missing voxel (DESIGN.md): moments are over the finite voxels; a (node, span)
//! with no finite voxel is empty (mean, min, max NaN, both errors 0); one with both finite and
//! missing voxels has spatial error +inf. Per voxel the count of finite steps is kept beside its
//! moments: a voxel missing at every step of a span is left out of the temporal error, one
//! missing at some steps only makes it +inf. Without missing voxels every count is the span's
//! length and the arithmetic is what it was without counts.

use std::sync::atomic::{AtomicUsize, Ordering};

use rayon::prelude::*;

use super::octree::TreeSize;
use super::summary::{bins_for_brick, Lattice, LeafSummary, LeafTables, Summary};
use super::{Metric, Octree, SpanStats, TimeTree, Tree};
use crate::brick::{Brick, BrickSink, BrickSource, Layout, MemoryBricks, GHOST_HI, GHOST_LO};
use crate::cancel::Cancel;
use crate::error::{Error, Result};
use crate::stats::{merge_in_place, Moments};
use crate::volume::series::scan_values;
use crate::volume::{Grid, StepSource, StepView};

#[derive(Clone, Copy, Debug)]
pub struct BuildOptions {
    pub brick: usize,
    pub metric: Metric,
}

impl Default for BuildOptions {
    fn default() -> Self {
        BuildOptions { brick: 32, metric: Metric::Range }
    }
}

/// Called with (leaves done, leaves in all) as the build progresses, from any worker thread.
pub type Progress<'a> = &'a (dyn Fn(usize, usize) + Sync);

/// The one way a tree is built, in memory or into a store: the steps come in one at a time
/// (`write_step`), each is checked and cut into padded bricks that go to a sink, and
/// `finish` computes the statistics from the bricks alone. So the input is never held whole,
/// and memory and stores get the same bricks and the same statistics.
pub struct Builder {
    grid: Grid,
    steps: usize,
    options: BuildOptions,
    octree: Octree,
    layout: Layout,
    written: Vec<bool>,
    value_range: [f32; 2],
    /// Read before each leaf of a step and of the statistics: once set, the build stops with
    /// `Error::Interrupted` (a step it stops in counts as not written).
    cancel: Cancel,
}

impl Builder {
    pub fn new(grid: Grid, steps: usize, options: BuildOptions) -> Result<Builder> {
        if steps == 0 {
            return Err(Error::Shape("the series has no time steps (T = 0)".into()));
        }
        // Before anything of the tree's size is allocated.
        TreeSize::check(grid.dims, options.brick, steps)?;
        let octree = Octree::build(grid.dims, options.brick)?;
        let layout = octree.layout();
        Ok(Builder {
            grid,
            steps,
            options,
            octree,
            layout,
            written: vec![false; steps],
            value_range: [f32::INFINITY, f32::NEG_INFINITY],
            cancel: Cancel::new(),
        })
    }

    /// The token that stops this build's `write_step` and `finish` once set.
    pub fn set_cancel(&mut self, cancel: Cancel) {
        self.cancel = cancel;
    }

    pub fn cancel(&self) -> &Cancel {
        &self.cancel
    }

    pub fn grid(&self) -> &Grid {
        &self.grid
    }

    pub fn steps(&self) -> usize {
        self.steps
    }

    pub fn options(&self) -> BuildOptions {
        self.options
    }

    pub fn layout(&self) -> &Layout {
        &self.layout
    }

    /// The finite range of the steps written so far (low above high while none had a finite
    /// voxel).
    pub fn value_range(&self) -> [f32; 2] {
        self.value_range
    }

    /// Checks step `t` (`nz * ny * nx` values, x fastest; finite or NaN), cuts it into
    /// the padded brick of every leaf, parallel over leaves, and puts them into `sink`.
    pub fn write_step(&mut self, t: usize, values: &[f32], sink: &dyn BrickSink) -> Result<()> {
        if t >= self.steps {
            return Err(Error::StepOutOfRange { step: t as i64, steps: self.steps });
        }
        if self.written[t] {
            return Err(Error::parameter("build", format!("step {t} was written already")));
        }
        if values.len() != self.grid.voxels() {
            return Err(Error::Shape(format!(
                "step {t} holds {} values, the grid {:?} (x, y, z) needs {}",
                values.len(),
                self.grid.dims,
                self.grid.voxels()
            )));
        }
        self.cancel.check()?;
        let [lo, hi] = scan_values(values, t, self.grid.dims)?;
        let view = StepView { grid: &self.grid, step: t, data: values };
        let cancel = &self.cancel;
        self.layout.leaves.par_iter().enumerate().try_for_each(|(leaf, own)| {
            cancel.check()?;
            sink.put(leaf, t, Brick::cut(&view, t, own)?)
        })?;
        self.value_range = [self.value_range[0].min(lo), self.value_range[1].max(hi)];
        self.written[t] = true;
        Ok(())
    }

    /// The tree, its statistics computed from the bricks that `source` gives back (the ones
    /// put into the sink): one pass over each leaf's bricks, parallel over leaves, then the
    /// upward aggregation.
    pub fn finish(self, source: &dyn BrickSource, progress: Progress) -> Result<Tree> {
        if let Some(t) = self.written.iter().position(|w| !w) {
            return Err(Error::parameter("build", format!("step {t} of {} was never written", self.steps)));
        }
        if source.layout() != &self.layout || source.steps() != self.steps {
            return Err(Error::Shape("the brick source does not hold the bricks of this build".into()));
        }
        // Every voxel missing: no range (NaN), and the range metric's denominator is 0.
        let value_range = if self.value_range[0] <= self.value_range[1] { self.value_range } else { [f32::NAN; 2] };
        statistics(source, self.octree, value_range, self.options, progress, &self.cancel)
    }
}

/// A build that keeps its bricks in memory (`MemoryBricks`): the tree's only copy of its
/// voxels, cut step by step from the caller's buffers.
pub struct MemoryWriter {
    builder: Builder,
    bricks: MemoryBricks,
}

impl MemoryWriter {
    /// Refuses, before holding anything, a series whose padded bricks would not fit in this
    /// machine's memory: such a series is built into a store.
    pub fn new(grid: Grid, steps: usize, options: BuildOptions) -> Result<MemoryWriter> {
        super::octree::check_brick(options.brick)?;
        // The leaves tile the grid on a lattice, so the padded voxels of a step are the product
        // over the axes of (n + ghosts per brick x bricks along the axis): known before the
        // octree is built.
        let per_step: u128 =
            grid.dims.iter().map(|&n| (n + (GHOST_LO + GHOST_HI) * n.div_ceil(options.brick)) as u128).product();
        let bytes = per_step * (steps as u128) * 4;
        if let Some(memory) = physical_memory() {
            if bytes > memory as u128 {
                return Err(Error::parameter(
                    "path",
                    format!(
                        "a tree in memory would hold {:.1} GB of padded bricks, more than this machine's {:.1} GB; \
                         give a path to build a store",
                        bytes as f64 / 1e9,
                        memory as f64 / 1e9
                    ),
                ));
            }
        }
        let builder = Builder::new(grid.clone(), steps, options)?;
        let bricks = MemoryBricks::new(grid, steps, builder.layout().clone())?;
        Ok(MemoryWriter { builder, bricks })
    }

    pub fn grid(&self) -> &Grid {
        self.builder.grid()
    }

    pub fn write_step(&mut self, t: usize, values: &[f32]) -> Result<()> {
        self.builder.write_step(t, values, &self.bricks)
    }

    /// The token that stops `write_step` and `finish` once set (`Builder::set_cancel`).
    pub fn set_cancel(&mut self, cancel: Cancel) {
        self.builder.set_cancel(cancel);
    }

    pub fn finish(self, progress: Progress) -> Result<(Tree, MemoryBricks)> {
        let tree = self.builder.finish(&self.bricks, progress)?;
        Ok((tree, self.bricks))
    }
}

/// Bytes of physical memory, where the system tells.
fn physical_memory() -> Option<u64> {
    #[cfg(unix)]
    {
        // SAFETY: sysconf reads system constants; it touches no memory of ours.
        let (pages, size) = unsafe { (libc::sysconf(libc::_SC_PHYS_PAGES), libc::sysconf(libc::_SC_PAGESIZE)) };
        (pages > 0 && size > 0).then(|| pages as u64 * size as u64)
    }
    #[cfg(not(unix))]
    {
        None
    }
}

/// Builds a tree in memory from any step source, one step at a time.
pub fn build(source: &dyn StepSource, options: BuildOptions, progress: Progress) -> Result<(Tree, MemoryBricks)> {
    let grid = source.grid().clone();
    let mut writer = MemoryWriter::new(grid.clone(), source.steps(), options)?;
    let mut values = vec![0.0; grid.voxels()];
    for t in 0..source.steps() {
        source.read_clamped(t, [0; 3], grid.dims, &mut values)?;
        writer.write_step(t, &values)?;
    }
    writer.finish(progress)
}

/// The denominator of the `range` metric for a series' value range (0 when no voxel is finite).
pub fn metric_range(value_range: [f32; 2]) -> f64 {
    if value_range[0] <= value_range[1] {
        value_range[1] as f64 - value_range[0] as f64
    } else {
        0.0
    }
}

/// The statistics of every (node, span), from the bricks alone once the series' value range
/// is known: the per-leaf pass over every leaf (parallel over leaves), then the upward merge.
fn statistics(
    source: &dyn BrickSource,
    octree: Octree,
    value_range: [f32; 2],
    options: BuildOptions,
    progress: Progress,
    cancel: &Cancel,
) -> Result<Tree> {
    let time = TimeTree::new(source.steps());
    let done = AtomicUsize::new(0);
    let total = octree.leaves.len();
    let leaves: Vec<LeafStats> = (0..total)
        .into_par_iter()
        .map(|leaf| {
            cancel.check()?;
            let result = leaf_statistics(source, leaf, options, value_range, &time);
            progress(done.fetch_add(1, Ordering::Relaxed) + 1, total);
            result
        })
        .collect::<Result<_>>()?;
    merge_statistics(source.grid().clone(), source.steps(), octree, leaves, value_range, options)
}

/// The statistics of one leaf over every span of `time`, from its bricks in `source`: the unit
/// of work of a build spread over processes (`merge_statistics` puts the leaves together).
/// `value_range` is the whole series' (the `range` metric's denominator).
pub fn leaf_statistics(
    source: &dyn BrickSource,
    leaf: usize,
    options: BuildOptions,
    value_range: [f32; 2],
    time: &TimeTree,
) -> Result<LeafStats> {
    let own = source.layout().leaf(leaf)?.own_dims();
    if time.span(0).steps() != source.steps() {
        return Err(Error::Shape("the time tree does not span the brick source's steps".into()));
    }
    let summary = LeafSummary::new(bins_for_brick(options.brick), Lattice::new(value_range), time, own);
    LeafPass::new(source, leaf, options.metric, metric_range(value_range), time, summary).run()
}

/// The tree from the statistics of every leaf (`leaf_statistics`, in leaf order): the upward
/// Chan merge of the moments and the sums of the temporal errors, then the errors per
/// (node, span). The same arithmetic in the same order wherever the leaves were computed.
pub fn merge_statistics(
    grid: Grid,
    steps: usize,
    octree: Octree,
    leaves: Vec<LeafStats>,
    value_range: [f32; 2],
    options: BuildOptions,
) -> Result<Tree> {
    let range = metric_range(value_range);
    let time = TimeTree::new(steps);
    let total = octree.leaves.len();
    let spans = time.len();
    let (bins, lattice) = (bins_for_brick(options.brick), Lattice::new(value_range));
    if leaves.len() != total || leaves.iter().any(|l| !l.fits(spans, steps, bins)) {
        return Err(Error::Shape(format!(
            "the leaf statistics do not fit the tree: {} leaves given, the tree has {total} of {spans} spans and \
             {steps} steps",
            leaves.len()
        )));
    }
    // Every voxel missing: no range (NaN), and the range metric's denominator is 0.
    let value_range = if value_range[0] <= value_range[1] { value_range } else { [f32::NAN; 2] };

    let nodes = octree.nodes.len();
    let mut moments = vec![Moments::EMPTY; nodes * spans];
    let mut temporal_sum = vec![0.0f64; nodes * spans];
    let mut temporal_voxels = vec![0.0f64; nodes * spans];
    let mut padded_range = vec![[0.0f32; 2]; total * steps];
    let mut summaries = Vec::with_capacity(total);
    for (leaf, stats) in leaves.into_iter().enumerate() {
        summaries.push(stats.summary);
        let id = octree.leaves[leaf] as usize;
        moments[id * spans..(id + 1) * spans].copy_from_slice(&stats.moments);
        temporal_sum[id * spans..(id + 1) * spans].copy_from_slice(&stats.temporal_sum);
        temporal_voxels[id * spans..(id + 1) * spans].copy_from_slice(&stats.temporal_voxels);
        padded_range[leaf * steps..(leaf + 1) * steps].copy_from_slice(&stats.padded_range);
    }
    // Children have larger ids than their parent, so a reverse sweep sees children first.
    for id in (0..nodes).rev() {
        let node = &octree.nodes[id];
        for child in node.children() {
            for s in 0..spans {
                moments[id * spans + s] = moments[id * spans + s].merge(&moments[child * spans + s]);
                temporal_sum[id * spans + s] += temporal_sum[child * spans + s];
                temporal_voxels[id * spans + s] += temporal_voxels[child * spans + s];
            }
        }
    }

    let summary = Summary::assemble(bins, lattice, &time, summaries);
    let stats = (0..nodes * spans)
        .map(|i| {
            let m = &moments[i];
            if m.count == 0.0 {
                return SpanStats::EMPTY;
            }
            let values = octree.nodes[i / spans].voxels() as f64 * time.span(i % spans).steps() as f64;
            SpanStats {
                mean: m.mean,
                // A MEAN item would paint the missing voxels.
                spatial_error: if m.count < values {
                    f64::INFINITY
                } else {
                    options.metric.error(m.std(), m.mean, range)
                },
                // +inf when a voxel is missing at some steps only, even when no voxel is
                // present at every step (a brick missing at one step of the span).
                temporal_error: if temporal_sum[i] == f64::INFINITY {
                    f64::INFINITY
                } else if temporal_voxels[i] == 0.0 {
                    0.0
                } else {
                    temporal_sum[i] / temporal_voxels[i]
                },
                min: m.min,
                max: m.max,
            }
        })
        .collect();

    Ok(Tree {
        grid,
        steps,
        brick: options.brick,
        metric: options.metric,
        octree,
        time,
        stats,
        padded_range,
        value_range,
        summary: Some(summary),
    })
}

/// One leaf's statistics over every span (preorder), as `leaf_statistics` computes them.
#[derive(Clone, Debug, PartialEq)]
pub struct LeafStats {
    pub moments: Vec<Moments>,
    /// Per span: the sum of the per-voxel temporal errors and the number of voxels in it
    /// (those finite at every step of the span).
    pub temporal_sum: Vec<f64>,
    pub temporal_voxels: Vec<f64>,
    /// Per step: the finite range of the padded brick.
    pub padded_range: Vec<[f32; 2]>,
    /// The leaf's rows of the value summaries' tables.
    pub summary: LeafTables,
}

impl LeafStats {
    fn fits(&self, spans: usize, steps: usize, bins: usize) -> bool {
        let t = &self.summary;
        self.moments.len() == spans
            && self.temporal_sum.len() == spans
            && self.temporal_voxels.len() == spans
            && self.padded_range.len() == steps
            && [t.place.len(), t.counts.len(), t.deviation.len(), t.lines.len()] == LeafTables::lengths(bins, steps)
    }

    /// Values per span in `to_values`: the five moments, the temporal sum and voxel count.
    const PER_SPAN: usize = 7;

    /// The statistics as one float64 array (every value exactly; for sending to another
    /// process): per span count, mean, m2, min, max, temporal sum, temporal voxels; then per
    /// step the padded range; then the summary's bins per (leaf, span) and its four tables.
    pub fn to_values(&self) -> Vec<f64> {
        let t = &self.summary;
        let mut out = Vec::with_capacity(
            self.moments.len() * Self::PER_SPAN
                + self.padded_range.len() * 2
                + 1
                + t.place.len()
                + t.counts.len()
                + t.deviation.len()
                + t.lines.len(),
        );
        for (s, m) in self.moments.iter().enumerate() {
            out.extend([m.count, m.mean, m.m2, m.min, m.max, self.temporal_sum[s], self.temporal_voxels[s]]);
        }
        out.extend(self.padded_range.iter().flat_map(|r| r.map(|v| v as f64)));
        let bins = t.counts.len() / self.moments.len().max(1) - 1;
        out.push(bins as f64);
        out.extend(t.place.iter().map(|&v| v as f64));
        out.extend(t.counts.iter().map(|&v| v as f64));
        out.extend(t.deviation.iter().map(|&v| v as f64));
        out.extend(t.lines.iter().map(|&v| v as f64));
        out
    }

    /// The statistics of `to_values` for a series of `steps` steps.
    pub fn from_values(values: &[f64], steps: usize) -> Result<LeafStats> {
        let misfit =
            || Error::Shape(format!("leaf statistics of {} values do not fit a series of {steps} steps", values.len()));
        if steps == 0 {
            return Err(misfit());
        }
        let spans = 2 * steps - 1;
        let fixed = spans * Self::PER_SPAN + steps * 2;
        let bins = match values.get(fixed) {
            Some(&b) if b >= 1.0 && b <= 1024.0 && b.fract() == 0.0 => b as usize,
            _ => return Err(misfit()),
        };
        let lengths = LeafTables::lengths(bins, steps);
        if values.len() != fixed + 1 + lengths.iter().sum::<usize>() {
            return Err(misfit());
        }
        let (per_span, rest) = values.split_at(spans * Self::PER_SPAN);
        let (ranges, rest) = rest.split_at(steps * 2);
        let rest = &rest[1..];
        let (place, rest) = rest.split_at(lengths[0]);
        let (counts, rest) = rest.split_at(lengths[1]);
        let (deviation, lines) = rest.split_at(lengths[2]);
        // Each entry an integer of its table's type, else the values were not `to_values`'.
        let whole = |v: &[f64], max: f64| v.iter().all(|&x| x >= 0.0 && x <= max && x.fract() == 0.0);
        if !(whole(place, u32::MAX as f64)
            && whole(counts, u16::MAX as f64)
            && whole(deviation, u16::MAX as f64)
            && whole(lines, u8::MAX as f64))
        {
            return Err(misfit());
        }
        let summary = LeafTables {
            place: place.iter().map(|&v| v as u32).collect(),
            counts: counts.iter().map(|&v| v as u16).collect(),
            deviation: deviation.iter().map(|&v| v as u16).collect(),
            lines: lines.iter().map(|&v| v as u8).collect(),
        };
        let rows = per_span.chunks_exact(Self::PER_SPAN);
        Ok(LeafStats {
            moments: rows
                .clone()
                .map(|r| Moments { count: r[0], mean: r[1], m2: r[2], min: r[3], max: r[4] })
                .collect(),
            temporal_sum: rows.clone().map(|r| r[5]).collect(),
            temporal_voxels: rows.map(|r| r[6]).collect(),
            padded_range: ranges.chunks_exact(2).map(|r| [r[0] as f32, r[1] as f32]).collect(),
            summary,
        })
    }
}
/// Per-voxel moments over a span: means, M2s and counts of finite steps, one entry per own voxel.
struct VoxelMoments {
    mean: Vec<f64>,
    m2: Vec<f64>,
    count: Vec<f64>,
}

struct LeafPass<'a> {
    source: &'a dyn BrickSource,
    leaf: usize,
    own: [usize; 3],
    metric: Metric,
    range: f64,
    time: &'a TimeTree,
    out: LeafStats,
    summary: LeafSummary,
    spare: Vec<VoxelMoments>,
}

impl<'a> LeafPass<'a> {
    fn new(
        source: &'a dyn BrickSource,
        leaf: usize,
        metric: Metric,
        range: f64,
        time: &'a TimeTree,
        summary: LeafSummary,
    ) -> Self {
        let out = LeafStats {
            moments: vec![Moments::EMPTY; time.len()],
            temporal_sum: vec![0.0; time.len()],
            temporal_voxels: vec![0.0; time.len()],
            padded_range: vec![[0.0; 2]; source.steps()],
            summary: LeafTables::default(),
        };
        let own = source.layout().leaves[leaf].own_dims();
        LeafPass { source, leaf, own, metric, range, time, out, summary, spare: Vec::new() }
    }

    fn run(mut self) -> Result<LeafStats> {
        self.span(0)?;
        self.out.summary = self.summary.into_tables();
        Ok(self.out)
    }

    fn take_buffer(&mut self, n: usize) -> VoxelMoments {
        self.spare.pop().unwrap_or_else(|| VoxelMoments { mean: vec![0.0; n], m2: vec![0.0; n], count: vec![0.0; n] })
    }

    fn span(&mut self, s: usize) -> Result<VoxelMoments> {
        let span = self.time.span(s);
        let Some((left, right)) = self.time.children(s) else {
            return self.step(s, span.a as usize);
        };
        let mut acc = self.span(left)?;
        let other = self.span(right)?;
        let n = self.time.span(s).steps() as f64;
        let mut temporal_sum = 0.0;
        let mut temporal_voxels = 0.0;
        for i in 0..acc.mean.len() {
            // Chan's merge with each side's count of finite steps (the spans' lengths when no
            // voxel is missing, and then the same arithmetic as with the lengths).
            merge_in_place(
                (&mut acc.count[i], &mut acc.mean[i], &mut acc.m2[i]),
                (other.count[i], other.mean[i], other.m2[i]),
            );
            let c = acc.count[i];
            if c == n {
                let std = (acc.m2[i] / n).max(0.0).sqrt();
                temporal_sum += self.metric.error(std, acc.mean[i], self.range);
                temporal_voxels += 1.0;
            } else if c > 0.0 {
                temporal_sum = f64::INFINITY; // missing at some steps of the span only
            }
        }
        self.spare.push(other);
        self.out.temporal_sum[s] = temporal_sum;
        self.out.temporal_voxels[s] = temporal_voxels;
        self.out.moments[s] = self.out.moments[left].merge(&self.out.moments[right]);
        let m = self.out.moments[s];
        self.summary.span(s, (left, right), span.steps(), &m, &acc.mean, &acc.m2, &acc.count);
        Ok(acc)
    }

    /// Reads one step of the padded brick; starts the per-voxel moments of its own voxels.
    fn step(&mut self, s: usize, t: usize) -> Result<VoxelMoments> {
        let (brick, _) = self.source.brick(self.leaf, t)?;
        // Over the finite voxels (f32::min and max ignore NaN); NaN when every one is missing.
        let padded = brick.data.iter().fold([f32::INFINITY, f32::NEG_INFINITY], |[lo, hi], &v| [lo.min(v), hi.max(v)]);
        self.out.padded_range[t] = if padded[0] <= padded[1] { padded } else { [f32::NAN; 2] };
        let own = self.own;
        let mut moments = self.take_buffer(own.iter().product());
        let [px, py, _] = brick.dims;
        let [ox, oy, oz] = Layout::OWN_OFFSET;
        let mut o = 0;
        let mut finite = 0.0;
        for k in 0..own[2] {
            for j in 0..own[1] {
                let row = ((k + oz) * py + j + oy) * px + ox;
                for &v in &brick.data[row..row + own[0]] {
                    let present = !v.is_nan();
                    moments.mean[o] = if present { v as f64 } else { 0.0 };
                    moments.count[o] = if present { 1.0 } else { 0.0 };
                    finite += moments.count[o];
                    o += 1;
                }
            }
        }
        moments.m2.iter_mut().for_each(|m| *m = 0.0);
        self.out.moments[s] =
            Moments::of(
                moments.mean.iter().zip(&moments.count).map(|(&v, &c)| if c > 0.0 { v as f32 } else { f32::NAN }),
            );
        self.out.temporal_sum[s] = 0.0;
        self.out.temporal_voxels[s] = finite;
        let m = self.out.moments[s];
        self.summary.step(s, &moments.mean, &moments.count, &m);
        Ok(moments)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::volume::{Grid, MemorySeries};

    fn series(dims: [usize; 3], steps: usize, f: impl Fn(usize, usize, usize, usize) -> f32) -> MemorySeries {
        let mut data = Vec::new();
        for t in 0..steps {
            for z in 0..dims[2] {
                for y in 0..dims[1] {
                    for x in 0..dims[0] {
                        data.push(f(t, x, y, z));
                    }
                }
            }
        }
        MemorySeries::new(Grid::new(dims, [1.0; 3], [0.0; 3]).unwrap(), steps, data).unwrap()
    }

    /// Brute force over the raw voxels of a node and span.
    fn brute(
        s: &MemorySeries,
        lo: [usize; 3],
        hi: [usize; 3],
        a: usize,
        b: usize,
        metric: Metric,
        range: f64,
    ) -> SpanStats {
        let [nx, ny, _] = s.grid().dims;
        let mut all = Vec::new();
        let mut temporal = 0.0;
        let mut voxels = 0.0;
        for z in lo[2]..hi[2] {
            for y in lo[1]..hi[1] {
                for x in lo[0]..hi[0] {
                    let series: Vec<f64> = (a..=b).map(|t| s.step(t)[(z * ny + y) * nx + x] as f64).collect();
                    let m = series.iter().sum::<f64>() / series.len() as f64;
                    let sd = (series.iter().map(|v| (v - m).powi(2)).sum::<f64>() / series.len() as f64).sqrt();
                    temporal += metric.error(sd, m, range);
                    voxels += 1.0;
                    all.extend(series);
                }
            }
        }
        let m = all.iter().sum::<f64>() / all.len() as f64;
        let sd = (all.iter().map(|v| (v - m).powi(2)).sum::<f64>() / all.len() as f64).sqrt();
        SpanStats {
            mean: m,
            spatial_error: metric.error(sd, m, range),
            temporal_error: temporal / voxels,
            min: all.iter().cloned().fold(f64::INFINITY, f64::min),
            max: all.iter().cloned().fold(f64::NEG_INFINITY, f64::max),
        }
    }

    #[test]
    fn statistics_equal_brute_force_for_both_metrics() {
        let s = series([19, 11, 10], 5, |t, x, y, z| {
            1.0 + ((x * 7 + y * 13 + z * 3 + t * 5) % 17) as f32 * 0.1 + if x > 9 { t as f32 * 0.01 } else { 0.0 }
        });
        for metric in [Metric::Range, Metric::Cov] {
            let (tree, _) = build(&s, BuildOptions { brick: 8, metric }, &|_, _| {}).unwrap();
            let range = (tree.value_range[1] - tree.value_range[0]) as f64;
            for (id, node) in tree.octree.nodes.iter().enumerate() {
                for (si, span) in tree.time.spans().iter().enumerate() {
                    let want = brute(&s, node.lo, node.hi, span.a as usize, span.b as usize, metric, range);
                    let got = tree.stat(id, si);
                    let close = |x: f64, y: f64| (x - y).abs() <= 1e-9 * y.abs().max(1e-300) + 1e-12;
                    assert!(close(got.mean, want.mean), "{metric:?} node {id} span {span:?}");
                    assert!(close(got.spatial_error, want.spatial_error));
                    assert!(close(got.temporal_error, want.temporal_error));
                    assert_eq!((got.min, got.max), (want.min, want.max));
                }
            }
        }
    }

    #[test]
    fn constant_and_static_regions_have_zero_error() {
        let s = series([20, 9, 9], 4, |t, x, _, _| if x < 8 { 2.5 } else { 1.0 + t as f32 * 0.5 });
        let (tree, _) = build(&s, BuildOptions { brick: 8, metric: Metric::Cov }, &|_, _| {}).unwrap();
        let first_leaf = tree.octree.leaves[0] as usize;
        for si in 0..tree.time.len() {
            let st = tree.stat(first_leaf, si);
            assert_eq!((st.spatial_error, st.temporal_error, st.mean), (0.0, 0.0, 2.5));
        }
    }

    #[test]
    fn infinite_input_names_step_and_voxel() {
        for bad in [f32::INFINITY, f32::NEG_INFINITY] {
            let s = series([5, 4, 3], 3, |t, x, y, z| match (t, x, y, z) {
                (2, 3, 1, 2) => bad,
                (1, 0, 0, 0) => f32::NAN, // a missing voxel is a value
                _ => 1.0,
            });
            match build(&s, BuildOptions::default(), &|_, _| {}) {
                Err(crate::Error::NonFinite { at, .. }) => {
                    assert_eq!((at.step, at.z, at.y, at.x), (2, 2, 1, 3));
                }
                other => panic!("expected a non-finite error, got {:?}", other.err()),
            }
        }
    }

    /// DESIGN.md's rules for missing voxels, by brute force over the raw voxels.
    fn brute_missing(s: &MemorySeries, lo: [usize; 3], hi: [usize; 3], a: usize, b: usize, range: f64) -> SpanStats {
        let [nx, ny, _] = s.grid().dims;
        let (mut all, mut values, mut temporal, mut counted, mut partly) = (Vec::new(), 0, 0.0, 0.0, false);
        for z in lo[2]..hi[2] {
            for y in lo[1]..hi[1] {
                for x in lo[0]..hi[0] {
                    let series: Vec<f64> =
                        (a..=b).map(|t| s.step(t)[(z * ny + y) * nx + x] as f64).filter(|v| !v.is_nan()).collect();
                    values += b - a + 1;
                    if series.len() == b - a + 1 {
                        let m = series.iter().sum::<f64>() / series.len() as f64;
                        let sd = (series.iter().map(|v| (v - m).powi(2)).sum::<f64>() / series.len() as f64).sqrt();
                        temporal += Metric::Range.error(sd, m, range);
                        counted += 1.0;
                    } else if !series.is_empty() {
                        partly = true;
                    }
                    all.extend(series);
                }
            }
        }
        if all.is_empty() {
            return SpanStats::EMPTY;
        }
        let m = all.iter().sum::<f64>() / all.len() as f64;
        let sd = (all.iter().map(|v| (v - m).powi(2)).sum::<f64>() / all.len() as f64).sqrt();
        SpanStats {
            mean: m,
            spatial_error: if all.len() < values { f64::INFINITY } else { Metric::Range.error(sd, m, range) },
            temporal_error: if partly {
                f64::INFINITY
            } else if counted == 0.0 {
                0.0
            } else {
                temporal / counted
            },
            min: all.iter().cloned().fold(f64::INFINITY, f64::min),
            max: all.iter().cloned().fold(f64::NEG_INFINITY, f64::max),
        }
    }

    #[test]
    fn missing_voxels_follow_the_rules_in_every_node_and_span() {
        // A land mask over whole bricks (x < 8, y < 8), part of a brick (z == 9), and a region
        // that is missing at some steps only (x >= 16 and t odd, in one corner: whole bricks,
        // so that no voxel of theirs is present at every step of a span).
        let s = series([19, 11, 10], 5, |t, x, y, z| {
            let missing = (x < 8 && y < 8) || (z == 9 && x > 10) || (x >= 16 && y >= 8 && t % 2 == 1);
            if missing {
                f32::NAN
            } else {
                1.0 + ((x * 7 + y * 13 + z * 3 + t * 5) % 17) as f32 * 0.1
            }
        });
        let (tree, _) = build(&s, BuildOptions { brick: 8, metric: Metric::Range }, &|_, _| {}).unwrap();
        let range = (tree.value_range[1] - tree.value_range[0]) as f64;
        let (mut empty, mut mixed) = (0, 0);
        for (id, node) in tree.octree.nodes.iter().enumerate() {
            for si in 0..tree.time.len() {
                let span = tree.time.span(si);
                let got = tree.stat(id, si);
                let want = brute_missing(&s, node.lo, node.hi, span.a as usize, span.b as usize, range);
                empty += got.is_empty() as usize;
                mixed += (got.spatial_error == f64::INFINITY) as usize;
                let same = |g: f64, w: f64| {
                    (g.is_nan() && w.is_nan()) || g == w || (w.is_finite() && (g - w).abs() <= 1e-12 * w.abs())
                };
                for (g, w, what) in [
                    (got.mean, want.mean, "mean"),
                    (got.spatial_error, want.spatial_error, "spatial"),
                    (got.temporal_error, want.temporal_error, "temporal"),
                    (got.min, want.min, "min"),
                    (got.max, want.max, "max"),
                ] {
                    assert!(same(g, w), "node {id} span [{}, {}] {what}: {g} vs {w}", span.a, span.b);
                }
            }
        }
        assert!(empty > 0 && mixed > 0, "the mask makes empty ({empty}) and mixed ({mixed}) nodes");
    }

    #[test]
    fn steps_come_in_any_order_once_each_and_all_of_them() {
        let s = series([19, 11, 10], 4, |t, x, y, z| ((x * 3 + y * 5 + z * 7 + t * 11) % 23) as f32 - 4.0);
        let options = BuildOptions { brick: 8, metric: Metric::Range };
        let (tree, bricks) = build(&s, options, &|_, _| {}).unwrap();
        let mut w = MemoryWriter::new(s.grid().clone(), 4, options).unwrap();
        for t in [2, 0, 3] {
            w.write_step(t, s.step(t)).unwrap();
        }
        assert!(matches!(w.write_step(4, s.step(0)), Err(Error::StepOutOfRange { step: 4, steps: 4 })));
        assert!(w.write_step(0, s.step(0)).unwrap_err().to_string().contains("step 0 was written already"));
        assert!(matches!(w.write_step(1, &s.step(1)[1..]), Err(Error::Shape(_))));
        let mut unfinished = MemoryWriter::new(s.grid().clone(), 4, options).unwrap();
        unfinished.write_step(0, s.step(0)).unwrap();
        let err = unfinished.finish(&|_, _| {}).err().expect("three steps are missing").to_string();
        assert!(err.contains("step 1 of 4 was never written"), "{err}");
        w.write_step(1, s.step(1)).unwrap();
        let (shuffled, held) = w.finish(&|_, _| {}).unwrap();
        assert_eq!(
            (shuffled.stats, shuffled.padded_range, shuffled.value_range),
            (tree.stats, tree.padded_range, tree.value_range)
        );
        for t in 0..4 {
            assert_eq!(held.step(t).unwrap(), s.step(t));
            assert_eq!(bricks.step(t).unwrap(), s.step(t));
        }
    }
}
