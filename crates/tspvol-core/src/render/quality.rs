//! What a frame is rendered for (`Quality`): DESIGN.md's tolerances, compared with the build's
//! statistics or with colour errors, or a target, a PSNR (the cheapest frame predicted to meet
//! it) or a time (the best predicted frame within it), planned by `tsp::plan` from the colour
//! errors under the renderer's transfer function, the screen footprint of every node and the
//! costs measured on earlier frames. Every composite frame of a tree with value summaries also
//! reports its predicted PSNR.

use std::sync::{Arc, Mutex};

use rayon::prelude::*;

use super::camera::{Camera, View};
use super::raycast::OwnedBox;
use super::transfer::{Classifier, TransferFunction};
use crate::error::{Error, Result};
use crate::tsp::colour::{check_summaries, ColourErrors, ColourTable};
use crate::tsp::plan::{Costs, Footprint, Seen, ALPHA_WEIGHT};
use crate::tsp::{Item, Tree};

/// What a frame is rendered for.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Quality {
    /// DESIGN.md's traversal with these tolerances, against the build's statistics or (with
    /// `colour`) the colour errors.
    Tolerances { spatial: f64, temporal: f64, colour: bool },
    /// The cheapest frame whose predicted PSNR against the exact frame is at least this many
    /// dB (+inf: the exact frame).
    Psnr(f64),
    /// The best predicted frame within this many milliseconds.
    Ms(f64),
}

impl Quality {
    pub fn tolerances(spatial: f64, temporal: f64) -> Quality {
        Quality::Tolerances { spatial, temporal, colour: false }
    }

    pub fn check(&self) -> Result<()> {
        match *self {
            Quality::Tolerances { spatial, temporal, .. } => {
                crate::tsp::traverse::check_tolerance("spatial_tol", spatial)?;
                crate::tsp::traverse::check_tolerance("temporal_tol", temporal)
            }
            Quality::Psnr(db) if !(db > 0.0) => {
                Err(Error::parameter("target_psnr", format!("must be a PSNR in dB above 0 (inf: exact), got {db}")))
            }
            Quality::Ms(ms) if !(ms > 0.0 && ms.is_finite()) => {
                Err(Error::parameter("target_ms", format!("must be a time in milliseconds above 0, got {ms}")))
            }
            _ => Ok(()),
        }
    }

    /// Whether the frame may reuse images of other steps and approximations.
    pub fn approximate(&self) -> bool {
        match *self {
            Quality::Tolerances { spatial, temporal, .. } => spatial > 0.0 || temporal > 0.0,
            Quality::Psnr(db) => db.is_finite(),
            Quality::Ms(_) => true,
        }
    }

    /// Whether it needs colour errors (and so value summaries).
    pub fn colour(&self) -> bool {
        !matches!(self, Quality::Tolerances { colour: false, .. })
    }

    /// The option that asks for colour errors, for messages.
    pub fn parameter(&self) -> &'static str {
        match self {
            Quality::Tolerances { .. } => "error",
            Quality::Psnr(_) => "target_psnr",
            Quality::Ms(_) => "target_ms",
        }
    }
}

/// The colour table of a transfer function prepared as `classifier` for samples `per_unit`
/// of its unit apart: each value's sample classification over the step, in premultiplied RGBA
/// per unit length.
pub fn colour_table(
    classifier: Arc<Classifier>,
    tf: &TransferFunction,
    value_range: [f32; 2],
    per_unit: f64,
) -> ColourTable {
    let breaks: Vec<f32> = tf.opacity.iter().map(|p| p[0] as f32).collect();
    let scale = (1.0 / per_unit) as f32;
    let rgba = Arc::new(move |v: f32| classifier.classify(v).map_or([0.0; 4], |q| q.map(|x| x * scale)));
    ColourTable::new(rgba, value_range, &breaks)
}

/// The colour errors of `tree` under `tf` for samples `step` voxel lengths apart.
pub fn colour_errors(
    tree: &Arc<Tree>,
    tf: &TransferFunction,
    step: f64,
    parameter: &'static str,
) -> Result<ColourErrors> {
    check_summaries(tree, parameter)?;
    super::settings::check_step(step)?;
    let l = tree.grid.voxel_length();
    let per_unit = step * l / tf.unit.unwrap_or(l);
    let classifier = Arc::new(tf.classifier(tree.value_range, per_unit)?);
    ColourErrors::new(tree.clone(), colour_table(classifier, tf, tree.value_range, per_unit))
}

/// The screen footprint of every node: the area its box covers (the convex hull of its eight
/// projected corners, clipped to the image), the mean length of the rays through it (its
/// volume over its projected area, in `unit`s: exact for a parallel projection, at the box's
/// centre for a perspective one), its partial image's rectangle and its samples at step `dt`.
pub fn footprints(tree: &Tree, camera: &Camera, view: &View, unit: f64, dt: f64) -> Vec<Footprint> {
    let g = &tree.grid;
    let forward = normalize(sub(camera.look_at, camera.position));
    let across = normalize(cross(forward, camera.up));
    let (w, h) = (view.width as f64, view.height as f64);
    tree.octree
        .nodes
        .iter()
        .map(|node| {
            let (lo, hi) = OwnedBox::new(node.lo, node.hi, g.dims).corners();
            let [x0, x1, y0, y1] = view.footprint(lo, hi);
            let rect = (x1.saturating_sub(x0) * y1.saturating_sub(y0)) as f64;
            let world = |v: [f64; 3]| -> [f64; 3] { std::array::from_fn(|a| g.origin[a] + v[a] * g.spacing[a]) };
            let (wlo, whi) = (world(lo), world(hi));
            // A flat box (one voxel thick) still holds a slab of samples one voxel length deep.
            let extent: [f64; 3] = std::array::from_fn(|a| (whi[a] - wlo[a]).max(g.voxel_length()));
            let volume = extent[0] * extent[1] * extent[2];
            let diagonal = (extent.iter().map(|e| e * e).sum::<f64>()).sqrt();
            let mut corners = Vec::with_capacity(8);
            for c in 0..8 {
                let p: [f64; 3] = std::array::from_fn(|a| if c >> a & 1 == 0 { wlo[a] } else { whi[a] });
                match view.project(p) {
                    Some(q) => corners.push(q),
                    None => break,
                }
            }
            let centre: [f64; 3] = std::array::from_fn(|a| 0.5 * (wlo[a] + whi[a]));
            let scale = match (view.project(centre), view.project(add(centre, across))) {
                (Some(a), Some(b)) => ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt(),
                _ => 0.0,
            };
            if corners.len() < 8 || !(scale > 0.0) {
                // The eye is inside or beside the box: it can cover the whole image.
                let depth = diagonal;
                return Footprint { area: w * h, depth: depth / unit, rect, samples: w * h * depth / dt };
            }
            let area = clipped_area(&hull(corners), w, h);
            let world_area = area / (scale * scale);
            let depth = if world_area > 0.0 { (volume / world_area).min(diagonal) } else { 0.0 };
            Footprint { area, depth: depth / unit, rect, samples: area * depth / dt }
        })
        .collect()
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    std::array::from_fn(|i| a[i] - b[i])
}

fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    std::array::from_fn(|i| a[i] + b[i])
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

fn normalize(a: [f64; 3]) -> [f64; 3] {
    let n = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
    if n > 0.0 {
        a.map(|v| v / n)
    } else {
        a
    }
}

/// The convex hull of points, counter-clockwise (Andrew's monotone chain).
fn hull(mut p: Vec<[f64; 2]>) -> Vec<[f64; 2]> {
    p.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    p.dedup();
    if p.len() < 3 {
        return p;
    }
    let turn = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]);
    let mut out: Vec<[f64; 2]> = Vec::with_capacity(2 * p.len());
    for pass in 0..2 {
        let start = out.len();
        let points: Box<dyn Iterator<Item = &[f64; 2]>> =
            if pass == 0 { Box::new(p.iter()) } else { Box::new(p.iter().rev()) };
        for &q in points {
            while out.len() >= start + 2 && turn(out[out.len() - 2], out[out.len() - 1], q) <= 0.0 {
                out.pop();
            }
            out.push(q);
        }
        out.pop();
    }
    out
}

/// The area of a convex polygon clipped to the rectangle [0, w] x [0, h] (Sutherland-Hodgman).
fn clipped_area(poly: &[[f64; 2]], w: f64, h: f64) -> f64 {
    let mut p = poly.to_vec();
    for (axis, bound, keep_below) in [(0, 0.0, false), (0, w, true), (1, 0.0, false), (1, h, true)] {
        if p.is_empty() {
            break;
        }
        let inside = |q: &[f64; 2]| if keep_below { q[axis] <= bound } else { q[axis] >= bound };
        let mut out = Vec::with_capacity(p.len() + 2);
        for i in 0..p.len() {
            let (a, b) = (p[i], p[(i + 1) % p.len()]);
            let (ia, ib) = (inside(&a), inside(&b));
            if ia {
                out.push(a);
            }
            if ia != ib {
                let t = (bound - a[axis]) / (b[axis] - a[axis]);
                out.push([a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])]);
            }
        }
        p = out;
    }
    let n = p.len();
    (0..n).map(|i| p[i][0] * p[(i + 1) % n][1] - p[(i + 1) % n][0] * p[i][1]).sum::<f64>().abs() * 0.5
}

/// The costs a renderer starts with (ms of one thread per unit), before it has measured its
/// own: about what the eight-lane march and the closed-form MEAN items take on a current core.
pub const DEFAULT_COSTS: Costs = Costs { sample: 4e-6, brick: 0.05, mean_pixel: 2e-5, composite_pixel: 2e-6 };

/// How much of each new measurement the running cost estimates take.
const LEARNING_RATE: f64 = 0.3;

/// The costs a renderer has measured, updated after each frame.
#[derive(Clone, Copy, Debug)]
pub struct Measured {
    pub costs: Costs,
    /// Per frame, the time outside rendering and compositing items (traversal and planning,
    /// the frame's own buffers).
    pub overhead_ms: f64,
}

impl Default for Measured {
    fn default() -> Self {
        Measured { costs: DEFAULT_COSTS, overhead_ms: 1.0 }
    }
}

/// One frame's work and time, for `Measured::learn`.
#[derive(Clone, Copy, Debug, Default)]
pub struct Work {
    pub data_ms: f64,
    pub data_samples: f64,
    pub mean_ms: f64,
    pub mean_pixels: f64,
    pub composite_ms: f64,
    pub composite_pixels: f64,
    pub bricks: f64,
    pub brick_ms: f64,
    pub overhead_ms: f64,
}

impl Measured {
    pub fn learn(&mut self, w: &Work) {
        let blend = |old: &mut f64, ms: f64, units: f64| {
            if units > 0.0 && ms > 0.0 {
                *old += LEARNING_RATE * (ms / units - *old);
            }
        };
        blend(&mut self.costs.sample, w.data_ms, w.data_samples);
        blend(&mut self.costs.mean_pixel, w.mean_ms, w.mean_pixels);
        blend(&mut self.costs.composite_pixel, w.composite_ms, w.composite_pixels);
        blend(&mut self.costs.brick, w.brick_ms, w.bricks);
        if w.overhead_ms > 0.0 {
            self.overhead_ms += LEARNING_RATE * (w.overhead_ms - self.overhead_ms);
        }
    }
}

/// A renderer's colour errors and its nodes' footprints under its current settings (made
/// when first needed, dropped when the settings change), the items of its last frame planned
/// for a PSNR, and its measured costs.
#[derive(Default)]
pub struct QualityState {
    errors: Mutex<Option<(u64, Arc<ColourErrors>)>>,
    footprints: Mutex<Option<(u64, Arc<Vec<Footprint>>)>>,
    kept: Mutex<Option<Kept>>,
    /// What the view adds over the kept plan's shared span.
    kept_seen: Mutex<Option<(u64, Arc<Seen>)>>,
    pub measured: Mutex<Measured>,
}

/// A frame's items planned for a PSNR target, under the settings of hash `key`.
struct Kept {
    key: u64,
    db: f64,
    items: Vec<Item>,
}

impl QualityState {
    /// The footprints under the settings of hash `key`, made by `make` when not held.
    pub fn footprints(&self, key: u64, make: impl FnOnce() -> Vec<Footprint>) -> Arc<Vec<Footprint>> {
        match held_or_made(&self.footprints, key, || Ok::<_, std::convert::Infallible>(make())) {
            Ok(fp) => fp,
        }
    }

    /// Keeps the items of a frame planned for `db` under the settings of hash `key`.
    pub fn keep(&self, key: u64, db: f64, items: &[Item]) {
        *self.kept.lock().unwrap_or_else(|e| e.into_inner()) = Some(Kept { key, db, items: items.to_vec() });
    }

    /// The kept items and what `meets` says of them (their error, when they meet the target),
    /// when they were planned for the same settings and target and every one can be drawn at
    /// step `t` (its span holds t). `meets` is given the items and the span they share (the
    /// shortest of theirs, all on t's path through the time tree; the root span for none).
    pub fn kept(
        &self,
        key: u64,
        db: f64,
        t: usize,
        meets: impl FnOnce(&[Item], usize) -> Option<f64>,
    ) -> Option<(Vec<Item>, f64)> {
        let held = self.kept.lock().unwrap_or_else(|e| e.into_inner());
        let kept = held.as_ref().filter(|k| k.key == key && k.db == db)?;
        if !kept.items.iter().all(|i| (i.a as usize) <= t && t <= i.b as usize) {
            return None;
        }
        let shared = kept.items.iter().min_by_key(|i| i.b - i.a).map_or(0, |i| i.span as usize);
        meets(&kept.items, shared).map(|error| (kept.items.clone(), error))
    }

    /// What the view adds over span `span` under the settings of hash `key`, made by `make`
    /// when not held.
    pub fn kept_seen(&self, key: u64, span: usize, make: impl FnOnce() -> Seen) -> Arc<Seen> {
        let key = key ^ (span as u64 + 1).wrapping_mul(0x9e37_79b9_7f4a_7c15);
        match held_or_made(&self.kept_seen, key, || Ok::<_, std::convert::Infallible>(make())) {
            Ok(seen) => seen,
        }
    }

    /// The colour errors under the settings of hash `key`, made by `make` when not held.
    pub fn errors(&self, key: u64, make: impl FnOnce() -> Result<ColourErrors>) -> Result<Arc<ColourErrors>> {
        held_or_made(&self.errors, key, make)
    }
}

/// What `slot` holds for `key`, or what `make` makes for it (then held in place of the rest).
fn held_or_made<T, E>(
    slot: &Mutex<Option<(u64, Arc<T>)>>,
    key: u64,
    make: impl FnOnce() -> std::result::Result<T, E>,
) -> std::result::Result<Arc<T>, E> {
    let mut held = slot.lock().unwrap_or_else(|e| e.into_inner());
    if let Some((k, value)) = held.as_ref() {
        if *k == key {
            return Ok(value.clone());
        }
    }
    let made = Arc::new(make()?);
    *held = Some((key, made.clone()));
    Ok(made)
}

/// What the view adds to the colour errors of the steps of time span `span` (`Seen`): the
/// squared components of the view direction in voxel space, and per leaf the square of the
/// transmittance in front of it and the colour behind its front face, from a coarse march of
/// `RAYS` x `RAYS` rays through the leaves' mean colours over the span (each ray records, for
/// every leaf it enters, the transmittance of what it crossed before and what it gathers from
/// there on; a leaf no ray meets keeps 1 and `ALPHA_WEIGHT`). A frame is planned with the
/// span `[t, t]` of its step; a kept plan is checked with the span its items share. `table`
/// gives opacity per unit length, `per_unit` is the sample step over the transfer function's
/// unit.
pub fn seen(
    tree: &Tree,
    camera: &Camera,
    view: &View,
    table: &ColourTable,
    span: usize,
    per_unit: f64,
    unit: f64,
) -> Seen {
    let g = &tree.grid;
    let forward = normalize(sub(camera.look_at, camera.position));
    let voxel = normalize(std::array::from_fn(|a| forward[a] / g.spacing[a]));
    let axes = voxel.map(|v| v * v);
    let brick = tree.brick;
    let cells: [usize; 3] = std::array::from_fn(|a| g.dims[a].div_ceil(brick));
    let mut lattice = vec![u32::MAX; cells[0] * cells[1] * cells[2]];
    let leaves = tree.octree.leaves.len();
    // A step of the march (a quarter brick, `length` units) through leaf l keeps keep[l] of the
    // light and adds gain[l] to the ray: the colour q per unit length of a sample of the leaf's
    // mean over the step, q (1 - e^-kL) / k for its optical depth k per unit length.
    let step = brick as f64 * g.voxel_length() / 4.0; // world units, the rays' parameter
    let length = step / unit;
    let (mut keep, mut gain) = (vec![1.0f64; leaves], vec![[0.0f64; 3]; leaves]);
    for (l, &id) in tree.octree.leaves.iter().enumerate() {
        let node = &tree.octree.nodes[id as usize];
        let c: [usize; 3] = std::array::from_fn(|a| node.lo[a] / brick);
        lattice[(c[2] * cells[1] + c[1]) * cells[0] + c[0]] = l as u32;
        let st = tree.stat(id as usize, span);
        if !st.is_empty() {
            let q = table.at(st.mean as f32);
            let a = (q[3] as f64 * per_unit).clamp(0.0, 1.0 - 1e-9);
            let k = -(1.0 - a).ln() / per_unit;
            let through = if k * length > 1e-9 { -(-k * length).exp_m1() / k } else { length };
            keep[l] = (-k * length).exp();
            gain[l] = [0, 1, 2].map(|c| q[c] as f64 * through);
        }
    }
    let inv_brick = 1.0 / brick as f64;
    // Per leaf: the sum over the rays that enter it of their squared transmittance there, the
    // count of those rays, and the sum of the colour behind its front face (what the rays
    // gather from entering it on, its own matter included, over their transmittance there: an
    // error in opacity at its front shows or hides all of that). Rows of rays in parallel.
    let hi: [f64; 3] = std::array::from_fn(|a| (g.dims[a] - 1) as f64);
    let row = |mut acc: SeenSums, j: usize| {
        // The visits of the ray being marched: (leaf, transmittance, colour gathered so far)
        // where each began.
        let mut entries: Vec<(u32, f64, [f64; 3])> = Vec::new();
        for i in 0..RAYS {
            let (px, py) = ((i * view.width) / RAYS, (j * view.height) / RAYS);
            let ray = view.ray(px.min(view.width - 1), py.min(view.height - 1));
            let (o, d) = (ray.origin.map(|v| v as f64), ray.dir.map(|v| v as f64));
            // The ray's parameter range inside the grid's box (voxel space, world parameter).
            let (mut s0, mut s1) = (0.0f64, f64::INFINITY);
            for a in 0..3 {
                if d[a].abs() < 1e-300 {
                    if o[a] < 0.0 || o[a] > hi[a] {
                        s1 = -1.0;
                    }
                    continue;
                }
                let (u, v) = ((0.0 - o[a]) / d[a], (hi[a] - o[a]) / d[a]);
                s0 = s0.max(u.min(v));
                s1 = s1.min(u.max(v));
            }
            let (mut transmittance, mut last) = (1.0f64, u32::MAX);
            let mut gathered = [0.0f64; 3];
            entries.clear();
            let mut s = s0;
            while s <= s1 {
                let c: [usize; 3] =
                    std::array::from_fn(|a| (((o[a] + d[a] * s).max(0.0) * inv_brick) as usize).min(cells[a] - 1));
                let leaf = lattice[(c[2] * cells[1] + c[1]) * cells[0] + c[0]];
                if leaf != u32::MAX {
                    let lf = leaf as usize;
                    if leaf != last {
                        entries.push((leaf, transmittance, gathered));
                        acc.front[lf] += transmittance * transmittance;
                        acc.count[lf] += 1;
                        last = leaf;
                    }
                    for (g, q) in gathered.iter_mut().zip(gain[lf]) {
                        *g += transmittance * q;
                    }
                    transmittance *= keep[lf];
                }
                s += step;
            }
            for &(leaf, at, at_entry) in &entries {
                if at > 1e-6 {
                    for c in 0..3 {
                        acc.behind[leaf as usize][c] += ((gathered[c] - at_entry[c]) / at).clamp(0.0, 1.0);
                    }
                }
            }
        }
        acc
    };
    // Fixed groups of rows, merged in order: the same sums whatever the threads.
    let groups: Vec<SeenSums> = (0..SEEN_GROUPS)
        .into_par_iter()
        .map(|k| (k * RAYS / SEEN_GROUPS..(k + 1) * RAYS / SEEN_GROUPS).fold(SeenSums::new(leaves), row))
        .collect();
    let SeenSums { front: sum, count, behind } =
        groups.into_iter().reduce(SeenSums::merge).expect("at least one group");
    let attenuation = sum.iter().zip(&count).map(|(&s, &n)| if n > 0 { s / n as f64 } else { 1.0 }).collect();
    // A leaf no ray crosses keeps the default weight (its error is judged as if unseen).
    let behind = behind
        .iter()
        .zip(&count)
        .map(|(b, &n)| if n > 0 { b.map(|v| v / n as f64) } else { [ALPHA_WEIGHT; 3] })
        .collect();
    Seen { axes, attenuation, behind }
}

/// `seen`'s sums per leaf over a set of rays.
struct SeenSums {
    front: Vec<f64>,
    count: Vec<u32>,
    behind: Vec<[f64; 3]>,
}

impl SeenSums {
    fn new(leaves: usize) -> SeenSums {
        SeenSums { front: vec![0.0; leaves], count: vec![0; leaves], behind: vec![[0.0; 3]; leaves] }
    }

    fn merge(mut self, other: SeenSums) -> SeenSums {
        for l in 0..self.front.len() {
            self.front[l] += other.front[l];
            self.count[l] += other.count[l];
            for c in 0..3 {
                self.behind[l][c] += other.behind[l][c];
            }
        }
        self
    }
}

/// Groups of rows of the coarse march taken in parallel.
const SEEN_GROUPS: usize = 4;

/// Rays per image side of the coarse march that estimates what lies in front of each leaf.
const RAYS: usize = 48;

#[cfg(test)]
mod tests {
    use super::*;

    /// Two leaves along z, seen down the z axis from above: the front one (z >= 16) of value
    /// `front`, the back one of 1. Values above 0.5 have opacity k per unit length and colour
    /// q; below, nothing.
    fn two_leaves(front: f32) -> (Seen, usize, usize, f64, f64) {
        use crate::tsp::build::{build, BuildOptions};
        use crate::tsp::Metric;
        use crate::volume::{Grid, MemorySeries};
        let dims = [16, 16, 32];
        let plane = dims[0] * dims[1];
        let data = (0..plane * dims[2]).map(|i| if i / plane < 16 { 1.0 } else { front }).collect();
        let series = MemorySeries::new(Grid::new(dims, [1.0; 3], [0.0; 3]).unwrap(), 1, data).unwrap();
        let tree = build(&series, BuildOptions { brick: 16, metric: Metric::Range }, &|_, _| {}).unwrap().0;
        let (k, q) = (0.05f32, 0.8f32);
        let rgba = Arc::new(move |v: f32| if v > 0.5 { [q * k, q * k, q * k, k] } else { [0.0; 4] });
        let table = ColourTable::new(rgba, [0.0, 1.0], &[0.5]);
        let camera = Camera::orbit(&tree.grid, 0.0, 0.0, 1.0, None).unwrap();
        let view = View::new(&camera, &tree.grid, 32, 32).unwrap();
        let per_unit = 0.5;
        let seen = seen(&tree, &camera, &view, &table, tree.time.leaf_of(0), per_unit, 1.0);
        let leaf =
            |z0: usize| tree.octree.leaves.iter().position(|&id| tree.octree.nodes[id as usize].lo[2] == z0).unwrap();
        // The march's density: the optical depth of a sample over its length.
        let density = -(1.0 - (k as f64 * per_unit)).ln() / per_unit;
        (seen, leaf(16), leaf(0), density, (q * k) as f64)
    }

    #[test]
    fn the_colour_behind_a_leaf_is_what_the_rays_gather_from_it_on_in_closed_form() {
        // The march takes steps of a quarter brick (4 units): 4 steps a leaf, give or take one
        // where a ray enters on a step's edge. Behind a leaf of n steps of density d and colour
        // c per unit length: c (1 - e^-4dn) / d.
        let gathered = |n: f64, d: f64, c: f64| c * (1.0 - (-4.0 * d * n).exp()) / d;
        let (seen, front, back, d, c) = two_leaves(0.0);
        let (lo, hi) = (gathered(3.0, d, c), gathered(5.0, d, c));
        for leaf in [front, back] {
            // Nothing in front of either, and the back leaf's colour behind both (the front
            // one's own matter is transparent).
            assert_eq!(seen.attenuation[leaf], 1.0);
            for v in seen.behind[leaf] {
                assert!(v > lo && v < hi, "leaf {leaf}: {v} not in ({lo}, {hi})");
            }
        }
        assert_eq!(seen.behind[front], seen.behind[back]);
        // Both leaves visible: behind the front one, its own matter and what shows through it
        // of the back one (the whole column); the back one seen through the front one.
        let (seen, front, back, d, c) = two_leaves(1.0);
        let column = gathered(8.0, d, c);
        for v in seen.behind[front] {
            assert!((v - column).abs() < 0.1 * column, "{v} against {column}");
        }
        for v in seen.behind[back] {
            assert!(v > gathered(3.0, d, c) && v < gathered(5.0, d, c));
        }
        let t2 = seen.attenuation[back];
        assert!(t2 > (-2.0 * 4.0 * d * 5.0).exp() && t2 < (-2.0 * 4.0 * d * 3.0).exp(), "{t2}");
        assert_eq!(seen.attenuation[front], 1.0);
    }

    #[test]
    fn a_kept_plan_serves_only_its_settings_target_and_span_and_only_while_it_meets_the_target() {
        use crate::tsp::Kind;
        let item = |a: u32, b: u32| Item { node: 0, span: 0, a, b, kind: Kind::Mean };
        let state = QualityState::default();
        let meets = |_: &[Item], _: usize| Some(1.5);
        assert!(state.kept(7, 40.0, 3, meets).is_none(), "nothing kept yet");
        state.keep(7, 40.0, &[item(2, 5), item(0, 7)]);
        assert_eq!(state.kept(7, 40.0, 3, meets).map(|k| (k.0.len(), k.1)), Some((2, 1.5)));
        assert_eq!(state.kept(7, 40.0, 5, meets).map(|k| k.0), Some(vec![item(2, 5), item(0, 7)]));
        assert!(state.kept(7, 40.0, 6, meets).is_none(), "step 6 is past an item's span");
        assert!(state.kept(7, 40.0, 1, meets).is_none(), "step 1 is before it");
        assert!(state.kept(8, 40.0, 3, meets).is_none(), "other settings");
        assert!(state.kept(7, 45.0, 3, meets).is_none(), "another target");
        assert!(state.kept(7, 40.0, 3, |_, _| None).is_none(), "predicted to miss the target at t");
        // The span the items share: the shorter one's.
        let shared = |_: &[Item], span: usize| Some(span as f64);
        let (a, b) = (Item { span: 4, ..item(2, 5) }, Item { span: 1, ..item(0, 7) });
        state.keep(7, 40.0, &[b, a]);
        assert_eq!(state.kept(7, 40.0, 3, shared).map(|k| k.1), Some(4.0));
    }

    #[test]
    fn hull_and_clipped_area_of_a_square_and_a_triangle() {
        let square = hull(vec![[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0], [1.0, 1.0], [2.0, 1.0]]);
        assert_eq!(square.len(), 4);
        assert!((clipped_area(&square, 10.0, 10.0) - 4.0).abs() < 1e-12);
        assert!((clipped_area(&square, 1.0, 10.0) - 2.0).abs() < 1e-12, "cut at x = 1");
        let triangle = hull(vec![[-1.0, 0.0], [3.0, 0.0], [-1.0, 4.0]]);
        // The part of the triangle x, y >= 0, x + y <= 3 inside [0, 10]^2.
        assert!((clipped_area(&triangle, 10.0, 10.0) - 4.5).abs() < 1e-12);
    }
}
