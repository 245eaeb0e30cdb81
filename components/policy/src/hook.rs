//! Hooks: how closed fingers open a door or drawer that has no handle to grasp.
//!
//! A pull needs something to close the fingers on; a flat front has nothing, and a pull or a
//! push from the front can only press it shut. An ajar part leaves a gap at its free edge:
//! the closed fingers come down from above into it, behind the panel (near the top of a door's
//! free edge, behind the top of a drawer's front), and draw the part open along its motion.
//! In the paper's vocabulary this is a push, made from behind the panel. The scripted expert
//! (`parta_collect::expert`) hooks the same way from sim truth; here everything comes from one
//! observation:
//!
//! - **Which edge is free** (doors): an ajar door's normal tilts away from the front around it
//!   (the body's frame and closed neighbours) toward its hinge side, so the free edge lies
//!   against the tilt. A door whose normal does not tilt by [`MIN_AJAR_TILT`] looks closed:
//!   there is no gap to hook.
//! - **Whether the way down is free**: no cloud point may lie in the volume the closed pads
//!   sweep coming down to the hook ([`points_in_the_way`]); a closed drawer's rail, the top
//!   panel over an inset door or a control strip over a dishwasher's door show up there.

use parta_schemas::PointAffordance;
use tracing::debug;

use crate::geometry::{Rotation, Vec3};
use crate::opening::{
    EDGE_QUANTILE, Hinge, MIN_PART_POINTS, plane_basis, point_normal, point_position, quantile,
};
use crate::progress::Articulation;
use crate::settings::PolicySettings;

/// Where and how the closed fingers hook one part.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hook {
    /// TCP at the hook (the closed pads' centre), world frame (m).
    pub tcp: Vec3,
    /// A frame whose `x` is the front's horizontal outward normal and `z` world up: as the
    /// acted part's rotation it turns the gripper ([`crate::geometry::gripper_orientation`]
    /// with the normal up) so the pads' thin side goes across the panel.
    pub frame: Rotation,
    /// Doors: the hinge, at the edge opposite the free one (a positive angle opens).
    pub hinge: Option<Hinge>,
}

/// Smallest tilt (sine of the angle) of a door's normal against the front around it for the
/// door to count as ajar: 2°.
pub const MIN_AJAR_TILT: f64 = 0.035;
/// A neighbouring point belongs to the front around a door if its normal is within 53° of the
/// door's (a door ajar by more shows its gap to any policy).
const FRONT_MIN_COS: f64 = 0.6;
/// Neighbours count within this distance beyond the door's own largest distance from its
/// centroid (m).
const FRONT_MARGIN_M: f64 = 0.1;
/// Fewest neighbouring front points for the tilt to mean anything.
const MIN_FRONT_POINTS: usize = 20;
/// Cloud points tolerated in the pads' way down (depth noise on the panel's own top edge).
pub const MAX_POINTS_IN_THE_WAY: usize = 2;

fn sorted_along(points: &[Vec3], axis: &Vec3) -> Vec<f64> {
    let mut v: Vec<f64> = points.iter().map(|p| p.dot(axis)).collect();
    v.sort_by(f64::total_cmp);
    v
}

/// The unit normal of the front around `instance` (component-wise median of the normals of
/// other points near it that face within [`FRONT_MIN_COS`] of `outward`), or `None` with fewer
/// than [`MIN_FRONT_POINTS`] such points.
pub fn surrounding_front(
    points: &[PointAffordance],
    instance: u16,
    own: &[Vec3],
    outward: &Vec3,
) -> Option<Vec3> {
    let centroid = own.iter().sum::<Vec3>() / own.len() as f64;
    let reach = own
        .iter()
        .map(|p| (p - centroid).norm())
        .fold(0.0, f64::max)
        + FRONT_MARGIN_M;
    let normals: Vec<Vec3> = points
        .iter()
        .filter(|p| p.instance != instance as i16)
        .filter(|p| (point_position(p) - centroid).norm() <= reach)
        .map(point_normal)
        .filter(|n| n.dot(outward) >= FRONT_MIN_COS * n.norm())
        .collect();
    if normals.len() < MIN_FRONT_POINTS {
        return None;
    }
    let median = |k: usize| {
        let mut v: Vec<f64> = normals.iter().map(|n| n[k]).collect();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let m = Vec3::new(median(0), median(1), median(2));
    (m.norm() > 1e-6).then(|| m.normalize())
}

/// How many cloud points lie in the volume the closed pads sweep from `tcp` straight up by
/// the push's approach (stand-off and clearance above the contact pose): the pads' box
/// ([`PolicySettings::hook_pads_half_extents_m`]) in `frame`, stretched upward.
pub fn points_in_the_way(
    points: &[PointAffordance],
    tcp: &Vec3,
    frame: &Rotation,
    s: &PolicySettings,
) -> usize {
    let [ex, ey, ez] = s.hook_pads_half_extents_m;
    let rise = s.approach_standoff_m + s.push_clearance_m - s.push_contact_gap_m;
    let to_frame = frame.inverse();
    points
        .iter()
        .filter(|p| {
            let l = to_frame * (point_position(p) - tcp);
            l.x.abs() <= ex && l.y.abs() <= ey && l.z >= -ez && l.z <= rise + ez
        })
        .count()
}

/// The hook for `instance` (a door or drawer with front normal `outward`), or `None`: too few
/// points, a front facing up or down (a lid: nothing to come down behind), a door that looks
/// closed or whose free edge is at its bottom, or a way down the cloud shows blocked. See the
/// module docs.
pub fn hook(
    points: &[PointAffordance],
    instance: u16,
    outward: &Vec3,
    articulation: Articulation,
    s: &PolicySettings,
) -> Option<Hook> {
    let own: Vec<Vec3> = points
        .iter()
        .filter(|p| p.instance == instance as i16)
        .map(point_position)
        .collect();
    if own.len() < MIN_PART_POINTS {
        return None;
    }
    let up = Vec3::z();
    let n = outward.normalize();
    let level = n - up * n.dot(&up);
    if level.norm() < 0.5 {
        return None;
    }
    let x = level.normalize();
    let frame = Rotation::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(
        nalgebra::Matrix3::from_columns(&[x, up.cross(&x), up]),
    ));
    let centroid = own.iter().sum::<Vec3>() / own.len() as f64;
    let (base, hinge) = match articulation {
        Articulation::Prismatic => (centroid, None),
        Articulation::Revolute => {
            let Some(around) = surrounding_front(points, instance, &own, &n) else {
                debug!(
                    instance,
                    "no hook: too little front around the door to tell its tilt"
                );
                return None;
            };
            let tilt = n - around;
            let in_plane = tilt - n * tilt.dot(&n);
            if in_plane.norm() < MIN_AJAR_TILT {
                debug!(
                    instance,
                    tilt = in_plane.norm(),
                    "no hook: the door looks closed"
                );
                return None;
            }
            // The normal tilts toward the hinge: the free edge lies the other way, along the
            // panel axis closest to that direction.
            let free = -in_plane.normalize();
            let (u, v) = plane_basis(&n, &up);
            let radial = if free.dot(&u).abs() >= free.dot(&v).abs() {
                u * free.dot(&u).signum()
            } else {
                v * free.dot(&v).signum()
            };
            if radial.dot(&up) < -0.5 {
                debug!(instance, "no hook: the free edge is at the bottom");
                return None;
            }
            let along = sorted_along(&own, &radial);
            let (lo, hi) = (
                quantile(&along, EDGE_QUANTILE),
                quantile(&along, 1.0 - EDGE_QUANTILE),
            );
            let c = centroid.dot(&radial);
            let hinge = Hinge {
                point: centroid + radial * (lo - c),
                // `axis × radial = n`: a positive turn moves the free edge outward.
                axis: radial.cross(&n),
            };
            (
                centroid + radial * (hi - c - s.hook_edge_inset_m),
                Some(hinge),
            )
        }
    };
    let top = quantile(&sorted_along(&own, &up), 1.0 - EDGE_QUANTILE);
    let front = {
        let along = sorted_along(&own, &n);
        along[along.len() / 2]
    };
    let mut p = base + up * (top - s.hook_below_top_m - base.dot(&up));
    p += n * (front - p.dot(&n));
    let tcp = p - n * s.hook_behind_m;
    let in_the_way = points_in_the_way(points, &tcp, &frame, s);
    if in_the_way > MAX_POINTS_IN_THE_WAY {
        debug!(instance, in_the_way, tcp = ?tcp, "no hook: the way down is blocked");
        return None;
    }
    Some(Hook { tcp, frame, hinge })
}

/// Test scenes shared with [`crate::choice`]'s tests.
#[cfg(test)]
pub(crate) mod scenes {
    use super::*;

    pub(crate) fn point(p: Vec3, n: Vec3, instance: i16) -> PointAffordance {
        PointAffordance {
            position: [p.x as f32, p.y as f32, p.z as f32],
            normal: [n.x as f32, n.y as f32, n.z as f32],
            direction: [0.0; 3],
            score: 0.0,
            score_pre: 0.0,
            instance,
            primitive: 0,
            reserved: 0,
        }
    }

    /// A cabinet front facing +x at x = 0.5 (y ∈ [−0.4, 0.4], z ∈ [0.2, 1.0], instance −1)
    /// with a hole where a door of 0.4 × 0.6 m (y ∈ [−0.2, 0.2], z ∈ [0.3, 0.9]) hangs on a
    /// hinge at y = `hinge_y` (±0.2), ajar by `angle` (rad), instance 0. The front has no
    /// points above the door when `open_above`, so nothing blocks the way down.
    pub(crate) fn ajar_cabinet(hinge_y: f64, angle: f64, open_above: bool) -> Vec<PointAffordance> {
        let mut pts = Vec::new();
        let front_n = Vec3::x();
        for i in 0..=40 {
            for k in 0..=40 {
                let (y, z) = (-0.4 + 0.02 * i as f64, 0.2 + 0.02 * k as f64);
                let in_door = y.abs() < 0.2 && z > 0.3 && z < 0.9;
                let gap_above = open_above && y.abs() < 0.2 && z >= 0.9;
                if !(in_door || gap_above) {
                    pts.push(point(Vec3::new(0.5, y, z), front_n, -1));
                }
            }
        }
        // The free edge swings out (+x): rotation about z by `sign · angle`.
        let free_side = -hinge_y.signum();
        let turn = Rotation::from_axis_angle(&Vec3::z_axis(), -free_side * angle);
        let n = turn * front_n;
        for i in 0..=20 {
            for k in 0..=30 {
                let (y, z) = (-0.2 + 0.02 * i as f64, 0.3 + 0.02 * k as f64);
                let local = Vec3::new(0.0, y - hinge_y, 0.0);
                let p = Vec3::new(0.5, hinge_y, z) + turn * local;
                pts.push(point(p, n, 0));
            }
        }
        pts
    }
}

#[cfg(test)]
mod tests {
    use super::scenes::{ajar_cabinet as cabinet, point};
    use super::*;

    fn door_normal(pts: &[PointAffordance]) -> Vec3 {
        point_normal(pts.iter().find(|p| p.instance == 0).unwrap())
    }

    #[test]
    fn an_ajar_door_is_hooked_behind_its_free_edge_near_the_top() {
        let s = PolicySettings::default();
        for hinge_y in [-0.2, 0.2] {
            let angle = 0.15;
            let pts = cabinet(hinge_y, angle, true);
            let n = door_normal(&pts);
            let h = hook(&pts, 0, &n, Articulation::Revolute, &s).expect("a hook");
            let hinge = h.hinge.expect("a door turns");
            assert!(
                (hinge.point.y - hinge_y).abs() < 0.03,
                "hinge at y {hinge_y}: {hinge:?}"
            );
            assert!(hinge.axis.cross(&Vec3::z()).norm() < 1e-6, "vertical");
            // A positive turn about the hinge moves the free edge outward (+x).
            let free_edge = Vec3::new(0.5, -hinge_y, 0.6);
            let (r, t) = hinge.motion(0.1);
            assert!((r * free_edge + t).x > free_edge.x + 0.01);
            // Behind the panel by hook_behind_m, inset from the free edge, below the top.
            let front_at_tcp = pts
                .iter()
                .filter(|p| p.instance == 0)
                .map(|p| point_position(p).dot(&n))
                .sum::<f64>()
                / pts.iter().filter(|p| p.instance == 0).count() as f64;
            assert!((front_at_tcp - h.tcp.dot(&n) - s.hook_behind_m).abs() < 1e-3);
            let radius = ((h.tcp - hinge.point)
                - hinge.axis * (h.tcp - hinge.point).dot(&hinge.axis))
            .norm();
            assert!(
                (radius - (0.4 - s.hook_edge_inset_m)).abs() < 0.03,
                "inset from the free edge: {radius}"
            );
            assert!(
                (h.tcp.z - (0.9 - s.hook_below_top_m)).abs() < 0.02,
                "{:?}",
                h.tcp
            );
            // The frame: x the level outward normal, z up.
            assert!((h.frame * Vec3::z() - Vec3::z()).norm() < 1e-9);
            assert!((h.frame * Vec3::x() - n).norm() < 1e-6);
        }
    }

    #[test]
    fn a_closed_door_or_a_blocked_way_down_gets_no_hook() {
        let s = PolicySettings::default();
        let closed = cabinet(-0.2, 0.0, true);
        assert_eq!(
            hook(&closed, 0, &Vec3::x(), Articulation::Revolute, &s),
            None,
            "no tilt, no gap"
        );
        let blocked = cabinet(-0.2, 0.15, false);
        let n = door_normal(&blocked);
        assert_eq!(hook(&blocked, 0, &n, Articulation::Revolute, &s), None);
        let free = hook(
            &cabinet(-0.2, 0.15, true),
            0,
            &n,
            Articulation::Revolute,
            &s,
        )
        .unwrap();
        assert!(
            points_in_the_way(&blocked, &free.tcp, &free.frame, &s) > MAX_POINTS_IN_THE_WAY,
            "the front above the door lies in the way"
        );
        // Without a front around it the tilt cannot be told.
        let alone: Vec<_> = cabinet(-0.2, 0.15, true)
            .into_iter()
            .filter(|p| p.instance == 0)
            .collect();
        assert_eq!(hook(&alone, 0, &n, Articulation::Revolute, &s), None);
    }

    #[test]
    fn a_drawer_is_hooked_behind_the_top_of_its_front_and_a_lid_not_at_all() {
        let s = PolicySettings::default();
        // A drawer front 0.4 × 0.2 m facing +x at x = 0.6.
        let pts: Vec<_> = (0..=20)
            .flat_map(|i| {
                (0..=10).map(move |k| {
                    point(
                        Vec3::new(0.6, -0.2 + 0.02 * i as f64, 0.4 + 0.02 * k as f64),
                        Vec3::x(),
                        3,
                    )
                })
            })
            .collect();
        let h = hook(&pts, 3, &Vec3::x(), Articulation::Prismatic, &s).expect("a hook");
        assert_eq!(h.hinge, None);
        assert!(
            (h.tcp - Vec3::new(0.6 - s.hook_behind_m, 0.0, 0.6 - s.hook_below_top_m)).norm() < 0.01
        );
        assert_eq!(
            hook(&pts, 3, &Vec3::z(), Articulation::Prismatic, &s),
            None,
            "facing up"
        );
        assert_eq!(
            hook(&pts, 4, &Vec3::x(), Articulation::Prismatic, &s),
            None,
            "no points"
        );
    }

    #[test]
    fn the_front_around_a_part_is_the_median_point_normal_near_neighbours_facing_its_way() {
        let turned = |deg: f64, length: f64| {
            Rotation::from_axis_angle(&Vec3::z_axis(), deg.to_radians()) * Vec3::x() * length
        };
        // The part: a 0.2 m square around (0.5, 0, 0.6) facing +x; neighbours count within
        // 0.1 √2 + 0.1 ≈ 0.24 m of its centroid.
        let own: Vec<Vec3> = [
            (-0.1, -0.1),
            (0.1, -0.1),
            (-0.1, 0.1),
            (0.1, 0.1),
            (0.0, 0.0),
        ]
        .iter()
        .map(|&(y, z)| Vec3::new(0.5, y, 0.6 + z))
        .collect();
        let mut pts: Vec<_> = own
            .iter()
            .map(|p| point(*p, turned(20.0, 1.0), 0))
            .collect();
        let ring = |k: usize| {
            let a = k as f64 * 0.3;
            Vec3::new(0.5, 0.2 * a.cos(), 0.6 + 0.2 * a.sin())
        };
        // The front: 11 neighbours turned by 4°, 10 by 0°: the median is 4°.
        for k in 0..21 {
            let deg = if k % 2 == 0 { 4.0 } else { 0.0 };
            pts.push(point(ring(k), turned(deg, 1.0), -1));
        }
        // Not the front: a side wall within reach (90°, or 55° with a longer normal), and a
        // far patch facing the same way but turned 30°, 0.6 m away.
        for k in 0..30 {
            pts.push(point(ring(k), turned(90.0, 1.0), -1));
            pts.push(point(ring(k), turned(55.0, 2.0), -1));
            pts.push(point(
                ring(k) + Vec3::new(0.0, 0.6, 0.0),
                turned(30.0, 1.0),
                2,
            ));
        }
        let front = surrounding_front(&pts, 0, &own, &Vec3::x()).expect("a front");
        assert!(
            (front - turned(4.0, 1.0)).norm() < 1e-6,
            "{front:?}: the median of the near front"
        );
        // Twenty front points are enough, nineteen are not.
        let front_only = |n: usize| -> Vec<PointAffordance> {
            (0..n).map(|k| point(ring(k), Vec3::x(), -1)).collect()
        };
        assert!(surrounding_front(&front_only(20), 0, &own, &Vec3::x()).is_some());
        assert_eq!(
            surrounding_front(&front_only(19), 0, &own, &Vec3::x()),
            None
        );
    }

    #[test]
    fn points_in_the_way_are_those_in_the_pads_box_stretched_up_by_the_approach() {
        let s = PolicySettings::default();
        let [ex, ey, ez] = s.hook_pads_half_extents_m;
        let rise = s.approach_standoff_m + s.push_clearance_m - s.push_contact_gap_m;
        let tcp = Vec3::new(0.4, -0.2, 0.7);
        let d = 1e-4;
        let inside = [
            Vec3::new(ex - d, 0.0, 0.0),
            Vec3::new(-ex + d, 0.0, 0.0),
            Vec3::new(0.0, ey - d, 0.0),
            Vec3::new(0.0, -ey + d, 0.0),
            Vec3::new(0.0, 0.0, -ez + d),
            Vec3::new(0.0, 0.0, rise + ez - d),
        ];
        let outside = [
            Vec3::new(ex + d, 0.0, 0.0),
            Vec3::new(-ex - d, 0.0, 0.0),
            Vec3::new(0.0, ey + d, 0.0),
            Vec3::new(0.0, -ey - d, 0.0),
            Vec3::new(0.0, 0.0, -ez - d),
            Vec3::new(0.0, 0.0, rise + ez + d),
        ];
        // The frame turned a quarter about z: its x runs along world y.
        let frame = Rotation::from_axis_angle(&Vec3::z_axis(), std::f64::consts::FRAC_PI_2);
        let cloud = |local: &[Vec3]| -> Vec<PointAffordance> {
            local
                .iter()
                .map(|l| point(tcp + frame * l, Vec3::x(), -1))
                .collect()
        };
        assert_eq!(
            points_in_the_way(&cloud(&inside), &tcp, &frame, &s),
            inside.len()
        );
        assert_eq!(points_in_the_way(&cloud(&outside), &tcp, &frame, &s), 0);
    }
}
