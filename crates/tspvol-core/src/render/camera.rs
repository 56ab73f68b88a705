//! Cameras and the rays they cast. World units as in `volume::Grid`; rays are handed to the ray
//! caster in voxel space (position and direction divided by the spacing) with the ray parameter
//! still in world length, so `dt` is the step in world units.

use crate::error::{Error, Result};
use crate::tsp::ViewOrder;
use crate::volume::Grid;

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Projection {
    /// Parallel rays; `height` is the view's height in world units (None frames the volume:
    /// the grid box's diagonal).
    Orthographic { height: Option<f64> },
    /// Rays from the eye; vertical field of view in degrees.
    Perspective { fov: f64 },
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    pub position: [f64; 3],
    pub look_at: [f64; 3],
    pub up: [f64; 3],
    pub projection: Projection,
}

impl Camera {
    /// A camera framing the whole grid from the direction (cos el sin az, sin el, cos el cos az)
    /// (azimuth 0 looks from the +z side), up = +y (+z when looking straight down or up).
    pub fn orbit(grid: &Grid, azimuth: f64, elevation: f64, zoom: f64, fov: Option<f64>) -> Result<Camera> {
        if !(zoom.is_finite() && zoom > 0.0) {
            return Err(Error::parameter("camera zoom", format!("must be finite and > 0, got {zoom}")));
        }
        if !(azimuth.is_finite() && elevation.is_finite()) {
            return Err(Error::parameter("camera", "azimuth and elevation must be finite"));
        }
        let (az, el) = (azimuth.to_radians(), elevation.to_radians());
        let dir = [el.cos() * az.sin(), el.sin(), el.cos() * az.cos()];
        let center = grid.center();
        let diagonal = grid.diagonal();
        let (distance, projection) = match fov {
            None => (diagonal, Projection::Orthographic { height: Some(diagonal / zoom) }),
            Some(f) => {
                check_fov(f)?;
                (0.5 * diagonal / (0.5 * f.to_radians()).sin() / zoom, Projection::Perspective { fov: f })
            }
        };
        let up = if el.cos().abs() < 1e-9 { [0.0, 0.0, 1.0] } else { [0.0, 1.0, 0.0] };
        Ok(Camera { position: std::array::from_fn(|a| center[a] + distance * dir[a]), look_at: center, up, projection })
    }
}

fn check_fov(fov: f64) -> Result<()> {
    if !(fov.is_finite() && fov > 0.0 && fov < 180.0) {
        return Err(Error::Camera(format!("fov must be in (0, 180) degrees, got {fov}")));
    }
    Ok(())
}

/// A ray in voxel space: sample k sits at `origin + dir * (k * dt)`.
#[derive(Clone, Copy, Debug)]
pub struct Ray {
    pub origin: [f32; 3],
    pub dir: [f32; 3],
    /// Unit direction in world space (for the head light).
    pub world_dir: [f32; 3],
}

/// A camera prepared for one grid and image size.
#[derive(Clone, Debug)]
pub struct View {
    pub width: usize,
    pub height: usize,
    position: [f64; 3],
    forward: [f64; 3],
    right: [f64; 3],
    up: [f64; 3],
    /// Orthographic: half extents in world units. Perspective: tangents of the half angles.
    half: [f64; 2],
    perspective: bool,
    origin: [f64; 3],
    spacing: [f64; 3],
    /// Perspective: the eye in voxel space, as every ray starts.
    eye: [f32; 3],
    /// Orthographic: the direction of every ray in voxel and world space.
    parallel: ([f32; 3], [f32; 3]),
    /// Pixel (x, y)'s ray as `base + x * dx + y * dy`: orthographic, its origin in voxel
    /// space; perspective, its direction in world space before normalisation.
    pixel: [[f64; 3]; 3],
    inv_spacing: [f64; 3],
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

fn normalize(a: [f64; 3]) -> Option<[f64; 3]> {
    let n = dot(a, a).sqrt();
    (n > 1e-300 && n.is_finite()).then(|| a.map(|v| v / n))
}

pub const MAX_IMAGE_SIDE: usize = 16384;

/// The farthest a ray may start from the grid's origin, in voxels along each axis (2^20).
pub const MAX_RAY_ORIGIN: f64 = (1u64 << 20) as f64;

pub fn check_image_size(width: usize, height: usize) -> Result<()> {
    for (name, v) in [("width", width), ("height", height)] {
        if v == 0 || v > MAX_IMAGE_SIDE {
            return Err(Error::parameter(
                "image size",
                format!("{name} must be 1 to {MAX_IMAGE_SIDE} pixels, got {v}"),
            ));
        }
    }
    Ok(())
}

impl Camera {
    /// Checks what can be checked without a grid: finite vectors, a viewing direction, an up
    /// vector not along it, the field of view and the orthographic view height.
    pub fn validate(&self) -> Result<()> {
        self.axes().map(|_| ())
    }

    /// The unit forward, right and up vectors of the image plane, after `validate`'s checks.
    fn axes(&self) -> Result<([f64; 3], [f64; 3], [f64; 3])> {
        let finite = |v: [f64; 3]| v.iter().all(|c| c.is_finite());
        if !(finite(self.position) && finite(self.look_at) && finite(self.up)) {
            return Err(Error::Camera("position, look_at and up must be finite".into()));
        }
        let to_target: [f64; 3] = std::array::from_fn(|a| self.look_at[a] - self.position[a]);
        let forward = normalize(to_target).ok_or_else(|| Error::Camera("position and look_at coincide".into()))?;
        let right = normalize(cross(forward, self.up))
            .ok_or_else(|| Error::Camera("up is zero or parallel to the viewing direction".into()))?;
        match self.projection {
            Projection::Orthographic { height: Some(h) } if !(h.is_finite() && h > 0.0) => {
                return Err(Error::Camera(format!("orthographic view height must be finite and > 0, got {h}")));
            }
            Projection::Perspective { fov } => check_fov(fov)?,
            _ => {}
        }
        Ok((forward, right, cross(right, forward)))
    }
}

impl View {
    pub fn new(camera: &Camera, grid: &Grid, width: usize, height: usize) -> Result<View> {
        check_image_size(width, height)?;
        let (forward, right, up) = camera.axes()?;
        let aspect = width as f64 / height as f64;
        let (half, perspective) = match camera.projection {
            Projection::Orthographic { height: h } => {
                let h = h.unwrap_or_else(|| grid.diagonal());
                if !(h.is_finite() && h > 0.0) {
                    return Err(Error::Camera(format!("orthographic view height must be finite and > 0, got {h}")));
                }
                ([0.5 * h * aspect, 0.5 * h], false)
            }
            Projection::Perspective { fov } => {
                let t = (0.5 * fov.to_radians()).tan();
                ([t * aspect, t], true)
            }
        };
        // sx = (2 (x + 0.5) / width - 1) half[0] and sy = (1 - 2 (y + 0.5) / height) half[1]
        // as x and y times a scale plus an offset, folded with the image plane's axes.
        let (sx_scale, sx_offset) = (2.0 * half[0] / width as f64, half[0] / width as f64 - half[0]);
        let (sy_scale, sy_offset) = (-2.0 * half[1] / height as f64, half[1] - half[1] / height as f64);
        let pixel = if perspective {
            [
                std::array::from_fn(|a| forward[a] + sx_offset * right[a] + sy_offset * up[a]),
                right.map(|r| sx_scale * r),
                up.map(|u| sy_scale * u),
            ]
        } else {
            let s = grid.spacing;
            [
                std::array::from_fn(|a| {
                    (camera.position[a] - grid.origin[a] + sx_offset * right[a] + sy_offset * up[a]) / s[a]
                }),
                std::array::from_fn(|a| sx_scale * right[a] / s[a]),
                std::array::from_fn(|a| sy_scale * up[a] / s[a]),
            ]
        };
        let view = View {
            pixel,
            inv_spacing: grid.spacing.map(|s| 1.0 / s),
            width,
            height,
            position: camera.position,
            forward,
            right,
            up,
            half,
            perspective,
            origin: grid.origin,
            spacing: grid.spacing,
            eye: std::array::from_fn(|a| ((camera.position[a] - grid.origin[a]) / grid.spacing[a]) as f32),
            parallel: (std::array::from_fn(|a| (forward[a] / grid.spacing[a]) as f32), forward.map(|v| v as f32)),
        };
        // Sample positions are float32 in voxel space, summed from the ray's origin: an origin
        // 2^20 voxels away puts them up to about 1/8 voxel off, and further out the
        // frame loses its detail, then everything (a tiny field of view does that).
        let origins: Vec<[f64; 3]> = if perspective {
            vec![std::array::from_fn(|a| (camera.position[a] - grid.origin[a]) / grid.spacing[a])]
        } else {
            let [base, dx, dy] = &view.pixel;
            let corners = [
                (0.0, 0.0),
                ((width - 1) as f64, 0.0),
                (0.0, (height - 1) as f64),
                ((width - 1) as f64, (height - 1) as f64),
            ];
            corners.iter().map(|&(x, y)| std::array::from_fn(|a| base[a] + x * dx[a] + y * dy[a])).collect()
        };
        let far = origins.iter().flatten().fold(0.0f64, |m, &c| m.max(c.abs()));
        if far > MAX_RAY_ORIGIN {
            return Err(Error::Camera(format!(
                "rays would start {far:.3e} voxels from the grid's origin along an axis, beyond {MAX_RAY_ORIGIN:.0}: \
                 their samples (float32 in voxel space) would miss their places; bring the camera closer \
                 (a larger zoom or field of view)"
            )));
        }
        if !perspective {
            // Orthographic rays start on the image plane through the camera, so the whole box
            // must lie in front of it or part of the volume would be cut away silently.
            let (lo, hi) = grid.world_box();
            for c in 0..8 {
                let corner: [f64; 3] = std::array::from_fn(|a| if c >> a & 1 == 0 { lo[a] } else { hi[a] });
                let depth = dot(std::array::from_fn(|a| corner[a] - camera.position[a]), forward);
                if depth <= 0.0 {
                    return Err(Error::Camera(
                        "an orthographic camera must be outside the volume with all of it in front; \
                         move the camera back along the view direction or use a perspective camera"
                            .into(),
                    ));
                }
            }
        }
        Ok(view)
    }

    /// The ray through the centre of pixel (x, y); row 0 is the top.
    #[inline]
    pub fn ray(&self, x: usize, y: usize) -> Ray {
        // Affine in the pixel's indices, with the constants folded in by `new`: no divisions
        // (the renderer asks for each ray once per item that covers it).
        let [base, dx, dy] = &self.pixel;
        let (fx, fy) = (x as f64, y as f64);
        let v: [f64; 3] = std::array::from_fn(|a| base[a] + fx * dx[a] + fy * dy[a]);
        if self.perspective {
            let inv = 1.0 / dot(v, v).sqrt();
            let dir = v.map(|c| c * inv);
            let voxel_dir = std::array::from_fn(|a| (dir[a] * self.inv_spacing[a]) as f32);
            Ray { origin: self.eye, dir: voxel_dir, world_dir: dir.map(|v| v as f32) }
        } else {
            // The direction is the same for every ray, computed once by `new`.
            Ray { origin: v.map(|c| c as f32), dir: self.parallel.0, world_dir: self.parallel.1 }
        }
    }

    /// `ray` of pixel (x + l % 4, y + l / 4) in lane l: the rays of a tile of 4 x 2 pixels
    /// (pixels beyond the image included), eight at once where the CPU has AVX.
    #[inline]
    pub fn rays8(&self, x: usize, y: usize) -> [Ray; 8] {
        #[cfg(target_arch = "x86_64")]
        if self.perspective && std::is_x86_feature_detected!("avx") {
            // SAFETY: the CPU has AVX.
            return unsafe { self.rays8_avx(x, y) };
        }
        std::array::from_fn(|l| self.ray(x + l % 4, y + l / 4))
    }

    /// `rays8` for a perspective view: `ray`'s arithmetic lane by lane, in loops over the lanes
    /// that compile to four-wide square roots and divisions (correctly rounded, so the same
    /// bits), where one ray at a time waits on each.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx")]
    unsafe fn rays8_avx(&self, x: usize, y: usize) -> [Ray; 8] {
        let [base, dx, dy] = &self.pixel;
        let fx: [f64; 8] = std::array::from_fn(|l| (x + l % 4) as f64);
        let fy: [f64; 8] = std::array::from_fn(|l| (y + l / 4) as f64);
        let v: [[f64; 8]; 3] =
            std::array::from_fn(|a| std::array::from_fn(|l| base[a] + fx[l] * dx[a] + fy[l] * dy[a]));
        let inv: [f64; 8] =
            std::array::from_fn(|l| 1.0 / (v[0][l] * v[0][l] + v[1][l] * v[1][l] + v[2][l] * v[2][l]).sqrt());
        let dir: [[f64; 8]; 3] = std::array::from_fn(|a| std::array::from_fn(|l| v[a][l] * inv[l]));
        std::array::from_fn(|l| Ray {
            origin: self.eye,
            dir: std::array::from_fn(|a| (dir[a][l] * self.inv_spacing[a]) as f32),
            world_dir: std::array::from_fn(|a| dir[a][l] as f32),
        })
    }

    /// Continuous pixel coordinates of a world point (pixel x spans [x, x + 1)), or None when
    /// the point is not in front of a perspective eye.
    pub fn project(&self, p: [f64; 3]) -> Option<[f64; 2]> {
        let rel: [f64; 3] = std::array::from_fn(|a| p[a] - self.position[a]);
        let (mut sx, mut sy) = (dot(rel, self.right), dot(rel, self.up));
        if self.perspective {
            let depth = dot(rel, self.forward);
            if depth <= 1e-9 {
                return None;
            }
            sx /= depth;
            sy /= depth;
        }
        let u = (sx / self.half[0] + 1.0) * 0.5 * self.width as f64;
        let v = (1.0 - sy / self.half[1]) * 0.5 * self.height as f64;
        Some([u, v])
    }

    /// Front-to-back order of octree children for this view, in voxel space.
    pub fn order(&self) -> ViewOrder {
        if self.perspective {
            // The eye exactly as the rays see it (rounded to f32), so that a sample at the eye
            // lies on the side of a split plane that the order puts first.
            ViewOrder::Eye(std::array::from_fn(|a| {
                ((self.position[a] - self.origin[a]) / self.spacing[a]) as f32 as f64
            }))
        } else {
            ViewOrder::Direction(std::array::from_fn(|a| self.forward[a] / self.spacing[a]))
        }
    }

    /// Pixel rectangle `[x0, x1) x [y0, y1)` that holds every ray meeting the voxel-space box
    /// `[lo, hi]`, with a pixel of margin for rounding.
    pub fn footprint(&self, lo: [f64; 3], hi: [f64; 3]) -> [usize; 4] {
        let mut min = [f64::INFINITY; 2];
        let mut max = [f64::NEG_INFINITY; 2];
        for c in 0..8 {
            let v: [f64; 3] = std::array::from_fn(|a| if c >> a & 1 == 0 { lo[a] } else { hi[a] });
            let w: [f64; 3] = std::array::from_fn(|a| self.origin[a] + v[a] * self.spacing[a]);
            match self.project(w) {
                Some(p) => {
                    for i in 0..2 {
                        min[i] = min[i].min(p[i]);
                        max[i] = max[i].max(p[i]);
                    }
                }
                // A corner behind the eye: the box can cover any pixel.
                None => return [0, self.width, 0, self.height],
            }
        }
        let clamp = |v: f64, n: usize| v.clamp(0.0, n as f64) as usize;
        [
            clamp((min[0] - 1.0).floor(), self.width),
            clamp((max[0] + 1.0).ceil(), self.width),
            clamp((min[1] - 1.0).floor(), self.height),
            clamp((max[1] + 1.0).ceil(), self.height),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tiles_of_rays_are_the_rays_one_by_one() {
        let grid = Grid::new([30, 20, 10], [1.0, 0.7, 1.3], [2.0, -1.0, 0.5]).unwrap();
        for fov in [None, Some(35.0)] {
            let view = View::new(&Camera::orbit(&grid, 33.0, 21.0, 1.2, fov).unwrap(), &grid, 37, 29).unwrap();
            for (x, y) in [(0, 0), (12, 7), (36, 28)] {
                let tile = view.rays8(x, y);
                for (l, ray) in tile.iter().enumerate() {
                    let one = view.ray(x + l % 4, y + l / 4);
                    let bits = |r: &Ray| [r.origin, r.dir, r.world_dir].map(|v| v.map(f32::to_bits));
                    assert_eq!(bits(ray), bits(&one), "pixel {} {}, fov {fov:?}", x + l % 4, y + l / 4);
                }
            }
        }
    }

    fn grid() -> Grid {
        Grid::new([11, 21, 31], [1.0, 0.5, 2.0], [1.0, 2.0, 3.0]).unwrap()
    }

    #[test]
    fn orbit_looks_at_the_centre_from_plus_z_at_azimuth_zero() {
        let g = grid();
        let c = Camera::orbit(&g, 0.0, 0.0, 1.0, None).unwrap();
        let center = g.center();
        assert!((c.position[0] - center[0]).abs() < 1e-9 && c.position[2] > center[2]);
        let v = View::new(&c, &g, 64, 48).unwrap();
        // The centre pixel's ray passes through the grid centre.
        let p = v.project(center).unwrap();
        assert!((p[0] - 32.0).abs() < 1e-9 && (p[1] - 24.0).abs() < 1e-9);
    }

    #[test]
    fn orthographic_camera_inside_the_volume_is_refused() {
        let g = grid();
        let mut c = Camera::orbit(&g, 30.0, 20.0, 1.0, None).unwrap();
        c.position = g.center();
        c.look_at = [c.position[0], c.position[1], c.position[2] - 1.0];
        assert!(matches!(View::new(&c, &g, 8, 8), Err(Error::Camera(_))));
        c.projection = Projection::Perspective { fov: 40.0 };
        assert!(View::new(&c, &g, 8, 8).is_ok());
    }

    #[test]
    fn a_camera_too_far_for_float32_positions_is_refused() {
        let g = grid();
        let refused = |c: &Camera| matches!(View::new(c, &g, 8, 8), Err(Error::Camera(m)) if m.contains("voxels from"));
        // A field of view of 1e-4 degrees puts the eye about 1e7 voxels away; 0.5 degrees
        // is near enough.
        assert!(refused(&Camera::orbit(&g, 30.0, 20.0, 1.0, Some(1e-4)).unwrap()));
        assert!(View::new(&Camera::orbit(&g, 30.0, 20.0, 1.0, Some(0.5)).unwrap(), &g, 8, 8).is_ok());
        // An orthographic camera moved 1e7 times as far back.
        let mut c = Camera::orbit(&g, 30.0, 20.0, 1.0, None).unwrap();
        assert!(View::new(&c, &g, 8, 8).is_ok());
        c.position = std::array::from_fn(|a| c.look_at[a] + (c.position[a] - c.look_at[a]) * 1e7);
        assert!(refused(&c));
    }

    #[test]
    fn rays_hit_what_projection_predicts() {
        let g = grid();
        for fov in [None, Some(35.0)] {
            let c = Camera::orbit(&g, 40.0, 25.0, 1.3, fov).unwrap();
            let v = View::new(&c, &g, 40, 30).unwrap();
            let target = g.world_from_voxel([3.0, 7.0, 11.0]);
            let p = v.project(target).unwrap();
            let ray = v.ray(p[0] as usize, p[1] as usize);
            // The ray through that pixel passes within a pixel's width of the target.
            let o: [f64; 3] = std::array::from_fn(|a| g.origin[a] + ray.origin[a] as f64 * g.spacing[a]);
            let d: [f64; 3] = ray.world_dir.map(|x| x as f64);
            let rel: [f64; 3] = std::array::from_fn(|a| target[a] - o[a]);
            let along = dot(rel, d);
            let miss = (0..3).map(|a| (rel[a] - along * d[a]).powi(2)).sum::<f64>().sqrt();
            assert!(miss < 2.0 * g.diagonal() / 30.0, "{fov:?}: {miss}");
        }
    }
}
