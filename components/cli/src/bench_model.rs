//! `parta bench perception` and `parta bench train`: the networks' speed, stock candle and the
//! custom ops ([`parta_model::ops`]) measured side by side in one run, so the gain is a ratio of
//! two measurements taken under the same load.
//!
//! Both arms run in one process with the same allocator and threading settings
//! ([`parta_model::tuning`]); only the kernels differ. Iterations alternate between the arms so a
//! change of load during the run hits both alike.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use candle_core::Device;
use hdrhistogram::Histogram;
use parta_model::infer::{CloudView, Perception, PerceptionConfig};
use parta_model::net::{Model, ModelConfig};
use parta_model::ops::Kernels;
use parta_model::rng::SplitMix64;
use parta_model::train::{
    NeighbourCache, TrainConfig, TrainInstance, TrainSample, TrainScene, optimizer, train_step,
};
use parta_schemas::PartClass;

use crate::model_cmd::load_scenes;

/// `parta bench perception`.
#[derive(Debug, clap::Args)]
pub struct PerceptionBenchArgs {
    /// Weights (default: the shipped ones).
    #[arg(long, default_value = "weights/parta-small.safetensors")]
    pub weights: PathBuf,
    /// Dataset to take clouds from (default: the default object seen by the default camera).
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// Timed iterations per arm.
    #[arg(long, default_value_t = 50)]
    pub iterations: usize,
    /// Run only one arm (to profile it alone); the table then leaves the other blank.
    #[arg(long, value_enum)]
    pub only: Option<Arm>,
}

/// `parta bench train`.
#[derive(Debug, clap::Args)]
pub struct TrainBenchArgs {
    /// Dataset to take clouds from (default: scenes rendered and labelled here, with
    /// synthetic interaction labels: speed does not depend on the labels' values).
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// Clouds per step.
    #[arg(long, default_value_t = 8)]
    pub clouds: usize,
    /// Timed steps per arm.
    #[arg(long, default_value_t = 10)]
    pub steps: usize,
    /// Run only one arm (to profile it alone); the table then leaves the other blank.
    #[arg(long, value_enum)]
    pub only: Option<Arm>,
}

/// One side of the comparison.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Arm {
    /// Stock candle compositions.
    Stock,
    /// The custom ops.
    Fused,
}

impl Arm {
    fn kernels(self) -> Kernels {
        match self {
            Arm::Stock => Kernels::Stock,
            Arm::Fused => Kernels::Fused,
        }
    }
}

/// Latencies of one named stage in both arms.
struct Stage {
    name: &'static str,
    stock: Histogram<u64>,
    fused: Histogram<u64>,
}

impl Stage {
    fn new(name: &'static str) -> Result<Self> {
        Ok(Self {
            name,
            stock: Histogram::new(3)?,
            fused: Histogram::new(3)?,
        })
    }

    fn record(&mut self, kernels: Kernels, d: Duration) -> Result<()> {
        let h = match kernels {
            Kernels::Stock => &mut self.stock,
            Kernels::Fused => &mut self.fused,
        };
        h.record(d.as_micros().max(1) as u64)?;
        Ok(())
    }
}

fn ms(h: &Histogram<u64>, q: f64) -> f64 {
    h.value_at_quantile(q) as f64 / 1e3
}

fn ratio(stock: &Histogram<u64>, fused: &Histogram<u64>) -> String {
    if stock.is_empty() || fused.is_empty() {
        "–".into()
    } else {
        format!("{:.2}×", ms(stock, 0.5) / ms(fused, 0.5).max(1e-9))
    }
}

/// The table both benches print: p50/p90/p99 per stage and arm, and the p50 ratio.
fn table(stages: &[Stage]) -> String {
    let mut s = String::from(
        "| stage | stock p50 | p90 | p99 | fused p50 | p90 | p99 | stock/fused (p50) |\n\
         |---|---|---|---|---|---|---|---|\n",
    );
    for st in stages {
        s.push_str(&format!(
            "| {} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {} |\n",
            st.name,
            ms(&st.stock, 0.5),
            ms(&st.stock, 0.9),
            ms(&st.stock, 0.99),
            ms(&st.fused, 0.5),
            ms(&st.fused, 0.9),
            ms(&st.fused, 0.99),
            ratio(&st.stock, &st.fused)
        ));
    }
    s
}

/// `parta bench perception`.
pub fn run_perception(args: PerceptionBenchArgs) -> Result<ExitCode> {
    let load = |kernels| -> Result<Perception> {
        let model = Model::load(&args.weights, &Device::Cpu)
            .with_context(|| format!("loading {}", args.weights.display()))?
            .with_kernels(kernels);
        Ok(Perception::from_model(model, PerceptionConfig::default()))
    };
    let mut arms = Vec::new();
    for kernels in [Kernels::Stock, Kernels::Fused] {
        if args.only.is_none_or(|arm| arm.kernels() == kernels) {
            arms.push((kernels, load(kernels)?));
        }
    }
    let scene = match &args.data {
        Some(dir) => load_scenes(dir)?
            .into_iter()
            .next()
            .context("the dataset has no scenes")?,
        None => crate::model_cmd::synthetic_scene()?,
    };
    let cloud = CloudView {
        positions: &scene.positions,
        normals: &scene.normals,
        camera: scene.camera,
    };
    // Warm-up: first calls fault in the weights and candle's buffers.
    for (_, p) in &arms {
        for _ in 0..3 {
            let seg = p.segment(cloud)?;
            p.affordance(cloud, &seg)?;
        }
    }
    let mut stages = [
        "kNN graph",
        "network",
        "clustering",
        "poses",
        "segment",
        "affordance",
        "total",
    ]
    .into_iter()
    .map(Stage::new)
    .collect::<Result<Vec<_>>>()?;
    let mut parts = [0usize; 2];
    let mut outputs = Vec::new();
    for _ in 0..args.iterations.max(1) {
        for (kernels, p) in &arms {
            let slot = usize::from(*kernels == Kernels::Fused);
            let t0 = Instant::now();
            let (seg, prof) = p.segment_profiled(cloud)?;
            let t1 = Instant::now();
            let aff = p.affordance(cloud, &seg)?;
            let t2 = Instant::now();
            parts[slot] = aff.parts.len();
            for (stage, d) in stages.iter_mut().zip([
                prof.knn,
                prof.network,
                prof.clustering,
                prof.poses,
                t1 - t0,
                t2 - t1,
                t2 - t0,
            ]) {
                stage.record(*kernels, d)?;
            }
            if outputs.len() < arms.len() {
                outputs.push((seg, aff));
            }
        }
    }
    println!(
        "perception on {} points, {} iterations per arm (alternating), {}",
        scene.positions.len(),
        args.iterations.max(1),
        parta_model::tuning::describe()
    );
    println!("parts found: stock {}, fused {}", parts[0], parts[1]);
    print!("{}", table(&stages));
    if let [(seg_a, aff_a), (seg_b, aff_b)] = &outputs[..] {
        let worst = aff_a
            .points
            .iter()
            .zip(&aff_b.points)
            .flat_map(|(a, b)| a.score.iter().zip(b.score).map(|(x, y)| (x - y).abs()))
            .fold(0.0f32, f32::max);
        println!(
            "same classes and instances: {}; largest affordance difference stock vs fused: {worst:.2e}",
            seg_a.point_class == seg_b.point_class && seg_a.point_instance == seg_b.point_instance
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// `parta bench train`.
pub fn run_train(args: TrainBenchArgs) -> Result<ExitCode> {
    if args.clouds == 0 {
        bail!("--clouds must be at least 1");
    }
    let scenes = match &args.data {
        Some(dir) => load_scenes(dir)?,
        None => rendered_scenes(args.clouds)?,
    };
    if scenes.is_empty() {
        bail!("no training scenes");
    }
    let config = TrainConfig::default();
    let batch: Vec<&TrainScene> = scenes.iter().cycle().take(args.clouds).collect();
    let points: usize = batch.iter().map(|s| s.positions.len()).sum::<usize>() / batch.len();
    let mut arms = Vec::new();
    let wanted = match args.only {
        Some(arm) => vec![arm.kernels()],
        None => vec![Kernels::Stock, Kernels::Fused],
    };
    for kernels in wanted {
        let model =
            Model::new(ModelConfig::default(), &Device::Cpu, config.seed)?.with_kernels(kernels);
        let opt = optimizer(&model, &config)?;
        arms.push((
            kernels,
            model,
            opt,
            SplitMix64::new(config.seed),
            NeighbourCache::default(),
        ));
    }
    let mut step = Stage::new("training step")?;
    let mut losses = [Vec::new(), Vec::new()];
    for i in 0..args.steps.max(1) + 1 {
        for (kernels, model, opt, rng, neighbours) in arms.iter_mut() {
            let slot = usize::from(*kernels == Kernels::Fused);
            let t = Instant::now();
            let l = train_step(model, opt, &batch, &config, rng, neighbours)?;
            // The first step of each arm is a warm-up (page faults, first allocations).
            if i > 0 {
                step.record(*kernels, t.elapsed())?;
            }
            losses[slot].push(l.total);
        }
    }
    println!(
        "training step of {} clouds × {points} points (mean), {} steps per arm (alternating, after \
         one warm-up), {}",
        args.clouds,
        args.steps.max(1),
        parta_model::tuning::describe()
    );
    print!("{}", table(std::slice::from_ref(&step)));
    if losses.iter().any(Vec::is_empty) {
        return Ok(ExitCode::SUCCESS);
    }
    let worst = losses[0]
        .iter()
        .zip(&losses[1])
        .map(|(a, b)| (a - b).abs() / a.abs().max(1e-6))
        .fold(0.0f32, f32::max);
    println!(
        "loss per step, stock: {:?}\nloss per step, fused: {:?}\nlargest relative difference: {worst:.2e}",
        losses[0], losses[1]
    );
    Ok(ExitCode::SUCCESS)
}

/// `count` training-split scenes rendered, sensed and labelled as `parta collect` does, with
/// synthetic interaction labels (12 points per scene on actionable parts).
fn rendered_scenes(count: usize) -> Result<Vec<TrainScene>> {
    let sim = parta_sim::SimSettings::default();
    let mut sensor = parta_sensor::Sensor::new(parta_sensor::SensorConfig::default())?;
    let mut out = Vec::with_capacity(count);
    for index in 0..count {
        let record = parta_collect::scene::SceneRecord::new(7, index, &sim)?;
        let data = parta_collect::scene::build_scene(record, 7, &sim, &mut sensor, 12)?;
        let mut rng = SplitMix64::new(index as u64);
        let class = data
            .class
            .iter()
            .map(|&c| PartClass::try_from(c).map_err(|v| anyhow::anyhow!("part class {v}")))
            .collect::<Result<Vec<_>>>()?;
        let instances = data
            .instances
            .iter()
            .map(|inst| TrainInstance {
                class: inst.class,
                rotation: inst.rotation,
                translation: inst.translation,
                scale: inst.scale,
                part_score: [rng.next_f64() as f32, rng.next_f64() as f32],
            })
            .collect();
        let samples = data
            .samples
            .iter()
            .map(|&p| TrainSample {
                point: p as u32,
                instance: data.instance[p].max(0) as u16,
                score: [rng.next_f64() as f32, rng.next_f64() as f32],
                best_dir_part: [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]],
            })
            .collect();
        let scene = TrainScene {
            index: index as u64,
            positions: data.cloud.iter().map(|p| p.position).collect(),
            normals: data.cloud.iter().map(|p| p.normal).collect(),
            class,
            instance: data.instance,
            npcs: data.npcs,
            instances,
            samples,
            camera: [0, 1, 2].map(|a| data.camera_pose[a]),
        };
        scene.validate()?;
        out.push(scene);
    }
    Ok(out)
}
