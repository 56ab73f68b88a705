//! The octree skeleton, built branch-on-need (Wilhelms and Van Gelder): a node whose largest
//! extent is E lives in a virtual cube of side V = B * 2^k, the smallest such cube with V >= E,
//! and splits each axis whose extent exceeds V / 2 at `lo + V / 2`. Axes that already fit in half
//! the cube are not split, so a node has 2, 4 or 8 children and no empty ones; leaves have at
//! most B voxels per axis. The split points are powers of two times B from the origin, so bricks
//! are aligned to a regular lattice of B^3 cells and only the last brick along an axis is short.
//!
//! Node ids are assigned breadth first (the root is 0, a node's children are contiguous and
//! later than it), children in x-fastest order of their octant.

use crate::brick::{Layout, LeafBox};
use crate::error::{Error, Result};

#[derive(Clone, Debug, PartialEq)]
pub struct Node {
    /// Own voxels `[lo, hi)` per axis (x, y, z).
    pub lo: [usize; 3],
    pub hi: [usize; 3],
    pub parent: i32,
    pub first_child: u32,
    pub child_count: u8,
    /// Split coordinate per axis, if the node is split along it.
    pub split: [Option<usize>; 3],
    /// Index among the leaves (0..leaves), or -1 for an inner node.
    pub leaf: i32,
    pub depth: u8,
}

impl Node {
    pub fn is_leaf(&self) -> bool {
        self.child_count == 0
    }

    pub fn voxels(&self) -> usize {
        (0..3).map(|a| self.hi[a] - self.lo[a]).product()
    }

    pub fn children(&self) -> std::ops::Range<usize> {
        self.first_child as usize..self.first_child as usize + self.child_count as usize
    }
}

pub struct Octree {
    pub nodes: Vec<Node>,
    /// Node id of each leaf, in ascending node id.
    pub leaves: Vec<u32>,
}

pub fn check_brick(brick: usize) -> Result<()> {
    if !(8..=128).contains(&brick) || !brick.is_power_of_two() {
        return Err(Error::parameter("brick", format!("must be a power of two from 8 to 128, got {brick}")));
    }
    Ok(())
}

/// Leaf bricks of side `brick` over a grid of `dims` voxels: the lattice cells of that side
/// that the grid meets (the octree's leaves, docs/design.md); `usize::MAX` when the count
/// does not fit.
pub fn leaf_count(dims: [usize; 3], brick: usize) -> usize {
    dims.iter().try_fold(1usize, |n, &d| n.checked_mul(d.div_ceil(brick.max(1)))).unwrap_or(usize::MAX)
}

/// The most leaves a tree may have, which bounds what a grid size alone (from a caller or
/// from a store's metadata) makes the core allocate for the octree and the layout before any
/// voxel is read: a few GB at most. An 8192^3 grid in bricks of 32 has this many leaves.
pub const MAX_LEAVES: usize = 1 << 24;
/// The most steps a series may have (span bounds are 32-bit; the time tree has 2T - 1 spans).
pub const MAX_STEPS: usize = 1 << 20;
/// The most (node, span) statistics a tree may hold, counting the nodes at their upper bound
/// (2 leaves - 1): 40 bytes each in memory and on disk, so at most about 10 GB of tables. A
/// 1024^3 grid in bricks of 32 over 1000 steps needs 131 million; 2048^3 over 250 steps, 261
/// million.
pub const MAX_STATS: usize = 1 << 28;

/// The sizes of the tree of a series of `steps` steps over `dims` voxels (x, y, z) in bricks
/// of `brick`, checked against the limits above before anything of that size is allocated.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TreeSize {
    pub leaves: usize,
    pub steps: usize,
    /// Time spans, 2T - 1.
    pub spans: usize,
    /// The most octree nodes the leaves can need (each inner node has at least two children).
    pub max_nodes: usize,
}

impl TreeSize {
    pub fn check(dims: [usize; 3], brick: usize, steps: usize) -> Result<TreeSize> {
        check_brick(brick)?;
        let leaves = leaf_count(dims, brick);
        if leaves > MAX_LEAVES {
            let count = if leaves == usize::MAX {
                "more leaves than can be counted".to_string()
            } else {
                format!("{leaves} leaves")
            };
            return Err(Error::Shape(format!(
                "a grid of (nz, ny, nx) = ({}, {}, {}) in bricks of {brick} has {count}; a tree may have at most \
                 {MAX_LEAVES} (a larger brick gives fewer)",
                dims[2], dims[1], dims[0]
            )));
        }
        if !(1..=MAX_STEPS).contains(&steps) {
            return Err(Error::Shape(format!("a series must have 1 to {MAX_STEPS} steps, got {steps}")));
        }
        let (spans, max_nodes) = (2 * steps - 1, 2 * leaves - 1);
        if max_nodes.saturating_mul(spans) > MAX_STATS {
            return Err(Error::Shape(format!(
                "{leaves} leaves over {steps} steps need up to {max_nodes} x {spans} statistics, more than the \
                 {MAX_STATS} a tree may hold (a larger brick, or fewer steps per store)"
            )));
        }
        Ok(TreeSize { leaves, steps, spans, max_nodes })
    }
}

/// DESIGN.md's default brick: the largest power of two from 8 to 32 that gives at least 64
/// leaves (8 when none does), so that the tree has something to choose from on small grids
/// and bricks stay large enough to amortise their ghosts on big ones.
pub fn default_brick(dims: [usize; 3]) -> usize {
    [32, 16, 8].into_iter().find(|&b| leaf_count(dims, b) >= 64).unwrap_or(8)
}

impl Octree {
    /// The octree of a grid of `dims` voxels in bricks of `brick`; a grid of more than
    /// `MAX_LEAVES` bricks is refused before anything is allocated.
    pub fn build(dims: [usize; 3], brick: usize) -> Result<Octree> {
        let leaf_total = TreeSize::check(dims, brick, 1)?.leaves;
        let mut nodes = Vec::with_capacity(2 * leaf_total - 1);
        nodes.push(Node {
            lo: [0; 3],
            hi: dims,
            parent: -1,
            first_child: 0,
            child_count: 0,
            split: [None; 3],
            leaf: -1,
            depth: 0,
        });
        let mut leaves = Vec::with_capacity(leaf_total);
        let mut next = 0;
        while next < nodes.len() {
            let id = next;
            next += 1;
            let (lo, hi) = (nodes[id].lo, nodes[id].hi);
            let extent: [usize; 3] = std::array::from_fn(|a| hi[a] - lo[a]);
            let largest = *extent.iter().max().expect("three axes");
            if largest <= brick {
                nodes[id].leaf = leaves.len() as i32;
                leaves.push(id as u32);
                continue;
            }
            let mut side = brick;
            while side < largest {
                side *= 2;
            }
            let half = side / 2;
            let split: [Option<usize>; 3] = std::array::from_fn(|a| (extent[a] > half).then_some(lo[a] + half));
            nodes[id].split = split;
            nodes[id].first_child = nodes.len() as u32;
            for octant in 0..8usize {
                let high = [octant & 1 != 0, octant & 2 != 0, octant & 4 != 0];
                if (0..3).any(|a| high[a] && split[a].is_none()) {
                    continue;
                }
                let clo = std::array::from_fn(|a| match (split[a], high[a]) {
                    (Some(s), true) => s,
                    _ => lo[a],
                });
                let chi = std::array::from_fn(|a| match (split[a], high[a]) {
                    (Some(s), false) => s,
                    _ => hi[a],
                });
                nodes.push(Node {
                    lo: clo,
                    hi: chi,
                    parent: id as i32,
                    first_child: 0,
                    child_count: 0,
                    split: [None; 3],
                    leaf: -1,
                    depth: nodes[id].depth + 1,
                });
                nodes[id].child_count += 1;
            }
        }
        Ok(Octree { nodes, leaves })
    }

    pub fn len(&self) -> usize {
        self.nodes.len()
    }

    /// Where the leaves' bricks sit: leaf l is node `leaves[l]`.
    pub fn layout(&self) -> Layout {
        let leaves =
            self.leaves.iter().map(|&id| LeafBox { lo: self.nodes[id as usize].lo, hi: self.nodes[id as usize].hi });
        Layout { dims: self.nodes[0].hi, leaves: leaves.collect() }
    }

    pub fn is_empty(&self) -> bool {
        self.nodes.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check_partition(dims: [usize; 3], brick: usize) {
        let tree = Octree::build(dims, brick).unwrap();
        let mut count = vec![0u8; dims.iter().product()];
        for &l in &tree.leaves {
            let n = &tree.nodes[l as usize];
            assert!((0..3).all(|a| n.hi[a] - n.lo[a] <= brick && n.hi[a] > n.lo[a]));
            for z in n.lo[2]..n.hi[2] {
                for y in n.lo[1]..n.hi[1] {
                    for x in n.lo[0]..n.hi[0] {
                        count[(z * dims[1] + y) * dims[0] + x] += 1;
                    }
                }
            }
        }
        assert!(count.iter().all(|&c| c == 1), "leaves must partition the grid");
        for (id, n) in tree.nodes.iter().enumerate() {
            if !n.is_leaf() {
                assert!([2, 4, 8].contains(&n.child_count));
                let child_voxels: usize = n.children().map(|c| tree.nodes[c].voxels()).sum();
                assert_eq!(child_voxels, n.voxels());
                for c in n.children() {
                    assert_eq!(tree.nodes[c].parent, id as i32);
                    assert!(c > id);
                }
            }
        }
    }

    #[test]
    fn branch_on_need_partitions_odd_grids() {
        check_partition([37, 23, 50], 8);
        check_partition([512, 64, 64], 32);
        check_partition([67, 209, 49], 32);
        check_partition([1, 1, 1], 8);
        check_partition([129, 3, 17], 16);
    }

    #[test]
    fn shock_sized_grid_has_sixty_four_leaves() {
        let tree = Octree::build([512, 64, 64], 32).unwrap();
        assert_eq!(tree.leaves.len(), 16 * 2 * 2);
        assert_eq!(tree.nodes[0].child_count, 2);
    }

    #[test]
    fn brick_must_be_a_power_of_two_in_range() {
        for b in [0, 4, 12, 256] {
            assert!(Octree::build([10, 10, 10], b).is_err());
        }
    }

    #[test]
    fn the_default_brick_gives_at_least_64_leaves_when_it_can() {
        assert_eq!(default_brick([512, 64, 64]), 32); // 16 x 2 x 2 = 64 leaves
        assert_eq!(default_brick([64, 64, 64]), 16); // 8 leaves at 32, 64 at 16
        assert_eq!(default_brick([30, 20, 10]), 8); // 4 x 3 x 2 = 24 at 8: none has 64
        assert_eq!(default_brick([1024, 1024, 1024]), 32);
        for dims in [[512, 64, 64], [64, 64, 64], [33, 65, 17]] {
            let b = default_brick(dims);
            assert_eq!(Octree::build(dims, b).unwrap().leaves.len(), leaf_count(dims, b));
        }
    }
}
