//! DTQN's GRU-type combine gate (GTrXL's; `dtqn_model::gate::GruGate`) on host buffers: its
//! forward with the activations the backward needs, and the backward.
//!
//! With `x` the skip stream and `y` the sublayer output (rows of width `d`):
//! `r = σ(y·W_r + x·U_r)`, `z = σ(y·W_z + b_z + x·U_z)`, `h = tanh(y·W_g + (r ⊙ x)·U_g)`,
//! `out = (1 − z) ⊙ x + z ⊙ h`. The three maps of `y` run as one product with
//! `[W_r | W_z | W_g]`, the two of `x` as one with `[U_r | U_z]` (packed once per host copy);
//! the elementwise passes are `kernels/gru.rs`'s.

use crate::host::{GradList, HostParam};
use crate::kernels::{
    Buf, MatRef, add_bias, col_sums, gru_combine, gru_combine_backward, gru_gates,
    gru_reset_backward, matmul,
};
use burn::nn::Linear;
use dtqn_model::gate::GruGate;

/// One gate on the host: the six weights (for their gradients' ids) and their packed forms.
pub(crate) struct HostGate {
    d: usize,
    /// `W_r`, `W_z`, `W_g`, each `[d, d]`.
    w: [HostParam; 3],
    /// `U_r`, `U_z`.
    u: [HostParam; 2],
    u_g: HostParam,
    /// `b_z` (the only bias), if the gate has it.
    b_z: Option<HostParam>,
    /// `[W_r | W_z | W_g]`, `[d, 3d]`.
    w_packed: Vec<f32>,
    /// `[U_r | U_z]`, `[d, 2d]`.
    u_packed: Vec<f32>,
    /// `[0 | b_z | 0]`, the packed product's bias, if the gate has `b_z`.
    bias: Option<Vec<f32>>,
}

/// What [`HostGate::backward`] needs from a forward.
pub(crate) struct GateCache {
    x: Buf,
    y: Buf,
    r: Buf,
    z: Buf,
    /// `r ⊙ x`.
    rx: Buf,
    h: Buf,
}

/// Weights `[d, d]` side by side: `[d, parts.len()·d]`.
fn pack(parts: &[&HostParam], d: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(d * d * parts.len());
    for i in 0..d {
        for p in parts {
            out.extend_from_slice(&p.value[i * d..(i + 1) * d]);
        }
    }
    out
}

/// Column block `k` (of width `d`) of a `[d, parts·d]` gradient.
fn block(packed: &[f32], d: usize, parts: usize, k: usize) -> Vec<f32> {
    packed.chunks_exact(parts * d).flat_map(|row| &row[k * d..(k + 1) * d]).copied().collect()
}

impl HostGate {
    pub(crate) fn new(g: &GruGate) -> Self {
        let weight = |l: &Linear| HostParam::new(&l.weight);
        let d = g.w_r.weight.dims()[0];
        let w = [weight(&g.w_r), weight(&g.w_z), weight(&g.w_g)];
        let u = [weight(&g.u_r), weight(&g.u_z)];
        let b_z = g.w_z.bias.as_ref().map(HostParam::new);
        Self {
            d,
            w_packed: pack(&[&w[0], &w[1], &w[2]], d),
            u_packed: pack(&[&u[0], &u[1]], d),
            bias: b_z.as_ref().map(|b| [vec![0.0; d], b.value.clone(), vec![0.0; d]].concat()),
            w,
            u,
            u_g: weight(&g.u_g),
            b_z,
        }
    }

    /// The gate's output for skip stream `x` and sublayer output `y` (`[rows, d]` each), and
    /// the cache for [`HostGate::backward`] (which keeps `x` and `y`).
    pub(crate) fn forward(&self, x: Buf, y: Buf) -> (Buf, GateCache) {
        let d = self.d;
        let n = x.len() / d;
        let mut ay = Buf::scratch(n * 3 * d);
        let (wp, up) = (MatRef::rows(&self.w_packed, 3 * d), MatRef::rows(&self.u_packed, 2 * d));
        matmul(&mut ay, 0, 3 * d, false, (n, 3 * d, d), MatRef::rows(&y, d), wp, 1.0);
        if let Some(b) = &self.bias {
            add_bias(&mut ay, b, false);
        }
        let mut ax = Buf::scratch(n * 2 * d);
        matmul(&mut ax, 0, 2 * d, false, (n, 2 * d, d), MatRef::rows(&x, d), up, 1.0);
        let (mut r, mut z, mut rx) =
            (Buf::scratch(n * d), Buf::scratch(n * d), Buf::scratch(n * d));
        gru_gates(d, &ay, &ax, &x, &mut r, &mut z, &mut rx);
        let mut hg = Buf::scratch(n * d);
        let ug = MatRef::rows(&self.u_g.value, d);
        matmul(&mut hg, 0, d, false, (n, d, d), MatRef::rows(&rx, d), ug, 1.0);
        let (mut h, mut out) = (Buf::scratch(n * d), Buf::scratch(n * d));
        gru_combine(d, &ay, &hg, &x, &z, &mut h, &mut out);
        (out, GateCache { x, y, r, z, rx, h })
    }

    /// `(dx, dy)` for `dout`, the output gradient of the cached forward; the six maps'
    /// gradients go to `list` (which adds them up where a gate is shared by several layers).
    pub(crate) fn backward(&self, c: &GateCache, dout: &[f32], list: &mut GradList) -> (Buf, Buf) {
        let d = self.d;
        let n = dout.len() / d;
        let (mut dx, mut dpre) = (Buf::scratch(n * d), Buf::scratch(n * 3 * d));
        gru_combine_backward(d, dout, &c.x, &c.z, &c.h, &mut dx, &mut dpre);
        // Through U_g: dU_g = (r ⊙ x)ᵀ·dh, d(r ⊙ x) = dh·U_gᵀ.
        let dh = MatRef::rows(&dpre, 3 * d).at(2 * d);
        let mut du_g = vec![0.0; d * d];
        matmul(&mut du_g, 0, d, false, (d, d, n), MatRef::rows(&c.rx, d).t(), dh, 1.0);
        let mut drx = Buf::scratch(n * d);
        let ug = MatRef::rows(&self.u_g.value, d).t();
        matmul(&mut drx, 0, d, false, (n, d, d), dh, ug, 1.0);
        gru_reset_backward(d, &drx, &c.x, &c.r, &mut dx, &mut dpre);
        // The packed maps: dW = yᵀ·[dr | dz | dh], dy = dpre·Wᵀ; dU = xᵀ·[dr | dz], dx += ….
        // `pre` read `2d` wide is `[dr | dz]`.
        let pre = MatRef::rows(&dpre, 3 * d);
        let mut dw = vec![0.0; d * 3 * d];
        matmul(&mut dw, 0, 3 * d, false, (d, 3 * d, n), MatRef::rows(&c.y, d).t(), pre, 1.0);
        let mut dy = Buf::scratch(n * d);
        let wt = MatRef::rows(&self.w_packed, 3 * d).t();
        matmul(&mut dy, 0, d, false, (n, d, 3 * d), pre, wt, 1.0);
        let mut du = vec![0.0; d * 2 * d];
        matmul(&mut du, 0, 2 * d, false, (d, 2 * d, n), MatRef::rows(&c.x, d).t(), pre, 1.0);
        let ut = MatRef::rows(&self.u_packed, 2 * d).t();
        matmul(&mut dx, 0, d, true, (n, d, 2 * d), pre, ut, 1.0);
        for (k, p) in self.w.iter().enumerate() {
            list.push(p, block(&dw, d, 3, k));
        }
        for (k, p) in self.u.iter().enumerate() {
            list.push(p, block(&du, d, 2, k));
        }
        list.push(&self.u_g, du_g);
        if let Some(b) = &self.b_z {
            let dz: Vec<f32> =
                dpre.chunks_exact(3 * d).flat_map(|r| &r[d..2 * d]).copied().collect();
            let mut db = vec![0.0; d];
            col_sums(&dz, d, &mut db);
            list.push(b, db);
        }
        (dx, dy)
    }
}
