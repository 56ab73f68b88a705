//! Stepping through time with reused images, for profilers: a series of raw float32 steps (x
//! fastest, as `numpy.ndarray.tofile` writes a `(T, nz, ny, nx)` array), a tree of 16^3 bricks
//! (metric cov), 300 x 300, bricks resident (a first pass pages them in); every step at
//! temporal tolerance `tt`, each round at a camera of its own: `cargo run --release --example profile_reuse -p tspvol-core --
//! FILE NX NY NZ T [tt] [rounds]`. Prints the mean frame time after the first step.

use std::sync::Arc;

use tspvol_core::render::{Camera, RenderSettings, Renderer, Scale, TransferFunction};
use tspvol_core::tsp::build::{build, BuildOptions};
use tspvol_core::tsp::Metric;
use tspvol_core::volume::{Grid, MemorySeries};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let num = |i: usize| -> usize { args[i].parse().expect("a whole number") };
    let (dims, steps) = ([num(2), num(3), num(4)], num(5));
    let tt: f64 = args.get(6).and_then(|s| s.parse().ok()).unwrap_or(0.01);
    let rounds: usize = args.get(7).and_then(|s| s.parse().ok()).unwrap_or(3);
    let bytes = std::fs::read(&args[1]).expect("the series file");
    let data: Vec<f32> = bytes.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
    assert_eq!(data.len(), dims.iter().product::<usize>() * steps, "the file holds T steps of the grid");
    let (lo, hi) =
        data.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| (a.min(v as f64), b.max(v as f64)));
    let diagonal = dims.iter().map(|&n| ((n - 1) * (n - 1)) as f64).sum::<f64>().sqrt();
    let series = MemorySeries::new(Grid::new(dims, [1.0; 3], [0.0; 3]).unwrap(), steps, data).unwrap();
    let (tree, bricks) = build(&series, BuildOptions { brick: 16, metric: Metric::Cov }, &|_, _| {}).unwrap();
    let (tree, bricks) = (Arc::new(tree), Arc::new(bricks));
    let settings = |azimuth: f64| RenderSettings {
        width: 300,
        height: 300,
        camera: Camera::orbit(&tree.grid, azimuth, 20.0, 1.0, None).unwrap(),
        transfer: TransferFunction {
            colors: (0..256).map(|i| i as f32 / 255.0).map(|u| [u * u, 1.0 - u, 0.5 + 0.5 * (6.0 * u).sin()]).collect(),
            range: Some([lo, hi]),
            scale: Scale::Linear,
            opacity: vec![[lo + 0.02 * (hi - lo), 0.0], [hi, 3.0 / diagonal]],
            unit: None,
        },
        step: 0.5,
        shading: None,
        termination: 0.999999,
        mode: tspvol_core::render::Mode::Composite,
    };
    let mut best = vec![f64::INFINITY; steps];
    let mut parts = [0.0f64; 4];
    let mut r = Renderer::new(tree.clone(), bricks.clone(), settings(24.0), 1 << 30, None).unwrap();
    for t in 0..steps {
        r.render(t as i64, 0.0, 0.0).unwrap();
    }
    for round in 0..rounds {
        // Another camera each round: images dropped, bricks kept.
        r.set_settings(settings(25.0 + 0.01 * round as f64)).unwrap();
        for (t, b) in best.iter_mut().enumerate() {
            // Process CPU time rather than wall time: the machine may be shared.
            let start = cpu_ms();
            let f = r.render(t as i64, 0.0, tt).unwrap();
            *b = b.min(cpu_ms() - start);
            if t > 0 {
                let s = &f.stats;
                for (p, v) in parts.iter_mut().zip([s.traverse_ms, s.render_ms, s.composite_ms, s.ms]) {
                    *p += v / ((steps - 1) * rounds) as f64;
                }
            }
        }
    }
    let mean = best[1..].iter().sum::<f64>() / (steps - 1) as f64;
    println!("tt {tt}: mean {mean:.2} CPU ms per frame after the first (best of {rounds} rounds)");
    println!(
        "  mean wall ms: traverse {:.2}, render {:.2}, composite {:.2}, frame {:.2}",
        parts[0], parts[1], parts[2], parts[3]
    );
}

fn cpu_ms() -> f64 {
    let mut t = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: a valid clock id and a pointer to a timespec.
    unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut t) };
    t.tv_sec as f64 * 1e3 + t.tv_nsec as f64 / 1e6
}
