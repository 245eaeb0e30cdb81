//! The inference API of the segmenter and affordance processes and of evaluation: a cloud in;
//! parts (class, points, NPCS, pose), per-point affordance and directions, part scores out.
//!
//! [`Perception`] wraps one [`Model`] (one weights file holds every head). The two stages are
//! separate calls because they run in separate processes:
//! 1. [`Perception::segment`] (or [`Perception::segment_with_labels`], the oracle): backbone →
//!    class, instance offsets, NPCS; clustering into instances; a RANSAC + Umeyama similarity
//!    fit per instance (NPCS → world).
//! 2. [`Perception::affordance`]: each part's points mapped into its canonical frame by the
//!    inverse of its fitted pose, the point head (`A_pre`, directions in the part frame), the
//!    residual head over the whole cloud (`A = A_pre + A_res`), the part-score head.
//!
//! Inputs are world-frame positions (m) and unit normals; the API centres the cloud itself
//! and, for weights trained so ([`crate::net::ModelConfig::view_frame`]), turns it into its
//! camera's view frame ([`view_yaw`]) before the backbone; what the backbone returns in its axes
//! (offsets, the baseline's directions) is read in those axes or turned back.

use std::path::Path;
use std::time::{Duration, Instant};

use std::borrow::{Borrow, Cow};
use std::collections::HashMap;
use std::sync::Mutex;

use candle_core::{Device, Tensor};
use parta_schemas::{PartClass, Primitive};

use crate::knn::knn_into;
use crate::net::{Model, ModelError, Outputs, ViewFrame};
use crate::pose::{RansacConfig, Similarity, fit_ransac};

/// A cloud as the API reads it: positions (m, world frame) and unit normals, same length, and
/// where the camera that saw it stood.
#[derive(Debug, Clone, Copy)]
pub struct CloudView<'a> {
    /// Positions, metres, world frame.
    pub positions: &'a [[f32; 3]],
    /// Unit normals, world frame.
    pub normals: &'a [[f32; 3]],
    /// The camera's optical centre, metres, world frame (the translation of the cloud's
    /// `world_from_camera`): weights with [`ViewFrame::Camera`] turn the cloud by it.
    pub camera: [f32; 3],
}

/// Knobs of the non-learned steps (clustering, pose fitting). Not part of the weights file.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PerceptionConfig {
    /// Two points of one class whose offset-shifted positions are closer than this (m) are in
    /// one instance. Default 0.03.
    pub cluster_radius_m: f32,
    /// Instances with fewer points are dropped (their points get no instance). Default 12.
    pub min_part_points: usize,
    /// At most this many parts are reported, largest first. Default
    /// [`parta_schemas::MAX_PARTS`].
    pub max_parts: usize,
    /// RANSAC settings of the pose fit.
    pub ransac: RansacConfig,
    /// Where a part's score comes from. Default [`PartScoreSource::Head`].
    pub part_score: PartScoreSource,
    /// τ of [`PartScoreSource::Points`]: the truncated mean counts the point scores above it.
    /// Default 0.1, the τ of the collected part-score labels (`parta collect --tau`).
    pub part_score_tau: f32,
}

/// Where the part score of the affordance stage comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PartScoreSource {
    /// The part-score head: the paper's part-level affordance, regressed on the truncated
    /// mean of each part's collected point scores.
    Head,
    /// The same truncated mean (point scores above `part_score_tau`) taken over the part's
    /// predicted final point scores `A`: the label's definition applied to the point map the
    /// network predicts, for weights whose part-score head ranks parts worse than their points
    /// do (docs/results.md).
    Points,
}

impl Default for PerceptionConfig {
    fn default() -> Self {
        Self {
            cluster_radius_m: 0.03,
            min_part_points: 12,
            max_parts: parta_schemas::MAX_PARTS,
            ransac: RansacConfig::default(),
            part_score: PartScoreSource::Head,
            part_score_tau: 0.1,
        }
    }
}

/// The truncated mean of the point scores of `rows` for primitive `prim` above `tau` (0 when
/// none is above): what the collection computes for a part's label (`parta_collect::labels`).
fn truncated_mean(points: &[PointScore], rows: &[u32], prim: usize, tau: f32) -> f32 {
    let (sum, count) = rows
        .iter()
        .map(|&r| points[r as usize].score[prim])
        .filter(|&s| s > tau)
        .fold((0.0f32, 0usize), |(sum, n), s| (sum + s, n + 1));
    if count == 0 { 0.0 } else { sum / count as f32 }
}

/// One segmented part instance.
#[derive(Debug, Clone, PartialEq)]
pub struct PartEstimate {
    /// The class (majority of its points' predicted classes; never [`PartClass::Other`]).
    pub class: PartClass,
    /// Mean class probability of the part's points for `class`, in [0, 1].
    pub confidence: f32,
    /// Cloud rows of the part's points, ascending.
    pub points: Vec<u32>,
    /// Pose of the part's canonical (NPCS) frame: `world = scale · R · npcs + t`.
    pub world_from_part: Similarity,
    /// Fraction of the part's points that are RANSAC inliers of the pose fit.
    pub inlier_ratio: f32,
}

/// Result of [`Perception::segment`].
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Segmentation {
    /// Per point: predicted class.
    pub point_class: Vec<PartClass>,
    /// Per point: instance index into `parts`, or -1.
    pub point_instance: Vec<i16>,
    /// Per point: predicted NPCS coordinates (in [-0.5, 0.5]).
    pub npcs: Vec<[f32; 3]>,
    /// The instances, largest first.
    pub parts: Vec<PartEstimate>,
    /// Whether instances came from sim labels ([`Perception::segment_with_labels`]).
    pub oracle: bool,
}

/// Where the time of one [`Perception::segment_profiled`] call went.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SegmentProfile {
    /// Centring and the kNN graph.
    pub knn: Duration,
    /// The network (backbone and heads) and reading its outputs back.
    pub network: Duration,
    /// Instance clustering.
    pub clustering: Duration,
    /// RANSAC + Umeyama pose fits and the instance map.
    pub poses: Duration,
}

/// Per-point result of [`Perception::affordance`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PointScore {
    /// Final score `A = A_pre + A_res` per [`Primitive`] (column = wire value), clamped to [0, 1].
    pub score: [f32; 2],
    /// Part-stage score `A_pre` per primitive (0 for points outside every part).
    pub score_pre: [f32; 2],
    /// Interaction direction per primitive, unit, world frame (zero outside every part).
    pub direction: [[f32; 3]; 2],
}

impl PointScore {
    /// The primitive with the higher final score (pull on ties).
    pub fn best_primitive(&self) -> Primitive {
        if self.score[1] > self.score[0] {
            Primitive::Push
        } else {
            Primitive::Pull
        }
    }
}

/// Per-part result of [`Perception::affordance`], same order as [`Segmentation::parts`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PartRanking {
    /// Part score per primitive, in [0, 1].
    pub score: [f32; 2],
    /// Cloud row of the part's best point per primitive (by final score).
    pub best_point: [u32; 2],
}

impl PartRanking {
    /// The primitive with the higher part score (pull on ties).
    pub fn best_primitive(&self) -> Primitive {
        if self.score[1] > self.score[0] {
            Primitive::Push
        } else {
            Primitive::Pull
        }
    }
}

/// Result of [`Perception::affordance`].
#[derive(Debug, Clone, PartialEq, Default)]
pub struct AffordanceMap {
    /// One per cloud point.
    pub points: Vec<PointScore>,
    /// One per part of the segmentation.
    pub parts: Vec<PartRanking>,
}

/// The frame the part-level heads are fed in ([`Perception::affordance_in`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PartFrame {
    /// The part's canonical frame from its fitted pose (the method).
    Canonical,
    /// World axes, centred and scaled like the canonical frame (the ablation).
    World,
}

/// Loaded weights plus the non-learned settings: the object the processes hold. `M` is the
/// model itself or a borrow of it (validation during training borrows the model it trains).
#[derive(Debug)]
pub struct Perception<M: Borrow<Model> = Model> {
    model: M,
    config: PerceptionConfig,
    knn_buffer: Mutex<Vec<u32>>,
}

impl<'a> Perception<&'a Model> {
    /// Borrows a model (validation during training).
    pub fn from_model_ref(model: &'a Model, config: PerceptionConfig) -> Self {
        Self {
            model,
            config,
            knn_buffer: Mutex::default(),
        }
    }
}

impl Perception {
    /// Loads weights written by `parta train` (safetensors + JSON sidecar) for the CPU.
    pub fn load(weights: &Path, config: PerceptionConfig) -> Result<Self, ModelError> {
        let model = Model::load(weights, &Device::Cpu)?;
        Ok(Self::from_model(model, config))
    }

    /// Wraps an in-memory model (training, tests).
    pub fn from_model(model: Model, config: PerceptionConfig) -> Self {
        Self {
            model,
            config,
            knn_buffer: Mutex::default(),
        }
    }
}

impl<M: Borrow<Model>> Perception<M> {
    /// The model.
    pub fn model(&self) -> &Model {
        self.model.borrow()
    }

    /// The non-learned settings.
    pub fn config(&self) -> &PerceptionConfig {
        &self.config
    }
}

impl<M: Borrow<Model>> Perception<M> {
    /// Stage 1: class, instances, NPCS and a pose per instance.
    ///
    /// Errors: lengths differ, the cloud has too few points for the kNN graph, or a value is
    /// not finite ([`ModelError::InvalidInput`] naming the point).
    pub fn segment(&self, cloud: CloudView<'_>) -> Result<Segmentation, ModelError> {
        Ok(self.segment_profiled(cloud)?.0)
    }

    /// [`Self::segment`] with the time of each of its steps (for benchmarks and stop lines).
    pub fn segment_profiled(
        &self,
        cloud: CloudView<'_>,
    ) -> Result<(Segmentation, SegmentProfile), ModelError> {
        let mut profile = SegmentProfile::default();
        let net = self.run_backbone(cloud, &mut profile)?;
        let t = Instant::now();
        let mut clusters = cluster_instances(
            &net.centred,
            &net.offsets,
            &net.point_class,
            self.config.cluster_radius_m,
        );
        clusters.retain(|c| c.len() >= self.config.min_part_points);
        let parts = clusters
            .into_iter()
            .map(|points| {
                let class = net.point_class[points[0] as usize];
                (class, points)
            })
            .collect();
        profile.clustering = t.elapsed();
        let t = Instant::now();
        let segmentation = self.finish(cloud, net, parts, false)?;
        profile.poses = t.elapsed();
        Ok((segmentation, profile))
    }

    /// The oracle: instances from sim part ids (`labels[i]`, 0 = none, 65535 = gripper), the
    /// class of each instance by majority of the predicted classes of its points (parts whose
    /// majority is [`PartClass::Other`] are dropped), NPCS and poses as in [`Self::segment`].
    pub fn segment_with_labels(
        &self,
        cloud: CloudView<'_>,
        labels: &[u16],
    ) -> Result<Segmentation, ModelError> {
        if labels.len() != cloud.positions.len() {
            return Err(ModelError::InvalidInput(format!(
                "{} labels for {} points",
                labels.len(),
                cloud.positions.len()
            )));
        }
        let net = self.run_backbone(cloud, &mut SegmentProfile::default())?;
        let mut by_label: HashMap<u16, Vec<u32>> = HashMap::new();
        for (i, &label) in labels.iter().enumerate() {
            if label != 0 && label != u16::MAX {
                by_label.entry(label).or_default().push(i as u32);
            }
        }
        let mut groups: Vec<(u16, Vec<u32>)> = by_label.into_iter().collect();
        groups.sort_by_key(|(label, _)| *label);
        let mut parts = Vec::new();
        for (_, points) in groups {
            if points.len() < self.config.min_part_points {
                continue;
            }
            let mut votes = [0usize; PartClass::COUNT];
            for &i in &points {
                votes[net.point_class[i as usize].index() as usize] += 1;
            }
            let winner = (0..PartClass::COUNT)
                .max_by_key(|&c| (votes[c], std::cmp::Reverse(c)))
                .unwrap_or(0);
            let class = PartClass::ALL[winner];
            if class != PartClass::Other {
                parts.push((class, points));
            }
        }
        self.finish(cloud, net, parts, true)
    }

    /// Stage 2: per-point affordance and directions, part scores, for a segmentation of the
    /// same cloud (from [`Self::segment`] or rebuilt from a `perception/parts` message: only
    /// `point_instance` and each part's `class` and `world_from_part` are read).
    pub fn affordance(
        &self,
        cloud: CloudView<'_>,
        segmentation: &Segmentation,
    ) -> Result<AffordanceMap, ModelError> {
        self.affordance_in(cloud, segmentation, PartFrame::Canonical)
    }

    /// [`Self::affordance`] with a choice of the frame the part heads see: the method's
    /// canonical frame, or (for the invariance evaluation) world coordinates with only the
    /// part's translation and scale removed.
    pub fn affordance_in(
        &self,
        cloud: CloudView<'_>,
        segmentation: &Segmentation,
        frame: PartFrame,
    ) -> Result<AffordanceMap, ModelError> {
        let n = check_cloud(cloud, 1)?;
        let members = part_members(segmentation, n)?;
        if self.model().has_point_level_head() {
            return self.point_level_affordance(cloud, &members);
        }
        let parts = &segmentation.parts;
        let dev = self.model().device().clone();
        let mut points = vec![PointScore::default(); n];
        let mut rankings = vec![PartRanking::default(); parts.len()];
        for (p, (part, rows)) in parts.iter().zip(&members).enumerate() {
            if rows.is_empty() {
                continue;
            }
            let pose = match frame {
                PartFrame::Canonical => part.world_from_part,
                PartFrame::World => Similarity {
                    rotation: Similarity::IDENTITY.rotation,
                    ..part.world_from_part
                },
            };
            let pose = &pose;
            let canonical: Vec<f32> = rows
                .iter()
                .flat_map(|&i| {
                    let q = cloud.positions[i as usize].map(f64::from);
                    pose.apply_inverse(q).map(|v| v as f32)
                })
                .collect();
            let canonical = Tensor::from_vec(canonical, (rows.len(), 3), &dev)?;
            let out = self.model().point_affordance(&canonical, part.class)?;
            // Flat read-backs: one vector per output, not one per row.
            let score: Vec<f32> = out.score.flatten_all()?.to_vec1()?;
            let dirs: Vec<f32> = out.direction.flatten_all()?.to_vec1()?;
            let part_score: Vec<f32> = out.part_score.to_vec1()?;
            rankings[p].score = [part_score[0], part_score[1]];
            for ((&i, s), d) in rows
                .iter()
                .zip(score.chunks_exact(2))
                .zip(dirs.chunks_exact(6))
            {
                let ps = &mut points[i as usize];
                ps.score_pre = [s[0], s[1]];
                for (out_dir, d) in ps.direction.iter_mut().zip(d.chunks_exact(3)) {
                    let d = [d[0], d[1], d[2]].map(f64::from);
                    *out_dir = normalized(rotate(&pose.rotation, d));
                }
            }
        }
        let input = if self.model().config().residual_from_features {
            self.network(cloud, &mut SegmentProfile::default())?
                .1
                .features
        } else {
            let input = self.backbone_cloud(cloud);
            input_tensor(&input.positions, &input.normals, &dev)?
        };
        let a_pre: Vec<f32> = points.iter().flat_map(|p| p.score_pre).collect();
        let a_pre = Tensor::from_vec(a_pre, (n, 2), &dev)?;
        let residual: Vec<f32> = self
            .model()
            .residual(&input, &a_pre)?
            .flatten_all()?
            .to_vec1()?;
        for (p, r) in points.iter_mut().zip(residual.chunks_exact(2)) {
            for ((score, pre), res) in p.score.iter_mut().zip(p.score_pre).zip(r) {
                *score = (pre + res).clamp(0.0, 1.0);
            }
        }
        for (ranking, rows) in rankings.iter_mut().zip(&members) {
            for prim in 0..2 {
                if let Some(best) = best_of(&points, rows, prim) {
                    ranking.best_point[prim] = best;
                }
                if self.config.part_score == PartScoreSource::Points {
                    ranking.score[prim] =
                        truncated_mean(&points, rows, prim, self.config.part_score_tau);
                }
            }
        }
        Ok(AffordanceMap {
            points,
            parts: rankings,
        })
    }

    /// The M-Where2Act baseline's affordance stage (weights with a point-level head,
    /// [`Model::point_level`]): every point of the cloud scored and given its directions from
    /// the backbone's features in world axes, no part frame, no residual. The segmentation
    /// serves only as the mask the baseline is given (the consumer picks among its parts'
    /// points); a part's score per primitive is that of its best point.
    fn point_level_affordance(
        &self,
        cloud: CloudView<'_>,
        members: &[Vec<u32>],
    ) -> Result<AffordanceMap, ModelError> {
        let (input, out) = self.network(cloud, &mut SegmentProfile::default())?;
        let level = self.model().point_level(&out.features)?;
        let score: Vec<f32> = level.score.flatten_all()?.to_vec1()?;
        let dirs: Vec<f32> = level.direction.flatten_all()?.to_vec1()?;
        // The head speaks in the backbone's axes: world axes again for the consumer.
        let world_from_view = turn_about_z(-input.yaw);
        let points: Vec<PointScore> = score
            .chunks_exact(2)
            .zip(dirs.chunks_exact(6))
            .map(|(s, d)| PointScore {
                score: [s[0].clamp(0.0, 1.0), s[1].clamp(0.0, 1.0)],
                score_pre: [s[0], s[1]],
                direction: [
                    normalized(rotate(&world_from_view, [d[0], d[1], d[2]].map(f64::from))),
                    normalized(rotate(&world_from_view, [d[3], d[4], d[5]].map(f64::from))),
                ],
            })
            .collect();
        let parts = members
            .iter()
            .map(|rows| {
                let mut ranking = PartRanking::default();
                for prim in 0..2 {
                    if let Some(best) = best_of(&points, rows, prim) {
                        ranking.best_point[prim] = best;
                        ranking.score[prim] = points[best as usize].score[prim];
                    }
                }
                ranking
            })
            .collect();
        Ok(AffordanceMap { points, parts })
    }

    /// The cloud as the backbone sees it: centred and, with [`ViewFrame::Camera`], turned into
    /// its camera's view frame.
    fn backbone_cloud<'c>(&self, cloud: CloudView<'c>) -> BackboneCloud<'c> {
        let (centred, centroid) = centre(cloud.positions);
        if self.model().config().view_frame == ViewFrame::World {
            return BackboneCloud {
                positions: centred,
                normals: Cow::Borrowed(cloud.normals),
                yaw: 0.0,
            };
        }
        let yaw = view_yaw(centroid, cloud.camera);
        let r = turn_about_z(yaw);
        let turn = |v: &[f32; 3]| rotate(&r, v.map(f64::from)).map(|c| c as f32);
        BackboneCloud {
            positions: centred.iter().map(turn).collect(),
            normals: Cow::Owned(cloud.normals.iter().map(turn).collect()),
            yaw,
        }
    }

    /// The backbone and its heads on a cloud: the cloud as it saw it ([`Self::backbone_cloud`])
    /// and the network's outputs; the kNN graph's time goes to `profile.knn`.
    fn network<'c>(
        &self,
        cloud: CloudView<'c>,
        profile: &mut SegmentProfile,
    ) -> Result<(BackboneCloud<'c>, Outputs), ModelError> {
        let k = self.model().config().k;
        check_cloud(cloud, k + 1)?;
        let t = Instant::now();
        let input = self.backbone_cloud(cloud);
        // The index buffer is reused across frames; a concurrent caller (never the processes,
        // which run one frame at a time) gets a fresh one instead of waiting.
        let mut own = Vec::new();
        let mut shared = self.knn_buffer.try_lock();
        let idx = match shared.as_deref_mut() {
            Ok(buffer) => buffer,
            Err(_) => &mut own,
        };
        // Distances do not change under the view frame's turn: the same graph either way.
        knn_into(&input.positions, k, idx)
            .map_err(|e| ModelError::InvalidInput(format!("kNN graph: {e}")))?;
        profile.knn = t.elapsed();
        let dev = self.model().device();
        let out = self
            .model()
            .forward(&input_tensor(&input.positions, &input.normals, dev)?, idx)?;
        Ok((input, out))
    }

    fn run_backbone(
        &self,
        cloud: CloudView<'_>,
        profile: &mut SegmentProfile,
    ) -> Result<BackboneResult, ModelError> {
        let t = Instant::now();
        // Offsets come out in the backbone's axes, so instances are clustered there too.
        let (input, out) = self.network(cloud, profile)?;
        let t = t + profile.knn;
        let classes = self.model().config().num_classes;
        let probs: Vec<f32> = candle_nn::ops::softmax_last_dim(&out.class_logits)?
            .flatten_all()?
            .to_vec1()?;
        let npcs: Vec<f32> = out.npcs.flatten_all()?.to_vec1()?;
        let offsets: Vec<f32> = out.offsets.flatten_all()?.to_vec1()?;
        let mut point_class = Vec::with_capacity(probs.len() / classes.max(1));
        for row in probs.chunks_exact(classes.max(1)) {
            let best = (0..row.len())
                .max_by(|&a, &b| row[a].total_cmp(&row[b]))
                .unwrap_or(0);
            point_class.push(
                PartClass::ALL
                    .get(best)
                    .copied()
                    .unwrap_or(PartClass::Other),
            );
        }
        profile.network = t.elapsed();
        Ok(BackboneResult {
            centred: input.positions,
            point_class,
            probs,
            classes,
            npcs: npcs.chunks_exact(3).map(|v| [v[0], v[1], v[2]]).collect(),
            offsets: offsets
                .chunks_exact(3)
                .map(|v| [v[0], v[1], v[2]])
                .collect(),
        })
    }

    /// Poses, confidences and the per-point instance map for the chosen point groups.
    fn finish(
        &self,
        cloud: CloudView<'_>,
        net: BackboneResult,
        groups: Vec<(PartClass, Vec<u32>)>,
        oracle: bool,
    ) -> Result<Segmentation, ModelError> {
        let mut parts = Vec::with_capacity(groups.len());
        for (class, mut points) in groups {
            points.sort_unstable();
            let src: Vec<[f64; 3]> = points
                .iter()
                .map(|&i| net.npcs[i as usize].map(f64::from))
                .collect();
            let dst: Vec<[f64; 3]> = points
                .iter()
                .map(|&i| cloud.positions[i as usize].map(f64::from))
                .collect();
            // A part whose NPCS are degenerate (too few, collinear) has no usable pose: it is
            // not reported, so no consumer acts on a frame it cannot interpret.
            let Ok(fit) = fit_ransac(&src, &dst, &self.config.ransac) else {
                continue;
            };
            let c = class.index() as usize;
            let confidence = points
                .iter()
                .map(|&i| net.probs[i as usize * net.classes + c])
                .sum::<f32>()
                / points.len() as f32;
            parts.push(PartEstimate {
                class,
                confidence,
                inlier_ratio: fit.inliers.len() as f32 / points.len() as f32,
                world_from_part: fit.transform,
                points,
            });
        }
        parts.sort_by(|a, b| {
            b.points
                .len()
                .cmp(&a.points.len())
                .then(a.points.cmp(&b.points))
        });
        parts.truncate(self.config.max_parts);
        let mut point_instance = vec![-1i16; net.point_class.len()];
        for (p, part) in parts.iter().enumerate() {
            for &i in &part.points {
                point_instance[i as usize] = p as i16;
            }
        }
        Ok(Segmentation {
            point_class: net.point_class,
            point_instance,
            npcs: net.npcs,
            parts,
            oracle,
        })
    }
}

/// A cloud in the backbone's axes.
struct BackboneCloud<'c> {
    positions: Vec<[f32; 3]>,
    normals: Cow<'c, [[f32; 3]]>,
    /// The turn about the vertical axis from world to these axes (rad); 0 without a view frame.
    yaw: f64,
}

struct BackboneResult {
    /// Positions centred, in the backbone's axes (those of `offsets`).
    centred: Vec<[f32; 3]>,
    point_class: Vec<PartClass>,
    /// Class probabilities, `classes` per point.
    probs: Vec<f32>,
    classes: usize,
    npcs: Vec<[f32; 3]>,
    offsets: Vec<[f32; 3]>,
}

/// The cloud rows of each part of `segmentation` (a cloud of `n` points), or which point
/// names a missing part.
fn part_members(segmentation: &Segmentation, n: usize) -> Result<Vec<Vec<u32>>, ModelError> {
    if segmentation.point_instance.len() != n {
        return Err(ModelError::InvalidInput(format!(
            "segmentation has {} points, the cloud {n}",
            segmentation.point_instance.len()
        )));
    }
    let parts = segmentation.parts.len();
    let mut members: Vec<Vec<u32>> = vec![Vec::new(); parts];
    for (i, &inst) in segmentation.point_instance.iter().enumerate() {
        if inst >= 0 {
            let slot = members.get_mut(inst as usize).ok_or_else(|| {
                ModelError::InvalidInput(format!(
                    "point {i} names instance {inst} of {parts} parts"
                ))
            })?;
            slot.push(i as u32);
        }
    }
    Ok(members)
}

/// The row of `rows` with the highest final score for primitive `prim` (the first on ties
/// is not promised; `max_by` keeps the last).
fn best_of(points: &[PointScore], rows: &[u32], prim: usize) -> Option<u32> {
    rows.iter()
        .max_by(|&&a, &&b| {
            points[a as usize].score[prim].total_cmp(&points[b as usize].score[prim])
        })
        .copied()
}

fn check_cloud(cloud: CloudView<'_>, min_points: usize) -> Result<usize, ModelError> {
    let n = cloud.positions.len();
    if cloud.normals.len() != n {
        return Err(ModelError::InvalidInput(format!(
            "{n} positions but {} normals",
            cloud.normals.len()
        )));
    }
    if n < min_points {
        return Err(ModelError::InvalidInput(format!(
            "the cloud has {n} points, at least {min_points} needed"
        )));
    }
    for (i, (p, q)) in cloud.positions.iter().zip(cloud.normals).enumerate() {
        if !p.iter().chain(q).all(|v| v.is_finite()) {
            return Err(ModelError::InvalidInput(format!(
                "point {i} has a non-finite position or normal"
            )));
        }
    }
    if !cloud.camera.iter().all(|v| v.is_finite()) {
        return Err(ModelError::InvalidInput(format!(
            "the camera position {:?} is not finite",
            cloud.camera
        )));
    }
    Ok(n)
}

/// Positions minus their centroid, and the centroid: the networks see centred clouds, so a
/// translation of the scene does not change their input.
pub fn centre(positions: &[[f32; 3]]) -> (Vec<[f32; 3]>, [f32; 3]) {
    let mut c = [0f64; 3];
    for p in positions {
        for a in 0..3 {
            c[a] += f64::from(p[a]);
        }
    }
    let n = positions.len().max(1) as f64;
    let c = c.map(|v| (v / n) as f32);
    let centred = positions
        .iter()
        .map(|p| [p[0] - c[0], p[1] - c[1], p[2] - c[2]])
        .collect();
    (centred, c)
}

/// The `[N, 6]` network input from centred positions and normals.
pub fn input_tensor(
    centred: &[[f32; 3]],
    normals: &[[f32; 3]],
    device: &Device,
) -> Result<Tensor, ModelError> {
    crate::net::cloud_tensor(centred, normals, device)
}

/// The turn about the vertical axis (rad, in [−π, π]) that brings the horizontal direction
/// from a cloud's `centroid` to its `camera` to +x: the view frame of [`ViewFrame::Camera`].
/// It turns with the scene: a scene and its camera turned about a vertical axis by θ have this
/// yaw less θ. It does not depend on what the camera sees, so it holds still while a door
/// swings in front of it (the centroid moves a few centimetres at a range of metres). +x
/// because the sim's cameras look at an object's front from its +x side: there the turn stays
/// small (under 30° in 90 % of the views), so world-frame weights are a start for camera-frame
/// ones (`parta train --init`). 0 with the camera less than a millimetre from the vertical
/// through the centroid (straight above or below it), where the direction would be noise.
pub fn view_yaw(centroid: [f32; 3], camera: [f32; 3]) -> f64 {
    let x = f64::from(camera[0]) - f64::from(centroid[0]);
    let y = f64::from(camera[1]) - f64::from(centroid[1]);
    if x.hypot(y) < 1e-3 {
        return 0.0;
    }
    -y.atan2(x)
}

/// The rotation by `yaw` (rad) about the vertical axis, row-major.
pub fn turn_about_z(yaw: f64) -> [[f64; 3]; 3] {
    let (s, c) = yaw.sin_cos();
    [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
}

fn rotate(r: &[[f64; 3]; 3], v: [f64; 3]) -> [f64; 3] {
    [0, 1, 2].map(|i| r[i][0] * v[0] + r[i][1] * v[1] + r[i][2] * v[2])
}

fn normalized(v: [f64; 3]) -> [f32; 3] {
    let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    if l > 1e-12 {
        v.map(|c| (c / l) as f32)
    } else {
        [0.0; 3]
    }
}

/// Groups the points of each non-`Other` class whose shifted positions `p + offset` lie within
/// `radius` of each other (connected components over a hash grid). Deterministic: components
/// come out in order of their smallest point index, points ascending.
pub fn cluster_instances(
    centred: &[[f32; 3]],
    offsets: &[[f32; 3]],
    point_class: &[PartClass],
    radius: f32,
) -> Vec<Vec<u32>> {
    let radius = radius.max(1e-4);
    let shifted: Vec<[f32; 3]> = centred
        .iter()
        .zip(offsets)
        .map(|(p, o)| [p[0] + o[0], p[1] + o[1], p[2] + o[2]])
        .collect();
    let cell = |p: &[f32; 3]| p.map(|v| (v / radius).floor() as i32);
    let mut grid: HashMap<(PartClass, [i32; 3]), Vec<u32>> = HashMap::new();
    for (i, p) in shifted.iter().enumerate() {
        if point_class[i] != PartClass::Other {
            grid.entry((point_class[i], cell(p)))
                .or_default()
                .push(i as u32);
        }
    }
    let r2 = radius * radius;
    let mut seen = vec![false; shifted.len()];
    let mut clusters = Vec::new();
    for start in 0..shifted.len() {
        if seen[start] || point_class[start] == PartClass::Other {
            continue;
        }
        let class = point_class[start];
        let mut members = Vec::new();
        let mut frontier = vec![start as u32];
        let start_cell = cell(&shifted[start]);
        if let Some(bucket) = grid.get_mut(&(class, start_cell)) {
            bucket.retain(|&j| j as usize != start);
        }
        seen[start] = true;
        members.push(start as u32);
        while let Some(i) = frontier.pop() {
            let p = shifted[i as usize];
            let c = cell(&p);
            for dx in -1..=1 {
                for dy in -1..=1 {
                    for dz in -1..=1 {
                        let key = (class, [c[0] + dx, c[1] + dy, c[2] + dz]);
                        let Some(bucket) = grid.get_mut(&key) else {
                            continue;
                        };
                        // A point joins once and leaves its bucket, so the offsets that
                        // gather an instance into one cell do not make later scans quadratic.
                        bucket.retain(|&j| {
                            let q = shifted[j as usize];
                            let d2 = (p[0] - q[0]).powi(2)
                                + (p[1] - q[1]).powi(2)
                                + (p[2] - q[2]).powi(2);
                            let joins = d2 <= r2;
                            if joins {
                                seen[j as usize] = true;
                                members.push(j);
                                frontier.push(j);
                            }
                            !joins
                        });
                    }
                }
            }
        }
        members.sort_unstable();
        clusters.push(members);
    }
    clusters
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::net::ModelConfig;
    use candle_core::DType;

    /// A tiny untrained network, fed in the view frame or not, that keeps parts of 4 points.
    pub(crate) fn tiny_perception(view_frame: ViewFrame, point_level_hidden: usize) -> Perception {
        let config = ModelConfig {
            view_frame,
            point_level_hidden,
            ..ModelConfig::tiny()
        };
        Perception::from_model(
            Model::new(config, &Device::Cpu, 3).expect("model"),
            PerceptionConfig {
                min_part_points: 4,
                ..Default::default()
            },
        )
    }

    /// Each point's scores equal and its directions turned by `r`, against the unturned map.
    fn assert_turned(map: &AffordanceMap, map0: &AffordanceMap, r: &[[f64; 3]; 3], theta: f64) {
        for (a, b) in map.points.iter().zip(&map0.points) {
            assert!(
                (0..2).all(|k| (a.score[k] - b.score[k]).abs() < 1e-4),
                "θ {theta}"
            );
            for (d, d0) in a.direction.iter().zip(&b.direction) {
                let want = rotate(r, d0.map(f64::from));
                assert!((0..3).all(|k| (f64::from(d[k]) - want[k]).abs() < 1e-3));
            }
        }
    }

    #[test]
    fn clustering_separates_instances_and_classes() {
        let mut pts = Vec::new();
        let mut cls = Vec::new();
        for i in 0..20 {
            pts.push([0.0, i as f32 * 0.01, 0.0]); // a 19 cm row, 1 cm apart
            cls.push(PartClass::HingeDoor);
        }
        for i in 0..10 {
            pts.push([0.5, i as f32 * 0.01, 0.0]); // far away: another instance
            cls.push(PartClass::HingeDoor);
        }
        for i in 0..5 {
            pts.push([0.0, i as f32 * 0.01, 0.0]); // same place, other class
            cls.push(PartClass::LineFixedHandle);
        }
        pts.push([0.0, 0.0, 0.0]);
        cls.push(PartClass::Other);
        let offsets = vec![[0.0; 3]; pts.len()];
        let c = cluster_instances(&pts, &offsets, &cls, 0.015);
        assert_eq!(c.len(), 3);
        assert_eq!(c[0], (0..20).collect::<Vec<u32>>());
        assert_eq!(c[1], (20..30).collect::<Vec<u32>>());
        assert_eq!(c[2], (30..35).collect::<Vec<u32>>());
        // Offsets that pull the two rows onto one centre merge them.
        let pulled: Vec<[f32; 3]> = pts.iter().map(|p| [0.25 - p[0], 0.1 - p[1], 0.0]).collect();
        let merged = cluster_instances(&pts, &pulled, &cls, 0.015);
        assert_eq!(merged[0].len(), 30);
    }

    #[test]
    fn segment_and_affordance_are_consistent_and_reject_bad_clouds() {
        let model = Model::new(ModelConfig::tiny(), &Device::Cpu, 3).expect("model");
        let perception = Perception::from_model(
            model,
            PerceptionConfig {
                min_part_points: 4,
                ..Default::default()
            },
        );
        let scene = crate::train::tests::toy_scene(2);
        let cloud = CloudView {
            positions: &scene.positions,
            normals: &scene.normals,
            camera: scene.camera,
        };
        let labels: Vec<u16> = scene.instance.iter().map(|&i| (i + 1) as u16).collect();
        let seg = perception
            .segment_with_labels(cloud, &labels)
            .expect("oracle");
        assert!(seg.oracle);
        for part in &seg.parts {
            let l = labels[part.points[0] as usize];
            assert!(part.points.iter().all(|&i| labels[i as usize] == l));
            assert_ne!(part.class, PartClass::Other);
        }
        let aff = perception.affordance(cloud, &seg).expect("affordance");
        assert_eq!(aff.points.len(), scene.positions.len());
        assert_eq!(aff.parts.len(), seg.parts.len());
        for (part, rank) in seg.parts.iter().zip(&aff.parts) {
            for prim in 0..2 {
                assert!(part.points.contains(&rank.best_point[prim]));
            }
        }
        for (i, p) in aff.points.iter().enumerate() {
            assert!(p.score.iter().all(|s| (0.0..=1.0).contains(s)));
            if seg.point_instance[i] >= 0 {
                for d in p.direction {
                    let l = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
                    assert!((l - 1.0).abs() < 1e-4);
                }
            } else {
                assert_eq!(p.score_pre, [0.0, 0.0]);
            }
        }
        let predicted = perception.segment(cloud).expect("segment");
        assert_eq!(predicted.point_instance.len(), scene.positions.len());
        assert!(!predicted.oracle);

        let mut bad = scene.positions.clone();
        bad[5][1] = f32::NAN;
        let err = perception
            .segment(CloudView {
                positions: &bad,
                normals: &scene.normals,
                camera: scene.camera,
            })
            .expect_err("NaN");
        assert!(err.to_string().contains("point 5"), "{err}");
        let err = perception
            .segment(CloudView {
                positions: &[],
                normals: &[],
                camera: scene.camera,
            })
            .expect_err("empty");
        assert!(err.to_string().contains("0 points"), "{err}");
        // Every frame checks its camera, not only the view frame's: a NaN pose is a broken
        // sensor either way.
        let err = perception
            .affordance(
                CloudView {
                    camera: [1.0, f32::INFINITY, 0.0],
                    ..cloud
                },
                &predicted,
            )
            .expect_err("camera");
        assert!(err.to_string().contains("camera position"), "{err}");
    }

    #[test]
    fn a_part_score_from_points_is_the_truncated_mean_of_its_final_point_scores() {
        let scene = crate::train::tests::toy_scene(2);
        let cloud = CloudView {
            positions: &scene.positions,
            normals: &scene.normals,
            camera: scene.camera,
        };
        let labels: Vec<u16> = scene.instance.iter().map(|&i| (i + 1) as u16).collect();
        let with = |part_score, part_score_tau| {
            let perception = Perception::from_model(
                Model::new(ModelConfig::tiny(), &Device::Cpu, 3).expect("model"),
                PerceptionConfig {
                    min_part_points: 4,
                    part_score,
                    part_score_tau,
                    ..Default::default()
                },
            );
            let seg = perception
                .segment_with_labels(cloud, &labels)
                .expect("oracle");
            let aff = perception.affordance(cloud, &seg).expect("affordance");
            (seg, aff)
        };
        let (seg, head) = with(PartScoreSource::Head, 0.1);
        for tau in [0.0, 0.4, 0.6] {
            let (_, points) = with(PartScoreSource::Points, tau);
            // Same weights, same seed: the point map is the head run's.
            assert_eq!(points.points, head.points);
            for (p, (part, ranking)) in seg.parts.iter().zip(&points.parts).enumerate() {
                for prim in 0..2 {
                    let above: Vec<f32> = part
                        .points
                        .iter()
                        .map(|&r| head.points[r as usize].score[prim])
                        .filter(|&s| s > tau)
                        .collect();
                    let mean = if above.is_empty() {
                        0.0
                    } else {
                        above.iter().sum::<f32>() / above.len() as f32
                    };
                    assert!(
                        (ranking.score[prim] - mean).abs() < 1e-6,
                        "part {p} primitive {prim} tau {tau}: {} vs {mean}",
                        ranking.score[prim]
                    );
                    assert_eq!(ranking.best_point, head.parts[p].best_point);
                }
            }
            if tau == 0.0 {
                assert_ne!(
                    points.parts.iter().map(|r| r.score).collect::<Vec<_>>(),
                    head.parts.iter().map(|r| r.score).collect::<Vec<_>>(),
                    "the head's scores are not the points' means"
                );
            }
        }
    }

    #[test]
    fn a_point_level_model_scores_every_point_and_ranks_parts_by_their_best() {
        let config = ModelConfig {
            point_level_hidden: 8,
            ..ModelConfig::tiny()
        };
        let model = Model::new(config, &Device::Cpu, 4).expect("model");
        let level = {
            let scene = crate::train::tests::toy_scene(2);
            let (centred, _) = centre(&scene.positions);
            let idx = crate::knn::knn(&centred, model.config().k).expect("knn");
            let input = input_tensor(&centred, &scene.normals, &Device::Cpu).expect("input");
            let out = model.forward(&input, &idx).expect("forward");
            let level = model.point_level(&out.features).expect("point level");
            let score: Vec<Vec<f32>> = level.score.to_vec2().expect("score");
            let dirs: Vec<f32> = level
                .direction
                .flatten_all()
                .expect("f")
                .to_vec1()
                .expect("d");
            (score, dirs)
        };
        let scene = crate::train::tests::toy_scene(2);
        let cloud = CloudView {
            positions: &scene.positions,
            normals: &scene.normals,
            camera: scene.camera,
        };
        // The mask it is given: the sim's parts, classed by a part-aware model.
        let labels: Vec<u16> = scene.instance.iter().map(|&i| (i + 1) as u16).collect();
        let classifier = Perception::from_model(
            Model::new(ModelConfig::tiny(), &Device::Cpu, 3).expect("model"),
            PerceptionConfig {
                min_part_points: 4,
                ..Default::default()
            },
        );
        let seg = classifier
            .segment_with_labels(cloud, &labels)
            .expect("oracle");
        assert!(!seg.parts.is_empty());
        let perception = Perception::from_model(model, PerceptionConfig::default());
        let aff = perception.affordance(cloud, &seg).expect("affordance");
        assert_eq!(aff.points.len(), scene.positions.len());
        // Every point, in a part or not, carries the head's own score and direction.
        for (i, p) in aff.points.iter().enumerate() {
            assert_eq!(p.score_pre, [level.0[i][0], level.0[i][1]], "point {i}");
            assert_eq!(p.score, p.score_pre);
            for (j, d) in p.direction.iter().enumerate() {
                let want = &level.1[i * 6 + j * 3..][..3];
                for (got, want) in d.iter().zip(want) {
                    assert!((got - want).abs() < 1e-5, "point {i}");
                }
            }
        }
        for (part, rank) in seg.parts.iter().zip(&aff.parts) {
            for prim in 0..2 {
                let best = part
                    .points
                    .iter()
                    .map(|&i| aff.points[i as usize].score[prim])
                    .fold(f32::MIN, f32::max);
                assert_eq!(rank.score[prim], best);
                assert_eq!(aff.points[rank.best_point[prim] as usize].score[prim], best);
                assert!(part.points.contains(&rank.best_point[prim]));
            }
        }
        // The method's weights have no such head.
        let plain = Model::new(ModelConfig::tiny(), &Device::Cpu, 4).expect("model");
        assert!(!plain.has_point_level_head());
        let features = Tensor::zeros(
            (3, plain.config().feature_channels),
            DType::F32,
            &Device::Cpu,
        )
        .expect("zeros");
        let err = plain.point_level(&features).expect_err("no head");
        assert!(err.to_string().contains("point_level_hidden"), "{err}");
    }

    /// The toy scene with normals that differ from point to point (still facing +x, back at
    /// its camera on that side), turned by `yaw` about the vertical axis through the origin
    /// and moved by `shift`, camera and all.
    fn turned_toy_cloud(yaw: f64, shift: [f64; 3]) -> (Vec<[f32; 3]>, Vec<[f32; 3]>, [f32; 3]) {
        let scene = crate::train::tests::toy_scene(2);
        let r = turn_about_z(yaw);
        let moved = |p: &[f32; 3]| {
            let q = rotate(&r, p.map(f64::from));
            [0, 1, 2].map(|a| (q[a] + shift[a]) as f32)
        };
        let normals = (0..scene.normals.len())
            .map(|i| {
                let t = i as f64;
                let n = normalized([1.0, 0.4 * (0.7 * t).sin(), 0.3 * (1.3 * t).cos()]);
                normalized(rotate(&r, n.map(f64::from)))
            })
            .collect();
        (
            scene.positions.iter().map(moved).collect(),
            normals,
            moved(&scene.camera),
        )
    }

    #[test]
    fn the_view_yaw_turns_the_camera_to_plus_x_and_follows_the_scene() {
        let turned = |yaw: f64, v: [f64; 3]| rotate(&turn_about_z(yaw), v).map(|c| c as f32);
        let centroid = [0.2, -0.1, 0.5];
        // A camera on the +y side, higher than the cloud: a quarter turn back.
        let yaw = view_yaw(centroid, [0.2, 1.9, 1.4]);
        assert!((yaw + std::f64::consts::FRAC_PI_2).abs() < 1e-6, "{yaw}");
        let back = turned(yaw, [0.0, 1.8, 0.9]);
        assert!(
            (back[0] - 1.8).abs() < 1e-6 && back[1].abs() < 1e-6,
            "{back:?}"
        );
        // Already along +x: no turn. Along −x: half a turn, stated as −π, not +π.
        assert!(view_yaw(centroid, [2.0, -0.1, 0.0]).abs() < 1e-9);
        assert!((view_yaw(centroid, [-1.0, -0.1, 0.5]) + std::f64::consts::PI).abs() < 1e-9);
        // The direction is taken from the centroid, not from the origin (where this camera
        // stands): the camera lies at −135° from it, so it is turned by +135°.
        let off = view_yaw([1.0, 1.0, 0.0], [0.0, 0.0, 0.0]);
        assert!((off - 0.75 * std::f64::consts::PI).abs() < 1e-6, "{off}");
        // Straight above (within a millimetre): no direction to follow.
        assert_eq!(view_yaw(centroid, [0.2, -0.1, 2.0]), 0.0);
        assert_eq!(view_yaw(centroid, [0.2, -0.1009, 2.0]), 0.0);
        assert_ne!(view_yaw(centroid, [0.2, -0.1015, 2.0]), 0.0);
        // A scene turned by θ, camera and all, needs θ less to reach the same frame.
        let (p, _, camera) = turned_toy_cloud(0.0, [0.0; 3]);
        let base = view_yaw(centre(&p).1, camera);
        assert!(
            base.abs() > 0.1,
            "the toy camera is off to one side: {base}"
        );
        for theta in [0.4, -1.7, 2.9] {
            let (p, _, camera) = turned_toy_cloud(theta, [0.3, -0.2, 0.1]);
            let d =
                (base - theta - view_yaw(centre(&p).1, camera)).rem_euclid(std::f64::consts::TAU);
            assert!(d.min(std::f64::consts::TAU - d) < 1e-6, "θ {theta}: {d}");
        }
    }

    #[test]
    fn a_view_frame_network_sees_a_turned_and_moved_scene_as_the_same_scene() {
        let perception = tiny_perception;
        let labels: Vec<u16> = crate::train::tests::toy_scene(2)
            .instance
            .iter()
            .map(|&i| (i + 1) as u16)
            .collect();
        let (p0, n0, camera0) = turned_toy_cloud(0.0, [0.0; 3]);
        let base = CloudView {
            positions: &p0,
            normals: &n0,
            camera: camera0,
        };
        let viewed = perception(ViewFrame::Camera, 0);
        let world = perception(ViewFrame::World, 0);
        let seg0 = viewed.segment_with_labels(base, &labels).expect("oracle");
        assert!(!seg0.parts.is_empty());
        let aff0 = viewed.affordance(base, &seg0).expect("affordance");
        let learned0 = viewed.segment(base).expect("segment");
        let world0 = world.segment(base).expect("segment");
        let level = perception(ViewFrame::Camera, 8);
        let level_seg = level.segment_with_labels(base, &labels).expect("oracle");
        let level0 = level.affordance(base, &level_seg).expect("affordance");
        let mut world_npcs_moved = 0f32;
        for (theta, shift) in [
            (0.9, [0.4, -0.3, 0.2]),
            (-2.5, [-0.5, 0.1, 0.0]),
            (3.1, [0.0; 3]),
        ] {
            let r = turn_about_z(theta);
            let (p, n, camera) = turned_toy_cloud(theta, shift);
            let moved = CloudView {
                positions: &p,
                normals: &n,
                camera,
            };
            let seg = viewed.segment_with_labels(moved, &labels).expect("oracle");
            assert_eq!(seg.point_class, seg0.point_class, "θ {theta}");
            assert_eq!(seg.point_instance, seg0.point_instance, "θ {theta}");
            for (a, b) in seg.npcs.iter().zip(&seg0.npcs) {
                assert!((0..3).all(|k| (a[k] - b[k]).abs() < 1e-4), "θ {theta}");
            }
            // The fitted poses move with the scene.
            for (part, part0) in seg.parts.iter().zip(&seg0.parts) {
                let (pose, pose0) = (&part.world_from_part, &part0.world_from_part);
                let t = rotate(&r, pose0.translation);
                assert!((0..3).all(|a| (pose.translation[a] - t[a] - shift[a]).abs() < 1e-3));
                for col in 0..3 {
                    let want = rotate(&r, [0, 1, 2].map(|row| pose0.rotation[row][col]));
                    assert!((0..3).all(|row| (pose.rotation[row][col] - want[row]).abs() < 1e-3));
                }
            }
            let aff = viewed.affordance(moved, &seg).expect("affordance");
            assert_turned(&aff, &aff0, &r, theta);
            let learned = viewed.segment(moved).expect("segment");
            assert_eq!(learned.point_class, learned0.point_class, "θ {theta}");
            assert_eq!(learned.point_instance, learned0.point_instance, "θ {theta}");
            // The baseline's directions are in world axes: they turn with the scene.
            let level_seg = level.segment_with_labels(moved, &labels).expect("oracle");
            let level_aff = level.affordance(moved, &level_seg).expect("affordance");
            assert_turned(&level_aff, &level0, &r, theta);
            // Without the view frame the same network sees another cloud.
            let w = world.segment(moved).expect("segment");
            for (a, b) in w.npcs.iter().zip(&world0.npcs) {
                world_npcs_moved = (0..3).fold(world_npcs_moved, |m, k| m.max((a[k] - b[k]).abs()));
            }
        }
        assert!(world_npcs_moved > 1e-2, "{world_npcs_moved}");
    }

    #[test]
    fn a_residual_from_features_reads_the_backbone_in_the_affordance_stage() {
        let config = ModelConfig {
            residual_from_features: true,
            ..ModelConfig::tiny()
        };
        let model = Model::new(config, &Device::Cpu, 5).expect("model");
        let scene = crate::train::tests::toy_scene(2);
        let cloud = CloudView {
            positions: &scene.positions,
            normals: &scene.normals,
            camera: scene.camera,
        };
        let (centred, _) = centre(&scene.positions);
        let idx = crate::knn::knn(&centred, model.config().k).expect("knn");
        let input = input_tensor(&centred, &scene.normals, &Device::Cpu).expect("input");
        let features = model.forward(&input, &idx).expect("forward").features;
        let perception = Perception::from_model(
            model,
            PerceptionConfig {
                min_part_points: 4,
                ..Default::default()
            },
        );
        let labels: Vec<u16> = scene.instance.iter().map(|&i| (i + 1) as u16).collect();
        let seg = perception
            .segment_with_labels(cloud, &labels)
            .expect("oracle");
        let aff = perception.affordance(cloud, &seg).expect("affordance");
        let a_pre: Vec<f32> = aff.points.iter().flat_map(|p| p.score_pre).collect();
        let a_pre = Tensor::from_vec(a_pre, (scene.positions.len(), 2), &Device::Cpu).expect("t");
        let residual: Vec<Vec<f32>> = perception
            .model()
            .residual(&features, &a_pre)
            .expect("residual")
            .to_vec2()
            .expect("values");
        for (i, (p, r)) in aff.points.iter().zip(&residual).enumerate() {
            for (prim, residual) in r.iter().enumerate() {
                let want = (p.score_pre[prim] + residual).clamp(0.0, 1.0);
                assert!((p.score[prim] - want).abs() < 1e-6, "point {i}");
            }
        }
        assert!(
            aff.points
                .iter()
                .zip(&residual)
                .any(|(p, r)| p.score != p.score_pre && r[0] != 0.0),
            "the residual changed some score"
        );
    }
}
