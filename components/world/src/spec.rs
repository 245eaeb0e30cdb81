//! The serializable description of an articulated object, and its GAPartNet-style annotations.
//!
//! # Frames and units
//! - **Object frame**: right-handed, metres. `+x` points out of the object's front (towards a
//!   viewer standing in front of it), `+y` to the object's left (the viewer's right), `+z` up;
//!   the origin is on the floor under the centre of the body's footprint. Every coordinate in a
//!   spec is in the object frame **at rest** (all joints at `q = 0`, i.e. closed).
//! - **Link frame**: every link's frame coincides with the object frame at rest, so a link's
//!   shapes are given directly in object coordinates; a link moves only through its joint.
//! - **Joint coordinate** `q`: metres for prismatic joints, radians for revolute ones; `q = 0` is
//!   closed and `q > 0` opens the part (moves it out of the body).
//! - **Part canonical frame** ([`CanonicalFrame`]): the part's oriented bounding box in rest pose
//!   as GAPartNet defines NPCS: `p_npcs = axesᵀ (p - center) / scale`, with `scale` the box
//!   diagonal, so NPCS coordinates lie in `[-0.5, 0.5]`.
//!
//! Every part has a stable id ([`PartSpec::id`], ≥ 1) that the camera writes as its per-pixel
//! label; `0` is background (floor, nothing hit) and [`GRIPPER_LABEL`] is the gripper.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{Result, WorldError, spec_err};

/// Per-pixel label of the gripper's colliders (the part labels are `1..GRIPPER_LABEL`).
pub const GRIPPER_LABEL: u16 = u16::MAX;

/// Version of the JSON layout written by [`ObjectSpec::to_json`].
pub const SPEC_FORMAT_VERSION: u32 = 1;

/// The seven object categories of the procedural set.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Category {
    /// Cabinets and chests with a grid of doors and drawers.
    StorageFurniture,
    /// A table with drawers under its top.
    Table,
    /// A dishwasher: one bottom-hinged door.
    Dishwasher,
    /// A microwave: one side-hinged door beside a control panel.
    Microwave,
    /// An oven: a bottom-hinged door, sometimes a drawer below.
    Oven,
    /// A refrigerator: one or two tall doors.
    Refrigerator,
    /// A safe: thick walls, one side-hinged door.
    Safe,
}

impl Category {
    /// All categories, in a fixed order.
    pub const ALL: [Category; 7] = [
        Category::StorageFurniture,
        Category::Table,
        Category::Dishwasher,
        Category::Microwave,
        Category::Oven,
        Category::Refrigerator,
        Category::Safe,
    ];
}

/// Handle styles of doors and drawers.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HandleStyle {
    /// A straight bar on two posts (a GAPartNet line handle).
    Bar,
    /// A cylindrical knob on a stem (a GAPartNet round handle).
    Knob,
    /// A finger pocket cut into the front: geometry of the door itself, no handle part.
    Recessed,
    /// No handle at all.
    None,
}

impl HandleStyle {
    /// All styles, in a fixed order.
    pub const ALL: [HandleStyle; 4] = [
        HandleStyle::Bar,
        HandleStyle::Knob,
        HandleStyle::Recessed,
        HandleStyle::None,
    ];
}

/// Dataset split an object was generated for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Split {
    /// Training objects.
    Train,
    /// Test objects: other shape ranges, and a handle style never seen in training.
    Test,
}

pub use parta_schemas::PartClass;

/// A coordinate axis of the object frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Axis {
    /// The object's `x` (front normal).
    X,
    /// The object's `y` (left).
    Y,
    /// The object's `z` (up).
    Z,
}

impl Axis {
    /// The axis as a unit vector.
    pub fn unit(self) -> [f32; 3] {
        match self {
            Axis::X => [1.0, 0.0, 0.0],
            Axis::Y => [0.0, 1.0, 0.0],
            Axis::Z => [0.0, 0.0, 1.0],
        }
    }
}

/// A primitive collision and render shape, axis-aligned in the object frame at rest (m).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum ShapeSpec {
    /// A box.
    Box {
        /// Centre (object frame at rest, m).
        center: [f32; 3],
        /// Half sizes along x, y, z (m, > 0).
        half_extents: [f32; 3],
    },
    /// A cylinder.
    Cylinder {
        /// Centre (object frame at rest, m).
        center: [f32; 3],
        /// Direction of the cylinder's axis.
        axis: Axis,
        /// Half of the length along the axis (m, > 0).
        half_height: f32,
        /// Radius (m, > 0).
        radius: f32,
    },
}

impl ShapeSpec {
    /// Axis-aligned bounds `(min, max)` in the object frame at rest (m).
    pub fn aabb(&self) -> ([f32; 3], [f32; 3]) {
        let (c, h) = match *self {
            ShapeSpec::Box {
                center,
                half_extents,
            } => (center, half_extents),
            ShapeSpec::Cylinder {
                center,
                axis,
                half_height,
                radius,
            } => {
                let mut h = [radius; 3];
                h[axis as usize] = half_height;
                (center, h)
            }
        };
        (
            [c[0] - h[0], c[1] - h[1], c[2] - h[2]],
            [c[0] + h[0], c[1] + h[1], c[2] + h[2]],
        )
    }
}

/// A labelled piece of a link: a door panel, a handle, the body.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PartSpec {
    /// Stable id, unique in the object, ≥ 1 and < [`GRIPPER_LABEL`]: the per-pixel label.
    pub id: u16,
    /// Human-readable name (`door_0`, `handle_0`, ...).
    pub name: String,
    /// GAPartNet class.
    pub class: PartClass,
    /// The shapes (object frame at rest); at least one.
    pub shapes: Vec<ShapeSpec>,
}

/// Kind of an object joint.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum JointKind {
    /// A hinge: `q` in radians about `axis` through `origin`.
    Revolute,
    /// A slider: `q` in metres along `axis`.
    Prismatic,
}

/// The joint that attaches a moving link to its parent.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct JointSpec {
    /// Revolute or prismatic.
    pub kind: JointKind,
    /// Index of the parent link (smaller than the link's own index).
    pub parent: usize,
    /// A point on the joint axis (object frame at rest, m); for prismatic joints only its
    /// role as the joint frame's origin matters.
    pub origin: [f32; 3],
    /// Unit direction of the axis (object frame at rest); positive `q` turns right-handed
    /// about it (revolute) or moves along it (prismatic).
    pub axis: [f32; 3],
    /// `[lower, upper]` limits of `q` (m or rad), lower ≤ 0 ≤ upper in generated objects.
    pub limits: [f32; 2],
    /// Dry friction: the force (N) or torque (N·m) needed to move the joint; ≥ 0.
    pub friction: f32,
    /// Joint position the object starts in (m or rad), within `limits`.
    pub initial: f32,
}

/// A rigid link: the fixed body (no joint) or a moving door/drawer.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LinkSpec {
    /// Human-readable name.
    pub name: String,
    /// The joint to the parent, or `None` for the base (exactly `links[0]`), fixed to the world.
    pub joint: Option<JointSpec>,
    /// Mass (kg, > 0); spread over the link's shapes by volume.
    pub mass: f32,
    /// The labelled parts of the link; at least one.
    pub parts: Vec<PartSpec>,
}

/// A complete, reproducible articulated object.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObjectSpec {
    /// Layout version ([`SPEC_FORMAT_VERSION`]).
    pub format_version: u32,
    /// Name (`storage_furniture-train-42`).
    pub name: String,
    /// Category.
    pub category: Category,
    /// Split it was generated for.
    pub split: Split,
    /// Seed it was generated from (informative: the spec itself is the source of truth).
    pub seed: u64,
    /// Links; `links[0]` is the fixed base.
    pub links: Vec<LinkSpec>,
}

fn finite3(v: &[f32; 3]) -> bool {
    v.iter().all(|x| x.is_finite())
}

impl ObjectSpec {
    /// Checks every field; the error names the first offending one (e.g. `links[1].joint.axis`).
    pub fn validate(&self) -> Result<()> {
        if self.format_version != SPEC_FORMAT_VERSION {
            return Err(spec_err(
                "format_version",
                format!(
                    "is {}, this library reads {SPEC_FORMAT_VERSION}",
                    self.format_version
                ),
            ));
        }
        if self.links.is_empty() {
            return Err(spec_err("links", "no links: an object needs a base link"));
        }
        let mut ids = std::collections::HashSet::new();
        for (li, link) in self.links.iter().enumerate() {
            let f = |s: &str| format!("links[{li}].{s}");
            if !(link.mass.is_finite() && link.mass > 0.0) {
                return Err(spec_err(
                    f("mass"),
                    format!("{} is not a positive mass", link.mass),
                ));
            }
            match (&link.joint, li) {
                (Some(_), 0) => {
                    return Err(spec_err(
                        f("joint"),
                        "the base link (links[0]) has no joint",
                    ));
                }
                (None, i) if i > 0 => {
                    return Err(spec_err(f("joint"), "missing: only links[0] is fixed"));
                }
                (Some(j), _) => {
                    if j.parent >= li {
                        return Err(spec_err(
                            f("joint.parent"),
                            format!("{} must name an earlier link (< {li})", j.parent),
                        ));
                    }
                    if !finite3(&j.origin) {
                        return Err(spec_err(f("joint.origin"), "not finite"));
                    }
                    let n = (j.axis[0] * j.axis[0] + j.axis[1] * j.axis[1] + j.axis[2] * j.axis[2])
                        .sqrt();
                    if !(n.is_finite() && (n - 1.0).abs() < 1e-3) {
                        return Err(spec_err(
                            f("joint.axis"),
                            format!("{:?} is not a unit vector", j.axis),
                        ));
                    }
                    let [lo, hi] = j.limits;
                    if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
                        return Err(spec_err(
                            f("joint.limits"),
                            format!("[{lo}, {hi}] is not an interval"),
                        ));
                    }
                    if !(j.friction.is_finite() && j.friction >= 0.0) {
                        return Err(spec_err(f("joint.friction"), "must be finite and ≥ 0"));
                    }
                    if !(j.initial.is_finite() && j.initial >= lo && j.initial <= hi) {
                        return Err(spec_err(
                            f("joint.initial"),
                            format!("{} is outside the limits [{lo}, {hi}]", j.initial),
                        ));
                    }
                }
                (None, _) => {}
            }
            if link.parts.is_empty() {
                return Err(spec_err(f("parts"), "a link needs at least one part"));
            }
            for (pi, part) in link.parts.iter().enumerate() {
                let f = |s: &str| format!("links[{li}].parts[{pi}].{s}");
                if part.id == 0 || part.id == GRIPPER_LABEL {
                    return Err(spec_err(
                        f("id"),
                        format!(
                            "{} is reserved (0 = background, {GRIPPER_LABEL} = gripper)",
                            part.id
                        ),
                    ));
                }
                if !ids.insert(part.id) {
                    return Err(spec_err(f("id"), format!("{} is used twice", part.id)));
                }
                if part.shapes.is_empty() {
                    return Err(spec_err(f("shapes"), "a part needs at least one shape"));
                }
                for (si, shape) in part.shapes.iter().enumerate() {
                    let f = |s: &str| format!("links[{li}].parts[{pi}].shapes[{si}].{s}");
                    match shape {
                        ShapeSpec::Box {
                            center,
                            half_extents,
                        } => {
                            if !finite3(center) {
                                return Err(spec_err(f("center"), "not finite"));
                            }
                            if !half_extents.iter().all(|h| h.is_finite() && *h > 0.0) {
                                return Err(spec_err(
                                    f("half_extents"),
                                    format!("{half_extents:?} must be positive"),
                                ));
                            }
                        }
                        ShapeSpec::Cylinder {
                            center,
                            half_height,
                            radius,
                            ..
                        } => {
                            if !finite3(center) {
                                return Err(spec_err(f("center"), "not finite"));
                            }
                            if !(half_height.is_finite() && *half_height > 0.0) {
                                return Err(spec_err(f("half_height"), "must be positive"));
                            }
                            if !(radius.is_finite() && *radius > 0.0) {
                                return Err(spec_err(f("radius"), "must be positive"));
                            }
                        }
                    }
                }
            }
        }
        Ok(())
    }

    /// The spec as pretty-printed JSON.
    pub fn to_json(&self) -> String {
        // Serializing plain data (no maps with non-string keys) cannot fail.
        serde_json::to_string_pretty(self).unwrap_or_default()
    }

    /// Parses and validates a spec from JSON text.
    pub fn from_json(text: &str) -> Result<Self> {
        Self::from_json_at(text, Path::new("<string>"))
    }

    fn from_json_at(text: &str, path: &Path) -> Result<Self> {
        let spec: ObjectSpec = serde_json::from_str(text).map_err(|source| WorldError::Json {
            path: path.to_path_buf(),
            source,
        })?;
        spec.validate()?;
        Ok(spec)
    }

    /// Writes the spec as JSON to `path`.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        std::fs::write(path, self.to_json()).map_err(|source| WorldError::Io {
            path: path.to_path_buf(),
            source,
        })
    }

    /// Reads and validates a spec from a JSON file.
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| WorldError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_json_at(&text, path)
    }

    /// All parts with the index of their link, in link order.
    pub fn parts(&self) -> impl Iterator<Item = (usize, &PartSpec)> {
        self.links
            .iter()
            .enumerate()
            .flat_map(|(li, l)| l.parts.iter().map(move |p| (li, p)))
    }

    /// The GAPartNet-style annotation of every part, in link order.
    pub fn annotations(&self) -> Vec<PartAnnotation> {
        self.parts()
            .map(|(li, part)| {
                let mut lo = [f32::INFINITY; 3];
                let mut hi = [f32::NEG_INFINITY; 3];
                for s in &part.shapes {
                    let (a, b) = s.aabb();
                    for k in 0..3 {
                        lo[k] = lo[k].min(a[k]);
                        hi[k] = hi[k].max(b[k]);
                    }
                }
                PartAnnotation {
                    id: part.id,
                    name: part.name.clone(),
                    class: part.class,
                    link: li,
                    frame: CanonicalFrame::from_aabb(lo, hi, part.class),
                    joint: self.links[li]
                        .joint
                        .as_ref()
                        .map(JointAnnotation::from_spec),
                }
            })
            .collect()
    }
}

/// A part's canonical (NPCS) frame in rest pose, in the object frame.
///
/// Axes: for every class but [`PartClass::LineFixedHandle`] the canonical axes are the object
/// axes (`x` = front normal, `y` = left, `z` = up). For a line handle, `x` is the front normal,
/// `z` runs along the bar (its longer extent across the front) and `y = z × x`, so vertical and
/// horizontal bars look the same in canonical coordinates.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CanonicalFrame {
    /// Box centre (object frame at rest, m).
    pub center: [f32; 3],
    /// The canonical `x`, `y`, `z` axes as unit vectors in the object frame (`axes[0]` is x).
    pub axes: [[f32; 3]; 3],
    /// Half sizes of the box along the canonical axes (m).
    pub half_extents: [f32; 3],
    /// NPCS scale: the box diagonal (m).
    pub scale: f32,
}

impl CanonicalFrame {
    /// The frame of an axis-aligned box `[lo, hi]` (object frame) for a part of class `class`.
    pub fn from_aabb(lo: [f32; 3], hi: [f32; 3], class: PartClass) -> Self {
        let center = [
            0.5 * (lo[0] + hi[0]),
            0.5 * (lo[1] + hi[1]),
            0.5 * (lo[2] + hi[2]),
        ];
        let h = [
            0.5 * (hi[0] - lo[0]),
            0.5 * (hi[1] - lo[1]),
            0.5 * (hi[2] - lo[2]),
        ];
        let (axes, half_extents) = if class == PartClass::LineFixedHandle && h[1] > h[2] {
            // Horizontal bar: z_c = +y, x_c = +x, y_c = z_c × x_c = -z.
            (
                [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]],
                [h[0], h[2], h[1]],
            )
        } else {
            ([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], h)
        };
        let scale = 2.0 * (h[0] * h[0] + h[1] * h[1] + h[2] * h[2]).sqrt();
        Self {
            center,
            axes,
            half_extents,
            scale,
        }
    }

    /// NPCS coordinates of a point given in the same frame as `center` (object frame at rest).
    pub fn to_npcs(&self, p: [f32; 3]) -> [f32; 3] {
        let d = [
            p[0] - self.center[0],
            p[1] - self.center[1],
            p[2] - self.center[2],
        ];
        let s = if self.scale > 0.0 {
            1.0 / self.scale
        } else {
            0.0
        };
        self.axes
            .map(|a| (a[0] * d[0] + a[1] * d[1] + a[2] * d[2]) * s)
    }
}

/// The joint that moves a part (object frame at rest), enough to tell how open the part is.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct JointAnnotation {
    /// Revolute or prismatic.
    pub kind: JointKind,
    /// A point on the axis (object frame at rest, m).
    pub origin: [f32; 3],
    /// Unit axis direction (object frame at rest).
    pub axis: [f32; 3],
    /// `[lower, upper]` (m or rad).
    pub limits: [f32; 2],
}

impl JointAnnotation {
    fn from_spec(j: &JointSpec) -> Self {
        Self {
            kind: j.kind,
            origin: j.origin,
            axis: j.axis,
            limits: j.limits,
        }
    }

    /// How open a joint position is: `(q - lower) / (upper - lower)` clamped to `[0, 1]`.
    pub fn open_fraction(&self, q: f32) -> f32 {
        let span = self.limits[1] - self.limits[0];
        if span <= 0.0 {
            return 0.0;
        }
        ((q - self.limits[0]) / span).clamp(0.0, 1.0)
    }
}

/// GAPartNet-style annotation of one part.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PartAnnotation {
    /// The part's id and per-pixel label.
    pub id: u16,
    /// The part's name.
    pub name: String,
    /// GAPartNet class.
    pub class: PartClass,
    /// Index of the link the part belongs to.
    pub link: usize,
    /// Canonical frame in rest pose (object frame).
    pub frame: CanonicalFrame,
    /// The joint of the part's link (`None` for parts of the fixed base).
    pub joint: Option<JointAnnotation>,
}
