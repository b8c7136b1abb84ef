//! Matrix products through `gemm`, linear layers and their backward passes, and the bias and
//! ReLU passes fused around them.

use super::*;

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

    /// The rows from `r` on.
    pub fn rows_from(self, r: usize) -> Self {
        self.at(r * self.rs)
    }

    /// The columns from `c` on.
    pub fn cols_from(self, c: usize) -> Self {
        self.at(c * self.cs)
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
