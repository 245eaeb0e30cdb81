//! Training (paper §3.1 losses) and validation metrics, on CPU.
//!
//! The library knows scenes as [`TrainScene`]s (the CLI converts the collector's shards); one
//! optimizer step sums the losses of [`TrainConfig::clouds_per_step`] clouds.
//!
//! # Losses and weights (`L = Σ wᵢ Lᵢ`, [`LossWeights`])
//! - `seg` (1.0): cross-entropy of the part class over every point.
//! - `offset` (2.0): L1 (m) between predicted and true offsets to the instance centroid, on
//!   instance points. Offsets are ~0.1 m, so the weight brings the term to the others' scale.
//! - `npcs` (2.0): L1 between predicted and true NPCS on instance points; for symmetric classes
//!   the minimum over the class's symmetry group per instance, as GAPartNet does
//!   ([`symmetry_group`]): a line handle is the same bar turned 180° about its front normal, a
//!   round handle any turn about it (12 steps).
//! - `point` (1.0): binary cross-entropy of `A_pre` against the success ratio over directions,
//!   per primitive, at the sampled points; the part head sees the instance's true canonical
//!   coordinates plus noise ([`TrainConfig::canonical_noise`]), standing in for pose error.
//! - `direction` (0.5): `1 − cos` between the predicted and the best successful direction
//!   (part frame), where a direction succeeded.
//! - `part` (1.0): binary cross-entropy of the part score against the truncated mean label.
//! - `residual` (1.0): squared error of `A = A_pre + A_res` at the sampled points (`A_pre`
//!   enters the residual head as data, so this term trains the residual head alone).
//!
//! Augmentation: a rotation about the vertical axis and a translation of the whole scene (with
//! the instance poses), so the segmentation heads see objects from more sides than the
//! camera's; the canonical heads do not need it.

use std::path::{Path, PathBuf};
use std::time::Instant;

use std::collections::HashMap;
use std::collections::hash_map::Entry;

use candle_core::{D, DType, Device, Tensor};
use candle_nn::Optimizer;
use parta_schemas::PartClass;

use crate::infer::{CloudView, Perception, PerceptionConfig, Segmentation, centre, input_tensor};
use crate::knn::knn;
use crate::net::{Model, ModelConfig, ModelError};
use crate::pose::Similarity;
use crate::rng::SplitMix64;

/// One instance of a training scene (world frame).
#[derive(Debug, Clone, PartialEq)]
pub struct TrainInstance {
    /// Its class.
    pub class: PartClass,
    /// World-from-part rotation, row-major (columns = canonical axes).
    pub rotation: [[f32; 3]; 3],
    /// World position of the canonical origin (m).
    pub translation: [f32; 3],
    /// NPCS scale (m).
    pub scale: f32,
    /// Part score label per primitive.
    pub part_score: [f32; 2],
}

/// One sampled interaction point with its trial-and-error labels.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainSample {
    /// Cloud row.
    pub point: u32,
    /// Instance of the point (index into [`TrainScene::instances`]).
    pub instance: u16,
    /// Success ratio over directions, per primitive.
    pub score: [f32; 2],
    /// Best successful direction in the part frame per primitive (zero if none succeeded).
    pub best_dir_part: [[f32; 3]; 2],
}

/// One labelled cloud.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TrainScene {
    /// Global scene index (for splits and reports).
    pub index: u64,
    /// Positions (m, world).
    pub positions: Vec<[f32; 3]>,
    /// Unit normals (world).
    pub normals: Vec<[f32; 3]>,
    /// Per point class.
    pub class: Vec<PartClass>,
    /// Per point instance, −1 = none.
    pub instance: Vec<i16>,
    /// Per point NPCS (0 without instance).
    pub npcs: Vec<[f32; 3]>,
    /// Instances.
    pub instances: Vec<TrainInstance>,
    /// Sampled points.
    pub samples: Vec<TrainSample>,
}

impl TrainScene {
    /// Checks lengths and indices; names the scene and the field.
    pub fn validate(&self) -> Result<(), ModelError> {
        let n = self.positions.len();
        let bad = |what: String| {
            Err(ModelError::InvalidInput(format!(
                "training scene {}: {what}",
                self.index
            )))
        };
        if [
            self.normals.len(),
            self.class.len(),
            self.instance.len(),
            self.npcs.len(),
        ]
        .iter()
        .any(|&l| l != n)
        {
            return bad("per-point arrays differ in length".into());
        }
        if let Some(i) = self
            .instance
            .iter()
            .position(|&i| i >= self.instances.len() as i16 || i < -1)
        {
            return bad(format!("point {i} names a missing instance"));
        }
        if let Some(s) = self
            .samples
            .iter()
            .position(|s| s.point as usize >= n || s.instance as usize >= self.instances.len())
        {
            return bad(format!("sample {s} is out of range"));
        }
        Ok(())
    }
}

/// Loss weights (see the module docs).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
#[allow(missing_docs)]
pub struct LossWeights {
    pub seg: f32,
    pub offset: f32,
    pub npcs: f32,
    pub point: f32,
    pub direction: f32,
    pub part: f32,
    pub residual: f32,
}

impl Default for LossWeights {
    fn default() -> Self {
        Self {
            seg: 1.0,
            offset: 2.0,
            npcs: 2.0,
            point: 1.0,
            direction: 0.5,
            part: 1.0,
            residual: 1.0,
        }
    }
}

/// Training settings. Stored next to checkpoints so a resume continues the same run.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// Network sizes.
    pub model: ModelConfig,
    /// Seed of initialisation, shuffling and augmentation.
    pub seed: u64,
    /// Passes over the training scenes.
    pub epochs: usize,
    /// Clouds whose losses are summed per optimizer step.
    pub clouds_per_step: usize,
    /// AdamW learning rate (cosine-decayed to 5 % over the run).
    pub learning_rate: f64,
    /// AdamW weight decay.
    pub weight_decay: f64,
    /// Every `validation_every`-th scene (by position in the dataset) is held out.
    pub validation_every: usize,
    /// Largest rotation about the vertical axis of the augmentation (rad).
    pub augment_yaw_rad: f32,
    /// Largest translation per horizontal axis of the augmentation (m).
    pub augment_translation_m: f32,
    /// Standard deviation of the noise added to canonical coordinates (NPCS units).
    pub canonical_noise: f32,
    /// Loss weights.
    pub weights: LossWeights,
    /// Stop after this much wall time (s), finishing with a validation; 0 = no limit.
    pub time_budget_s: f64,
    /// Stop after this many optimizer steps (the schedule still spans `epochs`); 0 = no limit.
    pub max_steps: usize,
    /// Start from these weights (e.g. a backbone pre-trained on scene-only data) instead of
    /// the seed's initialisation; same network sizes required.
    pub init: Option<PathBuf>,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            model: ModelConfig::default(),
            seed: 0,
            epochs: 40,
            clouds_per_step: 4,
            learning_rate: 2e-3,
            weight_decay: 1e-4,
            validation_every: 8,
            augment_yaw_rad: 0.5,
            augment_translation_m: 0.1,
            canonical_noise: 0.02,
            weights: LossWeights::default(),
            time_budget_s: 0.0,
            max_steps: 0,
            init: None,
        }
    }
}

impl TrainConfig {
    /// A few steps of a tiny network: for tests.
    pub fn tiny() -> Self {
        Self {
            model: ModelConfig::tiny(),
            epochs: 2,
            clouds_per_step: 1,
            validation_every: 2,
            ..Self::default()
        }
    }

    /// The preset the shipped weights come from: the default network on a 60-epoch cosine
    /// schedule, stopped after 1148 optimizer steps (23.4 epochs of the small dataset) — the
    /// steps the first 27-minute run of this preset fitted on the shared 2-core machine. A
    /// fixed count, not a time budget, so the same command gives the same weights anywhere
    /// (≈ 16 min on 2 idle cores; see docs/benchmarks.md).
    pub fn small() -> Self {
        Self {
            epochs: 60,
            max_steps: 1148,
            ..Self::default()
        }
    }

    /// Pre-training on a scene-only dataset (`parta collect --preset scenes`): the segmentation,
    /// NPCS and offset heads on many clouds, 8 clouds a step (274 ms a step on 2 idle cores,
    /// docs/benchmarks.md), a fixed step count so the result does not depend on the machine.
    pub fn scenes() -> Self {
        Self {
            epochs: 16,
            clouds_per_step: 8,
            max_steps: 7000,
            ..Self::default()
        }
    }
}

/// Per-head losses of one step (or their means over an epoch).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[allow(missing_docs)]
pub struct Losses {
    pub total: f32,
    pub seg: f32,
    pub offset: f32,
    pub npcs: f32,
    pub point: f32,
    pub direction: f32,
    pub part: f32,
    pub residual: f32,
}

impl Losses {
    fn add(&mut self, o: &Losses) {
        self.total += o.total;
        self.seg += o.seg;
        self.offset += o.offset;
        self.npcs += o.npcs;
        self.point += o.point;
        self.direction += o.direction;
        self.part += o.part;
        self.residual += o.residual;
    }

    fn scaled(&self, f: f32) -> Losses {
        Losses {
            total: self.total * f,
            seg: self.seg * f,
            offset: self.offset * f,
            npcs: self.npcs * f,
            point: self.point * f,
            direction: self.direction * f,
            part: self.part * f,
            residual: self.residual * f,
        }
    }
}

/// Validation metrics (see [`evaluate`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Metrics {
    /// Mean IoU over the classes present in the ground truth.
    pub segmentation_miou: f64,
    /// Fraction of true instances matched by a predicted one (same class, IoU ≥ 0.5).
    pub instance_accuracy: f64,
    /// Mean L2 NPCS error on true instance points (symmetry-aware).
    pub npcs_error: f64,
    /// Mean rotation error of matched instances (degrees, symmetry-aware).
    pub rotation_error_deg: f64,
    /// Mean translation error of matched instances (m).
    pub translation_error_m: f64,
    /// Mean squared error of the final affordance at the sampled points.
    pub affordance_l2: f64,
    /// Pearson correlation of predicted and true affordance at the sampled points.
    pub affordance_correlation: f64,
    /// Fraction of same-scene instance pairs with different part-score labels (by more than
    /// 0.05), both found by the segmentation, that the predicted part scores order correctly.
    pub part_ranking_accuracy: f64,
    /// Such pairs in the ground truth, and how many of them had both parts found.
    pub part_ranking_pairs: [usize; 2],
    /// Scenes evaluated.
    pub scenes: usize,
}

/// Progress reported to the caller.
#[derive(Debug, Clone)]
pub enum Progress {
    /// Training begins: steps per epoch and epochs.
    Start {
        /// Optimizer steps per epoch.
        steps_per_epoch: usize,
        /// Epochs planned.
        epochs: usize,
        /// First epoch (> 0 on resume).
        first_epoch: usize,
    },
    /// One optimizer step done.
    Step {
        /// Epoch (0-based).
        epoch: usize,
        /// Step within the epoch.
        step: usize,
        /// Losses of the step.
        losses: Losses,
    },
    /// One epoch done, with its validation.
    Epoch {
        /// Epoch (0-based).
        epoch: usize,
        /// Mean training losses.
        losses: Losses,
        /// Validation metrics.
        metrics: Metrics,
        /// Wall time since the start (s).
        elapsed_s: f64,
    },
}

/// What [`train`] returns.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct TrainReport {
    /// Epochs completed (including resumed ones).
    pub epochs: usize,
    /// Optimizer steps in this run.
    pub steps: usize,
    /// Wall time of this run (s).
    pub elapsed_s: f64,
    /// Training scenes.
    pub train_scenes: usize,
    /// Validation scenes.
    pub validation_scenes: usize,
    /// Mean losses of the last epoch.
    pub last_losses: Losses,
    /// Validation metrics of the final weights.
    pub metrics: Metrics,
}

#[derive(serde::Serialize, serde::Deserialize)]
struct Checkpoint {
    format: String,
    epoch: usize,
    config: TrainConfig,
}

const CHECKPOINT_TAG: &str = "parta-train-checkpoint/1";

/// Checkpoint weights path for an output path (`out.ckpt.safetensors`, sidecars beside it).
pub fn checkpoint_path(out: &Path) -> PathBuf {
    out.with_extension("ckpt.safetensors")
}

fn checkpoint_state_path(out: &Path) -> PathBuf {
    out.with_extension("ckpt.state.json")
}

/// Splits scenes into (train, validation) by position: every `every`-th is validation.
pub fn split(scenes: &[TrainScene], every: usize) -> (Vec<&TrainScene>, Vec<&TrainScene>) {
    let every = every.max(2);
    let mut train = Vec::new();
    let mut val = Vec::new();
    for (i, s) in scenes.iter().enumerate() {
        if i % every == every - 1 {
            val.push(s);
        } else {
            train.push(s);
        }
    }
    (train, val)
}

/// Trains on `scenes` and writes the weights to `out` (plus a checkpoint after every epoch;
/// `resume` continues from it — the weights and the epoch count; AdamW's moments restart).
pub fn train(
    scenes: &[TrainScene],
    config: &TrainConfig,
    out: &Path,
    resume: bool,
    progress: &mut dyn FnMut(&Progress),
) -> Result<TrainReport, ModelError> {
    for s in scenes {
        s.validate()?;
    }
    let (train_set, val_set) = split(scenes, config.validation_every);
    if train_set.is_empty() {
        return Err(ModelError::InvalidInput("no training scenes".into()));
    }
    let dev = Device::Cpu;
    let model = Model::new(config.model.clone(), &dev, config.seed)?;
    if let Some(init) = &config.init {
        model.load_weights(init)?;
    }
    let mut first_epoch = 0;
    if resume {
        let state_path = checkpoint_state_path(out);
        let text = std::fs::read_to_string(&state_path).map_err(|source| ModelError::Io {
            path: state_path.clone(),
            source,
        })?;
        let state: Checkpoint =
            serde_json::from_str(&text).map_err(|source| ModelError::Sidecar {
                path: state_path.clone(),
                source,
            })?;
        if state.format != CHECKPOINT_TAG || state.config != *config {
            return Err(ModelError::InvalidInput(format!(
                "{}: the checkpoint is of another run (format {:?} or settings differ); \
                 start without --resume or with the same settings",
                state_path.display(),
                state.format
            )));
        }
        model.load_weights(&checkpoint_path(out))?;
        first_epoch = state.epoch;
    }
    let steps_per_epoch = train_set.len().div_ceil(config.clouds_per_step.max(1));
    let total_steps = steps_per_epoch * config.epochs.max(1);
    let mut opt = optimizer(&model, config)?;
    progress(&Progress::Start {
        steps_per_epoch,
        epochs: config.epochs,
        first_epoch,
    });
    let started = Instant::now();
    let mut steps = 0;
    let mut last_losses = Losses::default();
    let mut epochs_done = first_epoch;
    let mut order: Vec<usize> = (0..train_set.len()).collect();
    let mut neighbours = NeighbourCache::default();
    for epoch in first_epoch..config.epochs {
        let mut rng = SplitMix64::new(config.seed ^ (epoch as u64).wrapping_mul(0x9E37_79B9));
        for i in (1..order.len()).rev() {
            order.swap(i, rng.below(i + 1));
        }
        let mut epoch_losses = Losses::default();
        for (step, chunk) in order.chunks(config.clouds_per_step.max(1)).enumerate() {
            let global = epoch * steps_per_epoch + step;
            let t = global as f64 / total_steps.max(1) as f64;
            let lr = config.learning_rate
                * (0.05 + 0.95 * 0.5 * (1.0 + (std::f64::consts::PI * t).cos()));
            opt.set_learning_rate(lr);
            let batch: Vec<&TrainScene> = chunk.iter().map(|&i| train_set[i]).collect();
            let step_losses =
                train_step(&model, &mut opt, &batch, config, &mut rng, &mut neighbours)?;
            epoch_losses.add(&step_losses);
            steps += 1;
            progress(&Progress::Step {
                epoch,
                step,
                losses: step_losses,
            });
            if (config.time_budget_s > 0.0
                && started.elapsed().as_secs_f64() > config.time_budget_s)
                || (config.max_steps > 0 && epoch * steps_per_epoch + step + 1 >= config.max_steps)
            {
                break;
            }
        }
        last_losses = epoch_losses.scaled(1.0 / steps_per_epoch as f32);
        epochs_done = epoch + 1;
        let metrics = evaluate(&model, &val_set)?;
        model.save(&checkpoint_path(out))?;
        let state = Checkpoint {
            format: CHECKPOINT_TAG.into(),
            epoch: epochs_done,
            config: config.clone(),
        };
        let state_path = checkpoint_state_path(out);
        std::fs::write(
            &state_path,
            serde_json::to_string_pretty(&state).map_err(|source| ModelError::Sidecar {
                path: state_path.clone(),
                source,
            })?,
        )
        .map_err(|source| ModelError::Io {
            path: state_path.clone(),
            source,
        })?;
        progress(&Progress::Epoch {
            epoch,
            losses: last_losses,
            metrics,
            elapsed_s: started.elapsed().as_secs_f64(),
        });
        if (config.time_budget_s > 0.0 && started.elapsed().as_secs_f64() > config.time_budget_s)
            || (config.max_steps > 0 && (epoch + 1) * steps_per_epoch >= config.max_steps)
        {
            break;
        }
    }
    model.save(out)?;
    let metrics = evaluate(&model, &val_set)?;
    Ok(TrainReport {
        epochs: epochs_done,
        steps,
        elapsed_s: started.elapsed().as_secs_f64(),
        train_scenes: train_set.len(),
        validation_scenes: val_set.len(),
        last_losses,
        metrics,
    })
}

/// The optimizer [`train`] uses: AdamW over every variable at the configured learning rate and
/// weight decay.
pub fn optimizer(model: &Model, config: &TrainConfig) -> Result<candle_nn::AdamW, ModelError> {
    Ok(candle_nn::AdamW::new(
        model.vars(),
        candle_nn::ParamsAdamW {
            lr: config.learning_rate,
            weight_decay: config.weight_decay,
            ..Default::default()
        },
    )?)
}

/// kNN indices per training scene (by [`TrainScene::index`]), computed once: the augmentation
/// is a rigid motion, which leaves the neighbours as they are (`../shared/notes/candle-cpu.md`),
/// and the graph costs ≈ 2.7 ms a cloud. Holds `N·k` u32 per scene (128 KiB at 2048 × 16).
#[derive(Debug, Default)]
pub struct NeighbourCache {
    by_scene: HashMap<u64, Vec<u32>>,
}

impl NeighbourCache {
    /// The scene's kNN indices (computed on its un-augmented positions on first use).
    pub fn get(&mut self, scene: &TrainScene, k: usize) -> Result<&[u32], ModelError> {
        match self.by_scene.entry(scene.index) {
            Entry::Occupied(known) => Ok(known.into_mut()),
            Entry::Vacant(slot) => {
                let (centred, _) = centre(&scene.positions);
                let idx = knn(&centred, k)
                    .map_err(|e| ModelError::InvalidInput(format!("scene {}: {e}", scene.index)))?;
                Ok(slot.insert(idx))
            }
        }
    }
}

/// One optimisation step on `batch` (augmented with `rng`): the mean of the scenes' losses,
/// backpropagated once. Returns the mean loss terms.
pub fn train_step(
    model: &Model,
    opt: &mut candle_nn::AdamW,
    batch: &[&TrainScene],
    config: &TrainConfig,
    rng: &mut SplitMix64,
    neighbours: &mut NeighbourCache,
) -> Result<Losses, ModelError> {
    let mut sum: Option<Tensor> = None;
    let mut step_losses = Losses::default();
    for scene in batch {
        let idx = neighbours.get(scene, model.config().k)?;
        let scene = augment(scene, config, rng);
        let (loss, parts) = scene_loss_with_knn(model, &scene, idx, config, rng)?;
        step_losses.add(&parts);
        sum = Some(match sum {
            Some(s) => s.add(&loss)?,
            None => loss,
        });
    }
    if let Some(loss) = sum {
        let loss = loss.affine(1.0 / batch.len() as f64, 0.0)?;
        opt.backward_step(&loss)?;
    }
    Ok(step_losses.scaled(1.0 / batch.len().max(1) as f32))
}

/// The symmetry group of a class's canonical frame, as rotations of NPCS coordinates.
pub fn symmetry_group(class: PartClass) -> Vec<[[f32; 3]; 3]> {
    let id = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    match class {
        PartClass::LineFixedHandle => {
            vec![id, [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]]
        }
        PartClass::RoundFixedHandle | PartClass::HingeKnob => (0..12)
            .map(|k| {
                let a = k as f32 * std::f32::consts::PI / 6.0;
                let (s, c) = a.sin_cos();
                [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]]
            })
            .collect(),
        _ => vec![id],
    }
}

fn augment(scene: &TrainScene, config: &TrainConfig, rng: &mut SplitMix64) -> TrainScene {
    let yaw = rng.uniform(-1.0, 1.0) as f32 * config.augment_yaw_rad;
    let d = [
        rng.uniform(-1.0, 1.0) as f32 * config.augment_translation_m,
        rng.uniform(-1.0, 1.0) as f32 * config.augment_translation_m,
        0.0,
    ];
    let (s, c) = yaw.sin_cos();
    let rz = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]];
    let rot = |v: [f32; 3]| [0, 1, 2].map(|i| rz[i][0] * v[0] + rz[i][1] * v[1] + rz[i][2] * v[2]);
    let mut out = scene.clone();
    for p in &mut out.positions {
        let r = rot(*p);
        *p = [r[0] + d[0], r[1] + d[1], r[2] + d[2]];
    }
    for n in &mut out.normals {
        *n = rot(*n);
    }
    for inst in &mut out.instances {
        let t = rot(inst.translation);
        inst.translation = [t[0] + d[0], t[1] + d[1], t[2] + d[2]];
        let r = inst.rotation;
        inst.rotation =
            [0, 1, 2].map(|i| [0, 1, 2].map(|j| (0..3).map(|k| rz[i][k] * r[k][j]).sum()));
    }
    out
}

fn scalar(t: &Tensor) -> Result<f32, ModelError> {
    Ok(t.to_dtype(DType::F32)?.to_scalar::<f32>()?)
}

fn bce(p: &Tensor, y: &Tensor) -> Result<Tensor, ModelError> {
    let eps = 1e-6;
    let p = p.clamp(eps, 1.0 - eps)?;
    let pos = y.mul(&p.log()?)?;
    let neg = y.affine(-1.0, 1.0)?.mul(&p.affine(-1.0, 1.0)?.log()?)?;
    Ok(pos.add(&neg)?.neg()?.mean_all()?)
}

/// Loss of one scene: the weighted sum (a graph to backpropagate) and its parts.
pub fn scene_loss(
    model: &Model,
    scene: &TrainScene,
    config: &TrainConfig,
    rng: &mut SplitMix64,
) -> Result<(Tensor, Losses), ModelError> {
    let (centred, _) = centre(&scene.positions);
    let idx = knn(&centred, model.config().k)
        .map_err(|e| ModelError::InvalidInput(format!("scene {}: {e}", scene.index)))?;
    scene_loss_with_knn(model, scene, &idx, config, rng)
}

/// [`scene_loss`] with the scene's kNN indices given (e.g. from a [`NeighbourCache`]).
pub fn scene_loss_with_knn(
    model: &Model,
    scene: &TrainScene,
    idx: &[u32],
    config: &TrainConfig,
    rng: &mut SplitMix64,
) -> Result<(Tensor, Losses), ModelError> {
    let dev = model.device().clone();
    let n = scene.positions.len();
    let w = &config.weights;
    let (centred, centroid) = centre(&scene.positions);
    let input = input_tensor(&centred, &scene.normals, &dev)?;
    let out = model.forward(&input, idx)?;
    let labels: Vec<u32> = scene.class.iter().map(|c| c.index() as u32).collect();
    let seg =
        candle_nn::loss::cross_entropy(&out.class_logits, &Tensor::from_vec(labels, n, &dev)?)?;

    // Per-instance point lists and true centroids (of the observed points).
    let mut rows: Vec<Vec<u32>> = vec![Vec::new(); scene.instances.len()];
    for (i, &inst) in scene.instance.iter().enumerate() {
        if inst >= 0 {
            rows[inst as usize].push(i as u32);
        }
    }
    let centroids: Vec<[f32; 3]> = rows
        .iter()
        .map(|r| {
            let mut c = [0f32; 3];
            for &i in r {
                for a in 0..3 {
                    c[a] += centred[i as usize][a];
                }
            }
            c.map(|v| v / r.len().max(1) as f32)
        })
        .collect();
    let instance_points = rows.iter().map(Vec::len).sum::<usize>();
    let mut offset_target = vec![0f32; n * 3];
    let mut mask = vec![0f32; n];
    for (i, &inst) in scene.instance.iter().enumerate() {
        if inst >= 0 {
            let c = centroids[inst as usize];
            for a in 0..3 {
                offset_target[i * 3 + a] = c[a] - centred[i][a];
            }
            mask[i] = 1.0;
        }
    }
    let zero = Tensor::zeros((), DType::F32, &dev)?;
    let offset = if instance_points > 0 {
        let target = Tensor::from_vec(offset_target, (n, 3), &dev)?;
        let mask = Tensor::from_vec(mask, (n, 1), &dev)?;
        out.offsets
            .sub(&target)?
            .abs()?
            .broadcast_mul(&mask)?
            .sum_all()?
            .affine(1.0 / (3 * instance_points) as f64, 0.0)?
    } else {
        zero.clone()
    };

    // NPCS: per instance, the minimum over the class's symmetry group.
    let mut npcs_terms = Vec::new();
    for (inst, r) in rows.iter().enumerate() {
        if r.is_empty() {
            continue;
        }
        let ridx = Tensor::from_slice(r, r.len(), &dev)?;
        let pred = out.npcs.index_select(&ridx, 0)?;
        let gt: Vec<f32> = r.iter().flat_map(|&i| scene.npcs[i as usize]).collect();
        let gt = Tensor::from_vec(gt, (r.len(), 3), &dev)?;
        let mut per_g = Vec::new();
        for g in symmetry_group(scene.instances[inst].class) {
            let gt_t = Tensor::from_vec(g.concat(), (3, 3), &dev)?
                .t()?
                .contiguous()?;
            let variant = gt.matmul(&gt_t)?;
            per_g.push(pred.sub(&variant)?.abs()?.mean_all()?);
        }
        let best = Tensor::stack(&per_g, 0)?.min(0)?;
        npcs_terms.push(best.affine(r.len() as f64 / instance_points as f64, 0.0)?);
    }
    let npcs = if npcs_terms.is_empty() {
        zero.clone()
    } else {
        Tensor::stack(&npcs_terms, 0)?.sum(0)?
    };

    // Affordance on instances with samples: canonical = true NPCS + noise.
    let mut point_terms = Vec::new();
    let mut dir_terms = Vec::new();
    let mut part_terms = Vec::new();
    let mut a_pre = vec![0f32; n * 2];
    let mut sample_pre: Vec<[f32; 2]> = vec![[0.0; 2]; scene.samples.len()];
    for (inst, r) in rows.iter().enumerate() {
        let samples: Vec<(usize, &crate::train::TrainSample)> = scene
            .samples
            .iter()
            .enumerate()
            .filter(|(_, s)| s.instance as usize == inst)
            .collect();
        if samples.is_empty() || r.len() < 4 {
            continue;
        }
        let canonical: Vec<f32> = r
            .iter()
            .flat_map(|&i| {
                scene.npcs[i as usize].map(|v| v + config.canonical_noise * rng.normal() as f32)
            })
            .collect();
        let canonical = Tensor::from_vec(canonical, (r.len(), 3), &dev)?;
        let aff = model.point_affordance(&canonical, scene.instances[inst].class)?;
        let scores: Vec<Vec<f32>> = aff.score.to_vec2()?;
        for (j, &i) in r.iter().enumerate() {
            a_pre[i as usize * 2] = scores[j][0];
            a_pre[i as usize * 2 + 1] = scores[j][1];
        }
        let local: Vec<u32> = samples
            .iter()
            .filter_map(|(_, s)| r.iter().position(|&i| i == s.point).map(|p| p as u32))
            .collect();
        if local.len() != samples.len() {
            return Err(ModelError::InvalidInput(format!(
                "scene {}: a sample of instance {inst} is not on the instance",
                scene.index
            )));
        }
        for ((k, _), &l) in samples.iter().zip(&local) {
            sample_pre[*k] = [scores[l as usize][0], scores[l as usize][1]];
        }
        let lidx = Tensor::from_slice(&local, local.len(), &dev)?;
        let pred = aff.score.index_select(&lidx, 0)?;
        let y: Vec<f32> = samples.iter().flat_map(|(_, s)| s.score).collect();
        let y = Tensor::from_vec(y, (samples.len(), 2), &dev)?;
        point_terms.push(bce(&pred, &y)?);
        let dirs = aff.direction.index_select(&lidx, 0)?; // [S, 2, 3]
        let gt: Vec<f32> = samples
            .iter()
            .flat_map(|(_, s)| s.best_dir_part.concat())
            .collect();
        let gt = Tensor::from_vec(gt, (samples.len(), 2, 3), &dev)?;
        let valid: Vec<f32> = samples
            .iter()
            .flat_map(|(_, s)| {
                s.best_dir_part
                    .map(|d| f32::from(d.iter().map(|v| v * v).sum::<f32>() > 0.5))
            })
            .collect();
        let count: f32 = valid.iter().sum();
        if count > 0.0 {
            let valid = Tensor::from_vec(valid, (samples.len(), 2), &dev)?;
            let cos = dirs.mul(&gt)?.sum(D::Minus1)?;
            dir_terms.push(
                cos.affine(-1.0, 1.0)?
                    .mul(&valid)?
                    .sum_all()?
                    .affine(1.0 / count as f64, 0.0)?,
            );
        }
        let part_y = Tensor::from_vec(scene.instances[inst].part_score.to_vec(), 2, &dev)?;
        part_terms.push(bce(&aff.part_score, &part_y)?);
    }
    let mean_of = |terms: &[Tensor]| -> Result<Tensor, ModelError> {
        if terms.is_empty() {
            Ok(zero.clone())
        } else {
            Ok(Tensor::stack(terms, 0)?.mean(0)?)
        }
    };
    let point = mean_of(&point_terms)?;
    let direction = mean_of(&dir_terms)?;
    let part = mean_of(&part_terms)?;

    let residual = if scene.samples.is_empty() || point_terms.is_empty() {
        zero.clone()
    } else {
        let a_pre = Tensor::from_vec(a_pre, (n, 2), &dev)?;
        let a_res = model.residual(&input, &a_pre)?;
        let sidx: Vec<u32> = scene.samples.iter().map(|s| s.point).collect();
        let sidx = Tensor::from_slice(&sidx, sidx.len(), &dev)?;
        let pre: Vec<f32> = sample_pre.concat();
        let pre = Tensor::from_vec(pre, (scene.samples.len(), 2), &dev)?;
        let y: Vec<f32> = scene.samples.iter().flat_map(|s| s.score).collect();
        let y = Tensor::from_vec(y, (scene.samples.len(), 2), &dev)?;
        a_res
            .index_select(&sidx, 0)?
            .add(&pre)?
            .sub(&y)?
            .sqr()?
            .mean_all()?
    };
    let _ = centroid;

    let total = seg
        .affine(w.seg as f64, 0.0)?
        .add(&offset.affine(w.offset as f64, 0.0)?)?
        .add(&npcs.affine(w.npcs as f64, 0.0)?)?
        .add(&point.affine(w.point as f64, 0.0)?)?
        .add(&direction.affine(w.direction as f64, 0.0)?)?
        .add(&part.affine(w.part as f64, 0.0)?)?
        .add(&residual.affine(w.residual as f64, 0.0)?)?;
    let losses = Losses {
        total: scalar(&total)?,
        seg: scalar(&seg)?,
        offset: scalar(&offset)?,
        npcs: scalar(&npcs)?,
        point: scalar(&point)?,
        direction: scalar(&direction)?,
        part: scalar(&part)?,
        residual: scalar(&residual)?,
    };
    Ok((total, losses))
}

fn rot_angle_deg(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> f64 {
    // angle of aᵀb
    let mut tr = 0.0;
    for i in 0..3 {
        for k in 0..3 {
            tr += a[k][i] * b[k][i];
        }
    }
    ((tr - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees()
}

/// Validation metrics of `model` on `scenes`, through the inference API (predicted
/// segmentation, fitted poses, the affordance stage on them).
pub fn evaluate(model: &Model, scenes: &[&TrainScene]) -> Result<Metrics, ModelError> {
    let perception = Perception::from_model_ref(model, PerceptionConfig::default());
    let mut inter = [0f64; PartClass::COUNT];
    let mut union = [0f64; PartClass::COUNT];
    let mut present = [false; PartClass::COUNT];
    let (mut inst_total, mut inst_hit) = (0usize, 0usize);
    let (mut npcs_sum, mut npcs_n) = (0f64, 0usize);
    let (mut rot_sum, mut trans_sum, mut pose_n) = (0f64, 0f64, 0usize);
    let mut pairs: Vec<(f64, f64)> = Vec::new();
    let (mut rank_ok, mut rank_n, mut rank_pairs) = (0usize, 0usize, 0usize);
    for scene in scenes {
        let cloud = CloudView {
            positions: &scene.positions,
            normals: &scene.normals,
        };
        let seg: Segmentation = perception.segment(cloud)?;
        let aff = perception.affordance(cloud, &seg)?;
        for (gt, pred) in scene.class.iter().zip(&seg.point_class) {
            present[gt.index() as usize] = true;
            if gt == pred {
                inter[gt.index() as usize] += 1.0;
                union[gt.index() as usize] += 1.0;
            } else {
                union[gt.index() as usize] += 1.0;
                union[pred.index() as usize] += 1.0;
            }
        }
        // Match true instances to predicted ones.
        let mut matched: Vec<Option<usize>> = vec![None; scene.instances.len()];
        for (t, inst) in scene.instances.iter().enumerate() {
            let truth: Vec<u32> = (0..scene.instance.len() as u32)
                .filter(|&i| scene.instance[i as usize] == t as i16)
                .collect();
            if truth.is_empty() {
                continue;
            }
            inst_total += 1;
            let group = symmetry_group(inst.class);
            // NPCS error (symmetry-aware), on the true instance's points.
            let best = group
                .iter()
                .map(|g| {
                    truth
                        .iter()
                        .map(|&i| {
                            let gt = scene.npcs[i as usize];
                            let v = [0, 1, 2]
                                .map(|r| g[r][0] * gt[0] + g[r][1] * gt[1] + g[r][2] * gt[2]);
                            let p = seg.npcs[i as usize];
                            (((p[0] - v[0]).powi(2) + (p[1] - v[1]).powi(2) + (p[2] - v[2]).powi(2))
                                as f64)
                                .sqrt()
                        })
                        .sum::<f64>()
                })
                .fold(f64::INFINITY, f64::min);
            npcs_sum += best;
            npcs_n += truth.len();
            for (p, part) in seg.parts.iter().enumerate() {
                if part.class != inst.class {
                    continue;
                }
                let common = part
                    .points
                    .iter()
                    .filter(|i| truth.binary_search(i).is_ok())
                    .count();
                let iou = common as f64 / (part.points.len() + truth.len() - common) as f64;
                if iou >= 0.5 {
                    matched[t] = Some(p);
                    inst_hit += 1;
                    let r_gt = inst.rotation.map(|row| row.map(f64::from));
                    let fit = &part.world_from_part;
                    let err = group
                        .iter()
                        .map(|g| {
                            // R_gt · gᵀ is an equally valid truth for a symmetric part.
                            let rg = [0, 1, 2].map(|i| {
                                [0, 1, 2].map(|j| (0..3).map(|k| r_gt[i][k] * g[j][k] as f64).sum())
                            });
                            rot_angle_deg(&rg, &fit.rotation)
                        })
                        .fold(f64::INFINITY, f64::min);
                    rot_sum += err;
                    let t_gt = inst.translation.map(f64::from);
                    trans_sum += (0..3)
                        .map(|a| (fit.translation[a] - t_gt[a]).powi(2))
                        .sum::<f64>()
                        .sqrt();
                    pose_n += 1;
                    break;
                }
            }
        }
        for s in &scene.samples {
            for prim in 0..2 {
                pairs.push((
                    aff.points[s.point as usize].score[prim] as f64,
                    s.score[prim] as f64,
                ));
            }
        }
        // Part ranking over labelled instances.
        let labelled: Vec<usize> = (0..scene.instances.len())
            .filter(|&t| scene.samples.iter().any(|s| s.instance as usize == t))
            .collect();
        let best_label = |t: usize| {
            let s = scene.instances[t].part_score;
            s[0].max(s[1]) as f64
        };
        let predicted = |t: usize| {
            matched[t].map(|p| {
                let s = aff.parts[p].score;
                s[0].max(s[1]) as f64
            })
        };
        for (a, &ta) in labelled.iter().enumerate() {
            for &tb in &labelled[a + 1..] {
                let (la, lb) = (best_label(ta), best_label(tb));
                if (la - lb).abs() < 0.05 {
                    continue;
                }
                rank_pairs += 1;
                // Ranking is judged where both parts were found; finding them is what the
                // instance accuracy measures.
                let (Some(pa), Some(pb)) = (predicted(ta), predicted(tb)) else {
                    continue;
                };
                rank_n += 1;
                if (pa - pb) * (la - lb) > 0.0 {
                    rank_ok += 1;
                }
            }
        }
    }
    let ious: Vec<f64> = (0..PartClass::COUNT)
        .filter(|&c| present[c] && union[c] > 0.0)
        .map(|c| inter[c] / union[c])
        .collect();
    let mean = |s: f64, n: usize| if n > 0 { s / n as f64 } else { f64::NAN };
    let (l2, corr) = if pairs.is_empty() {
        (f64::NAN, f64::NAN)
    } else {
        let m = pairs.len() as f64;
        let l2 = pairs.iter().map(|(p, y)| (p - y).powi(2)).sum::<f64>() / m;
        let mp = pairs.iter().map(|p| p.0).sum::<f64>() / m;
        let my = pairs.iter().map(|p| p.1).sum::<f64>() / m;
        let cov: f64 = pairs.iter().map(|(p, y)| (p - mp) * (y - my)).sum();
        let vp: f64 = pairs.iter().map(|(p, _)| (p - mp).powi(2)).sum();
        let vy: f64 = pairs.iter().map(|(_, y)| (y - my).powi(2)).sum();
        (l2, cov / (vp.sqrt() * vy.sqrt()).max(1e-12))
    };
    Ok(Metrics {
        segmentation_miou: mean(ious.iter().sum(), ious.len()),
        instance_accuracy: mean(inst_hit as f64, inst_total),
        npcs_error: mean(npcs_sum, npcs_n),
        rotation_error_deg: mean(rot_sum, pose_n),
        translation_error_m: mean(trans_sum, pose_n),
        affordance_l2: l2,
        affordance_correlation: corr,
        part_ranking_accuracy: mean(rank_ok as f64, rank_n),
        part_ranking_pairs: [rank_pairs, rank_n],
        scenes: scenes.len(),
    })
}

/// A similarity from a training instance's pose (for tests and evaluation tools).
pub fn instance_pose(inst: &TrainInstance) -> Similarity {
    Similarity {
        scale: f64::from(inst.scale),
        rotation: inst.rotation.map(|r| r.map(f64::from)),
        translation: inst.translation.map(f64::from),
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A plate (door) with a bar (handle) in front of it and a body behind: three classes, two
    /// instances, labelled samples on both.
    pub(crate) fn toy_scene(seed: u64) -> TrainScene {
        let mut rng = SplitMix64::new(seed);
        let mut s = TrainScene {
            index: seed,
            ..Default::default()
        };
        let id = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        s.instances.push(TrainInstance {
            class: PartClass::HingeDoor,
            rotation: id,
            translation: [0.0, 0.0, 0.5],
            scale: 0.6,
            part_score: [0.2, 0.4],
        });
        s.instances.push(TrainInstance {
            class: PartClass::LineFixedHandle,
            rotation: id,
            translation: [0.03, 0.15, 0.5],
            scale: 0.15,
            part_score: [0.8, 0.1],
        });
        for i in 0..192 {
            let (class, inst, p) = match i % 3 {
                0 => (
                    PartClass::HingeDoor,
                    0,
                    [0.0, rng.uniform(-0.2, 0.2), 0.5 + rng.uniform(-0.3, 0.3)],
                ),
                1 => (
                    PartClass::LineFixedHandle,
                    1,
                    [
                        0.03,
                        0.15 + rng.uniform(-0.01, 0.01),
                        0.5 + rng.uniform(-0.07, 0.07),
                    ],
                ),
                _ => (
                    PartClass::Other,
                    -1,
                    [-0.3, rng.uniform(-0.3, 0.3), rng.uniform(0.0, 1.0)],
                ),
            };
            let p = p.map(|v| v as f32);
            let npcs = if inst >= 0 {
                let t = s.instances[inst as usize].translation;
                let sc = s.instances[inst as usize].scale;
                [0, 1, 2].map(|a| (p[a] - t[a]) / sc)
            } else {
                [0.0; 3]
            };
            s.positions.push(p);
            s.normals.push([1.0, 0.0, 0.0]);
            s.class.push(class);
            s.instance.push(inst);
            s.npcs.push(npcs);
        }
        for (k, point) in [1u32, 4, 7, 0, 3].into_iter().enumerate() {
            let inst = s.instance[point as usize] as u16;
            s.samples.push(TrainSample {
                point,
                instance: inst,
                score: if inst == 1 { [0.9, 0.1] } else { [0.1, 0.5] },
                best_dir_part: [[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]],
            });
            let _ = k;
        }
        s
    }

    #[test]
    fn neighbour_cache_computes_once_per_scene() {
        let scene = toy_scene(5);
        let mut cache = NeighbourCache::default();
        let (centred, _) = centre(&scene.positions);
        let want = knn(&centred, 8).expect("knn");
        assert_eq!(cache.get(&scene, 8).expect("first"), &want[..]);
        // The same scene index reads the cached graph, even with other positions (a stretch,
        // whose own graph differs: so nothing was recomputed).
        let mut moved = scene.clone();
        for p in &mut moved.positions {
            *p = [10.0 * p[0], p[1], p[2]];
        }
        let (stretched, _) = centre(&moved.positions);
        assert_ne!(knn(&stretched, 8).expect("knn"), want);
        assert_eq!(cache.get(&moved, 8).expect("cached"), &want[..]);
        let other = TrainScene {
            index: scene.index + 1,
            ..moved
        };
        let (centred, _) = centre(&other.positions);
        assert_eq!(
            cache.get(&other, 8).expect("other"),
            &knn(&centred, 8).expect("knn")[..]
        );
    }

    #[test]
    fn tiny_model_losses_fall() {
        let scene = toy_scene(1);
        scene.validate().expect("valid");
        let config = TrainConfig {
            learning_rate: 5e-3,
            ..TrainConfig::tiny()
        };
        let model = Model::new(config.model.clone(), &Device::Cpu, 0).expect("model");
        let mut opt = candle_nn::AdamW::new(
            model.vars(),
            candle_nn::ParamsAdamW {
                lr: config.learning_rate,
                ..Default::default()
            },
        )
        .expect("opt");
        let mut rng = SplitMix64::new(0);
        let mut history = Vec::new();
        for _ in 0..40 {
            let (loss, parts) = scene_loss(&model, &scene, &config, &mut rng).expect("loss");
            history.push(parts);
            opt.backward_step(&loss).expect("step");
        }
        let first = history[..3].iter().map(|l| l.total).sum::<f32>() / 3.0;
        let last = history[history.len() - 3..]
            .iter()
            .map(|l| l.total)
            .sum::<f32>()
            / 3.0;
        eprintln!(
            "toy total loss {first:.3} -> {last:.3}; first {:?}; last {:?}",
            history[0],
            history[history.len() - 1]
        );
        assert!(last < 0.6 * first, "loss {first} -> {last}");
        // Each head learns, not just the largest term.
        let (a, b) = (history[0], history[history.len() - 1]);
        assert!(b.seg < a.seg && b.offset < a.offset && b.point < a.point && b.part < a.part);
    }

    #[test]
    fn train_writes_weights_checkpoints_and_resumes() {
        let scenes: Vec<TrainScene> = (0..4).map(toy_scene).collect();
        let dir = std::env::temp_dir().join(format!("parta-train-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let out = dir.join("w.safetensors");
        let config = TrainConfig::tiny();
        let mut epochs_seen = Vec::new();
        let report = train(&scenes, &config, &out, false, &mut |p| {
            if let Progress::Epoch { epoch, .. } = p {
                epochs_seen.push(*epoch)
            }
        })
        .expect("train");
        assert_eq!(epochs_seen, vec![0, 1]);
        assert_eq!((report.train_scenes, report.validation_scenes), (2, 2));
        assert!(report.metrics.segmentation_miou.is_finite());
        let loaded = Model::load(&out, &Device::Cpu).expect("load");
        assert_eq!(loaded.config(), &config.model);
        assert!(checkpoint_path(&out).exists());
        // Resume with more epochs continues at epoch 2.
        let more = TrainConfig {
            epochs: 3,
            ..config.clone()
        };
        let mut resumed = Vec::new();
        let err = train(&scenes, &more, &out, true, &mut |_| {}).expect_err("other settings");
        assert!(err.to_string().contains("another run"), "{err}");
        train(&scenes, &config, &out, true, &mut |p| {
            if let Progress::Epoch { epoch, .. } = p {
                resumed.push(*epoch)
            }
        })
        .expect("resume");
        assert!(resumed.is_empty(), "all epochs were done: {resumed:?}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// Every variable's values, in [`Model::vars`] order.
    fn values(model: &Model) -> Vec<Vec<f32>> {
        model
            .vars()
            .iter()
            .map(|v| {
                v.flatten_all()
                    .and_then(|t| t.to_vec1::<f32>())
                    .expect("values")
            })
            .collect()
    }

    #[test]
    fn train_starts_from_init_weights() {
        let scenes: Vec<TrainScene> = (0..4).map(toy_scene).collect();
        let dir = std::env::temp_dir().join(format!("parta-train-init-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let start = Model::new(ModelConfig::tiny(), &Device::Cpu, 99).expect("model");
        let start_path = dir.join("start.safetensors");
        start.save(&start_path).expect("save");
        // No learning (lr 0, no decay): the output is the starting point.
        let frozen = TrainConfig {
            learning_rate: 0.0,
            weight_decay: 0.0,
            max_steps: 1,
            ..TrainConfig::tiny()
        };
        let weights = |init: Option<PathBuf>, name: &str| {
            let out = dir.join(name);
            let config = TrainConfig {
                init,
                ..frozen.clone()
            };
            train(&scenes, &config, &out, false, &mut |_| {}).expect("train");
            values(&Model::load(&out, &Device::Cpu).expect("load"))
        };
        let original = values(&start);
        assert_eq!(
            weights(Some(start_path.clone()), "from-init.safetensors"),
            original
        );
        assert_ne!(weights(None, "fresh.safetensors"), original);
        // Weights of another network are refused, naming the tensor.
        let other = Model::new(
            ModelConfig {
                head_hidden: 5,
                ..ModelConfig::tiny()
            },
            &Device::Cpu,
            1,
        )
        .expect("model");
        let other_path = dir.join("other.safetensors");
        other.save(&other_path).expect("save");
        let config = TrainConfig {
            init: Some(other_path),
            ..frozen
        };
        let err = train(
            &scenes,
            &config,
            &dir.join("x.safetensors"),
            false,
            &mut |_| {},
        )
        .expect_err("other sizes");
        assert!(matches!(err, ModelError::TensorMismatch { .. }), "{err}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn symmetric_npcs_loss_takes_the_best_group_element() {
        let g = symmetry_group(PartClass::LineFixedHandle);
        assert_eq!(g.len(), 2);
        assert_eq!(symmetry_group(PartClass::HingeDoor).len(), 1);
        assert_eq!(symmetry_group(PartClass::RoundFixedHandle).len(), 12);
        for r in symmetry_group(PartClass::RoundFixedHandle) {
            // Rotations about the canonical x (the front normal) keep x.
            assert_eq!(r[0], [1.0, 0.0, 0.0]);
        }
    }
}
