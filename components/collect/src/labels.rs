//! From trial outcomes to affordance labels.
//!
//! - **Point score** (per point and primitive): the success ratio over the point's `D` directions,
//!   in `[0, 1]`.
//! - **Best direction**: among the successful directions, the one nearest (largest dot product)
//!   to their normalized mean, so it lies inside the cone of success and is itself a tried
//!   direction; the zero vector when no direction succeeded. Stored in the world frame and in the
//!   part's canonical frame (`Rᵀ d`).
//! - **Part score** (per instance and primitive): the truncated mean of its points' scores above
//!   `τ` ([`crate::CollectConfig::part_score_threshold`]): the mean of the scores `s > τ`, or 0
//!   when none exceeds `τ` (or the part has no sampled point).

use parta_world::Vector;

/// The success ratio of a point's trials.
pub fn point_score(success: &[bool]) -> f32 {
    if success.is_empty() {
        return 0.0;
    }
    success.iter().filter(|s| **s).count() as f32 / success.len() as f32
}

/// The best direction (see the module docs) of `directions` with outcomes `success`.
pub fn best_direction(directions: &[Vector], success: &[bool]) -> Vector {
    let mean: Vector = directions
        .iter()
        .zip(success)
        .filter(|(_, s)| **s)
        .map(|(d, _)| *d)
        .sum();
    if mean.length() < 1e-6 {
        // No success, or successes that cancel out: take the first success, if any.
        return directions
            .iter()
            .zip(success)
            .find(|(_, s)| **s)
            .map(|(d, _)| *d)
            .unwrap_or(Vector::ZERO);
    }
    let mean = mean.normalize();
    let mut best = Vector::ZERO;
    let mut best_dot = f32::NEG_INFINITY;
    for (d, s) in directions.iter().zip(success) {
        if *s && d.dot(mean) > best_dot {
            best_dot = d.dot(mean);
            best = *d;
        }
    }
    best
}

/// The truncated mean of `scores` above `tau` (0 when none is above).
pub fn part_score(scores: &[f32], tau: f32) -> f32 {
    let above: Vec<f32> = scores.iter().copied().filter(|s| *s > tau).collect();
    if above.is_empty() {
        0.0
    } else {
        above.iter().sum::<f32>() / above.len() as f32
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scores_and_best_direction() {
        assert_eq!(point_score(&[true, false, true, true]), 0.75);
        assert_eq!(point_score(&[]), 0.0);
        assert_eq!(part_score(&[0.05, 0.5, 0.7, 0.0], 0.1), 0.6);
        assert_eq!(part_score(&[0.05], 0.1), 0.0);
        let dirs = [
            Vector::X,
            Vector::new(0.8, 0.6, 0.0),
            Vector::new(0.8, -0.6, 0.0),
            Vector::Y,
        ];
        let best = best_direction(&dirs, &[true, true, true, false]);
        assert_eq!(best, Vector::X);
        assert_eq!(best_direction(&dirs, &[false; 4]), Vector::ZERO);
    }
}
