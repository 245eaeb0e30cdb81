//! How the acted part opens, as far as one observation tells: the articulation of its class,
//! the outward normal of its front, and for a door or lid the line it likely turns about.
//!
//! The affordance network proposes a point, a primitive and a direction; nothing in it knows
//! that a door on a hinge can only swing one way. The segmentation does: the class gives the
//! articulation, the sensor's normals on the part's points give its front, and the part's
//! extent in its plane gives its edges. Handles sit near a door's free edge (where a hand
//! gets the most leverage), so the edge nearest the acted point is taken for the free edge and
//! the opposite one for the hinge. [`crate::choice::informed`] uses it to refuse pushes that
//! could only close the part and to pull along the opening motion (an arc for doors).

use nalgebra::{Matrix2, Unit};
use parta_schemas::{AffordanceHeader, MAX_PARTS, PartClass, PointAffordance};

use crate::geometry::{Rotation, Vec3, rotation};
use crate::progress::{Articulation, articulation, mean_normal};

/// A hinge line; `axis` is oriented so that a positive rotation about it opens the part.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hinge {
    /// A point on the line (m, world frame).
    pub point: Vec3,
    /// Unit direction of the line.
    pub axis: Vec3,
}

impl Hinge {
    /// The rotation by `angle` (rad) about the hinge, as (rotation, translation) of a rigid
    /// motion: `p ↦ r p + t`.
    pub fn motion(&self, angle: f64) -> (Rotation, Vec3) {
        let r = Rotation::from_axis_angle(&Unit::new_normalize(self.axis), angle);
        (r, self.point - r * self.point)
    }
}

/// How one observed part opens.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Opening {
    /// The part's instance in the message.
    pub instance: u16,
    /// Rotation (door, lid) or translation (drawer).
    pub articulation: Articulation,
    /// Outward unit normal of the part's front (mean sensor normal of its points).
    pub outward: Vec3,
    /// Revolute parts: the likely hinge.
    pub hinge: Option<Hinge>,
}

impl Opening {
    /// The unit direction in which the part's surface at `p` moves as the part opens: the
    /// outward normal for a drawer, the tangent of the swing for a door (the outward normal
    /// where `p` lies on the hinge line).
    pub fn direction_at(&self, p: &Vec3) -> Vec3 {
        self.hinge
            .map(|h| h.axis.cross(&(p - h.point)))
            .filter(|v| v.norm() > 1e-6)
            .map_or(self.outward, |v| v.normalize())
    }
}

/// A point's position as a vector.
pub(crate) fn point_position(p: &PointAffordance) -> Vec3 {
    Vec3::new(
        p.position[0] as f64,
        p.position[1] as f64,
        p.position[2] as f64,
    )
}

/// A point's sensor normal as a vector.
pub(crate) fn point_normal(p: &PointAffordance) -> Vec3 {
    Vec3::new(p.normal[0] as f64, p.normal[1] as f64, p.normal[2] as f64)
}

/// Fewest points a part needs for its edges to mean anything.
pub const MIN_PART_POINTS: usize = 8;

/// Positions of `instance`'s points; `None` below [`MIN_PART_POINTS`].
fn instance_points(points: &[PointAffordance], instance: u16) -> Option<Vec<Vec3>> {
    let own: Vec<Vec3> = points
        .iter()
        .filter(|p| p.instance == instance as i16)
        .map(point_position)
        .collect();
    (own.len() >= MIN_PART_POINTS).then_some(own)
}

/// Share of a part's points allowed beyond each edge estimate: stray points of a neighbour
/// that the segmentation gave the part do not move its edges.
pub(crate) const EDGE_QUANTILE: f64 = 0.03;

/// The `q` quantile (0..=1) of ascending `sorted` (nearest rank; not empty).
pub(crate) fn quantile(sorted: &[f64], q: f64) -> f64 {
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[i]
}

/// Two unit vectors spanning the plane normal to `n`, the second as close as possible to
/// `toward` (falling back to world `z`, then world `y`, when `toward` is nearly along `n`).
pub fn plane_basis(n: &Vec3, toward: &Vec3) -> (Vec3, Vec3) {
    let project = |v: &Vec3| v - v.dot(n) * n;
    let v = [*toward, Vec3::z(), Vec3::y()]
        .iter()
        .map(project)
        .find(|v| v.norm() > 0.3)
        .unwrap_or_else(|| project(&Vec3::x()))
        .normalize();
    (v.cross(n), v)
}

fn class_of(header: &AffordanceHeader, instance: usize) -> Option<PartClass> {
    let count = (header.part_count as usize).min(MAX_PARTS);
    PartClass::try_from(header.parts[..count].get(instance)?.class).ok()
}

/// How articulated instance `instance` opens, judged for an action at `at` (the point decides
/// which edge is free). `None` when the instance's class does not open, or it has fewer than
/// [`MIN_PART_POINTS`] points or no usable normals.
pub fn estimate(
    header: &AffordanceHeader,
    points: &[PointAffordance],
    instance: u16,
    at: &Vec3,
) -> Option<Opening> {
    let i = instance as usize;
    let articulation = articulation(class_of(header, i)?)?;
    let own = instance_points(points, instance)?;
    let outward = mean_normal(points, i)?;
    let opening = Opening {
        instance,
        articulation,
        outward,
        hinge: None,
    };
    if articulation == Articulation::Prismatic {
        return Some(opening);
    }
    let centroid = own.iter().sum::<Vec3>() / own.len() as f64;
    // The canonical z is the part's up (object frame) even when the NPCS fit is a few
    // degrees off; projecting it onto the observed plane keeps the sharper normal.
    let up = rotation(&header.parts[i].world_from_part) * Vec3::z();
    let (u, v) = plane_basis(&outward, &up);
    let mut along_u: Vec<f64> = own.iter().map(|p| (p - centroid).dot(&u)).collect();
    let mut along_v: Vec<f64> = own.iter().map(|p| (p - centroid).dot(&v)).collect();
    along_u.sort_by(f64::total_cmp);
    along_v.sort_by(f64::total_cmp);
    let (u_lo, u_hi) = (
        quantile(&along_u, EDGE_QUANTILE),
        quantile(&along_u, 1.0 - EDGE_QUANTILE),
    );
    let (v_lo, v_hi) = (
        quantile(&along_v, EDGE_QUANTILE),
        quantile(&along_v, 1.0 - EDGE_QUANTILE),
    );
    let (pu, pv) = ((at - centroid).dot(&u), (at - centroid).dot(&v));
    // Edges as (distance of `at` to it, where the opposite edge lies, the line's direction).
    let edges = [
        (u_hi - pu, centroid + u * u_lo, v),
        (pu - u_lo, centroid + u * u_hi, v),
        (v_hi - pv, centroid + v * v_lo, u),
        (pv - v_lo, centroid + v * v_hi, u),
    ];
    let (_, point, line) = edges
        .iter()
        .copied()
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .expect("four edges");
    // Opening moves the free edge outward.
    let axis = if line.cross(&(at - point)).dot(&outward) >= 0.0 {
        line
    } else {
        -line
    };
    Some(Opening {
        hinge: Some(Hinge { point, axis }),
        ..opening
    })
}

/// The direction a line handle's bar runs in, in the plane normal to `outward`: the principal
/// axis of the handle's points there. `None` for fewer than [`MIN_PART_POINTS`] points or a
/// blob with no clear axis (a knob), where the segmentation's pose is as good a guess.
pub fn bar_direction(points: &[PointAffordance], instance: u16, outward: &Vec3) -> Option<Vec3> {
    let own = instance_points(points, instance)?;
    let centroid = own.iter().sum::<Vec3>() / own.len() as f64;
    let (u, v) = plane_basis(outward, &Vec3::z());
    let mut c = Matrix2::zeros();
    for p in &own {
        let d = p - centroid;
        let x = nalgebra::Vector2::new(d.dot(&u), d.dot(&v));
        c += x * x.transpose();
    }
    let eig = c.symmetric_eigen();
    let (major, minor) = if eig.eigenvalues[0] >= eig.eigenvalues[1] {
        (0, 1)
    } else {
        (1, 0)
    };
    // A bar is at least twice as long as it is wide: variance ratio ≥ 4.
    if eig.eigenvalues[major] < 4.0 * eig.eigenvalues[minor].max(1e-12) {
        return None;
    }
    let e = eig.eigenvectors.column(major);
    Some((u * e[0] + v * e[1]).normalize())
}

/// Where to grip a handle near `near`: on the line along `bar` through the middle of the
/// handle's points' extent across the front (at `near`'s place along it; the middle itself for
/// a knob or a bar too short to tell, `bar = None`), at the depth of its front-most point
/// along `outward`. A grasp at a surface point of the bar approaches along that point's
/// normal, which on a round bar tilts away from the door's front, and closes off the bar's
/// middle; the scripted expert's grasp (the bar's centre line, approached along the front's
/// normal) holds.
pub fn handle_grip(
    points: &[PointAffordance],
    instance: u16,
    outward: &Vec3,
    bar: Option<&Vec3>,
    near: &Vec3,
) -> Option<Vec3> {
    let own = instance_points(points, instance)?;
    // The middle of the handle's extent across the front, not its points' centroid: the
    // camera sees one post and one side of a bar more densely than the other.
    let (u, v) = plane_basis(outward, &Vec3::z());
    let span = |axis: &Vec3| {
        own.iter()
            .map(|q| q.dot(axis))
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), x| {
                (lo.min(x), hi.max(x))
            })
    };
    let ((u_lo, u_hi), (v_lo, v_hi)) = (span(&u), span(&v));
    // In the front's plane through the origin; the depth comes from the front-most point.
    let middle = u * (0.5 * (u_lo + u_hi)) + v * (0.5 * (v_lo + v_hi));
    let on_line = match bar {
        Some(b) => middle + b * (near - middle).dot(b),
        None => middle,
    };
    let front = own
        .iter()
        .map(|q| (q - on_line).dot(outward))
        .fold(f64::NEG_INFINITY, f64::max);
    Some(on_line + outward * front)
}

/// The canonical-frame rotation a line handle's grasp should use: `x` = outward, `z` along the
/// bar, `y = z × x` across it, so the fingers close across the bar
/// ([`crate::geometry::gripper_orientation`] closes them along canonical `y`).
pub fn bar_frame(outward: &Vec3, bar: &Vec3) -> Rotation {
    let z = (bar - bar.dot(outward) * outward).normalize();
    let y = z.cross(outward);
    let m = nalgebra::Matrix3::from_columns(&[*outward, y, z]);
    Rotation::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(m))
}

#[cfg(test)]
mod tests {
    use super::*;
    use parta_schemas::{PartScore, Pose};

    fn header(classes: &[PartClass]) -> AffordanceHeader {
        let mut h = AffordanceHeader {
            part_count: classes.len() as u32,
            ..Default::default()
        };
        for (i, c) in classes.iter().enumerate() {
            h.parts[i] = PartScore {
                instance: i as u16,
                class: *c as u8,
                world_from_part: Pose {
                    position: [0.0; 3],
                    orientation: [0.0, 0.0, 0.0, 1.0],
                },
                ..Default::default()
            };
        }
        h
    }

    /// A grid of points on the plane x = `x0`, y in [y0, y1], z in [z0, z1], normal +x.
    fn face(
        instance: i16,
        x0: f32,
        (y0, y1): (f32, f32),
        (z0, z1): (f32, f32),
    ) -> Vec<PointAffordance> {
        let mut out = Vec::new();
        for a in 0..=20 {
            for b in 0..=20 {
                out.push(PointAffordance {
                    position: [
                        x0,
                        y0 + (y1 - y0) * a as f32 / 20.0,
                        z0 + (z1 - z0) * b as f32 / 20.0,
                    ],
                    normal: [1.0, 0.0, 0.0],
                    instance,
                    ..Default::default()
                });
            }
        }
        out
    }

    #[test]
    fn a_handle_grip_is_the_middle_of_its_extent_at_its_front() {
        // A knob seen unevenly: many points on its left half, few on its right; its front
        // face at x = 0.56, its back (nearer the door) at x = 0.53.
        let mut points = Vec::new();
        let mut add = |x: f32, y: f32, z: f32| {
            points.push(PointAffordance {
                position: [x, y, z],
                instance: 3,
                ..Default::default()
            })
        };
        for k in 0..30 {
            add(
                0.56,
                0.30 + 0.0005 * k as f32,
                0.50 + 0.001 * (k % 5) as f32,
            );
        }
        add(0.53, 0.34, 0.50);
        add(0.55, 0.34, 0.504);
        let outward = Vec3::x();
        let grip = handle_grip(&points, 3, &outward, None, &Vec3::new(0.6, 0.31, 0.5)).unwrap();
        assert!(
            (grip - Vec3::new(0.56, 0.32, 0.502)).norm() < 1e-6,
            "the middle of y in [0.30, 0.34] and z in [0.50, 0.504], at the front: {grip:?}"
        );
        // Along a bar (here z) the grip keeps the place asked for.
        let grip = handle_grip(
            &points,
            3,
            &outward,
            Some(&Vec3::z()),
            &Vec3::new(0.6, 0.31, 0.52),
        );
        assert!((grip.unwrap() - Vec3::new(0.56, 0.32, 0.52)).norm() < 1e-6);
        assert_eq!(
            handle_grip(&points, 4, &outward, None, &Vec3::zeros()),
            None
        );
    }

    #[test]
    fn a_side_hinged_door_turns_about_the_edge_away_from_its_handle() {
        // Door: y in [0, 0.4], z in [0.2, 1.0]; handle near y = 0.37 → hinge at y = 0.
        let h = header(&[PartClass::HingeDoor]);
        let points = face(0, 0.5, (0.0, 0.4), (0.2, 1.0));
        let at = Vec3::new(0.5, 0.37, 0.6);
        let o = estimate(&h, &points, 0, &at).unwrap();
        assert_eq!(o.articulation, Articulation::Revolute);
        assert!((o.outward - Vec3::x()).norm() < 1e-9);
        let hinge = o.hinge.unwrap();
        assert!(hinge.point.y.abs() < 0.03, "hinge at y≈0: {hinge:?}");
        assert!(hinge.axis.cross(&Vec3::z()).norm() < 1e-9, "vertical axis");
        // Opening moves the handle out of the front.
        let t = o.direction_at(&at);
        assert!(t.x > 0.99, "{t:?}");
        // A point standing 4 cm proud of the face (a handle's bar) swings on a circle that
        // leans toward the hinge side; one on the hinge line does not move, and reads outward.
        let proud = Vec3::new(0.54, 0.37, 0.6);
        let t = o.direction_at(&proud);
        assert!(
            t.y < -0.05 && t.x > 0.99 && (t.norm() - 1.0).abs() < 1e-9,
            "{t:?}"
        );
        assert_eq!(o.direction_at(&hinge.point), o.outward);
        // Rotating the handle about the hinge by a small angle moves it outward.
        let (r, tr) = hinge.motion(0.1);
        let moved = r * at + tr;
        assert!(moved.x > at.x + 0.02 && moved.y < at.y, "{moved:?}");
        // The same door acted on near its other edge turns the other way.
        let at = Vec3::new(0.5, 0.03, 0.6);
        let hinge = estimate(&h, &points, 0, &at).unwrap().hinge.unwrap();
        assert!((hinge.point.y - 0.4).abs() < 0.03, "{hinge:?}");
        assert!(hinge.axis.cross(&(at - hinge.point)).dot(&Vec3::x()) > 0.0);
    }

    #[test]
    fn a_bottom_hinged_door_turns_about_its_bottom_edge() {
        // Dishwasher: wide door y in [-0.3, 0.3], z in [0.1, 0.8]; handle near the top.
        let h = header(&[PartClass::HingeDoor]);
        let points = face(0, 0.6, (-0.3, 0.3), (0.1, 0.8));
        let at = Vec3::new(0.6, 0.0, 0.77);
        let hinge = estimate(&h, &points, 0, &at).unwrap().hinge.unwrap();
        assert!((hinge.point.z - 0.1).abs() < 0.03, "{hinge:?}");
        assert!(hinge.axis.cross(&Vec3::y()).norm() < 1e-9);
        let (r, tr) = hinge.motion(0.5);
        let moved = r * at + tr;
        assert!(
            moved.x > 0.8 && moved.z < 0.7,
            "the top swings out and down: {moved:?}"
        );
    }

    #[test]
    fn drawers_open_along_their_front_normal_and_other_classes_not_at_all() {
        let h = header(&[PartClass::SliderDrawer, PartClass::LineFixedHandle]);
        let mut points = face(0, 0.5, (0.0, 0.5), (0.3, 0.5));
        for p in &mut points {
            p.normal = [0.8, 0.6, 0.0];
        }
        let at = Vec3::new(0.5, 0.25, 0.4);
        let o = estimate(&h, &points, 0, &at).unwrap();
        assert_eq!(o.articulation, Articulation::Prismatic);
        assert_eq!(o.hinge, None);
        assert!((o.direction_at(&at) - Vec3::new(0.8, 0.6, 0.0)).norm() < 1e-6);
        assert_eq!(estimate(&h, &points, 1, &at), None, "a handle has no joint");
        assert_eq!(estimate(&h, &points[..5], 0, &at), None, "too few points");
        assert_eq!(estimate(&h, &points, 7, &at), None, "no such part");
    }

    #[test]
    fn a_bar_is_found_along_its_length_and_a_knob_has_none() {
        let vertical = face(0, 0.5, (0.0, 0.02), (0.3, 0.5));
        let bar = bar_direction(&vertical, 0, &Vec3::x()).unwrap();
        assert!(bar.cross(&Vec3::z()).norm() < 1e-6, "{bar:?}");
        let horizontal = face(0, 0.5, (0.0, 0.3), (0.3, 0.32));
        let bar = bar_direction(&horizontal, 0, &Vec3::x()).unwrap();
        assert!(bar.cross(&Vec3::y()).norm() < 1e-6, "{bar:?}");
        let knob = face(0, 0.5, (0.0, 0.03), (0.3, 0.33));
        assert_eq!(bar_direction(&knob, 0, &Vec3::x()), None);
        let q = bar_frame(&Vec3::x(), &Vec3::y());
        assert!((q * Vec3::z() - Vec3::y()).norm() < 1e-9);
        assert!((q * Vec3::y() + Vec3::z()).norm() < 1e-9, "across the bar");
        assert!((q * Vec3::x() - Vec3::x()).norm() < 1e-9);
    }

    #[test]
    fn plane_basis_is_orthonormal_and_follows_the_hint() {
        for n in [Vec3::x(), Vec3::z(), Vec3::new(0.3, 0.4, 0.5).normalize()] {
            let (u, v) = plane_basis(&n, &Vec3::z());
            assert!(u.dot(&n).abs() < 1e-9 && v.dot(&n).abs() < 1e-9 && u.dot(&v).abs() < 1e-9);
            assert!((u.norm() - 1.0).abs() < 1e-9 && (v.norm() - 1.0).abs() < 1e-9);
            assert!((u.cross(&v) - n).norm() < 1e-9, "right-handed about n");
        }
        let (_, v) = plane_basis(&Vec3::x(), &Vec3::z());
        assert!((v - Vec3::z()).norm() < 1e-9);
    }
}
