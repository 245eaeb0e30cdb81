//! Custom CPU ops for the hot spots of the point networks, each a forward and a backward that
//! replace a stock candle composition (`../shared/notes/candle-cpu.md` measured why):
//!
//! | op | replaces | why |
//! |---|---|---|
//! | [`gather_max`] | `index_select` + `reshape(N, k, C)` + `max(1)` | the max over a non-last dimension is a strided single-threaded loop, and the `[N·k, C]` gather is a copy; backward is 4 full passes |
//! | [`column_max`] | `max_keepdim(0)` | the same strided reduction (the global max-pool) |
//! | [`bias_relu`] | `broadcast_add(bias)` + `relu()` | the bias gradient goes through `sum_keepdim(0)` (slow) and ReLU's backward is 5 passes |
//! | [`bias_add`] | `broadcast_add(bias)` | the bias gradient, as above |
//! | [`bias_add_relu`] | `broadcast_add(bias)` + `add`/`broadcast_add(extra)` + `relu()` | as above, for EdgeConv (`q(x) + max p`) and the per-point layers that read a pooled feature |
//!
//! Every forward value is bit-identical to the stock composition's (the same float operations
//! in the same order; a max is exact), so a model's decisions do not change with the kernels.
//!
//! # Ties
//! The stock `max` backward hands the full gradient to *every* element equal to the maximum, so
//! tied values (duplicate points, duplicate neighbour indices) multiply the gradient. The max ops
//! here give it to the first maximum in order (the first neighbour in the kNN row, the first row
//! of the column), like a max-pool's argmax: the gradient's total is the output gradient's. On
//! inputs without ties both agree (the tests check it).
//!
//! # ReLU at zero
//! [`bias_relu`]'s backward passes the gradient where the output is `> 0`; the stock ReLU where
//! the input is `≥ 0`. They differ only on exact zeros of the pre-activation.
//!
//! Inner loops are branch-free over channels and run on the calling thread: at these sizes
//! (≤ 2048 × 16 × 64) a hand-off to a worker pool costs more than the work.

use std::sync::OnceLock;

use candle_core::{CpuStorage, CustomOp1, CustomOp2, CustomOp3, Layout, Shape, Tensor};

/// Which implementation of the hot spots a model runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Kernels {
    /// Stock candle compositions (kept to measure the ops against, and as their reference).
    Stock,
    /// The custom ops of this module.
    #[default]
    Fused,
}

fn contiguous_f32<'a>(
    s: &'a CpuStorage,
    l: &Layout,
    op: &str,
    what: &str,
) -> candle_core::Result<&'a [f32]> {
    let Some((start, end)) = l.contiguous_offsets() else {
        candle_core::bail!("{op}: {what} must be contiguous");
    };
    Ok(&s.as_slice::<f32>()?[start..end])
}

fn contiguous_u32<'a>(
    s: &'a CpuStorage,
    l: &Layout,
    op: &str,
    what: &str,
) -> candle_core::Result<&'a [u32]> {
    let Some((start, end)) = l.contiguous_offsets() else {
        candle_core::bail!("{op}: {what} must be contiguous");
    };
    Ok(&s.as_slice::<u32>()?[start..end])
}

fn dims2(l: &Layout, op: &str, what: &str) -> candle_core::Result<(usize, usize)> {
    match l.dims() {
        [a, b] => Ok((*a, *b)),
        d => candle_core::bail!("{op}: {what} must be 2-D, got {d:?}"),
    }
}

/// Checks the `[N, k]` index array against `rows` source rows.
fn check_indices(idx: &[u32], rows: usize, op: &str) -> candle_core::Result<()> {
    if let Some(bad) = idx.iter().find(|&&j| j as usize >= rows) {
        candle_core::bail!("{op}: index {bad} out of range for {rows} rows");
    }
    Ok(())
}

/// `out[i, c] = max_j src[idx[i, j], c]`: the max over each point's neighbours.
///
/// `src`: `[S, C]` f32; `idx`: `[N, k]` u32 (each `< S`, `k ≥ 1`). Returns `[N, C]`. The gradient
/// reaches `src` at the first maximum of each `(i, c)`; `idx` gets none. With `for_backward`
/// (and `src` in a gradient graph) the forward pass records the winning rows (`N·C` u32), so
/// the backward pass is a single scatter; inference passes `false` and skips that work.
pub fn gather_max(src: &Tensor, idx: &Tensor, for_backward: bool) -> candle_core::Result<Tensor> {
    let op = GatherMax {
        record: for_backward && src.track_op(),
        winners: OnceLock::new(),
    };
    src.contiguous()?.apply_op2(&idx.contiguous()?, op)
}

/// Largest row count whose indices f32 holds exactly (2^24).
const MAX_EXACT_F32_INDEX: usize = 1 << 24;

struct GatherMax {
    record: bool,
    /// Per output element, the source row of its first maximum (set by a recording forward).
    winners: OnceLock<Vec<u32>>,
}

impl CustomOp2 for GatherMax {
    fn name(&self) -> &'static str {
        "gather-max"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let op = self.name();
        let (rows, c) = dims2(l1, op, "src")?;
        let (n, k) = dims2(l2, op, "idx")?;
        if k == 0 {
            candle_core::bail!("{op}: idx needs at least one column");
        }
        let src = contiguous_f32(s1, l1, op, "src")?;
        let idx = contiguous_u32(s2, l2, op, "idx")?;
        check_indices(idx, rows, op)?;
        let mut out = vec![0f32; n * c];
        if self.record {
            if rows > MAX_EXACT_F32_INDEX {
                candle_core::bail!("{op}: {rows} source rows, at most {MAX_EXACT_F32_INDEX}");
            }
            let mut winners = vec![0u32; n * c];
            // The winning row is carried as f32 (exact below 2^24) so both selects of the
            // inner loop have one lane type and it vectorises.
            let mut winner_f = vec![0f32; c];
            for ((o, w), row) in out
                .chunks_exact_mut(c.max(1))
                .zip(winners.chunks_exact_mut(c.max(1)))
                .zip(idx.chunks_exact(k))
            {
                let first = row[0] as usize * c;
                let best = &mut o[..c];
                let win = &mut winner_f[..c];
                best.copy_from_slice(&src[first..first + c]);
                win.fill(row[0] as f32);
                for &j in &row[1..] {
                    let s = &src[j as usize * c..j as usize * c + c];
                    max_with_winner(best, win, s, j as f32);
                }
                for (w, &f) in w.iter_mut().zip(win.iter()) {
                    *w = f as u32;
                }
            }
            // A second forward of the same op instance cannot happen (candle runs each once).
            let _ = self.winners.set(winners);
        } else {
            for (o, row) in out.chunks_exact_mut(c.max(1)).zip(idx.chunks_exact(k)) {
                let first = row[0] as usize * c;
                o.copy_from_slice(&src[first..first + c]);
                for &j in &row[1..] {
                    let s = &src[j as usize * c..j as usize * c + c];
                    for (a, &b) in o.iter_mut().zip(s) {
                        *a = if b > *a { b } else { *a };
                    }
                }
            }
        }
        Ok((CpuStorage::F32(out), Shape::from((n, c))))
    }

    fn bwd(
        &self,
        src: &Tensor,
        _idx: &Tensor,
        _res: &Tensor,
        grad_res: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        let Some(winners) = self.winners.get() else {
            candle_core::bail!(
                "gather-max: backward of a forward that recorded no winners (a model loaded for \
                 inference: train one built with gradients, `Model::with_gradients(true)`)"
            );
        };
        let grad = grad_res.contiguous()?.apply_op1_no_bwd(&ScatterToWinners {
            winners,
            rows: src.dim(0)?,
        })?;
        Ok((Some(grad), None))
    }
}

/// `best = max(best, s)` elementwise, and `win = jf` where `s` was strictly larger. On x86-64
/// with SSE2 intrinsics (part of the baseline target): LLVM leaves the plain loop scalar, as
/// the two selects share one mask.
#[inline(always)]
fn max_with_winner(best: &mut [f32], win: &mut [f32], s: &[f32], jf: f32) {
    let n = best.len().min(win.len()).min(s.len());
    let mut done = 0;
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{
            _mm_and_ps, _mm_andnot_ps, _mm_cmpgt_ps, _mm_loadu_ps, _mm_or_ps, _mm_set1_ps,
            _mm_storeu_ps,
        };
        const LANES: usize = 4;
        // SAFETY: SSE2 is part of the x86-64 baseline; every load and store covers
        // `done..done + 4 ≤ n`, within all three slices.
        unsafe {
            let j = _mm_set1_ps(jf);
            while done + LANES <= n {
                let b = _mm_loadu_ps(best.as_ptr().add(done));
                let v = _mm_loadu_ps(s.as_ptr().add(done));
                let w = _mm_loadu_ps(win.as_ptr().add(done));
                let gt = _mm_cmpgt_ps(v, b);
                _mm_storeu_ps(
                    best.as_mut_ptr().add(done),
                    _mm_or_ps(_mm_and_ps(gt, v), _mm_andnot_ps(gt, b)),
                );
                _mm_storeu_ps(
                    win.as_mut_ptr().add(done),
                    _mm_or_ps(_mm_and_ps(gt, j), _mm_andnot_ps(gt, w)),
                );
                done += LANES;
            }
        }
    }
    for ch in done..n {
        if s[ch] > best[ch] {
            best[ch] = s[ch];
            win[ch] = jf;
        }
    }
}

/// Backward of [`GatherMax`]: `grad_out [N, C] → grad_src [rows, C]`, each element added at
/// the row of its recorded winner (in output order: deterministic).
struct ScatterToWinners<'a> {
    winners: &'a [u32],
    rows: usize,
}

impl CustomOp1 for ScatterToWinners<'_> {
    fn name(&self) -> &'static str {
        "gather-max-grad"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let op = self.name();
        let (n, c) = dims2(l, op, "grad")?;
        if self.winners.len() != n * c {
            candle_core::bail!(
                "{op}: {} winners for a [{n}, {c}] gradient",
                self.winners.len()
            );
        }
        let grad = contiguous_f32(s, l, op, "grad")?;
        let mut out = vec![0f32; self.rows * c];
        for (g, w) in grad
            .chunks_exact(c.max(1))
            .zip(self.winners.chunks_exact(c.max(1)))
        {
            for (ch, (&gv, &r)) in g.iter().zip(w).enumerate() {
                out[r as usize * c + ch] += gv;
            }
        }
        Ok((CpuStorage::F32(out), Shape::from((self.rows, c))))
    }
}

/// `out[0, c] = max_r x[r, c]`: the global max-pool of a `[R, C]` tensor (`R ≥ 1`) as `[1, C]`.
/// The gradient reaches the first maximum of each column.
pub fn column_max(x: &Tensor) -> candle_core::Result<Tensor> {
    x.contiguous()?.apply_op1(ColumnMax)
}

struct ColumnMax;

impl CustomOp1 for ColumnMax {
    fn name(&self) -> &'static str {
        "column-max"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let op = self.name();
        let (r, c) = dims2(l, op, "x")?;
        if r == 0 {
            candle_core::bail!("{op}: x has no rows");
        }
        let x = contiguous_f32(s, l, op, "x")?;
        let mut out = x[..c].to_vec();
        for row in x.chunks_exact(c.max(1)).skip(1) {
            for (a, &b) in out.iter_mut().zip(row) {
                *a = if b > *a { b } else { *a };
            }
        }
        Ok((CpuStorage::F32(out), Shape::from((1, c))))
    }

    fn bwd(
        &self,
        x: &Tensor,
        res: &Tensor,
        grad_res: &Tensor,
    ) -> candle_core::Result<Option<Tensor>> {
        Ok(Some(x.apply_op3_no_bwd(
            res,
            &grad_res.contiguous()?,
            &ColumnMaxGrad,
        )?))
    }
}

/// Backward of [`ColumnMax`]: `(x, max, grad_out) → grad_x`, the gradient at the first row that
/// holds each column's maximum.
struct ColumnMaxGrad;

impl CustomOp3 for ColumnMaxGrad {
    fn name(&self) -> &'static str {
        "column-max-grad"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let op = self.name();
        let (r, c) = dims2(l1, op, "x")?;
        if dims2(l2, op, "max")? != (1, c) || dims2(l3, op, "grad")? != (1, c) {
            candle_core::bail!("{op}: max and grad must be [1, {c}]");
        }
        let x = contiguous_f32(s1, l1, op, "x")?;
        let max = contiguous_f32(s2, l2, op, "max")?;
        let grad = contiguous_f32(s3, l3, op, "grad")?;
        let mut out = vec![0f32; r * c];
        let mut found = vec![false; c];
        for (row, o) in x.chunks_exact(c.max(1)).zip(out.chunks_exact_mut(c.max(1))) {
            for ch in 0..c {
                let hit = !found[ch] && row[ch] == max[ch];
                o[ch] = if hit { grad[ch] } else { 0.0 };
                found[ch] |= hit;
            }
            if found.iter().all(|&f| f) {
                break;
            }
        }
        Ok((CpuStorage::F32(out), Shape::from((r, c))))
    }
}

/// `x + bias` broadcast over rows: `x` `[R, C]`, `bias` `[C]`. The bias gradient is a column
/// sum computed in one pass.
pub fn bias_add(x: &Tensor, bias: &Tensor) -> candle_core::Result<Tensor> {
    x.contiguous()?
        .apply_op2(&bias.contiguous()?, BiasAct { relu: false })
}

/// `relu(x + bias)` broadcast over rows: `x` `[R, C]`, `bias` `[C]`. One pass forward, one
/// pass backward (mask, input gradient and bias gradient together).
pub fn bias_relu(x: &Tensor, bias: &Tensor) -> candle_core::Result<Tensor> {
    x.contiguous()?
        .apply_op2(&bias.contiguous()?, BiasAct { relu: true })
}

struct BiasAct {
    relu: bool,
}

impl CustomOp2 for BiasAct {
    fn name(&self) -> &'static str {
        if self.relu { "bias-relu" } else { "bias-add" }
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let op = self.name();
        let (r, c) = dims2(l1, op, "x")?;
        if l2.dims() != [c] {
            candle_core::bail!("{op}: bias must be [{c}], got {:?}", l2.dims());
        }
        let x = contiguous_f32(s1, l1, op, "x")?;
        let b = contiguous_f32(s2, l2, op, "bias")?;
        let mut out = x.to_vec();
        for row in out.chunks_exact_mut(c.max(1)) {
            for (v, &bv) in row.iter_mut().zip(b) {
                let s = *v + bv;
                *v = if self.relu && s <= 0.0 { 0.0 } else { s };
            }
        }
        Ok((CpuStorage::F32(out), Shape::from((r, c))))
    }

    fn bwd(
        &self,
        _x: &Tensor,
        _bias: &Tensor,
        res: &Tensor,
        grad_res: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        let grad = grad_res.contiguous()?;
        let grad_x = if self.relu {
            grad.apply_op2_no_bwd(res, &ReluMask)?
        } else {
            grad
        };
        let grad_b = grad_x.apply_op1_no_bwd(&ColumnSum)?;
        Ok((Some(grad_x), Some(grad_b)))
    }
}

/// `(grad, out) → grad · [out > 0]`.
struct ReluMask;

impl CustomOp2 for ReluMask {
    fn name(&self) -> &'static str {
        "relu-mask"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let op = self.name();
        if l1.dims() != l2.dims() {
            candle_core::bail!("{op}: grad {:?} vs out {:?}", l1.dims(), l2.dims());
        }
        let g = contiguous_f32(s1, l1, op, "grad")?;
        let o = contiguous_f32(s2, l2, op, "out")?;
        let out: Vec<f32> = g
            .iter()
            .zip(o)
            .map(|(&g, &o)| if o > 0.0 { g } else { 0.0 })
            .collect();
        Ok((CpuStorage::F32(out), l1.shape().clone()))
    }
}

/// `relu((x + bias) + extra)`: `x` `[R, C]`, `bias` `[C]`, `extra` `[R, C]` or `[1, C]`
/// (broadcast over rows). The additions run in the order of the stock composition
/// (`Linear` + `add`/`broadcast_add` + `relu`), so the values are bit-identical to it; one pass
/// forward and one backward (mask, then the gradients of all three inputs).
pub fn bias_add_relu(x: &Tensor, bias: &Tensor, extra: &Tensor) -> candle_core::Result<Tensor> {
    x.contiguous()?
        .apply_op3(&bias.contiguous()?, &extra.contiguous()?, BiasExtraRelu)
}

struct BiasExtraRelu;

impl CustomOp3 for BiasExtraRelu {
    fn name(&self) -> &'static str {
        "bias-add-relu"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let op = self.name();
        let (r, c) = dims2(l1, op, "x")?;
        let (er, ec) = dims2(l3, op, "extra")?;
        if l2.dims() != [c] || ec != c || (er != r && er != 1) {
            candle_core::bail!(
                "{op}: bias must be [{c}] and extra [{r}, {c}] or [1, {c}], got {:?} and {:?}",
                l2.dims(),
                l3.dims()
            );
        }
        let x = contiguous_f32(s1, l1, op, "x")?;
        let b = contiguous_f32(s2, l2, op, "bias")?;
        let e = contiguous_f32(s3, l3, op, "extra")?;
        let mut out = x.to_vec();
        for (i, row) in out.chunks_exact_mut(c.max(1)).enumerate() {
            let e_row = if er == 1 {
                &e[..c]
            } else {
                &e[i * c..i * c + c]
            };
            for ((v, &bv), &ev) in row.iter_mut().zip(b).zip(e_row) {
                let s = (*v + bv) + ev;
                *v = if s <= 0.0 { 0.0 } else { s };
            }
        }
        Ok((CpuStorage::F32(out), Shape::from((r, c))))
    }

    fn bwd(
        &self,
        _x: &Tensor,
        _bias: &Tensor,
        extra: &Tensor,
        res: &Tensor,
        grad_res: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let grad_x = grad_res.contiguous()?.apply_op2_no_bwd(res, &ReluMask)?;
        let grad_b = grad_x.apply_op1_no_bwd(&ColumnSum)?;
        let grad_e = if extra.dims() == grad_x.dims() {
            grad_x.clone()
        } else {
            grad_b.reshape(extra.dims())?
        };
        Ok((Some(grad_x), Some(grad_b), Some(grad_e)))
    }
}

/// `[R, C] → [C]`, the sum over rows (row order fixed: deterministic).
struct ColumnSum;

impl CustomOp1 for ColumnSum {
    fn name(&self) -> &'static str {
        "column-sum"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let op = self.name();
        let (_, c) = dims2(l, op, "x")?;
        let x = contiguous_f32(s, l, op, "x")?;
        let mut out = vec![0f32; c];
        for row in x.chunks_exact(c.max(1)) {
            for (a, &b) in out.iter_mut().zip(row) {
                *a += b;
            }
        }
        Ok((CpuStorage::F32(out), Shape::from(c)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::SplitMix64;
    use candle_core::{Device, Var};

    fn random(rng: &mut SplitMix64, rows: usize, cols: usize, quantum: Option<f64>) -> Tensor {
        let v: Vec<f32> = (0..rows * cols)
            .map(|_| {
                let x = rng.uniform(-1.0, 1.0);
                // Coarse values make ties common.
                quantum.map_or(x, |q| (x / q).round() * q) as f32
            })
            .collect();
        Tensor::from_vec(v, (rows, cols), &Device::Cpu).expect("tensor")
    }

    fn indices(rng: &mut SplitMix64, n: usize, k: usize, rows: usize, distinct: bool) -> Tensor {
        let mut v = Vec::with_capacity(n * k);
        for _ in 0..n {
            let mut row: Vec<u32> = Vec::with_capacity(k);
            while row.len() < k {
                let j = rng.below(rows) as u32;
                if !distinct || !row.contains(&j) {
                    row.push(j);
                }
            }
            v.extend(row);
        }
        Tensor::from_vec(v, (n, k), &Device::Cpu).expect("idx")
    }

    fn to_vec(t: &Tensor) -> Vec<f32> {
        t.flatten_all()
            .and_then(|t| t.to_vec1::<f32>())
            .expect("vec")
    }

    fn assert_close(a: &[f32], b: &[f32], tol: f32, what: &str) {
        assert_eq!(a.len(), b.len(), "{what}: lengths");
        let worst = a
            .iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0f32, f32::max);
        assert!(worst <= tol, "{what}: max abs difference {worst} > {tol}");
    }

    fn stock_gather_max(src: &Tensor, idx: &Tensor) -> Tensor {
        let (n, k) = idx.dims2().expect("idx");
        let c = src.dim(1).expect("c");
        src.index_select(&idx.flatten_all().expect("flat"), 0)
            .and_then(|g| g.reshape((n, k, c)))
            .and_then(|g| g.max(1))
            .expect("stock")
    }

    /// Reference gradient with the first-maximum rule, by plain loops.
    fn first_max_grad(src: &[f32], idx: &[u32], grad: &[f32], rows: usize, k: usize) -> Vec<f32> {
        let c = src.len() / rows;
        let mut out = vec![0f32; rows * c];
        for (i, row) in idx.chunks(k).enumerate() {
            for ch in 0..c {
                let mut best = row[0] as usize;
                for &j in row {
                    if src[j as usize * c + ch] > src[best * c + ch] {
                        best = j as usize;
                    }
                }
                out[best * c + ch] += grad[i * c + ch];
            }
        }
        out
    }

    #[test]
    fn gather_max_matches_the_stock_composition_without_ties() {
        let mut rng = SplitMix64::new(1);
        for &(rows, n, k, c) in &[
            (50, 50, 8, 16),
            (300, 200, 16, 64),
            (7, 3, 1, 5),
            (40, 30, 6, 7),
        ] {
            let src = Var::from_tensor(&random(&mut rng, rows, c, None)).expect("var");
            let idx = indices(&mut rng, n, k, rows, true);
            let w = random(&mut rng, n, c, None); // a loss Σ w·out gives a random upstream grad
            let fused = gather_max(src.as_tensor(), &idx, true).expect("fused");
            let stock = stock_gather_max(src.as_tensor(), &idx);
            assert_eq!(
                to_vec(&fused),
                to_vec(&stock),
                "values, shape {rows}x{c} k={k}"
            );
            // Without a gradient graph (inference) the op records nothing and agrees.
            let plain = src.as_tensor().detach();
            assert!(!plain.track_op());
            let inference = gather_max(&plain, &idx, true).expect("inference");
            let no_record = gather_max(src.as_tensor(), &idx, false).expect("no record");
            assert_eq!(
                to_vec(&no_record),
                to_vec(&stock),
                "values without recording"
            );
            assert_eq!(to_vec(&inference), to_vec(&stock), "inference values");
            let gf = fused.mul(&w).and_then(|t| t.sum_all()).expect("loss");
            let gs = stock.mul(&w).and_then(|t| t.sum_all()).expect("loss");
            let (gf, gs) = (
                gf.backward()
                    .expect("bwd")
                    .get(&src)
                    .cloned()
                    .expect("grad"),
                gs.backward()
                    .expect("bwd")
                    .get(&src)
                    .cloned()
                    .expect("grad"),
            );
            assert_close(&to_vec(&gf), &to_vec(&gs), 1e-5, "gradients");
        }
    }

    #[test]
    fn gather_max_with_ties_gives_the_gradient_to_the_first_maximum() {
        let mut rng = SplitMix64::new(2);
        let (rows, n, k, c) = (40, 60, 12, 10); // 10: two SIMD blocks and a scalar tail
        // Values on a 0.5 grid and repeated indices: most maxima are tied.
        let src_t = random(&mut rng, rows, c, Some(0.5));
        let src = Var::from_tensor(&src_t).expect("var");
        let idx = indices(&mut rng, n, k, rows, false);
        let w = random(&mut rng, n, c, None);
        let fused = gather_max(src.as_tensor(), &idx, true).expect("fused");
        let stock = stock_gather_max(src.as_tensor(), &idx);
        assert_eq!(to_vec(&fused), to_vec(&stock), "values");
        let grads = fused
            .mul(&w)
            .and_then(|t| t.sum_all())
            .and_then(|l| l.backward())
            .expect("bwd");
        let got = to_vec(grads.get(&src).expect("grad"));
        let idx_v: Vec<u32> = idx.flatten_all().and_then(|t| t.to_vec1()).expect("idx");
        let want = first_max_grad(&to_vec(&src_t), &idx_v, &to_vec(&w), rows, k);
        assert_close(&got, &want, 1e-5, "first-maximum gradient");
        // The gradient's total equals the upstream total (stock's would be larger with ties).
        let (total, upstream): (f32, f32) = (got.iter().sum(), to_vec(&w).iter().sum());
        assert!((total - upstream).abs() < 1e-3, "{total} vs {upstream}");
        let stock_total: f32 = to_vec(
            stock
                .mul(&w)
                .and_then(|t| t.sum_all())
                .and_then(|l| l.backward())
                .expect("bwd")
                .get(&src)
                .expect("grad"),
        )
        .iter()
        .map(|v| v.abs())
        .sum();
        let abs_total: f32 = got.iter().map(|v| v.abs()).sum();
        assert!(
            stock_total > abs_total * 1.2,
            "ties should inflate the stock gradient: {stock_total} vs {abs_total}"
        );
    }

    #[test]
    fn gather_max_rejects_bad_indices_and_shapes() {
        let src = Tensor::zeros((4, 3), candle_core::DType::F32, &Device::Cpu).expect("src");
        let bad = Tensor::from_vec(vec![0u32, 4], (1, 2), &Device::Cpu).expect("idx");
        let err = gather_max(&src, &bad, false)
            .expect_err("out of range")
            .to_string();
        assert!(err.contains("index 4 out of range for 4 rows"), "{err}");
        let flat = Tensor::from_vec(vec![0u32, 1], 2, &Device::Cpu).expect("idx");
        let err = gather_max(&src, &flat, false).expect_err("1-D").to_string();
        assert!(err.contains("idx must be 2-D"), "{err}");
    }

    #[test]
    fn recording_gather_max_takes_at_most_2_pow_24_source_rows() {
        // The winners travel as f32, exact up to 2^24: one row more is refused, not rounded.
        let idx = Tensor::from_vec(vec![0u32], (1, 1), &Device::Cpu).expect("idx");
        for (rows, ok) in [
            (MAX_EXACT_F32_INDEX, true),
            (MAX_EXACT_F32_INDEX + 1, false),
        ] {
            let src = Var::zeros((rows, 1), candle_core::DType::F32, &Device::Cpu).expect("src");
            let out = gather_max(src.as_tensor(), &idx, true);
            assert_eq!(out.is_ok(), ok, "{rows} rows");
            if let Err(e) = out {
                assert!(e.to_string().contains("at most 16777216"), "{e}");
            }
            // Without recording any row count works.
            assert!(gather_max(src.as_tensor(), &idx, false).is_ok());
        }
    }

    #[test]
    fn column_max_grad_rejects_mis_shaped_max_or_gradient() {
        let dev = Device::Cpu;
        let x = Tensor::zeros((4, 3), candle_core::DType::F32, &dev).expect("x");
        let good = Tensor::zeros((1, 3), candle_core::DType::F32, &dev).expect("good");
        let bad = Tensor::zeros((1, 2), candle_core::DType::F32, &dev).expect("bad");
        assert!(x.apply_op3_no_bwd(&good, &good, &ColumnMaxGrad).is_ok());
        for (max, grad) in [(&bad, &good), (&good, &bad)] {
            let err = x
                .apply_op3_no_bwd(max, grad, &ColumnMaxGrad)
                .expect_err("shape")
                .to_string();
            assert!(err.contains("max and grad must be [1, 3]"), "{err}");
        }
    }

    #[test]
    fn column_max_matches_max_keepdim_and_breaks_ties_first() {
        let mut rng = SplitMix64::new(3);
        for quantum in [None, Some(0.5)] {
            let x_t = random(&mut rng, 257, 33, quantum);
            let x = Var::from_tensor(&x_t).expect("var");
            let w = random(&mut rng, 1, 33, None);
            let fused = column_max(x.as_tensor()).expect("fused");
            let stock = x.as_tensor().max_keepdim(0).expect("stock");
            assert_eq!(to_vec(&fused), to_vec(&stock), "values");
            let g = |t: &Tensor| {
                to_vec(
                    t.mul(&w)
                        .and_then(|t| t.sum_all())
                        .and_then(|l| l.backward())
                        .expect("bwd")
                        .get(&x)
                        .expect("grad"),
                )
            };
            let (gf, gs) = (g(&fused), g(&stock));
            // Reference: each column's gradient at its first maximum.
            let xv = to_vec(&x_t);
            let wv = to_vec(&w);
            let mut want = vec![0f32; xv.len()];
            for ch in 0..33 {
                let mut best = 0;
                for r in 0..257 {
                    if xv[r * 33 + ch] > xv[best * 33 + ch] {
                        best = r;
                    }
                }
                want[best * 33 + ch] = wv[ch];
            }
            assert_close(&gf, &want, 0.0, "first-maximum gradient");
            if quantum.is_none() {
                assert_close(&gf, &gs, 0.0, "same as stock without ties");
            }
        }
    }

    #[test]
    fn bias_ops_match_the_stock_composition() {
        let mut rng = SplitMix64::new(4);
        let x = Var::from_tensor(&random(&mut rng, 301, 24, None)).expect("x");
        let b_t = random(&mut rng, 1, 24, None).squeeze(0).expect("b");
        let b = Var::from_tensor(&b_t).expect("b");
        let w = random(&mut rng, 301, 24, None);
        for relu in [false, true] {
            let fused = if relu {
                bias_relu(x.as_tensor(), b.as_tensor())
            } else {
                bias_add(x.as_tensor(), b.as_tensor())
            }
            .expect("fused");
            let sum = x.as_tensor().broadcast_add(b.as_tensor()).expect("add");
            let stock = if relu { sum.relu().expect("relu") } else { sum };
            assert_close(&to_vec(&fused), &to_vec(&stock), 0.0, "values");
            let grads = |t: &Tensor| {
                let g = t
                    .mul(&w)
                    .and_then(|t| t.sum_all())
                    .and_then(|l| l.backward())
                    .expect("bwd");
                (
                    to_vec(g.get(&x).expect("gx")),
                    to_vec(g.get(&b).expect("gb")),
                )
            };
            let ((fx, fb), (sx, sb)) = (grads(&fused), grads(&stock));
            assert_close(&fx, &sx, 0.0, "input gradient");
            assert_close(&fb, &sb, 1e-4, "bias gradient");
        }
        // With a full and a broadcast extra term, against the stock composition.
        for rows in [301, 1] {
            let e = Var::from_tensor(&random(&mut rng, rows, 24, None)).expect("e");
            let fused = bias_add_relu(x.as_tensor(), b.as_tensor(), e.as_tensor()).expect("fused");
            let stock = x
                .as_tensor()
                .broadcast_add(b.as_tensor())
                .and_then(|t| t.broadcast_add(e.as_tensor()))
                .and_then(|t| t.relu())
                .expect("stock");
            assert_close(&to_vec(&fused), &to_vec(&stock), 0.0, "values with extra");
            let grads = |t: &Tensor| {
                let g = t
                    .mul(&w)
                    .and_then(|t| t.sum_all())
                    .and_then(|l| l.backward())
                    .expect("bwd");
                [&x, &b, &e].map(|v| to_vec(g.get(v).expect("grad")))
            };
            let (gf, gs) = (grads(&fused), grads(&stock));
            for (name, (f, s)) in ["x", "bias", "extra"].iter().zip(gf.iter().zip(&gs)) {
                assert_close(
                    f,
                    s,
                    1e-4,
                    &format!("gradient of {name}, extra rows {rows}"),
                );
            }
        }
        let bad = Tensor::zeros(5, candle_core::DType::F32, &Device::Cpu).expect("bad");
        let err = bias_add(x.as_tensor(), &bad)
            .expect_err("shape")
            .to_string();
        assert!(err.contains("bias must be [24]"), "{err}");
    }
}
