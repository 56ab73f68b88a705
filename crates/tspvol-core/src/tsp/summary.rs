//! Value summaries of every (leaf, span), from which a transfer function gives the colour
//! error of an item without reading a voxel (`colour`): a histogram of the values for the
//! spatial error and a histogram of the voxels' temporal means, each bin with the voxels' RMS
//! deviation from their means, for the temporal error. They are computed in the build's one
//! pass over each leaf's bricks (`build::LeafPass` calls `LeafSummary`) and stored in format
//! version 2 (`docs/store.md`).
//!
//! Bins lie on a dyadic lattice over the series' value range: level l cuts the range into 2^l
//! equal cells, and a (leaf, span) keeps `bins` consecutive cells of the finest level at which
//! its own [min, max] spans at most that many. A span's range holds its children's, so its
//! level is at most theirs and each child cell lies inside one of its cells: a span's
//! histogram is the exact sum of its children's, and equals a histogram of the raw values on
//! the same lattice.
//!
//! Stored per (leaf, span), in `ceil(fraction * 65535)` (never 0 for a bin that holds a value):
//! - `place`: the level and first cell of its bins;
//! - `counts`: `bins` + 1 fractions of its values (voxels x steps): one per bin, then the
//!   missing ones;
//! - `deviation` (inner spans only, the T - 1 of them in preorder): per bin of the voxels'
//!   values at the span's first step (the step whose image a DATA item over the span shows),
//!   over the voxels finite at every step of the span, the fraction of the leaf's voxels in the
//!   bin and `ceil(sqrt(rms / (max - min)) * 65535)` of the RMS over the span's steps of their
//!   difference from that first value; then the fraction of voxels missing at some steps of
//!   the span only;
//! - `lines`: per axis (x, y, z), how much of the values' variance survives averaging along the
//!   brick: the variance of the means of its lines of voxels along that axis (each line at each
//!   step, over its finite voxels) over the variance of its values; then, for inner spans, the
//!   same for their changes in time: the mean square over the span of each line's mean's
//!   difference from its value at the first step (lines with a finite voxel at every step) over
//!   the voxels' (voxels finite at every step). Each as `ceil(ratio * 255)` in a byte, the
//!   ratio clamped to [0, 1] and 1 where nothing varies (the change ratios of a time leaf are
//!   0). A ray through the brick along an axis sees the line's mean, so the error of drawing
//!   the brick as one constant, or of reusing one step's image at another, shrinks by these
//!   ratios where the data vary within the brick, and not where they vary across bricks.

use super::TimeTree;
use crate::stats::{merge_in_place, Moments};

/// The finest level of the value lattice: 2^LEVELS cells over the series' range.
pub const LEVELS: u32 = 24;
/// A stored fraction is `ceil(fraction * FULL)`.
pub const FULL: u64 = u16::MAX as u64;
/// Line ratios per (leaf, span): three of the values, three of their changes.
pub const LINES: usize = 6;

/// Bins per (leaf, span) for a brick of side `brick`: 6 at 8 (so that the summaries stay
/// within 5% of the data even for small grids of part bricks: 3.7% for whole bricks), the
/// brick's side from 16 to 32 (0.95% at 16, 0.22% at 32), resolving steep transfer functions
/// where it costs little.
pub fn bins_for_brick(brick: usize) -> usize {
    if brick <= 8 {
        6
    } else {
        brick.min(32)
    }
}

/// Cells of the finest level over the series' value range.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Lattice {
    lo: f64,
    /// 2^LEVELS over the range; 0 when the range is empty (constant or missing data: every
    /// value is in cell 0).
    scale: f64,
}

impl Lattice {
    pub fn new(range: [f32; 2]) -> Lattice {
        let (lo, hi) = (range[0] as f64, range[1] as f64);
        if hi > lo {
            Lattice { lo, scale: (1u64 << LEVELS) as f64 / (hi - lo) }
        } else {
            Lattice { lo: if lo.is_finite() { lo } else { 0.0 }, scale: 0.0 }
        }
    }

    /// The finest cell of value `v`: `floor((v - lo) * scale)`, clamped to the lattice.
    #[inline]
    pub fn cell(&self, v: f64) -> u32 {
        let x = ((v - self.lo) * self.scale).floor();
        let last = (1u64 << LEVELS) - 1;
        if x >= last as f64 {
            last as u32
        } else if x > 0.0 {
            x as u32
        } else {
            0
        }
    }

    /// The value where cell `j` of `level` begins (the lattice's low end for an empty range).
    pub fn edge(&self, level: u32, j: u64) -> f64 {
        if self.scale == 0.0 {
            return self.lo;
        }
        self.lo + (j << (LEVELS - level)) as f64 / self.scale
    }
}

/// Where the bins of a (leaf, span) sit on the lattice.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Place {
    pub level: u32,
    pub first: u32,
}

impl Place {
    /// The finest level at which the cells of `min` and `max` are at most `bins` apart.
    pub fn of(lattice: &Lattice, min: f64, max: f64, bins: usize) -> Place {
        let (i0, i1) = (lattice.cell(min), lattice.cell(max));
        let mut level = LEVELS;
        while ((i1 >> (LEVELS - level)) - (i0 >> (LEVELS - level))) as usize >= bins {
            level -= 1;
        }
        Place { level, first: i0 >> (LEVELS - level) }
    }

    /// Bin of finest cell `cell`, clamped to the `bins` (a mean can round just outside the
    /// range of its values).
    #[inline]
    pub fn bin(&self, cell: u32, bins: usize) -> usize {
        ((cell >> (LEVELS - self.level)) as i64 - self.first as i64).clamp(0, bins as i64 - 1) as usize
    }

    pub fn pack(&self) -> u32 {
        (self.level << LEVELS) | self.first
    }

    pub fn unpack(packed: u32) -> Place {
        Place { level: packed >> LEVELS, first: packed & ((1 << LEVELS) - 1) }
    }

    /// The value interval of bin `k`.
    pub fn interval(&self, lattice: &Lattice, k: usize) -> [f64; 2] {
        let j = self.first as u64 + k as u64;
        [lattice.edge(self.level, j), lattice.edge(self.level, j + 1)]
    }
}

/// `ceil(part / whole * FULL)` in integers: a bin holding anything is never stored as 0.
pub fn fraction(part: u64, whole: u64) -> u16 {
    if whole == 0 {
        return 0;
    }
    ((part as u128 * FULL as u128).div_ceil(whole as u128)).min(FULL as u128) as u16
}

/// The stored code of an RMS deviation `rms` in a span whose values have width `width`.
pub fn deviation_code(rms: f64, width: f64) -> u16 {
    if !(rms > 0.0 && width > 0.0) {
        return 0;
    }
    ((rms / width).sqrt() * FULL as f64).ceil().min(FULL as f64) as u16
}

/// The RMS deviation a code stands for (at least the one it was made from).
pub fn deviation_of(code: u16, width: f64) -> f64 {
    let r = code as f64 / FULL as f64;
    r * r * width
}

/// The summaries of a whole tree, leaf-major (`[leaf * spans + span]`).
#[derive(Clone, Debug, PartialEq)]
pub struct Summary {
    pub bins: usize,
    pub lattice: Lattice,
    /// `Place::pack` per (leaf, span).
    pub place: Vec<u32>,
    /// `bins + 1` fractions per (leaf, span).
    pub counts: Vec<u16>,
    /// `(bins + 1) * 2` codes per (leaf, inner span), inner spans numbered in preorder; one row
    /// of zeros per leaf when the series has one step.
    pub deviation: Vec<u16>,
    /// Six line-variance ratios per (leaf, span): of the values along x, y, z, then of their
    /// changes in time.
    pub lines: Vec<u8>,
    /// The number of each span among the inner spans (`u32::MAX` for a time leaf).
    pub inner: Vec<u32>,
}

/// Inner span number of every span (`u32::MAX` for leaves), and how many rows the deviation
/// table has per leaf.
pub fn inner_spans(time: &TimeTree) -> (Vec<u32>, usize) {
    let mut next = 0;
    let inner = time
        .spans()
        .iter()
        .map(|s| {
            if s.is_leaf() {
                u32::MAX
            } else {
                next += 1;
                next - 1
            }
        })
        .collect();
    (inner, (next as usize).max(1))
}

impl Summary {
    pub fn bytes(&self) -> usize {
        self.place.len() * 4 + (self.counts.len() + self.deviation.len()) * 2 + self.lines.len()
    }

    /// The line-variance ratios of (leaf, span)'s values along x, y and z.
    pub fn lines(&self, leaf: usize, span: usize, spans: usize) -> [f64; 3] {
        let at = (leaf * spans + span) * LINES;
        std::array::from_fn(|a| self.lines[at + a] as f64 / u8::MAX as f64)
    }

    /// The line-variance ratios of (leaf, span)'s changes in time along x, y and z.
    pub fn change_lines(&self, leaf: usize, span: usize, spans: usize) -> [f64; 3] {
        let at = (leaf * spans + span) * LINES + 3;
        std::array::from_fn(|a| self.lines[at + a] as f64 / u8::MAX as f64)
    }

    pub fn place(&self, leaf: usize, span: usize, spans: usize) -> Place {
        Place::unpack(self.place[leaf * spans + span])
    }

    /// The `bins + 1` fractions of (leaf, span).
    pub fn counts(&self, leaf: usize, span: usize, spans: usize) -> &[u16] {
        let w = self.bins + 1;
        &self.counts[(leaf * spans + span) * w..(leaf * spans + span + 1) * w]
    }

    /// The `(bins + 1) * 2` deviation codes of (leaf, span), None for a time leaf.
    pub fn deviation(&self, leaf: usize, span: usize) -> Option<&[u16]> {
        let i = *self.inner.get(span)?;
        if i == u32::MAX {
            return None;
        }
        let rows = self.deviation.len() / ((self.bins + 1) * 2) / self.leaves().max(1);
        let w = (self.bins + 1) * 2;
        let at = (leaf * rows + i as usize) * w;
        Some(&self.deviation[at..at + w])
    }

    pub fn leaves(&self) -> usize {
        self.place.len() / self.inner.len().max(1)
    }

    /// Assembles the summaries of every leaf (in leaf order).
    pub fn assemble(bins: usize, lattice: Lattice, time: &TimeTree, leaves: Vec<LeafTables>) -> Summary {
        let (inner, _) = inner_spans(time);
        let mut s = Summary {
            bins,
            lattice,
            place: Vec::new(),
            counts: Vec::new(),
            deviation: Vec::new(),
            lines: Vec::new(),
            inner,
        };
        for leaf in leaves {
            s.place.extend(leaf.place);
            s.counts.extend(leaf.counts);
            s.deviation.extend(leaf.deviation);
            s.lines.extend(leaf.lines);
        }
        s
    }
}

/// One leaf's rows of the summary tables, once its pass is done: what `Summary::assemble` puts
/// together in leaf order, and what a build spread over processes sends from each leaf.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LeafTables {
    pub place: Vec<u32>,
    pub counts: Vec<u16>,
    pub deviation: Vec<u16>,
    pub lines: Vec<u8>,
}

impl LeafTables {
    /// The lengths of `place`, `counts`, `deviation` and `lines` for `bins` bins over `steps`
    /// steps (`2 T - 1` spans, `T - 1` of them inner; the deviation has a row even for one
    /// step, as `inner_spans` counts them).
    pub fn lengths(bins: usize, steps: usize) -> [usize; 4] {
        let spans = 2 * steps - 1;
        [spans, spans * (bins + 1), (steps - 1).max(1) * (bins + 1) * 2, spans * LINES]
    }
}

/// The summaries of one leaf, made during its pass over the time tree: `step` for each time
/// leaf, `span` for each inner span once its children are done.
pub struct LeafSummary {
    bins: usize,
    lattice: Lattice,
    voxels: u64,
    /// Own voxels per axis.
    dims: [usize; 3],
    /// Per span, the moments of the line means along x, y and z (exact, merged into parents).
    line_moments: Vec<[Moments; 3]>,
    /// Per line along each axis, the moments of its mean over the steps of the spans whose
    /// children are not merged yet (a stack in the order of the pass).
    line_stack: Vec<[LineMoments; 3]>,
    /// Per voxel, its value at the first step of those spans (NaN where missing), a stack the
    /// same way.
    first_stack: Vec<Vec<f64>>,
    /// Exact counts per span (`bins + 1` each) while the pass runs; merged into parents.
    exact: Vec<u64>,
    places: Vec<Place>,
    inner: Vec<u32>,
    pub place: Vec<u32>,
    pub counts: Vec<u16>,
    pub deviation: Vec<u16>,
    pub lines: Vec<u8>,
}

/// Per line, the count of steps with a finite voxel on it, the mean of its means and their M2,
/// and its mean at the span's first step (NaN when none of its voxels is finite then).
#[derive(Clone, Debug, Default)]
struct LineMoments {
    count: Vec<f64>,
    mean: Vec<f64>,
    m2: Vec<f64>,
    first: Vec<f64>,
}

impl LeafSummary {
    /// The summaries of a leaf of `dims` own voxels (x, y, z).
    pub fn new(bins: usize, lattice: Lattice, time: &TimeTree, dims: [usize; 3]) -> LeafSummary {
        let spans = time.len();
        let (inner, rows) = inner_spans(time);
        LeafSummary {
            bins,
            lattice,
            voxels: dims.iter().product::<usize>() as u64,
            dims,
            line_moments: vec![[Moments::EMPTY; 3]; spans],
            line_stack: Vec::new(),
            first_stack: Vec::new(),
            lines: vec![0; spans * LINES],
            exact: vec![0; spans * (bins + 1)],
            places: vec![Place::default(); spans],
            inner,
            place: vec![0; spans],
            counts: vec![0; spans * (bins + 1)],
            deviation: vec![0; rows * (bins + 1) * 2],
        }
    }

    /// The leaf's rows of the tables, once every span is done.
    pub fn into_tables(self) -> LeafTables {
        LeafTables { place: self.place, counts: self.counts, deviation: self.deviation, lines: self.lines }
    }

    fn store_counts(&mut self, s: usize, values: u64, m: &Moments) {
        let w = self.bins + 1;
        for k in 0..w {
            self.counts[s * w + k] = fraction(self.exact[s * w + k], values);
        }
        self.place[s] = self.places[s].pack();
        for a in 0..3 {
            let [lines, values] = [&self.line_moments[s][a], m].map(|m| m.m2 / m.count.max(1.0));
            self.lines[s * LINES + a] = ratio_code(lines, values);
        }
    }

    /// Time leaf `s`: the own voxels of one step (`values[i]` where `present[i]`), whose finite
    /// values have the moments `m`.
    pub fn step(&mut self, s: usize, values: &[f64], present: &[f64], m: &Moments) {
        let bins = self.bins;
        let place = if m.count > 0.0 { Place::of(&self.lattice, m.min, m.max, bins) } else { Place::default() };
        self.places[s] = place;
        let row = &mut self.exact[s * (bins + 1)..(s + 1) * (bins + 1)];
        for (&v, &p) in values.iter().zip(present) {
            if p > 0.0 {
                row[place.bin(self.lattice.cell(v), bins)] += 1;
            } else {
                row[bins] += 1;
            }
        }
        let lines = line_means(values, present, self.dims);
        self.line_moments[s] = std::array::from_fn(|a| {
            let finite: Vec<f64> = lines[a].iter().copied().filter(|v| !v.is_nan()).collect();
            two_pass(&finite)
        });
        self.line_stack.push(lines.map(|means| LineMoments {
            count: means.iter().map(|v| if v.is_nan() { 0.0 } else { 1.0 }).collect(),
            m2: vec![0.0; means.len()],
            mean: means.iter().map(|&v| if v.is_nan() { 0.0 } else { v }).collect(),
            first: means,
        }));
        self.first_stack.push(values.iter().zip(present).map(|(&v, &p)| if p > 0.0 { v } else { f64::NAN }).collect());
        self.store_counts(s, self.voxels, m);
    }

    /// Inner span `s` of `steps` steps with children `left` and `right`, whose values have
    /// the moments `m`; `mean`, `m2` and `count` are its voxels' moments over the span.
    #[allow(clippy::too_many_arguments)]
    pub fn span(
        &mut self,
        s: usize,
        (left, right): (usize, usize),
        steps: usize,
        m: &Moments,
        mean: &[f64],
        m2: &[f64],
        count: &[f64],
    ) {
        let bins = self.bins;
        let w = bins + 1;
        let place = if m.count > 0.0 { Place::of(&self.lattice, m.min, m.max, bins) } else { Place::default() };
        self.places[s] = place;
        for child in [left, right] {
            let from = self.places[child];
            debug_assert!(from.level >= place.level || self.exact[child * w..child * w + bins].iter().all(|&c| c == 0));
            for k in 0..bins {
                let c = self.exact[child * w + k];
                if c > 0 {
                    let cell = (from.first as u64 + k as u64) >> (from.level - place.level);
                    self.exact[s * w + (cell - place.first as u64) as usize] += c;
                }
            }
            self.exact[s * w + bins] += self.exact[child * w + bins];
        }
        self.line_moments[s] = std::array::from_fn(|a| self.line_moments[left][a].merge(&self.line_moments[right][a]));
        self.store_counts(s, self.voxels * steps as u64, m);

        // The voxels' differences over the span from their values at its first step: the sum
        // over the steps of (x - x_a)^2 is M2 + n (mean - x_a)^2.
        let n = steps as f64;
        let _ = self.first_stack.pop().expect("the right child's first values");
        let first = self.first_stack.pop().expect("the left child's first values");
        let mut voxels = vec![0u64; w];
        let mut sum_m2 = vec![0.0f64; bins];
        for i in 0..mean.len() {
            if count[i] == n {
                let k = place.bin(self.lattice.cell(first[i]), bins);
                voxels[k] += 1;
                sum_m2[k] += m2[i] + n * (mean[i] - first[i]).powi(2);
            } else if count[i] > 0.0 {
                voxels[bins] += 1; // missing at some steps only
            }
        }
        self.first_stack.push(first);
        let width = if m.count > 0.0 { m.max - m.min } else { 0.0 };
        let at = self.inner[s] as usize * w * 2;
        for k in 0..w {
            self.deviation[at + 2 * k] = fraction(voxels[k], self.voxels);
            if k < bins && voxels[k] > 0 {
                let rms = (sum_m2[k] / (voxels[k] as f64 * n)).max(0.0).sqrt();
                self.deviation[at + 2 * k + 1] = deviation_code(rms, width);
            }
        }

        // How the lines' means change over the span, against how the voxels do.
        let right_lines = self.line_stack.pop().expect("the right child's lines");
        let mut lines = self.line_stack.pop().expect("the left child's lines");
        let whole: usize = voxels[..bins].iter().sum::<u64>() as usize;
        let voxel_variance = sum_m2.iter().sum::<f64>() / (whole.max(1) as f64 * n);
        for a in 0..3 {
            let (acc, other) = (&mut lines[a], &right_lines[a]);
            let (mut sum, mut count) = (0.0f64, 0.0f64);
            for i in 0..acc.mean.len() {
                merge_in_place(
                    (&mut acc.count[i], &mut acc.mean[i], &mut acc.m2[i]),
                    (other.count[i], other.mean[i], other.m2[i]),
                );
                if acc.count[i] == n {
                    sum += acc.m2[i] + n * (acc.mean[i] - acc.first[i]).powi(2);
                    count += 1.0;
                }
            }
            self.lines[s * LINES + 3 + a] = ratio_code(sum / (count.max(1.0) * n), voxel_variance);
        }
        self.line_stack.push(lines);
    }
}

/// The means of the lines of voxels along x, y and z of one step's own voxels (x fastest;
/// `values[i]` where `present[i]`) over their finite voxels, NaN for a line with none; lines
/// in the order of their other two coordinates, the lower axis fastest.
fn line_means(values: &[f64], present: &[f64], [nx, ny, nz]: [usize; 3]) -> [Vec<f64>; 3] {
    let at = |x: usize, y: usize, z: usize| (z * ny + y) * nx + x;
    let line = |points: &mut dyn Iterator<Item = usize>| {
        let (mut sum, mut n) = (0.0, 0.0);
        for i in points {
            if present[i] > 0.0 {
                sum += values[i];
                n += 1.0;
            }
        }
        if n > 0.0 {
            sum / n
        } else {
            f64::NAN
        }
    };
    let along_x = (0..ny * nz).map(|yz| line(&mut (0..nx).map(|x| at(x, yz % ny, yz / ny)))).collect();
    let along_y = (0..nx * nz).map(|xz| line(&mut (0..ny).map(|y| at(xz % nx, y, xz / nx)))).collect();
    let along_z = (0..nx * ny).map(|xy| line(&mut (0..nz).map(|z| at(xy % nx, xy / nx, z)))).collect();
    [along_x, along_y, along_z]
}

/// Moments of f64 values in two passes (the mean, then the squared deviations from it).
fn two_pass(values: &[f64]) -> Moments {
    if values.is_empty() {
        return Moments::EMPTY;
    }
    let count = values.len() as f64;
    let mean = values.iter().sum::<f64>() / count;
    let (min, max) = values.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
    let m2 = if min == max { 0.0 } else { values.iter().map(|v| (v - mean).powi(2)).sum() };
    Moments { count, mean, m2, min, max }
}

/// `ceil(ratio * 255)` of a variance of line means over the voxels' (1 where the voxels do not
/// vary).
fn ratio_code(lines: f64, voxels: f64) -> u8 {
    if !(voxels > 0.0) {
        return u8::MAX;
    }
    ((lines / voxels).clamp(0.0, 1.0) * u8::MAX as f64).ceil() as u8
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn places_nest_and_hold_their_range() {
        let lattice = Lattice::new([-2.0, 3.0]);
        for (lo, hi) in [(-2.0, 3.0), (0.1, 0.1000001), (-1.0, 2.5), (2.9, 3.0), (-2.0, -2.0)] {
            let p = Place::of(&lattice, lo, hi, 8);
            let [a, _] = p.interval(&lattice, 0);
            let [_, b] = p.interval(&lattice, 7);
            assert!(a <= lo && hi <= b.max(3.0), "{lo} {hi}: {p:?} [{a}, {b}]");
            assert_eq!(p.bin(lattice.cell(lo), 8), 0);
            assert!(p.bin(lattice.cell(hi), 8) < 8);
            assert_eq!(Place::unpack(p.pack()), p);
            // A range inside another is at the same or a finer level.
            let inner = Place::of(&lattice, lo + (hi - lo) * 0.3, hi - (hi - lo) * 0.3, 8);
            assert!(inner.level >= p.level);
        }
        assert_eq!(Place::of(&lattice, 0.1, 0.1, 8).level, LEVELS);
    }

    #[test]
    fn fractions_round_up_and_deviation_codes_decode_to_at_least_their_value() {
        assert_eq!(fraction(0, 10), 0);
        assert_eq!(fraction(1, 1 << 40), 1);
        assert_eq!(fraction(10, 10), u16::MAX);
        assert_eq!(fraction(1, 2), 32768);
        for rms in [1e-9, 0.001, 0.1, 0.37, 0.5] {
            let code = deviation_code(rms, 1.0);
            assert!(deviation_of(code, 1.0) >= rms && deviation_of(code, 1.0) <= rms * 1.001 + 1e-8, "{rms}");
        }
        assert_eq!(deviation_code(0.0, 1.0), 0);
    }
}
