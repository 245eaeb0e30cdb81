//! Times `Sensor::process` on an 800×800 frame of a cabinet-sized box on a floor, to 2048
//! points (run in release):
//!
//! ```text
//! cargo run --release -p parta-sensor --example process_timing [-- ITERATIONS]
//! ```
//!
//! Prints the stage sizes and the p50 / p90 / max of the total and of each stage.

use parta_sensor::synthetic::{Camera, Scene};
use parta_sensor::{CloudInfo, LabelImage, Sensor, SensorConfig};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let iterations: usize = match std::env::args().nth(1) {
        Some(n) => n.parse()?,
        None => 100,
    };
    let camera = Camera::looking_at([1.4, -0.5, 1.3], [0.0, 0.0, 0.5], 800, 800, 60.0);
    // A cabinet with a drawer front and a handle, on the floor.
    let scene = Scene::default()
        .with_floor(9)
        .with_box([-0.3, -0.45, 0.0], [0.3, 0.45, 1.0], 1)
        .with_box([0.3, -0.4, 0.55], [0.33, 0.4, 0.8], 2)
        .with_box([0.33, -0.1, 0.65], [0.36, 0.1, 0.68], 3);
    let (mut depth, mut labels) = (Vec::new(), Vec::new());
    scene.render(&camera, &mut depth, &mut labels);
    let header = camera.header(0, 0);
    let mut sensor = Sensor::new(SensorConfig::default())?;
    let mut cloud = Vec::new();
    let labels = LabelImage::new(
        &parta_schemas::LabelFrameHeader {
            width: 800,
            height: 800,
            ..Default::default()
        },
        &labels,
    );
    let mut runs: Vec<CloudInfo> = Vec::with_capacity(iterations);
    sensor.process(&header, &depth, Some(labels), &mut cloud)?; // warm-up, sizes buffers
    for _ in 0..iterations {
        runs.push(sensor.process(&header, &depth, Some(labels), &mut cloud)?);
    }
    let info = runs[0];
    println!(
        "800x800: valid={} in_workspace={} with_normals={} voxels={} points={}",
        info.valid_pixels, info.in_workspace, info.with_normals, info.voxels, info.points
    );
    let stat = |name: &str, f: &dyn Fn(&CloudInfo) -> u64| {
        let mut v: Vec<u64> = runs.iter().map(f).collect();
        v.sort_unstable();
        let q = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize] as f64 * 1e-6;
        println!(
            "{name:>10}: p50 {:.2} ms  p90 {:.2} ms  max {:.2} ms  (n={})",
            q(0.5),
            q(0.9),
            q(1.0),
            v.len()
        );
    };
    stat("total", &|i| i.total_ns());
    stat("deproject", &|i| i.deproject_ns);
    stat("voxel", &|i| i.voxel_ns);
    stat("sample", &|i| i.sample_ns);
    Ok(())
}
