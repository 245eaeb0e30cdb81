//! # parta-affordance
//!
//! The `parta-affordance` process (`perception/cloud` + `perception/parts` in,
//! `perception/affordance` out, see [`node`]) over `parta-model`'s inference API. The parts
//! message is decoded with [`parta_model::wire`], the codec its producer encodes with.

#![warn(missing_docs)]

pub mod node;

use parta_model::infer::AffordanceMap;
use parta_schemas::{AffordanceHeader, MAX_PARTS, PartScore, PartsHeader, PointAffordance};

/// The `perception/affordance` header for `parts` and the model's `map` of them: each part's
/// best primitive, its score and best point, and the part's pose as the parts message gave it.
pub fn affordance_header(parts: &PartsHeader, map: &AffordanceMap) -> AffordanceHeader {
    let mut header = AffordanceHeader {
        cloud_sequence: parts.cloud_sequence,
        part_count: parts.part_count.min(MAX_PARTS as u32),
        oracle: parts.oracle,
        driver_time_ns: parts.driver_time_ns,
        // The current schema version up front, so the check before sending can pass.
        message: parta_schemas::MessageHeader::new(0, 0, 0),
        ..AffordanceHeader::default()
    };
    for (i, (slot, ranking)) in header.parts.iter_mut().zip(&map.parts).enumerate() {
        let part = &parts.parts[i];
        let best = ranking.best_primitive() as usize;
        *slot = PartScore {
            instance: part.instance,
            class: part.class,
            primitive: best as u8,
            score: ranking.score[best],
            best_point: ranking.best_point[best],
            world_from_part: part.world_from_part,
            scale: part.scale,
            ..PartScore::default()
        };
    }
    header
}

/// Point `i` of the `perception/affordance` payload: the cloud's point with its instance and
/// the score and direction of its better primitive.
pub fn point_affordance(
    map: &AffordanceMap,
    positions: &[[f32; 3]],
    normals: &[[f32; 3]],
    instances: &[i16],
    i: usize,
) -> PointAffordance {
    let s = &map.points[i];
    let best = s.best_primitive() as usize;
    PointAffordance {
        position: positions[i],
        normal: normals[i],
        direction: s.direction[best],
        score: s.score[best],
        score_pre: s.score_pre[best],
        instance: instances[i],
        primitive: best as u8,
        reserved: 0,
    }
}
