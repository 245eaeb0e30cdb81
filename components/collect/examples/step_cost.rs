//! Wall time of the pieces of a trial step on one scene (a tuning aid):
//! `cargo run --release -p parta-collect --example step_cost`.

use std::time::Instant;

use parta_collect::scene::SceneRecord;
use parta_collect::{CollectConfig, Preset};
use parta_world::World;

fn main() -> anyhow::Result<()> {
    let c = CollectConfig::preset(Preset::Small);
    for index in 0..7 {
        let r = SceneRecord::new(c.seed, index, &c.sim)?;
        let config = parta_world::WorldConfig {
            dt: 1.0 / 240.0,
            ..Default::default()
        };
        let n = 200;
        let t0 = Instant::now();
        for _ in 0..n {
            let _ = World::from_spec(r.spec()?, config.clone())?;
        }
        let build = t0.elapsed().as_secs_f64() / n as f64;
        let mut world = World::from_spec(r.spec()?, config.clone())?;
        let steps = 480;
        let t0 = Instant::now();
        for _ in 0..steps {
            world.step();
        }
        let step = t0.elapsed().as_secs_f64() / steps as f64;
        let t0 = Instant::now();
        let mut k = 0;
        for _ in 0..steps {
            k += world.gripper_contacts().len();
        }
        let contacts = t0.elapsed().as_secs_f64() / steps as f64;
        println!(
            "{:<45} build {:.3} ms, step {:.1} µs ({:.1} ms/sim s), contacts {:.2} µs {k}",
            r.spec()?.name,
            build * 1e3,
            step * 1e6,
            step * 240.0 * 1e3,
            contacts * 1e6
        );
    }
    Ok(())
}
