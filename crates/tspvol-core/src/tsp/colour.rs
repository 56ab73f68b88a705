//! Colour errors: what drawing an item as its MEAN, or reusing its image over its span, does
//! to the colours it adds to the image, from the value summaries (`summary`) and a transfer
//! function, without reading a voxel. So the error follows the transfer function: a region
//! whose values change where the opacity is zero has no colour error whatever its data
//! variation, and a small change across a steep opacity ramp has a large one.
//!
//! The transfer function comes in as a `ColourTable`: the premultiplied RGBA that a sample of
//! each value adds per unit length (the sample's classification over the step in the
//! transfer function's units), tabulated over the series' range, with its control points.
//! Errors are root-mean-square per channel, in premultiplied RGBA per unit length: the error
//! of a pixel is about the item's depth along its ray (in units) times it, when the samples
//! along the ray see one value (data correlated over the item's extent; an upper estimate
//! where they average out).
//!
//! - Spatial (MEAN over span s, or MEAN over s drawn at step t): the mean over the node's
//!   voxels (and steps) of the squared difference between a value's colour and the mean's,
//!   from each leaf's value histogram; a bin counts its largest difference over its value
//!   interval (clamped to the span's range). A missing voxel is transparent in the exact image
//!   and painted by the MEAN item: it counts the mean's own colour.
//! - Temporal (an image reused over span s): per bin of the voxels' temporal means, with RMS
//!   deviation d, the squared spread of the colour over windows of half-width d tiling the
//!   bin (the colours two steps of such voxels take: for a colour linear in the value, the
//!   spread 2gd against an RMS difference of sqrt(2)gd between two steps of independent
//!   deviations), averaged over the windows; a voxel
//!   missing at some steps only counts the largest colour of the span's range.
//! - An inner node: the voxel-weighted mean of squares over its leaves (MEAN errors taken
//!   against the node's own mean).

use std::sync::{Arc, OnceLock};

use super::summary::{deviation_of, Place, Summary, FULL};
use super::Tree;
use crate::error::{Error, Result};

pub type Rgba = [f32; 4];

/// Leaves under a node, with their voxel counts.
pub type LeavesUnder = Vec<(u32, f64)>;

/// Entries of a `ColourTable` over the series' range.
pub const TABLE_ENTRIES: usize = 2048;
/// Windows per bin of the temporal error.
const WINDOWS: usize = 16;

/// A transfer function as the colour error sees it: premultiplied RGBA per unit length of each
/// value, its extremes over any value interval (exact for the opacity, which is piecewise
/// linear between the control points; the colour between table entries is interpolated).
pub struct ColourTable {
    rgba: Arc<dyn Fn(f32) -> Rgba + Send + Sync>,
    lo: f32,
    /// Table entries per unit of value.
    scale: f32,
    /// `min[j][i]` / `max[j][i]`: extremes over entries `i .. i + 2^j` (a sparse table: any
    /// run of entries is two overlapping power-of-two runs).
    min: Vec<Vec<Rgba>>,
    max: Vec<Vec<Rgba>>,
    /// The opacity's control points, ascending: its extremes over an interval are at the
    /// interval's ends or at these.
    breaks: Vec<f32>,
}

fn lanes(a: Rgba, b: Rgba, f: fn(f32, f32) -> f32) -> Rgba {
    [f(a[0], b[0]), f(a[1], b[1]), f(a[2], b[2]), f(a[3], b[3])]
}

impl ColourTable {
    /// `rgba(v)`: premultiplied RGBA per unit length (zero where the opacity is), over values
    /// `range`; `breaks`: the opacity's control points.
    pub fn new(rgba: Arc<dyn Fn(f32) -> Rgba + Send + Sync>, range: [f32; 2], breaks: &[f32]) -> ColourTable {
        let [lo, hi] = if range[0] <= range[1] { range } else { [0.0, 0.0] };
        let n = TABLE_ENTRIES;
        let width = (hi - lo) as f64;
        let entries: Vec<Rgba> = (0..n).map(|i| rgba((lo as f64 + width * i as f64 / (n - 1) as f64) as f32)).collect();
        let (mut min, mut max) = (vec![entries.clone()], vec![entries]);
        let mut span = 1;
        while 2 * span <= n {
            let (pmin, pmax) = (min.last().expect("level 0"), max.last().expect("level 0"));
            let level_min = (0..=n - 2 * span).map(|i| lanes(pmin[i], pmin[i + span], f32::min)).collect();
            let level_max = (0..=n - 2 * span).map(|i| lanes(pmax[i], pmax[i + span], f32::max)).collect();
            min.push(level_min);
            max.push(level_max);
            span *= 2;
        }
        let mut breaks: Vec<f32> = breaks.iter().copied().filter(|b| b.is_finite()).collect();
        breaks.sort_by(f32::total_cmp);
        let scale = if width > 0.0 { ((n - 1) as f64 / width) as f32 } else { 0.0 };
        ColourTable { rgba, lo, scale, min, max, breaks }
    }

    pub fn at(&self, v: f32) -> Rgba {
        (self.rgba)(v)
    }

    /// Per channel, the smallest and largest RGBA over values `[a, b]`.
    pub fn extremes(&self, a: f32, b: f32) -> (Rgba, Rgba) {
        self.extremes_between(a, self.at(a), b, self.at(b))
    }

    /// `extremes` given the colours `fa` and `fb` at the ends (bins side by side share theirs).
    pub fn extremes_between(&self, a: f32, fa: Rgba, b: f32, fb: Rgba) -> (Rgba, Rgba) {
        let (mut lo, mut hi) = (lanes(fa, fb, f32::min), lanes(fa, fb, f32::max));
        if !(a < b) {
            return (lo, hi);
        }
        let first = self.breaks.partition_point(|&x| x <= a);
        for &x in self.breaks[first..].iter().take_while(|&&x| x < b) {
            let f = self.at(x);
            lo = lanes(lo, f, f32::min);
            hi = lanes(hi, f, f32::max);
        }
        if self.scale > 0.0 {
            let n = self.min[0].len() as f32;
            let i0 = ((a - self.lo) * self.scale).ceil().clamp(0.0, n) as usize;
            let i1 = (((b - self.lo) * self.scale).floor() + 1.0).clamp(0.0, n) as usize;
            if i0 < i1 {
                let j = (usize::BITS - 1 - (i1 - i0).leading_zeros()) as usize;
                let (p, q) = (i0, i1 - (1 << j));
                lo = lanes(lo, lanes(self.min[j][p], self.min[j][q], f32::min), f32::min);
                hi = lanes(hi, lanes(self.max[j][p], self.max[j][q], f32::max), f32::max);
            }
        }
        (lo, hi)
    }
}

/// Per channel, the mean of squared differences (not yet rooted).
pub type Squares = [f64; 4];

fn add_scaled(acc: &mut Squares, w: f64, x: [f64; 4]) {
    for c in 0..4 {
        acc[c] += w * x[c];
    }
}

/// The largest of the four channels' RMS: the scalar the traversal compares with a tolerance.
pub fn scalar(e: &Squares) -> f64 {
    e.iter().fold(0.0f64, |m, &x| m.max(x)).sqrt()
}

/// The colour errors of a tree under one transfer function, computed when first asked for
/// and kept (per (node, span) for the traversal's errors). Thread-safe.
pub struct ColourErrors {
    tree: Arc<Tree>,
    table: ColourTable,
    /// Leaves under each node (leaf indices) with their voxel counts.
    leaves_under: Vec<LeavesUnder>,
    /// Per leaf, the leaf across its +x, +y and +z faces (`u32::MAX` at the grid's edge).
    neighbours: Vec<[u32; 3]>,
    spatial: Vec<OnceLock<Squares>>,
    temporal: Vec<OnceLock<Squares>>,
    /// Per (leaf, span), made when first asked for: the bins as the colour sees them and the
    /// leaf's own temporal error (what every frame's plan asks of each leaf again).
    leaf_bins: Vec<OnceLock<LeafBins>>,
    leaf_temporal: Vec<OnceLock<Squares>>,
}

impl ColourErrors {
    /// Refuses a tree without summaries (a store of format version 1) naming what to do.
    pub fn new(tree: Arc<Tree>, table: ColourTable) -> Result<ColourErrors> {
        check_summaries(&tree, "error")?;
        let nodes = &tree.octree.nodes;
        let mut leaves_under: Vec<Vec<(u32, f64)>> = vec![Vec::new(); nodes.len()];
        for id in (0..nodes.len()).rev() {
            let node = &nodes[id];
            if node.is_leaf() {
                leaves_under[id].push((node.leaf as u32, node.voxels() as f64));
            } else {
                let mut all = Vec::new();
                for c in node.children() {
                    all.extend_from_slice(&leaves_under[c]);
                }
                leaves_under[id] = all;
            }
        }
        let pairs = nodes.len() * tree.time.len();
        let leaf_pairs = tree.octree.leaves.len() * tree.time.len();
        let at: std::collections::HashMap<[usize; 3], u32> =
            tree.octree.leaves.iter().enumerate().map(|(l, &n)| (nodes[n as usize].lo, l as u32)).collect();
        let neighbours = tree
            .octree
            .leaves
            .iter()
            .map(|&n| {
                let node = &nodes[n as usize];
                std::array::from_fn(|a| {
                    let mut lo = node.lo;
                    lo[a] = node.hi[a];
                    at.get(&lo).copied().unwrap_or(u32::MAX)
                })
            })
            .collect();
        Ok(ColourErrors {
            tree,
            table,
            leaves_under,
            neighbours,
            spatial: (0..pairs).map(|_| OnceLock::new()).collect(),
            temporal: (0..pairs).map(|_| OnceLock::new()).collect(),
            leaf_bins: (0..leaf_pairs).map(|_| OnceLock::new()).collect(),
            leaf_temporal: (0..leaf_pairs).map(|_| OnceLock::new()).collect(),
        })
    }

    pub fn tree(&self) -> &Arc<Tree> {
        &self.tree
    }

    pub fn table(&self) -> &ColourTable {
        &self.table
    }

    /// The leaves under `node` and their voxel counts.
    pub fn leaves_under(&self, node: usize) -> &LeavesUnder {
        &self.leaves_under[node]
    }

    fn summary(&self) -> &Summary {
        self.tree.summary.as_ref().expect("checked in new")
    }

    /// The bins of (leaf, span) as the colour sees them (empty for an empty (leaf, span)).
    pub fn leaf_bins(&self, leaf: usize, span: usize) -> &LeafBins {
        self.leaf_bins[leaf * self.tree.time.len() + span].get_or_init(|| self.make_leaf_bins(leaf, span))
    }

    fn make_leaf_bins(&self, leaf: usize, span: usize) -> LeafBins {
        let tree = &self.tree;
        let summary = self.summary();
        let spans = tree.time.len();
        let st = tree.stat(tree.octree.leaves[leaf] as usize, span);
        let counts = summary.counts(leaf, span, spans);
        let missing = counts[summary.bins] as f64 / FULL as f64;
        let lines = summary.lines(leaf, span, spans);
        let mut bins = Vec::new();
        if !st.is_empty() {
            let place = summary.place(leaf, span, spans);
            // The colour at the last bin's upper end, the next one's lower end.
            let mut last: Option<(f32, Rgba)> = None;
            for (k, &code) in counts[..summary.bins].iter().enumerate() {
                if code == 0 {
                    continue;
                }
                let [a, b] = clamp_interval(place.interval(&summary.lattice, k), st.min, st.max);
                let fa = match last {
                    Some((v, f)) if v == a => f,
                    _ => self.table.at(a),
                };
                let fb = self.table.at(b);
                last = Some((b, fb));
                let (lo, hi) = self.table.extremes_between(a, fa, b, fb);
                bins.push((code as f64 / FULL as f64, lo, hi));
            }
        }
        LeafBins::new(bins, missing, lines)
    }

    /// The spatial colour error of drawing (leaf, span) as the constant colour `q`, per
    /// channel, seen along no axis in particular (the mean of the three axes' line ratios).
    pub fn leaf_mean_squares(&self, leaf: usize, span: usize, q: Rgba) -> Squares {
        let bins = self.leaf_bins(leaf, span);
        let lines = bins.lines.iter().sum::<f64>() / 3.0;
        bins.squares_against(q, lines)
    }

    /// The spatial colour error of drawing `node` as the constant `value` where the exact image
    /// shows the voxels of `span` (a time leaf `[t, t]` for one step).
    pub fn mean_squares(&self, node: usize, span: usize, value: f64) -> Squares {
        let q = self.table.at(value as f32);
        let under = &self.leaves_under[node];
        let total: f64 = under.iter().map(|&(_, w)| w).sum();
        let mut acc = [0.0; 4];
        for &(leaf, w) in under {
            add_scaled(&mut acc, w / total, self.leaf_mean_squares(leaf as usize, span, q));
        }
        acc
    }

    /// The spatial colour error of (node, span): its MEAN against its voxels over the span.
    pub fn spatial(&self, node: usize, span: usize) -> Squares {
        *self.spatial[node * self.tree.time.len() + span].get_or_init(|| {
            let st = self.tree.stat(node, span);
            if st.is_empty() {
                return [0.0; 4];
            }
            self.mean_squares(node, span, st.mean)
        })
    }

    /// What reusing an image of one step of (leaf, span) at another does to the image, per
    /// channel: its temporal error, and what its brick reads of its neighbours (samples within a
    /// voxel of a high face, +x, +y or +z, interpolate the neighbour's voxels there with weight
    /// u, so a reused image also shows u times how those changed), counted as the neighbour's
    /// temporal error over that slab's share of the box (one voxel over the extent) times the
    /// mean of u^2, 1/3.
    pub fn leaf_reuse(&self, leaf: usize, span: usize) -> Squares {
        let mut acc = self.leaf_temporal(leaf, span);
        for (a, &n) in self.neighbours[leaf].iter().enumerate() {
            if n != u32::MAX {
                add_scaled(&mut acc, self.slab_share(leaf, a), self.leaf_temporal(n as usize, span));
            }
        }
        acc
    }

    /// The leaves across the +x, +y and +z faces of `leaf` (`u32::MAX` at the grid's edge).
    pub fn neighbours(&self, leaf: usize) -> [u32; 3] {
        self.neighbours[leaf]
    }

    /// The weight of what `leaf`'s samples read of its neighbour across the high face along
    /// `axis`: the slab of one voxel there over the leaf's extent, times the mean square of the
    /// interpolation weight across it (1/3).
    pub fn slab_share(&self, leaf: usize, axis: usize) -> f64 {
        let node = &self.tree.octree.nodes[self.tree.octree.leaves[leaf] as usize];
        1.0 / (3.0 * (node.hi[axis] - node.lo[axis]) as f64)
    }

    /// The temporal colour error of (leaf, span), over its own voxels: what reusing their
    /// colours at one step of the span at another does, per channel (zero for a time leaf).
    pub fn leaf_temporal(&self, leaf: usize, span: usize) -> Squares {
        *self.leaf_temporal[leaf * self.tree.time.len() + span].get_or_init(|| self.make_leaf_temporal(leaf, span))
    }

    fn make_leaf_temporal(&self, leaf: usize, span: usize) -> Squares {
        let tree = &self.tree;
        let summary = self.summary();
        let Some(row) = summary.deviation(leaf, span) else { return [0.0; 4] };
        let st = tree.stat(tree.octree.leaves[leaf] as usize, span);
        if st.is_empty() {
            return [0.0; 4];
        }
        let spans = tree.time.len();
        let place: Place = summary.place(leaf, span, spans);
        let width = st.max - st.min;
        let mut acc = [0.0; 4];
        for k in 0..summary.bins {
            let (code, dev) = (row[2 * k], row[2 * k + 1]);
            if code == 0 || dev == 0 {
                continue;
            }
            let d = deviation_of(dev, width);
            let [a, b] = place.interval(&summary.lattice, k);
            let (a, b) = (a.max(st.min), b.min(st.max).max(a.max(st.min)));
            // Windows of half-width r (or wide enough to tile the bin) at evenly spaced points.
            let h = d.max((b - a) / (2 * WINDOWS) as f64);
            let mut bin = [0.0; 4];
            for i in 0..WINDOWS {
                let u = a + (b - a) * (i as f64 + 0.5) / WINDOWS as f64;
                let [wa, wb] = clamp_interval([u - h, u + h], st.min, st.max);
                let (lo, hi) = self.table.extremes(wa, wb);
                let spread: [f64; 4] = std::array::from_fn(|c| ((hi[c] - lo[c]) as f64).powi(2));
                add_scaled(&mut bin, 1.0 / WINDOWS as f64, spread);
            }
            add_scaled(&mut acc, code as f64 / FULL as f64, bin);
        }
        let partial = row[2 * summary.bins];
        if partial > 0 {
            let [a, b] = clamp_interval([st.min, st.max], st.min, st.max);
            let (_, hi) = self.table.extremes(a, b);
            add_scaled(&mut acc, partial as f64 / FULL as f64, hi.map(|x| (x as f64) * (x as f64)));
        }
        acc
    }

    /// The temporal colour error of (node, span): the voxel-weighted mean over its leaves.
    pub fn temporal(&self, node: usize, span: usize) -> Squares {
        *self.temporal[node * self.tree.time.len() + span].get_or_init(|| {
            if self.tree.time.span(span).is_leaf() || self.tree.stat(node, span).is_empty() {
                return [0.0; 4];
            }
            let under = &self.leaves_under[node];
            let total: f64 = under.iter().map(|&(_, w)| w).sum();
            let mut acc = [0.0; 4];
            for &(leaf, w) in under {
                add_scaled(&mut acc, w / total, self.leaf_temporal(leaf as usize, span));
            }
            acc
        })
    }
}

/// Refuses a tree without value summaries (read from a store of format version 1) for
/// `parameter`, the option that needs them, saying what to do.
pub fn check_summaries(tree: &Tree, parameter: &'static str) -> Result<()> {
    if tree.summary.is_none() {
        return Err(Error::parameter(
            parameter,
            "colour errors and quality targets need the value summaries of a store of format version 2 or \
             later; this store was written by an older tspvol (format version 1): rebuild it (tspvol build) to \
             use them, or render with the data metrics (range, cov) and tolerances",
        ));
    }
    Ok(())
}

/// The value bins of one (leaf, span) under a transfer function: each bin's fraction of the
/// values and the extremes of their colour, the fraction of missing values, and the line
/// ratios of the summary (the share of the variance a ray along x, y or z keeps).
pub struct LeafBins {
    pub bins: Vec<(f64, Rgba, Rgba)>,
    pub missing: f64,
    pub lines: [f64; 3],
    /// The moments `squares_against` needs, per channel, from the bins once: their total
    /// fraction, the mean colour and the colours' spread about it (times the total). The
    /// planner asks for them at every node above the leaf and every span of a step's path.
    total: f64,
    mean: [f64; 4],
    spread: [f64; 4],
}

impl LeafBins {
    pub fn new(bins: Vec<(f64, Rgba, Rgba)>, missing: f64, lines: [f64; 3]) -> LeafBins {
        let total: f64 = bins.iter().map(|b| b.0).sum::<f64>() + missing;
        let (mut mean, mut spread) = ([0.0; 4], [0.0; 4]);
        if total > 0.0 {
            for c in 0..4 {
                let m = bins.iter().map(|&(f, lo, hi)| f * 0.5 * (lo[c] + hi[c]) as f64).sum::<f64>() / total;
                spread[c] = bins
                    .iter()
                    .map(|&(f, lo, hi)| {
                        let (mid, half) = (0.5 * (lo[c] + hi[c]) as f64, 0.5 * (hi[c] - lo[c]) as f64);
                        f * ((mid - m).powi(2) + half * half / 3.0)
                    })
                    .sum::<f64>()
                    + missing * m * m;
                mean[c] = m;
            }
        }
        LeafBins { bins, missing, lines, total, mean, spread }
    }

    /// Per channel, the mean squared difference between what a ray sees of these values'
    /// colour and the constant colour `q`: the squared bias of their mean colour against q, and
    /// their colours' variance scaled by `lines` (what averaging along the ray keeps of it;
    /// 1 when each ray sees one value). A bin stands for the middle of its colour interval,
    /// with the variance of a uniform spread over the interval (a third of its half-width
    /// squared); a missing value, which the exact image leaves transparent, has colour 0.
    pub fn squares_against(&self, q: Rgba, lines: f64) -> Squares {
        match self.moments(lines) {
            None => [0.0; 4],
            Some((mean, variance)) => std::array::from_fn(|c| (mean[c] - q[c] as f64).powi(2) + variance[c]),
        }
    }

    /// The values' mean colour per channel; None for no values.
    pub fn mean_colour(&self) -> Option<[f64; 4]> {
        (self.total > 0.0).then_some(self.mean)
    }

    /// The mean colour and the variance a ray keeps (`squares_against` is the squared bias
    /// against q plus the variance), per channel; None for no values.
    pub fn moments(&self, lines: f64) -> Option<([f64; 4], [f64; 4])> {
        if !(self.total > 0.0) {
            return None;
        }
        Some((self.mean, std::array::from_fn(|c| lines.clamp(0.0, 1.0) * self.spread[c] / self.total)))
    }
}

/// `[a, b]` within `[min, max]`, as f32 (an empty intersection collapses to a point of it).
fn clamp_interval([a, b]: [f64; 2], min: f64, max: f64) -> [f32; 2] {
    let a = a.clamp(min, max);
    let b = b.clamp(a, max);
    [a as f32, b as f32]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tsp::build::{build, BuildOptions};
    use crate::tsp::traverse::ViewOrder;
    use crate::tsp::{Kind, Metric};
    use crate::volume::{Grid, MemorySeries};

    fn tree(
        dims: [usize; 3],
        steps: usize,
        f: impl Fn(usize, usize, usize, usize) -> f32,
    ) -> (Arc<Tree>, MemorySeries) {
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
        let s = MemorySeries::new(Grid::new(dims, [1.0; 3], [0.0; 3]).unwrap(), steps, data).unwrap();
        let (tree, _) = build(&s, BuildOptions { brick: 8, metric: Metric::Range }, &|_, _| {}).unwrap();
        (Arc::new(tree), s)
    }

    /// Voxel values of a leaf over a span: [step][voxel].
    fn voxels(tree: &Tree, s: &MemorySeries, leaf: usize, span: usize) -> Vec<Vec<f32>> {
        let node = &tree.octree.nodes[tree.octree.leaves[leaf] as usize];
        let [nx, ny, _] = tree.grid.dims;
        let sp = tree.time.span(span);
        (sp.a as usize..=sp.b as usize)
            .map(|t| {
                let mut v = Vec::new();
                for z in node.lo[2]..node.hi[2] {
                    for y in node.lo[1]..node.hi[1] {
                        for x in node.lo[0]..node.hi[0] {
                            v.push(s.step(t)[(z * ny + y) * nx + x]);
                        }
                    }
                }
                v
            })
            .collect()
    }

    #[test]
    fn transparent_values_have_no_colour_error_and_the_traversal_takes_them_as_coherent() {
        // x < 8: values in [0, 1], varying in space and time; x >= 8: the same plus 2.
        let (tree, _) = tree([19, 9, 10], 6, |t, x, y, z| {
            let v = (0.5 + 0.5 * ((x * 7 + y * 3 + z * 5 + t * 11) as f32 * 0.37).sin()).clamp(0.0, 1.0);
            if x < 8 {
                v
            } else {
                v + 2.0
            }
        });
        let points = vec![[1.5, 0.0], [2.5, 0.6], [3.0, 0.1]];
        let breaks: Vec<f32> = points.iter().map(|p| p[0]).collect();
        let errors =
            ColourErrors::new(tree.clone(), ColourTable::new(ramp(points), tree.value_range, &breaks)).unwrap();
        let spans = tree.time.len();
        let mut opaque = 0;
        for (id, node) in tree.octree.nodes.iter().enumerate() {
            for s in 0..spans {
                let data = tree.stat(id, s);
                let (sp, te) = (errors.spatial(id, s), errors.temporal(id, s));
                if node.hi[0] <= 8 {
                    assert!(data.spatial_error > 0.01, "the data varies");
                    assert_eq!((sp, te), ([0.0; 4], [0.0; 4]), "node {id} span {s}");
                } else if scalar(&sp) > 0.0 {
                    opaque += 1;
                }
            }
        }
        assert!(opaque > 0);
        let items = tree.select_by(2, 1e-12, 1e-12, ViewOrder::Ids, &errors).unwrap();
        for leaf in tree.octree.leaves.iter().map(|&l| &tree.octree.nodes[l as usize]).filter(|n| n.hi[0] <= 8) {
            let item = items.iter().find(|i| tree.octree.nodes[i.node as usize].lo == leaf.lo).expect("covered");
            assert_eq!((item.kind, item.a, item.b), (Kind::Mean, 0, 5), "one MEAN item over every step");
        }
        assert!(items.iter().any(|i| i.kind == Kind::Data), "the visible half stays exact");
    }

    #[test]
    fn colour_errors_follow_the_voxels_own_differences() {
        let (tree, s) = tree([13, 11, 9], 5, |t, x, y, z| {
            ((x * 3 + y * 5 + z) as f32 * 0.21).sin() + 0.3 * ((t * (x + 1)) as f32 * 0.4).cos()
        });
        let [lo, hi] = tree.value_range;
        // A colour linear in the value over the whole range, and a steep ramp in its middle.
        let mid = 0.5 * (lo + hi);
        for (steep, points) in [(false, vec![[lo, 0.0], [hi, 1.0]]), (true, vec![[mid, 0.0], [mid + 0.05, 0.8]])] {
            let breaks: Vec<f32> = points.iter().map(|p| p[0]).collect();
            let f = ramp(points);
            let errors =
                ColourErrors::new(tree.clone(), ColourTable::new(f.clone(), tree.value_range, &breaks)).unwrap();
            let (mut got_sum, mut want_sum, mut rays_sum, mut lines_sum) = (0.0, 0.0, 0.0, 0.0);
            for leaf in 0..tree.octree.leaves.len() {
                let id = tree.octree.leaves[leaf] as usize;
                let node = &tree.octree.nodes[id];
                let nx = node.hi[0] - node.lo[0];
                for span in 0..tree.time.len() {
                    let values = voxels(&tree, &s, leaf, span);
                    let q = f(tree.stat(id, span).mean as f32);
                    let bins = errors.leaf_bins(leaf, span);
                    // Each ray sees one value: the mean squared difference over the voxels.
                    let got = bins.squares_against(q, 1.0)[3];
                    let flat: Vec<f32> = values.iter().flatten().copied().collect();
                    let want = flat.iter().map(|&v| ((f(v)[3] - q[3]) as f64).powi(2)).sum::<f64>() / flat.len() as f64;
                    // A bin across a steep ramp stands for its middle: off by more one by one.
                    let (low, high) = if steep { (0.2, 5.0) } else { (0.5, 2.0) };
                    assert!(got >= low * want && got <= high * want + 1e-6, "leaf {leaf} span {span}: {got} vs {want}");
                    got_sum += got;
                    want_sum += want;
                    // Rays along x see the mean colour of each line of voxels along x.
                    let rays: Vec<f64> = values
                        .iter()
                        .flat_map(|step| {
                            step.chunks(nx).map(|line| line.iter().map(|&v| f(v)[3] as f64).sum::<f64>() / nx as f64)
                        })
                        .collect();
                    rays_sum += rays.iter().map(|m| (m - q[3] as f64).powi(2)).sum::<f64>() / rays.len() as f64;
                    lines_sum += bins.squares_against(q, bins.lines[0])[3];
                    // Reusing one step's colours at another: the mean squared difference over
                    // every pair of steps, for the colour linear in the value.
                    if !steep && values.len() > 1 {
                        let got = errors.leaf_temporal(leaf, span);
                        let (mut sum, mut pairs) = (0.0, 0.0);
                        for a in 0..values.len() {
                            for b in 0..values.len() {
                                for (va, vb) in values[a].iter().zip(&values[b]) {
                                    sum += ((f(*va)[3] - f(*vb)[3]) as f64).powi(2);
                                    pairs += 1.0;
                                }
                            }
                        }
                        assert!(got[3] >= sum / pairs, "leaf {leaf} span {span}: {} < {}", got[3], sum / pairs);
                    }
                }
            }
            assert!((got_sum / want_sum - 1.0).abs() < 0.3, "steep {steep}: {got_sum} vs {want_sum}");
            if !steep {
                // For a colour linear in the value, averaging along lines is what the ratios say.
                assert!((lines_sum / rays_sum - 1.0).abs() < 0.2, "{lines_sum} vs {rays_sum}");
                assert!(lines_sum < 0.8 * got_sum, "the rays average the data out");
            }
        }
    }

    /// Premultiplied grey of opacity per unit length `alpha(v)`, piecewise linear.
    fn ramp(points: Vec<[f32; 2]>) -> Arc<dyn Fn(f32) -> Rgba + Send + Sync> {
        Arc::new(move |v: f32| {
            let alpha = if v <= points[0][0] {
                points[0][1]
            } else if v >= points[points.len() - 1][0] {
                points[points.len() - 1][1]
            } else {
                let i = points.iter().position(|p| p[0] > v).expect("inside") - 1;
                let [x0, a0] = points[i];
                let [x1, a1] = points[i + 1];
                a0 + (v - x0) * (a1 - a0) / (x1 - x0)
            };
            [alpha * 0.5, alpha * 0.25, alpha, alpha]
        })
    }

    #[test]
    fn extremes_find_a_narrow_spike_and_equal_a_dense_scan() {
        let points = vec![[0.0, 0.0], [0.30001, 0.0], [0.30002, 0.9], [0.30003, 0.0], [1.0, 0.2]];
        let breaks: Vec<f32> = points.iter().map(|p| p[0]).collect();
        let f = ramp(points);
        let table = ColourTable::new(f.clone(), [0.0, 1.0], &breaks);
        let (_, hi) = table.extremes(0.1, 0.5);
        assert!((hi[3] - 0.9).abs() < 1e-6, "the spike between table entries is found: {hi:?}");
        assert_eq!(table.extremes(0.0, 0.3).1[3], 0.0, "transparent over [0, 0.3]");
        for (a, b) in [(0.05f32, 0.95f32), (0.31, 0.77), (0.5, 0.5), (0.999, 1.0)] {
            let (lo, hi) = table.extremes(a, b);
            let scan: Vec<Rgba> = (0..=20000).map(|i| f(a + (b - a) * i as f32 / 20000.0)).collect();
            for c in 0..4 {
                let (slo, shi) = scan.iter().fold((f32::MAX, f32::MIN), |(l, h), x| (l.min(x[c]), h.max(x[c])));
                assert!((lo[c] - slo).abs() < 1e-4 && (hi[c] - shi).abs() < 1e-4, "[{a}, {b}] channel {c}");
            }
        }
    }
}
