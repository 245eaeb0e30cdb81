//! Choosing what to act on in one `perception/affordance` result.

use parta_schemas::{AffordanceHeader, PartClass, PartScore, PointAffordance, Primitive};

use tracing::{debug, info};

use crate::geometry::{self, Action, PullPath, Vec3, rotation};
use crate::hook;
use crate::opening::{Opening, bar_direction, bar_frame, estimate, handle_grip};
use crate::progress::{Articulation, target_instance};
use crate::settings::{CandidateOrder, PolicySettings};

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
/// Most candidate points per part when [`informed`] filters them: a refused candidate costs
/// no step, so more of each part is looked at before the part is given up.
pub const INFORMED_POINTS_PER_PART: usize = 16;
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
    rank_up_to(header, points, min_score, MAX_POINTS_PER_PART)
}

/// [`rank`] with up to `per_part` candidates per part (at least 1).
pub fn rank_up_to(
    header: &AffordanceHeader,
    points: &[PointAffordance],
    min_score: f32,
    per_part: usize,
) -> Result<Vec<Choice>, NothingActionable> {
    let per_part = per_part.max(1);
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
            if ranked.len() - first >= per_part {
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

/// The actionable parts of a message with their classes, in message order.
fn actionable_parts(header: &AffordanceHeader) -> Vec<(&PartScore, PartClass)> {
    let count = (header.part_count as usize).min(header.parts.len());
    header.parts[..count]
        .iter()
        .filter_map(|p| Some((p, PartClass::try_from(p.class).ok()?)))
        .filter(|(_, class)| class.is_actionable())
        .collect()
}

/// The ablation without part score ([`CandidateOrder::PointScore`]): the points of every
/// actionable part by their own score over the whole cloud (ties by index), at most
/// `per_part` per part, each at least [`MIN_CANDIDATE_SPACING_M`] from the part's earlier
/// candidates. A choice's `score` is its point's.
pub fn rank_by_point_score(
    header: &AffordanceHeader,
    points: &[PointAffordance],
    per_part: usize,
) -> Result<Vec<Choice>, NothingActionable> {
    let parts = actionable_parts(header);
    let part_of = |i: usize| {
        parts
            .iter()
            .position(|(p, _)| points[i].instance == p.instance as i16)
    };
    let mut order: Vec<(usize, usize)> = (0..points.len())
        .filter_map(|i| Some((i, part_of(i)?)))
        .collect();
    order.sort_by(|&(a, _), &(b, _)| points[b].score.total_cmp(&points[a].score).then(a.cmp(&b)));
    let mut ranked: Vec<(usize, Choice)> = Vec::new();
    for (i, k) in order {
        let (part, class) = parts[k];
        if ranked.iter().filter(|(pk, _)| *pk == k).count() >= per_part.max(1) {
            continue;
        }
        let Some(mut choice) = candidate(part, class, points, i as u32) else {
            continue;
        };
        let spaced = ranked
            .iter()
            .filter(|(pk, _)| *pk == k)
            .all(|(_, c)| (c.action.point - choice.action.point).norm() >= MIN_CANDIDATE_SPACING_M);
        if spaced {
            choice.score = points[i].score;
            ranked.push((k, choice));
        }
    }
    per_part_ranking(header, ranked)
}

/// The choices of a ranking built per part (`(part, choice)` pairs in order), or why there is
/// none.
fn per_part_ranking(
    header: &AffordanceHeader,
    ranked: Vec<(usize, Choice)>,
) -> Result<Vec<Choice>, NothingActionable> {
    if ranked.is_empty() {
        return Err(NothingActionable {
            parts: header.part_count,
            best_score: None,
            min_score: 0.0,
        });
    }
    Ok(ranked.into_iter().map(|(_, c)| c).collect())
}

/// SplitMix64's output function: a well-mixed hash of `x`, so a random choice is a pure
/// function of the seed, the observation and the candidate.
fn mix(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Directions the data collection tries per point and primitive (its Fibonacci hemisphere).
pub const RANDOM_DIRECTIONS: usize = 68;

/// Direction `i` of `count` in the data collection's scheme (`parta_collect::directions`):
/// the pull hemisphere around `n` (away from the surface), reflected for a push.
pub fn scheme_direction(n: &Vec3, i: usize, count: usize, primitive: Primitive) -> Vec3 {
    let (t, b) = geometry::tangent_frame(n);
    let c = 1.0 - (i as f64 + 0.5) / count.max(1) as f64;
    let s = (1.0 - c * c).max(0.0).sqrt();
    let phi = i as f64 * std::f64::consts::PI * (3.0 - 5.0f64.sqrt());
    let d = (s * (phi.cos() * t + phi.sin() * b) + c * n).normalize();
    match primitive {
        Primitive::Pull => d,
        Primitive::Push => -d,
    }
}

/// The random baseline ([`CandidateOrder::Random`]): the points of the actionable parts in an
/// order drawn from `seed` (at most `per_part` per part, as many as [`rank`] would try), each
/// with a random primitive and a random direction of the scheme. A choice's `score` is 0.
pub fn rank_random(
    header: &AffordanceHeader,
    points: &[PointAffordance],
    per_part: usize,
    seed: u64,
) -> Result<Vec<Choice>, NothingActionable> {
    let parts = actionable_parts(header);
    let mut keyed: Vec<(u64, usize, usize)> = (0..points.len())
        .filter_map(|i| {
            let k = parts
                .iter()
                .position(|(p, _)| points[i].instance == p.instance as i16)?;
            Some((mix(seed ^ mix(i as u64)), i, k))
        })
        .collect();
    keyed.sort_unstable();
    let mut ranked: Vec<(usize, Choice)> = Vec::new();
    for (key, i, k) in keyed {
        if ranked.iter().filter(|(pk, _)| *pk == k).count() >= per_part.max(1) {
            continue;
        }
        let (part, class) = parts[k];
        let Some(mut choice) = candidate(part, class, points, i as u32) else {
            continue;
        };
        let draw = mix(key);
        let primitive = if draw & 1 == 0 {
            Primitive::Pull
        } else {
            Primitive::Push
        };
        let a = &mut choice.action;
        a.primitive = primitive;
        a.direction = scheme_direction(
            &a.normal,
            ((draw >> 1) % RANDOM_DIRECTIONS as u64) as usize,
            RANDOM_DIRECTIONS,
            primitive,
        );
        choice.score = 0.0;
        ranked.push((k, choice));
    }
    per_part_ranking(header, ranked)
}

/// Acting at point `index` of `part`, if the point exists and has a usable normal and direction.
fn candidate(
    part: &PartScore,
    class: PartClass,
    points: &[PointAffordance],
    index: u32,
) -> Option<Choice> {
    let point = points.get(index as usize)?;
    // A part's best point may have been taken from it since (the gripper's own points).
    if point.instance != part.instance as i16 {
        return None;
    }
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
            path: None,
            hook: false,
        },
    })
}

/// A push presses the surface along `−n`, so it can open a part only where the surface faces
/// against the opening motion `t` of the point: `n · t` at most this (the back of an ajar
/// door's free edge, the inside of a drawer front). A push on a door's or drawer's front face
/// (`n · t ≈ 1`) can only close it.
pub const PUSH_MAX_NORMAL_ALONG_OPENING: f64 = -0.2;
/// An allowed push moves along its proposed direction if that keeps at least this component
/// along the opening motion, else along the opening motion itself.
pub const PUSH_MIN_DIRECTION_ALONG_OPENING: f64 = 0.3;

/// Why [`informed`] passes a candidate over.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum Refusal {
    /// A push on a surface that faces the way the part opens.
    #[error(
        "a push there can only close the part: normal · opening direction {normal_along:.2} \
         > {PUSH_MAX_NORMAL_ALONG_OPENING}"
    )]
    PushCloses {
        /// `n · t` at the point.
        normal_along: f64,
    },
}

/// Bounds a candidate of [`rank`] by how its part opens, as the observation tells
/// ([`crate::opening`]): the articulated part is the acted one or, for a handle, the door or
/// drawer it sits on ([`target_instance`]).
///
/// - A fixed handle is pulled (a push on it presses the part's front), with the fingers
///   closing across the bar's observed length.
/// - A pull moves along the opening motion: a drawer straight out along its front normal by
///   [`PolicySettings::drawer_pull_distance_m`], a door on an arc of
///   [`PolicySettings::door_pull_arc_rad`] about its likely hinge.
/// - A push is refused where it can only close the part ([`PUSH_MAX_NORMAL_ALONG_OPENING`]);
///   an allowed one never moves against the opening ([`PUSH_MIN_DIRECTION_ALONG_OPENING`]).
/// - With [`PolicySettings::hook_handleless_parts`], a door or drawer with no handle seen on
///   it ([`has_handle`]) is hooked wherever the candidate was ([`crate::hook`]), if a hook
///   can be placed; else it is bounded as above.
///
/// A candidate whose part's opening cannot be told (no articulated part near, too few points)
/// is returned unchanged.
pub fn informed(
    choice: Choice,
    header: &AffordanceHeader,
    points: &[PointAffordance],
    s: &PolicySettings,
) -> Result<Choice, Refusal> {
    informed_hooking(choice, header, points, s, s.hook_handleless_parts)
}

/// [`informed`], hooking handle-less parts only where `hook` says so.
fn informed_hooking(
    choice: Choice,
    header: &AffordanceHeader,
    points: &[PointAffordance],
    s: &PolicySettings,
    hook: bool,
) -> Result<Choice, Refusal> {
    let mut out = choice;
    let a = &mut out.action;
    let Some(opening) = target_instance(header, points, choice.instance)
        .and_then(|target| estimate(header, points, target, &a.point))
    else {
        return Ok(out);
    };
    debug!(
        instance = choice.instance,
        class = ?choice.class,
        point = ?a.point,
        normal = ?a.normal,
        outward = ?opening.outward,
        hinge = ?opening.hinge,
        "opening estimate"
    );
    let handle = is_handle(choice.class);
    if hook
        && !handle
        && opening.instance == choice.instance
        && !has_handle(header, points, choice.instance)
        && let Some(h) = hook::hook(
            points,
            choice.instance,
            &opening.outward,
            opening.articulation,
            s,
        )
    {
        let up = Vec3::z();
        let moving = Opening {
            hinge: h.hinge,
            ..opening
        };
        a.primitive = Primitive::Push;
        a.normal = up;
        // The push's contact pose puts the TCP at the hook.
        a.point = h.tcp - up * (s.finger_tip_offset_m + s.push_contact_gap_m);
        a.part_rotation = h.frame;
        a.direction = moving.direction_at(&h.tcp);
        a.path = Some(match h.hinge {
            Some(hinge) => PullPath::Arc {
                hinge,
                angle: s.door_pull_arc_rad,
            },
            None => PullPath::Straight {
                distance: s.drawer_pull_distance_m,
            },
        });
        a.hook = true;
        debug!(tcp = ?h.tcp, hinge = ?h.hinge, "hook");
        return Ok(out);
    }
    if handle {
        a.primitive = Primitive::Pull;
        let bar = bar_direction(points, choice.instance, &opening.outward);
        if let Some(bar) = bar {
            a.part_rotation = bar_frame(&opening.outward, &bar);
        }
        if let Some(grip) = handle_grip(
            points,
            choice.instance,
            &opening.outward,
            bar.as_ref(),
            &a.point,
        ) {
            a.point = grip;
            a.normal = opening.outward;
        }
        debug!(bar = ?bar, grip = ?a.point, "handle grasp");
    }
    let t = opening.direction_at(&a.point);
    match a.primitive {
        Primitive::Pull => {
            a.direction = t;
            a.path = Some(match (opening.articulation, opening.hinge) {
                (Articulation::Revolute, Some(hinge)) => PullPath::Arc {
                    hinge,
                    angle: s.door_pull_arc_rad,
                },
                _ => PullPath::Straight {
                    distance: s.drawer_pull_distance_m,
                },
            });
        }
        Primitive::Push => {
            let normal_along = a.normal.dot(&t);
            if normal_along > PUSH_MAX_NORMAL_ALONG_OPENING {
                return Err(Refusal::PushCloses { normal_along });
            }
            if a.direction.dot(&t) < PUSH_MIN_DIRECTION_ALONG_OPENING {
                a.direction = t;
            }
        }
    }
    Ok(out)
}

fn is_handle(class: PartClass) -> bool {
    matches!(
        class,
        PartClass::LineFixedHandle | PartClass::RoundFixedHandle
    )
}

/// Whether a handle segment (of at least [`crate::opening::MIN_PART_POINTS`] points) sits on
/// articulated instance `part`: one whose nearest door or drawer ([`target_instance`]) it is.
pub fn has_handle(header: &AffordanceHeader, points: &[PointAffordance], part: u16) -> bool {
    let count = (header.part_count as usize).min(header.parts.len());
    (0..count as u16).any(|i| {
        PartClass::try_from(header.parts[i as usize].class).is_ok_and(is_handle)
            && points.iter().filter(|p| p.instance == i as i16).count()
                >= crate::opening::MIN_PART_POINTS
            && target_instance(header, points, i) == Some(part)
    })
}

/// The best candidate of one message ([`rank`]) not in `tried` whose first goal can be
/// planned; every candidate acted on or found unplannable joins `tried`. Unplannable ones
/// (e.g. an approach that leaves the workspace) are passed over without spending a step.
/// With [`PolicySettings::informed_actions`]: each is bounded by [`informed`] first; parts
/// below `min_part_score` follow the others; after every proposal, each refused push is offered
/// once more as a pull at its point; candidates within [`MIN_CANDIDATE_SPACING_M`] of a point
/// in `avoid` (acted on before without progress) are passed over, and so is a handle's grasp
/// whose grip is (every candidate on the handle leads to that grip); a hook stands for every
/// candidate of its part (it is one try, and passed over too when its own point is in
/// `avoid`), and once every other candidate is spent the candidates of a part whose hook is
/// in `avoid` come back unhooked. The error says why none is left.
pub fn next_candidate(
    s: &PolicySettings,
    header: &AffordanceHeader,
    points: &[PointAffordance],
    tried: &mut Vec<u32>,
    avoid: &[Vec3],
) -> Result<Choice, String> {
    // Informed, parts below `min_part_score` come after every part above it (the ranking is
    // by score) instead of not at all: a candidate refused there costs no step, and a part the
    // network scored low may still be one a pull can open.
    let (min_score, per_part) = if s.informed_actions {
        (0.0, INFORMED_POINTS_PER_PART)
    } else {
        (s.min_part_score, MAX_POINTS_PER_PART)
    };
    let ranked = match s.candidate_order {
        CandidateOrder::PartScore => rank_up_to(header, points, min_score, per_part),
        CandidateOrder::PointScore => rank_by_point_score(header, points, per_part),
        CandidateOrder::Random => rank_random(
            header,
            points,
            per_part,
            s.seed ^ mix(header.driver_time_ns),
        ),
    }
    .map_err(|e| e.to_string())?;
    let tried_before = ranked
        .iter()
        .filter(|c| tried.contains(&c.point_index))
        .count();
    // First every candidate as proposed (informed: bounded, refused ones passed over), then,
    // informed, each refused push again as a pull at its point (keyed apart in `tried`): the
    // network chose the place, only the primitive could not open the part there. Last, the
    // candidates of parts whose hook was tried without progress, unhooked (see
    // [`Pass::Unhooked`]).
    let proposed = ranked.iter().map(|c| (c.point_index, *c, Pass::Proposed));
    let fallback = ranked
        .iter()
        .filter(|_| s.informed_actions)
        .map(|c| (c.point_index | PULL_FALLBACK_KEY, *c, Pass::PullFallback));
    let unhooked = ranked
        .iter()
        .filter(|_| s.informed_actions && s.hook_handleless_parts)
        .map(|c| (c.point_index | UNHOOKED_KEY, *c, Pass::Unhooked));
    let avoided = |p: &Vec3| {
        avoid
            .iter()
            .any(|q| (q - p).norm() < MIN_CANDIDATE_SPACING_M)
    };
    let mut unplannable = 0;
    for (key, choice, pass) in proposed.chain(fallback).chain(unhooked) {
        if tried.contains(&key) {
            continue;
        }
        if s.informed_actions && avoided(&choice.action.point) {
            continue;
        }
        let choice = if !s.informed_actions {
            tried.push(key);
            choice
        } else if pass == Pass::Unhooked {
            match informed(choice, header, points, s) {
                Ok(hooked) if hooked.action.hook && avoided(&hooked.action.point) => {}
                _ => continue,
            }
            tried.push(key);
            let unhooked = informed_hooking(choice, header, points, s, false).or_else(|_| {
                let mut pull = choice;
                pull.action.primitive = Primitive::Pull;
                informed_hooking(pull, header, points, s, false)
            });
            // Only a push is ever refused, so the pull is there.
            let Ok(unhooked) = unhooked else {
                continue;
            };
            unhooked
        } else {
            let as_pull = pass == Pass::PullFallback;
            let proposed = informed(choice, header, points, s);
            if as_pull != proposed.is_err() {
                // The proposal pass does not act on refused ones, the fallback only on them.
                if let (false, Err(e)) = (as_pull, &proposed) {
                    unplannable += 1;
                    info!(
                        instance = choice.instance,
                        point = choice.point_index,
                        "passing over a candidate: {e}"
                    );
                }
                continue;
            }
            tried.push(key);
            let acted = if as_pull {
                let mut pull = choice;
                pull.action.primitive = Primitive::Pull;
                informed(pull, header, points, s)
            } else {
                proposed
            };
            let acted = match acted {
                Ok(acted) => acted,
                Err(e) => {
                    unplannable += 1;
                    info!(point = choice.point_index, "passing over a candidate: {e}");
                    continue;
                }
            };
            if acted.action.hook {
                // Every candidate of the part leads to this one hook: it is one try.
                for c in ranked.iter().filter(|c| c.instance == choice.instance) {
                    tried.extend([c.point_index, c.point_index | PULL_FALLBACK_KEY]);
                }
            }
            // A hook or a handle's grasp moves the point (behind the part's edge, to the
            // handle's grip), which the part's or handle's other candidates share: acted on
            // without progress, it is spent for all of them.
            if avoided(&acted.action.point) {
                continue;
            }
            acted
        };
        match geometry::first_goal(&choice.action, s) {
            Ok(_) => {
                let a = &choice.action;
                info!(
                    instance = choice.instance,
                    primitive = a.primitive.name(),
                    point = ?a.point.as_slice(),
                    normal = ?a.normal.as_slice(),
                    direction = ?a.direction.as_slice(),
                    path = ?a.path,
                    hook = a.hook,
                    pass = ?pass,
                    "candidate"
                );
                return Ok(choice);
            }
            Err(e) => {
                unplannable += 1;
                info!(
                    instance = choice.instance,
                    point = choice.point_index,
                    "passing over an unplannable candidate: {e}"
                );
            }
        }
    }
    Err(format!(
        "no candidate left: {} ranked, {tried_before} tried before, {unplannable} refused or \
         unplannable",
        ranked.len()
    ))
}

/// Marks a refused push tried again as a pull in `tried` (payload indices stay far below).
pub const PULL_FALLBACK_KEY: u32 = 1 << 31;
/// Marks a candidate offered unhooked in `tried`.
pub const UNHOOKED_KEY: u32 = 1 << 30;

/// The passes of [`next_candidate`] over one message's ranking.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Pass {
    /// Each candidate as the network proposed it, bounded by [`informed`].
    Proposed,
    /// Each push [`informed`] refused, as a pull at its point.
    PullFallback,
    /// Each candidate of a part whose hook was acted on before without progress (its point
    /// in `avoid`), bounded as without hooking (a refused push as a pull): a part whose
    /// handle perception missed still gets its grasps and pulls, once the other parts have
    /// had their turn.
    Unhooked,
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

    fn scored(x: f32, instance: i16, score: f32) -> PointAffordance {
        PointAffordance {
            instance,
            score,
            ..point(x, Primitive::Pull)
        }
    }

    #[test]
    fn point_score_order_ranks_points_over_the_whole_cloud_not_by_part() {
        // Part 0 scores high but its points low; part 1's best point is the cloud's best.
        let points = [
            scored(0.10, 0, 0.2),
            scored(0.20, 1, 0.9),
            scored(0.30, 0, 0.5),
            scored(0.40, 1, 0.4),
            scored(0.50, 2, 0.99),
            scored(0.205, 1, 0.8),
        ];
        let h = header(&[
            part(0, PartClass::HingeDoor, 0.9, 0),
            part(1, PartClass::SliderDrawer, 0.1, 1),
            part(2, PartClass::Other, 0.5, 4),
        ]);
        let ranked = rank_by_point_score(&h, &points, 2).unwrap();
        let order: Vec<u32> = ranked.iter().map(|c| c.point_index).collect();
        // #4 is the body's (never acted on); #5 lies within 2 cm of #1 on the same part; at
        // most two per part.
        assert_eq!(order, vec![1, 2, 3, 0]);
        assert_eq!(ranked[0].score, 0.9, "a choice carries its point's score");
        assert_eq!(ranked[0].class, PartClass::SliderDrawer);
        assert!(
            rank_by_point_score(&header(&[part(0, PartClass::Other, 1.0, 0)]), &points, 4).is_err()
        );
    }

    #[test]
    fn random_order_is_a_function_of_the_seed_and_draws_directions_of_the_scheme() {
        let points: Vec<_> = (0..40)
            .map(|i| scored(0.03 * i as f32, (i % 2) as i16, 0.5))
            .collect();
        let h = header(&[
            part(0, PartClass::HingeDoor, 0.9, 0),
            part(1, PartClass::SliderDrawer, 0.1, 1),
        ]);
        let a = rank_random(&h, &points, 4, 7).unwrap();
        assert_eq!(a, rank_random(&h, &points, 4, 7).unwrap());
        assert_eq!(a.len(), 8, "four per part");
        let b = rank_random(&h, &points, 4, 8).unwrap();
        assert_ne!(
            a.iter().map(|c| c.point_index).collect::<Vec<_>>(),
            b.iter().map(|c| c.point_index).collect::<Vec<_>>()
        );
        let all: Vec<_> = (0..20)
            .flat_map(|seed| rank_random(&h, &points, 4, seed).unwrap())
            .collect();
        let pulls = all
            .iter()
            .filter(|c| c.action.primitive == Primitive::Pull)
            .count();
        assert!(
            pulls > 30 && pulls < 130,
            "both primitives drawn: {pulls} of {}",
            all.len()
        );
        for c in &all {
            let n = c.action.normal;
            let d = c.action.direction;
            assert!((d.norm() - 1.0).abs() < 1e-9);
            let toward = d.dot(&n);
            match c.action.primitive {
                Primitive::Pull => assert!(toward > 0.0, "a pull leaves the surface"),
                Primitive::Push => assert!(toward < 0.0, "a push goes into it"),
            }
            assert_eq!(c.score, 0.0);
        }
        let distinct: std::collections::BTreeSet<_> = all
            .iter()
            .map(|c| (c.action.direction.x * 1e6) as i64)
            .collect();
        // 160 draws over 68 directions reach ~60 of them (odd indices as well as even).
        assert!(distinct.len() > 40, "directions vary: {}", distinct.len());
        for c in &all {
            let own = points[c.point_index as usize].instance;
            assert_eq!(
                c.instance as i16, own,
                "a choice acts on its point's own part"
            );
        }
    }

    #[test]
    fn mix_is_splitmix64s_output_function() {
        // The reference SplitMix64 stream from seed 0: mix(state) for states γ·1, γ·2.
        assert_eq!(mix(0), 0xe220_a839_7b1d_cdaf);
        assert_eq!(mix(0x9e37_79b9_7f4a_7c15), 0x6e78_9e6a_a1b9_65f4);
    }

    #[test]
    fn scheme_directions_sit_on_equal_area_bands_at_golden_angle_steps() {
        let golden = std::f64::consts::PI * (3.0 - 5.0f64.sqrt());
        for n in [Vec3::z(), Vec3::new(0.3, -0.5, 0.8).normalize(), Vec3::x()] {
            let (t, b) = geometry::tangent_frame(&n);
            for i in 0..68 {
                let d = scheme_direction(&n, i, 68, Primitive::Pull);
                let c = 1.0 - (i as f64 + 0.5) / 68.0;
                assert!((d.dot(&n) - c).abs() < 1e-9, "band of {i}");
                let phi = d.dot(&b).atan2(d.dot(&t));
                let want = (i as f64 * golden).rem_euclid(std::f64::consts::TAU);
                let diff = (phi.rem_euclid(std::f64::consts::TAU) - want).abs();
                assert!(
                    diff < 1e-6 || (diff - std::f64::consts::TAU).abs() < 1e-6,
                    "{i}"
                );
                assert!((scheme_direction(&n, i, 68, Primitive::Push) + d).norm() < 1e-12);
            }
        }
    }

    #[test]
    fn scheme_direction_matches_the_collections_first_and_last_direction() {
        let n = Vec3::new(0.0, -1.0, 0.0);
        // Index 0 is nearest the normal: cos = 1 − 0.5/68.
        let first = scheme_direction(&n, 0, 68, Primitive::Pull);
        assert!((first.dot(&n) - (1.0 - 0.5 / 68.0)).abs() < 1e-9);
        let last = scheme_direction(&n, 67, 68, Primitive::Push);
        assert!(
            (last.dot(&n) + 0.5 / 68.0).abs() < 1e-9,
            "the last grazes the surface"
        );
    }

    #[test]
    fn picks_the_best_part_and_its_best_point() {
        let on = |instance, p: PointAffordance| PointAffordance { instance, ..p };
        let points = [
            point(0.1, Primitive::Pull),
            on(2, point(0.2, Primitive::Push)),
            on(1, point(0.3, Primitive::Pull)),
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

    fn informed_settings() -> PolicySettings {
        PolicySettings {
            informed_actions: true,
            ..PolicySettings::default()
        }
    }

    /// A point of a front facing +x, proposed as a push into it.
    fn facing_front(position: [f32; 3], instance: i16) -> PointAffordance {
        PointAffordance {
            position,
            normal: [1.0, 0.0, 0.0],
            direction: [-1.0, 0.0, 0.0],
            instance,
            primitive: Primitive::Push as u8,
            ..Default::default()
        }
    }

    /// A closed side-hinged door at x = 0.5 (y in [0, 0.4], z in [0.2, 1.0], front +x) with a
    /// vertical bar handle near its free edge y = 0.37, and the message that perceives them.
    fn door_with_handle() -> (AffordanceHeader, Vec<PointAffordance>) {
        let mut points = Vec::new();
        for a in 0..=20 {
            for b in 0..=20 {
                points.push(facing_front(
                    [0.5, 0.4 * a as f32 / 20.0, 0.2 + 0.8 * b as f32 / 20.0],
                    0,
                ));
            }
        }
        for b in 0..=20 {
            for a in 0..3 {
                points.push(facing_front(
                    [0.53, 0.365 + 0.005 * a as f32, 0.5 + 0.2 * b as f32 / 20.0],
                    1,
                ));
            }
        }
        let h = header(&[
            part(0, PartClass::HingeDoor, 0.3, 0),
            part(1, PartClass::LineFixedHandle, 0.7, points.len() as u32 - 30),
        ]);
        (h, points)
    }

    #[test]
    fn a_handle_is_pulled_on_an_arc_about_the_far_edge_fingers_across_the_bar() {
        let (h, points) = door_with_handle();
        let s = PolicySettings::default();
        let ranked = rank(&h, &points, 0.05).unwrap();
        let handle = ranked[0];
        assert_eq!(handle.class, PartClass::LineFixedHandle);
        assert_eq!(handle.action.primitive, Primitive::Push, "as proposed");
        let c = informed(handle, &h, &points, &s).unwrap();
        assert_eq!(c.action.primitive, Primitive::Pull);
        assert!(
            c.action.direction.x > 0.99,
            "outward: {:?}",
            c.action.direction
        );
        let Some(PullPath::Arc { hinge, angle }) = c.action.path else {
            panic!("an arc: {:?}", c.action.path);
        };
        assert_eq!(angle, s.door_pull_arc_rad);
        assert!(
            hinge.point.y.abs() < 0.03,
            "hinge on the far edge: {hinge:?}"
        );
        // The fingers close across the vertical bar: along world y.
        let y = c.action.orientation() * Vec3::y();
        assert!(y.y.abs() > 0.99, "{y:?}");
        // The grip is on the bar's centre line (y = 0.37, between its points at 0.365 and
        // 0.375) at the proposed point's height, on the bar's front, approached along the
        // door's normal.
        let expected = Vec3::new(0.53, 0.37, handle.action.point.z);
        assert!(
            (c.action.point - expected).norm() < 1e-6,
            "grip {:?}, expected {expected:?}",
            c.action.point
        );
        assert!((c.action.normal - Vec3::x()).norm() < 1e-9);
        // The candidate's identity stays.
        assert_eq!(
            (c.instance, c.point_index),
            (handle.instance, handle.point_index)
        );
    }

    #[test]
    fn a_push_on_the_front_of_a_door_is_refused_and_left_alone_when_not_informed() {
        let (h, points) = door_with_handle();
        let s = PolicySettings::default();
        let ranked = rank(&h, &points, 0.05).unwrap();
        let door = *ranked
            .iter()
            .find(|c| c.class == PartClass::HingeDoor)
            .unwrap();
        assert!(matches!(
            informed(door, &h, &points, &s),
            Err(Refusal::PushCloses { normal_along }) if normal_along > 0.99
        ));
    }

    #[test]
    fn drawers_are_pulled_straight_out_and_pushed_only_from_behind() {
        let mut points: Vec<PointAffordance> = (0..=20)
            .flat_map(|a| {
                (0..=10).map(move |b| PointAffordance {
                    position: [0.4, 0.5 * a as f32 / 20.0, 0.3 + 0.2 * b as f32 / 10.0],
                    normal: [1.0, 0.0, 0.0],
                    direction: [0.0, 1.0, 0.0],
                    instance: 0,
                    primitive: Primitive::Pull as u8,
                    ..Default::default()
                })
            })
            .collect();
        let h = header(&[part(0, PartClass::SliderDrawer, 0.5, 0)]);
        let s = PolicySettings::default();
        let c = informed(rank(&h, &points, 0.05).unwrap()[0], &h, &points, &s).unwrap();
        assert!((c.action.direction - Vec3::x()).norm() < 1e-9);
        assert_eq!(
            c.action.path,
            Some(PullPath::Straight {
                distance: s.drawer_pull_distance_m
            })
        );
        // A push at a point whose surface faces into the drawer (the back of its front) opens
        // it; a sideways proposal is turned outward, one already outward is kept.
        points[0].primitive = Primitive::Push as u8;
        points[0].normal = [-1.0, 0.0, 0.0];
        let push = rank(&h, &points, 0.05).unwrap()[0];
        assert_eq!(push.action.primitive, Primitive::Push);
        let c = informed(push, &h, &points, &s).unwrap();
        assert!((c.action.direction - Vec3::x()).norm() < 1e-9);
        assert_eq!(c.action.path, None);
        points[0].direction = [0.8, 0.6, 0.0];
        let push = rank(&h, &points, 0.05).unwrap()[0];
        let c = informed(push, &h, &points, &s).unwrap();
        assert!((c.action.direction - Vec3::new(0.8, 0.6, 0.0)).norm() < 1e-6);
        // The same push with the surface facing out (the drawer's front) is refused.
        points[0].normal = [1.0, 0.0, 0.0];
        let push = rank(&h, &points, 0.05).unwrap()[0];
        assert!(informed(push, &h, &points, &s).is_err());
    }

    #[test]
    fn a_part_without_a_joint_nearby_is_left_as_proposed() {
        let points = [point(0.1, Primitive::Push), point(0.2, Primitive::Push)];
        let h = header(&[part(0, PartClass::SliderButton, 0.5, 0)]);
        let c = rank(&h, &points, 0.05).unwrap()[0];
        assert_eq!(informed(c, &h, &points, &PolicySettings::default()), Ok(c));
    }

    #[test]
    fn next_candidate_goes_handle_first_then_refused_pushes_as_pulls_then_gives_up() {
        let (h, points) = door_with_handle();
        let s = informed_settings();
        let mut tried = Vec::new();
        let mut seen = Vec::new();
        while let Ok(c) = next_candidate(&s, &h, &points, &mut tried, &[]) {
            assert_eq!(
                c.action.primitive,
                Primitive::Pull,
                "every push here closes"
            );
            seen.push((c.class, c.point_index));
            assert!(seen.len() < 100, "ends");
        }
        let handles = seen
            .iter()
            .take_while(|(class, _)| *class == PartClass::LineFixedHandle)
            .count();
        assert!(handles >= 2, "the handle's points first: {seen:?}");
        let doors = &seen[handles..];
        assert!(
            !doors.is_empty() && doors.iter().all(|(c, _)| *c == PartClass::HingeDoor),
            "then the door's refused pushes as pulls: {seen:?}"
        );
        // Each is offered once: asking again gives nothing new.
        let err = next_candidate(&s, &h, &points, &mut tried, &[]).unwrap_err();
        assert!(err.contains("no candidate left"), "{err}");

        // As proposed: pushes, the part threshold applies, at most four points a part.
        let raw = PolicySettings {
            informed_actions: false,
            min_part_score: 0.5,
            ..PolicySettings::default()
        };
        let mut tried = Vec::new();
        let mut n = 0;
        while let Ok(c) = next_candidate(&raw, &h, &points, &mut tried, &[]) {
            assert_eq!(c.action.primitive, Primitive::Push);
            assert_eq!(c.class, PartClass::LineFixedHandle);
            n += 1;
        }
        assert_eq!(n, MAX_POINTS_PER_PART);
    }

    /// A closed door as in [`door_with_handle`], with a round knob (a ring of points of
    /// radius 3 cm, no bar direction) in place of the bar: every candidate on it is grasped at
    /// the ring's middle, 3 cm from each of its points.
    fn door_with_knob() -> (AffordanceHeader, Vec<PointAffordance>) {
        let (_, mut points) = door_with_handle();
        points.retain(|p| p.instance == 0);
        let door_points = points.len() as u32;
        for k in 0..24 {
            let a = std::f32::consts::TAU * k as f32 / 24.0;
            points.push(facing_front(
                [0.53, 0.33 + 0.03 * a.cos(), 0.6 + 0.03 * a.sin()],
                1,
            ));
        }
        let h = header(&[
            part(0, PartClass::HingeDoor, 0.3, 0),
            part(1, PartClass::RoundFixedHandle, 0.7, door_points),
        ]);
        (h, points)
    }

    #[test]
    fn a_grasp_acted_on_without_progress_is_avoided_whichever_point_led_to_it() {
        let (h, points) = door_with_knob();
        let s = informed_settings();
        let first = next_candidate(&s, &h, &points, &mut Vec::new(), &[]).unwrap();
        assert_eq!(first.class, PartClass::RoundFixedHandle);
        let grip = Vec3::new(0.53, 0.33, 0.6);
        assert!(
            (first.action.point - grip).norm() < 1e-3,
            "{:?}",
            first.action.point
        );
        let raw = points[first.point_index as usize].position.map(f64::from);
        assert!(
            (Vec3::from(raw) - grip).norm() > 0.025,
            "the knob's points are off its middle"
        );
        let next = next_candidate(&s, &h, &points, &mut Vec::new(), &[first.action.point]).unwrap();
        assert_eq!(
            next.class,
            PartClass::HingeDoor,
            "the knob's one grasp is spent"
        );
        assert!((next.action.point - grip).norm() >= MIN_CANDIDATE_SPACING_M);
    }

    #[test]
    fn points_acted_on_without_progress_are_avoided_when_informed() {
        let (h, points) = door_with_handle();
        let s = informed_settings();
        let first = next_candidate(&s, &h, &points, &mut Vec::new(), &[]).unwrap();
        let avoid = [first.action.point + Vec3::new(0.0, 0.0, 0.01)];
        let next = next_candidate(&s, &h, &points, &mut Vec::new(), &avoid).unwrap();
        assert_ne!(next.point_index, first.point_index);
        assert!((next.action.point - first.action.point).norm() >= MIN_CANDIDATE_SPACING_M);
        let raw = PolicySettings {
            informed_actions: false,
            ..PolicySettings::default()
        };
        let a = next_candidate(&raw, &h, &points, &mut Vec::new(), &[]).unwrap();
        let b = next_candidate(&raw, &h, &points, &mut Vec::new(), &[a.action.point]).unwrap();
        assert_eq!(a, b, "the paper's policy as written has no such memory");
    }

    /// An ajar handle-less door (hinge at y = −0.2) in a cabinet front, its best point in
    /// the middle of the panel, proposed as a push.
    fn ajar_handleless_door() -> (AffordanceHeader, Vec<PointAffordance>) {
        let mut points = crate::hook::scenes::ajar_cabinet(-0.2, 0.15, true);
        for p in points.iter_mut().filter(|p| p.instance == 0) {
            p.direction = [-1.0, 0.0, 0.0];
            p.primitive = Primitive::Push as u8;
            p.score = 0.5;
        }
        let best = points
            .iter()
            .position(|p| p.instance == 0 && (p.position[2] - 0.6).abs() < 0.011)
            .unwrap() as u32
            + 10;
        (header(&[part(0, PartClass::HingeDoor, 0.5, best)]), points)
    }

    fn hooking() -> PolicySettings {
        PolicySettings {
            hook_handleless_parts: true,
            ..informed_settings()
        }
    }

    #[test]
    fn an_ajar_door_without_a_handle_is_hooked_once_per_observation() {
        let (h, points) = ajar_handleless_door();
        let s = hooking();
        let mut tried = Vec::new();
        let c = next_candidate(&s, &h, &points, &mut tried, &[]).unwrap();
        let a = c.action;
        assert!(a.hook, "{a:?}");
        assert_eq!(a.primitive, Primitive::Push);
        assert!((a.normal - Vec3::z()).norm() < 1e-12, "from above");
        let Some(PullPath::Arc { hinge, angle }) = a.path else {
            panic!("an arc: {:?}", a.path);
        };
        assert_eq!(angle, s.door_pull_arc_rad);
        assert!((hinge.point.y + 0.2).abs() < 0.03, "{hinge:?}");
        // It draws the free edge outward, and the TCP comes down to the hook from above.
        assert!(a.direction.x > 0.9, "{:?}", a.direction);
        let g = geometry::first_goal(&a, &s).unwrap();
        let wp: Vec<Vec3> = g
            .waypoints
            .iter()
            .map(|w| Vec3::from(w.pose.position))
            .collect();
        let tcp = a.point + Vec3::z() * (s.finger_tip_offset_m + s.push_contact_gap_m);
        assert!((wp[2] - tcp).norm() < 1e-9);
        assert!(wp[0].z > tcp.z + 0.05 && (wp[0].xy() - tcp.xy()).norm() < 1e-9);
        assert!(
            g.waypoints
                .iter()
                .take(g.waypoints.len() - 1)
                .all(|w| w.finger_targets == [s.finger_closed_m; 2])
        );
        // The arc after the contact swings about the hinge.
        let r = (tcp - hinge.point).xy().norm();
        assert!(
            wp[3..wp.len() - 2]
                .iter()
                .all(|p| ((p - hinge.point).xy().norm() - r).abs() < 1e-9)
        );
        assert!(wp[wp.len() - 3].x > tcp.x + 0.15, "swung out: {wp:?}");
        // One try for the part: its other candidates all led here.
        let err = next_candidate(&s, &h, &points, &mut tried, &[]).unwrap_err();
        assert!(err.contains("no candidate left"), "{err}");
        // Hooked before without progress: not again; the part's candidates come back
        // unhooked, the refused pushes as pulls on its face, until they too are spent.
        let mut tried = Vec::new();
        let mut avoid = vec![a.point];
        let unhooked = next_candidate(&s, &h, &points, &mut tried, &avoid).unwrap();
        assert!(!unhooked.action.hook, "{unhooked:?}");
        assert_eq!(unhooked.action.primitive, Primitive::Pull);
        assert_eq!(unhooked.instance, c.instance);
        assert!((unhooked.action.point - a.point).norm() > MIN_CANDIDATE_SPACING_M);
        avoid.push(unhooked.action.point);
        let mut more = 1;
        while let Ok(next) = next_candidate(&s, &h, &points, &mut tried, &avoid) {
            assert!(!next.action.hook, "{next:?}");
            avoid.push(next.action.point);
            more += 1;
        }
        assert!(more > 1, "the part's other candidates, one after another");
        let err = next_candidate(&s, &h, &points, &mut Vec::new(), &avoid).unwrap_err();
        assert!(err.contains("no candidate left"), "{err}");
        // Not asked to hook: the door's refused pushes come back as pulls on its face, each
        // once.
        let mut tried = Vec::new();
        let mut pulled = Vec::new();
        while let Ok(c) = next_candidate(&informed_settings(), &h, &points, &mut tried, &[]) {
            assert!(!c.action.hook);
            assert_eq!(c.action.primitive, Primitive::Pull);
            assert!(!pulled.contains(&c.point_index), "{c:?} again");
            pulled.push(c.point_index);
        }
        assert!(pulled.len() > 1, "{pulled:?}");
        // The policy as written never hooks, asked to or not, and offers each candidate once.
        let raw = PolicySettings {
            hook_handleless_parts: true,
            ..PolicySettings::default()
        };
        let mut tried = Vec::new();
        let mut offered = Vec::new();
        while let Ok(c) = next_candidate(&raw, &h, &points, &mut tried, &[a.point]) {
            assert!(!c.action.hook);
            assert!(!offered.contains(&c.point_index), "{c:?} again");
            offered.push(c.point_index);
        }
        assert!(!offered.is_empty());
    }

    #[test]
    fn a_part_whose_hook_failed_comes_back_unhooked_after_the_other_parts() {
        let (mut h, mut points) = ajar_handleless_door();
        // A drawer (no handle either) in the same front below the door, scored lower.
        let mut drawer_best = None;
        for (k, p) in points.iter_mut().enumerate() {
            if p.instance == -1 && p.position[1].abs() < 0.2 && p.position[2] < 0.29 {
                p.instance = 1;
                p.direction = [-1.0, 0.0, 0.0];
                p.primitive = Primitive::Push as u8;
                p.score = 0.4;
                drawer_best.get_or_insert(k as u32);
            }
        }
        let door = h.parts[0];
        h = header(&[
            door,
            part(
                1,
                PartClass::SliderDrawer,
                0.4,
                drawer_best.expect("drawer points"),
            ),
        ]);
        let s = hooking();
        let hook = next_candidate(&s, &h, &points, &mut Vec::new(), &[]).unwrap();
        assert!(hook.action.hook && hook.instance == 0, "{hook:?}");
        // The hook moved nothing: the drawer has its turn (its own hook) first, then the
        // door's candidates come back unhooked, more than one.
        let mut avoid = vec![hook.action.point];
        let (mut tried, mut order) = (Vec::new(), Vec::new());
        while let Ok(c) = next_candidate(&s, &h, &points, &mut tried, &avoid) {
            avoid.push(c.action.point);
            order.push((c.instance, c.action.hook));
        }
        assert_eq!(order.first(), Some(&(1, true)), "{order:?}");
        let door_again = order
            .iter()
            .position(|&(i, _)| i == 0)
            .expect("the door comes back");
        assert!(
            order[door_again..].iter().all(|&(_, hook)| !hook),
            "{order:?}"
        );
        assert!(order.len() > door_again + 1, "{order:?}");
    }

    #[test]
    fn a_door_with_a_handle_is_not_hooked() {
        let (h, points) = door_with_handle();
        assert!(has_handle(&h, &points, 0));
        assert!(!has_handle(&h, &points, 1), "a handle has none of its own");
        let s = hooking();
        let mut tried = Vec::new();
        let mut seen = Vec::new();
        while let Ok(c) = next_candidate(&s, &h, &points, &mut tried, &[]) {
            assert!(!c.action.hook, "{c:?}");
            seen.push(c.class);
        }
        assert!(seen.contains(&PartClass::HingeDoor) && seen.contains(&PartClass::LineFixedHandle));
    }
}
