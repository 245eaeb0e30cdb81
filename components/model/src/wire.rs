//! `perception/parts` ↔ [`Segmentation`]: the one place that knows how a segmentation travels,
//! so the segmenter (encode) and the affordance process (decode) cannot disagree.

use crate::infer::{PartEstimate, Segmentation};
use crate::pose::Similarity;
use nalgebra::{Matrix3, Quaternion, UnitQuaternion};
use parta_schemas::{MAX_PARTS, PartClass, PartInstance, PartsHeader, PointPart, Pose};

/// Why a parts message cannot be turned back into a [`Segmentation`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DecodeError {
    /// The parts payload and the cloud differ in length.
    #[error("parts message has {parts} points but its cloud has {cloud}")]
    LengthMismatch {
        /// Points in the parts payload.
        parts: usize,
        /// Points in the cloud.
        cloud: usize,
    },
    /// A class value is not a [`PartClass`] (the runtime's validation should have caught it).
    #[error("unknown part class {0}")]
    UnknownClass(u8),
}

/// The wire pose of a similarity's rigid part (its scale travels separately).
pub fn similarity_to_pose(s: &Similarity) -> Pose {
    let r = &s.rotation;
    let m = Matrix3::new(
        r[0][0], r[0][1], r[0][2], r[1][0], r[1][1], r[1][2], r[2][0], r[2][1], r[2][2],
    );
    // `from_matrix` projects onto SO(3) instead of trusting orthogonality: a fitted rotation
    // carries rounding, and the wire demands a unit quaternion.
    let q = UnitQuaternion::from_matrix(&m);
    Pose {
        position: s.translation,
        orientation: [q.i, q.j, q.k, q.w],
    }
}

/// The similarity a wire pose and scale describe.
pub fn pose_to_similarity(pose: &Pose, scale: f32) -> Similarity {
    let [x, y, z, w] = pose.orientation;
    let m = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)).to_rotation_matrix();
    let m = m.matrix();
    let mut rotation = [[0.0; 3]; 3];
    for (r, row) in rotation.iter_mut().enumerate() {
        for (c, v) in row.iter_mut().enumerate() {
            *v = m[(r, c)];
        }
    }
    Similarity {
        scale: scale as f64,
        rotation,
        translation: pose.position,
    }
}

/// Fills `header`'s part fields (`part_count`, `oracle`, `parts`) from `seg`: at most
/// [`MAX_PARTS`] parts, each `point_count` counted from the per-point instances so the header
/// always agrees with the payload. Stamps and sequences are the caller's.
pub fn encode_header(seg: &Segmentation, header: &mut PartsHeader) {
    let count = seg.parts.len().min(MAX_PARTS);
    let mut point_counts = [0u32; MAX_PARTS];
    for &i in &seg.point_instance {
        if i >= 0 && (i as usize) < count {
            point_counts[i as usize] += 1;
        }
    }
    header.part_count = count as u32;
    header.oracle = seg.oracle as u32;
    header.parts = [PartInstance::default(); MAX_PARTS];
    for (i, part) in seg.parts.iter().take(count).enumerate() {
        header.parts[i] = PartInstance {
            instance: i as u16,
            class: part.class.index(),
            reserved: 0,
            point_count: point_counts[i],
            confidence: part.confidence,
            scale: part.world_from_part.scale as f32,
            world_from_part: similarity_to_pose(&part.world_from_part),
        };
    }
}

/// The `perception/parts` header of `seg`, computed from cloud `cloud_sequence` captured at
/// `driver_time_ns`; `oracle` says how the parts were made, whatever the model reports.
pub fn parts_header(
    seg: &Segmentation,
    cloud_sequence: u64,
    driver_time_ns: u64,
    oracle: bool,
) -> PartsHeader {
    let mut header = PartsHeader {
        cloud_sequence,
        driver_time_ns,
        // The current schema version up front, so the check before sending can pass.
        message: parta_schemas::MessageHeader::new(0, 0, 0),
        ..PartsHeader::default()
    };
    encode_header(seg, &mut header);
    header.oracle = oracle as u32;
    header
}

/// The payload item of cloud point `i`. Points of parts past [`MAX_PARTS`] get no instance.
pub fn point_part(seg: &Segmentation, i: usize) -> PointPart {
    let instance = seg.point_instance.get(i).copied().unwrap_or(-1);
    let instance = if instance >= 0 && (instance as usize) < seg.parts.len().min(MAX_PARTS) {
        instance
    } else {
        -1
    };
    PointPart {
        instance,
        class: seg
            .point_class
            .get(i)
            .copied()
            .unwrap_or(PartClass::Other)
            .index(),
        reserved: 0,
        npcs: seg.npcs.get(i).copied().unwrap_or([0.0; 3]),
    }
}

/// Rebuilds the segmentation a parts message describes, for a cloud of `cloud_len` points.
/// Confidence and point lists are restored; `inlier_ratio` does not travel and is 0.
pub fn decode(
    header: &PartsHeader,
    items: &[PointPart],
    cloud_len: usize,
) -> Result<Segmentation, DecodeError> {
    if items.len() != cloud_len {
        return Err(DecodeError::LengthMismatch {
            parts: items.len(),
            cloud: cloud_len,
        });
    }
    let count = (header.part_count as usize).min(MAX_PARTS);
    let mut parts = Vec::with_capacity(count);
    for p in &header.parts[..count] {
        parts.push(PartEstimate {
            class: PartClass::try_from(p.class).map_err(DecodeError::UnknownClass)?,
            confidence: p.confidence,
            points: Vec::with_capacity(p.point_count as usize),
            world_from_part: pose_to_similarity(&p.world_from_part, p.scale),
            inlier_ratio: 0.0,
        });
    }
    let mut seg = Segmentation {
        point_class: Vec::with_capacity(items.len()),
        point_instance: Vec::with_capacity(items.len()),
        npcs: Vec::with_capacity(items.len()),
        parts,
        oracle: header.oracle != 0,
    };
    for (row, item) in items.iter().enumerate() {
        let class = PartClass::try_from(item.class).map_err(DecodeError::UnknownClass)?;
        let instance = if item.instance >= 0 && (item.instance as usize) < count {
            seg.parts[item.instance as usize].points.push(row as u32);
            item.instance
        } else {
            -1
        };
        seg.point_class.push(class);
        seg.point_instance.push(instance);
        seg.npcs.push(item.npcs);
    }
    Ok(seg)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rotation_z(angle: f64) -> [[f64; 3]; 3] {
        let (s, c) = angle.sin_cos();
        [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    }

    fn part(class: PartClass, points: Vec<u32>, angle: f64) -> PartEstimate {
        PartEstimate {
            class,
            confidence: 0.75,
            points,
            world_from_part: Similarity {
                scale: 0.4,
                rotation: rotation_z(angle),
                translation: [0.1, -0.2, 0.9],
            },
            inlier_ratio: 0.5,
        }
    }

    #[test]
    fn pose_round_trip_keeps_rotation_and_gives_a_unit_quaternion() {
        let s = Similarity {
            scale: 0.3,
            rotation: rotation_z(2.0),
            translation: [1.0, 2.0, 3.0],
        };
        let pose = similarity_to_pose(&s);
        let norm: f64 = pose.orientation.iter().map(|q| q * q).sum::<f64>().sqrt();
        assert!((norm - 1.0).abs() < 1e-12);
        // A rotation of 2 rad about +z is the quaternion (0, 0, sin 1, cos 1).
        assert!((pose.orientation[2].abs() - 1f64.sin()).abs() < 1e-12);
        let back = pose_to_similarity(&pose, 0.3);
        assert!(s.rotation_angle_to(&back) < 1e-9);
        assert_eq!(back.translation, s.translation);
        let x = [0.1, 0.2, -0.3];
        let (a, b) = (s.apply(x), back.apply(x));
        for k in 0..3 {
            assert!((a[k] - b[k]).abs() < 1e-6, "{a:?} vs {b:?}");
        }
    }

    #[test]
    fn encode_then_decode_restores_instances_classes_and_poses() {
        let seg = Segmentation {
            point_class: vec![
                PartClass::HingeDoor,
                PartClass::Other,
                PartClass::LineFixedHandle,
                PartClass::HingeDoor,
            ],
            point_instance: vec![0, -1, 1, 0],
            npcs: vec![[0.1, 0.0, 0.0], [0.0; 3], [0.0, 0.2, 0.0], [0.0, 0.0, 0.3]],
            parts: vec![
                part(PartClass::HingeDoor, vec![0, 3], 0.5),
                part(PartClass::LineFixedHandle, vec![2], -1.0),
            ],
            oracle: true,
        };
        let mut header = PartsHeader::default();
        encode_header(&seg, &mut header);
        let items: Vec<PointPart> = (0..4).map(|i| point_part(&seg, i)).collect();
        assert_eq!(header.part_count, 2);
        assert_eq!(header.oracle, 1);
        assert_eq!(header.parts[0].point_count, 2);
        assert_eq!(header.parts[1].point_count, 1);
        assert_eq!(header.parts[1].instance, 1);
        assert_eq!(header.parts[1].class, PartClass::LineFixedHandle as u8);
        assert_eq!(header.parts[2], PartInstance::default());
        assert_eq!(items[1].instance, -1);
        assert_eq!(items[2].npcs, [0.0, 0.2, 0.0]);

        let back = decode(&header, &items, 4).expect("decodes");
        assert_eq!(back.point_instance, seg.point_instance);
        assert_eq!(back.point_class, seg.point_class);
        assert_eq!(back.npcs, seg.npcs);
        assert!(back.oracle);
        for (a, b) in seg.parts.iter().zip(&back.parts) {
            assert_eq!(a.class, b.class);
            assert_eq!(a.points, b.points);
            assert!(a.world_from_part.rotation_angle_to(&b.world_from_part) < 1e-6);
            assert!((a.world_from_part.scale - b.world_from_part.scale).abs() < 1e-6);
        }
        assert_eq!(
            decode(&header, &items, 5),
            Err(DecodeError::LengthMismatch { parts: 4, cloud: 5 })
        );
    }

    #[test]
    fn parts_past_max_parts_are_cut_and_their_points_lose_the_instance() {
        let n = MAX_PARTS + 2;
        let seg = Segmentation {
            point_class: vec![PartClass::HingeDoor; n],
            point_instance: (0..n as i16).collect(),
            npcs: vec![[0.0; 3]; n],
            parts: (0..n)
                .map(|i| part(PartClass::HingeDoor, vec![i as u32], 0.0))
                .collect(),
            oracle: false,
        };
        let mut header = PartsHeader::default();
        encode_header(&seg, &mut header);
        assert_eq!(header.part_count as usize, MAX_PARTS);
        assert_eq!(
            point_part(&seg, MAX_PARTS - 1).instance,
            MAX_PARTS as i16 - 1
        );
        assert_eq!(point_part(&seg, MAX_PARTS).instance, -1);
        assert_eq!(point_part(&seg, MAX_PARTS + 1).instance, -1);
    }
}
