//! The traversal of section 3.2, made exact (DESIGN.md, "Traversal"): for each octree node the
//! time tree is searched for a span whose temporal error is below the temporal tolerance and
//! whose spatial error is below the spatial tolerance; the node becomes a MEAN item over that
//! span, or, failing that, a DATA item over the widest span that passed the temporal check
//! (leaves) or is refined into its children (inner nodes), in visibility order.
//!
//! The errors compared with the tolerances come from a `SpanErrors`: the build's statistics
//! (`DataErrors`, the tree's metric) or the colour errors under a transfer function
//! (`colour::ColourErrors`).

use super::colour::{scalar, ColourErrors};
use super::{Span, Tree};
use crate::error::{Error, Result};

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Kind {
    Mean = 0,
    Data = 1,
}

/// One selected (node, span, representation).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Item {
    pub node: u32,
    /// Index of the span in the time tree.
    pub span: u32,
    pub a: u32,
    pub b: u32,
    pub kind: Kind,
}

/// The order in which children are visited.
#[derive(Clone, Copy, Debug)]
pub enum ViewOrder {
    /// Ascending node id.
    Ids,
    /// Front to back for parallel rays of this direction (voxel space).
    Direction([f64; 3]),
    /// Front to back for rays from this eye point (voxel space).
    Eye([f64; 3]),
}

pub fn check_tolerance(name: &'static str, tol: f64) -> Result<()> {
    if tol.is_nan() || tol < 0.0 {
        return Err(Error::parameter(name, format!("must be >= 0 (inf allowed), got {tol}")));
    }
    Ok(())
}

pub fn check_step(tree: &Tree, t: i64) -> Result<usize> {
    if t < 0 || t as usize >= tree.steps {
        return Err(Error::StepOutOfRange { step: t, steps: tree.steps });
    }
    Ok(t as usize)
}

/// The spatial and temporal error of each (node, span) that the traversal compares with the
/// tolerances.
pub trait SpanErrors {
    fn spatial(&self, node: usize, span: usize) -> f64;
    fn temporal(&self, node: usize, span: usize) -> f64;
}

/// The statistics of the build (its metric, `range` or `cov`).
pub struct DataErrors<'a>(pub &'a Tree);

impl SpanErrors for DataErrors<'_> {
    #[inline]
    fn spatial(&self, node: usize, span: usize) -> f64 {
        self.0.stat(node, span).spatial_error
    }

    #[inline]
    fn temporal(&self, node: usize, span: usize) -> f64 {
        self.0.stat(node, span).temporal_error
    }
}

/// Colour errors: the largest channel's RMS in premultiplied RGBA per unit length.
impl SpanErrors for ColourErrors {
    fn spatial(&self, node: usize, span: usize) -> f64 {
        scalar(&ColourErrors::spatial(self, node, span))
    }

    fn temporal(&self, node: usize, span: usize) -> f64 {
        scalar(&ColourErrors::temporal(self, node, span))
    }
}

enum Check {
    Mean(usize),
    /// Failed; carries the widest span that passed the temporal check.
    Fail(usize),
}

impl Tree {
    /// The traversal with the build's statistics.
    pub fn select(&self, t: usize, spatial_tol: f64, temporal_tol: f64, order: ViewOrder) -> Result<Vec<Item>> {
        self.select_by(t, spatial_tol, temporal_tol, order, &DataErrors(self))
    }

    /// The traversal with the errors `errors` gives.
    pub fn select_by<E: SpanErrors + ?Sized>(
        &self,
        t: usize,
        spatial_tol: f64,
        temporal_tol: f64,
        order: ViewOrder,
        errors: &E,
    ) -> Result<Vec<Item>> {
        check_step(self, t as i64)?;
        check_tolerance("spatial_tol", spatial_tol)?;
        check_tolerance("temporal_tol", temporal_tol)?;
        let mut items = Vec::new();
        self.visit(0, t, spatial_tol, temporal_tol, order, errors, &mut items);
        Ok(items)
    }

    fn check<E: SpanErrors + ?Sized>(&self, node: usize, t: usize, ts: f64, tt: f64, errors: &E) -> Check {
        let mut s = 0;
        let mut widest = None;
        loop {
            // Step 1: temporal check; a time leaf always passes.
            while !self.time.span(s).is_leaf() && errors.temporal(node, s) >= tt {
                s = self.time.child_containing(s, t);
            }
            let widest = *widest.get_or_insert(s);
            // Step 2: spatial check.
            if errors.spatial(node, s) < ts {
                return Check::Mean(s);
            }
            if self.time.span(s).is_leaf() {
                return Check::Fail(widest);
            }
            s = self.time.child_containing(s, t);
        }
    }

    /// The item of `node` over time span `span` drawn as `kind`.
    pub fn item(&self, node: usize, span: usize, kind: Kind) -> Item {
        let Span { a, b } = self.time.span(span);
        Item { node: node as u32, span: span as u32, a, b, kind }
    }

    #[allow(clippy::too_many_arguments)]
    fn visit<E: SpanErrors + ?Sized>(
        &self,
        node: usize,
        t: usize,
        ts: f64,
        tt: f64,
        order: ViewOrder,
        errors: &E,
        out: &mut Vec<Item>,
    ) {
        match self.check(node, t, ts, tt, errors) {
            Check::Mean(s) => out.push(self.item(node, s, Kind::Mean)),
            Check::Fail(s) if self.octree.nodes[node].is_leaf() => out.push(self.item(node, s, Kind::Data)),
            Check::Fail(_) => {
                let mut children = [0usize; 8];
                let n = self.children_in_order(node, order, &mut children);
                for &c in &children[..n] {
                    self.visit(c, t, ts, tt, order, errors, out);
                }
            }
        }
    }

    /// Children of an inner node, front to back. Sorting by octant bits flipped where the far
    /// side comes first is a valid visibility order for axis-aligned split planes (it is the
    /// order of a BSP that splits by z, then y, then x), for parallel and perspective rays.
    pub fn children_in_order(&self, node: usize, order: ViewOrder, out: &mut [usize; 8]) -> usize {
        let n = &self.octree.nodes[node];
        let mut keyed = [(0u8, 0usize); 8];
        for (i, c) in n.children().enumerate() {
            let child = &self.octree.nodes[c];
            let mut key = 0u8;
            for a in 0..3 {
                let Some(split) = n.split[a] else { continue };
                let high = child.lo[a] >= split;
                let high_first = match order {
                    ViewOrder::Ids => false,
                    ViewOrder::Direction(d) => d[a] < 0.0,
                    ViewOrder::Eye(e) => e[a] >= split as f64,
                };
                if high != high_first {
                    key |= 1 << a;
                }
            }
            keyed[i] = (key, c);
        }
        let count = n.child_count as usize;
        keyed[..count].sort_unstable();
        for i in 0..count {
            out[i] = keyed[i].1;
        }
        count
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tsp::build::{build, BuildOptions};
    use crate::tsp::Metric;
    use crate::volume::{Grid, MemorySeries};

    fn tree() -> Tree {
        let dims = [24, 16, 9];
        let steps = 6;
        let mut data = Vec::new();
        for t in 0..steps {
            for z in 0..dims[2] {
                for y in 0..dims[1] {
                    for x in 0..dims[0] {
                        let v = if x < 8 { 1.0 } else { 1.0 + ((x * y + z + t * (x / 16)) % 7) as f32 * 0.1 };
                        data.push(v);
                    }
                }
            }
        }
        let s = MemorySeries::new(Grid::new(dims, [1.0; 3], [0.0; 3]).unwrap(), steps, data).unwrap();
        build(&s, BuildOptions { brick: 8, metric: Metric::Range }, &|_, _| {}).unwrap().0
    }

    #[test]
    fn zero_tolerance_selects_every_leaf_as_data_over_its_step() {
        let tree = tree();
        for t in 0..tree.steps {
            let items = tree.select(t, 0.0, 0.0, ViewOrder::Ids).unwrap();
            let leaves: Vec<u32> = items.iter().map(|i| i.node).collect();
            let mut want = tree.octree.leaves.clone();
            want.sort();
            let mut got = leaves.clone();
            got.sort();
            assert_eq!(got, want);
            assert!(items.iter().all(|i| i.kind == Kind::Data && i.a == t as u32 && i.b == t as u32));
        }
    }

    #[test]
    fn infinite_tolerance_selects_the_root_as_mean() {
        let tree = tree();
        let items = tree.select(3, f64::INFINITY, f64::INFINITY, ViewOrder::Ids).unwrap();
        assert_eq!(items.len(), 1);
        assert_eq!((items[0].node, items[0].a, items[0].b, items[0].kind), (0, 0, 5, Kind::Mean));
    }

    #[test]
    fn a_constant_region_becomes_mean_and_a_static_region_spans_all_steps() {
        let tree = tree();
        let items = tree.select(2, 1e-9, 1e-9, ViewOrder::Ids).unwrap();
        // The first leaves (x < 8) are constant over all steps: one MEAN item over [0, 5] each.
        assert!(items.iter().any(|i| i.kind == Kind::Mean && i.a == 0 && i.b == 5));
    }

    #[test]
    fn bad_tolerances_and_steps_are_refused() {
        let tree = tree();
        assert!(tree.select(6, 0.0, 0.0, ViewOrder::Ids).is_err());
        assert!(tree.select(0, -1.0, 0.0, ViewOrder::Ids).is_err());
        assert!(tree.select(0, 0.0, f64::NAN, ViewOrder::Ids).is_err());
    }
}
