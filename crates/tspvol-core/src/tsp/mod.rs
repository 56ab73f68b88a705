//! The time-space partitioning tree: an octree skeleton whose every node holds a binary time
//! tree of statistics (Shen, Chiang and Ma 1999, section 3.1), the build, the error metrics and
//! the traversal that picks the items to render.

pub mod build;
pub mod colour;
pub mod metric;
pub mod octree;
pub mod plan;
pub mod summary;
pub mod target;
pub mod timetree;
pub mod traverse;

pub use metric::Metric;
pub use octree::{Node, Octree};
pub use timetree::{Span, TimeTree};
pub use traverse::{Item, Kind, ViewOrder};

use crate::volume::Grid;

/// Statistics of one (node, span) pair over the node's own finite voxels and the span's steps.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SpanStats {
    pub mean: f64,
    pub spatial_error: f64,
    pub temporal_error: f64,
    pub min: f64,
    pub max: f64,
}

impl SpanStats {
    /// A (node, span) with no finite voxel: nothing to draw, and no error.
    pub const EMPTY: SpanStats =
        SpanStats { mean: f64::NAN, spatial_error: 0.0, temporal_error: 0.0, min: f64::NAN, max: f64::NAN };

    pub fn is_empty(&self) -> bool {
        self.mean.is_nan()
    }
}

/// A built tree: skeleton, time tree and statistics. Voxels are not part of it; they come from
/// a brick source (memory or a store).
pub struct Tree {
    pub grid: Grid,
    pub steps: usize,
    pub brick: usize,
    pub metric: Metric,
    pub octree: Octree,
    pub time: TimeTree,
    /// `stats[node * time.len() + span]`.
    pub stats: Vec<SpanStats>,
    /// Value range over the voxels a leaf's samples can read at one step (own voxels and ghosts),
    /// `padded_range[leaf * steps + step]`; the transfer-function skip test reads it.
    pub padded_range: Vec<[f32; 2]>,
    /// Minimum and maximum of the whole series.
    pub value_range: [f32; 2],
    /// The value summaries of every (leaf, span) that colour errors are computed from; None
    /// for a tree read from a store written before they were (format version 1).
    pub summary: Option<summary::Summary>,
}

impl Tree {
    #[inline]
    pub fn stat(&self, node: usize, span: usize) -> &SpanStats {
        &self.stats[node * self.time.len() + span]
    }

    /// Bytes of the tree itself (skeleton, statistics, per-brick ranges), not counting voxels.
    pub fn bytes(&self) -> usize {
        self.octree.nodes.len() * std::mem::size_of::<Node>()
            + self.stats.len() * std::mem::size_of::<SpanStats>()
            + self.padded_range.len() * std::mem::size_of::<[f32; 2]>()
            + self.time.len() * std::mem::size_of::<Span>()
            + self.summary.as_ref().map_or(0, |s| s.bytes())
    }

    pub fn padded_range(&self, leaf: usize, step: usize) -> [f32; 2] {
        self.padded_range[leaf * self.steps + step]
    }
}
