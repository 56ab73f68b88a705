//! The reference renderer: a plain monolithic ray march of the whole grid at one step. It shares
//! the camera, the sample positions, the sampling and the classification with the brick ray
//! caster, and nothing else (no tree, bricks, cache or partial images). It is the oracle that
//! the TSP renderer is tested against, so it stays simple.

use rayon::prelude::*;

use super::camera::View;
use super::composite::NO_SAMPLE;
use super::raycast::{March, OwnedBox};
use super::settings::Mode;
use super::transfer::{Classifier, Shading};
use crate::brick::Brick;
use crate::cancel::Cancel;
use crate::error::Result;
use crate::volume::Grid;

pub struct ReferenceImage {
    /// Premultiplied RGBA, row-major; in MIP mode the largest value in channel 0 (as a MIP
    /// partial image).
    pub pixels: Vec<[f32; 4]>,
    pub samples: u64,
}

/// Ray marches `whole`, the padded grid at one step (`Brick::whole`). Stops with
/// `Error::Interrupted` once `cancel` is set (read once per ray: at the smallest step a row of
/// rays through a large grid takes seconds).
#[allow(clippy::too_many_arguments)]
pub fn render_reference(
    grid: &Grid,
    whole: &Brick,
    view: &View,
    classifier: &Classifier,
    shading: Option<&Shading>,
    dt: f32,
    termination: f32,
    mode: Mode,
    cancel: &Cancel,
) -> Result<ReferenceImage> {
    let bounds = OwnedBox::grid(grid.dims);
    let march = March {
        block: whole.block(),
        classifier,
        shading,
        inv_spacing: grid.spacing.map(|s| (1.0 / s) as f32),
        dt,
        termination,
        skip: None,
        ceilings: None,
    };
    let empty = match mode {
        Mode::Composite => [0.0f32; 4],
        Mode::Mip => [NO_SAMPLE, 0.0, 0.0, 0.0],
    };
    let mut pixels = vec![empty; view.width * view.height];
    let samples = pixels
        .par_chunks_mut(view.width)
        .enumerate()
        .map(|(y, row)| {
            let mut samples = 0;
            for (x, px) in row.iter_mut().enumerate() {
                if cancel.is_set() {
                    break;
                }
                let ray = view.ray(x, y);
                if let Some((k0, k1)) = bounds.samples(&ray, dt) {
                    samples += match mode {
                        Mode::Composite => march.run(&ray, k0, k1, px).samples,
                        Mode::Mip => march.run_max(&ray, k0, k1, &mut px[0]).samples,
                    };
                }
            }
            samples
        })
        .sum();
    cancel.check()?;
    Ok(ReferenceImage { pixels, samples })
}
