//! Training data as the library knows it: scenes with their instances and labelled samples,
//! the train/validation split and the augmentation.

use super::*;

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
    /// The camera's optical centre (m, world): where [`crate::net::ViewFrame::Camera`] turns
    /// the scene from.
    pub camera: [f32; 3],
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
        if !self.camera.iter().all(|v| v.is_finite()) {
            return bad(format!("camera position {:?} is not finite", self.camera));
        }
        Ok(())
    }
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

pub(super) fn augment(
    scene: &TrainScene,
    config: &TrainConfig,
    rng: &mut SplitMix64,
) -> TrainScene {
    let yaw = rng.uniform(-1.0, 1.0) as f32 * config.augment_yaw_rad;
    let d = [
        rng.uniform(-1.0, 1.0) as f32 * config.augment_translation_m,
        rng.uniform(-1.0, 1.0) as f32 * config.augment_translation_m,
        0.0,
    ];
    let [lo, hi] = config.augment_scale;
    let scale = if lo < hi {
        (rng.uniform(f64::from(lo.ln()), f64::from(hi.ln()))).exp() as f32
    } else {
        lo
    };
    let mut turn = turn_about_z(yaw);
    if config.augment_tilt_rad > 0.0 {
        let [a, b] = [0; 2].map(|_| rng.uniform(-1.0, 1.0) as f32 * config.augment_tilt_rad);
        let (sa, ca) = a.sin_cos();
        let (sb, cb) = b.sin_cos();
        // About x by a, then about y by b, then the yaw.
        let rx = [[1.0, 0.0, 0.0], [0.0, ca, -sa], [0.0, sa, ca]];
        let ry = [[cb, 0.0, sb], [0.0, 1.0, 0.0], [-sb, 0.0, cb]];
        turn = product(&turn, &product(&ry, &rx));
    }
    moved(scene, &turn, d, scale)
}

/// [`crate::infer::turn_about_z`] in f32: the augmentation's turn has always been computed in
/// f32, and runs without a tilt keep it bit for bit.
fn turn_about_z(yaw: f32) -> [[f32; 3]; 3] {
    let (s, c) = yaw.sin_cos();
    [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
}

fn product(a: &[[f32; 3]; 3], b: &[[f32; 3]; 3]) -> [[f32; 3]; 3] {
    [0, 1, 2].map(|i| [0, 1, 2].map(|j| (0..3).map(|k| a[i][k] * b[k][j]).sum()))
}

/// The scene as a backbone with [`crate::net::ViewFrame::Camera`] sees it: turned about the
/// vertical axis by its [`view_yaw`], with its labels (instance poses; offsets and world
/// directions follow from them). Not centred: the loss centres every scene.
pub(super) fn in_view_frame(scene: &TrainScene) -> TrainScene {
    let yaw = view_yaw(centre(&scene.positions).1, scene.camera);
    moved(scene, &turn_about_z(yaw as f32), [0.0; 3], 1.0)
}

/// The scene turned by `rz` about the origin, scaled by `scale` about its (turned) centroid
/// and moved by `d`, with every label that has a world frame and its camera.
fn moved(scene: &TrainScene, rz: &[[f32; 3]; 3], d: [f32; 3], scale: f32) -> TrainScene {
    let rot = |v: [f32; 3]| [0, 1, 2].map(|i| rz[i][0] * v[0] + rz[i][1] * v[1] + rz[i][2] * v[2]);
    // About the cloud's (turned) centroid, so the scaled scene stays where the camera saw it.
    let pivot = rot(centre(&scene.positions).1);
    let moved = |p: [f32; 3]| {
        let r = rot(p);
        if scale == 1.0 {
            // Bit for bit the rigid motion runs without a scale range have always had.
            [0, 1, 2].map(|a| r[a] + d[a])
        } else {
            [0, 1, 2].map(|a| pivot[a] + scale * (r[a] - pivot[a]) + d[a])
        }
    };
    let mut out = scene.clone();
    for p in &mut out.positions {
        *p = moved(*p);
    }
    for n in &mut out.normals {
        *n = rot(*n);
    }
    out.camera = moved(scene.camera);
    for inst in &mut out.instances {
        inst.translation = moved(inst.translation);
        inst.scale *= scale;
        let r = inst.rotation;
        inst.rotation = product(rz, &r);
    }
    out
}

/// A similarity from a training instance's pose (for tests and evaluation tools).
pub fn instance_pose(inst: &TrainInstance) -> Similarity {
    Similarity {
        scale: f64::from(inst.scale),
        rotation: inst.rotation.map(|r| r.map(f64::from)),
        translation: inst.translation.map(f64::from),
    }
}
