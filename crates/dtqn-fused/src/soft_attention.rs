//! DARQN's soft attention on the host, one recurrence step at a time:
//! `a_t = softmax(V tanh(U x_t + W h_{t−1}))` over the features, and what the LSTM receives
//! (`a_t`, or `a_t ⊙ x_t`). `U x_t` of every step is one product before the recurrence; the
//! step adds `W h_{t−1}`, and the backward hands `h_{t−1}` its share through `W`.

use crate::host::{GradList, HostLinear};
use crate::kernels::{Buf, MatRef, exp, matmul, tanh};
use dtqn_baselines::DarqnInput;
use dtqn_baselines::recurrent::SoftAttention;

/// A [`SoftAttention`] on the host.
pub(crate) struct HostSoftAttention {
    /// `U` (with bias).
    input: HostLinear,
    /// `W` (no bias).
    hidden: HostLinear,
    /// `V` (with bias).
    score: HostLinear,
    form: DarqnInput,
}

/// What the backward needs from a whole window's forward (`[n, w]` each, rows `b·L + t`).
pub(crate) struct AttentionCache {
    /// `tanh(U x + W h_{t−1})`.
    u: Buf,
    /// The attention weights.
    a: Buf,
}

/// The recurrence's running buffers while the forward goes step by step.
pub(crate) struct AttentionPass {
    /// `U x + b_U`, then `+ W h_{t−1}` step by step; overwritten with `tanh` of it.
    pre: Buf,
    /// Scores, overwritten with the weights.
    a: Buf,
}

impl HostSoftAttention {
    pub(crate) fn new(att: &SoftAttention) -> Self {
        Self {
            input: HostLinear::new(&att.input),
            hidden: HostLinear::new(&att.hidden),
            score: HostLinear::new(&att.score),
            form: att.form,
        }
    }

    /// Starts a pass over the LSTM features `x` (`[n, w]`): `U x + b_U` for every row.
    pub(crate) fn start(&self, x: &[f32]) -> AttentionPass {
        let n = x.len() / self.input.d_in;
        AttentionPass { pre: self.input.forward(x), a: Buf::scratch(n * self.score.d_out) }
    }

    /// Step `t` of windows `b × l`: writes the LSTM inputs of the step's rows into `z` (`[n, w]`,
    /// rows `bi·l + t`), given the features `x` and the LSTM outputs `hs` (rows of step `t − 1`
    /// read when `t > 0`).
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn step(
        &self,
        pass: &mut AttentionPass,
        x: &[f32],
        hs: &[f32],
        z: &mut [f32],
        b: usize,
        l: usize,
        t: usize,
    ) {
        let (w, h) = (self.input.d_out, self.hidden.d_in);
        if t > 0 {
            // pre[·, t] += h[·, t−1] · W, rows L apart.
            let prev = MatRef::rows(hs, l * h).at((t - 1) * h);
            let wm = MatRef::rows(&self.hidden.w.value, w);
            matmul(&mut pass.pre, t * w, l * w, true, (b, w, h), prev, wm, 1.0);
        }
        for bi in 0..b {
            let r = bi * l + t;
            pass.pre[r * w..(r + 1) * w].iter_mut().for_each(|v| *v = tanh(*v));
        }
        let u = MatRef::rows(&pass.pre, l * w).at(t * w);
        let v = MatRef::rows(&self.score.w.value, w);
        matmul(&mut pass.a, t * w, l * w, false, (b, w, w), u, v, 1.0);
        let bias = self.score.bias_or_zero();
        for bi in 0..b {
            let r = bi * l + t;
            let row = &mut pass.a[r * w..(r + 1) * w];
            row.iter_mut().zip(bias.iter()).for_each(|(s, c)| *s += c);
            let max = row.iter().fold(f32::NEG_INFINITY, |m, &s| m.max(s));
            row.iter_mut().for_each(|s| *s = exp(*s - max));
            let total: f32 = row.iter().sum();
            row.iter_mut().for_each(|s| *s /= total);
            let out = &mut z[r * w..(r + 1) * w];
            match self.form {
                DarqnInput::Weights => out.copy_from_slice(row),
                DarqnInput::Weighted => {
                    for ((o, a), xv) in out.iter_mut().zip(row.iter()).zip(&x[r * w..(r + 1) * w]) {
                        *o = a * xv;
                    }
                }
            }
        }
    }

    /// The cache of a finished pass.
    pub(crate) fn finish(&self, pass: AttentionPass) -> AttentionCache {
        AttentionCache { u: pass.pre, a: pass.a }
    }

    /// Backward of step `t`: from the gradient `dz` of the step's LSTM inputs (rows `bi·l + t`),
    /// writes the scores' gradient into `ds` and that of `U x + W h_{t−1}` into `dpre` (same
    /// rows), and adds `dpre · Wᵀ` to `dh_prev` (`[b, h]`, the gradient reaching `h_{t−1}`)
    /// when `t > 0`.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn step_backward(
        &self,
        cache: &AttentionCache,
        x: &[f32],
        dz: &[f32],
        (ds, dpre): (&mut [f32], &mut [f32]),
        dh_prev: &mut [f32],
        b: usize,
        l: usize,
        t: usize,
    ) {
        let (w, h) = (self.input.d_out, self.hidden.d_in);
        for bi in 0..b {
            let r = bi * l + t;
            let rows = r * w..(r + 1) * w;
            let (a, dzr, ds) = (&cache.a[rows.clone()], &dz[rows.clone()], &mut ds[rows.clone()]);
            // da = dz (the weights themselves) or dz ⊙ x (the weighted features).
            match self.form {
                DarqnInput::Weights => ds.copy_from_slice(dzr),
                DarqnInput::Weighted => {
                    for ((d, g), xv) in ds.iter_mut().zip(dzr).zip(&x[rows.clone()]) {
                        *d = g * xv;
                    }
                }
            }
            // Softmax: ds_j = a_j (da_j − Σ_k a_k da_k).
            let dot: f32 = ds.iter().zip(a).map(|(d, a)| d * a).sum();
            ds.iter_mut().zip(a).for_each(|(d, a)| *d = a * (*d - dot));
        }
        // Through V for the step's rows in one product, then tanh: dpre = (ds · Vᵀ) ⊙ (1 − u²).
        let dst = MatRef::rows(ds, l * w).at(t * w);
        let vt = MatRef::rows(&self.score.w.value, w).t();
        matmul(dpre, t * w, l * w, false, (b, w, w), dst, vt, 1.0);
        for bi in 0..b {
            let rows = (bi * l + t) * w..(bi * l + t + 1) * w;
            for (d, u) in dpre[rows.clone()].iter_mut().zip(&cache.u[rows]) {
                *d *= 1.0 - u * u;
            }
        }
        if t > 0 {
            // dh[·, t−1] += dpre[·, t] · Wᵀ.
            let dp = MatRef::rows(dpre, l * w).at(t * w);
            let wt = MatRef::rows(&self.hidden.w.value, w).t();
            matmul(dh_prev, 0, h, true, (b, h, w), dp, wt, 1.0);
        }
    }

    /// The parameter gradients of the whole pass into `list`, and the gradient reaching the
    /// features `x` added to `dx` (`[n, w]`), from every row's `dz`, `ds` and `dpre` (of
    /// [`HostSoftAttention::step_backward`]) and `h_prev` (the LSTM outputs shifted one step
    /// down within each window, zero at each window's start).
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn backward(
        &self,
        cache: &AttentionCache,
        x: &[f32],
        h_prev: &[f32],
        dz: &[f32],
        (ds, dpre): (&[f32], &[f32]),
        dx: &mut [f32],
        list: &mut GradList,
    ) {
        let (w, h) = (self.input.d_out, self.hidden.d_in);
        let n = x.len() / w;
        if self.form == DarqnInput::Weighted {
            for ((d, g), a) in dx.iter_mut().zip(dz).zip(cache.a.iter()) {
                *d += g * a;
            }
        }
        self.score.backward(&cache.u, ds, None, list);
        self.input.backward(x, dpre, Some((dx, true)), list);
        let mut dw = vec![0.0; self.hidden.w.value.len()];
        let hp = MatRef::rows(h_prev, h).t();
        matmul(&mut dw, 0, w, false, (h, w, n), hp, MatRef::rows(dpre, w), 1.0);
        list.push(&self.hidden.w, dw);
    }
}
