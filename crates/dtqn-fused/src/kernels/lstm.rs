//! The LSTM cell: gate nonlinearities and the cell update fused per row, and its backward pass.

use super::*;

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
