//! Causal attention for 16-wide heads (DTQN's d 128 / 8 heads) with AVX-512: one head vector
//! is one register, so scores, context and their gradients are register-blocked
//! multiply-adds over the causal part only. Used when the CPU has AVX-512; other head widths
//! and CPUs use small matrix products.

use crate::kernels::{causal_softmax_t, causal_softmax_t_backward, padded, simd_level};

/// Whether these kernels run on this CPU.
pub(crate) fn available() -> bool {
    simd_level() == 2
}

/// One window's head inside packed `[rows, 3d]` q/k/v: `q_i` starts at `base + i·3d`, `k_i`
/// at `+ d`, `v_i` at `+ 2d`.
#[derive(Clone, Copy)]
pub(crate) struct Head {
    pub(crate) base: usize,
    pub(crate) d: usize,
    pub(crate) l: usize,
}

impl Head {
    fn check(&self, len: usize) {
        assert!(self.l > 0 && self.base + (self.l - 1) * 3 * self.d + 2 * self.d + 16 <= len);
    }
}

/// Forward: transposed probabilities into `pt` (`l × padded(l)`), context row `i` into
/// `ctx[ctx_off + i·d ..][..16]`. `qt`: `16 × padded(l)` scratch.
pub(crate) fn forward(
    qkv: &[f32],
    h: Head,
    scale: f32,
    pt: &mut [f32],
    ctx: &mut [f32],
    ctx_off: usize,
    qt: &mut [f32],
) {
    assert!(available());
    let lp = padded(h.l);
    h.check(qkv.len());
    assert!(pt.len() >= h.l * lp && qt.len() >= 16 * lp);
    assert!(ctx_off + (h.l - 1) * h.d + 16 <= ctx.len());
    // SAFETY: AVX-512 is present and every access was bounds-checked above.
    unsafe { imp::forward(qkv, h, scale, pt, ctx, ctx_off, qt) }
}

/// Backward: q, k, v gradients of the head into `dqkv` (laid out like `qkv`) from the context
/// gradient rows `dctx[dc_off + i·d ..][..16]`. `work`: `16·padded(l) + l·padded(l)` scratch.
#[allow(clippy::too_many_arguments)]
pub(crate) fn backward(
    qkv: &[f32],
    h: Head,
    scale: f32,
    pt: &[f32],
    dctx: &[f32],
    dc_off: usize,
    dqkv: &mut [f32],
    work: &mut [f32],
) {
    assert!(available());
    let lp = padded(h.l);
    h.check(qkv.len());
    h.check(dqkv.len());
    assert!(pt.len() >= h.l * lp && work.len() >= 16 * lp + h.l * lp);
    assert!(dc_off + (h.l - 1) * h.d + 16 <= dctx.len());
    // SAFETY: as in `forward`.
    unsafe { imp::backward(qkv, h, scale, pt, dctx, dc_off, dqkv, work) }
}

/// [`causal_softmax_t`] with AVX-512 masks and a vector `exp` (same polynomial): the fused
/// path's softmax on CPUs that have AVX-512, for every head width.
pub(crate) fn softmax(st: &mut [f32], l: usize, scale: f32) {
    if available() {
        assert!(st.len() >= l * padded(l));
        // SAFETY: AVX-512 is present; the block was bounds-checked.
        unsafe { imp::softmax(st, l, scale) }
    } else {
        causal_softmax_t(st, l, scale);
    }
}

/// [`causal_softmax_t_backward`] likewise.
pub(crate) fn softmax_backward(dpt: &mut [f32], pt: &[f32], l: usize) {
    if available() {
        assert!(dpt.len() >= l * padded(l) && pt.len() >= l * padded(l));
        // SAFETY: as in `softmax`.
        unsafe { imp::softmax_backward(dpt, pt, l) }
    } else {
        causal_softmax_t_backward(dpt, pt, l);
    }
}

#[cfg(target_arch = "x86_64")]
mod imp {
    use super::*;
    use std::arch::x86_64::*;

    /// Lanes `i0 + t` with `j ≤ i0 + t < l`.
    #[inline(always)]
    fn live(i0: usize, j: usize, l: usize) -> __mmask16 {
        let lo: u32 = if i0 >= j { 0xffff } else { (0xffffu32 << (j - i0)) & 0xffff };
        let hi: u32 = if i0 + 16 <= l { 0xffff } else { (1u32 << (l - i0)) - 1 };
        (lo & hi) as __mmask16
    }

    /// The vector form of [`crate::kernels::exp`].
    #[target_feature(enable = "avx512f")]
    fn exp16(x: __m512) -> __m512 {
        let x = _mm512_min_ps(_mm512_max_ps(x, _mm512_set1_ps(-87.0)), _mm512_set1_ps(88.0));
        let magic = _mm512_set1_ps(12_582_912.0);
        let t = _mm512_fmadd_ps(x, _mm512_set1_ps(std::f32::consts::LOG2_E), magic);
        let n = _mm512_sub_ps(t, magic);
        let ni = _mm512_sub_epi32(_mm512_castps_si512(t), _mm512_castps_si512(magic));
        let r = _mm512_fnmadd_ps(n, _mm512_set1_ps(0.693_359_4), x);
        let r = _mm512_fnmadd_ps(n, _mm512_set1_ps(-2.121_944_4e-4), r);
        let mut p = _mm512_set1_ps(1.987_569_1e-4);
        for c in [1.398_2e-3, 8.333_452e-3, 4.166_579_6e-2, 0.166_666_65, 0.5] {
            p = _mm512_fmadd_ps(p, r, _mm512_set1_ps(c));
        }
        let y = _mm512_fmadd_ps(p, _mm512_mul_ps(r, r), _mm512_add_ps(r, _mm512_set1_ps(1.0)));
        let pow2 = _mm512_castsi512_ps(_mm512_slli_epi32::<23>(_mm512_add_epi32(
            ni,
            _mm512_set1_epi32(127),
        )));
        _mm512_mul_ps(y, pow2)
    }

    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn softmax(st: &mut [f32], l: usize, scale: f32) {
        let lp = padded(l);
        let nc = lp / 16;
        let mut m = vec![_mm512_set1_ps(f32::NEG_INFINITY); nc];
        let p = st.as_mut_ptr();
        unsafe {
            for j in 0..l {
                for (ch, mc) in m.iter_mut().enumerate().skip(j / 16) {
                    let k = live(ch * 16, j, l);
                    let x = _mm512_loadu_ps(p.add(j * lp + ch * 16));
                    *mc = _mm512_mask_max_ps(*mc, k, *mc, x);
                }
            }
            let sc = _mm512_set1_ps(scale);
            for mc in m.iter_mut() {
                *mc = _mm512_mul_ps(*mc, sc);
            }
            let mut sum = vec![_mm512_setzero_ps(); nc];
            for j in 0..l {
                let row = p.add(j * lp);
                for ch in 0..j / 16 {
                    _mm512_storeu_ps(row.add(ch * 16), _mm512_setzero_ps());
                }
                for ch in j / 16..nc {
                    let k = live(ch * 16, j, l);
                    let x = _mm512_loadu_ps(row.add(ch * 16));
                    let e = exp16(_mm512_fmsub_ps(x, sc, m[ch]));
                    let e = _mm512_maskz_mov_ps(k, e);
                    _mm512_storeu_ps(row.add(ch * 16), e);
                    sum[ch] = _mm512_add_ps(sum[ch], e);
                }
            }
            for s in sum.iter_mut() {
                // 1/sum where a query has keys (every column < l); padding columns stay 0.
                let nz = _mm512_cmp_ps_mask::<_CMP_GT_OQ>(*s, _mm512_setzero_ps());
                *s = _mm512_maskz_div_ps(nz, _mm512_set1_ps(1.0), *s);
            }
            for j in 0..l {
                let row = p.add(j * lp);
                for (ch, inv) in sum.iter().enumerate().skip(j / 16) {
                    let x = _mm512_loadu_ps(row.add(ch * 16));
                    _mm512_storeu_ps(row.add(ch * 16), _mm512_mul_ps(x, *inv));
                }
            }
        }
    }

    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn softmax_backward(dpt: &mut [f32], pt: &[f32], l: usize) {
        let lp = padded(l);
        let nc = lp / 16;
        let mut dot = vec![_mm512_setzero_ps(); nc];
        let (g, p) = (dpt.as_mut_ptr(), pt.as_ptr());
        unsafe {
            for j in 0..l {
                for (ch, dc) in dot.iter_mut().enumerate().skip(j / 16) {
                    let k = live(ch * 16, j, l);
                    let o = j * lp + ch * 16;
                    let x = _mm512_mul_ps(_mm512_loadu_ps(g.add(o)), _mm512_loadu_ps(p.add(o)));
                    *dc = _mm512_mask_add_ps(*dc, k, *dc, x);
                }
            }
            for j in 0..l {
                for ch in 0..j / 16 {
                    _mm512_storeu_ps(g.add(j * lp + ch * 16), _mm512_setzero_ps());
                }
                for (ch, dc) in dot.iter().enumerate().skip(j / 16) {
                    let k = live(ch * 16, j, l);
                    let o = j * lp + ch * 16;
                    let v = _mm512_mul_ps(
                        _mm512_loadu_ps(p.add(o)),
                        _mm512_sub_ps(_mm512_loadu_ps(g.add(o)), *dc),
                    );
                    _mm512_storeu_ps(g.add(o), _mm512_maskz_mov_ps(k, v));
                }
            }
        }
    }

    /// `t[c·lp + i] = rows[i·stride + c]` (16 columns), zero for `l ≤ i < lp`.
    #[target_feature(enable = "avx512f")]
    unsafe fn transpose16(rows: *const f32, stride: usize, l: usize, t: &mut [f32]) {
        let lp = padded(l);
        let mut tmp = [0.0f32; 16];
        for i in 0..l {
            unsafe { _mm512_storeu_ps(tmp.as_mut_ptr(), _mm512_loadu_ps(rows.add(i * stride))) };
            for c in 0..16 {
                t[c * lp + i] = tmp[c];
            }
        }
        for c in 0..16 {
            t[c * lp + l..(c + 1) * lp].fill(0.0);
        }
    }

    /// `out[j·lp + i] = a_j · b_i` for `i` from `j` rounded down to 16 (`a_j` at
    /// `a + j·stride`, `bt` the transposed b).
    #[target_feature(enable = "avx512f")]
    unsafe fn scores(a: *const f32, stride: usize, bt: &[f32], l: usize, out: &mut [f32]) {
        let lp = padded(l);
        let bt = bt.as_ptr();
        for j in 0..l {
            let mut av = [0.0f32; 16];
            unsafe { _mm512_storeu_ps(av.as_mut_ptr(), _mm512_loadu_ps(a.add(j * stride))) };
            let mut i0 = j / 16 * 16;
            while i0 < lp {
                let n = ((lp - i0) / 16).min(4);
                unsafe {
                    let (mut s0, mut s1, mut s2, mut s3) = (
                        _mm512_setzero_ps(),
                        _mm512_setzero_ps(),
                        _mm512_setzero_ps(),
                        _mm512_setzero_ps(),
                    );
                    for (c, &ac) in av.iter().enumerate() {
                        let x = _mm512_set1_ps(ac);
                        let p = bt.add(c * lp + i0);
                        s0 = _mm512_fmadd_ps(x, _mm512_loadu_ps(p), s0);
                        if n > 1 {
                            s1 = _mm512_fmadd_ps(x, _mm512_loadu_ps(p.add(16)), s1);
                        }
                        if n > 2 {
                            s2 = _mm512_fmadd_ps(x, _mm512_loadu_ps(p.add(32)), s2);
                        }
                        if n > 3 {
                            s3 = _mm512_fmadd_ps(x, _mm512_loadu_ps(p.add(48)), s3);
                        }
                    }
                    let o = out.as_mut_ptr().add(j * lp + i0);
                    _mm512_storeu_ps(o, s0);
                    if n > 1 {
                        _mm512_storeu_ps(o.add(16), s1);
                    }
                    if n > 2 {
                        _mm512_storeu_ps(o.add(32), s2);
                    }
                    if n > 3 {
                        _mm512_storeu_ps(o.add(48), s3);
                    }
                }
                i0 += 16 * n;
            }
        }
    }

    /// `Σ_{u < n} w[u·ws] · rows[u·rs ..][..16]` with four partial sums.
    #[target_feature(enable = "avx512f")]
    unsafe fn wsum(w: *const f32, ws: usize, rows: *const f32, rs: usize, n: usize) -> __m512 {
        unsafe {
            let mut acc = [_mm512_setzero_ps(); 4];
            let mut u = 0;
            while u + 4 <= n {
                for (k, a) in acc.iter_mut().enumerate() {
                    let x = _mm512_set1_ps(*w.add((u + k) * ws));
                    *a = _mm512_fmadd_ps(x, _mm512_loadu_ps(rows.add((u + k) * rs)), *a);
                }
                u += 4;
            }
            while u < n {
                let x = _mm512_set1_ps(*w.add(u * ws));
                acc[0] = _mm512_fmadd_ps(x, _mm512_loadu_ps(rows.add(u * rs)), acc[0]);
                u += 1;
            }
            _mm512_add_ps(_mm512_add_ps(acc[0], acc[1]), _mm512_add_ps(acc[2], acc[3]))
        }
    }

    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn forward(
        qkv: &[f32],
        h: Head,
        scale: f32,
        pt: &mut [f32],
        ctx: &mut [f32],
        ctx_off: usize,
        qt: &mut [f32],
    ) {
        let (l, d, lp) = (h.l, h.d, padded(h.l));
        let p = qkv.as_ptr();
        unsafe {
            transpose16(p.add(h.base), 3 * d, l, qt);
            scores(p.add(h.base + d), 3 * d, qt, l, pt);
        }
        unsafe { softmax(&mut pt[..l * lp], l, scale) };
        let v = unsafe { p.add(h.base + 2 * d) };
        for i in 0..l {
            // ctx_i = Σ_{j ≤ i} P[i, j] v_j (column i of Pᵀ).
            unsafe {
                let s = wsum(pt.as_ptr().add(i), lp, v, 3 * d, i + 1);
                _mm512_storeu_ps(ctx.as_mut_ptr().add(ctx_off + i * d), s);
            }
        }
    }

    #[allow(clippy::too_many_arguments)]
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn backward(
        qkv: &[f32],
        h: Head,
        scale: f32,
        pt: &[f32],
        dctx: &[f32],
        dc_off: usize,
        dqkv: &mut [f32],
        work: &mut [f32],
    ) {
        let (l, d, lp) = (h.l, h.d, padded(h.l));
        let (dct, ds) = work.split_at_mut(16 * lp);
        let ds = &mut ds[..l * lp];
        let p = qkv.as_ptr();
        let (q, k, v) = unsafe { (p.add(h.base), p.add(h.base + d), p.add(h.base + 2 * d)) };
        let dc = unsafe { dctx.as_ptr().add(dc_off) };
        unsafe {
            transpose16(dc, d, l, dct);
            // dPᵀ[j, i] = v_j · dc_i.
            scores(v, 3 * d, dct, l, ds);
        }
        unsafe { softmax_backward(ds, &pt[..l * lp], l) };
        let sc = _mm512_set1_ps(scale);
        let out = dqkv.as_mut_ptr();
        for i in 0..l {
            // dq_i = s Σ_{j ≤ i} dS[i, j] k_j.
            unsafe {
                let s = wsum(ds.as_ptr().add(i), lp, k, 3 * d, i + 1);
                _mm512_storeu_ps(out.add(h.base + i * 3 * d), _mm512_mul_ps(s, sc));
            }
        }
        for j in 0..l {
            unsafe {
                // dk_j = s Σ_{i ≥ j} dS[i, j] q_i; dv_j = Σ_{i ≥ j} P[i, j] dc_i (row j of
                // the transposed blocks).
                let n = l - j;
                let sk = wsum(ds.as_ptr().add(j * lp + j), 1, q.add(j * 3 * d), 3 * d, n);
                _mm512_storeu_ps(out.add(h.base + d + j * 3 * d), _mm512_mul_ps(sk, sc));
                let sv = wsum(pt.as_ptr().add(j * lp + j), 1, dc.add(j * d), d, n);
                _mm512_storeu_ps(out.add(h.base + 2 * d + j * 3 * d), sv);
            }
        }
    }
}

#[cfg(not(target_arch = "x86_64"))]
mod imp {
    use super::Head;

    pub(super) unsafe fn softmax(_: &mut [f32], _: usize, _: f32) {
        unreachable!("AVX-512 kernels on another architecture")
    }

    pub(super) unsafe fn softmax_backward(_: &mut [f32], _: &[f32], _: usize) {
        unreachable!("AVX-512 kernels on another architecture")
    }

    pub(super) unsafe fn forward(
        _: &[f32],
        _: Head,
        _: f32,
        _: &mut [f32],
        _: &mut [f32],
        _: usize,
        _: &mut [f32],
    ) {
        unreachable!("AVX-512 kernels on another architecture")
    }

    #[allow(clippy::too_many_arguments)]
    pub(super) unsafe fn backward(
        _: &[f32],
        _: Head,
        _: f32,
        _: &[f32],
        _: &[f32],
        _: usize,
        _: &mut [f32],
        _: &mut [f32],
    ) {
        unreachable!("AVX-512 kernels on another architecture")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vector_softmax_matches_the_portable_one() {
        if !available() {
            return; // nothing to compare on this CPU
        }
        for l in [1, 5, 16, 17, 37, 50] {
            let lp = padded(l);
            let st: Vec<f32> =
                (0..l * lp).map(|x| ((x * 7919) % 101) as f32 * 0.07 - 3.0).collect();
            let (mut a, mut b) = (st.clone(), st.clone());
            causal_softmax_t(&mut a, l, 0.25);
            softmax(&mut b, l, 0.25);
            for (x, y) in a.iter().zip(&b) {
                assert!((x - y).abs() <= 1e-6 * x.abs().max(1e-3), "l {l}: {x} vs {y}");
            }
            let g: Vec<f32> = (0..l * lp).map(|x| ((x * 31) % 17) as f32 * 0.1 - 0.8).collect();
            let (mut ga, mut gb) = (g.clone(), g);
            causal_softmax_t_backward(&mut ga, &a, l);
            softmax_backward(&mut gb, &a, l);
            for (x, y) in ga.iter().zip(&gb) {
                assert!((x - y).abs() <= 1e-5 * x.abs().max(1e-2), "l {l}: {x} vs {y}");
            }
        }
    }
}
