//! How trials end, per scene, primitive and part class: counts, mean simulated time and mean
//! joint travel per `TrialStatus` (a tuning aid for the trial settings).
//!
//! `cargo run --release -p parta-collect --example trial_breakdown -- [SCENE...]`

use std::collections::BTreeMap;

use parta_collect::collect::trial_spec;
use parta_collect::scene::{SceneRecord, build_scene};
use parta_collect::{CollectConfig, Preset, Primitive, run_trial};

fn main() -> anyhow::Result<()> {
    let c = CollectConfig::preset(Preset::Small);
    let scenes: Vec<usize> = std::env::args()
        .skip(1)
        .map(|a| a.parse())
        .collect::<Result<_, _>>()?;
    let scenes = if scenes.is_empty() {
        vec![0, 1, 3]
    } else {
        scenes
    };
    for index in scenes {
        let record = SceneRecord::new(c.seed, index, &c.sim)?;
        let mut sensor = parta_sensor::Sensor::new(c.sensor)?;
        let sc = build_scene(record, c.seed, &c.sim, &mut sensor, c.points_per_scene)?;
        for p in Primitive::ALL {
            let mut m: BTreeMap<String, (usize, f32, f32)> = BTreeMap::new();
            for k in 0..sc.samples.len() {
                let class = sc.class[sc.samples[k]];
                for d in 0..c.directions {
                    let t = trial_spec(&sc, k, p, d, &c);
                    let o = run_trial(sc.record.spec()?, &sc.world_config, &c.trial, &t)?;
                    let e = m
                        .entry(format!("class {class} {:?}", o.status))
                        .or_default();
                    e.0 += 1;
                    e.1 += o.sim_time;
                    e.2 += o.travel;
                }
            }
            println!("scene {index} {} {}", sc.record.spec()?.name, p.name());
            for (k, (n, t, tr)) in m {
                let n32 = n as f32;
                println!(
                    "  {k}: {n} trials, mean {:.3} s simulated, travel {:.4}",
                    t / n32,
                    tr / n32
                );
            }
        }
    }
    Ok(())
}
