//! `parta-world`: articulated objects, a rapier3d scene with a flying two-finger gripper, and a
//! depth/label camera. A library only: the sim process wires it to the graph.
//!
//! - [`spec`]: the serializable [`ObjectSpec`] (links, joints, labelled parts) and its
//!   GAPartNet-style [`PartAnnotation`]s (class, canonical NPCS frame, joint).
//! - [`generator`]: seeded procedural objects in seven categories, with train/test splits.
//! - [`world`]: the [`World`]: physics, gripper control, joint and contact readings.
//! - [`camera`]: pinhole [`Camera`], [`DepthFrame`] (depth + labels), [`ViewSampler`].
//! - [`urdf`]: URDF objects through `rapier3d-urdf`, and the crate's test fixture.
//! - [`mesh`]: OBJ and STL link meshes: paths (`package://`), convex pieces, their cache.
//!
//! Frames: the world is `z`-up (floor at `z = 0`); the object frame has `+x` out of the
//! object's front; the camera frame is OpenCV's (`z` forward, `y` down). Units: m, rad, s, kg,
//! N. Each module documents its frames in detail.
//!
//! ```
//! use parta_world::{Camera, Category, DepthFrame, Generator, GeneratorConfig, Intrinsics,
//!     Split, ViewSampler, World, WorldConfig, rng::Rng};
//! let generator = Generator::new(GeneratorConfig::default()).unwrap();
//! let spec = generator.generate(Category::Oven, Split::Test, 11);
//! let mut world = World::from_spec(&spec, WorldConfig::default()).unwrap();
//! for _ in 0..10 {
//!     world.step();
//! }
//! let intrinsics = Intrinsics { width: 80, height: 60, fx: 70.0, fy: 70.0, cx: 39.5, cy: 29.5 };
//! let camera = Camera::new(intrinsics, ViewSampler::default().sample(&mut Rng::new_mixed(5), &world));
//! let mut frame = DepthFrame::new(&intrinsics);
//! camera.render(&world, &mut frame);
//! ```

#![warn(missing_docs)]

pub mod camera;
pub mod error;
pub mod generator;
pub mod mesh;
pub mod mesh_fixture;
mod raster;
pub mod rng;
pub mod spec;
pub mod urdf;
pub mod world;

pub use camera::{Camera, DepthFrame, Intrinsics, ViewSampler, look_at};
pub use error::{Result, WorldError};
pub use generator::{
    CabinetLayout, Cell, Front, FrontJoint, Generator, GeneratorConfig, HandleParams, HingeSide,
    ShapeRanges,
};
pub use mesh::{AssetAxis, AssetOptions};
pub use spec::{
    Axis, CanonicalFrame, Category, GRIPPER_LABEL, HandleStyle, JointAnnotation, JointKind,
    JointSpec, LinkSpec, ObjectSpec, PartAnnotation, PartClass, PartSpec, ShapeSpec, Split,
};
pub use world::{
    GripperConfig, GripperContact, GripperLink, GripperState, Penetration, World, WorldConfig,
};

/// rapier's math types used in this API (`Pose` = glam-based rigid transform, `Vector` = `Vec3`,
/// `Rotation` = unit quaternion).
pub use rapier3d::math::{Pose, Rotation, Vector};
