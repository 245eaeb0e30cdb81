//! One scene: an object with its joint state, a camera view, the sensed cloud and its labels.
//!
//! A scene is built by [`parta_sim::Scene::build`] from the collection's base
//! [`SimSettings`] with the scene's object (category, train split, object seed) and camera seed,
//! so it is exactly the scene the sim process would show with those settings. The depth and label
//! images are rendered by the sim's camera and turned into a cloud by [`parta_sensor::Sensor`],
//! the code the sensor process runs. The generator draws each object's joint state (its
//! `initial` positions) from the object seed.
//!
//! Labels per cloud point (world frame unless said otherwise):
//! - `class`: the GAPartNet class of the point's part ([`PartClass`] as `u8`; 0 = other,
//!   background or gripper).
//! - `instance`: index into the scene's instances (parts with an actionable class that have at
//!   least one point, ordered by part id), −1 for none.
//! - `npcs`: `Rᵀ (p − t) / scale` with `(R, t)` the world pose of the part's canonical frame in
//!   the scene's joint state and `scale` its NPCS scale (box diagonal): coordinates in
//!   `[−0.5, 0.5]`; 0 for points without an instance.

use std::path::{Path, PathBuf};

use parta_schemas::{CloudPoint, DepthFrameHeader, LabelFrameHeader};
use parta_sensor::{LabelImage, Sensor};
use parta_sim::{ObjectSettings, SimSettings, pose_to_wire};
use parta_world::rng::Rng;
use parta_world::{
    Category, DepthFrame, JointKind, ObjectSpec, PartClass, Split, World, WorldConfig,
};
use serde::{Deserialize, Serialize};

use crate::error::{CollectError, Result, config_err, io_err};

/// Seed stream tags: every random choice is seeded from `(seed, scene, tag, ...)`.
pub(crate) mod tag {
    pub const OBJECT: u64 = 1;
    pub const CAMERA: u64 = 2;
    pub const POINTS: u64 = 3;
    pub const TRIAL: u64 = 4;
}

/// Mixes seed words into one well-spread seed (SplitMix64 finalizer over a running hash).
pub fn mix_seed(words: &[u64]) -> u64 {
    let mut h = 0x243F_6A88_85A3_08D3u64;
    for &w in words {
        h ^= w.wrapping_add(0x9E37_79B9_7F4A_7C15);
        h = h.wrapping_mul(0xBF58_476D_1CE4_E5B9);
        h ^= h >> 31;
        h = h.wrapping_mul(0x94D0_49BB_1331_11EB);
        h ^= h >> 29;
    }
    h
}

/// What identifies a scene; recorded in the manifest with the object's spec.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SceneRecord {
    /// Global scene index.
    pub index: usize,
    /// Object category (the scene index modulo 7 picks it, in [`Category::ALL`] order).
    pub category: Category,
    /// Seed of the procedural object (train split).
    pub object_seed: u64,
    /// Seed of the camera viewpoint (`SimSettings::seed`).
    pub camera_seed: u64,
    /// The generated object (its `initial` joint positions are the scene's joint state);
    /// `None` for a URDF scene.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub object: Option<ObjectSpec>,
    /// A URDF scene's file and joint state (the collection's `sim.object` settings give its
    /// package path, axes and scale).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub urdf: Option<UrdfScene>,
    /// The split its object was generated for (datasets written before it was recorded are
    /// training data).
    #[serde(default = "train_split")]
    pub split: Split,
}

fn train_split() -> Split {
    Split::Train
}

/// A scene on a user's URDF.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UrdfScene {
    /// The URDF (absolute).
    pub file: PathBuf,
    /// Joint positions of its doors, drawers and lids, by link name (m or rad), drawn from the
    /// object seed as the generator draws a generated object's.
    pub joints: Vec<(String, f32)>,
}

impl UrdfScene {
    /// Sets the recorded joint positions in a world loaded from the file.
    pub fn set_joints(&self, world: &mut World) -> parta_world::Result<()> {
        for (name, q) in &self.joints {
            let link = (0..world.link_count())
                .find(|&l| world.link_name(l) == Some(name))
                .ok_or_else(|| parta_world::WorldError::Urdf {
                    path: self.file.clone(),
                    reason: format!("link `{name}` of the recorded joint state is not in it"),
                })?;
            world.set_joint_position(link, *q)?;
        }
        Ok(())
    }
}

/// The URDF files `paths` name, in a stable order: each file as given, each directory's
/// `*.urdf` files below it (recursively, sorted), every one absolute.
pub fn urdf_files(paths: &[PathBuf]) -> Result<Vec<PathBuf>> {
    fn walk(dir: &Path, out: &mut Vec<PathBuf>) -> Result<()> {
        let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)
            .map_err(io_err(dir))?
            .map(|e| e.map(|e| e.path()).map_err(io_err(dir)))
            .collect::<Result<_>>()?;
        entries.sort();
        for path in entries {
            if path.is_dir() {
                walk(&path, out)?;
            } else if path
                .extension()
                .is_some_and(|e| e.eq_ignore_ascii_case("urdf"))
            {
                out.push(path);
            }
        }
        Ok(())
    }
    let mut out = Vec::new();
    for path in paths {
        let path = std::path::absolute(path).map_err(io_err(path))?;
        if path.is_dir() {
            let before = out.len();
            walk(&path, &mut out)?;
            if out.len() == before {
                return Err(config_err(
                    "urdf",
                    format!("{}: no .urdf file in it or below it", path.display()),
                ));
            }
        } else if path.is_file() {
            out.push(path);
        } else {
            return Err(config_err(
                "urdf",
                format!("{}: no such file or directory", path.display()),
            ));
        }
    }
    Ok(out)
}

/// A URDF's category: PartNet-Mobility's `meta.json` beside it names it (`model_cat`, e.g.
/// `StorageFurniture`); without one, or with a category parta does not generate, storage
/// furniture (it only groups the dataset's statistics).
pub fn urdf_category(file: &Path) -> Category {
    let meta = file.with_file_name("meta.json");
    let named = std::fs::read_to_string(meta)
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .and_then(|v| v["model_cat"].as_str().map(str::to_owned));
    let squash = |s: &str| s.replace(['_', ' '], "").to_ascii_lowercase();
    named
        .and_then(|name| {
            Category::ALL.into_iter().find(|c| {
                serde_json::to_value(c)
                    .ok()
                    .and_then(|v| v.as_str().map(squash))
                    .is_some_and(|c| c == squash(&name))
            })
        })
        .unwrap_or(Category::StorageFurniture)
}

/// The classes whose joints a URDF scene's joint state draws.
fn drawn_class(class: PartClass) -> bool {
    matches!(
        class,
        PartClass::HingeDoor | PartClass::SliderDrawer | PartClass::HingeLid | PartClass::SliderLid
    )
}

impl SceneRecord {
    /// Scene `index` of a dataset on `files` (scene i takes file i mod n), seeded with `seed`:
    /// each door, drawer and lid opened by a fraction of its range drawn from
    /// `sim.object.initial_open`, the viewpoint from the camera seed.
    pub fn new_urdf(seed: u64, index: usize, files: &[PathBuf], sim: &SimSettings) -> Result<Self> {
        let file = files
            .get(index % files.len().max(1))
            .ok_or_else(|| config_err("urdf", "no file"))?
            .clone();
        let object_seed = mix_seed(&[seed, index as u64, tag::OBJECT]);
        let camera_seed = mix_seed(&[seed, index as u64, tag::CAMERA]);
        let world = World::from_urdf_with(&file, WorldConfig::default(), &sim.object.assets())
            .map_err(|source| CollectError::World {
                scene: index,
                source,
            })?;
        let open = sim.object.initial_open;
        let mut rng = Rng::new_mixed(object_seed);
        let mut joints = Vec::new();
        for link in 0..world.link_count() {
            let drawn = world
                .annotations()
                .iter()
                .any(|a| a.link == link && drawn_class(a.class));
            let (Some(j), Some(name)) = (world.link_joint(link), world.link_name(link)) else {
                continue;
            };
            if drawn {
                let fraction = open[0] + (open[1] - open[0]) * rng.unit();
                joints.push((
                    name.to_owned(),
                    j.limits[0] + fraction * (j.limits[1] - j.limits[0]),
                ));
            }
        }
        Ok(Self {
            index,
            category: urdf_category(&file),
            object_seed,
            camera_seed,
            object: None,
            urdf: Some(UrdfScene { file, joints }),
            split: Split::Train,
        })
    }

    /// The generated object (an error naming the scene for a URDF scene).
    pub fn spec(&self) -> Result<&ObjectSpec> {
        self.object.as_ref().ok_or_else(|| {
            config_err(
                "scenes",
                format!("scene {} is on a URDF, not a generated object", self.index),
            )
        })
    }

    /// The scene's world, in its joint state: the generated object, or the URDF loaded with
    /// `base`'s object settings and its joints set.
    pub fn world(&self, config: &WorldConfig, base: &ObjectSettings) -> Result<World> {
        let world_err = |source| CollectError::World {
            scene: self.index,
            source,
        };
        match (&self.object, &self.urdf) {
            (Some(spec), _) => World::from_spec(spec, config.clone()).map_err(world_err),
            (None, Some(urdf)) => {
                let mut world = World::from_urdf_with(&urdf.file, config.clone(), &base.assets())
                    .map_err(world_err)?;
                urdf.set_joints(&mut world).map_err(world_err)?;
                Ok(world)
            }
            (None, None) => Err(config_err(
                "scenes",
                format!("scene {} has neither an object nor a URDF", self.index),
            )),
        }
    }

    /// The sim's scene of this record, as the sim process would show it: `base` with this
    /// object and camera seed (a URDF's joints set before the viewpoint is drawn).
    pub fn sim_scene(&self, base: &SimSettings) -> Result<parta_sim::Scene> {
        let sim_err = |source| CollectError::Sim {
            scene: self.index,
            source,
        };
        let Some(urdf) = &self.urdf else {
            let settings = Self::settings(
                base,
                self.category,
                self.split,
                self.object_seed,
                self.camera_seed,
            );
            return parta_sim::Scene::build(&settings).map_err(sim_err);
        };
        let settings = SimSettings {
            seed: self.camera_seed,
            object: ObjectSettings {
                spec_file: None,
                urdf_file: Some(urdf.file.clone()),
                ..base.object.clone()
            },
            ..base.clone()
        };
        let mut scene = parta_sim::Scene::build(&settings).map_err(sim_err)?;
        urdf.set_joints(&mut scene.world)
            .map_err(|source| CollectError::World {
                scene: self.index,
                source,
            })?;
        scene.camera.pose = settings
            .camera
            .view
            .sample(&mut Rng::new_mixed(settings.seed), &scene.world);
        Ok(scene)
    }

    /// Scene `index` of a training-split dataset seeded with `seed`.
    pub fn new(seed: u64, index: usize, sim: &SimSettings) -> Result<Self> {
        Self::new_in(seed, index, Split::Train, sim)
    }

    /// Scene `index` of a dataset seeded with `seed`, on objects of `split`.
    pub fn new_in(seed: u64, index: usize, split: Split, sim: &SimSettings) -> Result<Self> {
        let category = Category::ALL[index % Category::ALL.len()];
        let object_seed = mix_seed(&[seed, index as u64, tag::OBJECT]);
        let camera_seed = mix_seed(&[seed, index as u64, tag::CAMERA]);
        let scene = parta_sim::Scene::build(&Self::settings(
            sim,
            category,
            split,
            object_seed,
            camera_seed,
        ))
        .map_err(|source| CollectError::Sim {
            scene: index,
            source,
        })?;
        let object = scene.spec.ok_or_else(|| CollectError::Config {
            field: "sim.object".into(),
            reason: "procedural objects only".into(),
        })?;
        Ok(Self {
            index,
            category,
            object_seed,
            camera_seed,
            object: Some(object),
            urdf: None,
            split,
        })
    }

    /// The sim settings that describe this scene (the base settings with its object and seed).
    pub fn settings(
        base: &SimSettings,
        category: Category,
        split: Split,
        object_seed: u64,
        camera_seed: u64,
    ) -> SimSettings {
        SimSettings {
            seed: camera_seed,
            object: ObjectSettings {
                category,
                split,
                seed: object_seed,
                initial_open: base.object.initial_open,
                ..ObjectSettings::default()
            },
            ..base.clone()
        }
    }
}

/// Ground truth of one part instance (world frame, in the scene's joint state).
#[derive(Clone, Debug, PartialEq)]
pub struct InstanceLabel {
    /// The part's id (its per-pixel label).
    pub part_id: u16,
    /// Its class.
    pub class: PartClass,
    /// Rotation of the canonical frame in the world, row-major; columns are the canonical axes.
    pub rotation: [[f32; 3]; 3],
    /// Origin of the canonical frame (the part box's centre), m.
    pub translation: [f32; 3],
    /// NPCS scale (box diagonal), m.
    pub scale: f32,
    /// Joint kind: 0 fixed to the body, 1 revolute, 2 prismatic.
    pub joint_kind: u8,
    /// Joint position in the scene (m or rad; 0 for fixed parts).
    pub joint_position: f32,
    /// Index of the part's link.
    pub link: usize,
}

/// A rendered, sensed and labelled scene, before any trial.
pub struct SceneData {
    /// What identifies the scene.
    pub record: SceneRecord,
    /// The world config trials use (the scene's: same `dt`, same gripper).
    pub world_config: WorldConfig,
    /// The cloud, as the sensor process outputs it (world frame).
    pub cloud: Vec<CloudPoint>,
    /// Class per point (`PartClass as u8`).
    pub class: Vec<u8>,
    /// Instance per point (−1 = none).
    pub instance: Vec<i16>,
    /// NPCS per point.
    pub npcs: Vec<[f32; 3]>,
    /// Instances.
    pub instances: Vec<InstanceLabel>,
    /// World-from-camera pose `[tx, ty, tz, qx, qy, qz, qw]` (m).
    pub camera_pose: [f32; 7],
    /// Cloud indices of the points to try, on parts of movable links.
    pub samples: Vec<usize>,
}

/// Renders and senses a scene and labels its cloud; samples up to `points` interaction points.
///
/// Sampling is stratified: instances on movable links take turns (in instance order), each
/// drawing one of its remaining points uniformly (seeded by `(seed, scene, POINTS)`), so small
/// parts such as handles get their share.
pub fn build_scene(
    record: SceneRecord,
    seed: u64,
    sim: &SimSettings,
    sensor: &mut Sensor,
    points: usize,
) -> Result<SceneData> {
    let scene = record.sim_scene(sim)?;
    let world = &scene.world;
    let k = scene.camera.intrinsics;
    let mut frame = DepthFrame::new(&k);
    scene.camera.render(world, &mut frame);
    let header = DepthFrameHeader {
        width: k.width,
        height: k.height,
        intrinsics: parta_schemas::Intrinsics {
            fx: k.fx as f64,
            fy: k.fy as f64,
            cx: k.cx as f64,
            cy: k.cy as f64,
        },
        world_from_camera: pose_to_wire(&scene.camera.pose),
        ..Default::default()
    };
    let label_header = LabelFrameHeader {
        width: k.width,
        height: k.height,
        ..Default::default()
    };
    let mut cloud = Vec::new();
    match sensor.process(
        &header,
        &frame.depth,
        Some(LabelImage::new(&label_header, &frame.labels)),
        &mut cloud,
    ) {
        Ok(_) => {}
        // A viewpoint that shows nothing inside the workspace is a scene without points: kept
        // (its record stays in the manifest, its cloud is empty), skipped by training.
        Err(
            e @ (parta_sensor::FrameError::EmptyWorkspace { .. }
            | parta_sensor::FrameError::NoDepth { .. }),
        ) => {
            tracing::warn!(scene = record.index, "empty cloud: {e}");
            cloud.clear();
        }
        Err(e) => return Err(CollectError::Sensor(format!("scene {}: {e}", record.index))),
    }

    let (instances, class, instance, npcs) = label_cloud(world, &cloud);
    let samples = sample_points(seed, record.index, &instances, &instance, points);
    let p = scene.camera.pose;
    let camera_pose = [
        p.translation.x,
        p.translation.y,
        p.translation.z,
        p.rotation.x,
        p.rotation.y,
        p.rotation.z,
        p.rotation.w,
    ];
    Ok(SceneData {
        world_config: world.config().clone(),
        record,
        cloud,
        class,
        instance,
        npcs,
        instances,
        camera_pose,
        samples,
    })
}

type Labels = (Vec<InstanceLabel>, Vec<u8>, Vec<i16>, Vec<[f32; 3]>);

/// Segmentation, NPCS and pose ground truth of a cloud in `world`'s current state.
pub fn label_cloud(world: &World, cloud: &[CloudPoint]) -> Labels {
    let mut ids: Vec<u16> = cloud
        .iter()
        .map(|p| p.label)
        .filter(|&id| {
            world
                .annotation(id)
                .is_some_and(|a| a.class.is_actionable())
        })
        .collect();
    ids.sort_unstable();
    ids.dedup();
    let mut instances = Vec::with_capacity(ids.len());
    let mut frames = Vec::with_capacity(ids.len());
    for &id in &ids {
        let (Some(a), Some((pose, frame))) = (world.annotation(id), world.part_frame_world(id))
        else {
            continue;
        };
        let m = rapier3d::math::Mat3::from_quat(pose.rotation);
        let cols = [m.x_axis, m.y_axis, m.z_axis];
        let rotation = std::array::from_fn(|r| std::array::from_fn(|c| cols[c][r]));
        let (joint_kind, joint_position) = match &a.joint {
            None => (0, 0.0),
            Some(j) => (
                match j.kind {
                    JointKind::Revolute => 1,
                    JointKind::Prismatic => 2,
                },
                world.joint_position(a.link).unwrap_or(0.0),
            ),
        };
        instances.push(InstanceLabel {
            part_id: id,
            class: a.class,
            rotation,
            translation: pose.translation.to_array(),
            scale: frame.scale,
            joint_kind,
            joint_position,
            link: a.link,
        });
        frames.push((pose, frame.scale));
    }
    let mut class = Vec::with_capacity(cloud.len());
    let mut instance = Vec::with_capacity(cloud.len());
    let mut npcs = Vec::with_capacity(cloud.len());
    for p in cloud {
        let c = world
            .annotation(p.label)
            .map(|a| a.class)
            .unwrap_or(PartClass::Other);
        class.push(c.index());
        match instances.iter().position(|i| i.part_id == p.label) {
            Some(k) => {
                let (pose, scale) = frames[k];
                let local = pose.inverse() * parta_world::Vector::from_array(p.position);
                let s = if scale > 0.0 { 1.0 / scale } else { 0.0 };
                instance.push(k as i16);
                npcs.push((local * s).to_array());
            }
            None => {
                instance.push(-1);
                npcs.push([0.0; 3]);
            }
        }
    }
    (instances, class, instance, npcs)
}

fn sample_points(
    seed: u64,
    scene: usize,
    instances: &[InstanceLabel],
    instance: &[i16],
    points: usize,
) -> Vec<usize> {
    let mut pools: Vec<Vec<usize>> = instances
        .iter()
        .enumerate()
        .map(|(k, inst)| {
            if inst.joint_kind == 0 {
                return Vec::new();
            }
            instance
                .iter()
                .enumerate()
                .filter(|(_, i)| **i == k as i16)
                .map(|(j, _)| j)
                .collect()
        })
        .collect();
    let mut rng = Rng::new_mixed(mix_seed(&[seed, scene as u64, tag::POINTS]));
    let mut out = Vec::with_capacity(points);
    while out.len() < points && pools.iter().any(|p| !p.is_empty()) {
        for pool in pools.iter_mut() {
            if out.len() >= points {
                break;
            }
            if pool.is_empty() {
                continue;
            }
            let j = rng.index(pool.len());
            out.push(pool.swap_remove(j));
        }
    }
    out
}

#[cfg(test)]
mod urdf_tests {
    use super::*;

    #[test]
    fn a_urdfs_category_comes_from_partnet_mobilitys_meta_json() {
        let dir = std::env::temp_dir().join(format!("parta-urdf-category-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("mobility.urdf");
        assert_eq!(
            urdf_category(&file),
            Category::StorageFurniture,
            "no meta.json"
        );
        for (model_cat, category) in [
            ("Microwave", Category::Microwave),
            ("StorageFurniture", Category::StorageFurniture),
            ("Refrigerator", Category::Refrigerator),
            ("Dishwasher", Category::Dishwasher),
            ("Table", Category::Table),
            ("Safe", Category::Safe),
            ("Oven", Category::Oven),
            ("Bucket", Category::StorageFurniture),
        ] {
            std::fs::write(
                dir.join("meta.json"),
                format!(r#"{{"model_cat": "{model_cat}", "model_id": "7128"}}"#),
            )
            .unwrap();
            assert_eq!(urdf_category(&file), category, "{model_cat}");
        }
        std::fs::write(dir.join("meta.json"), "not json").unwrap();
        assert_eq!(urdf_category(&file), Category::StorageFurniture);
        let _ = std::fs::remove_dir_all(dir);
    }
}
