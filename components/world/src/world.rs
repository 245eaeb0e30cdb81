//! The rapier3d scene: one articulated object, a floor and a flying two-finger gripper.
//!
//! # Frames
//! - **World frame**: `z` up, metres; the floor's top face is `z = 0`. The object frame is
//!   placed at [`WorldConfig::object_position`], turned by [`WorldConfig::object_yaw`] about `z`.
//! - **Gripper (TCP) frame**: origin midway between the two finger pads' centres; `+z` is the
//!   approach direction (from the palm towards the finger tips), `+y` points from the centre to
//!   the left finger (the closing axis), `x = y × z`. It follows the Franka hand's convention.
//!
//! # Control
//! [`World::set_gripper_target`] sets a TCP pose setpoint (world) and a finger opening (m);
//! [`World::step`] advances by [`WorldConfig::dt`]. The palm is a dynamic body held by a
//! force-capped spring to a kinematic anchor that jumps to the setpoint every step (so pushing
//! into the object stays bounded); fingers are force-capped prismatic motors (≈ 35 N grip).
//!
//! ```
//! use parta_world::{Category, Generator, GeneratorConfig, Split, World, WorldConfig};
//! let spec = Generator::new(GeneratorConfig::default())
//!     .unwrap()
//!     .generate(Category::StorageFurniture, Split::Train, 1);
//! let mut world = World::from_spec(&spec, WorldConfig::default()).unwrap();
//! let pose = world.gripper_state().pose;
//! world.set_gripper_target(pose, 0.08);
//! world.step();
//! assert_eq!(world.joint_positions().len(), spec.links.len());
//! ```

use std::path::Path;

use rapier3d::math::{Mat3, Pose, Rotation, Vector};
use rapier3d::prelude::{
    ColliderBuilder, ColliderHandle, GenericJoint, GenericJointBuilder, ImpulseJointHandle,
    JointAxesMask, JointAxis, MotorModel, PhysicsWorld, RigidBodyBuilder, RigidBodyHandle,
    SharedShape,
};
use serde::{Deserialize, Serialize};

use crate::error::{Result, WorldError, config_err};
use crate::mesh::AssetOptions;
use crate::spec::{
    Axis, CanonicalFrame, GRIPPER_LABEL, JointAnnotation, JointKind, ObjectSpec, PartAnnotation,
    ShapeSpec,
};

/// Settings of the gripper; defaults (measured in `notes/rapier-grasping.md`) in one place.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GripperConfig {
    /// Palm half sizes along the gripper's x, y, z (m).
    pub palm_half_extents: [f32; 3],
    /// Finger pad half sizes along the gripper's x, y, z (m).
    pub pad_half_extents: [f32; 3],
    /// Largest distance between the pads' inner faces (m).
    pub max_opening: f32,
    /// Extra travel of each finger beyond half the opening, to reach off-centre handles (m).
    pub travel_margin: f32,
    /// Palm mass (kg).
    pub palm_mass: f32,
    /// Mass of each finger (kg).
    pub finger_mass: f32,
    /// Force cap of each finger's motor: the grip force (N).
    pub finger_max_force: f32,
    /// Finger speed limit (m/s).
    pub finger_speed: f32,
    /// Proportional gain from finger position error to finger speed (1/s).
    pub finger_gain: f32,
    /// Velocity gain of the finger motors (N·s/m).
    pub finger_motor_factor: f32,
    /// Stiffness of the palm-to-anchor spring (N/m).
    pub spring_stiffness: f32,
    /// Damping of the palm-to-anchor spring (N·s/m).
    pub spring_damping: f32,
    /// Force cap of the palm-to-anchor spring (N).
    pub spring_max_force: f32,
    /// Friction coefficient of the pads and palm.
    pub friction: f32,
    /// Initial TCP position (world, m).
    pub initial_position: [f32; 3],
    /// Initial TCP orientation (world), quaternion `[x, y, z, w]`.
    pub initial_orientation: [f32; 4],
}

impl Default for GripperConfig {
    fn default() -> Self {
        let s = std::f32::consts::FRAC_1_SQRT_2;
        Self {
            palm_half_extents: [0.03, 0.1, 0.02],
            pad_half_extents: [0.01, 0.01, 0.025],
            max_opening: 0.08,
            travel_margin: 0.005,
            palm_mass: 0.7,
            finger_mass: 0.15,
            finger_max_force: 35.0,
            finger_speed: 0.2,
            finger_gain: 20.0,
            finger_motor_factor: 5.0e3,
            spring_stiffness: 3000.0,
            spring_damping: 100.0,
            spring_max_force: 150.0,
            friction: 1.5,
            initial_position: [1.5, 0.0, 1.2],
            // Approach along world -x (towards the front of an object at the origin).
            initial_orientation: [0.0, -s, 0.0, s],
        }
    }
}

/// Settings of a world; defaults in one place ([`WorldConfig::default`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WorldConfig {
    /// Time step (s).
    pub dt: f32,
    /// Solver iterations per step.
    pub solver_iterations: usize,
    /// Contact stiffness as a natural frequency (Hz); rapier's default 30 lets pads sink.
    pub contact_natural_frequency: f32,
    /// Gravity (world, m/s²). Gripper bodies and moving object links ignore it (the joint
    /// friction holds parts where they are left, like sprung hinges).
    pub gravity: [f32; 3],
    /// Whether a floor (label 0) is added under the object.
    pub floor: bool,
    /// Friction coefficient of the object's colliders.
    pub part_friction: f32,
    /// Velocity gain of the joint-friction motors (N·s/m or N·m·s/rad).
    pub joint_friction_factor: f32,
    /// Object frame origin (world, m).
    pub object_position: [f32; 3],
    /// Object frame rotation about world `z` (rad).
    pub object_yaw: f32,
    /// Joint friction of URDF joints without `<dynamics friction>` (N or N·m).
    pub urdf_default_friction: f32,
    /// The gripper.
    pub gripper: GripperConfig,
}

impl Default for WorldConfig {
    fn default() -> Self {
        Self {
            dt: 1.0 / 240.0,
            solver_iterations: 4,
            contact_natural_frequency: 120.0,
            gravity: [0.0, 0.0, -9.81],
            floor: true,
            part_friction: 1.5,
            joint_friction_factor: 1.0e3,
            object_position: [0.0, 0.0, 0.0],
            object_yaw: 0.0,
            urdf_default_friction: 0.5,
            gripper: GripperConfig::default(),
        }
    }
}

impl WorldConfig {
    /// Checks every field; the error names the offending one.
    pub fn validate(&self) -> Result<()> {
        let pos = |name: &str, v: f32| -> Result<()> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(config_err(name, format!("{v} must be positive")))
            }
        };
        pos("dt", self.dt)?;
        if self.solver_iterations == 0 {
            return Err(config_err("solver_iterations", "must be ≥ 1"));
        }
        pos("contact_natural_frequency", self.contact_natural_frequency)?;
        pos("joint_friction_factor", self.joint_friction_factor)?;
        if !(self.part_friction.is_finite() && self.part_friction >= 0.0) {
            return Err(config_err("part_friction", "must be ≥ 0"));
        }
        let g = &self.gripper;
        for (i, v) in g.palm_half_extents.iter().enumerate() {
            pos(&format!("gripper.palm_half_extents[{i}]"), *v)?;
        }
        for (i, v) in g.pad_half_extents.iter().enumerate() {
            pos(&format!("gripper.pad_half_extents[{i}]"), *v)?;
        }
        pos("gripper.max_opening", g.max_opening)?;
        pos("gripper.palm_mass", g.palm_mass)?;
        pos("gripper.finger_mass", g.finger_mass)?;
        pos("gripper.finger_max_force", g.finger_max_force)?;
        pos("gripper.finger_speed", g.finger_speed)?;
        pos("gripper.finger_gain", g.finger_gain)?;
        pos("gripper.finger_motor_factor", g.finger_motor_factor)?;
        pos("gripper.spring_stiffness", g.spring_stiffness)?;
        pos("gripper.spring_max_force", g.spring_max_force)?;
        if g.palm_half_extents[1] < 0.5 * g.max_opening + 2.0 * g.pad_half_extents[1] {
            return Err(config_err(
                "gripper.palm_half_extents[1]",
                "the palm must be wider than the open fingers",
            ));
        }
        let q = g.initial_orientation;
        let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
        if !(n.is_finite() && (n - 1.0).abs() < 1e-3) {
            return Err(config_err(
                "gripper.initial_orientation",
                "not a unit quaternion",
            ));
        }
        Ok(())
    }

    /// The object frame's pose in the world.
    pub fn object_pose(&self) -> Pose {
        Pose::from_parts(
            Vector::from_array(self.object_position),
            Rotation::from_rotation_z(self.object_yaw),
        )
    }
}

/// Which body of the gripper.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GripperLink {
    /// The palm.
    Palm,
    /// The finger on the gripper's `+y` side.
    LeftFinger,
    /// The finger on the gripper's `-y` side.
    RightFinger,
}

/// A contact between a gripper body and the scene.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GripperContact {
    /// The gripper body touching.
    pub gripper_link: GripperLink,
    /// Label of the touched collider: an object part id, or 0 for the floor.
    pub part_id: u16,
    /// Deepest penetration (m, ≥ 0).
    pub depth: f32,
}

/// The gripper's measured state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GripperState {
    /// Current TCP pose (world).
    pub pose: Pose,
    /// The TCP setpoint (world).
    pub target_pose: Pose,
    /// Distance between the pads' inner faces (m).
    pub finger_width: f32,
    /// Setpoint of the finger width (m).
    pub target_width: f32,
    /// Each finger's travel from the centre line, `[left, right]` (m).
    pub finger_positions: [f32; 2],
    /// Linear velocity of the palm (world, m/s).
    pub linear_velocity: Vector,
    /// Angular velocity of the palm (world, rad/s).
    pub angular_velocity: Vector,
}

#[derive(Clone, Debug)]
pub(crate) struct JointRt {
    pub handle: ImpulseJointHandle,
    pub kind: JointKind,
    pub limits: [f32; 2],
}

#[derive(Clone, Debug)]
pub(crate) struct LinkRt {
    pub name: String,
    pub body: RigidBodyHandle,
    /// Body pose at rest (all joints at 0), world.
    pub rest_pose: Pose,
    pub joint: Option<JointRt>,
}

struct GripperRt {
    anchor: RigidBodyHandle,
    palm: RigidBodyHandle,
    fingers: [RigidBodyHandle; 2],
    finger_joints: [ImpulseJointHandle; 2],
    colliders: [ColliderHandle; 3],
    /// TCP in the palm's frame.
    palm_to_tcp: Pose,
    target_pose: Pose,
    target_width: f32,
}

/// Two colliders of the object (or the object and the floor) that overlap
/// ([`World::object_penetrations`]).
#[derive(Clone, Debug, PartialEq)]
pub struct Penetration {
    /// Part id (label) of the first collider; 0 is the floor.
    pub part_a: u16,
    /// Its link, `None` for the floor.
    pub link_a: Option<usize>,
    /// Part id (label) of the second collider.
    pub part_b: u16,
    /// Its link, `None` for the floor.
    pub link_b: Option<usize>,
    /// How deep they overlap (m, > 0).
    pub depth: f32,
}

/// A simulated scene: one articulated object, an optional floor, the gripper.
pub struct World {
    config: WorldConfig,
    phys: PhysicsWorld,
    object_pose: Pose,
    links: Vec<LinkRt>,
    annotations: Vec<PartAnnotation>,
    gripper: GripperRt,
    time: f64,
}

/// The motion of a joint's frame 2 relative to frame 1 for joint position `q` (free axis x).
pub(crate) fn joint_motion(kind: JointKind, q: f32) -> Pose {
    match kind {
        JointKind::Revolute => Pose::from_rotation(Rotation::from_rotation_x(q)),
        JointKind::Prismatic => Pose::from_translation(Vector::new(q, 0.0, 0.0)),
    }
}

/// Joint position from the world poses of the two joint frames.
pub(crate) fn joint_coordinate(kind: JointKind, f1: &Pose, f2: &Pose) -> f32 {
    let rel = f1.inv_mul(f2);
    match kind {
        JointKind::Prismatic => rel.translation.x,
        JointKind::Revolute => {
            let q = rel.rotation;
            let mut a = 2.0 * q.x.atan2(q.w);
            if a > std::f32::consts::PI {
                a -= 2.0 * std::f32::consts::PI;
            } else if a < -std::f32::consts::PI {
                a += 2.0 * std::f32::consts::PI;
            }
            a
        }
    }
}

fn shape_of(s: &ShapeSpec) -> (SharedShape, Pose) {
    match *s {
        ShapeSpec::Box {
            center,
            half_extents,
        } => (
            SharedShape::cuboid(half_extents[0], half_extents[1], half_extents[2]),
            Pose::from_translation(Vector::from_array(center)),
        ),
        ShapeSpec::Cylinder {
            center,
            axis,
            half_height,
            radius,
        } => {
            // parry cylinders run along local y.
            let rot = match axis {
                Axis::X => Rotation::from_rotation_z(-std::f32::consts::FRAC_PI_2),
                Axis::Y => Rotation::IDENTITY,
                Axis::Z => Rotation::from_rotation_x(std::f32::consts::FRAC_PI_2),
            };
            (
                SharedShape::cylinder(half_height, radius),
                Pose::from_parts(Vector::from_array(center), rot),
            )
        }
    }
}

fn shape_volume(s: &ShapeSpec) -> f32 {
    match *s {
        ShapeSpec::Box { half_extents, .. } => {
            8.0 * half_extents[0] * half_extents[1] * half_extents[2]
        }
        ShapeSpec::Cylinder {
            half_height,
            radius,
            ..
        } => 2.0 * half_height * std::f32::consts::PI * radius * radius,
    }
}

fn physics_world(config: &WorldConfig) -> PhysicsWorld {
    let mut phys = PhysicsWorld::new();
    phys.gravity = Vector::from_array(config.gravity);
    let ip = &mut phys.integration_parameters;
    ip.dt = config.dt;
    ip.num_solver_iterations = config.solver_iterations;
    ip.contact_recycling = false;
    ip.contact_softness.natural_frequency = config.contact_natural_frequency;
    ip.friction_in_bias_pass = true;
    phys
}

impl World {
    /// Builds the world for a procedural (or hand-written) object spec.
    pub fn from_spec(spec: &ObjectSpec, config: WorldConfig) -> Result<Self> {
        config.validate()?;
        spec.validate()?;
        let mut phys = physics_world(&config);
        let object_pose = config.object_pose();
        let mut links: Vec<LinkRt> = Vec::with_capacity(spec.links.len());
        for link in &spec.links {
            let builder = if link.joint.is_none() {
                RigidBodyBuilder::fixed()
            } else {
                RigidBodyBuilder::dynamic()
                    .gravity_scale(0.0)
                    .can_sleep(false)
                    .angular_damping(0.5)
                    .linear_damping(0.5)
            };
            let body = phys.insert_body(builder.pose(object_pose));
            let volume: f32 = link
                .parts
                .iter()
                .flat_map(|p| p.shapes.iter())
                .map(shape_volume)
                .sum();
            let density = link.mass / volume.max(1e-9);
            for part in &link.parts {
                for s in &part.shapes {
                    let (shape, pose) = shape_of(s);
                    let co = ColliderBuilder::new(shape)
                        .position(pose)
                        .density(density)
                        .friction(config.part_friction)
                        .user_data(part.id as u128);
                    phys.insert_collider(co, Some(body));
                }
            }
            let joint = match &link.joint {
                None => None,
                Some(j) => {
                    let frame = Pose::from_parts(
                        Vector::from_array(j.origin),
                        Rotation::from_rotation_arc(
                            Vector::X,
                            Vector::from_array(j.axis).normalize(),
                        ),
                    );
                    let (locked, axis) = match j.kind {
                        JointKind::Revolute => {
                            (JointAxesMask::LOCKED_REVOLUTE_AXES, JointAxis::AngX)
                        }
                        JointKind::Prismatic => {
                            (JointAxesMask::LOCKED_PRISMATIC_AXES, JointAxis::LinX)
                        }
                    };
                    let data: GenericJoint = GenericJointBuilder::new(locked)
                        .local_frame1(frame)
                        .local_frame2(frame)
                        .limits(axis, j.limits)
                        .contacts_enabled(false)
                        .motor_model(axis, MotorModel::ForceBased)
                        .motor_velocity(axis, 0.0, config.joint_friction_factor)
                        .motor_max_force(axis, j.friction)
                        .build();
                    let parent = links[j.parent].body;
                    let handle = phys.insert_impulse_joint(parent, body, data);
                    Some(JointRt {
                        handle,
                        kind: j.kind,
                        limits: j.limits,
                    })
                }
            };
            links.push(LinkRt {
                name: link.name.clone(),
                body,
                rest_pose: object_pose,
                joint,
            });
        }
        let annotations = spec.annotations();
        let mut world = Self::finish(config, phys, object_pose, links, annotations)?;
        for (li, link) in spec.links.iter().enumerate() {
            if let Some(j) = &link.joint
                && j.initial != 0.0
            {
                world.set_joint_position(li, j.initial)?;
            }
        }
        world.refresh();
        Ok(world)
    }

    /// Loads a URDF object (PartNet-Mobility / GAPartNet layout), its meshes found and cached
    /// as [`AssetOptions::from_env`] says (`ROS_PACKAGE_PATH`, the user's cache directory).
    ///
    /// See [`crate::urdf`] for how links become parts and where classes come from.
    pub fn from_urdf(path: impl AsRef<Path>, config: WorldConfig) -> Result<Self> {
        Self::from_urdf_with(path, config, &AssetOptions::from_env())
    }

    /// [`World::from_urdf`] with the mesh search path and cache given.
    pub fn from_urdf_with(
        path: impl AsRef<Path>,
        config: WorldConfig,
        assets: &AssetOptions,
    ) -> Result<Self> {
        config.validate()?;
        let mut phys = physics_world(&config);
        let object_pose = config.object_pose();
        let (links, annotations) =
            crate::urdf::insert_urdf(path.as_ref(), &config, assets, &mut phys)?;
        let mut world = Self::finish(config, phys, object_pose, links, annotations)?;
        for i in 0..world.annotations.len() {
            let joint = world.link_joint(world.annotations[i].link);
            world.annotations[i].joint = joint;
        }
        // A joint whose range excludes 0 starts at its nearest end, not outside it.
        for link in 0..world.links.len() {
            if let Some(j) = &world.links[link].joint
                && !(j.limits[0] <= 0.0 && 0.0 <= j.limits[1])
            {
                let start = 0.0f32.clamp(j.limits[0], j.limits[1]);
                world.set_joint_position(link, start)?;
            }
        }
        world.refresh();
        Ok(world)
    }

    fn finish(
        config: WorldConfig,
        mut phys: PhysicsWorld,
        object_pose: Pose,
        links: Vec<LinkRt>,
        annotations: Vec<PartAnnotation>,
    ) -> Result<Self> {
        if config.floor {
            let floor = phys.insert_body(RigidBodyBuilder::fixed());
            phys.insert_collider(
                ColliderBuilder::cuboid(10.0, 10.0, 0.05)
                    .translation(Vector::new(0.0, 0.0, -0.05))
                    .friction(config.part_friction)
                    .user_data(0),
                Some(floor),
            );
        }
        let gripper = build_gripper(&config.gripper, &mut phys);
        Ok(Self {
            config,
            phys,
            object_pose,
            links,
            annotations,
            gripper,
            time: 0.0,
        })
    }

    /// Nothing to refresh after teleports: the camera reads body poses directly, and contacts
    /// update on the next step. (Do not call `PhysicsWorld::detect_collisions` here: in rapier
    /// 0.36.1, calling it before the first step leaves new dynamic bodies out of the active
    /// set, so they never move.)
    fn refresh(&mut self) {}

    /// The configuration the world was built with.
    pub fn config(&self) -> &WorldConfig {
        &self.config
    }

    /// The object frame's pose in the world.
    pub fn object_pose(&self) -> Pose {
        self.object_pose
    }

    /// Simulated time since construction (s).
    pub fn time(&self) -> f64 {
        self.time
    }

    /// The annotation of every part (object frame at rest), in link order.
    pub fn annotations(&self) -> &[PartAnnotation] {
        &self.annotations
    }

    /// The annotation of a part by id.
    pub fn annotation(&self, part_id: u16) -> Option<&PartAnnotation> {
        self.annotations.iter().find(|a| a.id == part_id)
    }

    /// Number of links (the base is link 0 for procedural objects).
    pub fn link_count(&self) -> usize {
        self.links.len()
    }

    /// Name of a link.
    pub fn link_name(&self, link: usize) -> Option<&str> {
        self.links.get(link).map(|l| l.name.as_str())
    }

    /// The link's joint annotation in the object frame at rest (`None` for fixed links).
    pub fn link_joint(&self, link: usize) -> Option<JointAnnotation> {
        let l = self.links.get(link)?;
        let j = l.joint.as_ref()?;
        let joint = self.phys.impulse_joints.get(j.handle)?;
        let b1 = self.phys.bodies.get(joint.body1())?;
        // Frame 1 in the world at rest: the parent's rest pose times the local frame.
        let parent_rest = self
            .links
            .iter()
            .find(|p| p.body == joint.body1())
            .map(|p| p.rest_pose)
            .unwrap_or(*b1.position());
        let f1 = self
            .object_pose
            .inv_mul(&(parent_rest * joint.data.local_frame1));
        let axis = f1.rotation * Vector::X;
        Some(JointAnnotation {
            kind: j.kind,
            origin: f1.translation.to_array(),
            axis: axis.to_array(),
            limits: j.limits,
        })
    }

    /// Current position of every link's joint (m or rad), in link order; 0 for fixed links.
    pub fn joint_positions(&self) -> Vec<f32> {
        (0..self.links.len())
            .map(|i| self.joint_position(i).unwrap_or(0.0))
            .collect()
    }

    /// Current position of a link's joint (m or rad); `None` for fixed or unknown links.
    pub fn joint_position(&self, link: usize) -> Option<f32> {
        let j = self.links.get(link)?.joint.as_ref()?;
        let joint = self.phys.impulse_joints.get(j.handle)?;
        let b1 = self.phys.bodies.get(joint.body1())?;
        let b2 = self.phys.bodies.get(joint.body2())?;
        let f1 = b1.position() * joint.data.local_frame1;
        let f2 = b2.position() * joint.data.local_frame2;
        Some(joint_coordinate(j.kind, &f1, &f2))
    }

    /// The joint position of the link a part belongs to (m or rad); `None` for fixed parts.
    pub fn part_joint_position(&self, part_id: u16) -> Option<f32> {
        self.joint_position(self.annotation(part_id)?.link)
    }

    /// How open a part's joint is, in `[0, 1]` of its range; `None` for fixed parts.
    pub fn part_open_fraction(&self, part_id: u16) -> Option<f32> {
        let a = self.annotation(part_id)?;
        let j = self.links.get(a.link)?.joint.as_ref()?;
        let q = self.joint_position(a.link)?;
        let span = j.limits[1] - j.limits[0];
        Some(if span > 0.0 {
            ((q - j.limits[0]) / span).clamp(0.0, 1.0)
        } else {
            0.0
        })
    }

    /// Teleports a link to joint position `q` (m or rad, clamped to the limits), at rest.
    ///
    /// Links further down the chain are not moved; procedural objects have none.
    pub fn set_joint_position(&mut self, link: usize, q: f32) -> Result<()> {
        let unknown = WorldError::Unknown {
            what: "jointed link",
            index: link,
        };
        let l = self.links.get(link).ok_or(unknown)?;
        let Some(j) = l.joint.as_ref() else {
            return Err(WorldError::Unknown {
                what: "jointed link",
                index: link,
            });
        };
        let q = q.clamp(j.limits[0], j.limits[1]);
        let Some(joint) = self.phys.impulse_joints.get(j.handle) else {
            return Err(WorldError::Unknown {
                what: "joint of link",
                index: link,
            });
        };
        let (b1, f1, f2) = (
            joint.body1(),
            joint.data.local_frame1,
            joint.data.local_frame2,
        );
        let kind = j.kind;
        let body = l.body;
        let p1 = *self.phys.bodies[b1].position();
        let pose = p1 * f1 * joint_motion(kind, q) * f2.inverse();
        let Some(old) = self.phys.bodies.get(body).map(|rb| *rb.position()) else {
            return Ok(());
        };
        // Whatever hangs on the link (a knob on a door, a handle on a fixed joint) moves with it.
        let moved = pose * old.inverse();
        for handle in std::iter::once(body).chain(self.descendants(body)) {
            if let Some(rb) = self.phys.bodies.get_mut(handle) {
                let to = if handle == body {
                    pose
                } else {
                    moved * *rb.position()
                };
                rb.set_position(to, true);
                rb.set_linvel(Vector::ZERO, true);
                rb.set_angvel(Vector::ZERO, true);
            }
        }
        self.refresh();
        Ok(())
    }

    /// Whether link `other` is `link` or hangs from it through fixed joints only, so it moves
    /// as one body with it (a handle welded to its door: GAPartNet's layout).
    pub fn moves_with(&self, other: usize, link: usize) -> bool {
        let (Some(l), Some(o)) = (self.links.get(link), self.links.get(other)) else {
            return false;
        };
        if other == link {
            return true;
        }
        let mut frontier = vec![l.body];
        let mut seen = Vec::new();
        while let Some(parent) = frontier.pop() {
            for (_, joint) in self.phys.impulse_joints.iter() {
                let child = joint.body2();
                if joint.body1() != parent || seen.contains(&child) {
                    continue;
                }
                seen.push(child);
                let fixed = self
                    .links
                    .iter()
                    .find(|k| k.body == child)
                    .is_some_and(|k| k.joint.is_none());
                if !fixed {
                    continue;
                }
                if child == o.body {
                    return true;
                }
                frontier.push(child);
            }
        }
        false
    }

    /// The bodies joined below `body` (children, their children, ...), through every joint.
    fn descendants(&self, body: RigidBodyHandle) -> Vec<RigidBodyHandle> {
        let mut found = Vec::new();
        let mut frontier = vec![body];
        while let Some(parent) = frontier.pop() {
            for (_, joint) in self.phys.impulse_joints.iter() {
                let child = joint.body2();
                if joint.body1() == parent && child != body && !found.contains(&child) {
                    found.push(child);
                    frontier.push(child);
                }
            }
        }
        found
    }

    /// The current world pose of a part's canonical frame (rotation columns = canonical axes),
    /// with the frame itself; `None` for unknown ids.
    pub fn part_frame_world(&self, part_id: u16) -> Option<(Pose, CanonicalFrame)> {
        let a = self.annotation(part_id)?;
        let l = self.links.get(a.link)?;
        let body = self.phys.bodies.get(l.body)?;
        let moved = body.position() * l.rest_pose.inverse();
        let ax = a.frame.axes;
        let rot = Rotation::from_mat3(&Mat3::from_cols(
            Vector::from_array(ax[0]),
            Vector::from_array(ax[1]),
            Vector::from_array(ax[2]),
        ));
        let local = Pose::from_parts(Vector::from_array(a.frame.center), rot);
        Some((moved * self.object_pose * local, a.frame.clone()))
    }

    /// Sets the gripper's TCP pose setpoint (world) and finger opening (m, clamped to
    /// `[0, max_opening]`); they hold until changed.
    pub fn set_gripper_target(&mut self, pose: Pose, finger_width: f32) {
        self.gripper.target_pose = pose;
        self.gripper.target_width = finger_width.clamp(0.0, self.config.gripper.max_opening);
    }

    /// Teleports the gripper to a TCP pose (world) with fingers at `finger_width` (m), at rest,
    /// and makes that the setpoint; for resetting trials without simulating the approach.
    pub fn reset_gripper(&mut self, pose: Pose, finger_width: f32) {
        self.set_gripper_target(pose, finger_width);
        let g = &self.gripper;
        let cfg = &self.config.gripper;
        let palm_pose = pose * g.palm_to_tcp.inverse();
        let half = 0.5 * self.gripper.target_width;
        let tcp_z = g.palm_to_tcp.translation.z;
        let fy = cfg.pad_half_extents[1];
        let poses = [
            (g.anchor, palm_pose),
            (g.palm, palm_pose),
            (
                g.fingers[0],
                palm_pose * Pose::from_translation(Vector::new(0.0, half + fy, tcp_z)),
            ),
            (
                g.fingers[1],
                palm_pose * Pose::from_translation(Vector::new(0.0, -(half + fy), tcp_z)),
            ),
        ];
        for (h, p) in poses {
            if let Some(rb) = self.phys.bodies.get_mut(h) {
                rb.set_position(p, true);
                if rb.is_kinematic() {
                    rb.set_next_kinematic_position(p);
                }
                rb.set_linvel(Vector::ZERO, true);
                rb.set_angvel(Vector::ZERO, true);
            }
        }
        self.refresh();
    }

    /// Advances the simulation by one step of [`WorldConfig::dt`].
    pub fn step(&mut self) {
        let g = &self.gripper;
        let cfg = &self.config.gripper;
        let anchor_pose = g.target_pose * g.palm_to_tcp.inverse();
        if let Some(anchor) = self.phys.bodies.get_mut(g.anchor) {
            anchor.set_next_kinematic_position(anchor_pose);
        }
        let q_target = 0.5 * g.target_width;
        let q = self.finger_positions();
        for (i, jh) in g.finger_joints.iter().enumerate() {
            let v =
                (cfg.finger_gain * (q_target - q[i])).clamp(-cfg.finger_speed, cfg.finger_speed);
            if let Some(j) = self.phys.impulse_joints.get_mut(*jh, true) {
                j.data
                    .set_motor_velocity(JointAxis::LinX, v, cfg.finger_motor_factor);
            }
        }
        self.phys.step();
        self.time += self.config.dt as f64;
    }

    fn finger_positions(&self) -> [f32; 2] {
        let mut out = [0.0; 2];
        for (i, jh) in self.gripper.finger_joints.iter().enumerate() {
            if let Some(j) = self.phys.impulse_joints.get(*jh)
                && let (Some(b1), Some(b2)) = (
                    self.phys.bodies.get(j.body1()),
                    self.phys.bodies.get(j.body2()),
                )
            {
                let f1 = b1.position() * j.data.local_frame1;
                let f2 = b2.position() * j.data.local_frame2;
                out[i] = joint_coordinate(JointKind::Prismatic, &f1, &f2);
            }
        }
        out
    }

    /// The gripper's measured state.
    pub fn gripper_state(&self) -> GripperState {
        let g = &self.gripper;
        let (pose, lin, ang) = match self.phys.bodies.get(g.palm) {
            Some(p) => (p.position() * g.palm_to_tcp, p.linvel(), p.angvel()),
            None => (g.target_pose, Vector::ZERO, Vector::ZERO),
        };
        let q = self.finger_positions();
        GripperState {
            pose,
            target_pose: g.target_pose,
            finger_width: q[0] + q[1],
            target_width: g.target_width,
            finger_positions: q,
            linear_velocity: lin,
            angular_velocity: ang,
        }
    }

    /// Active contacts between gripper bodies and anything else, with the touched label.
    pub fn gripper_contacts(&self) -> Vec<GripperContact> {
        let links = [
            GripperLink::Palm,
            GripperLink::LeftFinger,
            GripperLink::RightFinger,
        ];
        let mut out = Vec::new();
        for (gc, link) in self.gripper.colliders.iter().zip(links) {
            for pair in self.phys.narrow_phase.contact_pairs_with(*gc) {
                if !pair.has_any_active_contact() {
                    continue;
                }
                let other = if pair.collider1 == *gc {
                    pair.collider2
                } else {
                    pair.collider1
                };
                let Some(co) = self.phys.colliders.get(other) else {
                    continue;
                };
                let label = co.user_data as u16;
                if label == GRIPPER_LABEL {
                    continue;
                }
                let depth = pair
                    .find_deepest_contact()
                    .map(|(_, c)| (-c.dist).max(0.0))
                    .unwrap_or(0.0);
                out.push(GripperContact {
                    gripper_link: link,
                    part_id: label,
                    depth,
                });
            }
        }
        out
    }

    /// Ids of the object parts the gripper touches now (sorted, no duplicates, no floor).
    pub fn touched_parts(&self) -> Vec<u16> {
        let mut ids: Vec<u16> = self
            .gripper_contacts()
            .iter()
            .map(|c| c.part_id)
            .filter(|id| *id != 0)
            .collect();
        ids.sort_unstable();
        ids.dedup();
        ids
    }

    /// World-space bounds `(min, max)` of the object's colliders in their current pose (m).
    pub fn object_bounds(&self) -> (Vector, Vector) {
        self.bounds_seen_by(|pose| pose)
    }

    /// Bounds `(min, max)` of the object's colliders in their current pose, in the axes of
    /// `frame` (world-from-frame; m): the box [`Self::object_bounds`] would give were the
    /// world turned into `frame`.
    pub fn object_bounds_in(&self, frame: &Pose) -> (Vector, Vector) {
        let frame_from_world = frame.inverse();
        self.bounds_seen_by(|pose| frame_from_world * pose)
    }

    fn bounds_seen_by(&self, seen: impl Fn(Pose) -> Pose) -> (Vector, Vector) {
        let mut lo = Vector::splat(f32::INFINITY);
        let mut hi = Vector::splat(f32::NEG_INFINITY);
        for l in &self.links {
            let Some(body) = self.phys.bodies.get(l.body) else {
                continue;
            };
            for ch in body.colliders() {
                if let Some(co) = self.phys.colliders.get(*ch) {
                    let local = co.position_wrt_parent().copied().unwrap_or(Pose::IDENTITY);
                    let aabb = co.shape().compute_aabb(&seen(body.position() * local));
                    lo = lo.min(aabb.mins);
                    hi = hi.max(aabb.maxs);
                }
            }
        }
        if lo.x > hi.x {
            let p = seen(self.object_pose).translation;
            return (p, p);
        }
        (lo, hi)
    }

    /// The underlying rapier world, read-only (for queries this API does not cover).
    pub fn physics(&self) -> &PhysicsWorld {
        &self.phys
    }

    /// The current world pose of a collider: its body's pose times its pose on the body
    /// (a collider's own pose refreshes only on a step, so after a teleport it is stale).
    pub fn collider_pose(&self, co: &rapier3d::prelude::Collider) -> Pose {
        match co.parent().and_then(|b| self.phys.bodies.get(b)) {
            Some(body) => {
                *body.position() * co.position_wrt_parent().copied().unwrap_or(Pose::IDENTITY)
            }
            None => *co.position(),
        }
    }

    /// Pairs of object colliders on different links (or a link and the floor) that overlap by
    /// more than `tolerance_m`, deepest first. Links joined by a joint do not collide in the
    /// simulation (their contacts are disabled), so a part that starts inside its neighbour,
    /// the floor or the body is found only by asking: a generated object must have none.
    pub fn object_penetrations(&self, tolerance_m: f32) -> Vec<Penetration> {
        let mut colliders = Vec::new();
        for (link, l) in self.links.iter().enumerate() {
            let Some(body) = self.phys.bodies.get(l.body) else {
                continue;
            };
            for &ch in body.colliders() {
                if let Some(co) = self.phys.colliders.get(ch) {
                    colliders.push((Some(link), co, self.collider_pose(co)));
                }
            }
        }
        let object_bodies = self.link_bodies();
        for (_, co) in self.phys.colliders.iter() {
            let on_floor = co.user_data == 0
                && co.parent().is_some_and(|b| {
                    !object_bodies.contains(&b) && !self.gripper_bodies().contains(&b)
                });
            if on_floor {
                colliders.push((None, co, *co.position()));
            }
        }
        let mut found = Vec::new();
        for (i, (link_a, a, pose_a)) in colliders.iter().enumerate() {
            for (link_b, b, pose_b) in &colliders[i + 1..] {
                if link_a == link_b {
                    continue;
                }
                // `contact` alone can report a deep penetration for thin boxes that do not
                // touch (seen with rotated door panels): the intersection test confirms it.
                let intersecting =
                    rapier3d::parry::query::intersection_test(pose_a, a.shape(), pose_b, b.shape())
                        .is_ok_and(|r| r.intersecting);
                if !intersecting {
                    continue;
                }
                let contact =
                    rapier3d::parry::query::contact(pose_a, a.shape(), pose_b, b.shape(), 0.0);
                if let Ok(Some(c)) = contact
                    && -c.dist > tolerance_m
                {
                    found.push(Penetration {
                        part_a: a.user_data as u16,
                        link_a: *link_a,
                        part_b: b.user_data as u16,
                        link_b: *link_b,
                        depth: -c.dist,
                    });
                }
            }
        }
        found.sort_by(|x, y| y.depth.total_cmp(&x.depth));
        found
    }

    /// Handles of the gripper's colliders `[palm, left, right]`.
    pub fn gripper_colliders(&self) -> [ColliderHandle; 3] {
        self.gripper.colliders
    }

    /// Rigid bodies of the object's links, in link order.
    pub fn link_bodies(&self) -> Vec<RigidBodyHandle> {
        self.links.iter().map(|l| l.body).collect()
    }
}

fn build_gripper(cfg: &GripperConfig, phys: &mut PhysicsWorld) -> GripperRt {
    let [px, py, pz] = cfg.palm_half_extents;
    let [fx, fy, fz] = cfg.pad_half_extents;
    let tcp_z = pz + fz;
    let palm_to_tcp = Pose::from_translation(Vector::new(0.0, 0.0, tcp_z));
    let q = cfg.initial_orientation;
    let tcp = Pose::from_parts(
        Vector::from_array(cfg.initial_position),
        Rotation::from_xyzw(q[0], q[1], q[2], q[3]).normalize(),
    );
    let palm_pose = tcp * palm_to_tcp.inverse();
    let anchor = phys.insert_body(RigidBodyBuilder::kinematic_position_based().pose(palm_pose));
    let palm = phys.insert_body(
        RigidBodyBuilder::dynamic()
            .pose(palm_pose)
            .gravity_scale(0.0)
            .can_sleep(false),
    );
    let palm_co = phys.insert_collider(
        ColliderBuilder::cuboid(px, py, pz)
            .mass(cfg.palm_mass)
            .friction(cfg.friction)
            .user_data(GRIPPER_LABEL as u128),
        Some(palm),
    );
    let mut spring = GenericJointBuilder::new(JointAxesMask::ANG_AXES).contacts_enabled(false);
    for axis in [JointAxis::LinX, JointAxis::LinY, JointAxis::LinZ] {
        spring = spring
            .motor_model(axis, MotorModel::ForceBased)
            .motor_position(axis, 0.0, cfg.spring_stiffness, cfg.spring_damping)
            .motor_max_force(axis, cfg.spring_max_force);
    }
    phys.insert_impulse_joint(anchor, palm, spring.build());
    let half_open = 0.5 * cfg.max_opening;
    let mut fingers = [palm; 2];
    let mut joints = Vec::with_capacity(2);
    let mut cols = [palm_co; 3];
    for (i, side) in [1.0f32, -1.0].into_iter().enumerate() {
        let local = Vector::new(0.0, side * (half_open + fy), tcp_z);
        let finger = phys.insert_body(
            RigidBodyBuilder::dynamic()
                .pose(palm_pose * Pose::from_translation(local))
                .gravity_scale(0.0)
                .can_sleep(false),
        );
        cols[i + 1] = phys.insert_collider(
            ColliderBuilder::cuboid(fx, fy, fz)
                .mass(cfg.finger_mass)
                .friction(cfg.friction)
                .user_data(GRIPPER_LABEL as u128),
            Some(finger),
        );
        let rot = Rotation::from_rotation_arc(Vector::X, Vector::new(0.0, side, 0.0));
        let joint = GenericJointBuilder::new(JointAxesMask::LOCKED_PRISMATIC_AXES)
            .local_frame1(Pose::from_parts(Vector::new(0.0, 0.0, tcp_z), rot))
            .local_frame2(Pose::from_parts(Vector::new(0.0, -side * fy, 0.0), rot))
            .limits(JointAxis::LinX, [0.0, half_open + cfg.travel_margin])
            .contacts_enabled(false)
            .motor_model(JointAxis::LinX, MotorModel::ForceBased)
            .motor_velocity(JointAxis::LinX, 0.0, cfg.finger_motor_factor)
            .motor_max_force(JointAxis::LinX, cfg.finger_max_force)
            .build();
        joints.push(phys.insert_impulse_joint(palm, finger, joint));
        fingers[i] = finger;
    }
    GripperRt {
        anchor,
        palm,
        fingers,
        finger_joints: [joints[0], joints[1]],
        colliders: cols,
        palm_to_tcp,
        target_pose: tcp,
        target_width: cfg.max_opening,
    }
}

impl World {
    /// Handles of the gripper's bodies `[anchor, palm, left finger, right finger]`.
    pub fn gripper_bodies(&self) -> [RigidBodyHandle; 4] {
        let g = &self.gripper;
        [g.anchor, g.palm, g.fingers[0], g.fingers[1]]
    }
}
