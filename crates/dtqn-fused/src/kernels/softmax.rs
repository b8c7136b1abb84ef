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

/// Causal softmax of a transposed score block in place: `st[j·lp + i]` (`lp = padded(l)`,
/// `i, j < l`) is the score of query `i` for key `j`, scaled by `scale` (> 0) first. Query `i`
/// attends to keys `j ≤ i`; every other entry of the block, padding columns included, becomes
/// 0. On the transpose the reductions over keys run down columns, so every loop is a contiguous,
/// branch-free pass over whole vectors.
///
/// With AVX2 the hand-vectorised form runs (groups of 8 columns, so that fewer masked lanes
/// are computed than with the portable form's 16); both do the same operations on every entry
/// in the same order, so they agree to the bit (tested).
pub fn causal_softmax_t(st: &mut [f32], l: usize, scale: f32) {
    assert!(st.len() >= l * padded(l), "score block too short");
    #[cfg(target_arch = "x86_64")]
    if simd_level() >= 1 {
        // SAFETY: AVX2 and FMA were detected; the block's length was checked.
        return unsafe { avx2::softmax(st, l, scale) };
    }
    portable_softmax(st, l, scale);
}

/// Backward of [`causal_softmax_t`] in place on the transposed gradient `dpt` (same layout)
/// given the transposed probabilities `pt`: `ds = p ⊙ (dp − Σ_j p_j dp_j)` per query (column).
/// Entries outside the causal block become 0. AVX2 as in the forward.
pub fn causal_softmax_t_backward(dpt: &mut [f32], pt: &[f32], l: usize) {
    assert!(dpt.len() >= l * padded(l) && pt.len() >= l * padded(l), "block too short");
    #[cfg(target_arch = "x86_64")]
    if simd_level() >= 1 {
        // SAFETY: as in `causal_softmax_t`.
        return unsafe { avx2::softmax_backward(dpt, pt, l) };
    }
    portable_softmax_backward(dpt, pt, l);
}

/// [`causal_softmax_t`] in plain Rust: groups of 16 columns, which the compiler vectorises.
fn portable_softmax(st: &mut [f32], l: usize, scale: f32) {
    let lp = padded(l);
    // Lane indices in 32 bits, so that a group's mask is one vector compare.
    let l32 = l as u32;
    let mut m = vec![f32::NEG_INFINITY; lp];
    for j in 0..l {
        let (start, j32) = (j / 16 * 16, j as u32);
        let row = &st[j * lp + start..(j + 1) * lp];
        for (c, (mc, rc)) in m[start..].chunks_exact_mut(16).zip(row.chunks_exact(16)).enumerate() {
            let base = (start + 16 * c) as u32;
            for t in 0..16 {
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
    let mut sum = vec![0.0f32; lp];
    for j in 0..l {
        let (start, j32) = (j / 16 * 16, j as u32);
        let row = &mut st[j * lp..(j + 1) * lp];
        row[..start].fill(0.0);
        let chunks = row[start..].chunks_exact_mut(16).zip(m[start..].chunks_exact(16));
        for (c, ((rc, mc), sc)) in chunks.zip(sum[start..].chunks_exact_mut(16)).enumerate() {
            let base = (start + 16 * c) as u32;
            for t in 0..16 {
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
        let start = j / 16 * 16;
        let row = &mut st[j * lp + start..(j + 1) * lp];
        for (v, s) in row.iter_mut().zip(&sum[start..]) {
            *v *= s;
        }
    }
}

/// [`causal_softmax_t_backward`] in plain Rust.
fn portable_softmax_backward(dpt: &mut [f32], pt: &[f32], l: usize) {
    let lp = padded(l);
    let l32 = l as u32;
    let mut dot = vec![0.0f32; lp];
    for j in 0..l {
        let (start, j32) = (j / 16 * 16, j as u32);
        let (g, p) = (&dpt[j * lp + start..(j + 1) * lp], &pt[j * lp + start..(j + 1) * lp]);
        // Masked lanes add an exact 0 whatever `g` holds there.
        for (c, ((dc, gc), pc)) in dot[start..]
            .chunks_exact_mut(16)
            .zip(g.chunks_exact(16))
            .zip(p.chunks_exact(16))
            .enumerate()
        {
            let base = (start + 16 * c) as u32;
            for t in 0..16 {
                let i = base + t as u32;
                dc[t] += if i >= j32 && i < l32 { gc[t] * pc[t] } else { 0.0 };
            }
        }
    }
    for j in 0..l {
        let (start, j32) = (j / 16 * 16, j as u32);
        let row = &mut dpt[j * lp..(j + 1) * lp];
        row[..start].fill(0.0);
        let p = &pt[j * lp + start..(j + 1) * lp];
        for (c, ((gc, pc), dc)) in row[start..]
            .chunks_exact_mut(16)
            .zip(p.chunks_exact(16))
            .zip(dot[start..].chunks_exact(16))
            .enumerate()
        {
            let base = (start + 16 * c) as u32;
            for t in 0..16 {
                let i = base + t as u32;
                let v = pc[t] * (gc[t] - dc[t]);
                gc[t] = if i >= j32 && i < l32 { v } else { 0.0 };
            }
        }
    }
}

/// The AVX2 forms: the portable arithmetic written in 8-wide intrinsics (no fused
/// multiply-adds, as the portable code has none), on groups of 8 columns up to `l` rounded up
/// to 8; the columns after that are zeroed.
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::padded;
    use std::arch::x86_64::*;

    /// Lanes `g + t` (`t < 8`) with `j ≤ g + t < l`, as an all-ones mask per lane.
    #[target_feature(enable = "avx2")]
    fn live(g: usize, j: usize, l: usize) -> __m256 {
        let i = _mm256_add_epi32(
            _mm256_set1_epi32(g as i32),
            _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7),
        );
        let after = _mm256_cmpgt_epi32(i, _mm256_set1_epi32(j as i32 - 1));
        let before = _mm256_cmpgt_epi32(_mm256_set1_epi32(l as i32), i);
        _mm256_castsi256_ps(_mm256_and_si256(after, before))
    }

    /// [`super::exp`] on 8 lanes, operation for operation.
    #[target_feature(enable = "avx2")]
    fn exp8(x: __m256) -> __m256 {
        let magic = _mm256_set1_ps(12_582_912.0);
        let x = _mm256_min_ps(_mm256_max_ps(x, _mm256_set1_ps(-87.0)), _mm256_set1_ps(88.0));
        let t = _mm256_add_ps(_mm256_mul_ps(x, _mm256_set1_ps(std::f32::consts::LOG2_E)), magic);
        let n = _mm256_sub_ps(t, magic);
        let ni = _mm256_sub_epi32(_mm256_castps_si256(t), _mm256_castps_si256(magic));
        let r = _mm256_sub_ps(x, _mm256_mul_ps(n, _mm256_set1_ps(0.693_359_4)));
        let r = _mm256_sub_ps(r, _mm256_mul_ps(n, _mm256_set1_ps(-2.121_944_4e-4)));
        let mut p = _mm256_set1_ps(1.987_569_1e-4);
        for c in [1.398_2e-3, 8.333_452e-3, 4.166_579_6e-2, 0.166_666_65, 0.5] {
            p = _mm256_add_ps(_mm256_mul_ps(p, r), _mm256_set1_ps(c));
        }
        let y = _mm256_add_ps(
            _mm256_add_ps(_mm256_mul_ps(_mm256_mul_ps(p, r), r), r),
            _mm256_set1_ps(1.0),
        );
        let pow2 = _mm256_slli_epi32::<23>(_mm256_add_epi32(ni, _mm256_set1_epi32(127)));
        _mm256_mul_ps(y, _mm256_castsi256_ps(pow2))
    }

    /// `st` holds at least `l · padded(l)` values (checked by the caller).
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn softmax(st: &mut [f32], l: usize, scale: f32) {
        let (lp, lw) = (padded(l), l.div_ceil(8) * 8);
        let mut m = vec![f32::NEG_INFINITY; lw];
        let (mp, sp) = (m.as_mut_ptr(), st.as_ptr());
        let (ninf, vscale) = (_mm256_set1_ps(f32::NEG_INFINITY), _mm256_set1_ps(scale));
        // SAFETY (every pointer access below): g + 8 ≤ lw ≤ lp, so each is inside row j of the
        // block, or inside `m` or `sum` (lw long).
        for j in 0..l {
            for g in (j / 8 * 8..lw).step_by(8) {
                let (x, mv) =
                    unsafe { (_mm256_loadu_ps(sp.add(j * lp + g)), _mm256_loadu_ps(mp.add(g))) };
                let v = _mm256_blendv_ps(ninf, x, live(g, j, l));
                // `if v > m { v } else { m }`, which maxps is for non-NaN values.
                unsafe { _mm256_storeu_ps(mp.add(g), _mm256_max_ps(v, mv)) };
            }
        }
        for v in m.iter_mut() {
            *v *= scale;
        }
        let mp = m.as_ptr();
        let mut sum = vec![0.0f32; lw];
        let smp = sum.as_mut_ptr();
        for j in 0..l {
            let start = j / 8 * 8;
            let row = &mut st[j * lp..(j + 1) * lp];
            row[..start].fill(0.0);
            row[lw..].fill(0.0);
            let sp = row.as_mut_ptr();
            for g in (start..lw).step_by(8) {
                let (x, mv) = unsafe { (_mm256_loadu_ps(sp.add(g)), _mm256_loadu_ps(mp.add(g))) };
                let e =
                    _mm256_and_ps(exp8(_mm256_sub_ps(_mm256_mul_ps(x, vscale), mv)), live(g, j, l));
                unsafe {
                    _mm256_storeu_ps(sp.add(g), e);
                    _mm256_storeu_ps(smp.add(g), _mm256_add_ps(_mm256_loadu_ps(smp.add(g)), e));
                }
            }
        }
        for v in sum.iter_mut() {
            *v = if *v > 0.0 { 1.0 / *v } else { 0.0 };
        }
        let (smp, sp) = (sum.as_ptr(), st.as_mut_ptr());
        for j in 0..l {
            for g in (j / 8 * 8..lw).step_by(8) {
                unsafe {
                    let at = sp.add(j * lp + g);
                    _mm256_storeu_ps(
                        at,
                        _mm256_mul_ps(_mm256_loadu_ps(at), _mm256_loadu_ps(smp.add(g))),
                    );
                }
            }
        }
    }

    /// `dpt` and `pt` hold at least `l · padded(l)` values (checked by the caller).
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn softmax_backward(dpt: &mut [f32], pt: &[f32], l: usize) {
        let (lp, lw) = (padded(l), l.div_ceil(8) * 8);
        let mut dot = vec![0.0f32; lw];
        let (dp, gp, pp) = (dot.as_mut_ptr(), dpt.as_ptr(), pt.as_ptr());
        // SAFETY (every pointer access below): as in `softmax`.
        for j in 0..l {
            for g in (j / 8 * 8..lw).step_by(8) {
                let at = j * lp + g;
                let (gv, pv) =
                    unsafe { (_mm256_loadu_ps(gp.add(at)), _mm256_loadu_ps(pp.add(at))) };
                let prod = _mm256_and_ps(_mm256_mul_ps(gv, pv), live(g, j, l));
                unsafe {
                    _mm256_storeu_ps(dp.add(g), _mm256_add_ps(_mm256_loadu_ps(dp.add(g)), prod))
                };
            }
        }
        let dp = dot.as_ptr();
        for j in 0..l {
            let start = j / 8 * 8;
            let row = &mut dpt[j * lp..(j + 1) * lp];
            row[..start].fill(0.0);
            row[lw..].fill(0.0);
            let rp = row.as_mut_ptr();
            for g in (start..lw).step_by(8) {
                let (gv, pv, dv) = unsafe {
                    (
                        _mm256_loadu_ps(rp.add(g)),
                        _mm256_loadu_ps(pp.add(j * lp + g)),
                        _mm256_loadu_ps(dp.add(g)),
                    )
                };
                let v = _mm256_mul_ps(pv, _mm256_sub_ps(gv, dv));
                unsafe { _mm256_storeu_ps(rp.add(g), _mm256_and_ps(v, live(g, j, l))) };
            }
        }
    }
}

#[cfg(all(test, target_arch = "x86_64"))]
mod tests {
    use super::*;

    /// A block of scores with garbage (NaN, infinities, huge values) outside the causal part.
    fn block(l: usize, salt: u32) -> Vec<f32> {
        let lp = padded(l);
        let mut h = 0x9e37_79b9u32 ^ salt;
        (0..l * lp)
            .map(|x| {
                h ^= h << 13;
                h ^= h >> 17;
                h ^= h << 5;
                let (j, i) = (x / lp, x % lp);
                if i < j || i >= l {
                    [f32::NAN, f32::INFINITY, -1e30, 7.0][(h % 4) as usize]
                } else {
                    (h % 20_000) as f32 / 1_000.0 - 10.0
                }
            })
            .collect()
    }

    #[test]
    fn the_avx2_softmax_and_its_backward_agree_with_the_portable_ones_to_the_bit() {
        if simd_level() == 0 {
            eprintln!("no AVX2 here: the portable softmax is the only one, nothing to compare");
            return;
        }
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        for l in 1..=70 {
            for scale in [0.25f32, 1.0 / 3.0, 2.0] {
                let scores = block(l, l as u32);
                let (mut fast, mut slow) = (scores.clone(), scores.clone());
                causal_softmax_t(&mut fast, l, scale);
                portable_softmax(&mut slow, l, scale);
                assert_eq!(bits(&fast), bits(&slow), "forward, l {l}, scale {scale}");
                let grad = block(l, 7 * l as u32 + 1);
                let (mut fast_g, mut slow_g) = (grad.clone(), grad);
                causal_softmax_t_backward(&mut fast_g, &fast, l);
                portable_softmax_backward(&mut slow_g, &slow, l);
                assert_eq!(bits(&fast_g), bits(&slow_g), "backward, l {l}, scale {scale}");
            }
        }
    }
}
