//! The GRU-type combine gate's elementwise passes (DTQN's `GruGate`) on packed
//! pre-activations, rows of width `d`: `ay = y·[W_r | W_z | W_g]` (`[n, 3d]`) and
//! `ax = x·[U_r | U_z]` (`[n, 2d]`); the backward writes the pre-activation gradients packed
//! the same way (`dpre = [dr | dz | dh]`, `[n, 3d]`, whose first `2d` columns are `ax`'s).

use super::*;

multiversion! {
    /// `r = σ(ay_r + ax_r)`, `z = σ(ay_z + ax_z)` and `rx = r ⊙ x` (`[n, d]` each; `ay`
    /// holds `b_z` already).
    pub fn gru_gates(
        d: usize,
        ay: &[f32],
        ax: &[f32],
        x: &[f32],
        r: &mut [f32],
        z: &mut [f32],
        rx: &mut [f32],
    ) {
        for i in 0..x.len() / d {
            let (ay, ax, x) = (&ay[i * 3 * d..], &ax[i * 2 * d..], &x[i * d..(i + 1) * d]);
            let s = i * d..(i + 1) * d;
            let (r, z, rx) = (&mut r[s.clone()], &mut z[s.clone()], &mut rx[s]);
            for j in 0..d {
                r[j] = sigmoid(ay[j] + ax[j]);
                z[j] = sigmoid(ay[d + j] + ax[d + j]);
                rx[j] = r[j] * x[j];
            }
        }
    }
}

multiversion! {
    /// `h = tanh(ay_g + hg)` (`hg = (r ⊙ x)·U_g`) and `out = (1 − z) ⊙ x + z ⊙ h`.
    pub fn gru_combine(
        d: usize,
        ay: &[f32],
        hg: &[f32],
        x: &[f32],
        z: &[f32],
        h: &mut [f32],
        out: &mut [f32],
    ) {
        for i in 0..x.len() / d {
            let ay = &ay[i * 3 * d + 2 * d..(i + 1) * 3 * d];
            let s = i * d..(i + 1) * d;
            let (hg, x, z) = (&hg[s.clone()], &x[s.clone()], &z[s.clone()]);
            let (h, out) = (&mut h[s.clone()], &mut out[s]);
            for j in 0..d {
                h[j] = tanh(ay[j] + hg[j]);
                out[j] = (1.0 - z[j]) * x[j] + z[j] * h[j];
            }
        }
    }
}

multiversion! {
    /// From the output gradient `g`: `dx = g ⊙ (1 − z)` (the skip path), and `dpre`'s `dz`
    /// (`g ⊙ (h − x) ⊙ z(1 − z)`) and `dh` (`g ⊙ z ⊙ (1 − h²)`) columns.
    pub fn gru_combine_backward(
        d: usize,
        g: &[f32],
        x: &[f32],
        z: &[f32],
        h: &[f32],
        dx: &mut [f32],
        dpre: &mut [f32],
    ) {
        for i in 0..x.len() / d {
            let s = i * d..(i + 1) * d;
            let (g, x, z, h) = (&g[s.clone()], &x[s.clone()], &z[s.clone()], &h[s.clone()]);
            let dx = &mut dx[s];
            let dpre = &mut dpre[i * 3 * d + d..(i + 1) * 3 * d];
            for j in 0..d {
                dx[j] = g[j] * (1.0 - z[j]);
                dpre[j] = g[j] * (h[j] - x[j]) * z[j] * (1.0 - z[j]);
                dpre[d + j] = g[j] * z[j] * (1.0 - h[j] * h[j]);
            }
        }
    }
}

multiversion! {
    /// From `drx`, the gradient of `r ⊙ x`: `dx += drx ⊙ r`, and `dpre`'s `dr` columns
    /// (`drx ⊙ x ⊙ r(1 − r)`).
    pub fn gru_reset_backward(
        d: usize,
        drx: &[f32],
        x: &[f32],
        r: &[f32],
        dx: &mut [f32],
        dpre: &mut [f32],
    ) {
        for i in 0..x.len() / d {
            let s = i * d..(i + 1) * d;
            let (drx, x, r) = (&drx[s.clone()], &x[s.clone()], &r[s.clone()]);
            let dx = &mut dx[s];
            let dpre = &mut dpre[i * 3 * d..i * 3 * d + d];
            for j in 0..d {
                dx[j] += drx[j] * r[j];
                dpre[j] = drx[j] * x[j] * r[j] * (1.0 - r[j]);
            }
        }
    }
}
