//! The brick march alone, without a frame around it: packets of eight neighbouring rays through
//! one 32^3 brick (a smooth field, the benchmarks' kind of transfer function, step 0.5), so
//! that a change to the inner loop can be timed, or fed to `llvm-mca`, without the frame's
//! other costs: `cargo run --release --example march_throughput -p tspvol-core`.
use tspvol_core::render::raycast::{March, OwnedBox};
use tspvol_core::render::{Ray, Scale, TransferFunction};
use tspvol_core::volume::VoxelBlock;

fn main() {
    let n = 34usize;
    let data: Vec<f32> = (0..n * n * n)
        .map(|i| {
            let (x, y, z) = ((i % n) as f32, ((i / n) % n) as f32, (i / n / n) as f32);
            2.0 + (x * 0.05).sin() * (y * 0.07).cos() + 0.5 * (z * 0.04 + x * 0.05).sin()
        })
        .collect();
    let block = VoxelBlock::new(&data, [-1, -1, -1], [n, n, n]);
    let bounds = OwnedBox::new([0; 3], [32; 3], [256; 3]);
    let (lo, hi) = (0.6f32, 3.4f32);
    let tf = TransferFunction {
        colors: (0..256).map(|i| i as f32 / 255.0).map(|u| [u * u, 1.0 - u, 0.5 + 0.5 * (6.0 * u).sin()]).collect(),
        range: Some([lo as f64, hi as f64]),
        scale: Scale::Linear,
        opacity: vec![[(lo + 0.02 * (hi - lo)) as f64, 0.0], [hi as f64, 3.0 / 441.0]],
        unit: None,
    };
    let classifier = tf.classifier([lo, hi], 0.5).unwrap();
    let march = March {
        block,
        classifier: &classifier,
        shading: None,
        inv_spacing: [1.0; 3],
        dt: 0.5,
        termination: 0.999999,
        skip: None,
    };
    let d = [0.3f32, 0.2, 0.93];
    let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
    let dir = d.map(|v| v / len);
    // Best of ten passes: the machine is shared, and the best pass is the least disturbed.
    let mut best = f64::INFINITY;
    let (mut total, mut sink) = (0u64, 0.0f32);
    for _pass in 0..10 {
        total = 0;
        let start = std::time::Instant::now();
        for rep in 0..40 {
            for ty in 0..8 {
                for tx in 0..8 {
                    let rays: [Ray; 8] = std::array::from_fn(|l| {
                        let o = [
                            2.0 + 0.86 * (4 * tx + l % 4) as f32 + 0.001 * rep as f32,
                            2.0 + 0.86 * (2 * ty + l / 4) as f32,
                            -0.3,
                        ];
                        Ray { origin: o, dir, world_dir: dir }
                    });
                    let (k0, k1) = bounds.samples8(&rays, 0.5);
                    let mut acc = [[0.0f32; 4]; 8];
                    total += march.run8(&rays, k0, k1, &mut acc).samples;
                    sink += acc[3][0];
                }
            }
        }
        best = best.min(start.elapsed().as_secs_f64());
    }
    println!("{:.1} M samples/s on one thread ({total} samples a pass, checksum {sink:.3})", total as f64 / best / 1e6);
}
