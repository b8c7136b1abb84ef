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
