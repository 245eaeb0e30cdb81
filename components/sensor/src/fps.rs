//! Farthest-point sampling, accelerated by a coarse grid of cells.
//!
//! Plain FPS picks `n` of `m` points, each the point farthest from those picked so far, and
//! costs `n · m` distance updates (2048 × 40 000 voxels ≈ 80 M). Here the points are bucketed
//! into cells, each with the bounding box of its points and the largest distance-to-the-picked-
//! set among them. When a point `p` is picked, a cell whose box lies at squared distance `b`
//! from `p` with `b ≥` the cell's largest distance cannot change: every point in it is already
//! closer to the picked set than to `p`. As sampling goes on, the distances shrink and most
//! cells are skipped, so the cost falls to roughly `m · log n` updates plus `n` looks at each
//! cell's summary. The result is exactly that of plain FPS: same picks, same order (ties go to
//! the lowest input index), which a test checks against the plain algorithm.

use crate::sort::{bits_for, morton3, radix_sort_bits};

/// A cell's box distance is shrunk by this factor before the skip test, so that rounding can
/// never skip a cell that plain FPS would update.
const SKIP_MARGIN: f32 = 1.0 - 1e-5;
/// Bits of a cell coordinate per axis.
const CELL_BITS: u32 = 10;
/// At most this many cells per axis (a grid finer than that is coarsened).
const MAX_CELLS_PER_AXIS: u64 = 1 << CELL_BITS;
/// Consecutive cells (in Morton order) that share a bounding box and a running maximum, so
/// most cells are skipped a block at a time.
const CELLS_PER_BLOCK: usize = 16;

/// A run of consecutive cells, with the same summary as a cell.
#[derive(Debug, Clone, Copy)]
struct Block {
    /// Range of the block's cells.
    start: usize,
    end: usize,
    lo: [f32; 3],
    hi: [f32; 3],
    max: f32,
    arg: usize,
}

#[derive(Debug, Clone, Copy)]
struct Cell {
    /// Range of the cell's points in the cell-sorted arrays.
    start: usize,
    end: usize,
    lo: [f32; 3],
    hi: [f32; 3],
    /// Largest squared distance of a point of this cell to the picked set, m².
    max: f32,
    /// Position (in the cell-sorted arrays) of that point.
    arg: usize,
}

/// Reusable buffers of the sampler.
#[derive(Debug, Default)]
pub(crate) struct FarthestPointSampler {
    x: Vec<f32>,
    y: Vec<f32>,
    z: Vec<f32>,
    dist: Vec<f32>,
    index: Vec<u32>,
    cells: Vec<Cell>,
    blocks: Vec<Block>,
    keys: Vec<u64>,
    scratch: Vec<u64>,
    picked: Vec<u32>,
}

impl FarthestPointSampler {
    /// Makes room for `m` input points, so sampling up to that many allocates nothing.
    pub(crate) fn reserve(&mut self, m: usize) {
        for v in [&mut self.x, &mut self.y, &mut self.z, &mut self.dist] {
            v.clear();
            v.reserve(m);
        }
        for v in [&mut self.keys, &mut self.scratch] {
            v.clear();
            v.reserve(m);
        }
        self.index.clear();
        self.index.reserve(m);
        self.cells.clear();
        self.cells.reserve(m);
        self.blocks.clear();
        self.blocks.reserve(m.div_ceil(CELLS_PER_BLOCK));
        self.picked.clear();
        self.picked.reserve(m);
    }

    /// Picks `min(n, points.len())` points by farthest-point sampling starting at
    /// `points[start]`; returns their indices into `points`, in the order picked. `cell_m` is
    /// the edge of the acceleration grid's cells, m (any positive value gives the same result;
    /// a few voxels is fastest for surface clouds).
    pub(crate) fn sample(
        &mut self,
        points: &[[f32; 3]],
        n: usize,
        start: usize,
        cell_m: f32,
    ) -> &[u32] {
        self.picked.clear();
        let m = points.len();
        if m == 0 || n == 0 {
            return &self.picked;
        }
        debug_assert!(m <= u32::MAX as usize && start < m);
        self.build_cells(points, cell_m);
        let Some(mut at) = self
            .index
            .iter()
            .position(|&i| i as usize == start.min(m - 1))
        else {
            return &self.picked;
        };
        let (x, y, z, dist, index) = (&self.x, &self.y, &self.z, &mut self.dist, &self.index);
        // `a` beats `b`: farther, or as far with the lower input index.
        let beats = |a_max: f32, a_arg: usize, b_max: f32, b_arg: usize| {
            a_max > b_max || (a_max == b_max && index[a_arg] < index[b_arg])
        };
        for _ in 0..n.min(m) {
            self.picked.push(index[at]);
            let p = [x[at], y[at], z[at]];
            for block in self.blocks.iter_mut() {
                if box_distance2(p, block.lo, block.hi) * SKIP_MARGIN >= block.max {
                    continue;
                }
                let cells = &mut self.cells[block.start..block.end];
                for cell in cells.iter_mut() {
                    if box_distance2(p, cell.lo, cell.hi) * SKIP_MARGIN >= cell.max {
                        continue;
                    }
                    let mut best = -1.0f32;
                    let mut arg = cell.start;
                    for i in cell.start..cell.end {
                        let (dx, dy, dz) = (x[i] - p[0], y[i] - p[1], z[i] - p[2]);
                        let d = (dx * dx + dy * dy + dz * dz).min(dist[i]);
                        dist[i] = d;
                        // Within a cell the input indices increase: `>` keeps the lowest on ties.
                        if d > best {
                            best = d;
                            arg = i;
                        }
                    }
                    cell.max = best;
                    cell.arg = arg;
                }
                let (mut best, mut arg) = (cells[0].max, cells[0].arg);
                for cell in &cells[1..] {
                    if beats(cell.max, cell.arg, best, arg) {
                        (best, arg) = (cell.max, cell.arg);
                    }
                }
                block.max = best;
                block.arg = arg;
            }
            let (mut best, mut arg) = (self.blocks[0].max, self.blocks[0].arg);
            for block in &self.blocks[1..] {
                if beats(block.max, block.arg, best, arg) {
                    (best, arg) = (block.max, block.arg);
                }
            }
            // Only points that coincide with picked ones are left: stop rather than repeat.
            if best <= 0.0 {
                break;
            }
            at = arg;
        }
        &self.picked
    }

    /// Sorts the points into cells (cells in Morton order, input order within a cell), groups
    /// runs of [`CELLS_PER_BLOCK`] cells into blocks and resets the distances.
    fn build_cells(&mut self, points: &[[f32; 3]], cell_m: f32) {
        let m = points.len();
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        for p in points {
            for a in 0..3 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        let mut cell = if cell_m.is_finite() && cell_m > 0.0 {
            cell_m as f64
        } else {
            1.0
        };
        let extent = |a: usize| (hi[a] - lo[a]) as f64;
        let largest = extent(0).max(extent(1)).max(extent(2));
        if largest / cell >= (MAX_CELLS_PER_AXIS - 1) as f64 {
            cell = largest / (MAX_CELLS_PER_AXIS - 2) as f64;
        }
        let inv = 1.0 / cell;
        let idx_bits = bits_for(m as u64);
        let key_bits = 3 * CELL_BITS;
        self.keys.clear();
        self.keys.extend(points.iter().enumerate().map(|(i, p)| {
            let c = |a: usize| (((p[a] - lo[a]) as f64 * inv) as u64).min(MAX_CELLS_PER_AXIS - 1);
            (morton3(c(0), c(1), c(2)) << idx_bits) | i as u64
        }));
        radix_sort_bits(
            &mut self.keys,
            &mut self.scratch,
            idx_bits,
            idx_bits + key_bits,
        );

        let idx_mask = (1u64 << idx_bits) - 1;
        self.x.clear();
        self.y.clear();
        self.z.clear();
        self.index.clear();
        self.cells.clear();
        for (pos, &key) in self.keys.iter().enumerate() {
            let i = (key & idx_mask) as usize;
            let p = points[i];
            self.x.push(p[0]);
            self.y.push(p[1]);
            self.z.push(p[2]);
            self.index.push(i as u32);
            let new_cell = pos == 0 || (self.keys[pos - 1] >> idx_bits) != (key >> idx_bits);
            if new_cell {
                self.cells.push(Cell {
                    start: pos,
                    end: pos,
                    lo: p,
                    hi: p,
                    max: f32::INFINITY,
                    arg: pos,
                });
            }
            if let Some(c) = self.cells.last_mut() {
                c.end = pos + 1;
                grow(&mut c.lo, &mut c.hi, p, p);
            }
        }
        self.blocks.clear();
        for (b, chunk) in self.cells.chunks(CELLS_PER_BLOCK).enumerate() {
            let mut block = Block {
                start: b * CELLS_PER_BLOCK,
                end: b * CELLS_PER_BLOCK + chunk.len(),
                lo: chunk[0].lo,
                hi: chunk[0].hi,
                max: f32::INFINITY,
                arg: chunk[0].start,
            };
            for c in chunk {
                grow(&mut block.lo, &mut block.hi, c.lo, c.hi);
            }
            self.blocks.push(block);
        }
        self.dist.clear();
        self.dist.resize(m, f32::INFINITY);
    }
}

/// Widens the box `lo..hi` to hold the box `plo..phi`.
fn grow(lo: &mut [f32; 3], hi: &mut [f32; 3], plo: [f32; 3], phi: [f32; 3]) {
    for a in 0..3 {
        lo[a] = lo[a].min(plo[a]);
        hi[a] = hi[a].max(phi[a]);
    }
}

/// Squared distance from `p` to the box `lo..hi` (0 inside), m².
fn box_distance2(p: [f32; 3], lo: [f32; 3], hi: [f32; 3]) -> f32 {
    let mut d2 = 0.0;
    for a in 0..3 {
        let d = (lo[a] - p[a]).max(p[a] - hi[a]).max(0.0);
        d2 += d * d;
    }
    d2
}

/// Plain O(n·m) farthest-point sampling with the same tie rule, for tests.
#[cfg(test)]
pub(crate) fn plain_fps(points: &[[f32; 3]], n: usize, start: usize) -> Vec<u32> {
    let mut dist = vec![f32::INFINITY; points.len()];
    let mut picked = Vec::new();
    let mut at = start;
    for _ in 0..n.min(points.len()) {
        picked.push(at as u32);
        let p = points[at];
        let mut best = -1.0f32;
        for (i, q) in points.iter().enumerate() {
            let (dx, dy, dz) = (q[0] - p[0], q[1] - p[1], q[2] - p[2]);
            let d = dx * dx + dy * dy + dz * dz;
            if d < dist[i] {
                dist[i] = d;
            }
            if dist[i] > best {
                best = dist[i];
                at = i;
            }
        }
        if best <= 0.0 {
            break;
        }
    }
    picked
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn cloud() -> impl Strategy<Value = Vec<[f32; 3]>> {
        proptest::collection::vec(
            (-1.0f32..1.0, -1.0f32..1.0, -0.2f32..0.2).prop_map(|(x, y, z)| [x, y, z]),
            1..600,
        )
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        #[test]
        fn grid_fps_equals_plain_fps(points in cloud(), n in 1usize..300, cell in 0.01f32..2.0, start_frac in 0.0f64..1.0) {
            let start = ((points.len() - 1) as f64 * start_frac) as usize;
            let mut sampler = FarthestPointSampler::default();
            let grid = sampler.sample(&points, n, start, cell).to_vec();
            prop_assert_eq!(grid, plain_fps(&points, n, start));
        }
    }

    /// A surface cloud big enough for many blocks of cells, against the plain algorithm.
    #[test]
    fn grid_fps_equals_plain_fps_on_a_large_surface_cloud() {
        let mut points = Vec::new();
        for i in 0..120 {
            for j in 0..100 {
                let (a, b) = (i as f32 * 0.005, j as f32 * 0.005);
                points.push([a, b, 0.0]); // floor-like face
                points.push([a, 0.6, b]); // wall-like face
            }
        }
        let mut sampler = FarthestPointSampler::default();
        for (n, start, cell) in [(700, 0, 0.03), (300, 12_345, 0.01), (2048, 5, 0.2)] {
            let grid = sampler.sample(&points, n, start, cell).to_vec();
            assert_eq!(
                grid,
                plain_fps(&points, n, start),
                "n={n} start={start} cell={cell}"
            );
        }
    }

    #[test]
    fn duplicates_stop_sampling_instead_of_repeating() {
        let points = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 0.0, 0.0]];
        let mut sampler = FarthestPointSampler::default();
        assert_eq!(sampler.sample(&points, 3, 0, 0.1), &[0, 1]);
        assert_eq!(plain_fps(&points, 3, 0), vec![0, 1]);
    }

    #[test]
    fn more_requested_than_available_gives_all() {
        let points: Vec<[f32; 3]> = (0..10).map(|i| [i as f32, 0.0, 0.0]).collect();
        let mut sampler = FarthestPointSampler::default();
        let mut picked = sampler.sample(&points, 50, 0, 0.5).to_vec();
        assert_eq!(picked[..2], [0, 9]);
        picked.sort_unstable();
        assert_eq!(picked, (0..10).collect::<Vec<u32>>());
    }
}
