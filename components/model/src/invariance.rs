//! `parta eval invariance`: the same scenes under random rigid motions. For each transformed
//! copy, the correlation of its per-point affordance with the untransformed scene's, once with
//! the part heads in the canonical frame (the method) and once fed world-frame coordinates.
//! Both runs use the same segmentation of each copy, so the gap measures the frame alone. The
//! segmentation may come from other weights than the affordance (the graph's segmenter and
//! affordance processes load one file each).

use std::fmt;

use crate::infer::{CloudView, PartFrame, Perception};
use crate::net::ModelError;
use crate::rng::SplitMix64;
use crate::train::TrainScene;

/// Transform sampling.
#[derive(Debug, Clone, PartialEq)]
pub struct InvarianceConfig {
    /// Transformed copies per scene.
    pub transforms: usize,
    /// Largest rotation about the vertical axis (rad).
    pub max_yaw_rad: f64,
    /// Largest rotation about each horizontal axis (rad): a camera whose pose is known up to
    /// this tilt.
    pub max_tilt_rad: f64,
    /// Largest translation per axis (m).
    pub max_translation_m: f64,
    /// Seed.
    pub seed: u64,
}

/// Mean correlations (over scenes × transforms) and the agreement of segmentations.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct InvarianceReport {
    /// Pairs (scene, transform) measured.
    pub pairs: usize,
    /// Mean Pearson correlation, part heads in the canonical frame.
    pub canonical_correlation: f64,
    /// Mean Pearson correlation, the same heads fed world-frame coordinates.
    pub world_correlation: f64,
    /// Fraction of points whose predicted class is unchanged by the transform.
    pub class_agreement: f64,
}

impl fmt::Display for InvarianceReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "| part heads fed | mean correlation |\n|---|---|")?;
        writeln!(
            f,
            "| canonical frame (method) | {:.3} |",
            self.canonical_correlation
        )?;
        writeln!(
            f,
            "| world-frame coordinates | {:.3} |",
            self.world_correlation
        )?;
        write!(
            f,
            "({} transformed copies; segmentation class agreement {:.3})",
            self.pairs, self.class_agreement
        )
    }
}

fn pearson(a: &[f64], b: &[f64]) -> Option<f64> {
    let n = a.len() as f64;
    if a.len() < 3 {
        return None;
    }
    let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
    let cov: f64 = a.iter().zip(b).map(|(x, y)| (x - ma) * (y - mb)).sum();
    let va: f64 = a.iter().map(|x| (x - ma).powi(2)).sum();
    let vb: f64 = b.iter().map(|y| (y - mb).powi(2)).sum();
    (va > 1e-12 && vb > 1e-12).then(|| cov / (va.sqrt() * vb.sqrt()))
}

/// Runs the measurement: `segmenter` segments each copy, `perception` scores it.
pub fn measure<S, M>(
    segmenter: &Perception<S>,
    perception: &Perception<M>,
    scenes: &[TrainScene],
    config: &InvarianceConfig,
) -> Result<InvarianceReport, ModelError>
where
    S: std::borrow::Borrow<crate::net::Model>,
    M: std::borrow::Borrow<crate::net::Model>,
{
    let mut rng = SplitMix64::new(config.seed);
    let (mut canon, mut world, mut agree) = (Vec::new(), Vec::new(), Vec::new());
    for scene in scenes {
        let base = CloudView {
            positions: &scene.positions,
            normals: &scene.normals,
            camera: scene.camera,
        };
        let seg0 = segmenter.segment(base)?;
        let a0c = perception.affordance_in(base, &seg0, PartFrame::Canonical)?;
        let a0w = perception.affordance_in(base, &seg0, PartFrame::World)?;
        for _ in 0..config.transforms {
            let yaw = rng.uniform(-1.0, 1.0) * config.max_yaw_rad;
            let tilt = [0; 2].map(|_| rng.uniform(-1.0, 1.0) * config.max_tilt_rad);
            let t = [0; 3].map(|_| rng.uniform(-1.0, 1.0) * config.max_translation_m);
            let r = rotation_zyx(yaw, tilt[0], tilt[1]);
            let apply = |v: [f32; 3]| {
                let v = v.map(f64::from);
                [0, 1, 2].map(|i| r[i][0] * v[0] + r[i][1] * v[1] + r[i][2] * v[2])
            };
            let positions: Vec<[f32; 3]> = scene
                .positions
                .iter()
                .map(|&p| {
                    let q = apply(p);
                    [0, 1, 2].map(|i| (q[i] + t[i]) as f32)
                })
                .collect();
            let normals: Vec<[f32; 3]> = scene
                .normals
                .iter()
                .map(|&n| apply(n).map(|v| v as f32))
                .collect();
            // The camera moves with the scene: the same view of a scene standing elsewhere.
            let camera = apply(scene.camera);
            let moved = CloudView {
                positions: &positions,
                normals: &normals,
                camera: [0, 1, 2].map(|i| (camera[i] + t[i]) as f32),
            };
            let seg = segmenter.segment(moved)?;
            let same = seg
                .point_class
                .iter()
                .zip(&seg0.point_class)
                .filter(|(a, b)| a == b)
                .count();
            agree.push(same as f64 / seg.point_class.len().max(1) as f64);
            let ac = perception.affordance_in(moved, &seg, PartFrame::Canonical)?;
            let aw = perception.affordance_in(moved, &seg, PartFrame::World)?;
            // Points inside a part in both copies: where the part heads speak.
            let rows: Vec<usize> = (0..positions.len())
                .filter(|&i| seg.point_instance[i] >= 0 && seg0.point_instance[i] >= 0)
                .collect();
            let pick = |m: &crate::infer::AffordanceMap| -> Vec<f64> {
                rows.iter()
                    .flat_map(|&i| m.points[i].score.map(f64::from))
                    .collect()
            };
            if let Some(c) = pearson(&pick(&a0c), &pick(&ac)) {
                canon.push(c);
            }
            if let Some(c) = pearson(&pick(&a0w), &pick(&aw)) {
                world.push(c);
            }
        }
    }
    let mean = |v: &[f64]| {
        if v.is_empty() {
            f64::NAN
        } else {
            v.iter().sum::<f64>() / v.len() as f64
        }
    };
    Ok(InvarianceReport {
        pairs: agree.len(),
        canonical_correlation: mean(&canon),
        world_correlation: mean(&world),
        class_agreement: mean(&agree),
    })
}

fn rotation_zyx(yaw: f64, pitch: f64, roll: f64) -> [[f64; 3]; 3] {
    let (sz, cz) = yaw.sin_cos();
    let (sy, cy) = pitch.sin_cos();
    let (sx, cx) = roll.sin_cos();
    [
        [cz * cy, cz * sy * sx - sz * cx, cz * sy * cx + sz * sx],
        [sz * cy, sz * sy * sx + cz * cx, sz * sy * cx - cz * sx],
        [-sy, cy * sx, cy * cx],
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::infer::tests::tiny_perception;
    use crate::net::ViewFrame;

    fn perception(view_frame: ViewFrame) -> Perception {
        tiny_perception(view_frame, 0)
    }

    #[test]
    fn a_view_frame_is_invariant_to_any_yaw_and_a_world_frame_is_not() {
        let scenes = [crate::train::tests::toy_scene(2)];
        let config = |max_tilt_rad| InvarianceConfig {
            transforms: 4,
            max_yaw_rad: std::f64::consts::PI,
            max_tilt_rad,
            max_translation_m: 0.5,
            seed: 1,
        };
        let viewed = perception(ViewFrame::Camera);
        let world = perception(ViewFrame::World);
        let exact = measure(&viewed, &viewed, &scenes, &config(0.0)).expect("measure");
        assert_eq!(exact.pairs, 4);
        assert_eq!(exact.class_agreement, 1.0, "{exact:?}");
        assert!(exact.canonical_correlation > 0.999, "{exact:?}");
        let turned = measure(&world, &world, &scenes, &config(0.0)).expect("measure");
        assert!(turned.canonical_correlation < 0.99, "{turned:?}");
        // A tilt is not undone by the view frame: the same network sees other clouds.
        let tilted = measure(&viewed, &viewed, &scenes, &config(0.5)).expect("measure");
        assert!(
            tilted.canonical_correlation < exact.canonical_correlation,
            "{tilted:?}"
        );
        // Segmenting with other weights: the view-frame segmenter keeps the copies' parts
        // and the world-frame scorer's maps inside them, in canonical frames, stay put too.
        let mixed = measure(&viewed, &world, &scenes, &config(0.0)).expect("measure");
        assert_eq!(mixed.class_agreement, 1.0, "{mixed:?}");
        assert!(
            mixed.canonical_correlation > turned.canonical_correlation,
            "{mixed:?}"
        );
    }
}
