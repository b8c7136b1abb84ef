//! LayerNorm (with the residual combine fused in) and its backward pass.

use super::*;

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
    ///
    /// Three passes over all rows (combine, statistics, affine) rather than one row at a time:
    /// each row's arithmetic is the same, but a row's statistics are a chain of dependent
    /// reductions, divides and a root, and in a pass of their own the chains of successive rows
    /// overlap in the CPU instead of waiting on each other.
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
        let mut xhat = Buf::scratch(x.len());
        match res {
            Some(Residual { y: res, bias: Some(b) }) => {
                for ((h, x), y) in xhat.chunks_exact_mut(d).zip(x.chunks_exact(d)).zip(res.chunks_exact(d)) {
                    for (((h, x), y), b) in h.iter_mut().zip(x).zip(y).zip(b) {
                        *h = x + (y + b).max(0.0);
                    }
                }
            }
            Some(Residual { y: res, bias: None }) => {
                for ((h, x), y) in xhat.iter_mut().zip(x).zip(&res[..x.len()]) {
                    *h = x + y.max(0.0);
                }
            }
            None => xhat.copy_from_slice(x),
        }
        let mut rstd = vec![0.0; rows];
        if d == 16 {
            row_statistics::<16>(&mut xhat, &mut rstd, eps);
        } else {
            for (xh, s) in xhat.chunks_exact_mut(d).zip(rstd.iter_mut()) {
                *s = center(xh, eps);
            }
        }
        let mut y = Buf::scratch(x.len());
        for ((out, xh), s) in y.chunks_exact_mut(d).zip(xhat.chunks_exact_mut(d)).zip(&rstd) {
            match beta {
                Some(beta) => {
                    for (((o, h), g), b) in out.iter_mut().zip(xh.iter_mut()).zip(gamma).zip(beta) {
                        *h *= s;
                        *o = *h * g + b;
                    }
                }
                None => {
                    for ((o, h), g) in out.iter_mut().zip(xh.iter_mut()).zip(gamma) {
                        *h *= s;
                        *o = *h * g;
                    }
                }
            }
        }
        if !keep {
            xhat.clear();
            rstd.clear();
        }
        (y, NormCache { xhat, rstd })
    }
}

/// Subtracts the row's mean and returns `1 / sqrt(var + ε)`.
#[inline(always)]
fn center(xh: &mut [f32], eps: f32) -> f32 {
    let d = xh.len() as f32;
    let mean = sum(xh) / d;
    for v in xh.iter_mut() {
        *v -= mean;
    }
    1.0 / (dot(xh, xh) / d + eps).sqrt()
}

/// [`center`] on every row of width `D`, known at compile time (the reductions unroll).
#[inline(always)]
fn row_statistics<const D: usize>(xhat: &mut [f32], rstd: &mut [f32], eps: f32) {
    for (xh, s) in xhat.chunks_exact_mut(D).zip(rstd.iter_mut()) {
        let xh: &mut [f32; D] = xh.try_into().expect("rows of width D");
        *s = center(xh, eps);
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
        for (g, xh) in dy.chunks_exact(d).zip(cache.xhat.chunks_exact(d)) {
            for j in 0..d {
                dgamma[j] += g[j] * xh[j];
            }
        }
        // As in the forward, the rows' reductions in a pass of their own overlap.
        if d == 16 {
            norm_input_grads::<16>(dy, cache, gamma, dx, accumulate);
        } else {
            let mut dxhat = vec![0.0; d];
            for r in 0..rows {
                let span = r * d..(r + 1) * d;
                let out = &mut dx[span.clone()];
                input_grad(&dy[span.clone()], &cache.xhat[span], gamma, cache.rstd[r], &mut dxhat, out, accumulate);
            }
        }
    }
}

/// One row of the LayerNorm backward's `dx` (written, or added with `accumulate`), with
/// `dxhat` as scratch: `s · (ĝ − mean(ĝ) − x̂ · mean(ĝ ⊙ x̂))` for `ĝ = g ⊙ γ`.
#[inline(always)]
fn input_grad(
    g: &[f32],
    xh: &[f32],
    gamma: &[f32],
    s: f32,
    dxhat: &mut [f32],
    out: &mut [f32],
    accumulate: bool,
) {
    let d = gamma.len();
    for j in 0..d {
        dxhat[j] = g[j] * gamma[j];
    }
    let (m1, m2) = (sum(dxhat), dot(dxhat, xh));
    let (m1, m2) = (m1 / d as f32, m2 / d as f32);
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

/// [`input_grad`] on every row of width `D`, known at compile time.
#[inline(always)]
fn norm_input_grads<const D: usize>(
    dy: &[f32],
    cache: &NormCache,
    gamma: &[f32],
    dx: &mut [f32],
    accumulate: bool,
) {
    let gamma: &[f32; D] = gamma.try_into().expect("width D");
    let mut dxhat = [0.0f32; D];
    let rows = dy.chunks_exact(D).zip(cache.xhat.chunks_exact(D)).zip(dx.chunks_exact_mut(D));
    for (((g, xh), out), s) in rows.zip(&cache.rstd) {
        let (g, xh): (&[f32; D], &[f32; D]) = (g.try_into().unwrap(), xh.try_into().unwrap());
        let out: &mut [f32; D] = out.try_into().unwrap();
        input_grad(g, xh, gamma, *s, &mut dxhat, out, accumulate);
    }
}
