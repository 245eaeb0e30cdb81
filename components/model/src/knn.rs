//! k-nearest-neighbour indices over a point cloud, in plain Rust on a uniform grid.
//!
//! The indices feed the network's EdgeConv gathers ([`crate::net`]); they are computed once per
//! cloud outside the autograd graph. Distances are Euclidean in the cloud's own frame, so the
//! result does not change under a rigid motion of the cloud (up to exact distance ties).
//!
//! Each point's own index is among its neighbours (distance 0). Row `i` of the output lists the
//! `k` nearest points of point `i` sorted by (distance, index), which makes the output
//! deterministic.
//!
//! ```
//! use parta_model::knn::knn;
//! let cloud = [[0.0f32, 0.0, 0.0], [1.0, 0.0, 0.0], [0.1, 0.0, 0.0], [5.0, 5.0, 5.0]];
//! let idx = knn(&cloud, 2).unwrap();
//! assert_eq!(&idx[0..2], &[0, 2]); // point 0: itself, then point 2
//! assert_eq!(&idx[6..8], &[3, 1]); // point 3: itself, then its nearest, point 1
//! ```

/// Default neighbour count of the networks.
pub const DEFAULT_K: usize = 16;

/// Grid cells are sized so that a cube of this many cells' volume holds about `k` points
/// (volume-based density), so most queries finish after the 3×3×3 block around their cell.
const CELLS_PER_K: f64 = 2.0;

/// Errors of [`knn`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum KnnError {
    /// `k` is zero or larger than the cloud.
    #[error("k = {k} is invalid for a cloud of {n} points (need 1 ≤ k ≤ n)")]
    InvalidK {
        /// Requested neighbour count.
        k: usize,
        /// Cloud size.
        n: usize,
    },
    /// The cloud has more points than `u32` indices can address.
    #[error("cloud of {0} points is too large for u32 indices")]
    TooLarge(usize),
    /// A coordinate is NaN or infinite.
    #[error("point {index} has a non-finite coordinate")]
    NonFinite {
        /// Index of the first offending point.
        index: usize,
    },
}

/// The `k` nearest neighbours (self included) of every point, as a flat row-major `N × k` array.
pub fn knn(points: &[[f32; 3]], k: usize) -> Result<Vec<u32>, KnnError> {
    let mut out = Vec::new();
    knn_into(points, k, &mut out)?;
    Ok(out)
}

/// As [`knn`], writing into `out` (cleared first) so a caller can reuse the allocation.
pub fn knn_into(points: &[[f32; 3]], k: usize, out: &mut Vec<u32>) -> Result<(), KnnError> {
    let n = points.len();
    if k == 0 || k > n {
        return Err(KnnError::InvalidK { k, n });
    }
    if n > u32::MAX as usize {
        return Err(KnnError::TooLarge(n));
    }
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for (index, p) in points.iter().enumerate() {
        for c in 0..3 {
            let v = p[c] as f64;
            if !v.is_finite() {
                return Err(KnnError::NonFinite { index });
            }
            lo[c] = lo[c].min(v);
            hi[c] = hi[c].max(v);
        }
    }
    // Cell size from the bounding box volume (guarding flat or single-point clouds).
    let ext: Vec<f64> = (0..3).map(|c| hi[c] - lo[c]).collect();
    let max_ext = ext.iter().cloned().fold(0.0, f64::max);
    let floor = if max_ext > 0.0 { max_ext * 1e-3 } else { 1.0 };
    let vol: f64 = ext.iter().map(|e| e.max(floor)).product();
    let mut cell = (vol * k as f64 / (CELLS_PER_K * n as f64)).cbrt();
    // Cap the grid at ~4n cells so memory stays O(n) for any shape.
    let dims_for = |cell: f64| -> [usize; 3] {
        [0, 1, 2].map(|c| ((ext[c] / cell).floor() as usize + 1).max(1))
    };
    let mut dims = dims_for(cell);
    while dims[0] * dims[1] * dims[2] > 4 * n + 64 {
        cell *= 1.5;
        dims = dims_for(cell);
    }
    let cell_of = |p: &[f32; 3]| -> [usize; 3] {
        [0, 1, 2].map(|c| (((p[c] as f64 - lo[c]) / cell) as usize).min(dims[c] - 1))
    };
    let flat = |g: [usize; 3]| (g[2] * dims[1] + g[1]) * dims[0] + g[0];
    // Counting sort of points into cells (CSR), stable in point index.
    let ncells = dims[0] * dims[1] * dims[2];
    let mut start = vec![0u32; ncells + 1];
    let pcell: Vec<usize> = points.iter().map(|p| flat(cell_of(p))).collect();
    for &c in &pcell {
        start[c + 1] += 1;
    }
    for c in 0..ncells {
        start[c + 1] += start[c];
    }
    let mut fill = start.clone();
    let mut order = vec![0u32; n];
    for (i, &c) in pcell.iter().enumerate() {
        order[fill[c] as usize] = i as u32;
        fill[c] += 1;
    }

    out.clear();
    out.reserve(n * k);
    // Candidates of the current query; after each ring only the k best (by (d², index)) stay.
    let mut best: Vec<(f32, u32)> = Vec::with_capacity(k + 64 * k);
    let max_ring = dims.iter().copied().max().unwrap_or(1);
    for (qi, q) in points.iter().enumerate() {
        best.clear();
        let g = cell_of(q);
        // The first pass takes the whole 3×3×3 block: the own cell alone almost never ends a
        // search (its faces are closer than the k-th neighbour), and each pass costs a select.
        let mut r = 1usize;
        let mut whole_block = true;
        loop {
            // Visit the cells at Chebyshev distance exactly r from g (all up to r at first).
            let rng = |c: usize| {
                let a = g[c].saturating_sub(r);
                let b = (g[c] + r).min(dims[c] - 1);
                a..=b
            };
            for z in rng(2) {
                for y in rng(1) {
                    let on_shell_zy = z.abs_diff(g[2]) == r || y.abs_diff(g[1]) == r;
                    for x in rng(0) {
                        if !whole_block && !on_shell_zy && x.abs_diff(g[0]) != r {
                            continue;
                        }
                        let c = flat([x, y, z]);
                        for &j in &order[start[c] as usize..start[c + 1] as usize] {
                            let p = &points[j as usize];
                            let d = [p[0] - q[0], p[1] - q[1], p[2] - q[2]];
                            let d2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
                            best.push((d2, j));
                        }
                    }
                }
            }
            // Every point closer to q than the searched box's nearest face has been seen (faces
            // on the grid's border are open: no point lies beyond them).
            let mut margin = f64::INFINITY;
            for c in 0..3 {
                let qc = q[c] as f64;
                if g[c] > r {
                    margin = margin.min(qc - (lo[c] + (g[c] - r) as f64 * cell));
                }
                if g[c] + r + 1 < dims[c] {
                    margin = margin.min(lo[c] + (g[c] + r + 1) as f64 * cell - qc);
                }
            }
            if best.len() > k {
                best.select_nth_unstable_by(k - 1, cmp_candidate);
                best.truncate(k);
            }
            // The k-th squared distance so far (the largest kept).
            let kth = best.iter().fold(0.0f32, |m, c| m.max(c.0)) as f64;
            // The margin keeps f32 rounding of d² from ending the search early.
            let done =
                best.len() == k && (margin.is_infinite() || kth * (1.0 + 1e-5) < margin * margin);
            if done || r >= max_ring {
                break;
            }
            whole_block = false;
            r += 1;
        }
        debug_assert_eq!(best.len(), k, "query {qi}");
        best.sort_unstable_by(cmp_candidate);
        out.extend(best.iter().map(|&(_, j)| j));
    }
    Ok(())
}

/// Total order of candidates: by squared distance, then by index.
#[inline]
fn cmp_candidate(a: &(f32, u32), b: &(f32, u32)) -> std::cmp::Ordering {
    a.0.total_cmp(&b.0).then(a.1.cmp(&b.1))
}

/// Inserts `cand` into the sorted top-`k` list if it belongs there.
#[inline]
fn insert(best: &mut Vec<(f32, u32)>, k: usize, cand: (f32, u32)) {
    let less = |a: (f32, u32), b: (f32, u32)| a.0 < b.0 || (a.0 == b.0 && a.1 < b.1);
    if best.len() == k {
        if !less(cand, best[k - 1]) {
            return;
        }
        best.pop();
    }
    let pos = best.partition_point(|&b| less(b, cand));
    best.insert(pos, cand);
}

/// Brute-force reference: same contract as [`knn`], O(N²). For tests and checks.
pub fn knn_brute_force(points: &[[f32; 3]], k: usize) -> Result<Vec<u32>, KnnError> {
    let n = points.len();
    if k == 0 || k > n {
        return Err(KnnError::InvalidK { k, n });
    }
    let mut out = Vec::with_capacity(n * k);
    let mut best = Vec::with_capacity(k + 1);
    for q in points {
        best.clear();
        for (j, p) in points.iter().enumerate() {
            let d = [p[0] - q[0], p[1] - q[1], p[2] - q[2]];
            insert(
                &mut best,
                k,
                (d[0] * d[0] + d[1] * d[1] + d[2] * d[2], j as u32),
            );
        }
        out.extend(best.iter().map(|&(_, j)| j));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::SplitMix64;

    fn cloud(rng: &mut SplitMix64, n: usize, kind: usize) -> Vec<[f32; 3]> {
        (0..n)
            .map(|_| match kind {
                // Uniform in a box.
                0 => [
                    rng.uniform(-0.5, 0.5) as f32,
                    rng.uniform(-0.3, 0.3) as f32,
                    rng.uniform(0.5, 1.5) as f32,
                ],
                // A thin plate (surface-like, as a depth camera sees a door).
                1 => [
                    rng.uniform(-0.4, 0.4) as f32,
                    rng.uniform(-0.6, 0.6) as f32,
                    (1.0 + 0.002 * rng.normal()) as f32,
                ],
                // Clustered: two blobs far apart.
                _ => {
                    let o = if rng.below(2) == 0 { 0.0 } else { 3.0 };
                    [
                        (o + 0.05 * rng.normal()) as f32,
                        (0.05 * rng.normal()) as f32,
                        (0.05 * rng.normal()) as f32,
                    ]
                }
            })
            .collect()
    }

    fn d2(a: &[f32; 3], b: &[f32; 3]) -> f64 {
        (0..3).map(|c| (a[c] as f64 - b[c] as f64).powi(2)).sum()
    }

    /// Rows agree as sets, except where the differing neighbours tie (within `tol` m²) with the
    /// k-th distance.
    fn assert_same_sets(points: &[[f32; 3]], a: &[u32], b: &[u32], k: usize, tol: f64) {
        for i in 0..points.len() {
            let (ra, rb) = (&a[i * k..(i + 1) * k], &b[i * k..(i + 1) * k]);
            let kth = ra
                .iter()
                .chain(rb)
                .map(|&j| d2(&points[i], &points[j as usize]))
                .fold(0.0, f64::max);
            for &j in ra.iter().filter(|j| !rb.contains(j)) {
                let dj = d2(&points[i], &points[j as usize]);
                assert!((kth - dj).abs() <= tol, "row {i}: {j} not a tie");
            }
        }
    }

    #[test]
    fn matches_brute_force() {
        let mut rng = SplitMix64::new(11);
        for kind in 0..3 {
            for &(n, k) in &[(2048, DEFAULT_K), (300, 16), (50, 7), (16, 16)] {
                let pts = cloud(&mut rng, n, kind);
                let g = knn(&pts, k).expect("knn");
                let b = knn_brute_force(&pts, k).expect("brute");
                assert_eq!(g.len(), n * k);
                // Same metric and the same tie-break, so the rows are identical.
                assert_eq!(g, b, "kind {kind}, n {n}, k {k}");
            }
        }
    }

    #[test]
    fn invariant_under_rigid_motion() {
        let mut rng = SplitMix64::new(12);
        let pts = cloud(&mut rng, 2048, 0);
        let base = knn(&pts, DEFAULT_K).expect("knn");
        // Rotation about an oblique axis plus a translation.
        let (a, b) = (0.7f64, -1.1f64);
        let (ca, sa, cb, sb) = (a.cos(), a.sin(), b.cos(), b.sin());
        let moved: Vec<[f32; 3]> = pts
            .iter()
            .map(|p| {
                let (x, y, z) = (p[0] as f64, p[1] as f64, p[2] as f64);
                let (x1, y1) = (ca * x - sa * y, sa * x + ca * y);
                let (x2, z2) = (cb * x1 + sb * z, -sb * x1 + cb * z);
                [(x2 + 0.3) as f32, (y1 - 2.0) as f32, (z2 + 1.0) as f32]
            })
            .collect();
        let after = knn(&moved, DEFAULT_K).expect("knn");
        assert_same_sets(&pts, &base, &after, DEFAULT_K, 1e-6);
        // Row i starts with i itself (no duplicate points in a random cloud).
        assert!((0..pts.len()).all(|i| base[i * DEFAULT_K] == i as u32));
        // Deterministic.
        assert_eq!(base, knn(&pts, DEFAULT_K).expect("knn"));
    }

    #[test]
    fn errors_and_edge_cases() {
        let pts = [[0.0f32; 3]; 4];
        assert_eq!(knn(&pts, 5), Err(KnnError::InvalidK { k: 5, n: 4 }));
        assert_eq!(knn(&pts, 0), Err(KnnError::InvalidK { k: 0, n: 4 }));
        // All points identical: ties broken by index.
        assert_eq!(knn(&pts, 2).expect("knn"), vec![0, 1, 0, 1, 0, 1, 0, 1]);
        let bad = [[0.0f32; 3], [f32::INFINITY, 0.0, 0.0]];
        assert_eq!(knn(&bad, 1), Err(KnnError::NonFinite { index: 1 }));
    }
}
