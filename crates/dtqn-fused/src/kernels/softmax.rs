//! The exponential without libm, and the causal softmax of the attention on transposed,
//! vector-padded blocks, with its backward pass.

use super::*;

/// `e^x` for `f32` without a libm call, so that loops over it vectorise: Cody–Waite range
/// reduction and Cephes' degree-6 polynomial (about 1 ulp on the range softmax uses).
#[inline(always)]
pub fn exp(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const MAGIC: f32 = 12_582_912.0; // 1.5 · 2²³: adding it rounds to the nearest integer
    let x = x.clamp(-87.0, 88.0);
    let t = x * LOG2E + MAGIC;
    let n = t - MAGIC;
    // The integer n sits in t's low mantissa bits: no float-to-int conversion (whose
    // saturating semantics would keep the loop scalar).
    let ni = t.to_bits().wrapping_sub(MAGIC.to_bits()) as i32;
    let r = x - n * 0.693_359_4 - n * -2.121_944_4e-4;
    let mut p = 1.987_569_1e-4f32;
    p = p * r + 1.398_2e-3;
    p = p * r + 8.333_452e-3;
    p = p * r + 4.166_579_6e-2;
    p = p * r + 0.166_666_65;
    p = p * r + 0.5;
    let y = p * r * r + r + 1.0;
    y * f32::from_bits((ni.wrapping_add(127) << 23) as u32)
}

/// The row stride of a transposed attention block: `l` rounded up to 16 floats, so that every
/// loop of the softmax runs on whole vectors.
pub fn padded(l: usize) -> usize {
    l.div_ceil(16) * 16
}

/// Lanes of the softmax's work loops: the block's rows are padded to 16 floats, but its loops
/// run on groups of 8 (one AVX2 vector) up to `l` rounded up to 8, so that fewer masked lanes
/// are computed; the columns after that are zeroed. Each lane's arithmetic, and the order of
/// its sums over keys, does not depend on the group width.
const LANES: usize = 16;

/// The columns the softmax loops touch: `l` rounded up to [`LANES`].
fn worked(l: usize) -> usize {
    l.div_ceil(LANES) * LANES
}

multiversion! {
    /// Causal softmax of a transposed score block in place: `st[j·lp + i]` (`lp = padded(l)`,
    /// `i, j < l`) is the score of query `i` for key `j`, scaled by `scale` (> 0) first. Query
    /// `i` attends to keys `j ≤ i`; every other entry of the block, padding columns included,
    /// becomes 0. On the transpose the reductions over keys run down columns: every loop is a
    /// contiguous, branch-free pass over whole vectors.
    pub fn causal_softmax_t(st: &mut [f32], l: usize, scale: f32) {
        let (lp, lw) = (padded(l), worked(l));
        // Lane indices in 32 bits, so that a group's mask is one vector compare.
        let l32 = l as u32;

        let mut m = vec![f32::NEG_INFINITY; lw];
        for j in 0..l {
            let (start, j32) = (j / LANES * LANES, j as u32);
            let row = &st[j * lp + start..j * lp + lw];
            for (c, (mc, rc)) in m[start..].chunks_exact_mut(LANES).zip(row.chunks_exact(LANES)).enumerate() {
                let base = (start + LANES * c) as u32;
                for t in 0..LANES {
                    let i = base + t as u32;
                    let v = if i >= j32 && i < l32 { rc[t] } else { f32::NEG_INFINITY };
                    // Not `f32::max`, whose NaN rule keeps the loop scalar (scores are finite).
                    mc[t] = if v > mc[t] { v } else { mc[t] };
                }
            }
        }
        for v in m.iter_mut() {
            *v *= scale;
        }
        let mut sum = vec![0.0f32; lw];
        for j in 0..l {
            let (start, j32) = (j / LANES * LANES, j as u32);
            let row = &mut st[j * lp..(j + 1) * lp];
            row[..start].fill(0.0);
            row[lw..].fill(0.0);
            let chunks = row[start..lw].chunks_exact_mut(LANES).zip(m[start..].chunks_exact(LANES));
            for (c, ((rc, mc), sc)) in chunks.zip(sum[start..].chunks_exact_mut(LANES)).enumerate() {
                let base = (start + LANES * c) as u32;
                for t in 0..LANES {
                    let i = base + t as u32;
                    let e = exp(rc[t] * scale - mc[t]);
                    let e = if i >= j32 && i < l32 { e } else { 0.0 };
                    rc[t] = e;
                    sc[t] += e;
                }
            }
        }
        for v in sum.iter_mut() {
            *v = if *v > 0.0 { 1.0 / *v } else { 0.0 };
        }
        for j in 0..l {
            let start = j / LANES * LANES;
            let row = &mut st[j * lp + start..j * lp + lw];
            for (v, s) in row.iter_mut().zip(&sum[start..]) {
                *v *= s;
            }
        }
    }
}

multiversion! {
    /// Backward of [`causal_softmax_t`] in place on the transposed gradient `dpt` (same layout)
    /// given the transposed probabilities `pt`: `ds = p ⊙ (dp − Σ_j p_j dp_j)` per query
    /// (column). Entries outside the causal block become 0.
    pub fn causal_softmax_t_backward(dpt: &mut [f32], pt: &[f32], l: usize) {
        let (lp, lw) = (padded(l), worked(l));
        // Lane indices in 32 bits, so that a group's mask is one vector compare.
        let l32 = l as u32;
        let mut dot = vec![0.0f32; lw];
        for j in 0..l {
            let (start, j32) = (j / LANES * LANES, j as u32);
            let (g, p) = (&dpt[j * lp + start..j * lp + lw], &pt[j * lp + start..j * lp + lw]);
            // p is 0 outside the block, so masked lanes add nothing (garbage in g is finite
            // products of finite values, or multiplied by an exact 0 below).
            for (c, ((dc, gc), pc)) in
                dot[start..].chunks_exact_mut(LANES).zip(g.chunks_exact(LANES)).zip(p.chunks_exact(LANES)).enumerate()
            {
                let base = (start + LANES * c) as u32;
                for t in 0..LANES {
                    let i = base + t as u32;
                    dc[t] += if i >= j32 && i < l32 { gc[t] * pc[t] } else { 0.0 };
                }
            }
        }
        for j in 0..l {
            let (start, j32) = (j / LANES * LANES, j as u32);
            let row = &mut dpt[j * lp..(j + 1) * lp];
            row[..start].fill(0.0);
            row[lw..].fill(0.0);
            let p = &pt[j * lp + start..j * lp + lw];
            for (c, ((gc, pc), dc)) in
                row[start..lw].chunks_exact_mut(LANES).zip(p.chunks_exact(LANES)).zip(dot[start..].chunks_exact(LANES)).enumerate()
            {
                let base = (start + LANES * c) as u32;
                for t in 0..LANES {
                    let i = base + t as u32;
                    let v = pc[t] * (gc[t] - dc[t]);
                    gc[t] = if i >= j32 && i < l32 { v } else { 0.0 };
                }
            }
        }
    }
}
