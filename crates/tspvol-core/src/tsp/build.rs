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

use std::sync::atomic::{AtomicUsize, Ordering};

use rayon::prelude::*;

use super::{Metric, Octree, SpanStats, TimeTree, Tree};
use crate::brick::{Brick, BrickSink, BrickSource, Layout, MemoryBricks};
use crate::error::{Error, Result};
use crate::stats::Moments;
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
}

impl Builder {
    pub fn new(grid: Grid, steps: usize, options: BuildOptions) -> Result<Builder> {
        if steps == 0 {
            return Err(Error::Shape("the series has no time steps (T = 0)".into()));
        }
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
        })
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

    /// Checks step `t` (`nz * ny * nx` values, x fastest; every value finite), cuts it into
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
        let [lo, hi] = scan_values(values, t, self.grid.dims)?;
        let view = StepView { grid: &self.grid, step: t, data: values };
        self.layout
            .leaves
            .par_iter()
            .enumerate()
            .try_for_each(|(leaf, own)| sink.put(leaf, t, Brick::cut(&view, t, own)?))?;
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
        statistics(source, self.octree, self.value_range, self.options, progress)
    }
}

/// A build that keeps its bricks in memory (`MemoryBricks`): the tree's only copy of its
/// voxels, cut step by step from the caller's buffers.
pub struct MemoryWriter {
    builder: Builder,
    bricks: MemoryBricks,
}

impl MemoryWriter {
    pub fn new(grid: Grid, steps: usize, options: BuildOptions) -> Result<MemoryWriter> {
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

    pub fn finish(self, progress: Progress) -> Result<(Tree, MemoryBricks)> {
        let tree = self.builder.finish(&self.bricks, progress)?;
        Ok((tree, self.bricks))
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

/// The statistics of every (node, span), from the bricks alone once the series' value range
/// is known.
fn statistics(
    source: &dyn BrickSource,
    octree: Octree,
    value_range: [f32; 2],
    options: BuildOptions,
    progress: Progress,
) -> Result<Tree> {
    let grid = source.grid().clone();
    let steps = source.steps();
    let range = value_range[1] as f64 - value_range[0] as f64;
    let time = TimeTree::new(steps);

    let done = AtomicUsize::new(0);
    let total = octree.leaves.len();
    let leaves: Vec<LeafStats> = octree
        .leaves
        .par_iter()
        .enumerate()
        .map(|(leaf, _)| {
            let result = LeafPass::new(source, leaf, options.metric, range, &time).run();
            progress(done.fetch_add(1, Ordering::Relaxed) + 1, total);
            result
        })
        .collect::<Result<_>>()?;

    let spans = time.len();
    let nodes = octree.nodes.len();
    let mut moments = vec![Moments::EMPTY; nodes * spans];
    let mut temporal_sum = vec![0.0f64; nodes * spans];
    let mut padded_range = vec![[0.0f32; 2]; total * steps];
    for (leaf, stats) in leaves.into_iter().enumerate() {
        let id = octree.leaves[leaf] as usize;
        moments[id * spans..(id + 1) * spans].copy_from_slice(&stats.moments);
        temporal_sum[id * spans..(id + 1) * spans].copy_from_slice(&stats.temporal_sum);
        padded_range[leaf * steps..(leaf + 1) * steps].copy_from_slice(&stats.padded_range);
    }
    // Children have larger ids than their parent, so a reverse sweep sees children first.
    for id in (0..nodes).rev() {
        let node = &octree.nodes[id];
        for child in node.children() {
            for s in 0..spans {
                moments[id * spans + s] = moments[id * spans + s].merge(&moments[child * spans + s]);
                temporal_sum[id * spans + s] += temporal_sum[child * spans + s];
            }
        }
    }

    let stats = (0..nodes * spans)
        .map(|i| {
            let m = &moments[i];
            let voxels = octree.nodes[i / spans].voxels() as f64;
            SpanStats {
                mean: m.mean,
                spatial_error: options.metric.error(m.std(), m.mean, range),
                temporal_error: temporal_sum[i] / voxels,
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
    })
}

struct LeafStats {
    moments: Vec<Moments>,
    temporal_sum: Vec<f64>,
    padded_range: Vec<[f32; 2]>,
}

/// Per-voxel moments over a span: means and M2s, one entry per own voxel.
struct VoxelMoments {
    mean: Vec<f64>,
    m2: Vec<f64>,
}

struct LeafPass<'a> {
    source: &'a dyn BrickSource,
    leaf: usize,
    own: [usize; 3],
    metric: Metric,
    range: f64,
    time: &'a TimeTree,
    out: LeafStats,
    spare: Vec<VoxelMoments>,
}

impl<'a> LeafPass<'a> {
    fn new(source: &'a dyn BrickSource, leaf: usize, metric: Metric, range: f64, time: &'a TimeTree) -> Self {
        let out = LeafStats {
            moments: vec![Moments::EMPTY; time.len()],
            temporal_sum: vec![0.0; time.len()],
            padded_range: vec![[0.0; 2]; source.steps()],
        };
        let own = source.layout().leaves[leaf].own_dims();
        LeafPass { source, leaf, own, metric, range, time, out, spare: Vec::new() }
    }

    fn run(mut self) -> Result<LeafStats> {
        self.span(0)?;
        Ok(self.out)
    }

    fn take_buffer(&mut self, n: usize) -> VoxelMoments {
        self.spare.pop().unwrap_or_else(|| VoxelMoments { mean: vec![0.0; n], m2: vec![0.0; n] })
    }

    fn span(&mut self, s: usize) -> Result<VoxelMoments> {
        let span = self.time.span(s);
        let Some((left, right)) = self.time.children(s) else {
            return self.step(s, span.a as usize);
        };
        let mut acc = self.span(left)?;
        let other = self.span(right)?;
        let (nl, nr) = (self.time.span(left).steps() as f64, self.time.span(right).steps() as f64);
        let n = nl + nr;
        let mut temporal_sum = 0.0;
        for i in 0..acc.mean.len() {
            let delta = other.mean[i] - acc.mean[i];
            acc.mean[i] += delta * (nr / n);
            acc.m2[i] += other.m2[i] + delta * delta * (nl * nr / n);
            let std = (acc.m2[i] / n).max(0.0).sqrt();
            temporal_sum += self.metric.error(std, acc.mean[i], self.range);
        }
        self.spare.push(other);
        self.out.temporal_sum[s] = temporal_sum;
        self.out.moments[s] = self.out.moments[left].merge(&self.out.moments[right]);
        Ok(acc)
    }

    /// Reads one step of the padded brick; starts the per-voxel moments of its own voxels.
    fn step(&mut self, s: usize, t: usize) -> Result<VoxelMoments> {
        let (brick, _) = self.source.brick(self.leaf, t)?;
        let padded = brick.data.iter().fold([f32::INFINITY, f32::NEG_INFINITY], |[lo, hi], &v| [lo.min(v), hi.max(v)]);
        self.out.padded_range[t] = padded;
        let own = self.own;
        let mut moments = self.take_buffer(own.iter().product());
        let [px, py, _] = brick.dims;
        let [ox, oy, oz] = Layout::OWN_OFFSET;
        let mut o = 0;
        for k in 0..own[2] {
            for j in 0..own[1] {
                let row = ((k + oz) * py + j + oy) * px + ox;
                for &v in &brick.data[row..row + own[0]] {
                    moments.mean[o] = v as f64;
                    o += 1;
                }
            }
        }
        moments.m2.iter_mut().for_each(|m| *m = 0.0);
        self.out.moments[s] = Moments::of(moments.mean.iter().map(|&v| v as f32));
        self.out.temporal_sum[s] = 0.0;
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
    fn non_finite_input_names_step_and_voxel() {
        let s = series([5, 4, 3], 3, |t, x, y, z| if (t, x, y, z) == (2, 3, 1, 2) { f32::NAN } else { 1.0 });
        match build(&s, BuildOptions::default(), &|_, _| {}) {
            Err(crate::Error::NonFinite { at, .. }) => {
                assert_eq!((at.step, at.z, at.y, at.x), (2, 2, 1, 3));
            }
            other => panic!("expected a non-finite error, got {:?}", other.err()),
        }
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
