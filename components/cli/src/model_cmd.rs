//! `parta train`, `parta eval invariance` and `parta eval metrics`: the model's tools.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressStyle};
use parta_collect::{Manifest, Shard};
use parta_model::infer::{Perception, PerceptionConfig};
use parta_model::net::ViewFrame;
use parta_model::train::{
    Metrics, Progress, TrainConfig, TrainInstance, TrainSample, TrainScene, evaluate, train,
};
use parta_schemas::PartClass;

/// `parta train --view-frame`: [`ViewFrame`] on the command line.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum ViewFrameArg {
    /// The world's axes.
    World,
    /// Turned so that the camera lies along +x.
    Camera,
}

/// Training presets.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum TrainPreset {
    /// A tiny network, two epochs: smoke tests.
    Tiny,
    /// The shipped weights: the default network, 1148 steps of a 60-epoch schedule (≈ 16–28 min on 2 cores).
    Small,
    /// Pre-training on a scene-only dataset (`parta collect --preset scenes`): 7000 steps of 8 clouds.
    Scenes,
    /// The M-Where2Act baseline (`parta eval --method m-where2act`): the backbone and a
    /// point-level head on the trial labels alone, the `small` schedule.
    #[value(name = "m-where2act")]
    MWhere2act,
}

/// `parta train`.
#[derive(Debug, clap::Args)]
pub struct TrainArgs {
    /// Dataset directory written by `parta collect`; repeat to train on several (e.g. a
    /// scene-only dataset for the segmentation and a trial dataset for the affordance).
    #[arg(long, required = true)]
    pub data: Vec<PathBuf>,
    /// Output weights (safetensors; the JSON sidecar and checkpoints go beside it).
    #[arg(long)]
    pub out: PathBuf,
    /// Settings preset.
    #[arg(long, value_enum, default_value = "small")]
    pub preset: TrainPreset,
    /// Seed (initialisation, shuffling, augmentation).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Epochs (overrides the preset).
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Wall-time budget in seconds, 0 = none (overrides the preset).
    #[arg(long)]
    pub time_budget_s: Option<f64>,
    /// Start from these weights (e.g. `--preset scenes` output) instead of a fresh
    /// initialisation.
    #[arg(long)]
    pub init: Option<PathBuf>,
    /// Optimizer steps to stop after (overrides the preset; 0 = none).
    #[arg(long)]
    pub max_steps: Option<usize>,
    /// Continue from the checkpoint beside `--out` (same settings required).
    #[arg(long)]
    pub resume: bool,
    /// The residual head reads the backbone's per-point features, as the paper's residual
    /// over the whole cloud does, instead of the cloud's points (overrides the preset).
    #[arg(long)]
    pub residual_from_features: Option<bool>,
    /// The axes the backbone sees each cloud in (overrides the preset; `world` in every
    /// preset). `camera`: turned about the vertical axis so that the camera lies along +x,
    /// perception that does not change when the scene and its camera turn about a vertical
    /// axis.
    #[arg(long, value_enum)]
    pub view_frame: Option<ViewFrameArg>,
    /// Range of the augmentation's uniform scale about the cloud's centroid, `LO,HI`
    /// (log-uniform; no preset scales: `1,1`).
    #[arg(long, value_parser = parse_scale_range, value_name = "LO,HI")]
    pub augment_scale: Option<[f32; 2]>,
    /// AdamW learning rate at the start of the cosine schedule (overrides the preset's 2e-3;
    /// lower to fine-tune `--init` weights without first undoing them).
    #[arg(long, value_name = "RATE")]
    pub learning_rate: Option<f64>,
    /// Largest tilt of the augmentation about each horizontal axis (rad; every preset's 0).
    #[arg(long, value_name = "RAD")]
    pub augment_tilt_rad: Option<f32>,
    /// Exponent β of the segmentation term's class balance: each class's points weigh
    /// `share^-β`, from the training scenes (0: unweighted, every preset's).
    #[arg(long, value_name = "BETA")]
    pub seg_class_balance: Option<f32>,
    /// Also write the final report (losses, validation metrics) as JSON here.
    #[arg(long)]
    pub report: Option<PathBuf>,
}

/// `parta eval ...`.
#[derive(Debug, clap::Subcommand)]
pub enum EvalCommand {
    /// Affordance under random rigid motions of the same scenes: canonical-frame heads vs the
    /// same heads fed world-frame coordinates.
    Invariance(InvarianceArgs),
    /// Validation metrics of weights on a dataset (every scene).
    Metrics(MetricsArgs),
    /// Episodes of the sim graph on generated objects, scored against the sim's joint states.
    Episodes(crate::episodes::EpisodesArgs),
    /// One SVG chart of success per method and category from `parta eval --method --json`
    /// files.
    Chart(crate::chart::ChartArgs),
}

/// `parta eval invariance`.
#[derive(Debug, clap::Args)]
pub struct InvarianceArgs {
    /// Weights from `parta train`.
    #[arg(long)]
    pub weights: PathBuf,
    /// Dataset directory (scenes to transform).
    #[arg(long)]
    pub data: PathBuf,
    /// Scenes used (from the start of the dataset).
    #[arg(long, default_value_t = 8)]
    pub scenes: usize,
    /// Random transforms per scene.
    #[arg(long, default_value_t = 4)]
    pub transforms: usize,
    /// Largest rotation about the vertical axis (degrees).
    #[arg(long, default_value_t = 180.0)]
    pub max_yaw_deg: f64,
    /// Largest rotation about each horizontal axis (degrees); default a tenth of
    /// `--max-yaw-deg`.
    #[arg(long)]
    pub max_tilt_deg: Option<f64>,
    /// Weights that segment each copy (the segmenter process's); default `--weights`.
    #[arg(long)]
    pub segmenter: Option<PathBuf>,
    /// Largest translation per axis (m).
    #[arg(long, default_value_t = 0.5)]
    pub max_translation_m: f64,
    /// Seed of the transforms.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

/// `parta eval metrics`.
#[derive(Debug, clap::Args)]
pub struct MetricsArgs {
    /// Weights from `parta train`.
    #[arg(long)]
    pub weights: PathBuf,
    /// Dataset directory.
    #[arg(long)]
    pub data: PathBuf,
    /// Also write the metrics (with the per-class confusion counts) as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

/// Scenes with fewer points are not used (the kNN graph needs more than `k`).
const MIN_SCENE_POINTS: usize = 64;

/// Reads every scene of a dataset as training scenes (skipping scenes without a cloud).
pub fn load_scenes(dir: &Path) -> Result<Vec<TrainScene>> {
    let manifest_path = dir.join("manifest.json");
    let manifest = Manifest::read(&manifest_path)?;
    if manifest.shards.is_empty() {
        bail!("{}: the dataset has no shards", manifest_path.display());
    }
    let mut scenes = Vec::new();
    let mut empty = 0;
    for entry in &manifest.shards {
        let path = dir.join(&entry.file);
        let shard = Shard::read(&path)?;
        for scene in
            shard_scenes(&shard).with_context(|| format!("converting {}", path.display()))?
        {
            // A viewpoint that saw nothing in the workspace (parta collect keeps its record).
            if scene.positions.len() < MIN_SCENE_POINTS {
                empty += 1;
            } else {
                scenes.push(scene);
            }
        }
    }
    if empty > 0 {
        eprintln!(
            "{}: skipped {empty} scene(s) with fewer than {MIN_SCENE_POINTS} points",
            dir.display()
        );
    }
    Ok(scenes)
}

fn class_of(raw: u8) -> Result<PartClass> {
    PartClass::try_from(raw).map_err(|v| anyhow::anyhow!("unknown part class {v}"))
}

fn triple(v: &[f32], i: usize) -> [f32; 3] {
    [v[3 * i], v[3 * i + 1], v[3 * i + 2]]
}

/// The scenes of one shard.
pub fn shard_scenes(shard: &Shard) -> Result<Vec<TrainScene>> {
    let mut out = Vec::with_capacity(shard.scene_count());
    for s in 0..shard.scene_count() {
        let pts = Shard::range(&shard.point_offsets, s);
        let insts = Shard::range(&shard.instance_offsets, s);
        let samples = Shard::range(&shard.sample_offsets, s);
        let mut scene = TrainScene {
            index: shard.scene_index[s] as u64,
            camera: triple(&shard.camera_pose[7 * s..], 0),
            ..Default::default()
        };
        for i in pts.clone() {
            scene.positions.push(triple(&shard.points, i));
            scene.normals.push(triple(&shard.normals, i));
            scene.class.push(class_of(shard.class[i])?);
            scene.instance.push(shard.instance[i]);
            scene.npcs.push(triple(&shard.npcs, i));
        }
        for k in insts {
            let r = &shard.instance_rotation[9 * k..9 * k + 9];
            scene.instances.push(TrainInstance {
                class: class_of(shard.instance_class[k])?,
                rotation: [[r[0], r[1], r[2]], [r[3], r[4], r[5]], [r[6], r[7], r[8]]],
                translation: triple(&shard.instance_translation, k),
                scale: shard.instance_scale[k],
                part_score: [
                    shard.instance_part_score[2 * k],
                    shard.instance_part_score[2 * k + 1],
                ],
            });
        }
        for p in samples {
            let d = &shard.sample_best_dir_part[6 * p..6 * p + 6];
            scene.samples.push(TrainSample {
                point: shard.sample_point[p] as u32,
                instance: shard.sample_instance[p] as u16,
                score: [shard.sample_score[2 * p], shard.sample_score[2 * p + 1]],
                best_dir_part: [[d[0], d[1], d[2]], [d[3], d[4], d[5]]],
            });
        }
        scene.validate()?;
        out.push(scene);
    }
    Ok(out)
}

fn print_metrics(m: &Metrics) {
    println!(
        "  segmentation mIoU {:.3} | instance acc {:.3} | NPCS err {:.4} | rot err {:.1}° | \
         trans err {:.3} m",
        m.segmentation_miou,
        m.instance_accuracy,
        m.npcs_error,
        m.rotation_error_deg,
        m.translation_error_m,
    );
    if m.affordance_l2.is_nan() {
        // A scene-only dataset (`parta collect --points 0`) has no interaction labels.
        println!("  affordance: no labelled points | scenes {}", m.scenes);
    } else {
        println!(
            "  affordance L2 {:.4} | corr {:.3} | part ranking acc {:.3} ({} of {} pairs found) \
             | scenes {}",
            m.affordance_l2,
            m.affordance_correlation,
            m.part_ranking_accuracy,
            m.part_ranking_pairs[1],
            m.part_ranking_pairs[0],
            m.scenes
        );
    }
}

/// Per class: its true points, IoU, the classes its points are mistaken for (largest shares
/// first, those of at least 2 %) and how many of its instances were found. Classes neither in
/// the truth nor predicted are left out.
fn class_table(m: &Metrics) -> String {
    let mut text = format!(
        "  {:<20} {:>8} {:>6}  {:<56} instances found\n",
        "class", "points", "IoU", "mistaken for (share of its points)"
    );
    for class in PartClass::ALL {
        let c = class.index() as usize;
        let truth: u64 = m.confusion[c].iter().sum();
        let predicted: u64 = m.confusion.iter().map(|row| row[c]).sum();
        if truth == 0 && predicted == 0 {
            continue;
        }
        let iou = m
            .class_iou(class)
            .map_or_else(|| "-".to_owned(), |v| format!("{v:.3}"));
        let mut mistaken: Vec<(u64, PartClass)> = PartClass::ALL
            .into_iter()
            .filter(|&o| o != class)
            .map(|o| (m.confusion[c][o.index() as usize], o))
            .filter(|&(n, _)| truth > 0 && n * 50 >= truth && n > 0)
            .collect();
        mistaken.sort_by(|a, b| b.0.cmp(&a.0).then(a.1.index().cmp(&b.1.index())));
        let mistaken = mistaken
            .iter()
            .map(|&(n, o)| format!("{} {:.2}", o.gapartnet_name(), n as f64 / truth as f64))
            .collect::<Vec<_>>()
            .join(", ");
        let [instances, found] = m.class_instances[c];
        let found = if instances == 0 {
            "-".to_owned()
        } else {
            format!("{found} of {instances}")
        };
        text += &format!(
            "  {:<20} {truth:>8} {iou:>6}  {mistaken:<56} {found}\n",
            class.gapartnet_name()
        );
    }
    text
}

/// The loss terms of a step or an epoch on one line (the point-level head's only when on).
fn losses_text(l: &parta_model::train::Losses) -> String {
    let mut text = format!(
        "loss {:.4} (seg {:.3} off {:.3} npcs {:.3} point {:.3} dir {:.3} part {:.3} res {:.3}",
        l.total, l.seg, l.offset, l.npcs, l.point, l.direction, l.part, l.residual
    );
    if l.point_level != 0.0 || l.point_level_direction != 0.0 {
        text += &format!(
            " point-level {:.3} dir {:.3}",
            l.point_level, l.point_level_direction
        );
    }
    text + ")"
}

/// `LO,HI`: two positive factors, `LO ≤ HI`.
fn parse_scale_range(text: &str) -> Result<[f32; 2], String> {
    let values: Vec<&str> = text.split(',').map(str::trim).collect();
    let [lo, hi] = values[..] else {
        return Err(format!("{text:?}: want two factors, LO,HI"));
    };
    let factor = |v: &str| {
        v.parse::<f32>()
            .map_err(|e| format!("{text:?}: {v:?} is not a number ({e})"))
    };
    let (lo, hi) = (factor(lo)?, factor(hi)?);
    if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && lo <= hi) {
        return Err(format!("{text:?}: want positive factors with LO ≤ HI"));
    }
    Ok([lo, hi])
}

/// The training settings `args` ask for: the preset's, with the flags' overrides.
fn train_config(args: &TrainArgs) -> TrainConfig {
    let mut config = match args.preset {
        TrainPreset::Tiny => TrainConfig::tiny(),
        TrainPreset::Small => TrainConfig::small(),
        TrainPreset::Scenes => TrainConfig::scenes(),
        TrainPreset::MWhere2act => TrainConfig::m_where2act(),
    };
    config.init = args.init.clone();
    if let Some(on) = args.residual_from_features {
        config.model.residual_from_features = on;
    }
    if let Some(frame) = args.view_frame {
        config.model.view_frame = match frame {
            ViewFrameArg::World => ViewFrame::World,
            ViewFrameArg::Camera => ViewFrame::Camera,
        };
    }
    if let Some(range) = args.augment_scale {
        config.augment_scale = range;
    }
    if let Some(tilt) = args.augment_tilt_rad {
        config.augment_tilt_rad = tilt;
    }
    if let Some(rate) = args.learning_rate {
        config.learning_rate = rate;
    }
    if let Some(beta) = args.seg_class_balance {
        config.seg_class_balance = beta;
    }
    if let Some(m) = args.max_steps {
        config.max_steps = m;
    }
    if let Some(seed) = args.seed {
        config.seed = seed;
    }
    if let Some(e) = args.epochs {
        config.epochs = e;
    }
    if let Some(t) = args.time_budget_s {
        config.time_budget_s = t;
    }
    config
}

/// `parta train`.
pub fn run_train(args: TrainArgs) -> Result<ExitCode> {
    let config = train_config(&args);
    let mut scenes = Vec::new();
    for (d, dir) in args.data.iter().enumerate() {
        // Scene indices restart in every dataset; keep them unique (kNN cache, reports).
        scenes.extend(load_scenes(dir)?.into_iter().map(|mut scene| {
            scene.index += (d as u64) << 32;
            scene
        }));
    }
    let names: Vec<String> = args.data.iter().map(|d| d.display().to_string()).collect();
    println!(
        "parta train: {} scenes from {}, preset {:?}, seed {}, {} epochs, budget {} s",
        scenes.len(),
        names.join(" + "),
        args.preset,
        config.seed,
        config.epochs,
        config.time_budget_s
    );
    if let Some(dir) = args.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let bar = ProgressBar::new(0);
    bar.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} steps {elapsed}<{eta} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let mut on_progress = |p: &Progress| match p {
        Progress::Start {
            steps_per_epoch,
            epochs,
            first_epoch,
            fresh_from_init,
        } => {
            if !fresh_from_init.is_empty() {
                bar.suspend(|| {
                    println!(
                        "--init: {} start fresh (the init's head options shape them otherwise)",
                        fresh_from_init.join(", ")
                    )
                });
            }
            bar.set_length((*steps_per_epoch * epochs) as u64);
            bar.set_position((*steps_per_epoch * first_epoch) as u64);
        }
        Progress::Step { epoch, losses, .. } => {
            bar.inc(1);
            bar.set_message(format!("ep {epoch} {}", losses_text(losses)));
        }
        Progress::Epoch {
            epoch,
            losses,
            metrics,
            elapsed_s,
        } => {
            bar.suspend(|| {
                println!(
                    "epoch {epoch} ({elapsed_s:.0} s): {}; validation:",
                    losses_text(losses)
                );
                print_metrics(metrics);
            });
        }
    };
    let report = train(&scenes, &config, &args.out, args.resume, &mut on_progress)?;
    bar.finish_and_clear();
    println!(
        "wrote {} after {} epochs, {} steps, {:.0} s ({} train / {} validation scenes); final validation:",
        args.out.display(),
        report.epochs,
        report.steps,
        report.elapsed_s,
        report.train_scenes,
        report.validation_scenes
    );
    print_metrics(&report.metrics);
    if let Some(path) = &args.report {
        std::fs::write(path, serde_json::to_string_pretty(&report)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(ExitCode::SUCCESS)
}

/// `parta eval ...`.
pub fn run_eval(cmd: EvalCommand) -> Result<ExitCode> {
    match cmd {
        EvalCommand::Metrics(args) => {
            let model = parta_model::net::Model::load(&args.weights, &candle_core::Device::Cpu)?;
            let scenes = load_scenes(&args.data)?;
            let refs: Vec<&TrainScene> = scenes.iter().collect();
            let m = evaluate(&model, &refs)?;
            println!("{} on {}:", args.weights.display(), args.data.display());
            print_metrics(&m);
            print!("{}", class_table(&m));
            if let Some(path) = &args.json {
                std::fs::write(path, serde_json::to_string_pretty(&m)? + "\n")
                    .with_context(|| format!("writing {}", path.display()))?;
            }
            Ok(ExitCode::SUCCESS)
        }
        EvalCommand::Invariance(args) => run_invariance(args),
        EvalCommand::Episodes(args) => crate::episodes::run(args),
        EvalCommand::Chart(args) => crate::chart::run(args),
    }
}

fn run_invariance(args: InvarianceArgs) -> Result<ExitCode> {
    let load = |path: &Path| {
        Perception::load(path, PerceptionConfig::default())
            .with_context(|| format!("loading {}", path.display()))
    };
    let perception = load(&args.weights)?;
    let segmenter = args.segmenter.as_deref().map(load).transpose()?;
    let scenes = load_scenes(&args.data)?;
    let scenes = &scenes[..args.scenes.min(scenes.len())];
    let max_tilt_deg = args.max_tilt_deg.unwrap_or(args.max_yaw_deg / 10.0);
    let report = parta_model::invariance::measure(
        segmenter.as_ref().unwrap_or(&perception),
        &perception,
        scenes,
        &parta_model::invariance::InvarianceConfig {
            transforms: args.transforms,
            max_yaw_rad: args.max_yaw_deg.to_radians(),
            max_tilt_rad: max_tilt_deg.to_radians(),
            max_translation_m: args.max_translation_m,
            seed: args.seed,
        },
    )?;
    println!(
        "affordance-map correlation with the untransformed scene over {} scenes × {} transforms \
         (yaw ≤ {}°, tilt ≤ {max_tilt_deg}°, translation ≤ {} m):",
        scenes.len(),
        args.transforms,
        args.max_yaw_deg,
        args.max_translation_m
    );
    println!("{report}");
    Ok(ExitCode::SUCCESS)
}

/// The default object seen by the default camera, sensed as the graph does (2048 points).
pub(crate) fn synthetic_scene() -> Result<TrainScene> {
    let settings = parta_sim::SimSettings::default();
    let scene = parta_sim::Scene::build(&settings)?;
    let mut depth = Vec::new();
    let mut labels = Vec::new();
    let k = scene.camera.intrinsics;
    depth.resize(k.width as usize * k.height as usize, 0.0);
    labels.resize(depth.len(), 0);
    scene
        .camera
        .render_into(&scene.world, &mut depth, &mut labels);
    let header = parta_sim::depth_header(&scene.camera, 0);
    let mut sensor = parta_sensor::Sensor::new(parta_sensor::SensorConfig::default())?;
    let mut cloud = Vec::new();
    sensor.process(&header, &depth, None, &mut cloud)?;
    Ok(TrainScene {
        positions: cloud.iter().map(|p| p.position).collect(),
        normals: cloud.iter().map(|p| p.normal).collect(),
        camera: header.world_from_camera.position.map(|v| v as f32),
        ..Default::default()
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Train {
        #[command(flatten)]
        args: TrainArgs,
    }

    fn config_of(flags: &[&str]) -> Result<TrainConfig, clap::Error> {
        let argv = ["train", "--data", "d", "--out", "w.safetensors"];
        Train::try_parse_from(argv.iter().chain(flags)).map(|t| train_config(&t.args))
    }

    #[test]
    fn no_preset_balances_classes_and_the_flag_sets_the_exponent_alone() {
        for preset in ["tiny", "small", "scenes", "m-where2act"] {
            let config = config_of(&["--preset", preset]).unwrap();
            assert_eq!(config.seg_class_balance, 0.0, "{preset}");
            assert_eq!(config.weights.seg_class, None, "{preset}");
        }
        let set = config_of(&["--preset", "scenes", "--seg-class-balance", "0.5"]).unwrap();
        assert_eq!(set.seg_class_balance, 0.5);
        assert_eq!(
            TrainConfig {
                seg_class_balance: 0.0,
                ..set
            },
            TrainConfig::scenes()
        );
    }

    #[test]
    fn no_preset_turns_clouds_into_their_view_frame_and_the_flag_does_alone() {
        for preset in ["tiny", "small", "scenes", "m-where2act"] {
            let config = config_of(&["--preset", preset]).unwrap();
            assert_eq!(config.model.view_frame, ViewFrame::World, "{preset}");
        }
        let mut set = config_of(&["--preset", "scenes", "--view-frame", "camera"]).unwrap();
        assert_eq!(set.model.view_frame, ViewFrame::Camera);
        set.model.view_frame = ViewFrame::World;
        assert_eq!(set, TrainConfig::scenes());
        let err = config_of(&["--view-frame", "true"]).expect_err("a bool");
        assert!(err.to_string().contains("--view-frame"), "{err}");
        let mut tilted = config_of(&["--preset", "scenes", "--augment-tilt-rad", "0.3"]).unwrap();
        assert_eq!(tilted.augment_tilt_rad, 0.3);
        tilted.augment_tilt_rad = 0.0;
        assert_eq!(tilted, TrainConfig::scenes());
        let mut slow = config_of(&["--preset", "scenes", "--learning-rate", "5e-4"]).unwrap();
        assert_eq!(slow.learning_rate, 5e-4);
        slow.learning_rate = TrainConfig::scenes().learning_rate;
        assert_eq!(slow, TrainConfig::scenes());
    }

    #[test]
    fn no_preset_scales_and_the_flag_sets_the_scale_range_alone() {
        for preset in ["tiny", "small", "scenes", "m-where2act"] {
            let config = config_of(&["--preset", preset]).unwrap();
            assert_eq!(config.augment_scale, [1.0, 1.0], "{preset}");
        }
        let set = config_of(&["--preset", "scenes", "--augment-scale", "0.8, 1.25"]).unwrap();
        assert_eq!(set.augment_scale, [0.8, 1.25]);
        // Everything else stays the preset's.
        assert_eq!(
            TrainConfig {
                augment_scale: [1.0, 1.0],
                ..set
            },
            TrainConfig::scenes()
        );
        for bad in ["1.1", "0.9,1.1,1.2", "a,b", "1.2,0.8", "0,1", "nan,1"] {
            assert!(config_of(&["--augment-scale", bad]).is_err(), "{bad}");
        }
    }

    #[test]
    fn the_class_table_names_what_each_class_is_mistaken_for() {
        let mut m = Metrics::default();
        let [other, bar, door, drawer] = [
            PartClass::Other,
            PartClass::LineFixedHandle,
            PartClass::HingeDoor,
            PartClass::SliderDrawer,
        ]
        .map(|c| c.index() as usize);
        m.confusion[other][other] = 1000;
        m.confusion[door][door] = 90;
        m.confusion[door][drawer] = 7;
        m.confusion[door][other] = 2;
        m.confusion[door][bar] = 1;
        m.confusion[bar][door] = 10;
        m.confusion[bar][bar] = 20;
        m.confusion[bar][drawer] = 30;
        m.class_instances[door] = [4, 3];
        let table = class_table(&m);
        let row = |name: &str| {
            table
                .lines()
                .find(|l| l.split_whitespace().next() == Some(name))
                .unwrap_or_else(|| panic!("no {name} row in\n{table}"))
                .split_whitespace()
                .collect::<Vec<_>>()
                .join(" ")
        };
        assert_eq!(
            row("hinge_door"),
            "hinge_door 100 0.818 slider_drawer 0.07, other 0.02 3 of 4"
        );
        assert_eq!(
            row("line_fixed_handle"),
            "line_fixed_handle 60 0.328 slider_drawer 0.50, hinge_door 0.17 -"
        );
        // Predicted but never true: a row without an IoU.
        assert_eq!(row("slider_drawer"), "slider_drawer 0 - -");
        assert!(!table.contains("hinge_lid"), "{table}");
        assert_eq!(table.lines().count(), 5, "{table}");
    }
}
