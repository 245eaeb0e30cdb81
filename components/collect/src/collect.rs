//! The collection run: scenes → trials on all cores → labelled shards + manifest, resumable.
//!
//! # Determinism
//! Every random choice is seeded from `(seed, scene index, ...)`: the object and camera from
//! `(seed, scene)`, the sampled points from `(seed, scene)`, each trial's jitter from
//! `(seed, scene, point, primitive, direction)`. Each trial runs in its own fresh world, and
//! parallel results are gathered in index order, so shards are byte-identical for a seed
//! whatever the thread count or scheduling.
//!
//! # Resuming
//! Shard `k` holds scenes `k·shard_size ..`; it is written to a temporary name and renamed, so
//! a shard file is complete or absent. A run over a directory that already holds a manifest
//! checks that the manifest was written with the same parameters (else
//! [`CollectError::Mismatch`] naming the first differing field), reads and checks every shard
//! already there, and computes only the missing ones. The manifest is rewritten (atomically)
//! after each shard; its content depends only on the parameters and the shards present.

use std::path::{Path, PathBuf};
use std::time::Instant;

use parta_sensor::{Sensor, SensorConfig};
use parta_sim::SimSettings;
use parta_world::{Split, Vector};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::directions::direction;
use crate::error::{CollectError, Result, config_err, format_err, io_err};
use crate::labels::{best_direction, part_score, point_score};
use crate::scene::{SceneData, SceneRecord, build_scene, mix_seed, tag};
use crate::shard::{SHARD_FORMAT, Shard};
use crate::trial::{Primitive, TrialConfig, TrialOutcome, TrialSpec, run_trial_in};

/// Version of the dataset layout (manifest + shard tensors); bump on any change.
pub const DATASET_SCHEMA_VERSION: u32 = 1;
/// The manifest's file name inside a dataset directory.
pub const MANIFEST_FILE: &str = "manifest.json";
/// Name of the direction scheme ([`crate::directions`]).
pub const DIRECTION_SCHEME: &str = "fibonacci-hemisphere/1";

/// Named parameter sets.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Preset {
    /// For tests: 2 scenes, 160×120 camera, 3 points, 6 directions.
    Tiny,
    /// Small training set, ~5 minutes on 2 cores: 224 scenes (32 per category), 8 points, 17
    /// directions, the graph's camera (800×800) and 2048-point clouds.
    Small,
    /// The full recipe: 2100 scenes (300 per category), 32 points, 68 directions, 800×800
    /// camera (the sim's default), 2048-point clouds.
    Full,
    /// Scene-only perception data: 4200 scenes (600 per category) seen by the graph's camera
    /// (800×800, 2048-point clouds), no trials.
    Scenes,
}

/// Parameters of a dataset; recorded in its manifest. Defaults = [`Preset::Small`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CollectConfig {
    /// Seed of everything.
    pub seed: u64,
    /// Number of scenes.
    pub scenes: usize,
    /// Scenes per shard.
    pub shard_size: usize,
    /// Interaction points tried per scene (fewer when the scene shows fewer movable-part
    /// points); 0 writes a scene-only dataset (clouds with class, instance, NPCS and pose
    /// labels, no trials), the cheap supervision of the segmentation heads.
    pub points_per_scene: usize,
    /// Directions per point and primitive (`D`; the paper uses 68).
    pub directions: usize,
    /// τ of the part score (truncated mean of point scores above τ).
    pub part_score_threshold: f32,
    /// Base sim settings: camera, physics rate. The object and seed are set per scene.
    pub sim: SimSettings,
    /// The sensor's config (the sensor process's).
    pub sensor: SensorConfig,
    /// Trial settings.
    pub trial: TrialConfig,
    /// The split the objects are generated for (test: held-out shapes and handle styles).
    #[serde(default = "train_split")]
    pub split: Split,
    /// Collect on these URDFs instead of generated objects (absolute paths; scene i takes
    /// file i mod n). `sim.object` gives their package path, axes and scale.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub urdf: Vec<PathBuf>,
}

fn train_split() -> Split {
    Split::Train
}

impl Default for CollectConfig {
    fn default() -> Self {
        Self::preset(Preset::Small)
    }
}

impl CollectConfig {
    /// The parameters of a preset.
    pub fn preset(preset: Preset) -> Self {
        let mut sim = SimSettings::default();
        let mut sensor = SensorConfig::default();
        let (scenes, shard_size, points, directions) = match preset {
            Preset::Tiny => {
                sim.camera.width = 160;
                sim.camera.height = 120;
                sensor.points = 512;
                (2, 1, 3, 6)
            }
            Preset::Small => {
                // Many scenes, few directions: the segmentation heads need shapes more than
                // the affordance heads need direction resolution (17 of the paper's 68).
                // The graph's camera (800×800) and 2048 points, so the network learns from
                // the clouds the segmenter sees; a render costs little next to the trials.
                sensor.points = 2048;
                (224, 8, 8, 17)
            }
            Preset::Full => (2100, 8, 32, 68),
            Preset::Scenes => (4200, 64, 0, 1),
        };
        Self {
            seed: 0,
            scenes,
            shard_size,
            points_per_scene: points,
            directions,
            part_score_threshold: 0.1,
            sim,
            sensor,
            trial: TrialConfig::default(),
            split: Split::Train,
            urdf: Vec::new(),
        }
    }

    /// Checks every field; the error names it.
    pub fn validate(&self) -> Result<()> {
        if self.scenes == 0 {
            return Err(config_err("scenes", "must be ≥ 1"));
        }
        if self.shard_size == 0 {
            return Err(config_err("shard_size", "must be ≥ 1"));
        }
        if self.directions == 0 || self.directions > 4096 {
            return Err(config_err("directions", "must be in 1..=4096"));
        }
        if !(self.part_score_threshold.is_finite()
            && (0.0..1.0).contains(&self.part_score_threshold))
        {
            return Err(config_err("part_score_threshold", "must be in [0, 1)"));
        }
        self.sim
            .validate()
            .map_err(|e| config_err("sim", e.to_string()))?;
        self.sensor
            .validate()
            .map_err(|e| config_err("sensor", e.to_string()))?;
        self.trial.validate()
    }

    /// Number of shards.
    pub fn shard_count(&self) -> usize {
        self.scenes.div_ceil(self.shard_size)
    }

    /// Trials if every scene yields `points_per_scene` points.
    pub fn max_trials(&self) -> u64 {
        (self.scenes * self.points_per_scene * 2 * self.directions) as u64
    }

    /// The progress bar's units per scene: its trials, or the scene itself when it has none.
    fn progress_per_scene(&self) -> u64 {
        ((self.points_per_scene * 2 * self.directions) as u64).max(1)
    }
}

/// One shard's entry in the manifest.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ShardEntry {
    /// Shard index.
    pub index: usize,
    /// File name inside the dataset directory.
    pub file: String,
    /// Global index of its first scene.
    pub first_scene: usize,
    /// Scenes.
    pub scenes: usize,
    /// Cloud points.
    pub points: usize,
    /// Instances.
    pub instances: usize,
    /// Sampled interaction points.
    pub samples: usize,
    /// Trials (`samples · 2 · directions`).
    pub trials: usize,
    /// Successful trials per primitive `[pull, push]`.
    pub successes: [usize; 2],
}

/// The dataset's manifest (`manifest.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// Always `parta-collect-dataset`.
    pub schema: String,
    /// [`DATASET_SCHEMA_VERSION`].
    pub schema_version: u32,
    /// The shards' `format` metadata ([`SHARD_FORMAT`]).
    pub shard_format: String,
    /// The direction scheme ([`DIRECTION_SCHEME`]).
    pub direction_scheme: String,
    /// The parameters (seed included).
    pub config: CollectConfig,
    /// Every scene with its object spec and seeds.
    pub scenes: Vec<SceneRecord>,
    /// Shards present, by index.
    pub shards: Vec<ShardEntry>,
    /// Whether every shard is present.
    pub complete: bool,
}

impl Manifest {
    /// Reads and checks a manifest (schema, version, counts); errors name the file and field.
    pub fn read(path: &Path) -> Result<Manifest> {
        let text = std::fs::read_to_string(path).map_err(io_err(path))?;
        let m: Manifest = serde_json::from_str(&text).map_err(|e| {
            format_err(
                path,
                format!("line {} column {}", e.line(), e.column()),
                e.to_string(),
            )
        })?;
        if m.schema != "parta-collect-dataset" {
            return Err(format_err(
                path,
                "schema",
                format!("`{}` is not a parta dataset", m.schema),
            ));
        }
        if m.schema_version != DATASET_SCHEMA_VERSION {
            return Err(format_err(
                path,
                "schema_version",
                format!(
                    "{}, this library reads {DATASET_SCHEMA_VERSION}",
                    m.schema_version
                ),
            ));
        }
        if m.scenes.len() != m.config.scenes {
            return Err(format_err(
                path,
                "scenes",
                format!(
                    "{} scenes listed, config.scenes = {}",
                    m.scenes.len(),
                    m.config.scenes
                ),
            ));
        }
        for (i, s) in m.shards.iter().enumerate() {
            let first = s.index * m.config.shard_size;
            if s.first_scene != first || s.first_scene + s.scenes > m.scenes.len() {
                return Err(format_err(
                    path,
                    format!("shards[{i}]"),
                    "scene range does not match shard_size",
                ));
            }
        }
        Ok(m)
    }

    fn write(&self, path: &Path) -> Result<()> {
        let text = serde_json::to_string_pretty(self).map_err(|e| CollectError::Format {
            path: path.into(),
            field: "<manifest>".into(),
            reason: e.to_string(),
        })?;
        let tmp = path.with_extension("json.tmp");
        std::fs::write(&tmp, text + "\n").map_err(io_err(&tmp))?;
        std::fs::rename(&tmp, path).map_err(io_err(path))
    }
}

/// File name of shard `k`.
pub fn shard_file(k: usize) -> String {
    format!("shard-{k:05}.safetensors")
}

/// How a run executes (not part of the dataset's parameters).
#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    /// Worker threads (default: all cores).
    pub threads: Option<usize>,
    /// Stop after writing this many shards in this run (to split a run, or to test resuming).
    pub max_shards: Option<usize>,
    /// Draw a progress bar on stderr (only if stderr is a terminal).
    pub progress: bool,
}

/// What a run did.
#[derive(Clone, Debug, PartialEq)]
pub struct CollectSummary {
    /// Shards computed in this run.
    pub shards_written: usize,
    /// Shards found on disk and kept.
    pub shards_skipped: usize,
    /// Trials run in this run.
    pub trials: u64,
    /// Wall time (s).
    pub seconds: f64,
    /// Whether the dataset is complete.
    pub complete: bool,
}

fn first_diff(
    a: &serde_json::Value,
    b: &serde_json::Value,
    path: &str,
) -> Option<(String, String, String)> {
    use serde_json::Value;
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            for (k, va) in x {
                let p = if path.is_empty() {
                    k.clone()
                } else {
                    format!("{path}.{k}")
                };
                match y.get(k) {
                    Some(vb) => {
                        if let Some(d) = first_diff(va, vb, &p) {
                            return Some(d);
                        }
                    }
                    None => return Some((p, va.to_string(), "<absent>".into())),
                }
            }
            y.keys()
                .find(|k| !x.contains_key(*k))
                .map(|k| (format!("{path}.{k}"), "<absent>".into(), y[k].to_string()))
        }
        (Value::Array(x), Value::Array(y)) if x.len() == y.len() => x
            .iter()
            .zip(y)
            .enumerate()
            .find_map(|(i, (va, vb))| first_diff(va, vb, &format!("{path}[{i}]"))),
        _ if a != b => Some((path.to_owned(), a.to_string(), b.to_string())),
        _ => None,
    }
}

fn progress_bar(total: u64, unit: &str, enabled: bool) -> indicatif::ProgressBar {
    use std::io::IsTerminal;
    if !enabled || !std::io::stderr().is_terminal() {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::with_draw_target(
        Some(total),
        indicatif::ProgressDrawTarget::stderr(),
    );
    if let Ok(style) = indicatif::ProgressStyle::with_template(&format!(
        "{{elapsed_precise}} [{{bar:40}}] {{pos}}/{{len}} {unit}, {{per_sec}}, ETA {{eta}} {{msg}}"
    )) {
        bar.set_style(style.progress_chars("=> "));
    }
    bar
}

/// Collects the dataset `config` describes into `dir` (created if needed), resuming a previous
/// run of the same parameters.
pub fn collect(dir: &Path, config: &CollectConfig, options: &RunOptions) -> Result<CollectSummary> {
    config.validate()?;
    let start = Instant::now();
    std::fs::create_dir_all(dir).map_err(io_err(dir))?;
    let manifest_path = dir.join(MANIFEST_FILE);
    let mut builder = rayon::ThreadPoolBuilder::new();
    if let Some(n) = options.threads {
        builder = builder.num_threads(n.max(1));
    }
    let pool = builder
        .build()
        .map_err(|e| config_err("threads", e.to_string()))?;

    let scenes: Vec<SceneRecord> = pool.install(|| {
        (0..config.scenes)
            .into_par_iter()
            .map(|i| {
                if config.urdf.is_empty() {
                    SceneRecord::new_in(config.seed, i, config.split, &config.sim)
                } else {
                    SceneRecord::new_urdf(config.seed, i, &config.urdf, &config.sim)
                }
            })
            .collect::<Result<Vec<_>>>()
    })?;
    let mut manifest = Manifest {
        schema: "parta-collect-dataset".into(),
        schema_version: DATASET_SCHEMA_VERSION,
        shard_format: SHARD_FORMAT.into(),
        direction_scheme: DIRECTION_SCHEME.into(),
        config: config.clone(),
        scenes,
        shards: Vec::new(),
        complete: false,
    };
    if manifest_path.exists() {
        let existing = Manifest::read(&manifest_path)?;
        let to_value = |m: &Manifest| {
            let mut v = serde_json::to_value(m).unwrap_or_default();
            if let Some(o) = v.as_object_mut() {
                o.remove("shards");
                o.remove("complete");
            }
            v
        };
        if let Some((field, existing, requested)) =
            first_diff(&to_value(&existing), &to_value(&manifest), "")
        {
            return Err(CollectError::Mismatch {
                path: manifest_path,
                field,
                existing,
                requested,
            });
        }
    }

    let unit = if config.points_per_scene == 0 {
        "scenes"
    } else {
        "trials"
    };
    let bar = progress_bar(
        config.scenes as u64 * config.progress_per_scene(),
        unit,
        options.progress,
    );
    let (mut written, mut skipped, mut trials) = (0, 0, 0u64);
    for k in 0..config.shard_count() {
        let file = shard_file(k);
        let path = dir.join(&file);
        let first = k * config.shard_size;
        let records = &manifest.scenes[first..(first + config.shard_size).min(config.scenes)];
        let shard = if path.exists() {
            let shard = Shard::read(&path)?;
            let expected: Vec<i64> = records.iter().map(|r| r.index as i64).collect();
            if shard.scene_index != expected || shard.directions != config.directions {
                return Err(format_err(
                    &path,
                    "scene_index",
                    format!(
                        "holds scenes {:?} with {} directions, expected {expected:?} with {}",
                        shard.scene_index, shard.directions, config.directions
                    ),
                ));
            }
            skipped += 1;
            bar.inc(records.len() as u64 * config.progress_per_scene());
            shard
        } else {
            if options.max_shards.is_some_and(|m| written >= m) {
                tracing::info!(
                    shard = k,
                    "shard limit reached; stopping (resume to finish)"
                );
                break;
            }
            let t0 = Instant::now();
            let shard = pool.install(|| build_shard(records, config, &bar))?;
            shard.write(&path)?;
            trials += shard.trial_count() as u64;
            written += 1;
            let [pull, push] = shard.successes();
            tracing::info!(
                shard = k,
                scenes = shard.scene_count(),
                samples = shard.sample_count(),
                trials = shard.trial_count(),
                pull_successes = pull,
                push_successes = push,
                seconds = t0.elapsed().as_secs_f64(),
                "shard written"
            );
            shard
        };
        manifest.shards.push(ShardEntry {
            index: k,
            file,
            first_scene: first,
            scenes: shard.scene_count(),
            points: shard.point_count(),
            instances: shard.instance_part_id.len(),
            samples: shard.sample_count(),
            trials: shard.trial_count(),
            successes: shard.successes(),
        });
        manifest.complete = manifest.shards.len() == config.shard_count();
        manifest.write(&manifest_path)?;
    }
    manifest.write(&manifest_path)?;
    bar.finish_and_clear();
    Ok(CollectSummary {
        shards_written: written,
        shards_skipped: skipped,
        trials,
        seconds: start.elapsed().as_secs_f64(),
        complete: manifest.complete,
    })
}

/// The trials of one sampled point, both primitives, all directions: `[primitive][direction]`.
/// `sample` is the point's index among the scene's samples (it seeds the jitter).
pub fn run_point_trials(
    scene: &SceneData,
    sample: usize,
    config: &CollectConfig,
) -> Result<[Vec<TrialOutcome>; 2]> {
    let mut out: [Vec<TrialOutcome>; 2] = [Vec::new(), Vec::new()];
    for p in Primitive::ALL {
        for d in 0..config.directions {
            out[p as usize].push(run_job(scene, sample, p, d, config)?);
        }
    }
    Ok(out)
}

/// The trial of direction `d` of primitive `p` at sample `sample` of `scene` (seeded as the
/// module docs say).
pub fn trial_spec(
    scene: &SceneData,
    sample: usize,
    p: Primitive,
    d: usize,
    config: &CollectConfig,
) -> TrialSpec {
    let point = &scene.cloud[scene.samples[sample]];
    let normal = Vector::from_array(point.normal);
    TrialSpec {
        point: Vector::from_array(point.position),
        normal,
        direction: direction(normal, d, config.directions, p),
        primitive: p,
        part_id: point.label,
        seed: mix_seed(&[
            config.seed,
            scene.record.index as u64,
            tag::TRIAL,
            sample as u64,
            p as u64,
            d as u64,
        ]),
    }
}

fn run_job(
    scene: &SceneData,
    sample: usize,
    p: Primitive,
    d: usize,
    config: &CollectConfig,
) -> Result<TrialOutcome> {
    let spec = trial_spec(scene, sample, p, d, config);
    let world = scene
        .record
        .world(&scene.world_config, &config.sim.object)?;
    run_trial_in(world, &config.trial, &spec).map_err(|e| match e {
        CollectError::World { source, .. } => CollectError::World {
            scene: scene.record.index,
            source,
        },
        other => other,
    })
}

/// Builds one shard: scenes in parallel, then every trial of the shard in parallel (on the
/// current rayon pool), assembled in index order.
pub fn build_shard(
    records: &[SceneRecord],
    config: &CollectConfig,
    bar: &indicatif::ProgressBar,
) -> Result<Shard> {
    let scenes: Vec<SceneData> = records
        .par_iter()
        .map(|r| {
            let mut sensor =
                Sensor::new(config.sensor).map_err(|e| CollectError::Sensor(e.to_string()))?;
            build_scene(
                r.clone(),
                config.seed,
                &config.sim,
                &mut sensor,
                config.points_per_scene,
            )
        })
        .collect::<Result<Vec<_>>>()?;
    let d = config.directions;
    let jobs: Vec<(usize, usize, Primitive, usize)> = scenes
        .iter()
        .enumerate()
        .flat_map(|(s, sc)| {
            (0..sc.samples.len()).flat_map(move |k| {
                Primitive::ALL
                    .into_iter()
                    .flat_map(move |p| (0..d).map(move |di| (s, k, p, di)))
            })
        })
        .collect();
    let outcomes: Vec<TrialOutcome> = jobs
        .par_iter()
        .map(|&(s, k, p, di)| {
            let o = run_job(&scenes[s], k, p, di, config);
            bar.inc(1);
            o
        })
        .collect::<Result<Vec<_>>>()?;
    let missing = records.len() as u64 * config.progress_per_scene() - jobs.len() as u64;
    bar.inc(missing);
    Ok(assemble(&scenes, &outcomes, config))
}

fn assemble(scenes: &[SceneData], outcomes: &[TrialOutcome], config: &CollectConfig) -> Shard {
    let d = config.directions;
    let mut sh = Shard {
        directions: d,
        point_offsets: vec![0],
        instance_offsets: vec![0],
        sample_offsets: vec![0],
        ..Shard::default()
    };
    let mut next = 0;
    for sc in scenes {
        sh.scene_index.push(sc.record.index as i64);
        sh.scene_category.push(
            parta_world::Category::ALL
                .iter()
                .position(|c| *c == sc.record.category)
                .unwrap_or(0) as u8,
        );
        sh.camera_pose.extend_from_slice(&sc.camera_pose);
        for (k, p) in sc.cloud.iter().enumerate() {
            sh.points.extend_from_slice(&p.position);
            sh.normals.extend_from_slice(&p.normal);
            sh.part_id.push(p.label);
            sh.class.push(sc.class[k]);
            sh.instance.push(sc.instance[k]);
            sh.npcs.extend_from_slice(&sc.npcs[k]);
        }
        let mut scores: Vec<Vec<[f32; 2]>> = vec![Vec::new(); sc.instances.len()];
        for &pi in &sc.samples {
            let inst = sc.instance[pi];
            let point = &sc.cloud[pi];
            let normal = Vector::from_array(point.normal);
            sh.sample_point.push(pi as i64);
            sh.sample_instance.push(inst);
            let mut score = [0.0f32; 2];
            for p in Primitive::ALL {
                let dirs: Vec<Vector> = (0..d).map(|i| direction(normal, i, d, p)).collect();
                let outs = &outcomes[next..next + d];
                next += d;
                let success: Vec<bool> = outs.iter().map(|o| o.success()).collect();
                score[p as usize] = point_score(&success);
                let best = best_direction(&dirs, &success);
                sh.sample_best_dir.extend_from_slice(&best.to_array());
                let best_part = match sc.instances.get(inst.max(0) as usize) {
                    Some(i) if inst >= 0 => {
                        let r = &i.rotation;
                        std::array::from_fn::<f32, 3, _>(|c| {
                            r[0][c] * best.x + r[1][c] * best.y + r[2][c] * best.z
                        })
                    }
                    _ => [0.0; 3],
                };
                sh.sample_best_dir_part.extend_from_slice(&best_part);
                for (dir, o) in dirs.iter().zip(outs) {
                    sh.trial_dir.extend_from_slice(&dir.to_array());
                    sh.trial_status.push(o.status as u8);
                    sh.trial_travel.push(o.travel);
                }
            }
            sh.sample_score.extend_from_slice(&score);
            if inst >= 0 {
                scores[inst as usize].push(score);
            }
        }
        for (k, inst) in sc.instances.iter().enumerate() {
            sh.instance_part_id.push(inst.part_id);
            sh.instance_class.push(inst.class.index());
            sh.instance_rotation
                .extend(inst.rotation.iter().flat_map(|row| row.iter().copied()));
            sh.instance_translation.extend_from_slice(&inst.translation);
            sh.instance_scale.push(inst.scale);
            sh.instance_joint_kind.push(inst.joint_kind);
            sh.instance_joint_position.push(inst.joint_position);
            for p in 0..2 {
                let s: Vec<f32> = scores[k].iter().map(|s| s[p]).collect();
                sh.instance_part_score
                    .push(part_score(&s, config.part_score_threshold));
            }
            sh.instance_sample_count.push(scores[k].len() as i32);
        }
        sh.point_offsets.push(sh.part_id.len() as i64);
        sh.instance_offsets.push(sh.instance_part_id.len() as i64);
        sh.sample_offsets.push(sh.sample_point.len() as i64);
    }
    sh
}

/// The dataset directory's manifest path.
pub fn manifest_path(dir: &Path) -> PathBuf {
    dir.join(MANIFEST_FILE)
}
