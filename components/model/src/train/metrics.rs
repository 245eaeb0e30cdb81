//! Validation metrics: segmentation, instances, poses, affordance.

use super::*;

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

pub(super) fn rot_angle_deg(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> f64 {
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
