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
    /// Point counts by true class (row) and predicted class (column), in wire order: what a
    /// class is mistaken for.
    #[serde(default)]
    pub confusion: [[u64; PartClass::COUNT]; PartClass::COUNT],
    /// True instances of each class, and how many of them a predicted part matched.
    #[serde(default)]
    pub class_instances: [[u64; 2]; PartClass::COUNT],
}

impl Metrics {
    /// IoU of one class's points; `None` where the ground truth has no such point (the mean
    /// IoU's rule).
    pub fn class_iou(&self, class: PartClass) -> Option<f64> {
        let c = class.index() as usize;
        let truth: u64 = self.confusion[c].iter().sum();
        if truth == 0 {
            return None;
        }
        let predicted: u64 = self.confusion.iter().map(|row| row[c]).sum();
        let hit = self.confusion[c][c];
        Some(hit as f64 / (truth + predicted - hit) as f64)
    }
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
    evaluate_segmented(model, scenes, |perception, _, cloud| {
        perception.segment(cloud)
    })
}

/// [`evaluate`] with the segmentation of each scene from `segment`.
fn evaluate_segmented(
    model: &Model,
    scenes: &[&TrainScene],
    mut segment: impl FnMut(
        &Perception<&Model>,
        &TrainScene,
        CloudView,
    ) -> Result<Segmentation, ModelError>,
) -> Result<Metrics, ModelError> {
    let perception = Perception::from_model_ref(model, PerceptionConfig::default());
    let mut confusion = [[0u64; PartClass::COUNT]; PartClass::COUNT];
    let mut class_instances = [[0u64; 2]; PartClass::COUNT];
    let (mut npcs_sum, mut npcs_n) = (0f64, 0usize);
    let (mut rot_sum, mut trans_sum, mut pose_n) = (0f64, 0f64, 0usize);
    let mut pairs: Vec<(f64, f64)> = Vec::new();
    let (mut rank_ok, mut rank_n, mut rank_pairs) = (0usize, 0usize, 0usize);
    for scene in scenes {
        let cloud = CloudView {
            positions: &scene.positions,
            normals: &scene.normals,
            camera: scene.camera,
        };
        let seg: Segmentation = segment(&perception, scene, cloud)?;
        let aff = perception.affordance(cloud, &seg)?;
        for (gt, pred) in scene.class.iter().zip(&seg.point_class) {
            confusion[gt.index() as usize][pred.index() as usize] += 1;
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
            class_instances[inst.class.index() as usize][0] += 1;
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
                    class_instances[inst.class.index() as usize][1] += 1;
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
    let per_class = Metrics {
        confusion,
        class_instances,
        ..Metrics::default()
    };
    let ious: Vec<f64> = PartClass::ALL
        .iter()
        .filter_map(|&c| per_class.class_iou(c))
        .collect();
    let [instances, found] = class_instances
        .iter()
        .fold([0, 0], |[n, f], [cn, cf]| [n + cn, f + cf]);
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
        instance_accuracy: mean(found as f64, instances as usize),
        npcs_error: mean(npcs_sum, npcs_n),
        rotation_error_deg: mean(rot_sum, pose_n),
        translation_error_m: mean(trans_sum, pose_n),
        affordance_l2: l2,
        affordance_correlation: corr,
        part_ranking_accuracy: mean(rank_ok as f64, rank_n),
        part_ranking_pairs: [rank_pairs, rank_n],
        scenes: scenes.len(),
        ..per_class
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::infer::PartEstimate;
    use crate::pose::Similarity;
    use crate::train::tests::toy_scene;

    #[test]
    fn a_class_iou_counts_its_points_mistaken_both_ways_and_absent_classes_have_none() {
        let mut m = Metrics::default();
        let (door, drawer, other) = (
            PartClass::HingeDoor.index() as usize,
            PartClass::SliderDrawer.index() as usize,
            PartClass::Other.index() as usize,
        );
        m.confusion[door][door] = 6;
        m.confusion[door][drawer] = 2;
        m.confusion[drawer][drawer] = 3;
        m.confusion[other][door] = 1;
        // Door: 6 right of 8 true and 7 predicted.
        assert_eq!(m.class_iou(PartClass::HingeDoor), Some(6.0 / 9.0));
        // Drawer: 3 right of 3 true and 5 predicted.
        assert_eq!(m.class_iou(PartClass::SliderDrawer), Some(3.0 / 5.0));
        assert_eq!(m.class_iou(PartClass::Other), Some(0.0));
        assert_eq!(m.class_iou(PartClass::HingeLid), None);
    }

    #[test]
    fn per_class_counts_add_up_to_the_summary_metrics() {
        let config = crate::train::TrainConfig::tiny();
        let model = Model::new(config.model.clone(), &candle_core::Device::Cpu, 3).expect("model");
        let scenes: Vec<TrainScene> = (0..3).map(toy_scene).collect();
        let refs: Vec<&TrainScene> = scenes.iter().collect();
        let m = evaluate(&model, &refs).expect("evaluate");
        let points: usize = scenes.iter().map(|s| s.positions.len()).sum();
        assert_eq!(m.confusion.iter().flatten().sum::<u64>(), points as u64);
        for class in PartClass::ALL {
            let truth = scenes
                .iter()
                .flat_map(|s| &s.class)
                .filter(|&&c| c == class)
                .count();
            let c = class.index() as usize;
            assert_eq!(
                m.confusion[c].iter().sum::<u64>(),
                truth as u64,
                "{class:?}"
            );
            assert_eq!(m.class_iou(class).is_some(), truth > 0, "{class:?}");
        }
        // Each toy scene has one door and one handle instance.
        let [doors, handles] = [PartClass::HingeDoor, PartClass::LineFixedHandle]
            .map(|c| m.class_instances[c.index() as usize]);
        assert_eq!((doors[0], handles[0]), (3, 3));
        let total: u64 = m.class_instances.iter().map(|c| c[0]).sum();
        let found: u64 = m.class_instances.iter().map(|c| c[1]).sum();
        assert_eq!(total, 6);
        assert!(found <= total);
        assert_eq!(m.instance_accuracy, found as f64 / total as f64);
        let ious: Vec<f64> = PartClass::ALL
            .iter()
            .filter_map(|&c| m.class_iou(c))
            .collect();
        assert_eq!(ious.len(), 3);
        let mean = ious.iter().sum::<f64>() / 3.0;
        assert!((m.segmentation_miou - mean).abs() < 1e-12);
    }

    /// The segmentation a perfect segmenter gives: the true classes, one part per true
    /// instance on its true points and pose.
    fn true_segmentation(scene: &TrainScene) -> Segmentation {
        let parts = scene
            .instances
            .iter()
            .enumerate()
            .map(|(t, inst)| PartEstimate {
                class: inst.class,
                confidence: 1.0,
                points: (0..scene.instance.len() as u32)
                    .filter(|&i| scene.instance[i as usize] == t as i16)
                    .collect(),
                world_from_part: Similarity {
                    scale: inst.scale as f64,
                    rotation: inst.rotation.map(|row| row.map(f64::from)),
                    translation: inst.translation.map(f64::from),
                },
                inlier_ratio: 1.0,
            })
            .collect();
        Segmentation {
            point_class: scene.class.clone(),
            point_instance: scene.instance.clone(),
            npcs: scene.npcs.clone(),
            parts,
            oracle: true,
        }
    }

    #[test]
    fn a_true_segmentation_scores_every_class_and_instance_whole() {
        let model = Model::new(
            crate::train::TrainConfig::tiny().model,
            &candle_core::Device::Cpu,
            3,
        )
        .expect("model");
        let scenes: Vec<TrainScene> = (0..3).map(toy_scene).collect();
        let refs: Vec<&TrainScene> = scenes.iter().collect();
        let m = evaluate_segmented(&model, &refs, |_, scene, _| Ok(true_segmentation(scene)))
            .expect("evaluate");
        for class in [
            PartClass::Other,
            PartClass::HingeDoor,
            PartClass::LineFixedHandle,
        ] {
            assert_eq!(m.class_iou(class), Some(1.0), "{class:?}");
        }
        assert_eq!(m.class_iou(PartClass::SliderDrawer), None);
        assert_eq!(m.segmentation_miou, 1.0);
        assert_eq!(
            m.class_instances[PartClass::HingeDoor.index() as usize],
            [3, 3]
        );
        assert_eq!(
            m.class_instances[PartClass::LineFixedHandle.index() as usize],
            [3, 3]
        );
        assert_eq!(m.instance_accuracy, 1.0);
        assert!(m.npcs_error < 1e-6 && m.rotation_error_deg < 1e-3, "{m:?}");
        assert!(m.translation_error_m < 1e-6, "{m:?}");
    }
}
