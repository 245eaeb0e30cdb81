//! URDF objects (PartNet-Mobility / GAPartNet layout) through `rapier3d-urdf`.
//!
//! Every URDF link with collision geometry becomes one part whose id (and per-pixel label) is
//! its index among the loaded links plus one. The part class comes from, in order:
//! 1. `link_annotation_gapartnet.json` beside the URDF (GAPartNet: a list of
//!    `{"link_name", "is_gapart", "category"}`), when present;
//! 2. `semantics.txt` beside the URDF (PartNet-Mobility: lines `link_name joint_type label`),
//!    where labels containing `drawer`, `door`, `lid`, `handle` or `knob` map to GAPartNet classes;
//! 3. `mobility_v2.json` beside it (PartNet-Mobility: `{"id", "joint", "name"}` per `link_<id>`),
//!    its `name` read as a label the same way;
//! 4. otherwise the link's and its joint's names read as a label, then the joint's type
//!    (revolute → hinge door, prismatic → slider drawer, continuous → hinge knob; fixed or none
//!    → other).
//!
//! A `classes.json` beside the URDF (`{"link_name": "hinge_door", ...}`, GAPartNet's class
//! names) overrides any of these for the links it names.
//!
//! Revolute, continuous and prismatic joints get the same dry friction as procedural objects:
//! a zero-velocity motor capped at `<dynamics friction>` (or
//! [`WorldConfig::urdf_default_friction`]). Roots are fixed; contacts between jointed links are
//! off. The URDF's frame, turned by [`AssetOptions::up_axis`] and [`AssetOptions::front_axis`],
//! scaled by [`AssetOptions::scale`] and, with [`AssetOptions::place_on_floor`], stood on the
//! floor, is the object frame.
//!
//! Primitive geometry goes through `rapier3d-urdf`; OBJ and STL meshes through [`crate::mesh`]
//! (paths, `package://`, convex pieces on moving links, triangle meshes on the root, errors
//! naming the URDF, the link and the URI). A link without `<collision>` takes its `<visual>`
//! geometry instead (a visual mesh in a format not read is then skipped with a warning).

use std::path::{Path, PathBuf};

use rapier3d::glamx::EulerRot;
use rapier3d::math::{Pose, Rotation, Vector};
use rapier3d::prelude::{
    ColliderBuilder, ColliderHandle, JointAxis, MotorModel, PhysicsWorld, RigidBodyBuilder,
    SharedShape,
};
use rapier3d_urdf::urdf_rs::{self, Collision, Geometry, JointType, Robot};
use rapier3d_urdf::{UrdfLoaderOptions, UrdfRobot};
use serde::Deserialize;

use crate::error::{Result, WorldError};
use crate::mesh::{AssetOptions, MeshRef};
use crate::spec::{CanonicalFrame, JointKind, PartAnnotation, PartClass};
use crate::world::{JointRt, LinkRt, WorldConfig};

fn urdf_err(path: &Path, reason: impl Into<String>) -> WorldError {
    WorldError::Urdf {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

/// Checks the link/joint graph so that the loader (which indexes by name) cannot panic.
fn validate_robot(path: &Path, robot: &Robot) -> Result<()> {
    if robot.links.is_empty() {
        return Err(urdf_err(path, "no <link> element"));
    }
    let mut names = std::collections::HashMap::new();
    for (i, l) in robot.links.iter().enumerate() {
        if names.insert(l.name.as_str(), i).is_some() {
            return Err(urdf_err(
                path,
                format!("link `{}` is defined twice", l.name),
            ));
        }
    }
    let mut parent_of = vec![None; robot.links.len()];
    for j in &robot.joints {
        let p = names.get(j.parent.link.as_str()).ok_or_else(|| {
            urdf_err(
                path,
                format!(
                    "joint `{}`: parent link `{}` does not exist",
                    j.name, j.parent.link
                ),
            )
        })?;
        let c = names.get(j.child.link.as_str()).ok_or_else(|| {
            urdf_err(
                path,
                format!(
                    "joint `{}`: child link `{}` does not exist",
                    j.name, j.child.link
                ),
            )
        })?;
        if parent_of[*c].replace(*p).is_some() {
            return Err(urdf_err(
                path,
                format!(
                    "joint `{}`: link `{}` has two parents",
                    j.name, j.child.link
                ),
            ));
        }
        if let Some(mimic) = &j.mimic {
            return Err(urdf_err(
                path,
                format!(
                    "joint `{}` mimics `{}`: mimic joints are not simulated (make it an \
                     independent joint or a fixed one)",
                    j.name, mimic.joint
                ),
            ));
        }
        if matches!(j.joint_type, JointType::Revolute | JointType::Prismatic)
            && !(j.limit.lower.is_finite()
                && j.limit.upper.is_finite()
                && j.limit.lower <= j.limit.upper)
        {
            return Err(urdf_err(
                path,
                format!(
                    "joint `{}`: limit [{}, {}] is not an interval",
                    j.name, j.limit.lower, j.limit.upper
                ),
            ));
        }
    }
    // Every link must reach a root (no cycles).
    for start in 0..robot.links.len() {
        let (mut at, mut hops) = (start, 0);
        while let Some(p) = parent_of[at] {
            at = p;
            hops += 1;
            if hops > robot.links.len() {
                return Err(urdf_err(
                    path,
                    format!(
                        "link `{}` is part of a joint cycle",
                        robot.links[start].name
                    ),
                ));
            }
        }
    }
    Ok(())
}

#[derive(Deserialize)]
struct GapartnetLink {
    link_name: String,
    #[serde(default)]
    is_gapart: bool,
    #[serde(default)]
    category: String,
}

/// The GAPartNet class a PartNet-Mobility label (`rotation_door`, `drawer`, `handle`...) names,
/// `joint` the label's joint type (`slider` tells a sliding lid).
fn class_of_label(label: &str, joint: &str) -> Option<PartClass> {
    let label = label.to_ascii_lowercase();
    Some(if label.contains("drawer") {
        PartClass::SliderDrawer
    } else if label.contains("lid") {
        if joint.contains("slider") {
            PartClass::SliderLid
        } else {
            PartClass::HingeLid
        }
    } else if label.contains("door") {
        PartClass::HingeDoor
    } else if label.contains("knob") {
        PartClass::HingeKnob
    } else if label.contains("handle") {
        PartClass::LineFixedHandle
    } else {
        return None;
    })
}

fn read_text(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|source| WorldError::Io {
        path: path.to_path_buf(),
        source,
    })
}

#[derive(Deserialize)]
struct MobilityLink {
    id: i64,
    #[serde(default)]
    joint: String,
    #[serde(default)]
    name: String,
}

/// Part classes by URDF link name, from the annotation files beside `urdf` or, without any,
/// from the names and joints of `robot`; `classes.json` overrides.
fn read_classes(urdf: &Path, robot: &Robot) -> Result<Vec<(String, PartClass)>> {
    let dir = urdf.parent().unwrap_or(Path::new("."));
    let mut classes = found_classes(dir, robot)?;
    let overrides = dir.join("classes.json");
    if overrides.is_file() {
        let text = read_text(&overrides)?;
        let named: std::collections::BTreeMap<String, String> =
            serde_json::from_str(&text).map_err(|e| urdf_err(&overrides, e.to_string()))?;
        for (link, name) in named {
            if !robot.links.iter().any(|l| l.name == link) {
                return Err(urdf_err(
                    &overrides,
                    format!("link `{link}` is not in {}", urdf.display()),
                ));
            }
            let class = PartClass::from_gapartnet_name(&name).ok_or_else(|| {
                urdf_err(
                    &overrides,
                    format!(
                        "link `{link}`: unknown class `{name}`; classes: {}",
                        PartClass::ALL
                            .iter()
                            .map(|c| c.gapartnet_name())
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                )
            })?;
            classes.retain(|(n, _)| *n != link);
            classes.push((link, class));
        }
    }
    Ok(classes)
}

fn found_classes(dir: &Path, robot: &Robot) -> Result<Vec<(String, PartClass)>> {
    let gapart = dir.join("link_annotation_gapartnet.json");
    if gapart.is_file() {
        let text = read_text(&gapart)?;
        let links: Vec<GapartnetLink> =
            serde_json::from_str(&text).map_err(|e| urdf_err(&gapart, e.to_string()))?;
        return Ok(links
            .into_iter()
            .map(|l| {
                let class = if l.is_gapart {
                    PartClass::from_gapartnet_name(&l.category).unwrap_or(PartClass::Other)
                } else {
                    PartClass::Other
                };
                (l.link_name, class)
            })
            .collect());
    }
    let semantics = dir.join("semantics.txt");
    if semantics.is_file() {
        let text = read_text(&semantics)?;
        return Ok(text
            .lines()
            .filter_map(|line| {
                let mut it = line.split_whitespace();
                let name = it.next()?;
                let joint = it.next().unwrap_or("");
                let label = it.next().unwrap_or("");
                let class = class_of_label(label, joint).unwrap_or(PartClass::Other);
                Some((name.to_string(), class))
            })
            .collect());
    }
    let mobility = dir.join("mobility_v2.json");
    if mobility.is_file() {
        let text = read_text(&mobility)?;
        let links: Vec<MobilityLink> =
            serde_json::from_str(&text).map_err(|e| urdf_err(&mobility, e.to_string()))?;
        return Ok(links
            .into_iter()
            .map(|l| {
                let class = class_of_label(&l.name, &l.joint).unwrap_or(PartClass::Other);
                (format!("link_{}", l.id), class)
            })
            .collect());
    }
    // No annotation: what the names say, else what the joint does.
    Ok(robot
        .links
        .iter()
        .map(|link| {
            let joint = robot.joints.iter().find(|j| j.child.link == link.name);
            let named = class_of_label(&link.name, "")
                .or_else(|| joint.and_then(|j| class_of_label(&j.name, "")));
            let class = named.unwrap_or(match joint.map(|j| &j.joint_type) {
                Some(JointType::Revolute) => PartClass::HingeDoor,
                Some(JointType::Prismatic) => PartClass::SliderDrawer,
                Some(JointType::Continuous) => PartClass::HingeKnob,
                _ => PartClass::Other,
            });
            (link.name.clone(), class)
        })
        .collect())
}

/// A movable URDF joint: child link index, kind, limits (m or rad), friction (N or N·m).
type JointInfo = (usize, JointKind, [f32; 2], f32);

fn urdf_pose(pose: &urdf_rs::Pose) -> Pose {
    Pose::from_parts(
        Vector::new(pose.xyz[0] as f32, pose.xyz[1] as f32, pose.xyz[2] as f32),
        Rotation::from_euler(
            EulerRot::ZYX,
            pose.rpy[2] as f32,
            pose.rpy[1] as f32,
            pose.rpy[0] as f32,
        ),
    )
}

/// The geometry a link collides with: its `<collision>` elements, else its `<visual>` ones
/// (marked `true`: a mesh among them that cannot be read is skipped, not an error).
fn collision_geometry(link: &urdf_rs::Link) -> Vec<(Collision, bool)> {
    if !link.collision.is_empty() {
        return link.collision.iter().map(|c| (c.clone(), false)).collect();
    }
    link.visual
        .iter()
        .map(|v| {
            (
                Collision {
                    name: v.name.clone(),
                    origin: v.origin.clone(),
                    geometry: v.geometry.clone(),
                },
                true,
            )
        })
        .collect()
}

/// The mesh colliders of every link (by URDF link index): shape and pose in the link's frame.
fn mesh_colliders(
    path: &Path,
    robot: &Robot,
    assets: &AssetOptions,
) -> Result<Vec<Vec<(SharedShape, Pose)>>> {
    let is_child: std::collections::HashSet<&str> =
        robot.joints.iter().map(|j| j.child.link.as_str()).collect();
    robot
        .links
        .iter()
        .map(|link| {
            // Roots are fixed to the world: they may keep their exact triangles.
            let moving = is_child.contains(link.name.as_str());
            let mut colliders = Vec::new();
            for (element, from_visual) in collision_geometry(link) {
                let Geometry::Mesh { filename, scale } = &element.geometry else {
                    continue;
                };
                let mesh = MeshRef {
                    urdf: path,
                    link: &link.name,
                    uri: filename,
                };
                let scale = assets.scale
                    * scale.as_ref().map_or(Vector::ONE, |s| {
                        Vector::new(s[0] as f32, s[1] as f32, s[2] as f32)
                    });
                if !(scale.is_finite() && scale.cmpgt(Vector::ZERO).all()) {
                    return Err(mesh.error(format!("scale {scale} must be finite and > 0")));
                }
                let file = crate::mesh::resolve(&mesh, &assets.package_path)?;
                if from_visual && let Err(reason) = crate::mesh::format_of(&file) {
                    tracing::warn!(urdf = %path.display(), link = link.name, mesh = filename,
                        "visual mesh skipped: {reason}");
                    continue;
                }
                let mut pose = urdf_pose(&element.origin);
                pose.translation *= assets.scale;
                let shapes = crate::mesh::shapes(
                    &mesh,
                    &file,
                    scale,
                    moving,
                    assets.decomposition_cache.as_deref(),
                )?;
                colliders.extend(shapes.into_iter().map(|shape| (shape, pose)));
            }
            Ok(colliders)
        })
        .collect()
}

/// `robot` with every link's collision geometry as [`collision_geometry`] chose it, meshes
/// left out (they are [`mesh_colliders`]).
fn without_meshes(robot: &Robot) -> Robot {
    let mut stripped = robot.clone();
    for link in &mut stripped.links {
        link.collision = collision_geometry(link)
            .into_iter()
            .map(|(c, _)| c)
            .filter(|c| !matches!(c.geometry, Geometry::Mesh { .. }))
            .collect();
        link.visual.clear();
    }
    stripped
}

/// Moves every link so the object's bounding box at rest stands on the floor (`z = 0`),
/// centred on the object origin in `x` and `y` (object frame).
fn place_on_floor(
    phys: &mut PhysicsWorld,
    object_pose: Pose,
    links: &mut [LinkRt],
    link_colliders: &[Vec<ColliderHandle>],
) {
    let mut lo = Vector::splat(f32::INFINITY);
    let mut hi = Vector::splat(f32::NEG_INFINITY);
    for (link, colliders) in links.iter().zip(link_colliders) {
        for co in colliders.iter().filter_map(|&h| phys.colliders.get(h)) {
            let local = co.position_wrt_parent().copied().unwrap_or(Pose::IDENTITY);
            let aabb = co
                .shape()
                .compute_aabb(&object_pose.inv_mul(&(link.rest_pose * local)));
            lo = lo.min(aabb.mins);
            hi = hi.max(aabb.maxs);
        }
    }
    if !lo.is_finite() {
        return;
    }
    let shift =
        object_pose.rotation * Vector::new(-0.5 * (lo.x + hi.x), -0.5 * (lo.y + hi.y), -lo.z);
    for link in links {
        link.rest_pose.translation += shift;
        if let Some(body) = phys.bodies.get_mut(link.body) {
            let mut pose = *body.position();
            pose.translation += shift;
            body.set_position(pose, true);
        }
    }
}

/// Loads the URDF at `path` into `phys`; returns the links (in loader order) and annotations.
pub(crate) fn insert_urdf(
    path: &Path,
    config: &WorldConfig,
    assets: &AssetOptions,
    phys: &mut PhysicsWorld,
) -> Result<(Vec<LinkRt>, Vec<PartAnnotation>)> {
    let text = std::fs::read_to_string(path).map_err(|source| WorldError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let robot = urdf_rs::read_from_string(&text).map_err(|e| urdf_err(path, e.to_string()))?;
    validate_robot(path, &robot)?;
    if !robot.joints.iter().any(|j| {
        matches!(
            j.joint_type,
            JointType::Revolute | JointType::Continuous | JointType::Prismatic
        )
    }) {
        // A fixed object still loads (a scene's furniture), but nothing of it can open.
        tracing::warn!(
            urdf = %path.display(),
            "no revolute, continuous or prismatic joint: the object has no part to open"
        );
    }
    let classes = read_classes(path, &robot)?;
    let orientation = assets
        .orientation()
        .map_err(|reason| urdf_err(path, reason))?;
    if !(assets.scale.is_finite() && assets.scale > 0.0) {
        return Err(urdf_err(
            path,
            format!("scale {}: must be finite and > 0", assets.scale),
        ));
    }
    // Every mesh is read (and decomposed) before anything enters the world: a bad one fails the
    // load, never leaves half an object.
    let meshes = mesh_colliders(path, &robot, assets)?;
    let stripped = without_meshes(&robot);
    let object_pose = config.object_pose();
    // The asset's frame in the object frame: turned so its up is z and its front x.
    let asset_pose = Pose::from_parts(Vector::ZERO, orientation);
    let options = UrdfLoaderOptions {
        make_roots_fixed: true,
        enable_joint_collisions: false,
        // A link whose geometry is all meshes looks empty to the loader: keep it a body.
        squeeze_empty_fixed_links: false,
        shift: object_pose * asset_pose,
        scale: assets.scale,
        // Links without <inertial> still get a mass from a light, panel-like density.
        collider_blueprint: ColliderBuilder::default()
            .density(200.0)
            .friction(config.part_friction),
        rigid_body_blueprint: RigidBodyBuilder::dynamic()
            .gravity_scale(0.0)
            .can_sleep(false)
            .linear_damping(0.5)
            .angular_damping(0.5),
        ..UrdfLoaderOptions::default()
    };
    let mesh_dir: PathBuf = path.parent().unwrap_or(Path::new(".")).to_path_buf();
    let loaded = UrdfRobot::from_robot(&stripped, options, &mesh_dir);
    let link_names: Vec<String> = loaded
        .links
        .iter()
        .map(|l| {
            robot
                .links
                .get(l.urdf_link_index)
                .map(|r| r.name.clone())
                .unwrap_or_default()
        })
        .collect();
    let rest_poses: Vec<Pose> = loaded.links.iter().map(|l| *l.body.position()).collect();
    let loaded_link_sources: Vec<usize> = loaded.links.iter().map(|l| l.urdf_link_index).collect();
    // Per loaded link: its parent link and whether the joint between them is fixed.
    let mut parents: Vec<Option<(usize, bool)>> = vec![None; loaded.links.len()];
    for j in &loaded.joints {
        let fixed = robot
            .joints
            .get(j.source_urdf_joint_index())
            .is_some_and(|src| matches!(src.joint_type, JointType::Fixed));
        if let Some(p) = parents.get_mut(j.link2) {
            *p = Some((j.link1, fixed));
        }
    }
    // Per loaded joint, in loader order: (child link index, kind, limits, friction).
    let joint_info: Vec<Option<JointInfo>> = loaded
        .joints
        .iter()
        .map(|j| {
            let src = robot.joints.get(j.source_urdf_joint_index())?;
            let friction = src
                .dynamics
                .as_ref()
                .map(|d| d.friction as f32)
                .filter(|f| *f > 0.0)
                .unwrap_or(config.urdf_default_friction);
            let (kind, axis) = match src.joint_type {
                JointType::Revolute | JointType::Continuous => {
                    (JointKind::Revolute, JointAxis::AngX)
                }
                JointType::Prismatic => (JointKind::Prismatic, JointAxis::LinX),
                _ => return None,
            };
            let limits = match src.joint_type {
                JointType::Continuous => [-std::f32::consts::PI, std::f32::consts::PI],
                _ => j
                    .joint
                    .limits(axis)
                    .map(|l| [l.min, l.max])
                    .unwrap_or([src.limit.lower as f32, src.limit.upper as f32]),
            };
            Some((j.link2, kind, limits, friction))
        })
        .collect();
    let handles = loaded.insert_using_impulse_joints(
        &mut phys.bodies,
        &mut phys.colliders,
        &mut phys.impulse_joints,
    );
    let mut links: Vec<LinkRt> = handles
        .links
        .iter()
        .enumerate()
        .map(|(i, l)| LinkRt {
            name: link_names[i].clone(),
            body: l.body,
            rest_pose: rest_poses[i],
            joint: None,
        })
        .collect();
    for (jh, info) in handles.joints.iter().zip(&joint_info) {
        let Some((child, kind, limits, friction)) = *info else {
            continue;
        };
        let axis = match kind {
            JointKind::Revolute => JointAxis::AngX,
            JointKind::Prismatic => JointAxis::LinX,
        };
        if let Some(j) = phys.impulse_joints.get_mut(jh.joint, false) {
            j.data
                .set_motor_model(axis, MotorModel::ForceBased)
                .set_motor_velocity(axis, 0.0, config.joint_friction_factor)
                .set_motor_max_force(axis, friction);
        }
        if let Some(l) = links.get_mut(child) {
            l.joint = Some(JointRt {
                handle: jh.joint,
                kind,
                limits,
            });
        }
    }
    // The meshes, on the bodies the loader made of their links.
    let link_colliders: Vec<Vec<ColliderHandle>> = handles
        .links
        .iter()
        .zip(&loaded_link_sources)
        .map(|(l, &source)| {
            let mut colliders: Vec<ColliderHandle> = l.colliders.iter().map(|c| c.handle).collect();
            for (shape, pose) in meshes.get(source).into_iter().flatten() {
                let collider = ColliderBuilder::new(shape.clone())
                    .position(*pose)
                    .density(200.0)
                    .friction(config.part_friction);
                colliders.push(phys.insert_collider(collider, Some(l.body)));
            }
            colliders
        })
        .collect();
    if assets.place_on_floor {
        place_on_floor(phys, object_pose, &mut links, &link_colliders);
    }
    let rest_poses: Vec<Pose> = links.iter().map(|l| l.rest_pose).collect();
    // Labels and annotations: one part per link with colliders, and the handle found on a door
    // or drawer the file names none for (ids after the links').
    let mut annotations = Vec::new();
    let mut next_handle_id = link_colliders.len() as u16 + 1;
    for (i, colliders) in link_colliders.iter().enumerate() {
        if colliders.is_empty() {
            continue;
        }
        let boxes: Vec<(ColliderHandle, Vector, Vector)> = colliders
            .iter()
            .filter_map(|&handle| {
                let co = phys.colliders.get(handle)?;
                let local = co.position_wrt_parent().copied().unwrap_or(Pose::IDENTITY);
                let in_object = object_pose.inv_mul(&(rest_poses[i] * local));
                let aabb = co.shape().compute_aabb(&in_object);
                Some((handle, aabb.mins, aabb.maxs))
            })
            .collect();
        let name = link_names[i].clone();
        let class = classes
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, c)| *c)
            .unwrap_or(PartClass::Other);
        let named_handle = classes.iter().any(|(n, c)| {
            matches!(c, PartClass::LineFixedHandle | PartClass::RoundFixedHandle)
                && fixed_below(&link_names, &parents, &name, n)
        });
        let corners: Vec<([f32; 3], [f32; 3])> = boxes
            .iter()
            .map(|(_, lo, hi)| (lo.to_array(), hi.to_array()))
            .collect();
        let handle = (matches!(class, PartClass::HingeDoor | PartClass::SliderDrawer)
            && !named_handle)
            .then(|| front_handle(&corners))
            .flatten();
        let mut parts = vec![(name.clone(), class, (i + 1) as u16, Vec::new())];
        if let Some((pieces, handle_class)) = handle {
            parts.push((
                format!("{name}/handle"),
                handle_class,
                next_handle_id,
                pieces.clone(),
            ));
            next_handle_id += 1;
            parts[0].3 = (0..boxes.len()).filter(|k| !pieces.contains(k)).collect();
        } else {
            parts[0].3 = (0..boxes.len()).collect();
        }
        for (name, class, id, pieces) in parts {
            let mut lo = Vector::splat(f32::INFINITY);
            let mut hi = Vector::splat(f32::NEG_INFINITY);
            for &k in &pieces {
                let (handle, mins, maxs) = boxes[k];
                if let Some(co) = phys.colliders.get_mut(handle) {
                    co.user_data = id as u128;
                }
                lo = lo.min(mins);
                hi = hi.max(maxs);
            }
            annotations.push(PartAnnotation {
                id,
                name,
                class,
                link: i,
                frame: CanonicalFrame::from_aabb(lo.to_array(), hi.to_array(), class),
                joint: None,
            });
        }
    }
    Ok((links, annotations))
}

/// Whether link `below` is `link` or hangs from it by fixed joints only (a handle on its own
/// link, welded to its door: GAPartNet's layout).
fn fixed_below(
    names: &[String],
    parents: &[Option<(usize, bool)>],
    link: &str,
    below: &str,
) -> bool {
    let Some(mut k) = names.iter().position(|n| n == below) else {
        return false;
    };
    loop {
        if names[k] == link {
            return true;
        }
        match parents.get(k).copied().flatten() {
            Some((parent, true)) => k = parent,
            _ => return false,
        }
    }
}

/// A door's or drawer's handle where the file names none (PartNet-Mobility draws handles into
/// the door's meshes): the pieces of the link standing out of its front face (object `+x`),
/// each with a small outline seen from the front, within the part's outline, together
/// protruding at least 1 cm. The front face is the front of the pieces with a large outline
/// (panels, a drawer's front). Returns the pieces (indices into `boxes`, object-frame AABBs
/// at rest) and the class: a bar when the outline is at least twice as long as it is high or
/// wide, a knob otherwise.
pub(crate) fn front_handle(boxes: &[([f32; 3], [f32; 3])]) -> Option<(Vec<usize>, PartClass)> {
    const LARGE_OUTLINE: f32 = 0.15;
    const FACE_TOLERANCE: f32 = 0.005;
    const OUTLINE_MARGIN: f32 = 0.01;
    const MIN_PROTRUSION: f32 = 0.01;
    if boxes.len() < 2 {
        return None;
    }
    let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
    for (l, h) in boxes {
        for a in 0..3 {
            lo[a] = lo[a].min(l[a]);
            hi[a] = hi[a].max(h[a]);
        }
    }
    let outline = |l: &[f32; 3], h: &[f32; 3]| (h[1] - l[1]).max(0.0) * (h[2] - l[2]).max(0.0);
    let whole = outline(&lo, &hi);
    if whole <= 0.0 {
        return None;
    }
    let large = |k: usize| outline(&boxes[k].0, &boxes[k].1) >= LARGE_OUTLINE * whole;
    // The face: the front of the large pieces, and their outline.
    let (mut face, mut face_lo, mut face_hi) = (f32::NEG_INFINITY, lo, hi);
    face_lo[1..].fill(f32::INFINITY);
    face_hi[1..].fill(f32::NEG_INFINITY);
    for (l, h) in (0..boxes.len()).filter(|&k| large(k)).map(|k| &boxes[k]) {
        face = face.max(h[0]);
        for a in 1..3 {
            face_lo[a] = face_lo[a].min(l[a]);
            face_hi[a] = face_hi[a].max(h[a]);
        }
    }
    if !face.is_finite() {
        return None;
    }
    let pieces: Vec<usize> = (0..boxes.len())
        .filter(|&k| {
            let (l, h) = &boxes[k];
            !large(k)
                && l[0] >= face - FACE_TOLERANCE
                && (1..3).all(|a| {
                    l[a] >= face_lo[a] - OUTLINE_MARGIN && h[a] <= face_hi[a] + OUTLINE_MARGIN
                })
        })
        .collect();
    let front = pieces
        .iter()
        .map(|&k| boxes[k].1[0])
        .fold(f32::NEG_INFINITY, f32::max);
    if pieces.is_empty() || front - face < MIN_PROTRUSION {
        return None;
    }
    let (mut l, mut h) = ([f32::INFINITY; 2], [f32::NEG_INFINITY; 2]);
    for &k in &pieces {
        for a in 0..2 {
            l[a] = l[a].min(boxes[k].0[a + 1]);
            h[a] = h[a].max(boxes[k].1[a + 1]);
        }
    }
    let (wide, tall) = (h[0] - l[0], h[1] - l[1]);
    let class = if wide.max(tall) >= 2.0 * wide.min(tall) {
        PartClass::LineFixedHandle
    } else {
        PartClass::RoundFixedHandle
    };
    Some((pieces, class))
}

/// The URDF text of the test fixture: a `z`-up box cabinet (0.45 × 0.6 × 0.8 m) with a
/// left-hinged door (revolute, `[0, 1.57]` rad) over a drawer (prismatic, `[0, 0.3]` m), both
/// with bar handles. `tests/fixtures/cabinet/` holds this text and its annotation file.
pub fn fixture_cabinet_urdf() -> String {
    fn bx(xyz: [f32; 3], size: [f32; 3]) -> String {
        format!(
            "    <collision><origin xyz=\"{} {} {}\" rpy=\"0 0 0\"/><geometry><box size=\"{} {} {}\"/></geometry></collision>\n",
            xyz[0], xyz[1], xyz[2], size[0], size[1], size[2]
        )
    }
    fn inertial(mass: f32) -> String {
        format!(
            "    <inertial><origin xyz=\"0 0 0\" rpy=\"0 0 0\"/><mass value=\"{mass}\"/><inertia ixx=\"0.05\" ixy=\"0\" ixz=\"0\" iyy=\"0.05\" iyz=\"0\" izz=\"0.05\"/></inertial>\n"
        )
    }
    let (d, w, h, t) = (0.45f32, 0.6f32, 0.8f32, 0.018f32);
    let mut s = String::from("<?xml version=\"1.0\"?>\n<robot name=\"fixture_cabinet\">\n");
    s += "  <link name=\"base\">\n";
    s += &inertial(20.0);
    s += &bx([-0.5 * d + 0.5 * t, 0.0, 0.5 * h], [t, w, h]);
    s += &bx([0.0, -0.5 * w + 0.5 * t, 0.5 * h], [d, t, h]);
    s += &bx([0.0, 0.5 * w - 0.5 * t, 0.5 * h], [d, t, h]);
    s += &bx([0.0, 0.0, 0.5 * t], [d, w - 2.0 * t, t]);
    s += &bx([0.0, 0.0, h - 0.5 * t], [d, w - 2.0 * t, t]);
    s += &bx([0.0, 0.0, 0.4], [d, w - 2.0 * t, t]);
    s += "  </link>\n";
    // Door over the upper cell, hinge on the left (-y) edge.
    s += "  <link name=\"link_door\">\n";
    s += &inertial(2.0);
    s += &bx([0.01, 0.298, 0.0], [0.02, 0.592, 0.392]);
    s += &bx([0.0610, 0.548, 0.0], [0.012, 0.012, 0.14]);
    s += &bx([0.0375, 0.548, 0.063], [0.035, 0.01, 0.01]);
    s += &bx([0.0375, 0.548, -0.063], [0.035, 0.01, 0.01]);
    s += "  </link>\n";
    s += "  <joint name=\"joint_door\" type=\"revolute\">\n    <origin xyz=\"0.225 -0.298 0.6\" rpy=\"0 0 0\"/>\n    <parent link=\"base\"/>\n    <child link=\"link_door\"/>\n    <axis xyz=\"0 0 -1\"/>\n    <limit lower=\"0\" upper=\"1.57\" effort=\"10\" velocity=\"2\"/>\n    <dynamics damping=\"0\" friction=\"0.5\"/>\n  </joint>\n";
    // Drawer in the lower cell.
    s += "  <link name=\"link_drawer\">\n";
    s += &inertial(1.5);
    s += &bx([0.01, 0.0, 0.0], [0.02, 0.592, 0.392]);
    s += &bx([-0.18, 0.0, -0.16], [0.36, 0.54, 0.01]);
    s += &bx([-0.18, 0.265, -0.05], [0.36, 0.01, 0.22]);
    s += &bx([-0.18, -0.265, -0.05], [0.36, 0.01, 0.22]);
    s += &bx([-0.355, 0.0, -0.05], [0.01, 0.52, 0.22]);
    s += &bx([0.0610, 0.0, 0.0], [0.012, 0.16, 0.012]);
    s += &bx([0.0375, 0.073, 0.0], [0.035, 0.01, 0.01]);
    s += &bx([0.0375, -0.073, 0.0], [0.035, 0.01, 0.01]);
    s += "  </link>\n";
    s += "  <joint name=\"joint_drawer\" type=\"prismatic\">\n    <origin xyz=\"0.225 0 0.2\" rpy=\"0 0 0\"/>\n    <parent link=\"base\"/>\n    <child link=\"link_drawer\"/>\n    <axis xyz=\"1 0 0\"/>\n    <limit lower=\"0\" upper=\"0.3\" effort=\"10\" velocity=\"1\"/>\n    <dynamics damping=\"0\" friction=\"2\"/>\n  </joint>\n";
    s += "</robot>\n";
    s
}

/// The GAPartNet link annotation file of the fixture (`link_annotation_gapartnet.json`).
pub fn fixture_cabinet_annotation() -> String {
    concat!(
        "[\n",
        "  {\"link_name\": \"base\", \"is_gapart\": false, \"category\": \"\"},\n",
        "  {\"link_name\": \"link_door\", \"is_gapart\": true, \"category\": \"hinge_door\"},\n",
        "  {\"link_name\": \"link_drawer\", \"is_gapart\": true, \"category\": \"slider_drawer\"}\n",
        "]\n"
    )
    .to_string()
}

/// Writes the fixture (`cabinet.urdf` and `link_annotation_gapartnet.json`) into `dir`.
pub fn write_fixture(dir: impl AsRef<Path>) -> Result<PathBuf> {
    let dir = dir.as_ref();
    std::fs::create_dir_all(dir).map_err(|source| WorldError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let urdf = dir.join("cabinet.urdf");
    for (p, text) in [
        (urdf.clone(), fixture_cabinet_urdf()),
        (
            dir.join("link_annotation_gapartnet.json"),
            fixture_cabinet_annotation(),
        ),
    ] {
        std::fs::write(&p, text).map_err(|source| WorldError::Io { path: p, source })?;
    }
    Ok(urdf)
}

#[cfg(test)]
mod tests {
    use super::*;

    type Box3 = ([f32; 3], [f32; 3]);
    /// A door panel 2 cm thick, 0.6 × 0.4 m, its front face at x = 0.02.
    const PANEL: Box3 = ([0.0, 0.0, 0.0], [0.02, 0.6, 0.4]);
    /// A vertical bar on two stems standing 4.7 cm out of the panel.
    const STEMS: [Box3; 2] = [
        ([0.02, 0.54, 0.12], [0.055, 0.55, 0.13]),
        ([0.02, 0.54, 0.26], [0.055, 0.55, 0.27]),
    ];
    const BAR: Box3 = ([0.055, 0.539, 0.1], [0.067, 0.551, 0.3]);

    #[test]
    fn a_bar_on_stems_in_front_of_the_panel_is_a_line_handle() {
        let boxes = [PANEL, BAR, STEMS[0], STEMS[1]];
        let (pieces, class) = front_handle(&boxes).expect("found");
        assert_eq!(pieces, [1, 2, 3]);
        assert_eq!(class, PartClass::LineFixedHandle);
        // Order does not matter.
        let (pieces, _) = front_handle(&[STEMS[0], BAR, PANEL, STEMS[1]]).unwrap();
        assert_eq!(pieces, [0, 1, 3]);
    }

    #[test]
    fn a_full_width_bar_high_on_a_drawer_front_is_a_handle() {
        // A drawer front (1.0 m above the floor) with a bar pull across 90 % of its width:
        // small seen from the front because it is low, however wide.
        let front = ([0.0, 0.0, 1.0], [0.02, 0.6, 1.2]);
        let bar = ([0.02, 0.03, 1.09], [0.05, 0.57, 1.11]);
        let (pieces, class) = front_handle(&[front, bar]).expect("found");
        assert_eq!((pieces, class), (vec![1], PartClass::LineFixedHandle));
    }

    #[test]
    fn a_protrusion_of_exactly_a_centimetre_counts() {
        let panel = ([-0.02, 0.0, 0.0], [0.0, 0.6, 0.4]);
        let knob = ([0.0, 0.3, 0.2], [0.01, 0.32, 0.22]);
        assert!(front_handle(&[panel, knob]).is_some());
        let short = ([0.0, 0.3, 0.2], [0.0099, 0.32, 0.22]);
        assert_eq!(front_handle(&[panel, short]), None);
    }

    #[test]
    fn a_square_knob_is_a_round_handle() {
        let knob = ([0.02, 0.5, 0.18], [0.05, 0.53, 0.21]);
        let (pieces, class) = front_handle(&[PANEL, knob]).unwrap();
        assert_eq!((pieces, class), (vec![1], PartClass::RoundFixedHandle));
        // Just under twice as tall as wide: still round; twice: a bar.
        let tallish = ([0.02, 0.5, 0.18], [0.05, 0.53, 0.2399]);
        assert_eq!(
            front_handle(&[PANEL, tallish]).unwrap().1,
            PartClass::RoundFixedHandle
        );
        let tall = ([0.02, 0.5, 0.18], [0.05, 0.53, 0.2401]);
        assert_eq!(
            front_handle(&[PANEL, tall]).unwrap().1,
            PartClass::LineFixedHandle
        );
    }

    #[test]
    fn no_handle_without_a_protruding_small_piece_on_the_face() {
        // One piece, or nothing standing out.
        assert_eq!(front_handle(&[PANEL]), None);
        assert_eq!(front_handle(&[]), None);
        // A trim 5 mm proud is no handle (at least 1 cm).
        let trim = ([0.02, 0.1, 0.1], [0.025, 0.5, 0.11]);
        assert_eq!(front_handle(&[PANEL, trim]), None);
        let proud = ([0.02, 0.1, 0.1], [0.0301, 0.12, 0.11]);
        assert!(front_handle(&[PANEL, proud]).is_some());
        // A piece behind the face (a drawer's side wall) is not in front of it.
        let wall = ([-0.36, 0.0, 0.0], [0.0, 0.01, 0.22]);
        assert_eq!(front_handle(&[PANEL, wall]), None);
        // Starting within 5 mm behind the face is on it; more is behind it.
        let sunk = |x: f32| ([0.02 - x, 0.3, 0.2], [0.05, 0.31, 0.21]);
        assert!(front_handle(&[PANEL, sunk(0.0049)]).is_some());
        assert_eq!(front_handle(&[PANEL, sunk(0.0051)]), None);
        // A large piece in front is a panel, not a handle: two panels and no handle.
        let second_panel = ([0.02, 0.0, 0.0], [0.04, 0.6, 0.4]);
        assert_eq!(front_handle(&[PANEL, second_panel]), None);
    }

    #[test]
    fn the_handle_stays_within_the_faces_outline() {
        // A small piece beside the panel (more than 1 cm off its outline) is not on its face:
        // here a bracket sticking out sideways at the hinge.
        let beside = |d: f32| ([0.02, -d, 0.1], [0.05, 0.02 - d, 0.12]);
        assert_eq!(front_handle(&[PANEL, beside(0.0101), BAR]).unwrap().0, [2]);
        assert_eq!(
            front_handle(&[PANEL, beside(0.0099), BAR]).unwrap().0,
            [1, 2]
        );
        // The same on the far side (+y), and above the top (+z).
        let past = |d: f32| ([0.02, 0.58 + d, 0.1], [0.05, 0.6 + d, 0.12]);
        assert_eq!(front_handle(&[PANEL, past(0.0099), BAR]).unwrap().0, [1, 2]);
        assert_eq!(front_handle(&[PANEL, past(0.0101), BAR]).unwrap().0, [2]);
        let above = |d: f32| ([0.02, 0.1, 0.38 + d], [0.05, 0.12, 0.4 + d]);
        assert_eq!(
            front_handle(&[PANEL, above(0.0099), BAR]).unwrap().0,
            [1, 2]
        );
        assert_eq!(front_handle(&[PANEL, above(0.0101), BAR]).unwrap().0, [2]);
        // Two panels make one face; a knob on either is on it.
        let other_panel = ([0.0, 0.7, 0.0], [0.02, 1.2, 0.4]);
        let knob = ([0.02, 0.9, 0.1], [0.05, 0.93, 0.13]);
        let (pieces, _) = front_handle(&[PANEL, other_panel, knob, BAR]).unwrap();
        assert_eq!(pieces, [2, 3]);
        // Without a panel, the bar is the face and nothing stands out of it.
        assert_eq!(front_handle(&[BAR, STEMS[0], STEMS[1]]), None);
    }
}
