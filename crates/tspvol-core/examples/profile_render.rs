//! A self-contained render loop for profilers (perf, callgrind), shaped like the benchmarks'
//! frames: a smooth 256^3 field at 512 x 512, a 256-entry colour table, bricks resident and a
//! new camera every frame (so no partial image is reused). Two looks: `dense` (the peer frame:
//! opacity rising from 2% of the range above the minimum to 3 / diagonal, step 0.5) and
//! `sparse` (the field's structure ((f - 0.5) / 3)^4, opacity zero over the lowest fifth of the
//! range then linear to 0.1 per voxel, step 1, as `benchmarks/speed.py`'s sparse frame):
//! `cargo run --release --example profile_render -p tspvol-core -- [frames] [shading] [brick]
//! [dense|sparse] [n]`.

use std::sync::Arc;

use tspvol_core::render::{Camera, RenderSettings, Renderer, Scale, Shading, TransferFunction};
use tspvol_core::tsp::build::{build, BuildOptions};
use tspvol_core::tsp::Metric;
use tspvol_core::volume::{Grid, MemorySeries};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let frames: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(10);
    let shading = args.get(2).is_some_and(|s| s == "shading");
    let brick = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(32);
    let sparse = args.get(4).is_some_and(|s| s == "sparse");
    let n: usize = args.get(5).and_then(|s| s.parse().ok()).unwrap_or(256);
    let dims = [n, n, n];
    let scale = 256.0 / n as f32;
    let mut data = Vec::with_capacity(dims.iter().product());
    for z in 0..dims[2] {
        for y in 0..dims[1] {
            for x in 0..dims[0] {
                let (fx, fy, fz) = (x as f32 * 0.05 * scale, y as f32 * 0.07 * scale, z as f32 * 0.04 * scale);
                let v = 2.0 + fx.sin() * fy.cos() + 0.5 * (fz + fx).sin();
                data.push(if sparse { ((v - 0.5) / 3.0).powi(4) } else { v });
            }
        }
    }
    let (lo, hi) =
        data.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| (a.min(v as f64), b.max(v as f64)));
    let diagonal = dims.iter().map(|&n| ((n - 1) * (n - 1)) as f64).sum::<f64>().sqrt();
    let series = Arc::new(MemorySeries::new(Grid::new(dims, [1.0; 3], [0.0; 3]).unwrap(), 1, data).unwrap());
    let (tree, _) = build(series.as_ref(), BuildOptions { brick, metric: Metric::Range }, &|_, _| {}).unwrap();
    let tree = Arc::new(tree);
    let opacity = if sparse {
        vec![[lo + 0.2 * (hi - lo), 0.0], [hi, 0.1]]
    } else {
        vec![[lo + 0.02 * (hi - lo), 0.0], [hi, 3.0 / diagonal]]
    };
    let settings = RenderSettings {
        width: 512,
        height: 512,
        camera: Camera::orbit(&tree.grid, 24.0, 20.0, 1.0, None).unwrap(),
        transfer: TransferFunction {
            colors: (0..256).map(|i| i as f32 / 255.0).map(|u| [u * u, 1.0 - u, 0.5 + 0.5 * (6.0 * u).sin()]).collect(),
            range: Some([lo, hi]),
            scale: Scale::Linear,
            opacity,
            unit: None,
        },
        step: if sparse { 1.0 } else { 0.5 },
        shading: shading.then(Shading::default),
        termination: 0.999999,
        mode: tspvol_core::render::Mode::Composite,
    };
    // Cut on demand from the series: the bricks the cache holds are its only other copy.
    let bricks = Arc::new(tspvol_core::brick::StepBricks::new(series.clone(), tree.octree.layout()).unwrap());
    let mut renderer = Renderer::new(tree.clone(), bricks, settings.clone(), 1 << 30, None).unwrap();
    // The first frame pages the bricks in; it is not counted.
    renderer.render(0, 0.0, 0.0).unwrap();
    let mut best = f64::INFINITY;
    let (mut samples, mut skipped) = (0, 0);
    for i in 0..frames {
        let camera = Camera::orbit(&tree.grid, 25.0 + 0.5 * i as f64, 20.0, 1.0, None).unwrap();
        renderer.set_settings(RenderSettings { camera, ..settings.clone() }).unwrap();
        let f = renderer.render(0, 0.0, 0.0).unwrap();
        best = best.min(f.stats.ms);
        (samples, skipped) = (f.stats.samples, f.stats.samples_skipped);
    }
    let threads = rayon::current_num_threads();
    println!(
        "best {best:.1} ms, {samples} samples ({skipped} jumped), {:.1} M samples/s/core ({threads} threads)",
        (samples + skipped) as f64 / best / 1e3 / threads as f64
    );
}
