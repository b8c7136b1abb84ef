//! Row-major `f32` kernels on host slices: matrix products through the `gemm` crate (the one
//! burn-flex itself calls) and the elementwise passes of a network fused into single loops.

use std::cell::RefCell;
use std::ops::{Deref, DerefMut};
use std::sync::OnceLock;

/// 2: AVX-512, 1: AVX2 + FMA, 0: neither (or not x86-64).
pub(crate) fn simd_level() -> u8 {
    static LEVEL: OnceLock<u8> = OnceLock::new();
    *LEVEL.get_or_init(|| {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f")
                && std::arch::is_x86_feature_detected!("avx512vl")
                && std::arch::is_x86_feature_detected!("avx512bw")
                && std::arch::is_x86_feature_detected!("avx512dq")
                && std::arch::is_x86_feature_detected!("fma")
            {
                return 2;
            }
            if std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                return 1;
            }
        }
        0
    })
}

/// Defines a function whose body is also compiled for AVX-512 and AVX2 and picks the widest
/// the CPU has at run time, so that its loops vectorise without a target-cpu build flag.
macro_rules! multiversion {
    ($(#[$m:meta])* $vis:vis fn $name:ident($($a:ident: $t:ty),* $(,)?) $(-> $r:ty)? $body:block) => {
        $(#[$m])*
        $vis fn $name($($a: $t),*) $(-> $r)? {
            #[inline(always)]
            fn imp($($a: $t),*) $(-> $r)? $body
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,avx512vl,avx512bw,avx512dq,avx2,fma")]
                unsafe fn v4($($a: $t),*) $(-> $r)? { imp($($a),*) }
                #[target_feature(enable = "avx2,fma")]
                unsafe fn v3($($a: $t),*) $(-> $r)? { imp($($a),*) }
                match simd_level() {
                    // SAFETY: the features were detected on this CPU.
                    2 => return unsafe { v4($($a),*) },
                    1 => return unsafe { v3($($a),*) },
                    _ => {}
                }
            }
            imp($($a),*)
        }
    };
}

thread_local! {
    static POOL: RefCell<Vec<Vec<f32>>> = const { RefCell::new(Vec::new()) };
}

/// Buffers below this many floats come from the allocator directly.
const POOLED: usize = 4096;

/// An `f32` buffer that goes back to a per-thread pool when dropped: the update allocates the
/// same few dozen activation buffers every time, and fresh memory costs page faults.
#[derive(Debug, Default)]
pub struct Buf(Vec<f32>);

impl Buf {
    fn take(n: usize) -> Vec<f32> {
        if n >= POOLED {
            let hit = POOL.with(|p| {
                let mut p = p.borrow_mut();
                let best = p
                    .iter()
                    .enumerate()
                    .filter(|(_, v)| v.capacity() >= n)
                    .min_by_key(|(_, v)| v.capacity())
                    .map(|(i, _)| i);
                best.map(|i| p.swap_remove(i))
            });
            if let Some(v) = hit {
                return v;
            }
        }
        Vec::with_capacity(n)
    }

    /// `n` zeros.
    pub fn zeros(n: usize) -> Self {
        let mut v = Self::take(n);
        v.clear();
        v.resize(n, 0.0);
        Self(v)
    }

    /// `n` values of unspecified content, for outputs that are written in full.
    pub fn scratch(n: usize) -> Self {
        let mut v = Self::take(n);
        v.truncate(n);
        v.resize(n, 0.0);
        Self(v)
    }

    /// An empty buffer with room for `n` values.
    pub fn with_capacity(n: usize) -> Self {
        let mut v = Self::take(n);
        v.clear();
        Self(v)
    }

    /// A copy of `s`.
    pub fn copy(s: &[f32]) -> Self {
        let mut b = Self::with_capacity(s.len());
        b.extend_from_slice(s);
        b
    }
}

impl Clone for Buf {
    fn clone(&self) -> Self {
        Self::copy(&self.0)
    }
}

impl Drop for Buf {
    fn drop(&mut self) {
        let v = std::mem::take(&mut self.0);
        if v.capacity() >= POOLED {
            // During thread teardown the pool may be gone; the buffer is then simply freed.
            let _ = POOL.try_with(|p| {
                let mut p = p.borrow_mut();
                if p.len() < 256 {
                    p.push(v);
                }
            });
        }
    }
}

impl Deref for Buf {
    type Target = Vec<f32>;
    fn deref(&self) -> &Vec<f32> {
        &self.0
    }
}

impl DerefMut for Buf {
    fn deref_mut(&mut self) -> &mut Vec<f32> {
        &mut self.0
    }
}

/// A read-only strided matrix inside a slice: element `(i, j)` is `data[off + i·rs + j·cs]`.
#[derive(Clone, Copy)]
pub struct MatRef<'a> {
    data: &'a [f32],
    off: usize,
    rs: usize,
    cs: usize,
}

impl<'a> MatRef<'a> {
    /// A row-major matrix whose rows are `ld` apart.
    pub fn rows(data: &'a [f32], ld: usize) -> Self {
        Self { data, off: 0, rs: ld, cs: 1 }
    }

    /// The same matrix starting `off` elements further.
    pub fn at(self, off: usize) -> Self {
        Self { off: self.off + off, ..self }
    }

    /// The transpose (no copy).
    pub fn t(self) -> Self {
        Self { rs: self.cs, cs: self.rs, ..self }
    }

    fn check(&self, m: usize, n: usize) {
        if m > 0 && n > 0 {
            let last = self.off + (m - 1) * self.rs + (n - 1) * self.cs;
            assert!(last < self.data.len(), "matrix view out of bounds");
        }
    }
}

/// `dst[m×n] = (accumulate ? dst : 0) + scale · A[m×k] · B[k×n]`, `dst` row-major from `dst_off`
/// with rows `ld` apart. Single-threaded.
#[allow(clippy::too_many_arguments)]
pub fn matmul(
    dst: &mut [f32],
    dst_off: usize,
    ld: usize,
    accumulate: bool,
    (m, n, k): (usize, usize, usize),
    a: MatRef<'_>,
    b: MatRef<'_>,
    scale: f32,
) {
    if m == 0 || n == 0 {
        return;
    }
    assert!(dst_off + (m - 1) * ld + n <= dst.len(), "destination out of bounds");
    if k == 0 {
        if !accumulate {
            for i in 0..m {
                dst[dst_off + i * ld..dst_off + i * ld + n].fill(0.0);
            }
        }
        return;
    }
    a.check(m, k);
    b.check(k, n);
    // SAFETY: every index the product touches was bounds-checked above; `dst` is borrowed
    // mutably and cannot alias `a` or `b`.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr().add(dst_off),
            1,
            ld as isize,
            accumulate,
            a.data.as_ptr().add(a.off),
            a.cs as isize,
            a.rs as isize,
            b.data.as_ptr().add(b.off),
            b.cs as isize,
            b.rs as isize,
            1.0,
            scale,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

/// `y[n×d_out] = x[n×d_in] · w[d_in×d_out] + bias` (burn's `Linear` layout), with a ReLU on
/// the result when `relu`.
pub fn linear(
    x: &[f32],
    w: &[f32],
    bias: Option<&[f32]>,
    d_in: usize,
    d_out: usize,
    relu: bool,
) -> Buf {
    let n = x.len() / d_in;
    let mut y = Buf::scratch(n * d_out);
    matmul(
        &mut y,
        0,
        d_out,
        false,
        (n, d_out, d_in),
        MatRef::rows(x, d_in),
        MatRef::rows(w, d_out),
        1.0,
    );
    match (bias, relu) {
        (Some(b), _) => add_bias(&mut y, b, relu),
        (None, true) => relu_in_place(&mut y),
        (None, false) => {}
    }
    y
}

multiversion! {
    /// `y[i, j] += b[j]` on every row, then a ReLU when `relu`.
    pub fn add_bias(y: &mut [f32], b: &[f32], relu: bool) {
        for row in y.chunks_exact_mut(b.len()) {
            if relu {
                for (v, b) in row.iter_mut().zip(b) {
                    *v = (*v + b).max(0.0);
                }
            } else {
                for (v, b) in row.iter_mut().zip(b) {
                    *v += b;
                }
            }
        }
    }
}

/// Gradients of [`linear`] from `dy`: `dw = xᵀ·dy`, `db = Σ_rows dy`, and, when `dx` is given,
/// `dx (+)= dy·wᵀ` (`accumulate` adds to what `dx` holds).
#[allow(clippy::too_many_arguments)]
pub fn linear_backward(
    x: &[f32],
    dy: &[f32],
    w: &[f32],
    d_in: usize,
    d_out: usize,
    dw: &mut [f32],
    db: Option<&mut [f32]>,
    dx: Option<(&mut [f32], bool)>,
) {
    let n = dy.len() / d_out;
    matmul(
        dw,
        0,
        d_out,
        false,
        (d_in, d_out, n),
        MatRef::rows(x, d_in).t(),
        MatRef::rows(dy, d_out),
        1.0,
    );
    if let Some(db) = db {
        col_sums(dy, d_out, db);
    }
    if let Some((dx, accumulate)) = dx {
        matmul(
            dx,
            0,
            d_in,
            accumulate,
            (n, d_in, d_out),
            MatRef::rows(dy, d_out),
            MatRef::rows(w, d_out).t(),
            1.0,
        );
    }
}

multiversion! {
    /// `out[j] = Σ_i m[i, j]` over the rows of a row-major matrix of width `w`.
    pub fn col_sums(m: &[f32], w: usize, out: &mut [f32]) {
        out.fill(0.0);
        for row in m.chunks_exact(w) {
            for (o, v) in out.iter_mut().zip(row) {
                *o += v;
            }
        }
    }
}

multiversion! {
    /// `x = max(x, 0)` in place.
    pub fn relu_in_place(x: &mut [f32]) {
        for v in x {
            *v = v.max(0.0);
        }
    }
}

multiversion! {
    /// `g = g` where `y > 0`, else 0: the ReLU backward given its output (or input) `y`.
    pub fn relu_mask(g: &mut [f32], y: &[f32]) {
        for (g, y) in g.iter_mut().zip(y) {
            *g = if *y > 0.0 { *g } else { 0.0 };
        }
    }
}

multiversion! {
    /// `g ⊙ [y > 0]` as a new buffer.
    pub fn relu_masked(g: &[f32], y: &[f32]) -> Buf {
        let mut out = Buf::scratch(g.len());
        for ((o, g), y) in out.iter_mut().zip(g).zip(y) {
            *o = if *y > 0.0 { *g } else { 0.0 };
        }
        out
    }
}

multiversion! {
    /// `g ⊙ [y + bias > 0]` as a new buffer (rows of `bias.len()`).
    pub fn relu_masked_bias(g: &[f32], y: &[f32], bias: &[f32]) -> Buf {
        let mut out = Buf::scratch(g.len());
        let w = bias.len();
        for ((o, g), y) in out.chunks_exact_mut(w).zip(g.chunks_exact(w)).zip(y.chunks_exact(w)) {
            for (((o, g), y), b) in o.iter_mut().zip(g).zip(y).zip(bias) {
                *o = if y + b > 0.0 { *g } else { 0.0 };
            }
        }
        out
    }
}

multiversion! {
    /// `out = x + relu(y)`.
    pub fn add_relu(x: &[f32], y: &[f32]) -> Buf {
        let mut out = Buf::scratch(x.len());
        for ((o, x), y) in out.iter_mut().zip(x).zip(y) {
            *o = x + y.max(0.0);
        }
        out
    }
}

/// Σ x with 16 independent partial sums, so that the loop vectorises (a plain running sum is
/// a sequential chain the compiler may not reorder).
#[inline(always)]
fn sum(x: &[f32]) -> f32 {
    let mut acc = [0.0f32; 16];
    let chunks = x.chunks_exact(16);
    let rest = chunks.remainder();
    for c in chunks {
        for i in 0..16 {
            acc[i] += c[i];
        }
    }
    tree(acc) + rest.iter().sum::<f32>()
}

/// The sum of 16 partial sums as a balanced tree (4 dependent adds instead of 16).
#[inline(always)]
fn tree(acc: [f32; 16]) -> f32 {
    let mut a = [0.0f32; 8];
    for i in 0..8 {
        a[i] = acc[i] + acc[i + 8];
    }
    let b = [a[0] + a[4], a[1] + a[5], a[2] + a[6], a[3] + a[7]];
    (b[0] + b[2]) + (b[1] + b[3])
}

/// Σ a·b, as [`sum`].
#[inline(always)]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0.0f32; 16];
    let (ca, cb) = (a.chunks_exact(16), b.chunks_exact(16));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for i in 0..16 {
            acc[i] += x[i] * y[i];
        }
    }
    tree(acc) + ra.iter().zip(rb).map(|(x, y)| x * y).sum::<f32>()
}

/// What the LayerNorm backward needs: the normalised input and the inverse deviations.
pub struct NormCache {
    /// `(x − mean) · rstd`, row-major.
    pub xhat: Buf,
    /// `1 / sqrt(var + ε)` per row.
    pub rstd: Vec<f32>,
}

/// The second input of [`layer_norm`]'s combine: `relu(y + bias)` is added to `x` first.
#[derive(Clone, Copy)]
pub struct Residual<'a> {
    /// The sublayer output (without its bias), rows like `x`.
    pub y: &'a [f32],
    /// The sublayer's bias, added before the ReLU.
    pub bias: Option<&'a [f32]>,
}

multiversion! {
    /// LayerNorm over rows of width `gamma.len()` (biased variance, ε inside the root, as burn
    /// and PyTorch) of `x`, or of `x + relu(y + bias)` with a [`Residual`] (the post-norm
    /// combine, without writing the sum out). `keep = false` (no backward to follow) stores no
    /// [`NormCache`] contents.
    pub fn layer_norm(
        x: &[f32],
        res: Option<Residual<'_>>,
        gamma: &[f32],
        beta: Option<&[f32]>,
        eps: f32,
        keep: bool,
    ) -> (Buf, NormCache) {
        let d = gamma.len();
        let rows = x.len() / d;
        let mut y = Buf::scratch(x.len());
        let mut xhat = if keep { Buf::scratch(x.len()) } else { Buf::scratch(d) };
        let mut rstd = vec![0.0; if keep { rows } else { 0 }];
        for r in 0..rows {
            let row = &x[r * d..(r + 1) * d];
            let xh = if keep { &mut xhat[r * d..(r + 1) * d] } else { &mut xhat[..d] };
            match res {
                Some(Residual { y: res, bias: Some(b) }) => {
                    let res = &res[r * d..(r + 1) * d];
                    for (((h, x), y), b) in xh.iter_mut().zip(row).zip(res).zip(b) {
                        *h = x + (y + b).max(0.0);
                    }
                }
                Some(Residual { y: res, bias: None }) => {
                    for ((h, x), y) in xh.iter_mut().zip(row).zip(&res[r * d..(r + 1) * d]) {
                        *h = x + y.max(0.0);
                    }
                }
                None => xh.copy_from_slice(row),
            }
            let mean = sum(xh) / d as f32;
            for v in xh.iter_mut() {
                *v -= mean;
            }
            let s = 1.0 / (dot(xh, xh) / d as f32 + eps).sqrt();
            if keep {
                rstd[r] = s;
            }
            let out = &mut y[r * d..(r + 1) * d];
            match beta {
                Some(beta) => {
                    for j in 0..d {
                        xh[j] *= s;
                        out[j] = xh[j] * gamma[j] + beta[j];
                    }
                }
                None => {
                    for j in 0..d {
                        xh[j] *= s;
                        out[j] = xh[j] * gamma[j];
                    }
                }
            }
        }
        if !keep {
            xhat.clear();
        }
        (y, NormCache { xhat, rstd })
    }
}

multiversion! {
    /// LayerNorm backward: adds to `dgamma` and `dbeta`, and writes `dx` into `dx` (or adds it
    /// when `accumulate`).
    pub fn layer_norm_backward(
        dy: &[f32],
        cache: &NormCache,
        gamma: &[f32],
        dgamma: &mut [f32],
        dbeta: Option<&mut [f32]>,
        dx: &mut [f32],
        accumulate: bool,
    ) {
        let d = gamma.len();
        let rows = dy.len() / d;
        if let Some(db) = dbeta {
            for row in dy.chunks_exact(d) {
                for (b, g) in db.iter_mut().zip(row) {
                    *b += g;
                }
            }
        }
        let mut dxhat = vec![0.0; d];
        for r in 0..rows {
            let g = &dy[r * d..(r + 1) * d];
            let xh = &cache.xhat[r * d..(r + 1) * d];
            for j in 0..d {
                dgamma[j] += g[j] * xh[j];
                dxhat[j] = g[j] * gamma[j];
            }
            let (m1, m2) = (sum(&dxhat), dot(&dxhat, xh));
            let (m1, m2) = (m1 / d as f32, m2 / d as f32);
            let s = cache.rstd[r];
            let out = &mut dx[r * d..(r + 1) * d];
            if accumulate {
                for j in 0..d {
                    out[j] += s * (dxhat[j] - m1 - xh[j] * m2);
                }
            } else {
                for j in 0..d {
                    out[j] = s * (dxhat[j] - m1 - xh[j] * m2);
                }
            }
        }
    }
}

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

multiversion! {
    /// Causal softmax of a transposed score block in place: `st[j·lp + i]` (`lp = padded(l)`,
    /// `i, j < l`) is the score of query `i` for key `j`, scaled by `scale` (> 0) first. Query
    /// `i` attends to keys `j ≤ i`; every other entry of the block, padding columns included,
    /// becomes 0. On the transpose the reductions over keys run down columns: every loop is a
    /// contiguous, branch-free pass over whole vectors.
    pub fn causal_softmax_t(st: &mut [f32], l: usize, scale: f32) {
        let lp = padded(l);
        let mut m = vec![f32::NEG_INFINITY; lp];
        for j in 0..l {
            let start = j / 16 * 16;
            let row = &st[j * lp + start..(j + 1) * lp];
            for (c, (mc, rc)) in m[start..].chunks_exact_mut(16).zip(row.chunks_exact(16)).enumerate() {
                let base = start + 16 * c;
                for t in 0..16 {
                    let i = base + t;
                    let v = if i >= j && i < l { rc[t] } else { f32::NEG_INFINITY };
                    mc[t] = mc[t].max(v);
                }
            }
        }
        for v in m.iter_mut() {
            *v *= scale;
        }
        let mut sum = vec![0.0f32; lp];
        for j in 0..l {
            let start = j / 16 * 16;
            let row = &mut st[j * lp..(j + 1) * lp];
            row[..start].fill(0.0);
            let chunks = row[start..].chunks_exact_mut(16).zip(m[start..].chunks_exact(16));
            for (c, ((rc, mc), sc)) in chunks.zip(sum[start..].chunks_exact_mut(16)).enumerate() {
                let base = start + 16 * c;
                for t in 0..16 {
                    let i = base + t;
                    let e = exp(rc[t] * scale - mc[t]);
                    let e = if i >= j && i < l { e } else { 0.0 };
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
}

multiversion! {
    /// Backward of [`causal_softmax_t`] in place on the transposed gradient `dpt` (same layout)
    /// given the transposed probabilities `pt`: `ds = p ⊙ (dp − Σ_j p_j dp_j)` per query
    /// (column). Entries outside the causal block become 0.
    pub fn causal_softmax_t_backward(dpt: &mut [f32], pt: &[f32], l: usize) {
        let lp = padded(l);
        let mut dot = vec![0.0f32; lp];
        for j in 0..l {
            let start = j / 16 * 16;
            let (g, p) = (&dpt[j * lp + start..(j + 1) * lp], &pt[j * lp + start..(j + 1) * lp]);
            // p is 0 outside the block, so masked lanes add nothing (garbage in g is finite
            // products of finite values, or multiplied by an exact 0 below).
            for (c, ((dc, gc), pc)) in
                dot[start..].chunks_exact_mut(16).zip(g.chunks_exact(16)).zip(p.chunks_exact(16)).enumerate()
            {
                let base = start + 16 * c;
                for t in 0..16 {
                    let i = base + t;
                    dc[t] += if i >= j && i < l { gc[t] * pc[t] } else { 0.0 };
                }
            }
        }
        for j in 0..l {
            let start = j / 16 * 16;
            let row = &mut dpt[j * lp..(j + 1) * lp];
            row[..start].fill(0.0);
            let p = &pt[j * lp + start..(j + 1) * lp];
            for (c, ((gc, pc), dc)) in
                row[start..].chunks_exact_mut(16).zip(p.chunks_exact(16)).zip(dot[start..].chunks_exact(16)).enumerate()
            {
                let base = start + 16 * c;
                for t in 0..16 {
                    let i = base + t;
                    let v = pc[t] * (gc[t] - dc[t]);
                    gc[t] = if i >= j && i < l { v } else { 0.0 };
                }
            }
        }
    }
}

/// `1 / (1 + e^−x)` through [`exp`].
#[inline(always)]
pub fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + exp(-x))
}

/// `tanh x = 2σ(2x) − 1` through [`exp`] (absolute error about 1e-7).
#[inline(always)]
pub fn tanh(x: f32) -> f32 {
    2.0 * sigmoid(2.0 * x) - 1.0
}

multiversion! {
    /// One LSTM cell step on one row (PyTorch's gate order i, f, g, o): `gates` (`4h`, the
    /// pre-activations) is overwritten with the activations, `c = f ⊙ c_prev + i ⊙ g` and
    /// `h = o ⊙ tanh(c)` are written (`c_prev` absent = zeros).
    pub fn lstm_cell(gates: &mut [f32], c_prev: Option<&[f32]>, c: &mut [f32], h: &mut [f32]) {
        let n = c.len();
        let (i, rest) = gates.split_at_mut(n);
        let (f, rest) = rest.split_at_mut(n);
        let (g, o) = rest.split_at_mut(n);
        for v in i.iter_mut() {
            *v = sigmoid(*v);
        }
        for v in f.iter_mut() {
            *v = sigmoid(*v);
        }
        for v in o.iter_mut() {
            *v = sigmoid(*v);
        }
        for v in g.iter_mut() {
            *v = tanh(*v);
        }
        let (i, f, g, o) = (&i[..n], &f[..n], &g[..n], &o[..n]);
        let (c, h) = (&mut c[..n], &mut h[..n]);
        match c_prev {
            Some(cp) => {
                let cp = &cp[..n];
                for j in 0..n {
                    c[j] = f[j] * cp[j] + i[j] * g[j];
                    h[j] = o[j] * tanh(c[j]);
                }
            }
            None => {
                for j in 0..n {
                    c[j] = i[j] * g[j];
                    h[j] = o[j] * tanh(c[j]);
                }
            }
        }
    }
}

multiversion! {
    /// Backward of [`lstm_cell`] on one row: from `dh` (the output gradient) and `dc` (in: the
    /// gradient reaching `c` from the next step; out: the gradient for `c_prev`), writes the
    /// gate pre-activation gradients into `dgates`, given the activations `gates` and `c`.
    pub fn lstm_cell_backward(
        gates: &[f32],
        c_prev: Option<&[f32]>,
        c: &[f32],
        dh: &[f32],
        dc: &mut [f32],
        dgates: &mut [f32],
    ) {
        let n = c.len();
        let (i, f, g, o) = (&gates[..n], &gates[n..2 * n], &gates[2 * n..3 * n], &gates[3 * n..]);
        let (di, rest) = dgates.split_at_mut(n);
        let (df, rest) = rest.split_at_mut(n);
        let (dg, d_o) = rest.split_at_mut(n);
        let (d_o, c, dh, dc) = (&mut d_o[..n], &c[..n], &dh[..n], &mut dc[..n]);
        let cp = c_prev.map(|p| &p[..n]);
        for j in 0..n {
            let tc = tanh(c[j]);
            let dcj = dh[j] * o[j] * (1.0 - tc * tc) + dc[j];
            di[j] = dcj * g[j] * i[j] * (1.0 - i[j]);
            dg[j] = dcj * i[j] * (1.0 - g[j] * g[j]);
            d_o[j] = dh[j] * tc * o[j] * (1.0 - o[j]);
            dc[j] = dcj * f[j];
            // df needs c_prev; written below so this loop has no branch.
            df[j] = dcj * f[j] * (1.0 - f[j]);
        }
        match cp {
            Some(cp) => {
                for (d, p) in df.iter_mut().zip(cp) {
                    *d *= p;
                }
            }
            None => df.fill(0.0),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_matches_the_standard_library() {
        let mut worst = 0.0f32;
        for i in -8000..=2000 {
            let x = i as f32 * 0.01;
            let (a, b) = (exp(x), x.exp());
            worst = worst.max((a - b).abs() / b);
        }
        assert!(worst < 5e-7, "relative error {worst}");
        assert_eq!(exp(-200.0), exp(-87.0));
    }

    #[test]
    fn lstm_cell_backward_matches_finite_differences() {
        let n = 3;
        let pre: Vec<f32> = (0..4 * n).map(|x| ((x * 7) % 11) as f32 * 0.2 - 1.0).collect();
        let cp = [0.3f32, -0.5, 0.8];
        let (wh, wc) = ([0.5f32, -1.0, 0.7], [0.2f32, 0.4, -0.6]);
        let loss = |pre: &[f32], cp: &[f32]| -> f64 {
            let (mut g, mut c, mut h) = (pre.to_vec(), vec![0.0; n], vec![0.0; n]);
            lstm_cell(&mut g, Some(cp), &mut c, &mut h);
            (0..n).map(|j| f64::from(h[j] * wh[j] + c[j] * wc[j])).sum()
        };
        let (mut g, mut c, mut h) = (pre.clone(), vec![0.0; n], vec![0.0; n]);
        lstm_cell(&mut g, Some(&cp), &mut c, &mut h);
        let mut dc = wc.to_vec();
        let mut dg = vec![0.0; 4 * n];
        lstm_cell_backward(&g, Some(&cp), &c, &wh, &mut dc, &mut dg);
        for x in 0..4 * n {
            let (mut hi, mut lo) = (pre.clone(), pre.clone());
            hi[x] += 1e-3;
            lo[x] -= 1e-3;
            let num = (loss(&hi, &cp) - loss(&lo, &cp)) / 2e-3;
            assert!((num - f64::from(dg[x])).abs() < 1e-3, "gate {x}: {num} vs {}", dg[x]);
        }
        for j in 0..n {
            let (mut hi, mut lo) = (cp, cp);
            hi[j] += 1e-3;
            lo[j] -= 1e-3;
            let num = (loss(&pre, &hi) - loss(&pre, &lo)) / 2e-3;
            assert!((num - f64::from(dc[j])).abs() < 1e-3, "c_prev {j}: {num} vs {}", dc[j]);
        }
    }

    #[test]
    fn matmul_handles_transposed_and_offset_views() {
        // a: 2×3, b: 3×2 stored transposed (2×3), dst 2×2 inside a wider buffer.
        let a = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        let bt = [1.0, 0.0, -1.0, 2.0, 1.0, 0.0];
        let mut dst = vec![10.0; 6];
        matmul(&mut dst, 1, 3, true, (2, 2, 3), MatRef::rows(&a, 3), MatRef::rows(&bt, 3).t(), 2.0);
        // a·b = [[-2, 4], [-2, 13]]; doubled and added to 10.
        assert_eq!(dst, vec![10.0, 6.0, 18.0, 10.0, 6.0, 36.0]);
    }

    #[test]
    fn layer_norm_backward_matches_finite_differences() {
        let x: Vec<f32> = (0..12).map(|i| ((i * 7) % 5) as f32 * 0.3 - 0.4).collect();
        let gamma = [0.5, 1.5, -1.0, 2.0];
        let beta = [0.1, 0.0, 0.2, -0.3];
        let dy: Vec<f32> = (0..12).map(|i| ((i * 3) % 7) as f32 * 0.1 - 0.2).collect();
        let loss = |x: &[f32]| -> f64 {
            let (y, _) = layer_norm(x, None, &gamma, Some(&beta), 1e-5, false);
            y.iter().zip(&dy).map(|(a, b)| f64::from(a * b)).sum()
        };
        let (_, cache) = layer_norm(&x, None, &gamma, Some(&beta), 1e-5, true);
        let (mut dg, mut db) = ([0.0; 4], [0.0; 4]);
        let mut dx = vec![7.0; 12];
        layer_norm_backward(&dy, &cache, &gamma, &mut dg, Some(&mut db), &mut dx, false);
        for i in 0..x.len() {
            let (mut hi, mut lo) = (x.clone(), x.clone());
            hi[i] += 1e-3;
            lo[i] -= 1e-3;
            let num = (loss(&hi) - loss(&lo)) / 2e-3;
            assert!((num - f64::from(dx[i])).abs() < 2e-3, "dx[{i}]: {num} vs {}", dx[i]);
        }
        assert!((db[0] - (dy[0] + dy[4] + dy[8])).abs() < 1e-6);
    }

    #[test]
    fn transposed_causal_softmax_normalises_each_query_over_its_past() {
        // Scores s[i][j] = i + j for 3 queries; stored transposed with row stride 16:
        // st[j·16 + i], padding columns filled with garbage.
        let mut st = vec![f32::NAN; 3 * 16];
        for j in 0..3 {
            for i in 0..3 {
                st[j * 16 + i] = (i + j) as f32;
            }
        }
        causal_softmax_t(&mut st, 3, 0.5);
        // Query 0 sees key 0 only; query 1 keys 0, 1; keys after the query get 0.
        assert_eq!((st[0], st[16], st[32]), (1.0, 0.0, 0.0));
        assert!((st[1] + st[17] - 1.0).abs() < 1e-6 && st[33] == 0.0);
        let e = [2.0f32, 3.0, 4.0].map(|v| (0.5 * v).exp());
        let total: f32 = e.iter().sum();
        assert!((st[34] - e[2] / total).abs() < 1e-6);
        assert!(st.iter().enumerate().all(|(x, v)| x % 16 < 3 || *v == 0.0), "padding zeroed");
    }

    #[test]
    fn transposed_softmax_backward_matches_finite_differences() {
        let (l, lp) = (4, 16);
        let mut scores = vec![0.0f32; l * lp];
        let mut w = vec![0.0f32; l * lp];
        for x in 0..l * lp {
            scores[x] = ((x * 5) % 7) as f32 * 0.3;
            w[x] = if x % lp < l { ((x * 3) % 5) as f32 * 0.2 - 0.4 } else { 0.0 };
        }
        let loss = |s: &[f32]| -> f64 {
            let mut p = s.to_vec();
            causal_softmax_t(&mut p, l, 0.7);
            p.iter().zip(&w).map(|(a, b)| f64::from(a * b)).sum()
        };
        let mut p = scores.clone();
        causal_softmax_t(&mut p, l, 0.7);
        let mut g = w.clone();
        causal_softmax_t_backward(&mut g, &p, l);
        for x in (0..l * lp).filter(|x| x % lp < l) {
            let (mut hi, mut lo) = (scores.clone(), scores.clone());
            hi[x] += 1e-3;
            lo[x] -= 1e-3;
            // The backward gives d/d(scaled score); the loss sees raw scores (× 0.7).
            let num = (loss(&hi) - loss(&lo)) / 2e-3 / 0.7;
            assert!((num - f64::from(g[x])).abs() < 1e-3, "{x}: {num} vs {}", g[x]);
        }
    }
}
