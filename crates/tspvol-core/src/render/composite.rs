//! Partial images and front-to-back compositing.

use rayon::prelude::*;

use crate::brick::cache::Weigh;

/// The premultiplied RGBA of one item over its screen footprint `[x0, x0 + width) x [y0, ...)`.
pub struct PartialImage {
    pub x0: usize,
    pub y0: usize,
    pub width: usize,
    pub height: usize,
    pub pixels: Vec<[f32; 4]>,
}

impl Weigh for PartialImage {
    fn bytes(&self) -> usize {
        self.pixels.len() * std::mem::size_of::<[f32; 4]>() + std::mem::size_of::<Self>()
    }
}

impl PartialImage {
    pub fn row(&self, y: usize) -> Option<&[[f32; 4]]> {
        (y >= self.y0 && y < self.y0 + self.height)
            .then(|| &self.pixels[(y - self.y0) * self.width..(y - self.y0 + 1) * self.width])
    }
}

/// Composites `images`, given front to back, into the premultiplied `target` (row-major,
/// `width` pixels a row), in parallel over rows.
pub fn composite(target: &mut [[f32; 4]], width: usize, images: &[&PartialImage]) {
    target.par_chunks_mut(width).enumerate().for_each(|(y, row)| composite_row(row, y, images));
}

/// The serial twin of `composite`.
pub fn composite_serial(target: &mut [[f32; 4]], width: usize, images: &[&PartialImage]) {
    target.chunks_mut(width).enumerate().for_each(|(y, row)| composite_row(row, y, images));
}

fn composite_row(row: &mut [[f32; 4]], y: usize, images: &[&PartialImage]) {
    for image in images {
        let Some(src) = image.row(y) else { continue };
        for (d, s) in row[image.x0..image.x0 + image.width].iter_mut().zip(src) {
            let t = 1.0 - d[3];
            d[0] += t * s[0];
            d[1] += t * s[1];
            d[2] += t * s[2];
            d[3] += t * s[3];
        }
    }
}

/// Premultiplied to straight alpha, flattened to `height * width * 4` floats: in place, in
/// parallel over runs of pixels.
pub fn straight_alpha(mut pixels: Vec<[f32; 4]>) -> Vec<f32> {
    pixels.par_chunks_mut(4096).for_each(|run| {
        for p in run {
            let a = p[3].min(1.0);
            *p = if a > 0.0 { [(p[0] / a).min(1.0), (p[1] / a).min(1.0), (p[2] / a).min(1.0), a] } else { [0.0; 4] };
        }
    });
    pixels.into_flattened()
}
