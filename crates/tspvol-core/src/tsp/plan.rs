//! A frame's items for a quality or a time target: every way of drawing every node at step t
//! (MEAN over each span on t's path, and for a leaf its exact DATA or a cached image of an
//! earlier step of a span it is in), each with its predicted error in the frame and its cost,
//! and the cut through the octree that `target::choose` picks from them. The renderer gives
//! what the view says of each node (`Footprint`), what a cached image or brick spares
//! (`Cache`) and what work costs on this machine (`Costs`).
//!
//! Predicted error: an item's colour error per channel (`colour`, RMS premultiplied RGBA per
//! unit length) times the length of the rays through its box that shows (`visible_depth`)
//! gives the error of each of its pixels (at most 1), its opacity error counting as the colour
//! behind it (`Seen`); the frame's error is the sum over items of the squared error over their
//! pixels and the three colour channels, so that its mean over the image's pixels and channels
//! is the model's MSE of the frame against the exact one, and its PSNR 10 log10(1 / MSE) less
//! `MARGIN_DB`. Errors of items that overlap on screen are added as if independent (in
//! squares); what lies in front of each leaf comes from a coarse march (`Seen`).

use rayon::prelude::*;

use super::colour::{ColourErrors, LeafBins, Squares};
use super::target::{choose, Choice, Problem, Target};
use super::traverse::ViewOrder;
use super::{Item, Kind, Tree};

/// How much an error in an item's opacity counts in each colour channel beside the channel's
/// own error where nothing is known of what lies behind it: a change of opacity changes how
/// much of what lies behind shows, in proportion to its colour; half of full intensity. With a
/// view (`Seen::behind`) the colour behind each leaf is estimated instead.
pub const ALPHA_WEIGHT: f64 = 0.5;

/// What the view says of one node.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Footprint {
    /// Pixels its box covers on screen (its projection, clipped to the image).
    pub area: f64,
    /// The mean length of the rays through its box, in the transfer function's units.
    pub depth: f64,
    /// Pixels of its partial image (its bounding rectangle on screen).
    pub rect: f64,
    /// Samples its rays take through the box.
    pub samples: f64,
}

/// Milliseconds of one thread per unit of work.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Costs {
    /// Per sample of a DATA item.
    pub sample: f64,
    /// Per brick read (not in the cache).
    pub brick: f64,
    /// Per pixel of a MEAN item's partial image.
    pub mean_pixel: f64,
    /// Per pixel of any partial image composited into the frame.
    pub composite_pixel: f64,
}

/// What the renderer holds already, and its skip test.
pub trait Cache: Sync {
    /// Whether the partial image of `item` is cached (its key: (node, DATA, a) or (node, MEAN,
    /// a, b)).
    fn has_image(&self, item: &Item) -> bool;
    fn has_brick(&self, leaf: usize, step: usize) -> bool;
    /// Whether the renderer skips `item` (draws nothing for it).
    fn skipped(&self, item: &Item) -> bool;
}

/// The squared error an item with colour errors `e2` (per channel, squares) adds to the frame,
/// summed over its `area` pixels and the three colour channels, when its rays see `depth`
/// units of it and `behind` is the colour that shows through it (what an error in its opacity
/// shows more or less of, per channel).
fn squared_error(e2: &Squares, area: f64, depth: f64, behind: [f64; 3]) -> f64 {
    let alpha = e2[3].sqrt();
    (0..3).map(|c| (depth * (e2[c].sqrt() + behind[c] * alpha)).min(1.0).powi(2)).sum::<f64>() * area
}

/// How deep a ray sees into `depth` units of matter of optical density `density` per unit
/// length: the integral of its transmittance, (1 - exp(-density depth)) / density. An error at
/// depth s within an item shows through the item's own matter in front of it.
pub fn visible_depth(depth: f64, density: f64) -> f64 {
    let tau = density * depth;
    if tau > 1e-6 {
        -(-tau).exp_m1() / density
    } else {
        depth
    }
}

/// The margin in dB between the model's estimate of a frame's PSNR and the PSNR predicted:
/// the model (the items' squared errors) is an estimate, not a bound, and a planner that picks
/// the cheapest items within a budget picks those whose errors it underestimates. Measured on
/// the benchmark's four animations at targets of 35, 40 and 45 dB, with the model's estimate as
/// the prediction: the median frame measured 0.4 dB above it, 5% of frames 1.6 dB or more
/// below it, 1% 2.0 dB.
pub const MARGIN_DB: f64 = 2.0;

/// The predicted PSNR in dB of a frame of `pixels` pixels whose squared error (summed over
/// pixels and colour channels, as `item_error` gives it) is `error`, `MARGIN_DB` below the
/// model's estimate; +inf for no error.
pub fn psnr(error: f64, pixels: usize) -> f64 {
    if error <= 0.0 {
        f64::INFINITY
    } else {
        10.0 * (3.0 * pixels as f64 / error).log10() - MARGIN_DB
    }
}

/// The squared error a predicted PSNR of `db` allows a frame of `pixels` pixels (`psnr`'s
/// inverse).
pub fn error_budget(db: f64, pixels: usize) -> f64 {
    3.0 * pixels as f64 * 10f64.powf(-(db + MARGIN_DB) / 10.0)
}

/// What the view adds to the colour errors of a step: how much of each brick's variance a ray
/// keeps (the summary's line ratios along x, y and z weighted by the squared components of the
/// view direction in voxel space), per leaf the square of the transmittance in front of it
/// (1: nothing in front) and the colour behind it (premultiplied RGB that the rays leaving it
/// gather, over their transmittance there: what an error in its opacity shows more or less of).
#[derive(Clone, Debug, Default)]
pub struct Seen {
    pub axes: [f64; 3],
    pub attenuation: Vec<f64>,
    pub behind: Vec<[f64; 3]>,
}

/// A weighted sum of `LeafBins::squares_against` as a quadratic in the constant colour q,
/// per channel: sum of w (m - q)^2 + w v = a q^2 - 2 b q + c.
#[derive(Clone, Copy, Debug, Default)]
struct Moments {
    a: [f64; 4],
    b: [f64; 4],
    c: [f64; 4],
}

impl Moments {
    fn add(&mut self, w: f64, bins: &LeafBins, lines: f64) {
        if w == 0.0 {
            return;
        }
        if let Some((mean, variance)) = bins.moments(lines) {
            for k in 0..4 {
                self.a[k] += w;
                self.b[k] += w * mean[k];
                self.c[k] += w * (mean[k] * mean[k] + variance[k]);
            }
        }
    }

    /// The squares against the constant colour `q` (at least zero: the expanded quadratic
    /// may round below it where the bias vanishes).
    fn squares_against(&self, q: super::colour::Rgba) -> Squares {
        std::array::from_fn(|k| {
            let q = q[k] as f64;
            (self.a[k] * q * q - 2.0 * self.b[k] * q + self.c[k]).max(0.0)
        })
    }
}

/// What one pass over a node's leaves gives of it at a step (`StepErrors::node_seen`).
#[derive(Clone, Copy, Debug, Default)]
struct NodeSeen {
    moments: Moments,
    density: f64,
    behind: [f64; 3],
}

/// The colour errors of one step: its path through the time tree and every leaf's value bins
/// at the step, for the errors of items drawn at it.
pub struct StepErrors<'a> {
    pub errors: &'a ColourErrors,
    pub t: usize,
    /// Spans containing t, from the root span to `[t, t]`.
    pub path: Vec<usize>,
    bins: Vec<&'a LeafBins>,
    /// Per leaf: the line ratio its rays keep, its attenuation and the colour behind it.
    lines: Vec<f64>,
    attenuation: Vec<f64>,
    behind: Vec<[f64; 3]>,
    /// The weights of the axes' line ratios.
    axes: [f64; 3],
}

impl<'a> StepErrors<'a> {
    /// The step's errors as `seen` (None: along no axis in particular, nothing in front).
    pub fn new(errors: &'a ColourErrors, t: usize, seen: Option<&Seen>) -> StepErrors<'a> {
        let tree = errors.tree();
        let path = Self::path(errors, t);
        let leaves = tree.octree.leaves.len();
        let bins = Self::bins(errors, *path.last().expect("a leaf span"));
        let axes = seen.map_or([1.0 / 3.0; 3], |s| {
            let total: f64 = s.axes.iter().sum();
            if total > 0.0 {
                s.axes.map(|a| a / total)
            } else {
                [1.0 / 3.0; 3]
            }
        });
        let lines = bins.iter().map(|b| (0..3).map(|a| axes[a] * b.lines[a]).sum()).collect();
        let attenuation = match seen {
            Some(s) if s.attenuation.len() == leaves => s.attenuation.clone(),
            _ => vec![1.0; leaves],
        };
        let behind = match seen {
            Some(s) if s.behind.len() == leaves => s.behind.clone(),
            _ => vec![[ALPHA_WEIGHT; 3]; leaves],
        };
        StepErrors { errors, t, path, bins, lines, attenuation, behind, axes }
    }

    /// Makes the bins of every leaf at step t (kept by `errors`), which `new` reads: the most
    /// of its work, which needs no view (so that it can run beside `seen`).
    pub fn prepare(errors: &ColourErrors, t: usize) {
        Self::bins(errors, *Self::path(errors, t).last().expect("a leaf span"));
    }

    /// The spans containing t, from the root span to `[t, t]`.
    fn path(errors: &ColourErrors, t: usize) -> Vec<usize> {
        let tree = errors.tree();
        let mut path = vec![0];
        while !tree.time.span(*path.last().expect("the root span")).is_leaf() {
            path.push(tree.time.child_containing(*path.last().expect("a span"), t));
        }
        path
    }

    fn bins(errors: &ColourErrors, leaf_span: usize) -> Vec<&LeafBins> {
        (0..errors.tree().octree.leaves.len()).into_par_iter().map(|l| errors.leaf_bins(l, leaf_span)).collect()
    }

    fn tree(&self) -> &Tree {
        self.errors.tree()
    }

    /// What the error of drawing `node` as a constant colour needs of its leaves at step t, in
    /// one pass over them: the moments of its leaves and of the slabs by its high faces where
    /// its samples interpolate the neighbours' voxels (`ColourErrors::slab_share`); its voxels'
    /// mean opacity per unit length; and the mean colour behind its leaves.
    fn node_seen(&self, node: usize) -> NodeSeen {
        let under = self.errors.leaves_under(node);
        let nodes = &self.tree().octree.nodes;
        let leaves = &self.tree().octree.leaves;
        let (lo, hi) = (nodes[node].lo, nodes[node].hi);
        let total: f64 = under.iter().map(|&(_, w)| w).sum();
        let mut out = NodeSeen::default();
        if !(total > 0.0) {
            return out;
        }
        for &(leaf, w) in under {
            let l = leaf as usize;
            let share = w / total;
            let weight = share * self.attenuation[l];
            out.moments.add(weight, self.bins[l], self.lines[l]);
            for (a, &n) in self.errors.neighbours(l).iter().enumerate() {
                let inside = |n: u32| {
                    let b = &nodes[leaves[n as usize] as usize];
                    (0..3).all(|i| b.lo[i] >= lo[i] && b.hi[i] <= hi[i])
                };
                if n != u32::MAX && !inside(n) {
                    let slab = self.errors.slab_share(l, a);
                    out.moments.add(weight * slab, self.bins[n as usize], self.lines[n as usize]);
                }
            }
            out.density += share * self.bins[l].mean_colour().map_or(0.0, |m| m[3]);
            for c in 0..3 {
                out.behind[c] += share * self.behind[l][c];
            }
        }
        out
    }

    /// The deepest span of the path that starts at step `a`: the shortest over which an image
    /// of step a is reused at t.
    fn reuse_span(&self, a: u32) -> usize {
        let tree = self.tree();
        *self.path.iter().rev().find(|&&s| tree.time.span(s).a == a).expect("every item's span is on the path")
    }

    /// The squared error `item` adds to the frame drawn at step t over its footprint `fp`: a
    /// MEAN item's against step t's voxels, showing through the lesser of the density of the
    /// exact voxels and of its own colour (`visible_depth`); a reused DATA image's from its
    /// temporal error (`reuse_squares`); none for DATA of step t.
    pub fn item_error(&self, item: &Item, fp: &Footprint) -> f64 {
        match item.kind {
            Kind::Mean => {
                let st = self.tree().stat(item.node as usize, item.span as usize);
                if st.is_empty() {
                    return 0.0;
                }
                self.mean_error(&self.node_seen(item.node as usize), st.mean, fp)
            }
            Kind::Data if item.a as usize == self.t => 0.0,
            // A reused image's opacity errors are where matter moved (a front passing), whose
            // surroundings the coarse march of step t's leaf means does not resolve: at least
            // the default weight.
            Kind::Data => {
                let leaf = self.tree().octree.nodes[item.node as usize].leaf as usize;
                let behind = self.behind[leaf].map(|b| b.max(ALPHA_WEIGHT));
                squared_error(&self.reuse_squares(item), fp.area, fp.depth, behind)
            }
        }
    }

    /// `item_error` of a MEAN item of value `value` of a node seen as `seen`.
    fn mean_error(&self, seen: &NodeSeen, value: f64, fp: &Footprint) -> f64 {
        let q = self.errors.table().at(value as f32);
        let depth = visible_depth(fp.depth, seen.density.min(q[3] as f64));
        squared_error(&seen.moments.squares_against(q), fp.area, depth, seen.behind)
    }

    /// The colour errors of reusing at step t the image of an earlier step of DATA `item`.
    fn reuse_squares(&self, item: &Item) -> Squares {
        let tree = self.tree();
        let leaf = tree.octree.nodes[item.node as usize].leaf as usize;
        let span = self.reuse_span(item.a);
        let summary = tree.summary.as_ref().expect("colour errors have summaries");
        let change = summary.change_lines(leaf, span, tree.time.len());
        let kept: f64 = (0..3).map(|a| self.axes[a] * change[a]).sum();
        // A change that grows over the span shows most at its end: the difference at t over
        // the span's RMS difference for a steady drift, at least 1.
        let n = tree.time.span(span).steps() as f64;
        let offset = ((n - 1.0) * (2.0 * n - 1.0) / 6.0).sqrt();
        let late = if offset > 0.0 { ((self.t as f64 - item.a as f64) / offset).max(1.0) } else { 1.0 };
        self.errors.leaf_reuse(leaf, span).map(|e| e * self.attenuation[leaf] * kept * late * late)
    }
}

/// The chosen items of a frame, in visibility order, with their predicted squared error and
/// cost in all, and whether they meet the target.
#[derive(Clone, Debug, PartialEq)]
pub struct Plan {
    pub items: Vec<Item>,
    pub error: f64,
    pub cost: f64,
    pub met: bool,
}

/// Every way of drawing `node` at the step, with its choice: Pareto-optimal ones only (no other
/// is both cheaper and better). With `amortize`, an image rendered now costs its share of the
/// steps from t on that it can serve (an animation played forward reuses it over its span).
fn node_choices(
    step: &StepErrors,
    node: usize,
    fp: &Footprint,
    costs: &Costs,
    cache: &dyn Cache,
    amortize: bool,
) -> Vec<(Choice, Item)> {
    let tree = step.tree();
    let composite = costs.composite_pixel * fp.rect;
    let t = step.t as f64;
    let share = |b: u32| if amortize { 1.0 / (b as f64 - t + 1.0) } else { 1.0 };
    let mut all: Vec<(Choice, Item)> = Vec::new();
    let seen = step.node_seen(node);
    for &s in &step.path {
        let item = tree.item(node, s, Kind::Mean);
        let st = tree.stat(node, s);
        if st.is_empty() {
            all.push((Choice { error: 0.0, cost: 0.0 }, item));
            break;
        }
        let error = step.mean_error(&seen, st.mean, fp);
        let cost = if cache.skipped(&item) {
            0.0
        } else if cache.has_image(&item) {
            composite
        } else {
            costs.mean_pixel * fp.rect * share(item.b) + composite
        };
        all.push((Choice { error, cost }, item));
    }
    let n = &tree.octree.nodes[node];
    if n.is_leaf() {
        let leaf = n.leaf as usize;
        let exact = tree.item(node, *step.path.last().expect("a leaf span"), Kind::Data);
        let cost = if cache.skipped(&exact) {
            0.0
        } else if cache.has_image(&exact) {
            composite
        } else {
            let brick = if cache.has_brick(leaf, step.t) { 0.0 } else { costs.brick };
            // The widest span that starts at t: how long the exact image can be reused.
            let serves = step.path.iter().map(|&s| tree.time.span(s)).find(|s| s.a as usize == step.t);
            (costs.sample * fp.samples + brick) * share(serves.map_or(exact.b, |s| s.b)) + composite
        };
        all.push((Choice { error: 0.0, cost }, exact));
        // Images of earlier steps, reused: only cached ones (one rendered now would cost what
        // the exact image costs).
        let mut starts: Vec<u32> =
            step.path.iter().map(|&s| tree.time.span(s).a).filter(|&a| (a as usize) < step.t).collect();
        starts.dedup();
        for a in starts {
            let item = tree.item(node, step.reuse_span(a), Kind::Data);
            let skipped = cache.skipped(&item);
            if skipped || cache.has_image(&item) {
                let error = step.item_error(&item, fp);
                all.push((Choice { error, cost: if skipped { 0.0 } else { composite } }, item));
            }
        }
    }
    all.sort_by(|x, y| x.0.cost.total_cmp(&y.0.cost).then(x.0.error.total_cmp(&y.0.error)));
    let mut kept: Vec<(Choice, Item)> = Vec::new();
    for c in all {
        if kept.last().is_none_or(|k| c.0.error < k.0.error) {
            kept.push(c);
        }
    }
    kept
}

/// The items of the frame at the step for `target` (squared error or cost in all; see
/// `error_budget`), children in `order`; `footprints` per node.
pub fn plan(
    step: &StepErrors,
    order: ViewOrder,
    footprints: &[Footprint],
    costs: &Costs,
    cache: &dyn Cache,
    target: Target,
) -> Plan {
    let tree = step.tree();
    let nodes = tree.octree.nodes.len();
    // For an error target the cost of an image rendered now is shared among the steps it can
    // serve; a cost target counts what the frame itself costs.
    let amortize = matches!(target, Target::Error(_));
    let options: Vec<Vec<(Choice, Item)>> =
        (0..nodes).into_par_iter().map(|n| node_choices(step, n, &footprints[n], costs, cache, amortize)).collect();
    let children = (0..nodes)
        .map(|n| {
            let mut out = [0usize; 8];
            let k = tree.children_in_order(n, order, &mut out);
            out[..k].to_vec()
        })
        .collect();
    let problem = Problem { children, choices: options.iter().map(|o| o.iter().map(|c| c.0).collect()).collect() };
    let picks = choose(&problem, target);
    let items = picks.picks.iter().map(|&(n, i)| options[n][i].1).collect();
    Plan { items, error: picks.error, cost: picks.cost, met: picks.met }
}

/// The predicted squared error of a frame of `items` at the step (any selection).
pub fn frame_error(step: &StepErrors, items: &[Item], footprints: &[Footprint]) -> f64 {
    items.par_iter().map(|item| step.item_error(item, &footprints[item.node as usize])).sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tsp::build::{build, BuildOptions};
    use crate::tsp::colour::ColourTable;
    use crate::tsp::Metric;
    use crate::volume::{Grid, MemorySeries};
    use std::sync::Arc;

    struct Nothing;
    impl Cache for Nothing {
        fn has_image(&self, _: &Item) -> bool {
            false
        }
        fn has_brick(&self, _: usize, _: usize) -> bool {
            false
        }
        fn skipped(&self, _: &Item) -> bool {
            false
        }
    }

    /// x < 16 in [0, 1], hidden by the transfer function; x >= 16 in [2, 3], visible.
    fn setup() -> (Arc<Tree>, ColourErrors, Vec<Footprint>) {
        let dims = [19, 9, 10];
        let mut data = Vec::new();
        for t in 0..6 {
            for z in 0..dims[2] {
                for y in 0..dims[1] {
                    for x in 0..dims[0] {
                        let v = 0.5 + 0.5 * ((x * 7 + y * 3 + z * 5 + t * 11) as f32 * 0.37).sin();
                        data.push(if x < 16 { v } else { v + 2.0 });
                    }
                }
            }
        }
        let s = MemorySeries::new(Grid::new(dims, [1.0; 3], [0.0; 3]).unwrap(), 6, data).unwrap();
        let tree = Arc::new(build(&s, BuildOptions { brick: 8, metric: Metric::Range }, &|_, _| {}).unwrap().0);
        let rgba = Arc::new(|v: f32| {
            let a = ((v - 1.5) * 0.2).clamp(0.0, 1.0);
            [a * 0.9, a * 0.5, a * 0.1, a]
        });
        let errors = ColourErrors::new(tree.clone(), ColourTable::new(rgba, tree.value_range, &[1.5])).unwrap();
        // Seen along z: the box's x-y face, its z depth.
        let footprints = tree
            .octree
            .nodes
            .iter()
            .map(|n| {
                let e: Vec<f64> = (0..3).map(|a| (n.hi[a] - n.lo[a]) as f64).collect();
                Footprint {
                    area: e[0] * e[1],
                    depth: e[2],
                    rect: (e[0] + 2.0) * (e[1] + 2.0),
                    samples: 2.0 * e[0] * e[1] * e[2],
                }
            })
            .collect();
        (tree, errors, footprints)
    }

    const COSTS: Costs = Costs { sample: 1e-5, brick: 0.05, mean_pixel: 1e-5, composite_pixel: 1e-6 };

    #[test]
    fn the_exact_frame_at_no_error_and_the_hidden_region_as_one_mean_at_any() {
        let (tree, errors, fp) = setup();
        let step = StepErrors::new(&errors, 3, None);
        let exact = plan(&step, ViewOrder::Ids, &fp, &COSTS, &Nothing, Target::Error(0.0));
        assert!(exact.met && exact.error == 0.0);
        let mut want: Vec<u32> = tree.octree.leaves.clone();
        let mut got: Vec<u32> = exact.items.iter().filter(|i| i.kind == Kind::Data).map(|i| i.node).collect();
        want.sort();
        got.sort();
        // The hidden leaves have MEAN items of no error that cost less than their data, but
        // for those whose samples by their +x face read the visible values beyond it.
        let hidden: Vec<u32> = want.iter().copied().filter(|&l| tree.octree.nodes[l as usize].hi[0] <= 8).collect();
        assert!(!hidden.is_empty());
        assert_eq!(got, want.iter().copied().filter(|l| !hidden.contains(l)).collect::<Vec<_>>());
        assert_eq!(frame_error(&step, &exact.items, &fp), 0.0);
        // Anything goes: the root as one MEAN item, the cheapest frame: over the span that
        // serves the most steps from 3 on, [0, 5] (its cost shared among 3, 4 and 5).
        let coarse = plan(&step, ViewOrder::Ids, &fp, &COSTS, &Nothing, Target::Error(f64::INFINITY));
        assert_eq!(coarse.items.len(), 1);
        assert_eq!(
            (coarse.items[0].node, coarse.items[0].kind, coarse.items[0].a, coarse.items[0].b),
            (0, Kind::Mean, 0, 5)
        );
        // For a time budget the frame's own cost counts: every span's MEAN costs the same, and
        // the one that errs least at step 3 is taken.
        let quick = plan(&step, ViewOrder::Ids, &fp, &COSTS, &Nothing, Target::Cost(0.0));
        assert!(!quick.met && quick.items.len() == 1 && quick.items[0].node == 0);
        assert!(quick.error <= coarse.error);
        // In between, the predicted error is the items' and within the budget, cheaper than exact.
        let budget = 0.3 * coarse.error;
        let mid = plan(&step, ViewOrder::Ids, &fp, &COSTS, &Nothing, Target::Error(budget));
        assert!(mid.met && mid.error <= budget && mid.cost < exact.cost && mid.cost > coarse.cost);
        assert!((frame_error(&step, &mid.items, &fp) - mid.error).abs() <= 1e-9 * mid.error);
        // A time budget: within it, better than the cheapest frame, and exact with room for all.
        let all = plan(&step, ViewOrder::Ids, &fp, &COSTS, &Nothing, Target::Cost(f64::INFINITY));
        assert_eq!(all.error, 0.0);
        let budget = 0.5 * (quick.cost + all.cost);
        let timed = plan(&step, ViewOrder::Ids, &fp, &COSTS, &Nothing, Target::Cost(budget));
        assert!(timed.met && timed.cost <= budget && timed.error < quick.error && timed.error > 0.0);
    }
}
