//! A self-contained render loop for profilers (perf, callgrind), shaped like the benchmarks'
//! peer frame: a smooth 256^3 field at 512 x 512, a 256-entry colour table, opacity rising from
//! 2% of the range above the minimum to 3 / diagonal, step 0.5, bricks resident and a new camera
//! every frame (so no partial image is reused):
//! `cargo run --release --example profile_render -p tspvol-core -- [frames] [shading] [brick]`.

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
    let dims = [256, 256, 256];
    let mut data = Vec::with_capacity(dims.iter().product());
    for z in 0..dims[2] {
        for y in 0..dims[1] {
            for x in 0..dims[0] {
                let (fx, fy, fz) = (x as f32 * 0.05, y as f32 * 0.07, z as f32 * 0.04);
                data.push(2.0 + fx.sin() * fy.cos() + 0.5 * (fz + fx).sin());
            }
        }
    }
    let (lo, hi) =
        data.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| (a.min(v as f64), b.max(v as f64)));
    let diagonal = dims.iter().map(|&n| ((n - 1) * (n - 1)) as f64).sum::<f64>().sqrt();
    let series = Arc::new(MemorySeries::new(Grid::new(dims, [1.0; 3], [0.0; 3]).unwrap(), 1, data).unwrap());
    let (tree, _) = build(series.as_ref(), BuildOptions { brick, metric: Metric::Range }, &|_, _| {}).unwrap();
    let tree = Arc::new(tree);
    let settings = RenderSettings {
        width: 512,
        height: 512,
        camera: Camera::orbit(&tree.grid, 24.0, 20.0, 1.0, None).unwrap(),
        transfer: TransferFunction {
            colors: (0..256).map(|i| i as f32 / 255.0).map(|u| [u * u, 1.0 - u, 0.5 + 0.5 * (6.0 * u).sin()]).collect(),
            range: Some([lo, hi]),
            scale: Scale::Linear,
            opacity: vec![[lo + 0.02 * (hi - lo), 0.0], [hi, 3.0 / diagonal]],
            unit: None,
        },
        step: 0.5,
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
    let mut samples = 0;
    for i in 0..frames {
        let camera = Camera::orbit(&tree.grid, 25.0 + 0.5 * i as f64, 20.0, 1.0, None).unwrap();
        renderer.set_settings(RenderSettings { camera, ..settings.clone() }).unwrap();
        let f = renderer.render(0, 0.0, 0.0).unwrap();
        best = best.min(f.stats.ms);
        samples = f.stats.samples;
    }
    let threads = rayon::current_num_threads();
    println!(
        "best {best:.1} ms, {samples} samples, {:.1} M samples/s/core ({threads} threads)",
        samples as f64 / best / 1e3 / threads as f64
    );
}
