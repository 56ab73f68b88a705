//! The reference renderer: a plain monolithic ray march of the whole grid at one step. It shares
//! the camera, the sample positions, the sampling and the classification with the brick ray
//! caster, and nothing else (no tree, bricks, cache or partial images). It is the oracle that
//! the TSP renderer is tested against, so it stays simple.

use rayon::prelude::*;

use super::camera::View;
use super::raycast::{March, OwnedBox};
use super::transfer::{Classifier, Shading};
use crate::brick::Brick;
use crate::volume::Grid;

pub struct ReferenceImage {
    /// Premultiplied RGBA, row-major.
    pub pixels: Vec<[f32; 4]>,
    pub samples: u64,
}

/// Ray marches `whole`, the padded grid at one step (`Brick::whole`).
#[allow(clippy::too_many_arguments)]
pub fn render_reference(
    grid: &Grid,
    whole: &Brick,
    view: &View,
    classifier: &Classifier,
    shading: Option<&Shading>,
    dt: f32,
    termination: f32,
) -> ReferenceImage {
    let bounds = OwnedBox::grid(grid.dims);
    let march = March {
        block: whole.block(),
        classifier,
        shading,
        inv_spacing: grid.spacing.map(|s| (1.0 / s) as f32),
        dt,
        termination,
    };
    let mut pixels = vec![[0.0f32; 4]; view.width * view.height];
    let samples = pixels
        .par_chunks_mut(view.width)
        .enumerate()
        .map(|(y, row)| {
            let mut samples = 0;
            for (x, px) in row.iter_mut().enumerate() {
                let ray = view.ray(x, y);
                if let Some((k0, k1)) = bounds.samples(&ray, dt) {
                    samples += march.run(&ray, k0, k1, px);
                }
            }
            samples
        })
        .sum();
    ReferenceImage { pixels, samples }
}
