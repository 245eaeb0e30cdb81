//! Part pose from predicted NPCS coordinates: a similarity transform `y = s·R·x + t` that maps
//! a part's normalized canonical coordinates `x` (NPCS, unitless, in `[-0.5, 0.5]³`) to the
//! observed points `y` (metres, in the cloud's frame, e.g. camera or world).
//!
//! [`umeyama`] is the closed-form least-squares fit (Umeyama 1991) with faer's SVD; it handles
//! the reflection case so `R` is always a proper rotation (`det R = +1`). [`fit_ransac`] wraps it
//! in RANSAC (deterministic for a seed) and refits on the inliers.
//!
//! ```
//! use parta_model::pose::{fit_ransac, RansacConfig};
//! let npcs = [[0.1, 0.0, 0.0], [0.0, 0.2, 0.0], [0.0, 0.0, 0.3], [0.1, 0.1, 0.1], [-0.2, 0.1, 0.0]];
//! // Observed = 2·x + (1, 0, 0): scale 2, identity rotation, translation 1 m along x.
//! let obs: Vec<[f64; 3]> = npcs.iter().map(|p| [2.0 * p[0] + 1.0, 2.0 * p[1], 2.0 * p[2]]).collect();
//! let fit = fit_ransac(&npcs, &obs, &RansacConfig::default()).unwrap();
//! assert!((fit.transform.scale - 2.0).abs() < 1e-9);
//! assert!((fit.transform.translation[0] - 1.0).abs() < 1e-9);
//! assert_eq!(fit.inliers.len(), 5);
//! ```

use crate::rng::SplitMix64;

/// Ratio `σ₂ / σ₁` of the cross-covariance's singular values under which the correspondence is
/// treated as degenerate (all points on a line, or on one point).
pub const DEGENERATE_RATIO: f64 = 1e-6;

/// Errors of pose fitting.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PoseError {
    /// Source and target differ in length.
    #[error("source has {source_len} points but target has {target_len}")]
    LengthMismatch {
        /// Number of source (NPCS) points.
        source_len: usize,
        /// Number of target (observed) points.
        target_len: usize,
    },
    /// Fewer points than the fit needs.
    #[error("{got} points given, at least {needed} needed")]
    TooFewPoints {
        /// Points given.
        got: usize,
        /// Points needed.
        needed: usize,
    },
    /// A coordinate is NaN or infinite.
    #[error("point {index} has a non-finite coordinate")]
    NonFinite {
        /// Index of the first offending point (in either input).
        index: usize,
    },
    /// The points are (nearly) collinear or coincident, so the rotation is not determined.
    #[error("degenerate input: points are collinear or coincident (σ₂/σ₁ = {ratio:e})")]
    Degenerate {
        /// `σ₂ / σ₁` of the cross-covariance (0 for coincident points).
        ratio: f64,
    },
    /// The SVD did not converge.
    #[error("SVD did not converge")]
    Svd,
    /// RANSAC found no hypothesis with at least [`RansacConfig::min_inliers`] inliers.
    #[error("RANSAC found at most {best} inliers, {needed} needed")]
    NoConsensus {
        /// Best inlier count over all hypotheses.
        best: usize,
        /// Required inlier count.
        needed: usize,
    },
    /// A RANSAC setting is out of range.
    #[error("invalid RANSAC config: {0}")]
    InvalidConfig(&'static str),
}

/// A similarity transform `y = scale · rotation · x + translation`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Similarity {
    /// Uniform scale (metres per NPCS unit), `> 0`.
    pub scale: f64,
    /// Proper rotation, row-major (`rotation[r][c]`), canonical → observed frame.
    pub rotation: [[f64; 3]; 3],
    /// Translation in metres, in the observed frame.
    pub translation: [f64; 3],
}

impl Similarity {
    /// The identity transform.
    pub const IDENTITY: Self = Self {
        scale: 1.0,
        rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        translation: [0.0; 3],
    };

    /// Maps a canonical point (NPCS units) to the observed frame (metres).
    pub fn apply(&self, x: [f64; 3]) -> [f64; 3] {
        let r = &self.rotation;
        let mut y = [0.0; 3];
        for (i, yi) in y.iter_mut().enumerate() {
            *yi = self.scale * (r[i][0] * x[0] + r[i][1] * x[1] + r[i][2] * x[2])
                + self.translation[i];
        }
        y
    }

    /// Maps an observed point (metres) to the canonical frame (NPCS units): `Rᵀ(y − t) / s`.
    pub fn apply_inverse(&self, y: [f64; 3]) -> [f64; 3] {
        let r = &self.rotation;
        let d = [
            y[0] - self.translation[0],
            y[1] - self.translation[1],
            y[2] - self.translation[2],
        ];
        let mut x = [0.0; 3];
        for (i, xi) in x.iter_mut().enumerate() {
            *xi = (r[0][i] * d[0] + r[1][i] * d[1] + r[2][i] * d[2]) / self.scale;
        }
        x
    }

    /// Rotation angle (rad) of `selfᵀ·other`'s rotation: the geodesic distance between rotations.
    pub fn rotation_angle_to(&self, other: &Similarity) -> f64 {
        let (a, b) = (&self.rotation, &other.rotation);
        let mut trace = 0.0;
        for i in 0..3 {
            for k in 0..3 {
                trace += a[k][i] * b[k][i];
            }
        }
        ((trace - 1.0) / 2.0).clamp(-1.0, 1.0).acos()
    }
}

fn to_f64<T: Copy + Into<f64>>(p: &[T; 3]) -> [f64; 3] {
    [p[0].into(), p[1].into(), p[2].into()]
}

fn check_inputs<T: Copy + Into<f64>>(
    source: &[[T; 3]],
    target: &[[T; 3]],
    needed: usize,
) -> Result<(), PoseError> {
    if source.len() != target.len() {
        return Err(PoseError::LengthMismatch {
            source_len: source.len(),
            target_len: target.len(),
        });
    }
    if source.len() < needed {
        return Err(PoseError::TooFewPoints {
            got: source.len(),
            needed,
        });
    }
    for (index, (s, t)) in source.iter().zip(target).enumerate() {
        if !to_f64(s)
            .iter()
            .chain(to_f64(t).iter())
            .all(|v| v.is_finite())
        {
            return Err(PoseError::NonFinite { index });
        }
    }
    Ok(())
}

/// Least-squares similarity from `source` (NPCS) to `target` (metres) over the selected indices.
fn umeyama_indexed(
    source: &[[f64; 3]],
    target: &[[f64; 3]],
    idx: &[usize],
) -> Result<Similarity, PoseError> {
    let n = idx.len() as f64;
    let mut mu_x = [0.0; 3];
    let mut mu_y = [0.0; 3];
    for &i in idx {
        for c in 0..3 {
            mu_x[c] += source[i][c];
            mu_y[c] += target[i][c];
        }
    }
    for c in 0..3 {
        mu_x[c] /= n;
        mu_y[c] /= n;
    }
    let mut var_x = 0.0;
    let mut cov = [[0.0f64; 3]; 3]; // cov[r][c] = mean (y - μy)_r (x - μx)_c
    for &i in idx {
        let dx = [
            source[i][0] - mu_x[0],
            source[i][1] - mu_x[1],
            source[i][2] - mu_x[2],
        ];
        let dy = [
            target[i][0] - mu_y[0],
            target[i][1] - mu_y[1],
            target[i][2] - mu_y[2],
        ];
        var_x += dx[0] * dx[0] + dx[1] * dx[1] + dx[2] * dx[2];
        for r in 0..3 {
            for c in 0..3 {
                cov[r][c] += dy[r] * dx[c];
            }
        }
    }
    var_x /= n;
    for row in cov.iter_mut() {
        for v in row.iter_mut() {
            *v /= n;
        }
    }
    let m = faer::Mat::<f64>::from_fn(3, 3, |r, c| cov[r][c]);
    let svd = m.svd().map_err(|_| PoseError::Svd)?;
    let (u, v, sv) = (svd.U(), svd.V(), svd.S().column_vector());
    let sigma = [sv[0], sv[1], sv[2]];
    let ratio = if sigma[0] > 0.0 {
        sigma[1] / sigma[0]
    } else {
        0.0
    };
    if ratio.is_nan() || ratio <= DEGENERATE_RATIO || var_x.is_nan() || var_x <= 0.0 {
        return Err(PoseError::Degenerate { ratio });
    }
    let det3 = |a: &dyn Fn(usize, usize) -> f64| {
        a(0, 0) * (a(1, 1) * a(2, 2) - a(1, 2) * a(2, 1))
            - a(0, 1) * (a(1, 0) * a(2, 2) - a(1, 2) * a(2, 0))
            + a(0, 2) * (a(1, 0) * a(2, 1) - a(1, 1) * a(2, 0))
    };
    let det_u = det3(&|r, c| u[(r, c)]);
    let det_v = det3(&|r, c| v[(r, c)]);
    // Reflection case: flip the axis of the smallest singular value.
    let d = [1.0, 1.0, if det_u * det_v < 0.0 { -1.0 } else { 1.0 }];
    let mut rot = [[0.0; 3]; 3];
    for (r, row) in rot.iter_mut().enumerate() {
        for (c, val) in row.iter_mut().enumerate() {
            *val = (0..3).map(|k| u[(r, k)] * d[k] * v[(c, k)]).sum();
        }
    }
    let scale = (sigma[0] * d[0] + sigma[1] * d[1] + sigma[2] * d[2]) / var_x;
    if !scale.is_finite() || scale <= 0.0 {
        return Err(PoseError::Degenerate { ratio });
    }
    let mut translation = [0.0; 3];
    for (r, t) in translation.iter_mut().enumerate() {
        *t = mu_y[r] - scale * (rot[r][0] * mu_x[0] + rot[r][1] * mu_x[1] + rot[r][2] * mu_x[2]);
    }
    Ok(Similarity {
        scale,
        rotation: rot,
        translation,
    })
}

/// Closed-form least-squares similarity (Umeyama) mapping `source` (NPCS units) onto `target`
/// (metres), over all points. Needs ≥ 3 non-collinear correspondences.
pub fn umeyama<T: Copy + Into<f64>>(
    source: &[[T; 3]],
    target: &[[T; 3]],
) -> Result<Similarity, PoseError> {
    check_inputs(source, target, 3)?;
    let s: Vec<[f64; 3]> = source.iter().map(to_f64).collect();
    let t: Vec<[f64; 3]> = target.iter().map(to_f64).collect();
    let idx: Vec<usize> = (0..s.len()).collect();
    umeyama_indexed(&s, &t, &idx)
}

/// Settings of [`fit_ransac`].
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RansacConfig {
    /// Number of hypotheses drawn.
    pub iterations: usize,
    /// Points per hypothesis, 3 or 4.
    pub sample_size: usize,
    /// A correspondence is an inlier if `|s·R·x + t − y| ≤` this, in metres.
    pub inlier_threshold_m: f64,
    /// Fewest inliers a result must have (at least `sample_size`).
    pub min_inliers: usize,
    /// Seed: the same seed and inputs give the same result.
    pub seed: u64,
    /// Refit-on-inliers rounds after the best hypothesis (each re-selects inliers).
    pub refine_rounds: usize,
}

impl Default for RansacConfig {
    fn default() -> Self {
        Self {
            iterations: 200,
            sample_size: 4,
            inlier_threshold_m: 0.01,
            min_inliers: 4,
            seed: 0x5EED,
            refine_rounds: 3,
        }
    }
}

/// Result of [`fit_ransac`].
#[derive(Debug, Clone, PartialEq)]
pub struct PoseFit {
    /// The fitted transform, canonical (NPCS) → observed (metres).
    pub transform: Similarity,
    /// Indices of the inlier correspondences under the final transform, ascending.
    pub inliers: Vec<u32>,
    /// Root-mean-square residual over the inliers, metres.
    pub rms_m: f64,
}

fn residual2(t: &Similarity, x: [f64; 3], y: [f64; 3]) -> f64 {
    let p = t.apply(x);
    (p[0] - y[0]).powi(2) + (p[1] - y[1]).powi(2) + (p[2] - y[2]).powi(2)
}

/// Inlier indices and the sum of their squared residuals.
fn score(t: &Similarity, s: &[[f64; 3]], y: &[[f64; 3]], thr2: f64, out: &mut Vec<usize>) -> f64 {
    out.clear();
    let mut sum = 0.0;
    for (i, (&x, &yy)) in s.iter().zip(y).enumerate() {
        let r2 = residual2(t, x, yy);
        if r2 <= thr2 {
            out.push(i);
            sum += r2;
        }
    }
    sum
}

/// RANSAC over minimal Umeyama fits, then least-squares refits on the inliers.
///
/// Deterministic for a given `config.seed`. Hypotheses whose minimal sample is degenerate are
/// skipped. Ranking: more inliers first, then lower summed squared residual.
pub fn fit_ransac<T: Copy + Into<f64>>(
    source: &[[T; 3]],
    target: &[[T; 3]],
    config: &RansacConfig,
) -> Result<PoseFit, PoseError> {
    if !(3..=4).contains(&config.sample_size) {
        return Err(PoseError::InvalidConfig("sample_size must be 3 or 4"));
    }
    if !(config.inlier_threshold_m > 0.0 && config.inlier_threshold_m.is_finite()) {
        return Err(PoseError::InvalidConfig(
            "inlier_threshold_m must be positive and finite",
        ));
    }
    if config.iterations == 0 {
        return Err(PoseError::InvalidConfig("iterations must be > 0"));
    }
    let needed = config.min_inliers.max(config.sample_size);
    check_inputs(source, target, needed)?;
    let s: Vec<[f64; 3]> = source.iter().map(to_f64).collect();
    let y: Vec<[f64; 3]> = target.iter().map(to_f64).collect();
    let n = s.len();
    let thr2 = config.inlier_threshold_m * config.inlier_threshold_m;
    let mut rng = SplitMix64::new(config.seed);
    let mut sample = Vec::with_capacity(config.sample_size);
    let mut inl = Vec::with_capacity(n);
    let mut best: Option<(usize, f64, Similarity)> = None;
    let mut last_err = None;
    for _ in 0..config.iterations {
        sample.clear();
        while sample.len() < config.sample_size {
            let i = rng.below(n);
            if !sample.contains(&i) {
                sample.push(i);
            }
        }
        let hyp = match umeyama_indexed(&s, &y, &sample) {
            Ok(h) => h,
            Err(e) => {
                last_err = Some(e);
                continue;
            }
        };
        let sum = score(&hyp, &s, &y, thr2, &mut inl);
        let better = match &best {
            None => true,
            Some((c, sm, _)) => inl.len() > *c || (inl.len() == *c && sum < *sm),
        };
        if better {
            best = Some((inl.len(), sum, hyp));
        }
    }
    let Some((count, _, mut transform)) = best else {
        return Err(last_err.unwrap_or(PoseError::Degenerate { ratio: 0.0 }));
    };
    if count < needed {
        return Err(PoseError::NoConsensus {
            best: count,
            needed,
        });
    }
    let mut sum = score(&transform, &s, &y, thr2, &mut inl);
    for _ in 0..config.refine_rounds {
        let Ok(refit) = umeyama_indexed(&s, &y, &inl) else {
            break;
        };
        let mut inl2 = Vec::with_capacity(n);
        let sum2 = score(&refit, &s, &y, thr2, &mut inl2);
        if inl2.len() < needed {
            break;
        }
        let same = inl2 == inl;
        transform = refit;
        inl = inl2;
        sum = sum2;
        if same {
            break;
        }
    }
    let rms_m = (sum / inl.len() as f64).sqrt();
    Ok(PoseFit {
        transform,
        inliers: inl.iter().map(|&i| i as u32).collect(),
        rms_m,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn random_rotation(rng: &mut SplitMix64) -> [[f64; 3]; 3] {
        let q = [rng.normal(), rng.normal(), rng.normal(), rng.normal()];
        let nq = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        let [w, x, y, z] = q.map(|v| v / nq);
        [
            [
                1.0 - 2.0 * (y * y + z * z),
                2.0 * (x * y - w * z),
                2.0 * (x * z + w * y),
            ],
            [
                2.0 * (x * y + w * z),
                1.0 - 2.0 * (x * x + z * z),
                2.0 * (y * z - w * x),
            ],
            [
                2.0 * (x * z - w * y),
                2.0 * (y * z + w * x),
                1.0 - 2.0 * (x * x + y * y),
            ],
        ]
    }

    fn random_similarity(rng: &mut SplitMix64) -> Similarity {
        Similarity {
            scale: rng.uniform(0.1, 2.0),
            rotation: random_rotation(rng),
            translation: [
                rng.uniform(-1.0, 1.0),
                rng.uniform(-1.0, 1.0),
                rng.uniform(0.3, 2.0),
            ],
        }
    }

    fn npcs_cloud(rng: &mut SplitMix64, n: usize) -> Vec<[f64; 3]> {
        (0..n)
            .map(|_| {
                [
                    rng.uniform(-0.5, 0.5),
                    rng.uniform(-0.5, 0.5),
                    rng.uniform(-0.5, 0.5),
                ]
            })
            .collect()
    }

    fn assert_close(a: &Similarity, b: &Similarity, rot_rad: f64, trans_m: f64, scale_rel: f64) {
        let ang = a.rotation_angle_to(b);
        assert!(ang <= rot_rad, "rotation off by {ang} rad");
        let dt = (0..3)
            .map(|i| (a.translation[i] - b.translation[i]).powi(2))
            .sum::<f64>()
            .sqrt();
        assert!(dt <= trans_m, "translation off by {dt} m");
        let ds = (a.scale - b.scale).abs() / b.scale;
        assert!(ds <= scale_rel, "scale off by {ds} (relative)");
    }

    #[test]
    fn umeyama_recovers_clean_similarity() {
        let mut rng = SplitMix64::new(1);
        for _ in 0..50 {
            let truth = random_similarity(&mut rng);
            let x = npcs_cloud(&mut rng, 100);
            let y: Vec<_> = x.iter().map(|&p| truth.apply(p)).collect();
            let fit = umeyama(&x, &y).expect("fit");
            assert_close(&fit, &truth, 1e-6, 1e-6, 1e-6);
            for r in 0..3 {
                for c in 0..3 {
                    assert!((fit.rotation[r][c] - truth.rotation[r][c]).abs() < 1e-6);
                }
            }
        }
    }

    #[test]
    fn umeyama_handles_planar_and_reflected_input() {
        // Planar source: rank-2 cross-covariance, where the reflection fix matters.
        let mut rng = SplitMix64::new(2);
        for _ in 0..20 {
            let truth = random_similarity(&mut rng);
            let x: Vec<[f64; 3]> = (0..30)
                .map(|_| [rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), 0.0])
                .collect();
            let y: Vec<_> = x.iter().map(|&p| truth.apply(p)).collect();
            let fit = umeyama(&x, &y).expect("fit");
            assert_close(&fit, &truth, 1e-6, 1e-6, 1e-6);
        }
        // Mirrored target: the best proper rotation is returned, never a reflection.
        let x = npcs_cloud(&mut rng, 50);
        let y: Vec<_> = x.iter().map(|p| [-p[0], p[1], p[2]]).collect();
        let fit = umeyama(&x, &y).expect("fit");
        let r = fit.rotation;
        let det = r[0][0] * (r[1][1] * r[2][2] - r[1][2] * r[2][1])
            - r[0][1] * (r[1][0] * r[2][2] - r[1][2] * r[2][0])
            + r[0][2] * (r[1][0] * r[2][1] - r[1][1] * r[2][0]);
        assert!((det - 1.0).abs() < 1e-9, "det R = {det}");
    }

    #[test]
    fn ransac_with_outliers_and_noise() {
        let mut rng = SplitMix64::new(3);
        for trial in 0..10 {
            let truth = random_similarity(&mut rng);
            let n = 600;
            let x = npcs_cloud(&mut rng, n);
            let y: Vec<[f64; 3]> = x
                .iter()
                .enumerate()
                .map(|(i, &p)| {
                    if i % 10 < 3 {
                        // 30 % outliers, uniform in a 2 m box around the part.
                        let c = truth.translation;
                        [
                            c[0] + rng.uniform(-1.0, 1.0),
                            c[1] + rng.uniform(-1.0, 1.0),
                            c[2] + rng.uniform(-1.0, 1.0),
                        ]
                    } else {
                        let q = truth.apply(p);
                        // 0.3 mm Gaussian noise per axis.
                        [
                            q[0] + 3e-4 * rng.normal(),
                            q[1] + 3e-4 * rng.normal(),
                            q[2] + 3e-4 * rng.normal(),
                        ]
                    }
                })
                .collect();
            let cfg = RansacConfig {
                inlier_threshold_m: 0.003,
                seed: trial,
                ..RansacConfig::default()
            };
            let fit = fit_ransac(&x, &y, &cfg).expect("fit");
            assert_close(&fit.transform, &truth, 1f64.to_radians(), 1e-3, 1e-3);
            assert!(fit.inliers.len() >= 400, "{} inliers", fit.inliers.len());
            // Determinism.
            assert_eq!(fit, fit_ransac(&x, &y, &cfg).expect("fit"));
        }
    }

    #[test]
    fn degenerate_and_invalid_inputs_are_errors() {
        let line: Vec<[f64; 3]> = (0..10).map(|i| [i as f64 * 0.1, 0.0, 0.0]).collect();
        let moved: Vec<[f64; 3]> = line.iter().map(|p| [p[0] + 1.0, p[1], p[2]]).collect();
        assert!(matches!(
            umeyama(&line, &moved),
            Err(PoseError::Degenerate { .. })
        ));
        assert!(matches!(
            fit_ransac(&line, &moved, &RansacConfig::default()),
            Err(PoseError::Degenerate { .. })
        ));
        let same = vec![[0.1f64, 0.2, 0.3]; 10];
        assert!(matches!(
            umeyama(&same, &same),
            Err(PoseError::Degenerate { .. })
        ));
        let two = [[0.0f64; 3], [1.0, 0.0, 0.0]];
        assert_eq!(
            umeyama(&two, &two),
            Err(PoseError::TooFewPoints { got: 2, needed: 3 })
        );
        let mut bad = npcs_cloud(&mut SplitMix64::new(4), 10);
        let good = bad.clone();
        bad[7][1] = f64::NAN;
        assert_eq!(umeyama(&bad, &good), Err(PoseError::NonFinite { index: 7 }));
        assert!(matches!(
            umeyama(&good[..5], &good),
            Err(PoseError::LengthMismatch { .. })
        ));
        let cfg = RansacConfig {
            sample_size: 2,
            ..RansacConfig::default()
        };
        assert!(matches!(
            fit_ransac(&good, &good, &cfg),
            Err(PoseError::InvalidConfig(_))
        ));
    }

    #[test]
    fn accepts_f32_and_inverse_round_trips() {
        let mut rng = SplitMix64::new(5);
        let truth = random_similarity(&mut rng);
        let x = npcs_cloud(&mut rng, 40);
        let y: Vec<[f32; 3]> = x
            .iter()
            .map(|&p| truth.apply(p).map(|v| v as f32))
            .collect();
        let xf: Vec<[f32; 3]> = x.iter().map(|p| p.map(|v| v as f32)).collect();
        let fit = umeyama(&xf, &y).expect("fit");
        assert_close(&fit, &truth, 1e-4, 1e-5, 1e-5);
        let p = [0.1, -0.2, 0.3];
        let back = truth.apply_inverse(truth.apply(p));
        assert!((0..3).all(|i| (back[i] - p[i]).abs() < 1e-12));
    }
}
