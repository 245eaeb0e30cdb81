//! `bench collect`: trial throughput, and how it grows with scene size and direction count.
//!
//! Every figure is wall time on this machine, release build. "per core" divides by the
//! threads used. `sim s/trial` is the mean simulated time of a trial (early exit included);
//! `ms/sim s` is wall time per simulated second of one trial (physics + motion generation +
//! world construction). `cpu ms/trial` is process CPU time per trial: on a machine shared with
//! other work, wall-time rates drop while CPU time per trial stays near the unloaded figure, and
//! `1000 / cpu ms/trial` is the rate one free core would reach.

use std::fmt;
use std::time::Instant;

use parta_sensor::Sensor;
use rayon::prelude::*;

use crate::collect::{CollectConfig, Preset, trial_spec};
use crate::error::{CollectError, Result};
use crate::scene::{SceneData, SceneRecord, build_scene};
use crate::trial::{Primitive, TrialOutcome, run_trial_in};

/// One line of the report.
#[derive(Clone, Debug, PartialEq)]
pub struct BenchRow {
    /// What was measured.
    pub case: String,
    /// Trials run (0 for non-trial cases).
    pub trials: usize,
    /// Threads used.
    pub threads: usize,
    /// Wall time (s).
    pub seconds: f64,
    /// Mean simulated time per trial (s).
    pub sim_per_trial: f64,
    /// Successful trials.
    pub successes: usize,
    /// Process CPU time (s) over the case, all threads.
    pub cpu_seconds: f64,
}

/// CPU time of the whole process (s).
fn process_cpu() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; the clock id is a constant libc defines.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut ts) };
    if rc != 0 {
        return 0.0;
    }
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

impl BenchRow {
    /// Trials per second, all threads.
    pub fn rate(&self) -> f64 {
        self.trials as f64 / self.seconds.max(1e-9)
    }
}

/// The benchmark's result table.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BenchReport {
    /// Rows in run order.
    pub rows: Vec<BenchRow>,
}

impl fmt::Display for BenchReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "| case | trials | threads | wall s | trials/s | trials/s/core | sim s/trial | ms/sim s | cpu ms/trial | success |"
        )?;
        writeln!(f, "|---|---|---|---|---|---|---|---|---|---|")?;
        for r in &self.rows {
            if r.trials == 0 {
                writeln!(
                    f,
                    "| {} | - | {} | {:.4} | - | - | - | - | - | - |",
                    r.case, r.threads, r.seconds
                )?;
                continue;
            }
            let rate = r.rate();
            writeln!(
                f,
                "| {} | {} | {} | {:.2} | {:.0} | {:.0} | {:.3} | {:.2} | {:.2} | {:.0}% |",
                r.case,
                r.trials,
                r.threads,
                r.seconds,
                rate,
                rate / r.threads as f64,
                r.sim_per_trial,
                1000.0 * r.seconds * r.threads as f64
                    / (r.trials as f64 * r.sim_per_trial).max(1e-9),
                1000.0 * r.cpu_seconds / r.trials as f64,
                100.0 * r.successes as f64 / r.trials as f64
            )?;
        }
        Ok(())
    }
}

/// Settings of the benchmark.
#[derive(Clone, Debug)]
pub struct BenchConfig {
    /// Base parameters (camera, sensor, trial settings).
    pub collect: CollectConfig,
    /// Trials per throughput case.
    pub trials: usize,
    /// Threads of the parallel case (default: all cores).
    pub threads: Option<usize>,
}

impl Default for BenchConfig {
    fn default() -> Self {
        Self {
            collect: CollectConfig::preset(Preset::Small),
            trials: 400,
            threads: None,
        }
    }
}

fn scene(config: &CollectConfig, index: usize) -> Result<SceneData> {
    let record = SceneRecord::new(config.seed, index, &config.sim)?;
    let mut sensor = Sensor::new(config.sensor).map_err(|e| CollectError::Sensor(e.to_string()))?;
    build_scene(
        record,
        config.seed,
        &config.sim,
        &mut sensor,
        config.points_per_scene,
    )
}

/// The `(sample, primitive, direction)` jobs of a scene, cycled to `n`, the sampled point
/// varying fastest: `n` below `points × 2 × D` still covers every point (a few directions
/// each) instead of all directions of the first one or two points, which said more about
/// those points than about the scene.
fn jobs(
    scene: &SceneData,
    config: &CollectConfig,
    prims: &[Primitive],
    n: usize,
) -> Vec<(usize, Primitive, usize)> {
    let (d, points) = (config.directions, scene.samples.len());
    let all: Vec<_> = (0..d)
        .flat_map(|i| {
            prims
                .iter()
                .flat_map(move |p| (0..points).map(move |k| (k, *p, i)))
        })
        .collect();
    if all.is_empty() {
        return all;
    }
    (0..n).map(|i| all[i % all.len()]).collect()
}

/// Every direction of both primitives at the scene's first sampled point.
fn one_point_jobs(config: &CollectConfig) -> Vec<(usize, Primitive, usize)> {
    Primitive::ALL
        .iter()
        .flat_map(|p| (0..config.directions).map(move |i| (0, *p, i)))
        .collect()
}

/// Scenes (in preset order) of `category` tried before the bench settles for one without a
/// task.
const TASK_SCENE_SEARCH: usize = 20;

/// The first scene of `category` whose object poses a task with a handle
/// ([`crate::expert::episode_tasks`]): trials on an object nothing can open (closed, no
/// handle) measure the object, not the trial, and an ajar handle-less part opens only by a
/// hook behind its edge, which the trial primitives do not do yet.
fn task_scene(config: &CollectConfig, category: usize) -> Result<SceneData> {
    let categories = parta_world::Category::ALL.len();
    let expert = crate::expert::ExpertConfig::default();
    for k in 0..TASK_SCENE_SEARCH {
        let index = category + k * categories;
        let record = SceneRecord::new(config.seed, index, &config.sim)?;
        let world = record.world(&parta_world::WorldConfig::default(), &config.sim.object)?;
        let has_handle_task = crate::expert::episode_tasks(&world, &expert)
            .iter()
            .any(|t| matches!(t.kind, crate::expert::TaskKind::Handle { .. }));
        if has_handle_task {
            return scene(config, index);
        }
    }
    scene(config, category)
}

fn run(
    scene: &SceneData,
    config: &CollectConfig,
    jobs: &[(usize, Primitive, usize)],
    parallel: bool,
) -> Result<(f64, f64, Vec<TrialOutcome>)> {
    let one = |&(k, p, d): &(usize, Primitive, usize)| {
        let spec = trial_spec(scene, k, p, d, config);
        let world = scene
            .record
            .world(&scene.world_config, &config.sim.object)?;
        run_trial_in(world, &config.trial, &spec)
    };
    let t0 = Instant::now();
    let c0 = process_cpu();
    let out: Vec<TrialOutcome> = if parallel {
        jobs.par_iter().map(one).collect::<Result<_>>()?
    } else {
        jobs.iter().map(one).collect::<Result<_>>()?
    };
    Ok((t0.elapsed().as_secs_f64(), process_cpu() - c0, out))
}

fn row(
    case: String,
    threads: usize,
    (seconds, cpu_seconds, out): (f64, f64, Vec<TrialOutcome>),
) -> BenchRow {
    let out = &out[..];
    BenchRow {
        case,
        trials: out.len(),
        threads,
        seconds,
        sim_per_trial: out.iter().map(|o| o.sim_time as f64).sum::<f64>() / out.len().max(1) as f64,
        successes: out.iter().filter(|o| o.success()).count(),
        cpu_seconds,
    }
}

/// Runs the benchmark.
pub fn bench_collect(cfg: &BenchConfig) -> Result<BenchReport> {
    let c = &cfg.collect;
    c.validate()?;
    let mut report = BenchReport::default();
    let mut builder = rayon::ThreadPoolBuilder::new();
    if let Some(n) = cfg.threads {
        builder = builder.num_threads(n.max(1));
    }
    let pool = builder
        .build()
        .map_err(|e| crate::error::config_err("threads", e.to_string()))?;
    let threads = pool.current_num_threads();

    // Scene preparation: build, render, sense, label.
    let t0 = Instant::now();
    let base = scene(c, 0)?;
    report.rows.push(BenchRow {
        case: format!(
            "scene prep (render {}x{} + sense + label)",
            c.sim.camera.width, c.sim.camera.height
        ),
        trials: 0,
        threads: 1,
        seconds: t0.elapsed().as_secs_f64(),
        sim_per_trial: 0.0,
        successes: 0,
        cpu_seconds: 0.0,
    });
    let n = cfg.trials;
    for p in Primitive::ALL {
        let j = jobs(&base, c, &[p], n);
        let m = run(&base, c, &j, false)?;
        report.rows.push(row(
            format!("{} ({})", p.name(), base.record.spec()?.name),
            1,
            m,
        ));
    }
    let j = jobs(&base, c, &Primitive::ALL, n * threads);
    let m = pool.install(|| run(&base, c, &j, true))?;
    report.rows.push(row(
        format!("pull+push ({})", base.record.spec()?.name),
        threads,
        m,
    ));

    // Scene size: one scene per category, the first that poses a task.
    for index in 1..parta_world::Category::ALL.len() {
        let sc = task_scene(c, index)?;
        let spec = sc.record.spec()?;
        let colliders: usize = spec
            .links
            .iter()
            .flat_map(|l| &l.parts)
            .map(|p| p.shapes.len())
            .sum();
        let j = jobs(&sc, c, &Primitive::ALL, n / 2);
        if j.is_empty() {
            continue;
        }
        let m = run(&sc, c, &j, false)?;
        report.rows.push(row(
            format!(
                "{}: {} links, {} shapes",
                spec.name,
                spec.links.len(),
                colliders
            ),
            1,
            m,
        ));
    }

    // Direction count: one point, both primitives, all of its directions.
    for d in [8, 17, 34, 68] {
        let cd = CollectConfig {
            directions: d,
            ..c.clone()
        };
        let j = one_point_jobs(&cd);
        let m = run(&base, &cd, &j, false)?;
        report
            .rows
            .push(row(format!("one point, D = {d} (both primitives)"), 1, m));
    }
    Ok(report)
}
