//! A self-contained render loop for profilers (perf, callgrind):
//! `cargo run --release --example profile_render -p tspvol-core -- [frames] [shading]`.

use std::sync::Arc;

use tspvol_core::render::{Camera, RenderSettings, Renderer, Scale, Shading, TransferFunction};
use tspvol_core::tsp::build::{build, BuildOptions};
use tspvol_core::tsp::Metric;
use tspvol_core::volume::{Grid, MemorySeries};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let frames: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(10);
    let shading = args.get(2).is_some_and(|s| s == "shading");
    let dims = [256, 128, 128];
    let mut data = Vec::with_capacity(dims.iter().product());
    for z in 0..dims[2] {
        for y in 0..dims[1] {
            for x in 0..dims[0] {
                let (fx, fy, fz) = (x as f32 * 0.05, y as f32 * 0.07, z as f32 * 0.04);
                data.push(2.0 + fx.sin() * fy.cos() + 0.5 * (fz + fx).sin());
            }
        }
    }
    let series = Arc::new(MemorySeries::new(Grid::new(dims, [1.0; 3], [0.0; 3]).unwrap(), 1, data).unwrap());
    let tree = Arc::new(build(series.as_ref(), BuildOptions { brick: 32, metric: Metric::Range }, &|_, _| {}).unwrap());
    let settings = RenderSettings {
        width: 512,
        height: 512,
        camera: Camera::orbit(&tree.grid, 30.0, 20.0, 1.0, None).unwrap(),
        transfer: TransferFunction {
            colors: vec![[0.0, 0.0, 0.5], [1.0, 1.0, 0.0]],
            range: None,
            scale: Scale::Linear,
            opacity: vec![[0.5, 0.0], [3.5, 0.01]],
        },
        step: 0.5,
        shading: shading.then(Shading::default),
        termination: 0.999999,
    };
    let bricks = Arc::new(tspvol_core::brick::StepBricks(series.clone()));
    let renderer = Renderer::new(tree.clone(), bricks, settings, 1 << 30, None).unwrap();
    let mut best = f64::INFINITY;
    let mut samples = 0;
    for _ in 0..frames {
        renderer.clear_cache();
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
