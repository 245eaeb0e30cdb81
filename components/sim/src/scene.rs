//! Sim settings and the scene they describe: object, world and camera.

use std::path::PathBuf;

use parta_schemas::topics::MAX_DEPTH_PIXELS;
use parta_world::mesh::AssetAxis;
use parta_world::rng::Rng;
use parta_world::{
    AssetOptions, Camera, Category, Generator, GeneratorConfig, GripperConfig, Intrinsics,
    ObjectSpec, Rotation, Split, Vector, ViewSampler, World, WorldConfig,
};
use serde::{Deserialize, Serialize};

use crate::SimError;

/// Which object to load. Paths are relative to the process's working directory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ObjectSettings {
    /// An object spec saved as JSON (`ObjectSpec::save`).
    pub spec_file: Option<PathBuf>,
    /// A URDF (PartNet-Mobility layout); `link_annotation_gapartnet.json` beside it, if any,
    /// names the part classes. OBJ and STL meshes are read (parta_world::mesh).
    pub urdf_file: Option<PathBuf>,
    /// Directories `package://NAME/...` mesh URIs resolve against, before those of
    /// `ROS_PACKAGE_PATH`.
    pub package_path: Vec<PathBuf>,
    /// Where convex decompositions of URDF meshes are cached (default: the user's cache
    /// directory, `~/.cache/parta/convex`).
    pub decomposition_cache: Option<PathBuf>,
    /// The URDF's up axis (`"+y"` for y-up assets), made the object frame's `+z`.
    pub up_axis: AssetAxis,
    /// The URDF's front axis (where its doors open to), made the object frame's `+x`.
    pub front_axis: AssetAxis,
    /// Uniform scale of the URDF (0.01 for an asset in centimetres).
    pub scale: f32,
    /// Stand the URDF's bounding box on the floor, centred on the object origin.
    pub place_on_floor: bool,
    /// Without a file: the procedural category...
    pub category: Category,
    /// ...its split...
    pub split: Split,
    /// ...and seed. The defaults (storage furniture, train, seed 0) are the embedded default
    /// object.
    pub seed: u64,
    /// Turn of the object about the world's vertical axis (rad): its front looks along this
    /// azimuth instead of +x, and the camera's viewpoint and the gripper's start turn with it
    /// about the world origin, so the scene is the same seen from a world frame turned by
    /// −yaw. Default 0. Perception whose weights read world axes sees it as another scene
    /// (docs/driver-contract.md "Frames and conventions").
    pub yaw: f32,
    /// Where the generated object's doors, drawers and lids start, as fractions of their
    /// range, drawn per joint from the object seed. Default `[0, 0.3]` (closed to ajar, the
    /// episodes' tasks); perception data wants open parts too (`[0, 1]`), since a policy sees
    /// every part it opened.
    pub initial_open: [f32; 2],
}

impl Default for ObjectSettings {
    fn default() -> Self {
        Self {
            spec_file: None,
            urdf_file: None,
            package_path: Vec::new(),
            decomposition_cache: None,
            up_axis: AssetAxis::PosZ,
            front_axis: AssetAxis::PosX,
            scale: 1.0,
            place_on_floor: false,
            category: Category::StorageFurniture,
            split: Split::Train,
            seed: 0,
            yaw: 0.0,
            initial_open: GeneratorConfig::default().initial_open,
        }
    }
}

impl ObjectSettings {
    /// Where a URDF's meshes are found and their decompositions kept: these settings first,
    /// then the environment's ([`AssetOptions::from_env`]).
    pub fn assets(&self) -> AssetOptions {
        let mut assets = AssetOptions {
            up_axis: self.up_axis,
            front_axis: self.front_axis,
            scale: self.scale,
            place_on_floor: self.place_on_floor,
            ..AssetOptions::from_env()
        };
        assets
            .package_path
            .splice(0..0, self.package_path.iter().cloned());
        if let Some(cache) = &self.decomposition_cache {
            assets.decomposition_cache = Some(cache.clone());
        }
        assets
    }
}

/// The depth camera.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraSettings {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Focal length, pixels (default 0.875 × width: about 60° horizontal field of view).
    pub focal: Option<f32>,
    /// Where the viewpoint is sampled, in front of the object (seeded by `SimSettings::seed`).
    pub view: ViewSampler,
    /// Farthest depth reported, m.
    pub max_depth: f32,
    /// Whether the gripper shows in the images.
    pub include_gripper: bool,
}

impl Default for CameraSettings {
    fn default() -> Self {
        Self {
            width: 800,
            height: 800,
            focal: None,
            view: ViewSampler::default(),
            max_depth: 10.0,
            include_gripper: true,
        }
    }
}

impl CameraSettings {
    /// Pinhole intrinsics with the principal point at the image centre.
    pub fn intrinsics(&self) -> Intrinsics {
        let f = self.focal.unwrap_or(0.875 * self.width as f32);
        Intrinsics {
            width: self.width,
            height: self.height,
            fx: f,
            fy: f,
            cx: (self.width as f32 - 1.0) / 2.0,
            cy: (self.height as f32 - 1.0) / 2.0,
        }
    }
}

/// Settings of the sim process (`[node.settings]` of a launch file).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimSettings {
    /// Seeds the camera viewpoint.
    pub seed: u64,
    /// Physics steps per simulated second.
    pub physics_hz: f64,
    /// Camera frames per simulated second.
    pub camera_hz: f64,
    /// Publish `camera/labels` (privileged sim truth) with every depth frame.
    pub publish_labels: bool,
    /// Lockstep: physics steps per received setpoint.
    pub steps_per_setpoint: u32,
    /// Realtime: most steps run at once to catch up after a slow cycle (a render); beyond
    /// that the clock is re-anchored and a deadline miss is reported.
    pub max_catch_up_steps: u32,
    /// Lockstep: while no setpoint arrives, `robot/state` is repeated this often (ms) so late
    /// peers can start.
    pub heartbeat_ms: u64,
    /// Realtime: after this long without a `robot/setpoint` (once one came) the gripper holds
    /// its pose and `health` reports the stop (ms).
    pub setpoint_timeout_ms: u64,
    /// The object.
    pub object: ObjectSettings,
    /// The camera.
    pub camera: CameraSettings,
}

impl Default for SimSettings {
    fn default() -> Self {
        Self {
            seed: 0,
            physics_hz: 240.0,
            camera_hz: 10.0,
            publish_labels: true,
            steps_per_setpoint: 1,
            max_catch_up_steps: 48,
            heartbeat_ms: 100,
            setpoint_timeout_ms: 200,
            object: ObjectSettings::default(),
            camera: CameraSettings::default(),
        }
    }
}

fn invalid(field: &str, message: impl Into<String>) -> SimError {
    SimError::Settings {
        field: field.to_owned(),
        message: message.into(),
    }
}

impl parta_runtime::NodeSettings for SimSettings {
    fn check(&self) -> Result<(), String> {
        self.validate().map_err(|e| e.to_string())
    }
}

impl SimSettings {
    /// Checks every value; the error names the key.
    pub fn validate(&self) -> Result<(), SimError> {
        if !(self.physics_hz.is_finite() && self.physics_hz > 0.0 && self.physics_hz <= 10_000.0) {
            return Err(invalid(
                "physics_hz",
                format!("{} must be in (0, 10000]", self.physics_hz),
            ));
        }
        if !(self.camera_hz.is_finite()
            && self.camera_hz > 0.0
            && self.camera_hz <= self.physics_hz)
        {
            return Err(invalid(
                "camera_hz",
                format!("{} must be in (0, physics_hz]", self.camera_hz),
            ));
        }
        let pixels = self.camera.width as usize * self.camera.height as usize;
        if pixels == 0 || pixels > MAX_DEPTH_PIXELS {
            return Err(invalid(
                "camera.width",
                format!(
                    "{}x{} must be non-empty and at most {MAX_DEPTH_PIXELS} pixels",
                    self.camera.width, self.camera.height
                ),
            ));
        }
        if let Some(f) = self.camera.focal
            && !(f.is_finite() && f > 0.0)
        {
            return Err(invalid("camera.focal", format!("{f} must be > 0")));
        }
        if !(self.camera.max_depth.is_finite() && self.camera.max_depth > 0.0) {
            return Err(invalid("camera.max_depth", "must be > 0"));
        }
        self.camera
            .view
            .validate()
            .map_err(|e| invalid("camera.view", e.to_string()))?;
        if self.object.spec_file.is_some() && self.object.urdf_file.is_some() {
            return Err(invalid("object", "give spec_file or urdf_file, not both"));
        }
        let [lo, hi] = self.object.initial_open;
        if !(lo.is_finite() && hi.is_finite() && 0.0 <= lo && lo <= hi && hi <= 1.0) {
            return Err(invalid(
                "object.initial_open",
                format!("[{lo}, {hi}] must be fractions with 0 ≤ low ≤ high ≤ 1"),
            ));
        }
        if !self.object.yaw.is_finite() {
            return Err(invalid(
                "object.yaw",
                format!("{} must be finite", self.object.yaw),
            ));
        }
        if !(self.object.scale.is_finite() && self.object.scale > 0.0) {
            return Err(invalid(
                "object.scale",
                format!("{} must be finite and > 0", self.object.scale),
            ));
        }
        self.object
            .assets()
            .orientation()
            .map_err(|reason| invalid("object.front_axis", reason))?;
        if self.setpoint_timeout_ms == 0 {
            return Err(invalid("setpoint_timeout_ms", "must be at least 1"));
        }
        if self.steps_per_setpoint == 0 {
            return Err(invalid("steps_per_setpoint", "must be at least 1"));
        }
        Ok(())
    }
}

/// What the sim simulates and how it looks at it.
pub struct Scene {
    /// The physics world with the object and the gripper.
    pub world: World,
    /// The depth camera, posed.
    pub camera: Camera,
    /// The object's spec (None for URDF objects).
    pub spec: Option<ObjectSpec>,
    /// A name for logs.
    pub object_name: String,
}

impl Scene {
    /// Builds the object, the world and the camera that `settings` describe.
    pub fn build(settings: &SimSettings) -> Result<Scene, SimError> {
        settings.validate()?;
        let object = &settings.object;
        let turn = Rotation::from_rotation_z(object.yaw);
        let mut gripper = GripperConfig::default();
        gripper.initial_position = (turn * Vector::from_array(gripper.initial_position)).to_array();
        gripper.initial_orientation =
            (turn * Rotation::from_array(gripper.initial_orientation)).to_array();
        let world_config = WorldConfig {
            dt: (1.0 / settings.physics_hz) as f32,
            object_yaw: object.yaw,
            gripper,
            ..WorldConfig::default()
        };
        let (world, spec, object_name) = match (&object.spec_file, &object.urdf_file) {
            (Some(path), _) => {
                let spec = ObjectSpec::load(path)?;
                let name = spec.name.clone();
                (World::from_spec(&spec, world_config)?, Some(spec), name)
            }
            (None, Some(path)) => (
                World::from_urdf_with(path, world_config, &object.assets())?,
                None,
                path.display().to_string(),
            ),
            (None, None) => {
                let generator = Generator::new(GeneratorConfig {
                    initial_open: object.initial_open,
                    ..GeneratorConfig::default()
                })?;
                let spec = generator.generate(object.category, object.split, object.seed);
                let name = spec.name.clone();
                (World::from_spec(&spec, world_config)?, Some(spec), name)
            }
        };
        let pose = settings
            .camera
            .view
            .sample(&mut Rng::new_mixed(settings.seed), &world);
        let mut camera = Camera::new(settings.camera.intrinsics(), pose);
        camera.max_depth = settings.camera.max_depth;
        camera.include_gripper = settings.camera.include_gripper;
        Ok(Scene {
            world,
            camera,
            spec,
            object_name,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_scene_builds_with_actionable_parts() {
        let scene = Scene::build(&SimSettings::default()).expect("default scene");
        assert!(
            scene
                .world
                .annotations()
                .iter()
                .any(|a| a.joint.is_some() && a.class.is_actionable())
        );
        assert_eq!(scene.camera.intrinsics.width, 800);
    }

    #[test]
    fn urdf_placement_settings_parse_and_are_checked() {
        let settings: SimSettings = parta_runtime::settings::parse_settings(
            "[object]\nurdf_file = \"a.urdf\"\nup_axis = \"+y\"\nfront_axis = \"-z\"\nscale = 0.01\nplace_on_floor = true\npackage_path = [\"/opt/pkgs\"]\n",
        )
        .expect("placement settings");
        let assets = settings.object.assets();
        assert_eq!(assets.up_axis, AssetAxis::PosY);
        assert_eq!(assets.front_axis, AssetAxis::NegZ);
        assert_eq!(assets.scale, 0.01);
        assert!(assets.place_on_floor);
        assert_eq!(assets.package_path[0], PathBuf::from("/opt/pkgs"));
        settings.validate().expect("valid");
        for (object, key) in [
            (
                ObjectSettings {
                    scale: 0.0,
                    ..Default::default()
                },
                "object.scale",
            ),
            (
                ObjectSettings {
                    up_axis: AssetAxis::PosX,
                    ..Default::default()
                },
                "object.front_axis",
            ),
        ] {
            let err = SimSettings {
                object,
                ..Default::default()
            }
            .validate()
            .expect_err(key)
            .to_string();
            assert!(err.contains(key), "{key}: {err}");
        }
    }

    #[test]
    fn bad_settings_name_their_key() {
        let cases: [(&str, SimSettings); 4] = [
            (
                "physics_hz",
                SimSettings {
                    physics_hz: 0.0,
                    ..Default::default()
                },
            ),
            (
                "camera_hz",
                SimSettings {
                    camera_hz: 1000.0,
                    ..Default::default()
                },
            ),
            (
                "camera.width",
                SimSettings {
                    camera: CameraSettings {
                        width: 0,
                        ..Default::default()
                    },
                    ..Default::default()
                },
            ),
            (
                "object",
                SimSettings {
                    object: ObjectSettings {
                        spec_file: Some("a.json".into()),
                        urdf_file: Some("b.urdf".into()),
                        ..Default::default()
                    },
                    ..Default::default()
                },
            ),
        ];
        for (field, settings) in cases {
            let err = settings.validate().expect_err(field).to_string();
            assert!(err.starts_with(&format!("settings.{field}:")), "{err}");
        }
    }

    #[test]
    fn a_turned_object_is_the_same_scene_seen_from_a_turned_world() {
        let yaw = 1.2;
        let build = |yaw| {
            let settings = SimSettings {
                object: ObjectSettings {
                    yaw,
                    ..Default::default()
                },
                ..Default::default()
            };
            Scene::build(&settings).expect("scene")
        };
        let (base, turned) = (build(0.0), build(yaw));
        // Unturned, the viewpoint is drawn as it always was, bit for bit.
        let (lo, hi) = base.world.object_bounds();
        let before = ViewSampler::default().sample_around(
            &mut Rng::new_mixed(SimSettings::default().seed),
            0.5 * (lo + hi),
            0.0,
            0.5 * (hi - lo).length(),
        );
        assert_eq!(before.translation, base.camera.pose.translation);
        assert_eq!(before.rotation, base.camera.pose.rotation);
        let turn = Rotation::from_rotation_z(yaw);
        for (what, a, b) in [
            ("camera", base.camera.pose, turned.camera.pose),
            (
                "gripper",
                base.world.gripper_state().pose,
                turned.world.gripper_state().pose,
            ),
        ] {
            let gap = (turn * a.translation - b.translation).length();
            assert!(gap < 1e-4, "{what}: {gap} m");
            let angle = (turn * a.rotation).angle_between(b.rotation);
            assert!(angle < 1e-3, "{what}: {angle} rad");
        }
        // The same picture, depth and labels.
        let render = |scene: &Scene| {
            let k = scene.camera.intrinsics;
            let n = k.width as usize * k.height as usize;
            let (mut depth, mut labels) = (vec![0f32; n], vec![0u16; n]);
            scene
                .camera
                .render_into(&scene.world, &mut depth, &mut labels);
            (depth, labels)
        };
        let ((d0, l0), (d1, l1)) = (render(&base), render(&turned));
        // Within 5 m: the floor runs out to the 10 m cutoff, where a grazing ray's rounding
        // decides whether it returns at all.
        let near = |d: f32| d > 0.0 && d < 5.0;
        let seen = d0.iter().filter(|d| near(**d)).count();
        assert!(seen > d0.len() / 10, "the scene fills the image: {seen}");
        let differ = (0..d0.len())
            .filter(|&i| {
                (near(d0[i]) || near(d1[i]))
                    && (!(near(d0[i]) && near(d1[i]))
                        || (d0[i] - d1[i]).abs() > 1e-3
                        || l0[i] != l1[i])
            })
            .count();
        // Rays that graze an edge may land on either side of it under the turned rounding.
        assert!(differ * 1000 < seen, "{differ} of {seen} pixels differ");
        let bad = SimSettings {
            object: ObjectSettings {
                yaw: f32::INFINITY,
                ..Default::default()
            },
            ..Default::default()
        };
        let err = bad.validate().expect_err("infinite yaw").to_string();
        assert!(err.starts_with("settings.object.yaw:"), "{err}");
    }

    #[test]
    fn initial_open_sets_where_the_generated_parts_start() {
        let fractions = |initial_open: [f32; 2]| -> Vec<f32> {
            let settings = SimSettings {
                object: ObjectSettings {
                    category: Category::Refrigerator,
                    initial_open,
                    ..Default::default()
                },
                ..Default::default()
            };
            let scene = Scene::build(&settings).expect("scene");
            scene
                .world
                .annotations()
                .iter()
                .filter(|a| a.joint.is_some())
                .filter_map(|a| scene.world.part_open_fraction(a.id))
                .collect()
        };
        let open = fractions([0.7, 0.7]);
        assert!(!open.is_empty());
        for f in &open {
            assert!((f - 0.7).abs() < 0.02, "{open:?}");
        }
        assert!(fractions([0.0, 0.0]).iter().all(|f| f.abs() < 0.02));
        assert_eq!(
            ObjectSettings::default().initial_open,
            GeneratorConfig::default().initial_open
        );
        for bad in [[0.5, 0.2], [-0.1, 0.3], [0.0, 1.5], [f32::NAN, 0.3]] {
            let err = SimSettings {
                object: ObjectSettings {
                    initial_open: bad,
                    ..Default::default()
                },
                ..Default::default()
            }
            .validate()
            .expect_err("out of range")
            .to_string();
            assert!(err.contains("object.initial_open"), "{bad:?}: {err}");
        }
    }

    #[test]
    fn missing_spec_file_is_an_error_naming_it() {
        let settings = SimSettings {
            object: ObjectSettings {
                spec_file: Some("/no/such/object.json".into()),
                ..Default::default()
            },
            ..Default::default()
        };
        let Err(err) = Scene::build(&settings) else {
            panic!("a missing spec file must not build");
        };
        assert!(err.to_string().contains("/no/such/object.json"), "{err}");
    }
}
