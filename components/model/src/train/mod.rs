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
//! camera's; the canonical heads do not need it. Optionally a tilt about the horizontal axes
//! ([`TrainConfig::augment_tilt_rad`]). A network with
//! [`crate::net::ViewFrame::Camera`] sees each scene turned into its camera's view frame, as
//! inference turns every cloud, which undoes that augmentation (the camera turns with the
//! scene, the centring takes the translation): such a network learns from the views the data
//! holds.

use std::path::{Path, PathBuf};
use std::time::Instant;

use std::collections::HashMap;
use std::collections::hash_map::Entry;

use candle_core::{D, DType, Device, Tensor};
use candle_nn::Optimizer;
use parta_schemas::PartClass;

use crate::infer::{
    CloudView, Perception, PerceptionConfig, Segmentation, centre, input_tensor, view_yaw,
};
use crate::knn::knn;
use crate::net::{Model, ModelConfig, ModelError, ViewFrame};
use crate::pose::Similarity;
use crate::rng::SplitMix64;

mod data;
mod loss;
mod metrics;

pub use data::{TrainInstance, TrainSample, TrainScene, instance_pose, split};
use data::{augment, in_view_frame};
pub use loss::{
    LossWeights, Losses, NeighbourCache, scene_loss, scene_loss_with_knn, symmetry_group,
};
pub use metrics::{Metrics, evaluate};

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
    /// Largest rotation of the augmentation about each horizontal axis (rad), after the
    /// yaw: a camera whose tilt is known only this well. 0 draws nothing, so runs without it
    /// keep their random sequence. The view frame ([`ModelConfig::view_frame`]) undoes a yaw,
    /// not a tilt: this is what teaches it.
    pub augment_tilt_rad: f32,
    /// Range `[lo, hi]` of the augmentation's uniform scale about the cloud's centroid, drawn
    /// log-uniformly; `[1, 1]` scales nothing (and draws nothing, so runs without it keep
    /// their random sequence). The networks see clouds in metres: without it they know only
    /// the sizes the training objects come in.
    pub augment_scale: [f32; 2],
    /// Exponent β of the segmentation term's class balance: where `weights.seg_class` is
    /// unset and β > 0, each class's points weigh `f^-β` (f: the class's share of the
    /// training scenes' points), scaled to a mean of 1 over those points. Handles are well
    /// under 1 % of a cloud's points: unweighted, the term hardly sees them. 0 = no balance.
    pub seg_class_balance: f32,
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
            augment_tilt_rad: 0.0,
            augment_scale: [1.0, 1.0],
            seg_class_balance: 0.0,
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
            // No scale augmentation: ±25 % (`parta train --augment-scale 0.8,1.25`), which
            // spans the test split's larger objects, left the test-split segmentation where it
            // was and opened fewer episodes (docs/benchmarks.md "Scale augmentation").
            ..Self::default()
        }
    }

    /// The M-Where2Act baseline's network (`parta eval --method m-where2act`): the default
    /// backbone with a point-level head ([`ModelConfig::point_level_hidden`]) trained on the
    /// trial labels alone (score and direction per point in world axes; no segmentation, no
    /// parts, no canonical frame), on the shipped weights' schedule and augmentation.
    pub fn m_where2act() -> Self {
        Self {
            model: ModelConfig {
                point_level_hidden: 64,
                ..ModelConfig::default()
            },
            weights: LossWeights {
                point_level: 1.0,
                point_level_direction: 0.5,
                ..LossWeights::none()
            },
            ..Self::small()
        }
    }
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
        /// Tensors `init` did not give, left at the seed's initialisation
        /// ([`Model::load_init_weights`]); empty without `init`.
        fresh_from_init: Vec<String>,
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
        /// Validation metrics (boxed: with their per-class counts they outweigh the other
        /// events many times over).
        metrics: Box<Metrics>,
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
    if config.weights.point_level_on() && config.model.point_level_hidden == 0 {
        return Err(ModelError::InvalidConfig(
            "the point-level loss terms are on but the network has no point-level head \
             (model.point_level_hidden = 0)"
                .into(),
        ));
    }
    let [lo, hi] = config.augment_scale;
    if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && lo <= hi) {
        return Err(ModelError::InvalidConfig(format!(
            "augment_scale = [{lo}, {hi}] is not a range of positive factors (lo ≤ hi)"
        )));
    }
    let rate = config.learning_rate;
    if !(rate.is_finite() && rate >= 0.0) {
        return Err(ModelError::InvalidConfig(format!(
            "learning_rate = {rate} is not a finite rate ≥ 0"
        )));
    }
    let tilt = config.augment_tilt_rad;
    if !(tilt.is_finite() && (0.0..=std::f32::consts::FRAC_PI_2).contains(&tilt)) {
        return Err(ModelError::InvalidConfig(format!(
            "augment_tilt_rad = {tilt} is not an angle in [0, π/2]"
        )));
    }
    let balance = config.seg_class_balance;
    if !(balance.is_finite() && balance >= 0.0) {
        return Err(ModelError::InvalidConfig(format!(
            "seg_class_balance = {balance} is not a finite exponent ≥ 0"
        )));
    }
    if let Some(w) = &config.weights.seg_class
        && !w.iter().all(|v| v.is_finite() && *v >= 0.0)
    {
        return Err(ModelError::InvalidConfig(format!(
            "weights.seg_class = {w:?}: each class's weight must be finite and ≥ 0"
        )));
    }
    // The derived weights become part of the run's settings: the checkpoint records what was
    // trained with, and a resume on the same data derives the same.
    let balanced;
    let config = if balance > 0.0 && config.weights.seg_class.is_none() {
        balanced = TrainConfig {
            weights: LossWeights {
                seg_class: Some(class_balance(&train_set, balance)),
                ..config.weights.clone()
            },
            ..config.clone()
        };
        &balanced
    } else {
        config
    };
    let dev = Device::Cpu;
    let model = Model::new(config.model.clone(), &dev, config.seed)?;
    let fresh_from_init = match &config.init {
        Some(init) => model.load_init_weights(init)?,
        None => Vec::new(),
    };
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
        fresh_from_init,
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
            metrics: Box::new(metrics),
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

/// Per-class weights `f^-β` of the segmentation term, `f` each class's share of the points
/// of `scenes`, scaled so that their mean over those points is 1; classes without points
/// weigh 0.
pub fn class_balance(scenes: &[&TrainScene], beta: f32) -> [f32; PartClass::COUNT] {
    let mut count = [0u64; PartClass::COUNT];
    for scene in scenes {
        for class in &scene.class {
            count[class.index() as usize] += 1;
        }
    }
    let total: u64 = count.iter().sum();
    // count^-β: the share's total is a common factor, which the scaling below removes.
    let mut weight = [0f64; PartClass::COUNT];
    for (w, &c) in weight.iter_mut().zip(&count) {
        if c > 0 {
            *w = (c as f64).powf(-beta as f64);
        }
    }
    let mean: f64 = weight
        .iter()
        .zip(&count)
        .map(|(w, &c)| w * c as f64)
        .sum::<f64>()
        / (total.max(1)) as f64;
    weight.map(|w| if mean > 0.0 { (w / mean) as f32 } else { 0.0 })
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

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A plate (door) with a bar (handle) in front of it and a body behind: three classes, two
    /// instances, labelled samples on both.
    pub(crate) fn toy_scene(seed: u64) -> TrainScene {
        let mut rng = SplitMix64::new(seed);
        let mut s = TrainScene {
            index: seed,
            // In front of the door and off to one side: the view frame turns it.
            camera: [1.6, 0.3, 1.2],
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

    /// How far each instance point lies from where its pose and canonical coordinates put it.
    fn canonical_residuals(scene: &TrainScene) -> Vec<f32> {
        (0..scene.positions.len())
            .filter(|&i| scene.instance[i] >= 0)
            .map(|i| {
                let inst = &scene.instances[scene.instance[i] as usize];
                let q = scene.npcs[i];
                let placed = [0, 1, 2].map(|a| {
                    inst.translation[a]
                        + inst.scale * (0..3).map(|b| inst.rotation[a][b] * q[b]).sum::<f32>()
                });
                let p = scene.positions[i];
                (0..3)
                    .map(|a| (placed[a] - p[a]).powi(2))
                    .sum::<f32>()
                    .sqrt()
            })
            .collect()
    }

    fn mean_distance_to_centroid(positions: &[[f32; 3]]) -> f32 {
        let (centred, _) = centre(positions);
        centred
            .iter()
            .map(|p| (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt())
            .sum::<f32>()
            / positions.len() as f32
    }

    #[test]
    fn augmentation_scales_the_scene_about_its_centroid_and_keeps_its_canonical_labels_true() {
        let scene = toy_scene(3);
        assert!(canonical_residuals(&scene).iter().all(|&r| r < 1e-5));
        let config = TrainConfig {
            augment_yaw_rad: 0.7,
            augment_translation_m: 0.1,
            augment_scale: [0.8, 1.25],
            ..TrainConfig::tiny()
        };
        let spread = mean_distance_to_centroid(&scene.positions);
        let centroid = centre(&scene.positions).1;
        let mut rng = SplitMix64::new(11);
        let mut factors = Vec::new();
        let rigid = TrainConfig {
            augment_scale: [1.0, 1.0],
            ..config.clone()
        };
        for _ in 0..64 {
            // The same turn and shift the rigid motion draws first, from the same stream.
            let rigid_out = augment(&scene, &rigid, &mut rng.clone());
            let out = augment(&scene, &config, &mut rng);
            let k = out.instances[0].scale / scene.instances[0].scale;
            assert!((0.8..=1.25).contains(&k), "scale factor {k}");
            let k_handle = out.instances[1].scale / scene.instances[1].scale;
            assert!((k_handle - k).abs() < 1e-5, "{k_handle} against {k}");
            let grown = mean_distance_to_centroid(&out.positions) / spread;
            assert!(
                (grown - k).abs() < 1e-4,
                "the cloud grew {grown}, the parts {k}"
            );
            // The pivot is the centroid: it turns with the yaw (read off the door's pose, the
            // identity before) and moves by the horizontal translation, and no further.
            let r = out.instances[0].rotation;
            let turned = [
                r[0][0] * centroid[0] + r[0][1] * centroid[1],
                r[1][0] * centroid[0] + r[1][1] * centroid[1],
            ];
            let moved = centre(&out.positions).1;
            let rigid_moved = centre(&rigid_out.positions).1;
            assert!((0..3).all(|a| (moved[a] - rigid_moved[a]).abs() < 1e-5));
            assert!((moved[2] - centroid[2]).abs() < 1e-5);
            assert!((moved[0] - turned[0]).hypot(moved[1] - turned[1]) <= 0.1 * 2f32.sqrt() + 1e-5);
            let worst = canonical_residuals(&out).into_iter().fold(0f32, f32::max);
            assert!(
                worst < 1e-5,
                "a point is {worst} m from its canonical place"
            );
            for (n0, n1) in scene.normals.iter().zip(&out.normals) {
                let len = (n1[0] * n1[0] + n1[1] * n1[1] + n1[2] * n1[2]).sqrt();
                assert!((len - 1.0).abs() < 1e-5 && (n1[2] - n0[2]).abs() < 1e-6);
            }
            factors.push(k);
        }
        assert!(factors.iter().any(|&k| k < 0.9) && factors.iter().any(|&k| k > 1.1));
        // Log-uniform over a log-symmetric range: shrinking as likely as growing.
        let mean_log = factors.iter().map(|k| k.ln()).sum::<f32>() / factors.len() as f32;
        assert!(mean_log.abs() < 0.06, "mean log factor {mean_log}");
    }

    #[test]
    fn in_its_view_frame_a_scene_keeps_its_labels_and_the_loss_forgets_the_scenes_yaw() {
        let scene = toy_scene(5);
        let config = TrainConfig {
            augment_yaw_rad: 3.0,
            augment_translation_m: 0.4,
            ..TrainConfig::tiny()
        };
        let viewed = Model::new(
            ModelConfig {
                view_frame: ViewFrame::Camera,
                ..ModelConfig::tiny()
            },
            &Device::Cpu,
            2,
        )
        .expect("model");
        let world = Model::new(ModelConfig::tiny(), &Device::Cpu, 2).expect("model");
        let loss = |model: &Model, scene: &TrainScene| {
            scene_loss(model, scene, &config, &mut SplitMix64::new(9))
                .expect("loss")
                .1
        };
        let base = in_view_frame(&scene);
        assert!(canonical_residuals(&base).iter().all(|&r| r < 1e-5));
        let (viewed0, world0) = (loss(&viewed, &scene), loss(&world, &scene));
        let mut rng = SplitMix64::new(4);
        let mut world_changed = 0f32;
        for _ in 0..6 {
            let out = augment(&scene, &config, &mut rng);
            let turned = in_view_frame(&out);
            let worst = canonical_residuals(&turned)
                .into_iter()
                .fold(0f32, f32::max);
            assert!(
                worst < 1e-5,
                "a point is {worst} m from its canonical place"
            );
            // Up to the centring, the same scene as the unturned one's view frame.
            let (a, b) = (centre(&turned.positions).0, centre(&base.positions).0);
            assert!(
                a.iter()
                    .zip(&b)
                    .all(|(p, q)| (0..3).all(|k| (p[k] - q[k]).abs() < 1e-4))
            );
            for (i, i0) in turned.instances.iter().zip(&base.instances) {
                for (r, r0) in i.rotation.iter().zip(&i0.rotation) {
                    assert!((0..3).all(|k| (r[k] - r0[k]).abs() < 1e-5));
                }
            }
            let got = loss(&viewed, &out);
            for (term, a, b) in [
                ("seg", got.seg, viewed0.seg),
                ("offset", got.offset, viewed0.offset),
                ("npcs", got.npcs, viewed0.npcs),
                ("residual", got.residual, viewed0.residual),
            ] {
                assert!((a - b).abs() < 1e-4, "{term}: {a} against {b}");
            }
            let w = loss(&world, &out);
            world_changed = world_changed
                .max((w.seg - world0.seg).abs())
                .max((w.npcs - world0.npcs).abs());
        }
        // The world-frame network's loss does depend on the turn: the check above can fail.
        assert!(world_changed > 1e-3, "{world_changed}");
    }

    #[test]
    fn a_tilt_turns_the_scene_off_the_vertical_within_its_bound_and_keeps_its_labels_true() {
        let scene = toy_scene(6);
        let config = TrainConfig {
            augment_tilt_rad: 0.3,
            ..TrainConfig::tiny()
        };
        let mut rng = SplitMix64::new(3);
        let mut steepest = 0f32;
        for _ in 0..32 {
            let out = augment(&scene, &config, &mut rng);
            let worst = canonical_residuals(&out).into_iter().fold(0f32, f32::max);
            assert!(
                worst < 1e-5,
                "a point is {worst} m from its canonical place"
            );
            // The toy's normals are horizontal: their vertical component is the tilt's sine.
            for n in &out.normals {
                let off = n[2].abs().asin();
                assert!(off <= 0.3 * std::f32::consts::SQRT_2 + 1e-4, "{off}");
                steepest = steepest.max(off);
            }
        }
        assert!(steepest > 0.2, "{steepest}");
        // Untilted, the turn stays about the vertical.
        let flat = augment(&scene, &TrainConfig::tiny(), &mut rng);
        assert!(flat.normals.iter().all(|n| n[2].abs() < 1e-6));
        let bad_tilts = [-0.1, 2.0, f32::NAN].map(|augment_tilt_rad| TrainConfig {
            augment_tilt_rad,
            ..TrainConfig::tiny()
        });
        let bad_rates = [-1e-3, f64::NAN].map(|learning_rate| TrainConfig {
            learning_rate,
            ..TrainConfig::tiny()
        });
        let bad = bad_tilts.iter().map(|c| (c, "augment_tilt_rad"));
        let out = std::env::temp_dir().join("parta-bad-settings-never-written.safetensors");
        let scenes = [scene.clone(), toy_scene(7)];
        for (config, field) in bad.chain(bad_rates.iter().map(|c| (c, "learning_rate"))) {
            let err = train(&scenes, config, &out, false, &mut |_| {}).expect_err(field);
            assert!(!out.exists());
            assert!(err.to_string().contains(field), "{err}");
        }
    }

    #[test]
    fn without_a_scale_range_the_augmentation_stays_the_rigid_motion_it_was() {
        let scene = toy_scene(4);
        let config = TrainConfig {
            augment_yaw_rad: 0.7,
            augment_translation_m: 0.1,
            ..TrainConfig::tiny()
        };
        assert_eq!(config.augment_scale, [1.0, 1.0]);
        let mut rng = SplitMix64::new(5);
        let out = augment(&scene, &config, &mut rng);
        // The same three draws as before scales existed, and nothing after them.
        let mut replay = SplitMix64::new(5);
        let yaw = replay.uniform(-1.0, 1.0) as f32 * 0.7;
        let d = [0, 1].map(|_| replay.uniform(-1.0, 1.0) as f32 * 0.1);
        assert_eq!(rng.next_f64(), replay.next_f64());
        let (s, c) = yaw.sin_cos();
        for (p, q) in scene.positions.iter().zip(&out.positions) {
            let want = [c * p[0] - s * p[1] + d[0], s * p[0] + c * p[1] + d[1], p[2]];
            assert_eq!(*q, want);
        }
        for (a, b) in scene.instances.iter().zip(&out.instances) {
            assert_eq!(a.scale, b.scale);
        }
    }

    #[test]
    fn training_refuses_a_scale_range_that_is_not_one() {
        let scenes = vec![toy_scene(0), toy_scene(1), toy_scene(2)];
        let dir = std::env::temp_dir().join(format!("parta-scale-range-{}", std::process::id()));
        for bad in [[1.25, 0.8], [0.0, 1.0], [f32::NAN, 1.0]] {
            let config = TrainConfig {
                augment_scale: bad,
                ..TrainConfig::tiny()
            };
            let err = train(
                &scenes,
                &config,
                &dir.join("w.safetensors"),
                false,
                &mut |_| {},
            )
            .expect_err("a bad range trains");
            assert!(err.to_string().contains("augment_scale"), "{err}");
        }
        assert!(!dir.join("w.safetensors").exists());
    }

    #[test]
    fn class_balance_weighs_rarer_classes_more_and_averages_one_over_the_points() {
        let scenes = [toy_scene(0), toy_scene(1)];
        let mut rare = toy_scene(2);
        // A third of the toy's points are door points; make all but 4 of them body points.
        let mut kept = 0;
        for c in rare.class.iter_mut() {
            if *c == PartClass::HingeDoor {
                kept += 1;
                if kept > 4 {
                    *c = PartClass::Other;
                }
            }
        }
        let refs: Vec<&TrainScene> = scenes.iter().chain([&rare]).collect();
        let w = class_balance(&refs, 0.5);
        let count = |class: PartClass| {
            refs.iter()
                .flat_map(|s| &s.class)
                .filter(|&&c| c == class)
                .count() as f64
        };
        let total = count(PartClass::Other)
            + count(PartClass::HingeDoor)
            + count(PartClass::LineFixedHandle);
        let mean: f64 = [
            PartClass::Other,
            PartClass::HingeDoor,
            PartClass::LineFixedHandle,
        ]
        .iter()
        .map(|&c| w[c.index() as usize] as f64 * count(c))
        .sum::<f64>()
            / total;
        assert!((mean - 1.0).abs() < 1e-6, "{w:?}");
        // Weights go as share^-β: their ratio is the inverse ratio of the counts' roots.
        let (door, body) = (w[PartClass::HingeDoor.index() as usize], w[0]);
        let want = (count(PartClass::Other) / count(PartClass::HingeDoor)).sqrt();
        assert!(
            ((door / body) as f64 - want).abs() < 1e-4,
            "{door} / {body}, want {want}"
        );
        assert!(door > w[PartClass::LineFixedHandle.index() as usize]);
        assert_eq!(
            w[PartClass::SliderDrawer.index() as usize],
            0.0,
            "no drawer points"
        );
        // β = 0 weighs every class with points alike.
        let flat = class_balance(&refs, 0.0);
        assert!(flat[..5].iter().all(|&v| v == 1.0 || v == 0.0), "{flat:?}");
        assert_eq!(flat[PartClass::HingeDoor.index() as usize], 1.0);
    }

    #[test]
    fn the_weighted_segmentation_loss_is_the_weighted_mean_of_the_points_losses() {
        let dev = Device::Cpu;
        let logits = Tensor::from_vec(
            vec![
                2.0f32, 0.5, -1.0, 0.1, 0.0, 1.5, -0.3, 0.8, 0.2, 1.0, 1.0, 1.0,
            ],
            (4, 3),
            &dev,
        )
        .expect("logits");
        let labels = [0u32, 2, 1, 2];
        let plain = candle_nn::loss::cross_entropy(
            &logits,
            &Tensor::from_slice(&labels, 4, &dev).expect("labels"),
        )
        .and_then(|t| t.to_scalar::<f32>())
        .expect("ce");
        let weighted = |w: [f32; PartClass::COUNT]| {
            let padded = logits
                .pad_with_zeros(1, 0, PartClass::COUNT - 3)
                .expect("pad");
            loss::weighted_cross_entropy(&padded, &labels, &w)
                .and_then(|t| Ok(t.to_scalar::<f32>()?))
                .expect("weighted")
        };
        // Padding with zero logits changes the softmax, so compare like with like: every
        // point's loss from the padded logits by hand.
        let padded = logits
            .pad_with_zeros(1, 0, PartClass::COUNT - 3)
            .expect("pad");
        let nll: Vec<f32> = (0..4)
            .map(|i| {
                let row: Vec<f32> = padded.get(i).and_then(|r| r.to_vec1()).expect("row");
                let lse = row.iter().map(|v| v.exp()).sum::<f32>().ln();
                lse - row[labels[i] as usize]
            })
            .collect();
        let mut w = [1.0f32; PartClass::COUNT];
        let mean = nll.iter().sum::<f32>() / 4.0;
        assert!(
            (weighted(w) - mean).abs() < 1e-5,
            "{} vs {mean}",
            weighted(w)
        );
        // A uniform scale of the weights changes nothing; a class at 0 drops its points.
        assert!((weighted([3.0; PartClass::COUNT]) - mean).abs() < 1e-5);
        w[2] = 0.0;
        assert!((weighted(w) - (nll[0] + nll[2]) / 2.0).abs() < 1e-5);
        w[0] = 3.0;
        let want = (3.0 * nll[0] + nll[2]) / 4.0;
        assert!(
            (weighted(w) - want).abs() < 1e-5,
            "{} vs {want}",
            weighted(w)
        );
        assert_eq!(weighted([0.0; PartClass::COUNT]), 0.0);
        // Unpadded, equal weights give candle's own cross-entropy.
        let three = loss::weighted_cross_entropy(&logits, &labels, &[1.0; PartClass::COUNT])
            .and_then(|t| Ok(t.to_scalar::<f32>()?))
            .expect("three classes");
        assert!((three - plain).abs() < 1e-6, "{three} vs {plain}");
    }

    #[test]
    fn a_balanced_run_records_the_weights_it_derived_and_refuses_a_bad_exponent() {
        let scenes = vec![toy_scene(0), toy_scene(1), toy_scene(2), toy_scene(3)];
        let dir = std::env::temp_dir().join(format!("parta-balance-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let out = dir.join("w.safetensors");
        for bad in [-0.5, f32::NAN] {
            let config = TrainConfig {
                seg_class_balance: bad,
                ..TrainConfig::tiny()
            };
            let err = train(&scenes, &config, &out, false, &mut |_| {}).expect_err("bad β");
            assert!(err.to_string().contains("seg_class_balance"), "{err}");
        }
        for bad in [-1.0, f32::INFINITY] {
            let mut seg_class = [1.0; PartClass::COUNT];
            seg_class[PartClass::HingeDoor.index() as usize] = bad;
            let config = TrainConfig {
                weights: LossWeights {
                    seg_class: Some(seg_class),
                    ..LossWeights::default()
                },
                ..TrainConfig::tiny()
            };
            let err = train(&scenes, &config, &out, false, &mut |_| {}).expect_err("bad weight");
            assert!(err.to_string().contains("weights.seg_class"), "{err}");
        }
        assert!(!out.exists(), "nothing written for a refused run");
        let config = TrainConfig {
            seg_class_balance: 0.5,
            ..TrainConfig::tiny()
        };
        train(&scenes, &config, &out, false, &mut |_| {}).expect("train");
        let state: Checkpoint = serde_json::from_str(
            &std::fs::read_to_string(checkpoint_state_path(&out)).expect("state"),
        )
        .expect("json");
        let (train_set, _) = split(&scenes, config.validation_every);
        assert_eq!(
            state.config.weights.seg_class,
            Some(class_balance(&train_set, 0.5))
        );
        // The same request resumes (it derives the same weights).
        train(&scenes, &config, &out, true, &mut |_| {}).expect("resume");
        // Weights given by hand are kept; without β nothing is derived.
        let mut given = [1.0; PartClass::COUNT];
        given[PartClass::LineFixedHandle.index() as usize] = 4.0;
        for (beta, seg_class, want) in [
            (0.5, Some(given), Some(given)),
            (0.0, None, None),
            (0.0, Some(given), Some(given)),
        ] {
            let config = TrainConfig {
                seg_class_balance: beta,
                weights: LossWeights {
                    seg_class,
                    ..LossWeights::default()
                },
                ..TrainConfig::tiny()
            };
            train(&scenes, &config, &out, false, &mut |_| {}).expect("train");
            let state: Checkpoint = serde_json::from_str(
                &std::fs::read_to_string(checkpoint_state_path(&out)).expect("state"),
            )
            .expect("json");
            assert_eq!(
                state.config.weights.seg_class, want,
                "β {beta}, {seg_class:?}"
            );
        }
        let _ = std::fs::remove_dir_all(&dir);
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
    fn the_point_level_head_learns_the_trial_labels_in_world_axes() {
        // The door turned a quarter about the vertical: its canonical pull direction +x is
        // +y in the world, and that is what the head must learn to propose.
        let mut scene = toy_scene(1);
        scene.instances[0].rotation = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]];
        let mut config = TrainConfig {
            learning_rate: 1e-2,
            augment_yaw_rad: 0.0,
            augment_translation_m: 0.0,
            ..TrainConfig::m_where2act()
        };
        config.model = ModelConfig {
            point_level_hidden: 16,
            ..ModelConfig::tiny()
        };
        let model = Model::new(config.model.clone(), &Device::Cpu, 0).expect("model");
        let before: Vec<(String, Vec<f32>)> = model
            .sorted_vars()
            .into_iter()
            .map(|(name, v)| {
                (
                    name,
                    v.flatten_all().and_then(|t| t.to_vec1()).expect("values"),
                )
            })
            .collect();
        let mut opt = optimizer(&model, &config).expect("opt");
        let mut rng = SplitMix64::new(0);
        let mut history = Vec::new();
        for _ in 0..150 {
            let (loss, parts) = scene_loss(&model, &scene, &config, &mut rng).expect("loss");
            history.push(parts);
            opt.backward_step(&loss).expect("step");
        }
        let (a, b) = (history[0], history[history.len() - 1]);
        eprintln!("point-level losses {a:?} -> {b:?}");
        assert!(b.point_level < a.point_level, "{a:?} -> {b:?}");
        assert!(b.point_level_direction < 0.2, "{a:?} -> {b:?}");
        // The part-aware terms are off, so their heads were neither run nor changed.
        assert_eq!([b.point, b.direction, b.part, b.residual], [0.0; 4]);
        for (name, v) in model.sorted_vars() {
            let old = &before.iter().find(|(n, _)| *n == name).expect("var").1;
            let new: Vec<f32> = v.flatten_all().and_then(|t| t.to_vec1()).expect("values");
            let head = ["aff", "part", "res"].iter().any(|h| name.starts_with(h));
            let trained = name.starts_with("point_level") || name.starts_with("edge");
            if head {
                assert_eq!(&new, old, "{name} changed");
            } else if trained && name.ends_with("weight") {
                assert_ne!(&new, old, "{name} did not change");
            }
        }
        let (centred, _) = centre(&scene.positions);
        let idx = knn(&centred, config.model.k).expect("knn");
        let input = input_tensor(&centred, &scene.normals, &Device::Cpu).expect("input");
        let out = model.forward(&input, &idx).expect("forward");
        let level = model.point_level(&out.features).expect("level");
        let dirs: Vec<Vec<Vec<f32>>> = level.direction.to_vec3().expect("dirs");
        let scores: Vec<Vec<f32>> = level.score.to_vec2().expect("scores");
        for s in &scene.samples {
            let p = &scores[s.point as usize];
            for prim in 0..2 {
                assert!(
                    (p[prim] - s.score[prim]).abs() < 0.15,
                    "sample {}: {p:?} for {:?}",
                    s.point,
                    s.score
                );
            }
            let world = if s.instance == 0 {
                [[0.0, 1.0, 0.0], [0.0, -1.0, 0.0]]
            } else {
                [[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]]
            };
            for prim in 0..2 {
                let d = &dirs[s.point as usize][prim];
                let cos: f32 = (0..3).map(|i| d[i] * world[prim][i]).sum();
                assert!(cos > 0.8, "sample {} primitive {prim}: {d:?}", s.point);
            }
        }
        // Point-level terms on a network without the head: refused before any step.
        let err = train(
            &[scene],
            &TrainConfig {
                model: ModelConfig::tiny(),
                ..config
            },
            &std::env::temp_dir().join("parta-no-head.safetensors"),
            false,
            &mut |_| {},
        )
        .expect_err("no head");
        assert!(err.to_string().contains("point_level_hidden"), "{err}");
    }

    /// Trains `steps` steps of the residual term alone; returns whether the backbone's
    /// weights changed and the residual loss before and after.
    fn train_residual_alone(residual_from_features: bool, steps: usize) -> (bool, f32, f32) {
        let scene = toy_scene(3);
        let mut config = TrainConfig {
            learning_rate: 5e-3,
            weights: LossWeights {
                residual: 1.0,
                ..LossWeights::none()
            },
            ..TrainConfig::tiny()
        };
        config.model.residual_from_features = residual_from_features;
        let model = Model::new(config.model.clone(), &Device::Cpu, 2).expect("model");
        let backbone = |m: &Model| -> Vec<f32> {
            m.sorted_vars()
                .into_iter()
                .filter(|(name, _)| name.starts_with("edge"))
                .flat_map(|(_, v)| v.flatten_all().and_then(|t| t.to_vec1()).expect("values"))
                .collect()
        };
        let before = backbone(&model);
        let mut opt = optimizer(&model, &config).expect("opt");
        let mut rng = SplitMix64::new(1);
        let mut history = Vec::new();
        for _ in 0..steps {
            let (loss, parts) = scene_loss(&model, &scene, &config, &mut rng).expect("loss");
            history.push(parts.residual);
            opt.backward_step(&loss).expect("step");
        }
        (
            backbone(&model) != before,
            history[0],
            history[history.len() - 1],
        )
    }

    #[test]
    fn a_residual_from_features_trains_the_backbone_and_one_from_points_does_not() {
        let (moved, first, last) = train_residual_alone(true, 30);
        assert!(moved, "the residual's gradient reaches the backbone");
        assert!(last < first, "residual loss {first} -> {last}");
        let (moved, first, last) = train_residual_alone(false, 30);
        assert!(!moved, "the points-fed residual leaves the backbone alone");
        assert!(last < first, "residual loss {first} -> {last}");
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
    fn an_init_with_other_head_options_gives_everything_but_those_heads() {
        let scenes: Vec<TrainScene> = (0..4).map(toy_scene).collect();
        let dir =
            std::env::temp_dir().join(format!("parta-train-init-heads-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        // A scene-only pre-training run: residual from points, a point-level head.
        let start = Model::new(
            ModelConfig {
                point_level_hidden: 4,
                ..ModelConfig::tiny()
            },
            &Device::Cpu,
            99,
        )
        .expect("model");
        let start_path = dir.join("start.safetensors");
        start.save(&start_path).expect("save");
        let model = ModelConfig {
            residual_from_features: true,
            ..ModelConfig::tiny()
        };
        let config = TrainConfig {
            model: model.clone(),
            learning_rate: 0.0,
            weight_decay: 0.0,
            max_steps: 1,
            init: Some(start_path),
            ..TrainConfig::tiny()
        };
        let out = dir.join("out.safetensors");
        let mut fresh = None;
        train(&scenes, &config, &out, false, &mut |p| {
            if let Progress::Start {
                fresh_from_init, ..
            } = p
            {
                fresh = Some(fresh_from_init.clone());
            }
        })
        .expect("train");
        assert_eq!(fresh, Some(vec!["res1.weight".to_string()]));
        let trained = Model::load(&out, &Device::Cpu).expect("load");
        let seeded = Model::new(model, &Device::Cpu, config.seed).expect("model");
        let by_name = |m: &Model| -> std::collections::BTreeMap<String, Vec<f32>> {
            m.sorted_vars()
                .into_iter()
                .map(|(n, v)| {
                    (
                        n,
                        v.flatten_all().and_then(|t| t.to_vec1()).expect("values"),
                    )
                })
                .collect()
        };
        let (trained, seeded, start) = (by_name(&trained), by_name(&seeded), by_name(&start));
        for (name, values) in &trained {
            let want = if name == "res1.weight" {
                &seeded[name]
            } else {
                &start[name]
            };
            assert_eq!(values, want, "{name}");
        }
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
