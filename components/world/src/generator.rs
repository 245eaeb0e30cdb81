//! Seeded procedural generation of articulated furniture.
//!
//! Every object is a [`CabinetLayout`]: a box-shaped body whose front (the `+x` face) is tiled by
//! cells, each closed by a hinged door, a drawer or a fixed panel, with handles of one
//! [`HandleStyle`]. The seven [`Category`] generators differ in proportions and cell layouts.
//!
//! Splits: [`Split::Train`] and [`Split::Test`] sample shape parameters from disjoint ranges
//! ([`ShapeRanges`]), handle dimensions included, and each category's train split never uses
//! its held-out handle style ([`GeneratorConfig::held_out_handles`]), so test objects are unseen
//! in shape and handle size, and some in their category's pairing with a handle style. Every
//! style is held out somewhere yet seen elsewhere: holding one style out everywhere would make
//! a part class the segmenter is tested on but never taught.
//!
//! ```
//! use parta_world::{Category, Generator, GeneratorConfig, Split};
//! let generator = Generator::new(GeneratorConfig::default()).unwrap();
//! let a = generator.generate(Category::Microwave, Split::Train, 7);
//! let b = generator.generate(Category::Microwave, Split::Train, 7);
//! assert_eq!(a, b); // same seed, same object
//! a.validate().unwrap();
//! ```

use serde::{Deserialize, Serialize};

use crate::error::{Result, config_err};
use crate::rng::Rng;
use crate::spec::{
    Axis, Category, HandleStyle, JointKind, JointSpec, LinkSpec, ObjectSpec, PartClass, PartSpec,
    SPEC_FORMAT_VERSION, ShapeSpec, Split,
};

/// Where a door's hinge is, seen from the front of the object.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HingeSide {
    /// Hinge on the viewer's left edge (the object's `-y` side), axis `-z`.
    Left,
    /// Hinge on the viewer's right edge (`+y`), axis `+z`.
    Right,
    /// Hinge on the top edge, axis `-y` (the door swings up).
    Top,
    /// Hinge on the bottom edge, axis `+y` (the door swings down, like an oven's).
    Bottom,
}

/// Handle geometry of one front (m).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HandleParams {
    /// Style.
    pub style: HandleStyle,
    /// Bar length, or recess length (m).
    pub length: f32,
    /// Bar cross-section side (m).
    pub thickness: f32,
    /// Gap between the front's face and the bar's back face, or knob stem length (m).
    pub standoff: f32,
    /// Knob radius (m).
    pub knob_radius: f32,
    /// Distance from the free edge to the handle's centre line (m); drawers centre the handle.
    pub inset: f32,
}

/// Joint parameters of one front.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrontJoint {
    /// Upper limit (rad for doors, m for drawers); lower is 0.
    pub upper: f32,
    /// Dry friction (N·m for doors, N for drawers).
    pub friction: f32,
    /// Initial position (rad or m), in `[0, upper]`.
    pub initial: f32,
    /// Mass of the moving link (kg).
    pub mass: f32,
}

/// What closes a cell of the front.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Front {
    /// A hinged door.
    Door {
        /// Hinge edge.
        hinge: HingeSide,
        /// Handle.
        handle: HandleParams,
        /// Joint.
        joint: FrontJoint,
    },
    /// A drawer sliding along `+x`.
    Drawer {
        /// Handle.
        handle: HandleParams,
        /// Joint.
        joint: FrontJoint,
    },
    /// A fixed panel (control strip); part of the body.
    Panel,
}

/// A rectangle of the front face (`y` and `z` ranges, object frame, m) and what closes it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Cell {
    /// `[min, max]` along `y` (m).
    pub y: [f32; 2],
    /// `[min, max]` along `z` (m).
    pub z: [f32; 2],
    /// The door, drawer or panel.
    pub front: Front,
}

/// A box body with an open front tiled by cells; the builder behind every category.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CabinetLayout {
    /// Body size along `y` (m).
    pub width: f32,
    /// Body size along `z` (m).
    pub height: f32,
    /// Body size along `x` (m); the front face is at `x = depth / 2`.
    pub depth: f32,
    /// Height of the body's bottom above the floor (m).
    pub z_base: f32,
    /// Wall and divider thickness (m).
    pub wall: f32,
    /// Thickness of doors' and drawers' front panels (m).
    pub front_thickness: f32,
    /// Gap between neighbouring fronts (m).
    pub gap: f32,
    /// Extra shapes of the body (legs, table top).
    pub extra_body_shapes: Vec<ShapeSpec>,
    /// Cells tiling `[-width/2, width/2] × [z_base, z_base + height]`.
    pub cells: Vec<Cell>,
}

fn boxs(lo: [f32; 3], hi: [f32; 3]) -> ShapeSpec {
    ShapeSpec::Box {
        center: [
            0.5 * (lo[0] + hi[0]),
            0.5 * (lo[1] + hi[1]),
            0.5 * (lo[2] + hi[2]),
        ],
        half_extents: [
            0.5 * (hi[0] - lo[0]).abs(),
            0.5 * (hi[1] - lo[1]).abs(),
            0.5 * (hi[2] - lo[2]).abs(),
        ],
    }
}

/// Orientation of a handle on its front.
#[derive(Clone, Copy, PartialEq)]
enum Along {
    Y,
    Z,
}

impl CabinetLayout {
    /// Builds the object: body link first, then one link per door or drawer, part ids from 1.
    pub fn build(&self, name: &str, category: Category, split: Split, seed: u64) -> ObjectSpec {
        let (w, h, d, t) = (self.width, self.height, self.depth, self.wall);
        let z0 = self.z_base;
        let z1 = z0 + h;
        let xb = -0.5 * d;
        let xf = 0.5 * d;
        let mut body = vec![
            boxs([xb, -0.5 * w, z0], [xb + t, 0.5 * w, z1]),
            boxs([xb, -0.5 * w, z0], [xf, -0.5 * w + t, z1]),
            boxs([xb, 0.5 * w - t, z0], [xf, 0.5 * w, z1]),
            boxs([xb + t, -0.5 * w + t, z0], [xf, 0.5 * w - t, z0 + t]),
            boxs([xb + t, -0.5 * w + t, z1 - t], [xf, 0.5 * w - t, z1]),
        ];
        let eps = 1e-4;
        for c in &self.cells {
            if c.y[0] > -0.5 * w + eps {
                body.push(boxs(
                    [xb + t, c.y[0] - 0.5 * t, c.z[0]],
                    [xf, c.y[0] + 0.5 * t, c.z[1]],
                ));
            }
            if c.z[0] > z0 + eps {
                body.push(boxs(
                    [xb + t, c.y[0], c.z[0] - 0.5 * t],
                    [xf, c.y[1], c.z[0] + 0.5 * t],
                ));
            }
            if matches!(c.front, Front::Panel) {
                body.push(boxs(
                    [xf, c.y[0] + 0.5 * self.gap, c.z[0] + 0.5 * self.gap],
                    [
                        xf + self.front_thickness,
                        c.y[1] - 0.5 * self.gap,
                        c.z[1] - 0.5 * self.gap,
                    ],
                ));
            }
        }
        body.extend(self.extra_body_shapes.iter().cloned());
        let mut next_id = 1u16;
        let mut take_id = || {
            let id = next_id;
            next_id += 1;
            id
        };
        let mut links = vec![LinkSpec {
            name: "body".into(),
            joint: None,
            mass: 20.0,
            parts: vec![PartSpec {
                id: take_id(),
                name: "body".into(),
                class: PartClass::Other,
                shapes: body,
            }],
        }];
        let (mut n_doors, mut n_drawers) = (0, 0);
        for c in &self.cells {
            let g = 0.5 * self.gap;
            let (ry, rz) = ([c.y[0] + g, c.y[1] - g], [c.z[0] + g, c.z[1] - g]);
            let ft = self.front_thickness;
            match &c.front {
                Front::Panel => {}
                Front::Door {
                    hinge,
                    handle,
                    joint,
                } => {
                    let (origin, axis, hpos, along) = match hinge {
                        HingeSide::Left => (
                            [xf, ry[0], 0.5 * (rz[0] + rz[1])],
                            [0.0, 0.0, -1.0],
                            [ry[1] - handle.inset, 0.5 * (rz[0] + rz[1])],
                            Along::Z,
                        ),
                        HingeSide::Right => (
                            [xf, ry[1], 0.5 * (rz[0] + rz[1])],
                            [0.0, 0.0, 1.0],
                            [ry[0] + handle.inset, 0.5 * (rz[0] + rz[1])],
                            Along::Z,
                        ),
                        // Top and bottom hinges sit on the panel's *outer* edge, as on real
                        // ovens and dishwashers: the panel then swings out without ever
                        // dipping past the hinge line, where the floor or the front below is
                        // 2 mm away (a hinge on the inner edge put the outer edge into the
                        // floor at ~0.1 rad).
                        HingeSide::Top => (
                            [xf + ft, 0.5 * (ry[0] + ry[1]), rz[1]],
                            [0.0, -1.0, 0.0],
                            [0.5 * (ry[0] + ry[1]), rz[0] + handle.inset],
                            Along::Y,
                        ),
                        HingeSide::Bottom => (
                            [xf + ft, 0.5 * (ry[0] + ry[1]), rz[0]],
                            [0.0, 1.0, 0.0],
                            [0.5 * (ry[0] + ry[1]), rz[1] - handle.inset],
                            Along::Y,
                        ),
                    };
                    let name = format!("door_{n_doors}");
                    n_doors += 1;
                    let mut parts = vec![PartSpec {
                        id: take_id(),
                        name: name.clone(),
                        class: PartClass::HingeDoor,
                        shapes: front_panel(xf, ft, ry, rz, handle, hpos, along),
                    }];
                    if let Some(p) = handle_part(xf + ft, ry, rz, handle, hpos, along, &name) {
                        parts.push(PartSpec { id: take_id(), ..p });
                    }
                    // The drawn range, shortened where a protruding handle would swing past
                    // the hinge line (into the floor or the front below) before its end; the
                    // initial opening keeps its fraction of the range.
                    let upper = match hinge {
                        HingeSide::Top | HingeSide::Bottom => joint
                            .upper
                            .min(flap_swing_limit(&parts, origin, *hinge) - FLAP_LIMIT_MARGIN),
                        HingeSide::Left | HingeSide::Right => joint.upper,
                    };
                    let initial = joint.initial * (upper / joint.upper.max(f32::EPSILON));
                    links.push(LinkSpec {
                        name,
                        joint: Some(JointSpec {
                            kind: JointKind::Revolute,
                            parent: 0,
                            origin,
                            axis,
                            limits: [0.0, upper],
                            friction: joint.friction,
                            initial: initial.clamp(0.0, upper),
                        }),
                        mass: joint.mass,
                        parts,
                    });
                }
                Front::Drawer { handle, joint } => {
                    let name = format!("drawer_{n_drawers}");
                    n_drawers += 1;
                    let hpos = [0.5 * (ry[0] + ry[1]), 0.5 * (rz[0] + rz[1])];
                    let mut shapes = front_panel(xf, ft, ry, rz, handle, hpos, Along::Y);
                    // The tray behind the front: bottom, sides, back (1 cm boards).
                    let b = 0.01;
                    let iy = [c.y[0] + t + 0.004, c.y[1] - t - 0.004];
                    let iz = [c.z[0] + t + 0.004, c.z[1] - t - 0.004];
                    let depth_in = 0.85 * (d - t);
                    let xr = xf - depth_in;
                    if iy[1] - iy[0] > 3.0 * b && iz[1] - iz[0] > 2.0 * b {
                        shapes.push(boxs([xr, iy[0], iz[0]], [xf, iy[1], iz[0] + b]));
                        shapes.push(boxs([xr, iy[0], iz[0] + b], [xf, iy[0] + b, iz[1]]));
                        shapes.push(boxs([xr, iy[1] - b, iz[0] + b], [xf, iy[1], iz[1]]));
                        shapes.push(boxs([xr, iy[0] + b, iz[0] + b], [xr + b, iy[1] - b, iz[1]]));
                    }
                    let mut parts = vec![PartSpec {
                        id: take_id(),
                        name: name.clone(),
                        class: PartClass::SliderDrawer,
                        shapes,
                    }];
                    if let Some(p) = handle_part(xf + ft, ry, rz, handle, hpos, Along::Y, &name) {
                        parts.push(PartSpec { id: take_id(), ..p });
                    }
                    let upper = joint.upper.min(0.95 * depth_in);
                    links.push(LinkSpec {
                        name,
                        joint: Some(JointSpec {
                            kind: JointKind::Prismatic,
                            parent: 0,
                            origin: [xf, hpos[0], hpos[1]],
                            axis: [1.0, 0.0, 0.0],
                            limits: [0.0, upper],
                            friction: joint.friction,
                            initial: joint.initial.clamp(0.0, upper),
                        }),
                        mass: joint.mass,
                        parts,
                    });
                }
            }
        }
        ObjectSpec {
            format_version: SPEC_FORMAT_VERSION,
            name: name.into(),
            category,
            split,
            seed,
            links,
        }
    }
}

/// Kept between a flap's swing limit and the drawn upper limit (rad).
const FLAP_LIMIT_MARGIN: f32 = 0.05;

/// The largest opening (rad) of a top- or bottom-hinged door at which no corner of its shapes
/// has swung past the hinge's horizontal plane (below it for a bottom hinge, above it for a
/// top hinge), so the door never reaches the floor, a worktop or the front beside the hinge.
/// Panel corners behind the hinge (the hinge is on the outer face) move away from the plane;
/// only what protrudes in front of it (the handle) bounds the swing: a corner `dx` in front of
/// the hinge and `dz` from it along the door reaches the plane at `atan2(dz, dx)`.
fn flap_swing_limit(parts: &[PartSpec], hinge: [f32; 3], side: HingeSide) -> f32 {
    let toward_door = if side == HingeSide::Bottom { 1.0 } else { -1.0 };
    let mut limit = std::f32::consts::FRAC_PI_2;
    for shape in parts.iter().flat_map(|p| &p.shapes) {
        let (lo, hi) = shape.aabb();
        for x in [lo[0], hi[0]] {
            for z in [lo[2], hi[2]] {
                let dx = x - hinge[0];
                let dz = (z - hinge[2]) * toward_door;
                if dx > 1e-6 {
                    limit = limit.min(dz.max(0.0).atan2(dx));
                }
            }
        }
    }
    limit
}

/// The front panel of a door or drawer (`x` from `xf` to `xf + ft`), with a finger pocket
/// when the handle is recessed.
fn front_panel(
    xf: f32,
    ft: f32,
    ry: [f32; 2],
    rz: [f32; 2],
    handle: &HandleParams,
    hpos: [f32; 2],
    along: Along,
) -> Vec<ShapeSpec> {
    if handle.style != HandleStyle::Recessed {
        return vec![boxs([xf, ry[0], rz[0]], [xf + ft, ry[1], rz[1]])];
    }
    let (ly, lz) = match along {
        Along::Y => (handle.length, 0.03),
        Along::Z => (0.03, handle.length),
    };
    let m = 0.01;
    let hy = [
        (hpos[0] - 0.5 * ly).max(ry[0] + m),
        (hpos[0] + 0.5 * ly).min(ry[1] - m),
    ];
    let hz = [
        (hpos[1] - 0.5 * lz).max(rz[0] + m),
        (hpos[1] + 0.5 * lz).min(rz[1] - m),
    ];
    let xm = xf + 0.35 * ft;
    let xo = xf + ft;
    vec![
        boxs([xf, ry[0], rz[0]], [xm, ry[1], rz[1]]),
        boxs([xm, ry[0], rz[0]], [xo, hy[0], rz[1]]),
        boxs([xm, hy[1], rz[0]], [xo, ry[1], rz[1]]),
        boxs([xm, hy[0], rz[0]], [xo, hy[1], hz[0]]),
        boxs([xm, hy[0], hz[1]], [xo, hy[1], rz[1]]),
    ]
}

/// The handle part (bar or knob) on a front whose outer face is at `x = xo`; the id is set by
/// the caller.
fn handle_part(
    xo: f32,
    ry: [f32; 2],
    rz: [f32; 2],
    handle: &HandleParams,
    hpos: [f32; 2],
    along: Along,
    owner: &str,
) -> Option<PartSpec> {
    let name = format!("{owner}_handle");
    match handle.style {
        HandleStyle::Bar => {
            let span = match along {
                Along::Y => ry[1] - ry[0],
                Along::Z => rz[1] - rz[0],
            };
            let len = handle.length.min(0.8 * span);
            let bt = handle.thickness;
            let xbar = [xo + handle.standoff, xo + handle.standoff + bt];
            let post = 0.8 * bt;
            let mut shapes = Vec::with_capacity(3);
            let (c0, c1) = (-0.5 * len, 0.5 * len);
            match along {
                Along::Y => {
                    shapes.push(boxs(
                        [xbar[0], hpos[0] + c0, hpos[1] - 0.5 * bt],
                        [xbar[1], hpos[0] + c1, hpos[1] + 0.5 * bt],
                    ));
                    for e in [c0 + 0.5 * post, c1 - 0.5 * post] {
                        shapes.push(boxs(
                            [xo, hpos[0] + e - 0.5 * post, hpos[1] - 0.5 * post],
                            [xbar[0], hpos[0] + e + 0.5 * post, hpos[1] + 0.5 * post],
                        ));
                    }
                }
                Along::Z => {
                    shapes.push(boxs(
                        [xbar[0], hpos[0] - 0.5 * bt, hpos[1] + c0],
                        [xbar[1], hpos[0] + 0.5 * bt, hpos[1] + c1],
                    ));
                    for e in [c0 + 0.5 * post, c1 - 0.5 * post] {
                        shapes.push(boxs(
                            [xo, hpos[0] - 0.5 * post, hpos[1] + e - 0.5 * post],
                            [xbar[0], hpos[0] + 0.5 * post, hpos[1] + e + 0.5 * post],
                        ));
                    }
                }
            }
            Some(PartSpec {
                id: 0,
                name,
                class: PartClass::LineFixedHandle,
                shapes,
            })
        }
        HandleStyle::Knob => {
            let r = handle.knob_radius;
            let hh = 0.012;
            let stem = handle.standoff.max(0.01);
            Some(PartSpec {
                id: 0,
                name,
                class: PartClass::RoundFixedHandle,
                shapes: vec![
                    ShapeSpec::Cylinder {
                        center: [xo + 0.5 * stem, hpos[0], hpos[1]],
                        axis: Axis::X,
                        half_height: 0.5 * stem,
                        radius: 0.4 * r,
                    },
                    ShapeSpec::Cylinder {
                        center: [xo + stem + hh, hpos[0], hpos[1]],
                        axis: Axis::X,
                        half_height: hh,
                        radius: r,
                    },
                ],
            })
        }
        HandleStyle::Recessed | HandleStyle::None => None,
    }
}

/// Ranges of the shape parameters of one split (m unless noted).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ShapeRanges {
    /// Uniform scale applied to each category's nominal body size (unitless).
    pub size_scale: [f32; 2],
    /// Bar length (m).
    pub bar_length: [f32; 2],
    /// Bar cross-section (m).
    pub bar_thickness: [f32; 2],
    /// Bar standoff from the front face (m).
    pub standoff: [f32; 2],
    /// Front panel thickness (m).
    pub front_thickness: [f32; 2],
    /// Knob radius (m).
    pub knob_radius: [f32; 2],
    /// Handle inset from a door's free edge (m).
    pub handle_inset: [f32; 2],
}

impl ShapeRanges {
    /// The training ranges.
    pub fn train() -> Self {
        Self {
            size_scale: [0.85, 1.05],
            bar_length: [0.10, 0.18],
            bar_thickness: [0.010, 0.014],
            standoff: [0.032, 0.042],
            front_thickness: [0.018, 0.026],
            knob_radius: [0.014, 0.019],
            handle_inset: [0.04, 0.06],
        }
    }

    /// The test ranges: disjoint from [`ShapeRanges::train`] in every parameter.
    pub fn test() -> Self {
        Self {
            size_scale: [1.05, 1.2],
            bar_length: [0.18, 0.26],
            bar_thickness: [0.014, 0.018],
            standoff: [0.042, 0.05],
            front_thickness: [0.026, 0.032],
            knob_radius: [0.019, 0.024],
            handle_inset: [0.06, 0.08],
        }
    }

    fn validate(&self, split: &str) -> Result<()> {
        let fields = [
            ("size_scale", self.size_scale),
            ("bar_length", self.bar_length),
            ("bar_thickness", self.bar_thickness),
            ("standoff", self.standoff),
            ("front_thickness", self.front_thickness),
            ("knob_radius", self.knob_radius),
            ("handle_inset", self.handle_inset),
        ];
        for (name, [lo, hi]) in fields {
            if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && lo <= hi) {
                return Err(config_err(
                    format!("{split}.{name}"),
                    format!("[{lo}, {hi}] is not a positive interval"),
                ));
            }
        }
        Ok(())
    }
}

/// Settings of the generator; defaults in [`GeneratorConfig::default`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GeneratorConfig {
    /// Shape ranges of the train split.
    pub train: ShapeRanges,
    /// Shape ranges of the test split.
    pub test: ShapeRanges,
    /// Per category, the handle style only its test split uses. A category that is not listed
    /// holds none out; listing one twice is refused.
    pub held_out_handles: Vec<(Category, HandleStyle)>,
    /// Door friction range (N·m).
    pub door_friction: [f32; 2],
    /// Drawer friction range (N).
    pub drawer_friction: [f32; 2],
    /// Initial joint position as a fraction of the upper limit.
    pub initial_open: [f32; 2],
}

impl Default for GeneratorConfig {
    fn default() -> Self {
        Self {
            train: ShapeRanges::train(),
            test: ShapeRanges::test(),
            // Each style is held out from one or two categories and taught by the rest. Storage
            // furniture and ovens keep the knob held out, as every category did until
            // 2026-12-25, so their train objects (the main job's default object among them)
            // are the ones of before.
            held_out_handles: vec![
                (Category::StorageFurniture, HandleStyle::Knob),
                (Category::Table, HandleStyle::Bar),
                (Category::Dishwasher, HandleStyle::Recessed),
                (Category::Microwave, HandleStyle::None),
                (Category::Oven, HandleStyle::Knob),
                (Category::Refrigerator, HandleStyle::Bar),
                (Category::Safe, HandleStyle::None),
            ],
            door_friction: [0.3, 1.0],
            drawer_friction: [1.0, 4.0],
            initial_open: [0.0, 0.3],
        }
    }
}

/// The procedural object generator.
#[derive(Clone, Debug)]
pub struct Generator {
    config: GeneratorConfig,
}

struct Ctx<'a> {
    rng: Rng,
    r: &'a ShapeRanges,
    cfg: &'a GeneratorConfig,
    style: HandleStyle,
    front_thickness: f32,
    handle: HandleParams,
}

impl Ctx<'_> {
    fn door(&mut self, hinge: HingeSide, mass: [f32; 2]) -> Front {
        let mass = self.rng.range(mass);
        let upper = match hinge {
            HingeSide::Left | HingeSide::Right => self.rng.range([1.4, 1.9]),
            HingeSide::Top | HingeSide::Bottom => self.rng.range([1.2, 1.5]),
        };
        let friction = self.rng.range(self.cfg.door_friction);
        let initial = upper * self.rng.range(self.cfg.initial_open);
        Front::Door {
            hinge,
            handle: self.handle.clone(),
            joint: FrontJoint {
                upper,
                friction,
                initial,
                mass,
            },
        }
    }

    fn drawer(&mut self, depth: f32, mass: [f32; 2]) -> Front {
        let mass = self.rng.range(mass);
        let upper = self.rng.range([0.6, 0.8]) * depth;
        let friction = self.rng.range(self.cfg.drawer_friction);
        let initial = upper * self.rng.range(self.cfg.initial_open);
        Front::Drawer {
            handle: self.handle.clone(),
            joint: FrontJoint {
                upper,
                friction,
                initial,
                mass,
            },
        }
    }

    fn side_hinge(&mut self) -> HingeSide {
        self.rng.pick(&[HingeSide::Left, HingeSide::Right])
    }
}

impl Generator {
    /// A generator; fails if a range of the config is not a positive interval.
    pub fn new(config: GeneratorConfig) -> Result<Self> {
        config.train.validate("train")?;
        config.test.validate("test")?;
        for (name, [lo, hi]) in [
            ("door_friction", config.door_friction),
            ("drawer_friction", config.drawer_friction),
            ("initial_open", config.initial_open),
        ] {
            if !(lo.is_finite() && hi.is_finite() && lo >= 0.0 && lo <= hi) {
                return Err(config_err(
                    name,
                    format!("[{lo}, {hi}] is not an interval ≥ 0"),
                ));
            }
        }
        if config.initial_open[1] > 1.0 {
            return Err(config_err("initial_open", "fractions must be ≤ 1"));
        }
        for (i, (category, _)) in config.held_out_handles.iter().enumerate() {
            if config.held_out_handles[..i]
                .iter()
                .any(|(c, _)| c == category)
            {
                return Err(config_err(
                    "held_out_handles",
                    format!("{} is listed twice", category_name(*category)),
                ));
            }
        }
        Ok(Self { config })
    }

    /// The configuration.
    pub fn config(&self) -> &GeneratorConfig {
        &self.config
    }

    /// The handle style `category`'s train split never uses, if any.
    pub fn held_out_handle(&self, category: Category) -> Option<HandleStyle> {
        self.config
            .held_out_handles
            .iter()
            .find(|(c, _)| *c == category)
            .map(|(_, style)| *style)
    }

    /// The handle styles objects of `category` in `split` are drawn from.
    pub fn handle_styles(&self, category: Category, split: Split) -> Vec<HandleStyle> {
        let held_out = match split {
            Split::Test => None,
            Split::Train => self.held_out_handle(category),
        };
        HandleStyle::ALL
            .into_iter()
            .filter(|s| Some(*s) != held_out)
            .collect()
    }

    /// An object of a category chosen by the seed.
    pub fn generate_any(&self, split: Split, seed: u64) -> ObjectSpec {
        let category = Category::ALL[Rng::new_mixed(seed ^ 0xC47E_6021).index(Category::ALL.len())];
        self.generate(category, split, seed)
    }

    /// The object of `category` for `split` and `seed`: equal inputs give equal specs.
    pub fn generate(&self, category: Category, split: Split, seed: u64) -> ObjectSpec {
        self.layout(category, split, seed).build(
            &format!("{}-{}-{seed}", category_name(category), split_name(split)),
            category,
            split,
            seed,
        )
    }

    /// The layout behind [`Generator::generate`], for callers that want to edit it.
    pub fn layout(&self, category: Category, split: Split, seed: u64) -> CabinetLayout {
        let r = match split {
            Split::Train => &self.config.train,
            Split::Test => &self.config.test,
        };
        let mut rng = Rng::new_mixed(seed.wrapping_mul(0x2545_F491_4F6C_DD1D) ^ category as u64);
        let styles = self.handle_styles(category, split);
        let style = rng.pick(&styles);
        let handle = HandleParams {
            style,
            length: rng.range(r.bar_length),
            thickness: rng.range(r.bar_thickness),
            standoff: rng.range(r.standoff),
            knob_radius: rng.range(r.knob_radius),
            inset: rng.range(r.handle_inset),
        };
        let front_thickness = rng.range(r.front_thickness);
        let mut c = Ctx {
            rng,
            r,
            cfg: &self.config,
            style,
            front_thickness,
            handle,
        };
        let s = c.rng.range(c.r.size_scale);
        let gap = 0.004;
        let _ = c.style;
        match category {
            Category::StorageFurniture => storage_furniture(&mut c, s, gap),
            Category::Table => table(&mut c, s, gap),
            Category::Dishwasher => dishwasher(&mut c, s, gap),
            Category::Microwave => microwave(&mut c, s, gap),
            Category::Oven => oven(&mut c, s, gap),
            Category::Refrigerator => refrigerator(&mut c, s, gap),
            Category::Safe => safe(&mut c, s, gap),
        }
    }
}

/// The storage furniture layout: its draws from `c`, in their order (existing seeds
/// name existing objects), at size scale `s` and front gap `gap`.
fn storage_furniture(c: &mut Ctx<'_>, s: f32, gap: f32) -> CabinetLayout {
    let w = s * c.rng.range([0.5, 0.95]);
    let h = s * c.rng.range([0.5, 1.25]);
    let d = s * c.rng.range([0.38, 0.55]);
    let cols = if w > 0.7 && c.rng.chance(0.6) { 2 } else { 1 };
    let max_rows = ((h / 0.2) as usize).clamp(1, 3);
    let rows = 1 + c.rng.index(max_rows);
    let mut cells = Vec::new();
    for col in 0..cols {
        let y = [
            -0.5 * w + w * col as f32 / cols as f32,
            -0.5 * w + w * (col + 1) as f32 / cols as f32,
        ];
        for row in 0..rows {
            let z = [
                h * row as f32 / rows as f32,
                h * (row + 1) as f32 / rows as f32,
            ];
            let ch = z[1] - z[0];
            let p_drawer = if ch < 0.4 { 0.6 } else { 0.2 };
            let front = if c.rng.chance(p_drawer) {
                c.drawer(d, [1.0, 2.5])
            } else {
                let hinge = if cols == 1 {
                    c.side_hinge()
                } else if col == 0 {
                    HingeSide::Left
                } else {
                    HingeSide::Right
                };
                c.door(hinge, [1.0, 3.0])
            };
            cells.push(Cell { y, z, front });
        }
    }
    CabinetLayout {
        width: w,
        height: h,
        depth: d,
        z_base: 0.0,
        wall: 0.018,
        front_thickness: c.front_thickness,
        gap,
        extra_body_shapes: vec![],
        cells,
    }
}

/// The table layout: its draws from `c`, in their order (existing seeds
/// name existing objects), at size scale `s` and front gap `gap`.
fn table(c: &mut Ctx<'_>, s: f32, gap: f32) -> CabinetLayout {
    let tw = s * c.rng.range([0.8, 1.3]);
    let td = s * c.rng.range([0.5, 0.75]);
    let th = c.rng.range([0.70, 0.78]);
    let top = 0.03;
    let apron_h = 0.15;
    let (w, d) = (tw - 0.1, td - 0.16);
    let z_base = th - top - apron_h;
    let n = if w > 0.9 && c.rng.chance(0.5) { 2 } else { 1 };
    let mut cells = Vec::new();
    for i in 0..n {
        let y = [
            -0.5 * w + w * i as f32 / n as f32,
            -0.5 * w + w * (i + 1) as f32 / n as f32,
        ];
        let front = c.drawer(d, [1.0, 2.0]);
        cells.push(Cell {
            y,
            z: [z_base, z_base + apron_h],
            front,
        });
    }
    let leg = 0.05;
    let mut extra = vec![boxs(
        [-0.5 * td, -0.5 * tw, th - top],
        [0.5 * td - 0.02, 0.5 * tw, th],
    )];
    for sx in [-1.0f32, 1.0] {
        for sy in [-1.0f32, 1.0] {
            let cx = sx * (0.5 * d - 0.5 * leg);
            let cy = sy * (0.5 * w - 0.5 * leg);
            extra.push(boxs(
                [cx - 0.5 * leg, cy - 0.5 * leg, 0.0],
                [cx + 0.5 * leg, cy + 0.5 * leg, z_base],
            ));
        }
    }
    CabinetLayout {
        width: w,
        height: apron_h,
        depth: d,
        z_base,
        wall: 0.018,
        front_thickness: c.front_thickness,
        gap,
        extra_body_shapes: extra,
        cells,
    }
}

/// The dishwasher layout: its draws from `c`, in their order (existing seeds
/// name existing objects), at size scale `s` and front gap `gap`.
fn dishwasher(c: &mut Ctx<'_>, s: f32, gap: f32) -> CabinetLayout {
    let w = s * c.rng.range([0.55, 0.62]);
    let h = s * c.rng.range([0.78, 0.86]);
    let d = s * c.rng.range([0.55, 0.62]);
    let strip = c.rng.range([0.08, 0.12]);
    let y = [-0.5 * w, 0.5 * w];
    let door = c.door(HingeSide::Bottom, [3.0, 5.0]);
    CabinetLayout {
        width: w,
        height: h,
        depth: d,
        z_base: 0.0,
        wall: 0.02,
        front_thickness: c.front_thickness,
        gap,
        extra_body_shapes: vec![],
        cells: vec![
            Cell {
                y,
                z: [0.0, h - strip],
                front: door,
            },
            Cell {
                y,
                z: [h - strip, h],
                front: Front::Panel,
            },
        ],
    }
}

/// The microwave layout: its draws from `c`, in their order (existing seeds
/// name existing objects), at size scale `s` and front gap `gap`.
fn microwave(c: &mut Ctx<'_>, s: f32, gap: f32) -> CabinetLayout {
    let w = s * c.rng.range([0.45, 0.62]);
    let h = s * c.rng.range([0.27, 0.36]);
    let d = s * c.rng.range([0.34, 0.45]);
    let split_y = -0.5 * w + c.rng.range([0.68, 0.76]) * w;
    let door = c.door(HingeSide::Left, [0.8, 1.5]);
    CabinetLayout {
        width: w,
        height: h,
        depth: d,
        z_base: 0.0,
        wall: 0.015,
        front_thickness: c.front_thickness,
        gap,
        extra_body_shapes: vec![],
        cells: vec![
            Cell {
                y: [-0.5 * w, split_y],
                z: [0.0, h],
                front: door,
            },
            Cell {
                y: [split_y, 0.5 * w],
                z: [0.0, h],
                front: Front::Panel,
            },
        ],
    }
}

/// The oven layout: its draws from `c`, in their order (existing seeds
/// name existing objects), at size scale `s` and front gap `gap`.
fn oven(c: &mut Ctx<'_>, s: f32, gap: f32) -> CabinetLayout {
    let w = s * c.rng.range([0.55, 0.65]);
    let h = s * c.rng.range([0.62, 0.9]);
    let d = s * c.rng.range([0.55, 0.62]);
    let y = [-0.5 * w, 0.5 * w];
    let strip = c.rng.range([0.08, 0.12]);
    let door_h = c.rng.range([0.42, 0.52]).min(h - strip - 0.05);
    let mut cells = vec![Cell {
        y,
        z: [h - strip, h],
        front: Front::Panel,
    }];
    let below = h - strip - door_h;
    if below >= 0.12 {
        let drawer = c.drawer(d, [1.0, 2.0]);
        cells.push(Cell {
            y,
            z: [0.0, below],
            front: drawer,
        });
        let door = c.door(HingeSide::Bottom, [3.0, 5.0]);
        cells.push(Cell {
            y,
            z: [below, h - strip],
            front: door,
        });
    } else {
        let door = c.door(HingeSide::Bottom, [3.0, 5.0]);
        cells.push(Cell {
            y,
            z: [0.0, h - strip],
            front: door,
        });
    }
    CabinetLayout {
        width: w,
        height: h,
        depth: d,
        z_base: 0.0,
        wall: 0.025,
        front_thickness: c.front_thickness,
        gap,
        extra_body_shapes: vec![],
        cells,
    }
}

/// The refrigerator layout: its draws from `c`, in their order (existing seeds
/// name existing objects), at size scale `s` and front gap `gap`.
fn refrigerator(c: &mut Ctx<'_>, s: f32, gap: f32) -> CabinetLayout {
    let w = s * c.rng.range([0.6, 0.8]);
    let h = s * c.rng.range([1.5, 1.8]);
    let d = s * c.rng.range([0.6, 0.72]);
    c.handle.length *= 1.8;
    let variant = c.rng.index(3);
    let cells = match variant {
        0 => {
            let hinge = c.side_hinge();
            vec![Cell {
                y: [-0.5 * w, 0.5 * w],
                z: [0.0, h],
                front: c.door(hinge, [4.0, 7.0]),
            }]
        }
        1 => {
            let hinge = c.side_hinge();
            let zs = h * c.rng.range([0.62, 0.72]);
            vec![
                Cell {
                    y: [-0.5 * w, 0.5 * w],
                    z: [0.0, zs],
                    front: c.door(hinge, [4.0, 6.0]),
                },
                Cell {
                    y: [-0.5 * w, 0.5 * w],
                    z: [zs, h],
                    front: c.door(hinge, [2.0, 3.0]),
                },
            ]
        }
        _ => {
            let ys = c.rng.range([-0.08, 0.08]) * w;
            vec![
                Cell {
                    y: [-0.5 * w, ys],
                    z: [0.0, h],
                    front: c.door(HingeSide::Left, [3.0, 5.0]),
                },
                Cell {
                    y: [ys, 0.5 * w],
                    z: [0.0, h],
                    front: c.door(HingeSide::Right, [3.0, 5.0]),
                },
            ]
        }
    };
    CabinetLayout {
        width: w,
        height: h,
        depth: d,
        z_base: 0.0,
        wall: 0.03,
        front_thickness: c.front_thickness,
        gap,
        extra_body_shapes: vec![],
        cells,
    }
}

/// The safe layout: its draws from `c`, in their order (existing seeds
/// name existing objects), at size scale `s` and front gap `gap`.
fn safe(c: &mut Ctx<'_>, s: f32, gap: f32) -> CabinetLayout {
    let w = s * c.rng.range([0.35, 0.5]);
    let h = s * c.rng.range([0.35, 0.6]);
    let d = s * c.rng.range([0.35, 0.45]);
    let hinge = c.side_hinge();
    let door = c.door(hinge, [3.0, 6.0]);
    CabinetLayout {
        width: w,
        height: h,
        depth: d,
        z_base: 0.0,
        wall: 0.04,
        front_thickness: c.front_thickness + 0.015,
        gap,
        extra_body_shapes: vec![],
        cells: vec![Cell {
            y: [-0.5 * w, 0.5 * w],
            z: [0.0, h],
            front: door,
        }],
    }
}

fn category_name(c: Category) -> &'static str {
    match c {
        Category::StorageFurniture => "storage_furniture",
        Category::Table => "table",
        Category::Dishwasher => "dishwasher",
        Category::Microwave => "microwave",
        Category::Oven => "oven",
        Category::Refrigerator => "refrigerator",
        Category::Safe => "safe",
    }
}

fn split_name(s: Split) -> &'static str {
    match s {
        Split::Train => "train",
        Split::Test => "test",
    }
}
