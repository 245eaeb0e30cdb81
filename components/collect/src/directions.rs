//! The fixed interaction-direction scheme: a Fibonacci hemisphere around the surface normal.
//!
//! For a point with outward unit normal `n` (world frame) and `D` directions, direction `i`
//! (`0 ≤ i < D`) in the *pull* hemisphere is
//!
//! ```text
//! c_i = 1 − (i + ½) / D                      cosine of the angle to n (equal-area bands)
//! φ_i = i · π (3 − √5)                        the golden angle
//! d_i = √(1 − c_i²) (cos φ_i · t + sin φ_i · b) + c_i · n
//! ```
//!
//! with the tangent frame `t = normalize(a × n)`, `b = n × t`, where `a` is world `z`, or world
//! `x` when `|n · z| > 0.9`. Directions are spread evenly over the hemisphere `d · n > 0` (away
//! from the surface, where a grasped part can be pulled); index 0 is the nearest to `n`. The
//! *push* directions are their reflections `−d_i` (into the surface). The scheme is a pure
//! function of `(n, D)`: trained networks and the policy can recompute it.

use parta_world::Vector;

use crate::trial::Primitive;

/// The tangent frame `(t, b)` of a unit normal, as the module docs define it.
pub fn tangent_frame(n: Vector) -> (Vector, Vector) {
    let a = if n.z.abs() > 0.9 {
        Vector::X
    } else {
        Vector::Z
    };
    let t = a.cross(n).normalize();
    (t, n.cross(t))
}

/// Direction `i` of `count` for `primitive` at a point with unit normal `normal` (world frame);
/// a unit vector in the world frame.
pub fn direction(normal: Vector, i: usize, count: usize, primitive: Primitive) -> Vector {
    let n = normal.normalize();
    let (t, b) = tangent_frame(n);
    let c = 1.0 - (i as f32 + 0.5) / count.max(1) as f32;
    let s = (1.0 - c * c).max(0.0).sqrt();
    let golden = std::f32::consts::PI * (3.0 - 5.0f32.sqrt());
    let phi = i as f32 * golden;
    let d = (s * (phi.cos() * t + phi.sin() * b) + c * n).normalize();
    match primitive {
        Primitive::Pull => d,
        Primitive::Push => -d,
    }
}

/// All `count` directions for `primitive` (see [`direction`]).
pub fn directions(normal: Vector, count: usize, primitive: Primitive) -> Vec<Vector> {
    (0..count)
        .map(|i| direction(normal, i, count, primitive))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hemisphere_is_unit_and_facing() {
        for n in [
            Vector::X,
            Vector::Z,
            Vector::new(0.3, -0.5, 0.8).normalize(),
        ] {
            let pull = directions(n, 68, Primitive::Pull);
            let push = directions(n, 68, Primitive::Push);
            for (p, q) in pull.iter().zip(&push) {
                assert!((p.length() - 1.0).abs() < 1e-5);
                assert!(p.dot(n) > 0.0 && q.dot(n) < 0.0);
                assert!((*p + *q).length() < 1e-6);
            }
            // Evenly spread: the mean of an even hemisphere sampling points along n with
            // length ≈ 1/2.
            let mean = pull.iter().copied().sum::<Vector>() / 68.0;
            assert!((mean.dot(n) - 0.5).abs() < 0.02, "{mean:?}");
            assert!((mean - mean.dot(n) * n).length() < 0.05);
        }
    }
}
