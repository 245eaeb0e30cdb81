//! Choosing what to act on in one `perception/affordance` result.

use parta_schemas::{AffordanceHeader, PartClass, PointAffordance, Primitive};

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

/// Picks the best-scoring actionable part with `score ≥ min_score`, then its best point,
/// that point's normal and direction. Parts whose best point has no usable normal or direction
/// (zero length) are passed over for the next best.
///
/// The primitive is the part's (`PartScore::primitive`); the point's `direction` is for the
/// point's own better primitive, so when the two disagree the point's primitive is used:
/// acting along a direction scored for the other primitive would be meaningless.
pub fn choose(
    header: &AffordanceHeader,
    points: &[PointAffordance],
    min_score: f32,
) -> Result<Choice, NothingActionable> {
    let count = (header.part_count as usize).min(header.parts.len());
    let mut candidates: Vec<_> = header.parts[..count]
        .iter()
        .filter_map(|p| Some((p, PartClass::try_from(p.class).ok()?)))
        .filter(|(_, class)| class.is_actionable())
        .collect();
    let best_score = candidates.iter().map(|(p, _)| p.score).reduce(f32::max);
    candidates.sort_by(|a, b| b.0.score.total_cmp(&a.0.score));
    for (part, class) in candidates {
        if part.score < min_score {
            break;
        }
        let Some(point) = points.get(part.best_point as usize) else {
            continue;
        };
        let (Some(normal), Some(direction)) = (unit(point.normal), unit(point.direction)) else {
            continue;
        };
        let primitive = Primitive::try_from(point.primitive)
            .or_else(|_| Primitive::try_from(part.primitive))
            .unwrap_or(Primitive::Pull);
        let p = point.position;
        return Ok(Choice {
            instance: part.instance,
            class,
            point_index: part.best_point,
            score: part.score,
            action: Action {
                point: Vec3::new(p[0] as f64, p[1] as f64, p[2] as f64),
                normal,
                direction,
                primitive,
                part_rotation: rotation(&part.world_from_part),
            },
        });
    }
    Err(NothingActionable {
        parts: header.part_count,
        best_score,
        min_score,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use parta_schemas::PartScore;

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
        let points = [flat[0], point(0.4, Primitive::Pull)];
        let h = header(&[
            part(0, PartClass::HingeDoor, 0.9, 0),
            part(1, PartClass::HingeDoor, 0.5, 1),
        ]);
        assert_eq!(choose(&h, &points, 0.05).unwrap().instance, 1);
        assert!(choose(&header(&[]), &[], 0.05).is_err());
    }
}
