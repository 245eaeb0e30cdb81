//! Choosing what to act on in one `perception/affordance` result.

use parta_schemas::{AffordanceHeader, PartClass, PartScore, PointAffordance, Primitive};

use crate::geometry::{Action, Vec3, rotation};

/// The part, point and primitive chosen for one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Choice {
    /// Instance index of the acted part (in this message).
    pub instance: u16,
    /// Its class.
    pub class: PartClass,
    /// Index of the acted point in the payload.
    pub point_index: u32,
    /// The part's score.
    pub score: f32,
    /// What to do there.
    pub action: Action,
}

/// Why nothing in a message can be acted on.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error(
    "nothing actionable: {parts} parts, best actionable score {best_score:?} (minimum {min_score})"
)]
pub struct NothingActionable {
    /// Parts in the message.
    pub parts: u32,
    /// Best score among actionable classes, if any.
    pub best_score: Option<f32>,
    /// The threshold.
    pub min_score: f32,
}

fn unit(v: [f32; 3]) -> Option<Vec3> {
    let v = Vec3::new(v[0] as f64, v[1] as f64, v[2] as f64);
    let norm = v.norm();
    (norm.is_finite() && norm > 1e-6).then(|| v / norm)
}

/// Most candidate points per part in [`rank`]: the part's best point and the next best ones.
pub const MAX_POINTS_PER_PART: usize = 4;
/// Candidate points of one part lie at least this far apart (m): a neighbour of a point whose
/// approach failed would fail the same way.
pub const MIN_CANDIDATE_SPACING_M: f64 = 0.02;

/// Picks the best-scoring actionable part with `score ≥ min_score`, then its best point,
/// that point's normal and direction: the first of [`rank`].
pub fn choose(
    header: &AffordanceHeader,
    points: &[PointAffordance],
    min_score: f32,
) -> Result<Choice, NothingActionable> {
    rank(header, points, min_score).map(|ranked| ranked[0])
}

/// Every candidate of one message in the order the policy tries them: parts by score (those
/// with `score ≥ min_score`, actionable classes only), and within a part its best point
/// (`PartScore::best_point`) first, then up to [`MAX_POINTS_PER_PART`] − 1 more of its points by
/// score, each at least [`MIN_CANDIDATE_SPACING_M`] from the ones before. Points without a
/// usable normal or direction (zero length) are passed over. Never empty when `Ok`.
///
/// A point's `direction` is for the point's own better primitive, so that primitive is used
/// (the part's when the point's is not a valid value): acting along a direction scored for the
/// other primitive would be meaningless.
pub fn rank(
    header: &AffordanceHeader,
    points: &[PointAffordance],
    min_score: f32,
) -> Result<Vec<Choice>, NothingActionable> {
    let count = (header.part_count as usize).min(header.parts.len());
    let mut parts: Vec<_> = header.parts[..count]
        .iter()
        .filter_map(|p| Some((p, PartClass::try_from(p.class).ok()?)))
        .filter(|(_, class)| class.is_actionable())
        .collect();
    let best_score = parts.iter().map(|(p, _)| p.score).reduce(f32::max);
    // Stable: equal scores keep message order, so the ranking is a function of the message.
    parts.sort_by(|a, b| b.0.score.total_cmp(&a.0.score));
    let mut ranked = Vec::new();
    for (part, class) in parts {
        if part.score < min_score {
            break;
        }
        let mut order: Vec<u32> = (0..points.len() as u32)
            .filter(|&i| {
                i != part.best_point && points[i as usize].instance == part.instance as i16
            })
            .collect();
        order.sort_by(|&a, &b| {
            points[b as usize]
                .score
                .total_cmp(&points[a as usize].score)
                .then(a.cmp(&b))
        });
        let first = ranked.len();
        for index in std::iter::once(part.best_point).chain(order) {
            if ranked.len() - first >= MAX_POINTS_PER_PART {
                break;
            }
            let Some(choice) = candidate(part, class, points, index) else {
                continue;
            };
            let spaced = ranked[first..].iter().all(|c: &Choice| {
                (c.action.point - choice.action.point).norm() >= MIN_CANDIDATE_SPACING_M
            });
            if spaced {
                ranked.push(choice);
            }
        }
    }
    if ranked.is_empty() {
        return Err(NothingActionable {
            parts: header.part_count,
            best_score,
            min_score,
        });
    }
    Ok(ranked)
}

/// Acting at point `index` of `part`, if the point exists and has a usable normal and direction.
fn candidate(
    part: &PartScore,
    class: PartClass,
    points: &[PointAffordance],
    index: u32,
) -> Option<Choice> {
    let point = points.get(index as usize)?;
    let (normal, direction) = (unit(point.normal)?, unit(point.direction)?);
    let primitive = Primitive::try_from(point.primitive)
        .or_else(|_| Primitive::try_from(part.primitive))
        .unwrap_or(Primitive::Pull);
    let p = point.position;
    Some(Choice {
        instance: part.instance,
        class,
        point_index: index,
        score: part.score,
        action: Action {
            point: Vec3::new(p[0] as f64, p[1] as f64, p[2] as f64),
            normal,
            direction,
            primitive,
            part_rotation: rotation(&part.world_from_part),
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn point(x: f32, primitive: Primitive) -> PointAffordance {
        PointAffordance {
            position: [x, 0.0, 0.5],
            normal: [1.0, 0.0, 0.0],
            direction: [0.0, 2.0, 0.0],
            instance: 0,
            primitive: primitive as u8,
            ..Default::default()
        }
    }

    fn part(instance: u16, class: PartClass, score: f32, best_point: u32) -> PartScore {
        PartScore {
            instance,
            class: class as u8,
            primitive: Primitive::Pull as u8,
            score,
            best_point,
            ..Default::default()
        }
    }

    fn header(parts: &[PartScore]) -> AffordanceHeader {
        let mut h = AffordanceHeader {
            part_count: parts.len() as u32,
            ..Default::default()
        };
        h.parts[..parts.len()].copy_from_slice(parts);
        h
    }

    #[test]
    fn picks_the_best_part_and_its_best_point() {
        let points = [
            point(0.1, Primitive::Pull),
            point(0.2, Primitive::Push),
            point(0.3, Primitive::Pull),
        ];
        let h = header(&[
            part(0, PartClass::HingeDoor, 0.3, 0),
            part(1, PartClass::LineFixedHandle, 0.7, 2),
            part(2, PartClass::Other, 0.99, 1),
        ]);
        let c = choose(&h, &points, 0.05).unwrap();
        assert_eq!(c.instance, 1, "the body (class other) is never acted on");
        assert_eq!(c.class, PartClass::LineFixedHandle);
        assert_eq!(c.point_index, 2);
        assert_eq!(c.score, 0.7);
        assert!((c.action.point.x - 0.3).abs() < 1e-6);
        assert!(
            (c.action.direction - Vec3::y()).norm() < 1e-9,
            "direction normalized"
        );
        assert_eq!(c.action.primitive, Primitive::Pull);
    }

    #[test]
    fn the_points_primitive_goes_with_its_direction() {
        let points = [point(0.2, Primitive::Push)];
        let h = header(&[part(0, PartClass::SliderDrawer, 0.5, 0)]);
        assert_eq!(
            choose(&h, &points, 0.05).unwrap().action.primitive,
            Primitive::Push
        );
    }

    #[test]
    fn low_scores_and_degenerate_points_are_not_actionable() {
        let points = [point(0.1, Primitive::Pull)];
        let h = header(&[part(0, PartClass::HingeDoor, 0.04, 0)]);
        let e = choose(&h, &points, 0.05).unwrap_err();
        assert_eq!(e.best_score, Some(0.04));
        let mut flat = points;
        flat[0].direction = [0.0; 3];
        let h = header(&[part(0, PartClass::HingeDoor, 0.9, 0)]);
        assert!(choose(&h, &flat, 0.05).is_err());
        // The next best part is taken when the best one's point is degenerate.
        let mut points = [flat[0], point(0.4, Primitive::Pull)];
        points[1].instance = 1;
        let h = header(&[
            part(0, PartClass::HingeDoor, 0.9, 0),
            part(1, PartClass::HingeDoor, 0.5, 1),
        ]);
        assert_eq!(choose(&h, &points, 0.05).unwrap().instance, 1);
        assert!(choose(&header(&[]), &[], 0.05).is_err());
    }

    #[test]
    fn rank_orders_parts_then_points_spaced_apart() {
        let mut points: Vec<PointAffordance> = (0..8)
            .map(|i| {
                let mut p = point(0.1 + 0.01 * i as f32, Primitive::Pull);
                p.instance = if i < 6 { 0 } else { 1 };
                p.score = [0.2, 0.9, 0.8, 0.7, 0.6, 0.5, 0.4, 0.3][i];
                p
            })
            .collect();
        // Point 1 (the best) is 1 cm from points 0 and 2: too close to count as other tries.
        points[3].position[0] = 0.5;
        points[4].position[0] = 0.6;
        points[5].direction = [0.0; 3];
        points[6].position[0] = 0.9;
        let h = header(&[
            part(0, PartClass::HingeDoor, 0.6, 1),
            part(1, PartClass::LineFixedHandle, 0.7, 7),
        ]);
        let ranked = rank(&h, &points, 0.05).unwrap();
        let order: Vec<(u16, u32)> = ranked.iter().map(|c| (c.instance, c.point_index)).collect();
        // Part 1 first (score 0.7): its best point 7, then point 6. Part 0: best point 1, then
        // by score 2 (1 cm from 1: skipped), 3, 4, 5 (degenerate: skipped), 0 (1 cm from 1:
        // skipped).
        assert_eq!(order, vec![(1, 7), (1, 6), (0, 1), (0, 3), (0, 4)]);
        assert_eq!(choose(&h, &points, 0.05).unwrap(), ranked[0]);
        assert!(ranked.iter().all(|c| c.score >= 0.6));
    }
}
