//! Partial images and their compositing: front to back (composite mode), or by maximum
//! (maximum intensity projection).

use rayon::prelude::*;

use super::transfer::Classifier;
use crate::brick::cache::Weigh;

/// The premultiplied RGBA of one item over its screen footprint `[x0, x0 + width) x [y0, ...)`;
/// in MIP mode, channel 0 holds the largest sample value of the pixel's ray in the item
/// (`NO_SAMPLE` where it took none) and the others are 0.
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
    /// An image of `width * height` pixels of `fill` at `(x0, y0)`.
    pub fn filled(x0: usize, y0: usize, width: usize, height: usize, fill: [f32; 4]) -> PartialImage {
        PartialImage { x0, y0, width, height, pixels: vec![fill; width * height] }
    }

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
            over(d, s);
        }
    }
}

/// `d += (1 - d.alpha) s`, one pixel in one 128-bit register (SSE2, which every x86-64 CPU
/// has); the compiler's own vectorisation spreads pixels over lanes with a load per channel.
#[inline(always)]
fn over(d: &mut [f32; 4], s: &[f32; 4]) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::*;
        // SAFETY: SSE2 is part of x86-64; both pointers are to four floats.
        unsafe {
            let dv = _mm_loadu_ps(d.as_ptr());
            let t = _mm_sub_ps(_mm_set1_ps(1.0), _mm_shuffle_ps::<0b11_11_11_11>(dv, dv));
            _mm_storeu_ps(d.as_mut_ptr(), _mm_add_ps(dv, _mm_mul_ps(t, _mm_loadu_ps(s.as_ptr()))));
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let t = 1.0 - d[3];
        *d = std::array::from_fn(|i| d[i] + t * s[i]);
    }
}

/// A MIP pixel whose ray took no sample (below every value).
pub const NO_SAMPLE: f32 = f32::NEG_INFINITY;

/// Combines MIP partial images into `target` (channel 0: largest value), in parallel over
/// rows; any order gives the same result.
pub fn maximum(target: &mut [[f32; 4]], width: usize, images: &[&PartialImage]) {
    target.par_chunks_mut(width).enumerate().for_each(|(y, row)| {
        for image in images {
            let Some(src) = image.row(y) else { continue };
            for (d, s) in row[image.x0..image.x0 + image.width].iter_mut().zip(src) {
                d[0] = d[0].max(s[0]);
            }
        }
    });
}

/// MIP values to straight RGBA, flattened to `height * width * 4` floats: the colour map at
/// the pixel's largest value, opaque where the opacity function is above zero there.
pub fn mip_image(mut pixels: Vec<[f32; 4]>, classifier: &Classifier) -> Vec<f32> {
    pixels.par_chunks_mut(4096).for_each(|run| {
        for p in run {
            let v = p[0];
            *p = if v > NO_SAMPLE && classifier.alpha(v) > 0.0 {
                let [r, g, b] = classifier.color(v);
                [r, g, b, 1.0]
            } else {
                [0.0; 4]
            };
        }
    });
    pixels.into_flattened()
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
