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

/// Composites `images`, given front to back, into the premultiplied `target`, a region of
/// the frame whose top-left pixel is `origin` (x, y), `width` pixels a row; every image must
/// lie inside it. In parallel over bands of rows.
pub fn composite_into(target: &mut [[f32; 4]], origin: [usize; 2], width: usize, images: &[&PartialImage]) {
    target
        .par_chunks_mut(width * BAND)
        .enumerate()
        .for_each(|(b, band)| composite_band(band, origin, width, b, images));
}

/// The frame of `width x height` pixels that `images`, given front to back, composite to, in
/// straight alpha (`straight_alpha`'s), each band of rows converted while it is in cache.
pub fn composite_frame(width: usize, height: usize, images: &[&PartialImage]) -> Vec<f32> {
    let mut pixels = vec![[0.0f32; 4]; width * height];
    pixels.par_chunks_mut(width * BAND).enumerate().for_each(|(b, band)| {
        composite_band(band, [0, 0], width, b, images);
        band.iter_mut().for_each(unpremultiply);
    });
    pixels.into_flattened()
}

/// Band `b` of a region at `origin`: its rows composited from the images that reach it (a row
/// looks only at those: a frame of 300 rows and 512 small images asked every image of every row
/// before).
fn composite_band(band: &mut [[f32; 4]], origin: [usize; 2], width: usize, b: usize, images: &[&PartialImage]) {
    let (y0, y1) = (origin[1] + b * BAND, origin[1] + b * BAND + band.len() / width);
    let reaching: Vec<&PartialImage> =
        images.iter().copied().filter(|im| im.height > 0 && im.y0 < y1 && im.y0 + im.height > y0).collect();
    for (i, row) in band.chunks_mut(width).enumerate() {
        composite_row(row, origin, b * BAND + i, &reaching);
    }
}

/// Rows a task of `composite_into` and `composite_frame` composites.
const BAND: usize = 8;

/// Row `y` of a region at `origin` of the frame.
fn composite_row(row: &mut [[f32; 4]], origin: [usize; 2], y: usize, images: &[&PartialImage]) {
    for image in images {
        let Some(src) = image.row(origin[1] + y) else { continue };
        let x0 = image.x0 - origin[0];
        for (d, s) in row[x0..x0 + image.width].iter_mut().zip(src) {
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
    maximum_into(target, [0, 0], width, images);
}

/// `maximum` into a region of the frame whose top-left pixel is `origin` (as `composite_into`).
pub fn maximum_into(target: &mut [[f32; 4]], origin: [usize; 2], width: usize, images: &[&PartialImage]) {
    target.par_chunks_mut(width).enumerate().for_each(|(y, row)| {
        for image in images {
            let Some(src) = image.row(origin[1] + y) else { continue };
            let x0 = image.x0 - origin[0];
            for (d, s) in row[x0..x0 + image.width].iter_mut().zip(src) {
                d[0] = d[0].max(s[0]);
            }
        }
    });
}

/// The smallest region of the frame that holds every image with pixels: `[x0, y0, x1, y1]`
/// (end exclusive; all zero when none has any).
pub fn joint_footprint(images: &[&PartialImage]) -> [usize; 4] {
    images
        .iter()
        .filter(|i| i.width > 0 && i.height > 0)
        .fold(None, |acc: Option<[usize; 4]>, i| {
            let [x1, y1] = [i.x0 + i.width, i.y0 + i.height];
            Some(acc.map_or([i.x0, i.y0, x1, y1], |a| [a[0].min(i.x0), a[1].min(i.y0), a[2].max(x1), a[3].max(y1)]))
        })
        .unwrap_or([0; 4])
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
    pixels.par_chunks_mut(4096).for_each(|run| run.iter_mut().for_each(unpremultiply));
    pixels.into_flattened()
}

/// One premultiplied pixel in straight alpha (opacity at most 1; black where it is 0).
#[inline]
fn unpremultiply(p: &mut [f32; 4]) {
    let a = p[3].min(1.0);
    *p = if a > 0.0 { [(p[0] / a).min(1.0), (p[1] / a).min(1.0), (p[2] / a).min(1.0), a] } else { [0.0; 4] };
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Images of odd sizes and places (across bands, one empty, one at the last row) give the
    /// frame of compositing every pixel front to back on its own, bit for bit.
    #[test]
    fn a_frame_in_bands_is_every_pixel_composited_on_its_own() {
        let (w, h) = (37, 29);
        let place = [(0, 0, 37, 29), (3, 5, 11, 9), (20, 7, 17, 1), (5, 0, 0, 4), (30, 28, 7, 1), (1, 13, 30, 15)];
        let images: Vec<PartialImage> = place
            .iter()
            .enumerate()
            .map(|(k, &(x0, y0, width, height))| {
                let mut im = PartialImage::filled(x0, y0, width, height, [0.0; 4]);
                for (i, p) in im.pixels.iter_mut().enumerate() {
                    let a = ((i * 7 + k * 13) % 11) as f32 / 12.0;
                    *p = [a * 0.3, a * 0.6, a * 0.9, a];
                }
                im
            })
            .collect();
        let refs: Vec<&PartialImage> = images.iter().collect();
        let frame = composite_frame(w, h, &refs);
        for y in 0..h {
            for x in 0..w {
                let mut d = [0.0f32; 4];
                for im in &images {
                    if x >= im.x0 && x < im.x0 + im.width && y >= im.y0 && y < im.y0 + im.height {
                        over(&mut d, &im.pixels[(y - im.y0) * im.width + x - im.x0]);
                    }
                }
                unpremultiply(&mut d);
                assert_eq!(&frame[(y * w + x) * 4..][..4], &d, "pixel ({x}, {y})");
            }
        }
    }
}
