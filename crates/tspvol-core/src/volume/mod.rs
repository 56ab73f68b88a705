//! Grids, time series and trilinear sampling.

pub mod grid;
pub mod sample;
pub mod series;

pub use grid::Grid;
pub use sample::VoxelBlock;
pub use series::{MemorySeries, StepSource, StepView};
