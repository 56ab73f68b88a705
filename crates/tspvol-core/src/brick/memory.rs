//! Brick sources in memory: `MemoryBricks`, the padded brick of every (leaf, step), cut once
//! from the input while a tree is built and kept as the tree's only copy of its voxels (ghosts
//! make this `(B + 3)^3 / B^3` of the data for a grid of whole bricks of side B: 1.31 at
//! B = 32); and `StepBricks`, bricks cut on demand from a series held elsewhere.

use std::ops::Deref;
use std::sync::OnceLock;

use super::{Brick, BrickSink, BrickSource, Layout};
use crate::error::{Error, Result};
use crate::volume::{Grid, StepSource};

pub struct MemoryBricks {
    grid: Grid,
    steps: usize,
    layout: Layout,
    /// `bricks[step * leaves + leaf]`, each set once by the build.
    bricks: Vec<OnceLock<Brick>>,
}

impl MemoryBricks {
    /// Room for every brick of `steps` steps of `layout`; the build puts them in.
    pub fn new(grid: Grid, steps: usize, layout: Layout) -> Result<MemoryBricks> {
        if grid.dims != layout.dims {
            return Err(Error::Shape(format!(
                "the layout's grid {:?} is not the grid {:?} (x, y, z)",
                layout.dims, grid.dims
            )));
        }
        let bricks = (0..steps * layout.len()).map(|_| OnceLock::new()).collect();
        Ok(MemoryBricks { grid, steps, layout, bricks })
    }

    fn slot(&self, leaf: usize, step: usize) -> Result<&OnceLock<Brick>> {
        self.layout.leaf(leaf)?;
        if step >= self.steps {
            return Err(Error::StepOutOfRange { step: step as i64, steps: self.steps });
        }
        Ok(&self.bricks[step * self.layout.len() + leaf])
    }
}

impl BrickSink for MemoryBricks {
    fn put(&self, leaf: usize, step: usize, brick: Brick) -> Result<()> {
        let (_, dims) = self.layout.leaf(leaf)?.padded();
        if brick.dims != dims {
            return Err(Error::Shape(format!("the brick of leaf {leaf} is {:?}, its box needs {dims:?}", brick.dims)));
        }
        self.slot(leaf, step)?
            .set(brick)
            .map_err(|_| Error::parameter("build", format!("the brick of leaf {leaf} at step {step} was put twice")))
    }
}

impl BrickSource for MemoryBricks {
    fn grid(&self) -> &Grid {
        &self.grid
    }

    fn steps(&self) -> usize {
        self.steps
    }

    fn layout(&self) -> &Layout {
        &self.layout
    }

    fn brick(&self, leaf: usize, step: usize) -> Result<(Brick, usize)> {
        let brick = self.slot(leaf, step)?.get().ok_or_else(|| {
            Error::parameter("build", format!("the brick of leaf {leaf} at step {step} was never written"))
        })?;
        Ok((brick.clone(), brick.data.len() * std::mem::size_of::<f32>()))
    }
}

/// Bricks cut on demand from a step source held by `S`: owned (`Arc<MemorySeries>`) or
/// borrowed (`&dyn StepSource`). Nothing is copied ahead; each brick is cut when asked for.
pub struct StepBricks<S> {
    series: S,
    layout: Layout,
}

impl<S> StepBricks<S>
where
    S: Deref + Send + Sync,
    S::Target: StepSource,
{
    pub fn new(series: S, layout: Layout) -> Result<StepBricks<S>> {
        if series.grid().dims != layout.dims {
            return Err(Error::Shape(format!(
                "the layout's grid {:?} is not the series' grid {:?} (x, y, z)",
                layout.dims,
                series.grid().dims
            )));
        }
        Ok(StepBricks { series, layout })
    }
}

impl<S> BrickSource for StepBricks<S>
where
    S: Deref + Send + Sync,
    S::Target: StepSource,
{
    fn grid(&self) -> &Grid {
        self.series.grid()
    }

    fn steps(&self) -> usize {
        self.series.steps()
    }

    fn layout(&self) -> &Layout {
        &self.layout
    }

    fn brick(&self, leaf: usize, step: usize) -> Result<(Brick, usize)> {
        let brick = Brick::cut(&*self.series, step, self.layout.leaf(leaf)?)?;
        let bytes = brick.data.len() * std::mem::size_of::<f32>();
        Ok((brick, bytes))
    }

    fn step(&self, step: usize) -> Result<Vec<f32>> {
        let grid = self.series.grid();
        let mut values = vec![0.0; grid.voxels()];
        self.series.read_clamped(step, [0; 3], grid.dims, &mut values)?;
        Ok(values)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::brick::tests::layout;
    use crate::volume::MemorySeries;

    #[test]
    fn bricks_put_are_the_bricks_read_and_each_is_put_once() {
        let dims = [9, 6, 7];
        let grid = Grid::new(dims, [1.0; 3], [0.0; 3]).unwrap();
        let values: Vec<f32> = (0..2 * 9 * 6 * 7).map(|i| (i % 13) as f32).collect();
        let series = MemorySeries::new(grid.clone(), 2, values).unwrap();
        let cut = StepBricks::new(&series, layout(dims, 4)).unwrap();
        let held = MemoryBricks::new(grid, 2, layout(dims, 4)).unwrap();
        assert!(held.brick(0, 0).is_err(), "nothing written yet");
        for t in 0..2 {
            for leaf in 0..held.layout().len() {
                held.put(leaf, t, cut.brick(leaf, t).unwrap().0).unwrap();
            }
        }
        assert!(held.put(0, 1, cut.brick(0, 1).unwrap().0).is_err());
        assert!(held.brick(0, 2).is_err() && held.brick(held.layout().len(), 0).is_err());
        for t in 0..2 {
            assert_eq!(held.step(t).unwrap(), series.step(t));
            for leaf in 0..held.layout().len() {
                let (a, b) = (held.brick(leaf, t).unwrap().0, cut.brick(leaf, t).unwrap().0);
                assert_eq!((a.data, a.base, a.dims), (b.data, b.base, b.dims));
            }
        }
    }
}
