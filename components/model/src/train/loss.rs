//! The losses of paper §3.1 and their weights (see the module docs of [`super`]).

use super::*;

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
    /// The point-level head's score (the M-Where2Act baseline; 0 in the method's presets).
    pub point_level: f32,
    /// The point-level head's direction (world frame).
    pub point_level_direction: f32,
    /// Per-class weights of the segmentation term's points (wire order), the loss their
    /// weighted mean; `None` weighs every point alike. [`TrainConfig::seg_class_balance`]
    /// derives them from the training scenes.
    pub seg_class: Option<[f32; PartClass::COUNT]>,
}

impl LossWeights {
    /// Every term off: the start of a selection of terms.
    pub fn none() -> Self {
        Self {
            seg: 0.0,
            offset: 0.0,
            npcs: 0.0,
            point: 0.0,
            direction: 0.0,
            part: 0.0,
            residual: 0.0,
            point_level: 0.0,
            point_level_direction: 0.0,
            seg_class: None,
        }
    }

    /// Whether a term of the part-aware affordance heads (point, direction, part, residual)
    /// is on: without one, their forward passes are not run.
    fn part_aware(&self) -> bool {
        [self.point, self.direction, self.part, self.residual]
            .iter()
            .any(|&w| w != 0.0)
    }

    /// Whether a term of the point-level head is on.
    pub fn point_level_on(&self) -> bool {
        self.point_level != 0.0 || self.point_level_direction != 0.0
    }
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
            point_level: 0.0,
            point_level_direction: 0.0,
            seg_class: None,
        }
    }
}

/// Cross-entropy of `logits` (n × classes) at `labels`, each point weighted by its true
/// class's `class_weight`: Σ wᵢ·nllᵢ / Σ wᵢ (0 when every weight is 0).
pub(super) fn weighted_cross_entropy(
    logits: &Tensor,
    labels: &[u32],
    class_weight: &[f32; PartClass::COUNT],
) -> Result<Tensor, ModelError> {
    let dev = logits.device();
    let n = labels.len();
    let weights: Vec<f32> = labels.iter().map(|&c| class_weight[c as usize]).collect();
    let total: f32 = weights.iter().sum();
    if total <= 0.0 {
        return Ok(Tensor::zeros((), DType::F32, dev)?);
    }
    let log_p = candle_nn::ops::log_softmax(logits, D::Minus1)?;
    let picked = log_p
        .gather(&Tensor::from_slice(labels, (n, 1), dev)?, 1)?
        .squeeze(1)?;
    Ok(picked
        .mul(&Tensor::from_vec(weights, n, dev)?)?
        .sum_all()?
        .affine(-1.0 / total as f64, 0.0)?)
}

/// Per-head losses of one step (or their means over an epoch).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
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
    pub point_level: f32,
    pub point_level_direction: f32,
}

impl Losses {
    pub(super) fn add(&mut self, o: &Losses) {
        self.total += o.total;
        self.seg += o.seg;
        self.offset += o.offset;
        self.npcs += o.npcs;
        self.point += o.point;
        self.direction += o.direction;
        self.part += o.part;
        self.residual += o.residual;
        self.point_level += o.point_level;
        self.point_level_direction += o.point_level_direction;
    }

    pub(super) fn scaled(&self, f: f32) -> Losses {
        Losses {
            total: self.total * f,
            seg: self.seg * f,
            offset: self.offset * f,
            npcs: self.npcs * f,
            point: self.point * f,
            direction: self.direction * f,
            part: self.part * f,
            residual: self.residual * f,
            point_level: self.point_level * f,
            point_level_direction: self.point_level_direction * f,
        }
    }
}

/// kNN indices per training scene (by [`TrainScene::index`]), computed once: the augmentation
/// is a rigid motion and a uniform scale, which leave the neighbours as they are
/// (`../shared/notes/candle-cpu.md`; up to ties of equal distance, which rounding may break),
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
    // The backbone's axes are the scene's view frame: the labels are turned with it.
    let turned;
    let scene = if model.config().view_frame == ViewFrame::Camera {
        turned = in_view_frame(scene);
        &turned
    } else {
        scene
    };
    let dev = model.device().clone();
    let n = scene.positions.len();
    let w = &config.weights;
    let (centred, centroid) = centre(&scene.positions);
    let input = input_tensor(&centred, &scene.normals, &dev)?;
    let out = model.forward(&input, idx)?;
    let labels: Vec<u32> = scene.class.iter().map(|c| c.index() as u32).collect();
    let seg = match &w.seg_class {
        Some(class_weight) => weighted_cross_entropy(&out.class_logits, &labels, class_weight)?,
        None => {
            candle_nn::loss::cross_entropy(&out.class_logits, &Tensor::from_vec(labels, n, &dev)?)?
        }
    };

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
    for (inst, r) in rows.iter().enumerate().filter(|_| w.part_aware()) {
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
        let residual_input = if model.config().residual_from_features {
            &out.features
        } else {
            &input
        };
        let a_res = model.residual(residual_input, &a_pre)?;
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
    let (point_level, point_level_direction) = if w.point_level_on() {
        point_level_terms(model, &out.features, scene)?
    } else {
        (zero.clone(), zero.clone())
    };

    let total = seg
        .affine(w.seg as f64, 0.0)?
        .add(&offset.affine(w.offset as f64, 0.0)?)?
        .add(&npcs.affine(w.npcs as f64, 0.0)?)?
        .add(&point.affine(w.point as f64, 0.0)?)?
        .add(&direction.affine(w.direction as f64, 0.0)?)?
        .add(&part.affine(w.part as f64, 0.0)?)?
        .add(&residual.affine(w.residual as f64, 0.0)?)?
        .add(&point_level.affine(w.point_level as f64, 0.0)?)?
        .add(&point_level_direction.affine(w.point_level_direction as f64, 0.0)?)?;
    let losses = Losses {
        total: scalar(&total)?,
        seg: scalar(&seg)?,
        offset: scalar(&offset)?,
        npcs: scalar(&npcs)?,
        point: scalar(&point)?,
        direction: scalar(&direction)?,
        part: scalar(&part)?,
        residual: scalar(&residual)?,
        point_level: scalar(&point_level)?,
        point_level_direction: scalar(&point_level_direction)?,
    };
    Ok((total, losses))
}

/// The point-level head's terms (M-Where2Act) at a scene's samples: binary cross-entropy of
/// the score against the success ratio, and `1 − cos` between the proposed and the best
/// successful direction, both in the world frame (the part frame's label turned by the
/// instance's true rotation), where a direction succeeded. The head sees no part and no
/// canonical frame; only the labels' points come from the parts the trials were run on.
fn point_level_terms(
    model: &Model,
    features: &Tensor,
    scene: &TrainScene,
) -> Result<(Tensor, Tensor), ModelError> {
    let dev = model.device().clone();
    let zero = Tensor::zeros((), DType::F32, &dev)?;
    if scene.samples.is_empty() {
        return Ok((zero.clone(), zero));
    }
    let out = model.point_level(features)?;
    let s = scene.samples.len();
    let rows: Vec<u32> = scene.samples.iter().map(|x| x.point).collect();
    let rows = Tensor::from_slice(&rows, s, &dev)?;
    let y: Vec<f32> = scene.samples.iter().flat_map(|x| x.score).collect();
    let score = bce(
        &out.score.index_select(&rows, 0)?,
        &Tensor::from_vec(y, (s, 2), &dev)?,
    )?;
    let mut target = Vec::with_capacity(s * 6);
    let mut valid = Vec::with_capacity(s * 2);
    for sample in &scene.samples {
        let r = scene.instances[sample.instance as usize].rotation;
        for d in sample.best_dir_part {
            let ok = d.iter().map(|v| v * v).sum::<f32>() > 0.5;
            valid.push(f32::from(ok));
            target.extend((0..3).map(|i| (0..3).map(|j| r[i][j] * d[j]).sum::<f32>()));
        }
    }
    let count: f32 = valid.iter().sum();
    let direction = if count > 0.0 {
        let cos = out
            .direction
            .index_select(&rows, 0)?
            .mul(&Tensor::from_vec(target, (s, 2, 3), &dev)?)?
            .sum(D::Minus1)?;
        cos.affine(-1.0, 1.0)?
            .mul(&Tensor::from_vec(valid, (s, 2), &dev)?)?
            .sum_all()?
            .affine(1.0 / count as f64, 0.0)?
    } else {
        zero
    };
    Ok((score, direction))
}
