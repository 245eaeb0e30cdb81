//! Poses between the wire (`f64`, `[x, y, z, w]`) and rapier's glam-based types (`f32`).

use parta_world::{Pose, Rotation, Vector};

/// A world pose as it travels on the wire.
pub fn pose_to_wire(pose: &Pose) -> parta_schemas::Pose {
    let t = pose.translation;
    let q = pose.rotation;
    parta_schemas::Pose {
        position: [t.x as f64, t.y as f64, t.z as f64],
        orientation: [q.x as f64, q.y as f64, q.z as f64, q.w as f64],
    }
}

/// A wire pose as rapier's pose; the quaternion is renormalised (the wire allows 1e-3 slack).
pub fn pose_from_wire(pose: &parta_schemas::Pose) -> Pose {
    let [x, y, z] = pose.position.map(|v| v as f32);
    let [qx, qy, qz, qw] = pose.orientation.map(|v| v as f32);
    Pose::from_parts(
        Vector::new(x, y, z),
        Rotation::from_xyzw(qx, qy, qz, qw).normalize(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_keeps_pose() {
        let pose = Pose::from_parts(
            Vector::new(0.5, -1.25, 2.0),
            Rotation::from_axis_angle(Vector::new(0.0, 0.6, 0.8), 0.7),
        );
        let back = pose_from_wire(&pose_to_wire(&pose));
        assert!((back.translation - pose.translation).length() < 1e-6);
        assert!(back.rotation.angle_between(pose.rotation) < 1e-6);
    }
}
