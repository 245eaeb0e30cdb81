//! Wall-clock timing of the default model on one random cloud (N = 2048, k = 16), CPU.
//!
//! `cargo run --release -p parta-model --example forward_timing [N] [RUNS]`
//! Prints p50 / min / max in ms for kNN (grid, and brute force for reference), backbone + heads forward, the point-level affordance
//! head over all N points, and a RANSAC pose fit (500 correspondences, 200 hypotheses).

use std::time::Instant;

use candle_core::Device;
use parta_model::knn::{DEFAULT_K, knn, knn_brute_force};
use parta_model::net::{Model, ModelConfig, cloud_tensor};
use parta_model::pose::{RansacConfig, fit_ransac};
use parta_model::rng::SplitMix64;

fn stats(name: &str, mut ms: Vec<f64>) {
    ms.sort_by(f64::total_cmp);
    let p50 = ms[ms.len() / 2];
    println!(
        "{name:<22} p50 {p50:8.3} ms   min {:8.3}   max {:8.3}   ({} runs)",
        ms[0],
        ms[ms.len() - 1],
        ms.len()
    );
}

fn time<F: FnMut()>(runs: usize, mut f: F) -> Vec<f64> {
    for _ in 0..3 {
        f();
    }
    (0..runs)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect()
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let n: usize = args.next().map(|a| a.parse()).transpose()?.unwrap_or(2048);
    let runs: usize = args
        .next()
        .map(|a| a.parse())
        .transpose()?
        .unwrap_or(30)
        .max(1);
    let dev = Device::Cpu;
    let mut rng = SplitMix64::new(42);
    let xyz: Vec<[f32; 3]> = (0..n)
        .map(|_| [0; 3].map(|_| rng.uniform(-0.5, 0.5) as f32))
        .collect();
    let normals = vec![[0.0f32, 0.0, 1.0]; n];
    let model = Model::new(ModelConfig::default(), &dev, 1)?;
    let pts = cloud_tensor(&xyz, &normals, &dev)?;
    let idx = knn(&xyz, DEFAULT_K)?;
    println!("N = {n}, k = {DEFAULT_K}, config {:?}", model.config());

    stats(
        "knn (grid)",
        time(runs, || {
            std::hint::black_box(knn(&xyz, DEFAULT_K).ok());
        }),
    );
    stats(
        "knn (brute force)",
        time(runs.min(10), || {
            std::hint::black_box(knn_brute_force(&xyz, DEFAULT_K).ok());
        }),
    );
    stats(
        "forward",
        time(runs, || {
            std::hint::black_box(model.forward(&pts, &idx).ok());
        }),
    );
    let canon = pts.narrow(1, 0, 3)?.contiguous()?;
    stats(
        "point_affordance",
        time(runs, || {
            std::hint::black_box(
                model
                    .point_affordance(&canon, parta_schemas::PartClass::HingeDoor)
                    .ok(),
            );
        }),
    );
    let src: Vec<[f64; 3]> = (0..500)
        .map(|_| [0; 3].map(|_| rng.uniform(-0.5, 0.5)))
        .collect();
    let dst: Vec<[f64; 3]> = src
        .iter()
        .map(|p| [0.3 * p[0] + 0.1, 0.3 * p[2], -0.3 * p[1] + 1.0])
        .collect();
    let cfg = RansacConfig::default();
    stats(
        "ransac pose (500 pts)",
        time(runs, || {
            std::hint::black_box(fit_ransac(&src, &dst, &cfg).ok());
        }),
    );
    Ok(())
}
