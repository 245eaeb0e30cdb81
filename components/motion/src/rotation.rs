//! Rotation-vector helpers for the orientation coordinates (world frame).
//!
//! The orientation is `R = exp(r) · R_anchor`, `r` a rotation vector (rad) in the world frame.
//! Its world angular velocity is `ω = J(r) ṙ` with `J` the left Jacobian of SO(3).

use nalgebra::{Matrix3, UnitQuaternion, Vector3};
use std::f64::consts::PI;

/// Quaternion from (x, y, z, w) components (normalized by the caller).
pub(crate) fn quat_from_xyzw(q: &[f64; 4]) -> UnitQuaternion<f64> {
    UnitQuaternion::new_normalize(nalgebra::Quaternion::new(q[3], q[0], q[1], q[2]))
}

/// (x, y, z, w) components of a unit quaternion.
pub(crate) fn quat_to_xyzw(q: &UnitQuaternion<f64>) -> [f64; 4] {
    let c = q.coords;
    [c.x, c.y, c.z, c.w]
}

/// `exp(r)` as a unit quaternion.
pub(crate) fn exp(r: &Vector3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::from_scaled_axis(*r)
}

/// Rotation vector of `target · anchor⁻¹` (angle in [0, π]) moved to the alias
/// `r + 2πk·r̂`, k ∈ {−1, 0, 1}, closest to `current`, so that a preempted motion continues along
/// the short way instead of unwinding through the anchor.
pub(crate) fn target_rotvec(
    target: &UnitQuaternion<f64>,
    anchor: &UnitQuaternion<f64>,
    current: &Vector3<f64>,
) -> Vector3<f64> {
    let r = (target * anchor.inverse()).scaled_axis();
    let angle = r.norm();
    if angle < 1e-9 {
        return r;
    }
    let axis = r / angle;
    let mut best = r;
    for k in [-1.0, 1.0] {
        let alias = axis * (angle + k * 2.0 * PI);
        if (alias - current).norm() < (best - current).norm() {
            best = alias;
        }
    }
    best
}

fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// Left Jacobian of SO(3): `ω_world = J(r) ṙ` for `R = exp(r) R_anchor`.
pub(crate) fn left_jacobian(r: &Vector3<f64>) -> Matrix3<f64> {
    let t2 = r.norm_squared();
    let t = t2.sqrt();
    // b = (1 − cos t)/t², c = (t − sin t)/t³, by series near 0.
    let (b, c) = if t < 1e-4 {
        (0.5 - t2 / 24.0, 1.0 / 6.0 - t2 / 120.0)
    } else {
        ((1.0 - t.cos()) / t2, (t - t.sin()) / (t2 * t))
    };
    let k = skew(r);
    Matrix3::identity() + k * b + k * k * c
}

/// World angular velocity and acceleration (rad/s, rad/s²) of the rotation-vector state
/// (`r`, `ṙ`, `r̈`): `ω = J ṙ`, `α = J r̈ + (dJ/dt) ṙ`, the last term by a central difference of
/// `J` along `ṙ` (relative error ~1e-8; exact on fixed-axis motions, where it is zero).
pub(crate) fn angular_rates(
    r: &Vector3<f64>,
    rd: &Vector3<f64>,
    rdd: &Vector3<f64>,
) -> (Vector3<f64>, Vector3<f64>) {
    const H: f64 = 1e-4;
    let j = left_jacobian(r);
    let djdt = (left_jacobian(&(r + rd * H)) - left_jacobian(&(r - rd * H))) / (2.0 * H);
    (j * rd, j * rdd + djdt * rd)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jacobian_matches_finite_difference() {
        let r = Vector3::new(0.7, -1.1, 0.4);
        let rd = Vector3::new(0.3, 0.2, -0.5);
        let h = 1e-6;
        let q0 = exp(&(r - rd * h));
        let q1 = exp(&(r + rd * h));
        let w_fd = (q1 * q0.inverse()).scaled_axis() / (2.0 * h);
        let (w, _) = angular_rates(&r, &rd, &Vector3::zeros());
        assert!((w - w_fd).norm() < 1e-6, "{w} vs {w_fd}");
        // |J| ≤ 1: the angular speed never exceeds the rotation-vector rate.
        assert!(w.norm() <= rd.norm() + 1e-12);
    }

    #[test]
    fn alias_takes_the_short_way() {
        let anchor = UnitQuaternion::identity();
        let current = Vector3::new(3.0, 0.0, 0.0);
        let target = exp(&Vector3::new(PI + 0.2, 0.0, 0.0));
        let r = target_rotvec(&target, &anchor, &current);
        assert!((r - Vector3::new(PI + 0.2, 0.0, 0.0)).norm() < 1e-9, "{r}");
    }
}
