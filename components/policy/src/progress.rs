//! Progress from perception alone: track the acted door or drawer across observations.
//!
//! The tracked part is the articulated instance the acted point belongs to: the acted part
//! itself for `hinge_door`/`hinge_lid` (rotation) and `slider_drawer`/`slider_lid`
//! (translation), or, for a handle (or any other class), the articulated instance whose point
//! centroid lies nearest to the acted part's centroid. Each new observation re-identifies it:
//! any articulated class (a door seen edge-on is easily taken for a drawer), the centroid
//! nearest to the last one seen, within a gate; it is measured as it was first classified.
//!
//! Progress is measured on the part's **observed surface**, not on its fitted NPCS pose: the
//! pose fit carries the network's NPCS error (several degrees, centimetres), and the difference
//! of two noisy poses reads as motion. The sensor's normals and the segmented points are
//! sharper: a door's angle is the angle between the mean normal of its points now and at the
//! first observation; a drawer's travel is how far its front face (the 75th percentile of the
//! positions, along the first mean normal, of the points that face that way) has come out, and
//! a drawer whose facing points turned is not read at all (a drawer slides; a door the
//! segmentation now calls by the drawer's instance turns). Both err on the low side when
//! the segmentation mixes in body points (their normals and positions do not move), so noise
//! delays a success rather than faking one. The points' centroid gives a second reading of the
//! same motion (its swing about a door's estimated hinge, its travel along a drawer's first
//! normal); the smaller of the two counts, so one cue thrown off by a segment that gained or
//! lost a patch of another surface does not fake an opening. Progress = motion / nominal range.

use parta_schemas::{AffordanceHeader, MAX_PARTS, PartClass, PointAffordance};
use serde::{Deserialize, Serialize};

use crate::geometry::{Vec3, position};
use crate::opening::Hinge;

/// How a tracked part moves.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Articulation {
    /// Doors and lids on hinges: progress is an angle.
    Revolute,
    /// Drawers and slider lids: progress is a travel.
    Prismatic,
}

/// The articulation of a class, if parts of it open.
pub fn articulation(class: PartClass) -> Option<Articulation> {
    match class {
        PartClass::HingeDoor | PartClass::HingeLid => Some(Articulation::Revolute),
        PartClass::SliderDrawer | PartClass::SliderLid => Some(Articulation::Prismatic),
        _ => None,
    }
}

/// Point centroid of each instance of a message (`None`: no points carry it).
pub fn centroids(points: &[PointAffordance]) -> [Option<Vec3>; MAX_PARTS] {
    let mut sum = [Vec3::zeros(); MAX_PARTS];
    let mut count = [0u32; MAX_PARTS];
    for p in points {
        if let Ok(i) = usize::try_from(p.instance)
            && i < MAX_PARTS
        {
            sum[i] += Vec3::new(
                p.position[0] as f64,
                p.position[1] as f64,
                p.position[2] as f64,
            );
            count[i] += 1;
        }
    }
    std::array::from_fn(|i| (count[i] > 0).then(|| sum[i] / count[i] as f64))
}

fn class_of(header: &AffordanceHeader, instance: usize) -> Option<PartClass> {
    let part = header.parts[..(header.part_count as usize).min(MAX_PARTS)].get(instance)?;
    PartClass::try_from(part.class).ok()
}

fn centre(header: &AffordanceHeader, c: &[Option<Vec3>; MAX_PARTS], i: usize) -> Vec3 {
    c[i].unwrap_or_else(|| position(&header.parts[i].world_from_part))
}

/// The articulated instance that carries the acted part `acted` (see the module docs).
pub fn target_instance(
    header: &AffordanceHeader,
    points: &[PointAffordance],
    acted: u16,
) -> Option<u16> {
    let acted = acted as usize;
    if articulation(class_of(header, acted)?).is_some() {
        return Some(acted as u16);
    }
    let c = centroids(points);
    let from = centre(header, &c, acted);
    (0..(header.part_count as usize).min(MAX_PARTS))
        .filter(|&i| i != acted && class_of(header, i).and_then(articulation).is_some())
        .map(|i| (i, (centre(header, &c, i) - from).norm()))
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(i, _)| i as u16)
}

/// Progress of one tracked part.
#[derive(Debug, Clone, PartialEq)]
pub struct Tracker {
    /// The part's class.
    pub class: PartClass,
    /// How it moves.
    pub articulation: Articulation,
    first_normal: Vec3,
    first_front: f64,
    first_centroid: Vec3,
    /// Half the part's narrower in-plane extent at the first observation (m).
    first_half_width: f64,
    last_centroid: Vec3,
    range: f64,
    gate: f64,
    swing: Option<Swing>,
    /// Points the part had when tracking began.
    first_points: usize,
    /// The last progress read.
    pub last_progress: Option<f64>,
    /// How far the part stood open when tracking began (rad or m), counted into every
    /// reading: 0 unless [`Self::counting_from_the_front`] measured it.
    first_opening: f64,
}

/// A tracked door's swing about its estimated hinge: where its centroid must stay (same
/// distance from the hinge line, same height along it) whatever the angle.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Swing {
    hinge: Hinge,
    radius: f64,
    height: f64,
}

impl Swing {
    fn new(hinge: Hinge, centroid: &Vec3) -> Self {
        let (radius, height) = Self::coordinates(&hinge, centroid);
        Self {
            hinge,
            radius,
            height,
        }
    }

    fn coordinates(hinge: &Hinge, p: &Vec3) -> (f64, f64) {
        let d = p - hinge.point;
        let height = d.dot(&hinge.axis);
        ((d - hinge.axis * height).norm(), height)
    }

    /// How far `p` lies from the circle the first centroid swings on.
    fn off_circle(&self, p: &Vec3) -> f64 {
        let (radius, height) = Self::coordinates(&self.hinge, p);
        (radius - self.radius).hypot(height - self.height)
    }

    /// The signed angle (rad, opening positive) by which the part's centroid swung from
    /// `from` to `to` about the hinge line.
    fn centroid_angle(&self, from: &Vec3, to: &Vec3) -> f64 {
        let a = self.hinge.axis;
        let project = |p: &Vec3| {
            let v = p - self.hinge.point;
            v - a * v.dot(&a)
        };
        let (f, t) = (project(from), project(to));
        f.cross(&t).dot(&a).atan2(f.dot(&t))
    }

    /// The signed angle (rad, opening positive) that turns `from` into `to` about the hinge
    /// line, both projected onto its normal plane. A door seen from behind (its inside face
    /// toward the camera) shows normals turned by the opening angle minus π; angles below
    /// −π/2 are read that way, so a door seen from either side reads its opening.
    fn angle(&self, from: &Vec3, to: &Vec3) -> f64 {
        let a = self.hinge.axis;
        let project = |v: &Vec3| v - a * v.dot(&a);
        let (f, t) = (project(from), project(to));
        let phi = f.cross(&t).dot(&a).atan2(f.dot(&t));
        if phi < -std::f64::consts::FRAC_PI_2 {
            phi + std::f64::consts::PI
        } else {
            phi
        }
    }
}

/// Most distance (m) of a re-identified door's centroid from its swing circle: a few
/// centimetres of segmentation noise, far less than a neighbouring door is off it.
pub const SWING_TOLERANCE_M: f64 = 0.08;

/// Most median distance (m) of a segment's points from the plane through the hinge line
/// normal to the segment's mean normal, for the segment to be the door seen in part.
pub const HINGE_PLANE_TOLERANCE_M: f64 = 0.03;

/// Most points a re-identified door's segment may have, as a multiple of the points the part
/// had when tracking began. With 4×, parts whose segments had grown 1.7–3.5× read as opened
/// when they had not moved; 1.5× opens as many or more and agrees as often or more
/// (docs/benchmarks.md, "Episodes in one process").
pub const MOST_GROWTH: f64 = 1.5;

/// [`MOST_GROWTH`] for a drawer: one pulled far out shows its sides and inside as well as its
/// front (a table's drawer pulled out grew 2.3×, and at 1.5× its tracker lost it). Its front
/// is read on the points facing its way, and a front that turned is not read, so the surfaces
/// a grown segment took in do not read as travel (docs/benchmarks.md, "Drawers that grew").
pub const MOST_DRAWER_GROWTH: f64 = 4.0;

/// A point faces along a drawer's first normal if its normal is within this cosine of it
/// (45°): the front face, not the sides, the inside or a coplanar neighbour's top.
pub const FRONT_FACING_COS: f64 = 0.707;

/// A re-identified drawer's facing points keep their mean normal within this cosine of the
/// first one (15°); sensor normals scatter by a few degrees, a door ajar by a quarter of its
/// range turns by 20° or more.
pub const MIN_FRONT_KEPT_COS: f64 = 0.966;

/// Fewest facing points for the front to be read on them alone.
const MIN_FACING_POINTS: usize = 3;

/// A door seen in part (the camera sees the far half of a wide-open flap) has its centroid
/// this many times its first distance from the hinge line, at most; a coplanar neighbour
/// beside a door lies three door half-widths out.
const PARTIAL_RADIUS_RANGE: [f64; 2] = [0.4, 2.0];

impl Swing {
    /// How far the points of segment `i` lie from a plane through the hinge line (median,
    /// m), if the segment could be the door seen in part: its mean normal normal to the axis
    /// (within 12°), its centroid at its first height along the axis (within
    /// [`SWING_TOLERANCE_M`]) and within [`PARTIAL_RADIUS_RANGE`] of its first distance from
    /// the line. A door open so far that the camera sees only part of it moves its centroid
    /// off the swing circle, but every point of it stays on a plane through its hinge.
    fn off_hinge_plane(
        &self,
        points: &[PointAffordance],
        i: usize,
        centroid: &Vec3,
    ) -> Option<f64> {
        let n = mean_normal(points, i)?;
        if n.dot(&self.hinge.axis).abs() > 0.2 {
            return None;
        }
        let (radius, height) = Self::coordinates(&self.hinge, centroid);
        let [lo, hi] = PARTIAL_RADIUS_RANGE;
        if (height - self.height).abs() > SWING_TOLERANCE_M
            || radius < lo * self.radius
            || radius > hi * self.radius
        {
            return None;
        }
        let n = (n - self.hinge.axis * n.dot(&self.hinge.axis)).normalize();
        let mut off: Vec<f64> = points
            .iter()
            .filter(|p| p.instance == i as i16)
            .map(|p| {
                (crate::opening::point_position(p) - self.hinge.point)
                    .dot(&n)
                    .abs()
            })
            .collect();
        off.sort_by(f64::total_cmp);
        off.get(off.len() / 2).copied()
    }
}

impl Tracker {
    /// Starts tracking `instance` of this observation; `None` if it does not open.
    /// `hinge_range_rad` / `slider_range_m` are the nominal ranges, `gate` the
    /// re-identification distance. A door's estimated `hinge` ([`crate::opening`]), if known,
    /// makes re-identification follow the door's swing and progress the signed angle about it.
    pub fn start(
        header: &AffordanceHeader,
        points: &[PointAffordance],
        instance: u16,
        hinge_range_rad: f64,
        slider_range_m: f64,
        gate: f64,
        hinge: Option<Hinge>,
    ) -> Option<Self> {
        let i = instance as usize;
        let class = class_of(header, i)?;
        let articulation = articulation(class)?;
        let first_normal = mean_normal(points, i)?;
        let centroid = centre(header, &centroids(points), i);
        Some(Self {
            class,
            articulation,
            first_front: front(points, i, &first_normal)?,
            first_normal,
            first_centroid: centroid,
            first_half_width: half_width(points, i, &first_normal, &centroid),
            last_centroid: centroid,
            range: match articulation {
                Articulation::Revolute => hinge_range_rad,
                Articulation::Prismatic => slider_range_m,
            },
            gate,
            swing: hinge
                .filter(|_| articulation == Articulation::Revolute)
                .map(|h| Swing::new(h, &centroid)),
            first_points: points
                .iter()
                .filter(|p| p.instance == instance as i16)
                .count(),
            last_progress: None,
            first_opening: 0.0,
        })
    }

    /// Counts progress from closed rather than from where the part first stood: a door's
    /// opening at the first observation is the angle between its normal and that of the front
    /// around it ([`crate::hook::surrounding_front`]: the body's frame, closed neighbours).
    /// Without such a front, or for a drawer, it stays 0. `points` and `instance` are those
    /// of the observation [`Self::start`] was given.
    pub fn counting_from_the_front(mut self, points: &[PointAffordance], instance: u16) -> Self {
        if self.articulation != Articulation::Revolute {
            return self;
        }
        let own: Vec<Vec3> = points
            .iter()
            .filter(|p| p.instance == instance as i16)
            .map(crate::opening::point_position)
            .collect();
        if let Some(front) =
            crate::hook::surrounding_front(points, instance, &own, &self.first_normal)
        {
            self.first_opening = self.first_normal.dot(&front).clamp(-1.0, 1.0).acos();
        }
        self
    }

    /// The instance in a new observation that is the tracked part: an articulated class, the
    /// centroid nearest to the last one seen, within the gate, with between a quarter and
    /// [`MOST_GROWTH`] ([`MOST_DRAWER_GROWTH`] for a drawer) times the points it had when
    /// tracking began. A door with a known swing is first looked for on it: the instance of
    /// that size whose centroid lies nearest its swing circle, within [`SWING_TOLERANCE_M`], of
    /// any actionable class (an open door seen from behind is easily taken for a large handle;
    /// a door that swung far moves its centroid past the gate, while a neighbour near the last
    /// centroid is off the circle); then, seen only in part (its centroid off the circle), on a
    /// plane through its hinge line ([`HINGE_PLANE_TOLERANCE_M`]).
    pub fn reidentify(&self, header: &AffordanceHeader, points: &[PointAffordance]) -> Option<u16> {
        self.find(header, points).map(|(i, _)| i)
    }

    /// [`Self::reidentify`], and whether the instance was found on the swing.
    fn find(&self, header: &AffordanceHeader, points: &[PointAffordance]) -> Option<(u16, bool)> {
        let c = centroids(points);
        let parts = || {
            (0..(header.part_count as usize).min(MAX_PARTS))
                .filter_map(|i| Some((i, class_of(header, i)?, centre(header, &c, i))))
        };
        let nearest = |scored: &mut dyn Iterator<Item = (usize, f64)>, limit: f64| {
            scored
                .filter(|&(_, d)| d <= limit)
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .map(|(i, _)| i as u16)
        };
        let mut counts = [0usize; MAX_PARTS];
        for p in points {
            if let Ok(i) = usize::try_from(p.instance)
                && i < MAX_PARTS
            {
                counts[i] += 1;
            }
        }
        // The part seen now has about as many points as when tracking began: a door that
        // swung far shows fewer, but a segment four times smaller is another part (a sliver
        // of the body taken for a door); one that grew by more than half has taken in other
        // surfaces (the whole front, an oven's drawer and door as one) or shows the part's
        // sides, and its front and centroid move with more than the part.
        let growth = match self.articulation {
            Articulation::Revolute => MOST_GROWTH,
            Articulation::Prismatic => MOST_DRAWER_GROWTH,
        };
        let similar_size = |i: usize| {
            4 * counts[i] >= self.first_points
                && counts[i] as f64 <= growth * self.first_points.max(1) as f64
        };
        if let Some(swing) = &self.swing {
            let on_swing = nearest(
                &mut parts()
                    .filter(|&(i, class, _)| class.is_actionable() && similar_size(i))
                    .map(|(i, _, p)| (i, swing.off_circle(&p))),
                SWING_TOLERANCE_M,
            );
            if let Some(i) = on_swing {
                return Some((i, true));
            }
            let on_plane = nearest(
                &mut parts()
                    .filter(|&(i, class, _)| class.is_actionable() && similar_size(i))
                    .filter_map(|(i, _, p)| Some((i, swing.off_hinge_plane(points, i, &p)?))),
                HINGE_PLANE_TOLERANCE_M,
            );
            if let Some(i) = on_plane {
                return Some((i, true));
            }
        }
        nearest(
            &mut parts()
                .filter(|&(i, class, _)| articulation(class).is_some() && similar_size(i))
                .map(|(i, _, p)| (i, (p - self.last_centroid).norm())),
            self.gate,
        )
        .map(|i| (i, false))
    }

    /// Re-identifies the part in a new observation and returns its progress (fraction of the
    /// nominal range), or `None` when it is not found (the last centroid is kept). A door
    /// found on its swing reads the signed angle about its hinge (closing reads 0); one found
    /// by the gate alone, the unsigned angle between its mean normals.
    pub fn update(&mut self, header: &AffordanceHeader, points: &[PointAffordance]) -> Option<f64> {
        let (i, on_swing) = self.find(header, points)?;
        let i = i as usize;
        self.last_centroid = centre(header, &centroids(points), i);
        // Where two cues measure the motion, the smaller counts: the normals and the centroid
        // move together only when the part did, while a segmentation that gained or lost a
        // patch of another surface moves one of them alone.
        let moved = match (self.articulation, &self.swing) {
            (Articulation::Revolute, Some(swing)) if on_swing => {
                let n = mean_normal(points, i)?;
                let by_normals = swing.angle(&self.first_normal, &n);
                let by_centroid = swing.centroid_angle(&self.first_centroid, &self.last_centroid);
                by_normals.min(by_centroid).max(0.0)
            }
            (Articulation::Revolute, _) => {
                let n = mean_normal(points, i)?;
                let by_normals = n.dot(&self.first_normal).clamp(-1.0, 1.0).acos();
                // Without a hinge, the centroid's chord: a door turned by θ moves its centroid
                // by 2 r sin(θ/2), r its distance from the hinge, about half the door's
                // narrower side (the hinge runs along a door's longer side more often than
                // not; a wider door than that reads higher, never lower).
                let chord = (self.last_centroid - self.first_centroid).norm();
                let by_centroid = if self.first_half_width > 1e-6 {
                    2.0 * (chord / (2.0 * self.first_half_width)).min(1.0).asin()
                } else {
                    by_normals
                };
                by_normals.min(by_centroid)
            }
            (Articulation::Prismatic, _) => {
                // A drawer slides: its front keeps its normal. One that turned is a door (or
                // a patch of one) the segmentation now calls by the drawer's instance.
                if facing_normal(points, i, &self.first_normal)
                    .is_some_and(|n| n.dot(&self.first_normal) < MIN_FRONT_KEPT_COS)
                {
                    return None;
                }
                let by_front = front(points, i, &self.first_normal)? - self.first_front;
                let by_centroid =
                    (self.last_centroid - self.first_centroid).dot(&self.first_normal);
                by_front.min(by_centroid).max(0.0)
            }
        };
        let progress = (self.first_opening + moved) / self.range;
        tracing::debug!(
            class = ?self.class,
            instance = i,
            on_swing,
            points = points.iter().filter(|p| p.instance == i as i16).count(),
            first_points = self.first_points,
            centroid = ?self.last_centroid,
            first_centroid = ?self.first_centroid,
            progress,
            "tracked part read"
        );
        self.last_progress = Some(progress);
        Some(progress)
    }
}

/// Half the narrower extent of instance `i`'s points in the plane normal to `normal`, along
/// their principal axes about `centroid` (0 for fewer than two points).
fn half_width(points: &[PointAffordance], i: usize, normal: &Vec3, centroid: &Vec3) -> f64 {
    let (u, v) = crate::opening::plane_basis(normal, &Vec3::z());
    let own: Vec<nalgebra::Vector2<f64>> = points
        .iter()
        .filter(|p| p.instance == i as i16)
        .map(|p| {
            let d = crate::opening::point_position(p) - centroid;
            nalgebra::Vector2::new(d.dot(&u), d.dot(&v))
        })
        .collect();
    if own.len() < 2 {
        return 0.0;
    }
    let c: nalgebra::Matrix2<f64> = own.iter().map(|x| x * x.transpose()).sum();
    let eig = c.symmetric_eigen();
    let minor = if eig.eigenvalues[0] <= eig.eigenvalues[1] {
        0
    } else {
        1
    };
    let axis = eig.eigenvectors.column(minor).into_owned();
    let (lo, hi) = own
        .iter()
        .map(|x| x.dot(&axis))
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), t| {
            (lo.min(t), hi.max(t))
        });
    0.5 * (hi - lo)
}

/// Unit mean of the normals of instance `i`'s points (`None`: no points or no net normal).
pub(crate) fn mean_normal(points: &[PointAffordance], i: usize) -> Option<Vec3> {
    let sum: Vec3 = points
        .iter()
        .filter(|p| p.instance == i as i16)
        .map(crate::opening::point_normal)
        .sum();
    let norm = sum.norm();
    (norm > 1e-9).then(|| sum / norm)
}

/// Whether `p`'s normal lies within [`FRONT_FACING_COS`] of `axis`.
fn faces(p: &PointAffordance, axis: &Vec3) -> bool {
    crate::opening::point_normal(p).dot(axis) >= FRONT_FACING_COS
}

/// Unit mean normal of instance `i`'s points that face along `axis` (within
/// [`FRONT_FACING_COS`]), if there are [`MIN_FACING_POINTS`] of them.
fn facing_normal(points: &[PointAffordance], i: usize, axis: &Vec3) -> Option<Vec3> {
    let normals: Vec<Vec3> = points
        .iter()
        .filter(|p| p.instance == i as i16 && faces(p, axis))
        .map(crate::opening::point_normal)
        .collect();
    let sum: Vec3 = normals.iter().sum();
    (normals.len() >= MIN_FACING_POINTS && sum.norm() > 1e-9).then(|| sum.normalize())
}

/// The 75th percentile of instance `i`'s point positions along `axis` (its front face), over
/// the points that face along `axis` (within [`FRONT_FACING_COS`]) when there are
/// [`MIN_FACING_POINTS`] of them, else over all of them.
fn front(points: &[PointAffordance], i: usize, axis: &Vec3) -> Option<f64> {
    let own = || points.iter().filter(|p| p.instance == i as i16);
    let use_facing = own().filter(|p| faces(p, axis)).count() >= MIN_FACING_POINTS;
    let mut along: Vec<f64> = own()
        .filter(|p| !use_facing || faces(p, axis))
        .map(|p| {
            Vec3::new(
                p.position[0] as f64,
                p.position[1] as f64,
                p.position[2] as f64,
            )
            .dot(axis)
        })
        .collect();
    if along.is_empty() {
        return None;
    }
    along.sort_by(f64::total_cmp);
    Some(along[(along.len() - 1) * 3 / 4])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Rotation;
    use parta_schemas::{PartScore, Pose};

    /// A door of width 0.4 m hinged on the vertical line through `hinge`, opened by `angle`,
    /// with a handle near its free edge: instance 0 = door, 1 = handle (+ an unrelated drawer).
    fn scene(angle: f64, hinge: Vec3) -> (AffordanceHeader, Vec<PointAffordance>) {
        let r = Rotation::from_axis_angle(&Vec3::z_axis(), angle);
        let on_door = |local: Vec3| hinge + r * local;
        let pose = |t: Vec3, q: &Rotation| Pose {
            position: [t.x, t.y, t.z],
            orientation: [q.coords.x, q.coords.y, q.coords.z, q.coords.w],
        };
        let mut header = AffordanceHeader {
            part_count: 3,
            ..Default::default()
        };
        header.parts[0] = PartScore {
            instance: 0,
            class: PartClass::HingeDoor as u8,
            world_from_part: pose(on_door(Vec3::new(0.0, 0.2, 0.0)), &r),
            ..Default::default()
        };
        header.parts[1] = PartScore {
            instance: 1,
            class: PartClass::LineFixedHandle as u8,
            world_from_part: pose(on_door(Vec3::new(0.04, 0.35, 0.0)), &r),
            ..Default::default()
        };
        header.parts[2] = PartScore {
            instance: 2,
            class: PartClass::SliderDrawer as u8,
            world_from_part: pose(Vec3::new(0.5, 0.0, 0.2), &Rotation::identity()),
            ..Default::default()
        };
        let mut points = Vec::new();
        let door_normal = r * Vec3::x();
        let mut push = |p: Vec3, n: Vec3, instance: i16| {
            points.push(PointAffordance {
                position: [p.x as f32, p.y as f32, p.z as f32],
                normal: [n.x as f32, n.y as f32, n.z as f32],
                instance,
                ..Default::default()
            })
        };
        for k in 0..=8 {
            for z in [-0.1, 0.0, 0.1] {
                push(on_door(Vec3::new(0.0, 0.05 * k as f64, z)), door_normal, 0);
            }
        }
        for z in [-0.05, 0.0, 0.05] {
            push(on_door(Vec3::new(0.04, 0.35, z)), door_normal, 1);
        }
        for y in [-0.1, 0.1] {
            push(Vec3::new(0.5, y, 0.2), Vec3::x(), 2);
        }
        (header, points)
    }

    #[test]
    fn a_door_rotated_about_its_hinge_progresses_by_angle_over_range() {
        let hinge = Vec3::new(0.5, 0.3, 0.8);
        let (h0, p0) = scene(0.0, hinge);
        let mut t = Tracker::start(&h0, &p0, 0, 1.2, 0.2, 0.25, None).unwrap();
        assert_eq!(t.articulation, Articulation::Revolute);
        // Re-identified step by step as the door swings (its centroid moves ~0.07 m per step).
        let mut last = 0.0;
        for angle in [0.2, 0.4, 0.6, 0.8] {
            let (h, p) = scene(angle, hinge);
            last = t.update(&h, &p).expect("re-identified");
        }
        assert!((last - 0.8 / 1.2).abs() < 1e-6, "{last}");
    }

    #[test]
    fn a_door_found_ajar_counts_from_closed_when_asked() {
        let header = {
            let mut h = AffordanceHeader {
                part_count: 1,
                ..Default::default()
            };
            h.parts[0].class = PartClass::HingeDoor as u8;
            h
        };
        let cabinet = |angle| crate::hook::scenes::ajar_cabinet(-0.2, angle, true);
        let (p0, p1) = (cabinet(0.3), cabinet(0.6));
        let start = || Tracker::start(&header, &p0, 0, 1.2, 0.2, 0.35, None).unwrap();
        let mut from_start = start();
        let mut from_closed = start().counting_from_the_front(&p0, 0);
        let got = from_start.update(&header, &p1).unwrap();
        assert!((got - 0.3 / 1.2).abs() < 1e-3, "{got}");
        let got = from_closed.update(&header, &p1).unwrap();
        assert!((got - 0.6 / 1.2).abs() < 1e-3, "{got}");
        // Without a front around it there is nothing to count from.
        let alone: Vec<_> = p0.iter().filter(|q| q.instance == 0).copied().collect();
        let mut t = Tracker::start(&header, &alone, 0, 1.2, 0.2, 0.35, None)
            .unwrap()
            .counting_from_the_front(&alone, 0);
        let got = t.update(&header, &p1).unwrap();
        assert!((got - 0.3 / 1.2).abs() < 1e-3, "{got}");
    }

    #[test]
    fn a_drawer_moved_15_cm_progresses_by_travel_over_range() {
        let (h0, p0) = scene(0.0, Vec3::zeros());
        let mut t = Tracker::start(&h0, &p0, 2, 1.2, 0.2, 0.25, None).unwrap();
        assert_eq!(t.articulation, Articulation::Prismatic);
        let (mut h, mut p) = (h0, p0.clone());
        h.parts[2].world_from_part.position[0] += 0.15;
        for q in p.iter_mut().filter(|q| q.instance == 2) {
            q.position[0] += 0.15;
        }
        let progress = t.update(&h, &p).unwrap();
        assert!((progress - 0.15 / 0.2).abs() < 1e-6, "{progress}");
        // A noisy pose estimate alone is not progress: only the observed surface counts.
        let (mut h, p) = (h0, p0);
        h.parts[2].world_from_part.position[0] += 0.3;
        assert_eq!(t.update(&h, &p), Some(0.0));
    }

    #[test]
    fn body_points_in_the_door_segment_make_progress_read_low_not_high() {
        let hinge = Vec3::new(0.5, 0.3, 0.8);
        let (h0, p0) = scene(0.0, hinge);
        let mut t = Tracker::start(&h0, &p0, 0, 1.2, 0.2, 0.25, None).unwrap();
        let (h, mut p) = scene(0.6, hinge);
        // Half as many unmoved body points (front normal +x) as door points, mislabelled as
        // door (more would make the segment another part, `MOST_GROWTH`).
        let door: Vec<PointAffordance> = p.iter().filter(|q| q.instance == 0).copied().collect();
        for q in door.into_iter().step_by(2).take(13) {
            p.push(PointAffordance {
                normal: [1.0, 0.0, 0.0],
                ..q
            });
        }
        let progress = t.update(&h, &p).unwrap();
        assert!(progress > 0.0 && progress < 0.6 / 1.2, "{progress}");
    }

    #[test]
    fn a_handle_belongs_to_the_nearest_articulated_part() {
        let (h, p) = scene(0.3, Vec3::new(0.5, 0.3, 0.8));
        assert_eq!(target_instance(&h, &p, 1), Some(0), "handle → its door");
        assert_eq!(
            target_instance(&h, &p, 0),
            Some(0),
            "a door is its own target"
        );
        assert_eq!(target_instance(&h, &p, 2), Some(2));
        // Far away from the door, the drawer is nearer.
        let (mut h, mut p) = (h, p);
        for q in p.iter_mut().filter(|q| q.instance == 1) {
            q.position = [0.5, 0.05, 0.2];
        }
        h.parts[1].world_from_part.position = [0.5, 0.05, 0.2];
        assert_eq!(target_instance(&h, &p, 1), Some(2));
    }

    #[test]
    fn reidentification_needs_the_class_and_the_gate() {
        let hinge = Vec3::new(0.5, 0.3, 0.8);
        let (h0, p0) = scene(0.0, hinge);
        let t = Tracker::start(&h0, &p0, 0, 1.2, 0.2, 0.1, None).unwrap();
        // Instances renumbered: the door now comes second.
        let (mut h, mut p) = scene(0.1, hinge);
        swap_instances(&mut h, &mut p, 0, 1);
        assert_eq!(t.reidentify(&h, &p), Some(1));
        // A door that jumped beyond the gate is not ours.
        let (h, p) = scene(0.0, hinge + Vec3::new(0.0, 0.5, 0.0));
        assert_eq!(t.reidentify(&h, &p), None);
        // A door taken for a drawer is still the tracked part; a handle is not.
        let (mut h, p) = scene(0.0, hinge);
        h.parts[0].class = PartClass::SliderDrawer as u8;
        assert_eq!(t.reidentify(&h, &p), Some(0));
        h.parts[0].class = PartClass::LineFixedHandle as u8;
        assert_ne!(t.reidentify(&h, &p), Some(0));
    }

    /// Swaps instances `a` and `b` of a message (header entries and point labels).
    fn swap_instances(h: &mut AffordanceHeader, p: &mut [PointAffordance], a: i16, b: i16) {
        h.parts.swap(a as usize, b as usize);
        for q in p {
            if q.instance == a {
                q.instance = b;
            } else if q.instance == b {
                q.instance = a;
            }
        }
    }

    /// Trackers of the closed door of [`scene`] with `gate`: with its true hinge, without.
    fn door_trackers(hinge: Vec3, gate: f64) -> [Tracker; 2] {
        let swing = Hinge {
            point: hinge,
            axis: Vec3::z(),
        };
        let (h0, p0) = scene(0.0, hinge);
        [Some(swing), None].map(|s| Tracker::start(&h0, &p0, 0, 1.2, 0.2, gate, s).unwrap())
    }

    #[test]
    fn a_segment_four_times_smaller_or_grown_by_more_than_half_is_another_part() {
        let hinge = Vec3::new(0.5, 0.3, 0.8);
        for with_hinge in [true, false] {
            let [with, without] = door_trackers(hinge, 0.3);
            let mut t = if with_hinge { with } else { without };
            let (h, p) = scene(0.1, hinge);
            let door: Vec<PointAffordance> =
                p.iter().filter(|q| q.instance == 0).copied().collect();
            // The door's segment with `extra` more points on it (27 at the start).
            let grown = |extra: usize| {
                let mut q = p.clone();
                q.extend(door.iter().cycle().take(extra).copied());
                q
            };
            assert_eq!(door.len(), 27);
            // The whole front merged into the door's segment: five times its points.
            assert_eq!(t.update(&h, &grown(4 * 27)), None, "hinge {with_hinge}");
            // 41 points: more than 1.5 × 27.
            assert_eq!(t.update(&h, &grown(14)), None, "hinge {with_hinge}");
            // The scene with every `n`th of the door's points only.
            let thinned = |n: usize| -> Vec<PointAffordance> {
                p.iter()
                    .enumerate()
                    .filter(|(k, q)| q.instance != 0 || k % n == 0)
                    .map(|(_, q)| *q)
                    .collect()
            };
            // A sliver of it: a fifth of its points.
            assert_eq!(t.update(&h, &thinned(5)), None, "hinge {with_hinge}");
            // 40 points, within 1.5 × 27, and a quarter of them are still the part.
            assert!(t.update(&h, &grown(13)).is_some(), "hinge {with_hinge}");
            let quarter = thinned(4);
            assert!(
                4 * quarter.iter().filter(|q| q.instance == 0).count() >= 27,
                "a quarter at least"
            );
            assert!(t.update(&h, &quarter).is_some(), "hinge {with_hinge}");
        }
    }

    #[test]
    fn normals_that_turned_without_the_centroid_do_not_read_as_an_opening() {
        let hinge = Vec3::new(0.5, 0.3, 0.8);
        let [mut with, mut without] = door_trackers(hinge, 0.1);
        // The door's segment now carries normals turned by 0.9 rad (a patch of the cabinet's
        // side taken in), its points where they were: the centroid did not swing.
        let (h, mut p) = scene(0.0, hinge);
        let turned = Rotation::from_axis_angle(&Vec3::z_axis(), 0.9) * Vec3::x();
        for q in p.iter_mut().filter(|q| q.instance == 0) {
            q.normal = [turned.x as f32, turned.y as f32, turned.z as f32];
        }
        let got = with.update(&h, &p).unwrap();
        assert!(got.abs() < 1e-6, "read {got}");
        // Without a hinge: the centroid's chord is 0, so is the reading.
        let got = without.update(&h, &p).unwrap();
        assert!(got.abs() < 1e-6, "read {got} without a hinge");
        // A door that truly turned reads its angle when the chord allows it: the centroid
        // (0.2 m from the hinge) moves 0.156 m for 0.8 rad, the narrower half side is 0.1 m.
        let [_, mut without] = door_trackers(hinge, 0.3);
        let (h, p) = scene(0.8, hinge);
        let got = without.update(&h, &p).unwrap();
        assert!((got - 0.8 / 1.2).abs() < 1e-6, "read {got}");
        // A drawer whose front percentile jumped 0.3 m (a patch in front of it taken in, one
        // behind, two of its own points hidden) while its centroid came out 2 cm reads the 2 cm.
        let drawer_point = |x: f32, y: f32| PointAffordance {
            position: [x, y, 0.2],
            normal: [1.0, 0.0, 0.0],
            instance: 2,
            ..Default::default()
        };
        let (h0, mut p0) = scene(0.0, hinge);
        p0.extend([drawer_point(0.5, -0.05), drawer_point(0.5, 0.05)]);
        let mut drawer = Tracker::start(&h0, &p0, 2, 1.2, 0.2, 0.25, None).unwrap();
        let (h, mut p) = scene(0.0, hinge);
        for q in p.iter_mut().filter(|q| q.instance == 2) {
            q.position[0] += 0.02;
        }
        // 2 × 0.52 + 3 × 0.8 − 0.32 = 6 × 0.52: the centroid stays 2 cm out.
        p.extend(
            [(0.8, -0.05), (0.8, 0.05), (0.8, 0.1), (-0.32, 0.0)].map(|(x, y)| drawer_point(x, y)),
        );
        let got = drawer.update(&h, &p).unwrap();
        assert!((got - 0.02 / 0.2).abs() < 1e-5, "read {got}");
    }

    #[test]
    fn a_door_with_a_known_hinge_is_found_on_its_swing_and_read_from_either_side() {
        let hinge = Vec3::new(0.5, 0.3, 0.8);
        let [mut with, mut without] = door_trackers(hinge, 0.1);
        // One pull swings the door by 1 rad: its centroid moves 0.19 m, past the 0.1 m gate.
        let (h, p) = scene(1.0, hinge);
        assert_eq!(without.update(&h, &p), None);
        let got = with.update(&h, &p).unwrap();
        assert!((got - 1.0 / 1.2).abs() < 1e-6, "{got}");
        assert_eq!(with.last_progress, Some(got));
        // Seen from behind (the inside face toward the camera, normals reversed), and taken
        // for a large handle there.
        let (mut h, mut p) = scene(1.3, hinge);
        for q in p.iter_mut().filter(|q| q.instance == 0) {
            q.normal = q.normal.map(|v| -v);
        }
        h.parts[0].class = PartClass::LineFixedHandle as u8;
        let got = with.update(&h, &p).unwrap();
        assert!((got - 1.3 / 1.2).abs() < 1e-6, "{got}");
        // Pushed past closed: no progress, never negative.
        let (h, p) = scene(-0.2, hinge);
        assert_eq!(with.update(&h, &p), Some(0.0));
    }

    #[test]
    fn a_door_seen_only_in_part_far_out_is_found_on_the_plane_through_its_hinge() {
        let hinge = Vec3::new(0.5, 0.3, 0.8);
        let [mut with, mut without] = door_trackers(hinge, 0.1);
        // Wide open; the camera sees only the outer 40 % of the door: its centroid lies
        // 0.325 m from the hinge line instead of 0.2 (off the swing circle by 0.125 m).
        let (h, p) = scene(1.3, hinge);
        let far_part = |p: &[PointAffordance]| -> Vec<PointAffordance> {
            p.iter()
                .filter(|q| {
                    let d = crate::opening::point_position(q) - hinge;
                    q.instance != 0 || d.xy().norm() > 0.24
                })
                .copied()
                .collect()
        };
        let seen = far_part(&p);
        assert_eq!(seen.iter().filter(|q| q.instance == 0).count(), 12);
        assert_eq!(without.update(&h, &seen), None, "past the gate");
        let got = with.update(&h, &seen).expect("on the hinge's plane");
        assert!((got - 1.3 / 1.2).abs() < 1e-6, "{got}");
        // The same part moved off the hinge line (a segment 5 cm in front of that plane) is
        // not the door.
        let mut shifted = far_part(&scene(1.3, hinge).1);
        let n = Rotation::from_axis_angle(&Vec3::z_axis(), 1.3) * Vec3::x();
        for q in shifted.iter_mut().filter(|q| q.instance == 0) {
            for k in 0..3 {
                q.position[k] += 0.05 * n[k] as f32;
            }
        }
        let [mut fresh, _] = door_trackers(hinge, 0.1);
        assert_eq!(fresh.update(&h, &shifted), None);
    }

    #[test]
    fn the_swing_beats_a_nearer_neighbour_and_the_gate_serves_when_nothing_is_on_it() {
        let hinge = Vec3::new(0.5, 0.3, 0.8);
        let [mut t, mut plain] = door_trackers(hinge, 0.5);
        // The door swung 1 rad (centroid 0.19 m away); a "door" 0.15 m below the last centroid
        // (off the swing circle by as much) is nearer.
        let (mut h, mut p) = scene(1.0, hinge);
        for q in p.iter_mut().filter(|q| q.instance == 2) {
            q.position = [0.5, 0.5, 0.65];
        }
        // As many points as the door, so only its place tells them apart.
        let neighbour = *p.iter().find(|q| q.instance == 2).unwrap();
        p.extend(std::iter::repeat_n(neighbour, 27));
        h.parts[2].class = PartClass::HingeDoor as u8;
        assert_eq!(plain.reidentify(&h, &p), Some(2), "nearest centroid");
        assert_eq!(t.reidentify(&h, &p), Some(0), "on the swing");
        // The same with the neighbour listed first.
        let (mut h2, mut p2) = (h, p.clone());
        swap_instances(&mut h2, &mut p2, 0, 2);
        assert_eq!(t.reidentify(&h2, &p2), Some(2), "on the swing, listed last");
        let got = t.update(&h, &p).unwrap();
        assert!((got - 1.0 / 1.2).abs() < 1e-6, "{got}");
        assert!(plain.update(&h, &p).is_some());
        // Nothing articulated on the swing (the door taken for the body this time): the
        // gate's nearest is taken.
        h.parts[0].class = PartClass::Other as u8;
        assert_eq!(t.reidentify(&h, &p), Some(2));
    }

    #[test]
    fn a_swing_reads_the_same_wherever_its_point_sits_on_the_hinge_line() {
        let centroid = Vec3::new(0.5, 0.5, 0.8);
        let moved = Vec3::new(0.5, 0.3, 0.8)
            + Rotation::from_axis_angle(&Vec3::z_axis(), 1.0) * Vec3::new(0.0, 0.2, 0.0);
        for dz in [0.0, -0.6, 0.45] {
            let swing = Swing::new(
                Hinge {
                    point: Vec3::new(0.5, 0.3, 0.8 + dz),
                    axis: Vec3::z(),
                },
                &centroid,
            );
            assert!(swing.off_circle(&moved) < 1e-9, "dz {dz}");
            let below = moved - Vec3::new(0.0, 0.0, 0.1);
            assert!((swing.off_circle(&below) - 0.1).abs() < 1e-9, "dz {dz}");
            // Normals with a component along the hinge (noise, a tilted face) read the angle of
            // their projections.
            let from = Vec3::new(1.0, 0.0, 0.5);
            let to = Rotation::from_axis_angle(&Vec3::z_axis(), 0.7) * from;
            assert!((swing.angle(&from, &to) - 0.7).abs() < 1e-9, "dz {dz}");
            // The centroid's swing, wherever the hinge point sits along the line.
            assert!(
                (swing.centroid_angle(&centroid, &moved) - 1.0).abs() < 1e-9,
                "dz {dz}"
            );
            assert!(
                (swing.centroid_angle(&moved, &centroid) + 1.0).abs() < 1e-9,
                "closing reads negative, dz {dz}"
            );
        }
    }

    #[test]
    fn points_of_no_known_instance_are_no_part() {
        let hinge = Vec3::new(0.5, 0.3, 0.8);
        let [mut with, _] = door_trackers(hinge, 0.1);
        let (h, mut p) = scene(0.2, hinge);
        for instance in [-1, MAX_PARTS as i16, i16::MAX] {
            p.push(PointAffordance {
                position: [0.5, 0.3, 0.8],
                instance,
                ..Default::default()
            });
        }
        let got = with.update(&h, &p).expect("the door, on its swing");
        assert!((got - 0.2 / 1.2).abs() < 1e-6, "{got}");
    }

    /// A closed drawer, instance 0: a front of 5 × 3 points facing +x at x = 0.5, centred on
    /// y = 0, z = 0.4, moved out by `travel`.
    fn drawer(travel: f64) -> (AffordanceHeader, Vec<PointAffordance>) {
        let mut header = AffordanceHeader {
            part_count: 1,
            ..Default::default()
        };
        header.parts[0] = PartScore {
            instance: 0,
            class: PartClass::SliderDrawer as u8,
            ..Default::default()
        };
        let mut points = Vec::new();
        for y in [-0.2, -0.1, 0.0, 0.1, 0.2] {
            for z in [0.35, 0.4, 0.45] {
                points.push(point([0.5 + travel, y, z], [1.0, 0.0, 0.0]));
            }
        }
        (header, points)
    }

    fn point(position: [f64; 3], normal: [f64; 3]) -> PointAffordance {
        PointAffordance {
            position: position.map(|x| x as f32),
            normal: normal.map(|x| x as f32),
            instance: 0,
            ..Default::default()
        }
    }

    #[test]
    fn a_drawer_pulled_far_out_reads_its_front_though_its_sides_and_inside_joined_it() {
        let (h0, p0) = drawer(0.0);
        let mut t = Tracker::start(&h0, &p0, 0, 1.2, 0.2, 0.25, None).unwrap();
        let (h, mut p) = drawer(0.2);
        // Its inside (facing up) and a side (facing −y), between the old front and the new:
        // 30 more points, three times the front's, more than a door may grow.
        for k in 0..15 {
            let x = 0.5 + 0.2 * k as f64 / 15.0;
            p.push(point([x, 0.0, 0.3], [0.0, 0.0, 1.0]));
            p.push(point([x, -0.22, 0.4], [0.0, -1.0, 0.0]));
        }
        assert!(p.len() as f64 > MOST_GROWTH * p0.len() as f64);
        let progress = t.update(&h, &p).expect("the drawer, grown");
        // The front's travel, 0.2 m; the centroid, pulled back by the inside, reads less.
        assert!((0.5..=1.0).contains(&progress), "{progress}");
        let by_centroid = progress * 0.2;
        let inside = 0.2 * 7.0 / 15.0;
        let centroid = (15.0 * 0.2 + 30.0 * inside) / 45.0;
        assert!(
            (by_centroid - centroid).abs() < 1e-3,
            "{by_centroid} vs {centroid}"
        );
        // More than four times the points: another part.
        let (h, mut far) = drawer(0.2);
        for k in 0..46 {
            far.push(point([0.5 + 0.004 * k as f64, 0.0, 0.3], [0.0, 0.0, 1.0]));
        }
        assert_eq!(t.update(&h, &far), None);
    }

    #[test]
    fn surfaces_that_joined_a_drawer_without_facing_its_way_do_not_read_as_travel() {
        let (h0, p0) = drawer(0.0);
        let mut t = Tracker::start(&h0, &p0, 0, 1.2, 0.2, 0.25, None).unwrap();
        // A bottom-hinged door below it lies open, flat in front of it, in the drawer's
        // segment: its points face up and lie up to 0.4 m out, and they pull the centroid out.
        let (h, mut p) = drawer(0.0);
        for k in 0..20 {
            p.push(point([0.52 + 0.02 * k as f64, 0.0, 0.3], [0.0, 0.0, 1.0]));
        }
        assert_eq!(t.update(&h, &p), Some(0.0));
        // A handle that came into view, two points standing 5 cm proud: the front is a
        // percentile of the face, not its farthest point.
        let (h, mut knob) = drawer(0.0);
        knob.push(point([0.55, 0.0, 0.4], [1.0, 0.0, 0.0]));
        knob.push(point([0.55, 0.02, 0.4], [1.0, 0.0, 0.0]));
        assert_eq!(t.update(&h, &knob), Some(0.0));
        // Without the facing filter the whole segment's front would have read 0.3 m out.
        let own: Vec<f64> = p.iter().map(|q| q.position[0] as f64).collect();
        let mut sorted = own.clone();
        sorted.sort_by(f64::total_cmp);
        assert!(sorted[(sorted.len() - 1) * 3 / 4] - 0.5 > 0.2);
    }

    #[test]
    fn a_front_that_turned_is_not_a_drawer_that_slid() {
        let (h0, p0) = drawer(0.0);
        let mut t = Tracker::start(&h0, &p0, 0, 1.2, 0.2, 0.25, None).unwrap();
        // The segment is now a door swung by 25° about a vertical line through its −y edge:
        // its free edge and centroid came out, and so would the front of all its points.
        let r = Rotation::from_axis_angle(&Vec3::z_axis(), 25f64.to_radians());
        let hinge = Vec3::new(0.5, -0.2, 0.0);
        let (h, mut p) = drawer(0.0);
        for q in &mut p {
            let at = hinge + r * (crate::opening::point_position(q) - hinge);
            let n = r * Vec3::x();
            *q = point([at.x, at.y, at.z], [n.x, n.y, n.z]);
        }
        assert_eq!(t.update(&h, &p), None);
        // Turned by 10° (sensor noise, a slightly skewed drawer): still read.
        let r = Rotation::from_axis_angle(&Vec3::z_axis(), 10f64.to_radians());
        let (h, mut p) = drawer(0.1);
        for q in &mut p {
            let n = r * Vec3::x();
            q.normal = [n.x as f32, n.y as f32, n.z as f32];
        }
        let progress = t.update(&h, &p).expect("a drawer");
        assert!((progress - 0.5).abs() < 1e-6, "{progress}");
        // Two facing points turned by 30° are too few to say the front turned: the drawer,
        // seen from above now (its other points face up), is still read.
        let turned = Rotation::from_axis_angle(&Vec3::z_axis(), 30f64.to_radians()) * Vec3::x();
        let (h, mut p) = drawer(0.0);
        for (k, q) in p.iter_mut().enumerate() {
            let n = if k < 2 { turned } else { Vec3::z() };
            q.normal = [n.x as f32, n.y as f32, n.z as f32];
        }
        assert_eq!(t.update(&h, &p), Some(0.0));
    }
}
