//! DTQN's GRU-type combine gate (GTrXL's; `dtqn_model::gate::GruGate`) on host buffers: its
//! forward with the activations the backward needs, and the backward.
//!
//! With `x` the skip stream and `y` the sublayer output (rows of width `d`):
//! `r = σ(y·W_r + x·U_r)`, `z = σ(y·W_z + b_z + x·U_z)`, `h = tanh(y·W_g + (r ⊙ x)·U_g)`,
//! `out = (1 − z) ⊙ x + z ⊙ h`.

use crate::host::{GradList, HostLinear};
use crate::kernels::{Buf, sigmoid, tanh};
use dtqn_model::gate::GruGate;

/// One gate's six linear maps on the host.
pub(crate) struct HostGate {
    w_r: HostLinear,
    u_r: HostLinear,
    w_z: HostLinear,
    u_z: HostLinear,
    w_g: HostLinear,
    u_g: HostLinear,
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

impl HostGate {
    pub(crate) fn new(g: &GruGate) -> Self {
        Self {
            w_r: HostLinear::new(&g.w_r),
            u_r: HostLinear::new(&g.u_r),
            w_z: HostLinear::new(&g.w_z),
            u_z: HostLinear::new(&g.u_z),
            w_g: HostLinear::new(&g.w_g),
            u_g: HostLinear::new(&g.u_g),
        }
    }

    /// The gate's output for skip stream `x` and sublayer output `y` (`[rows, d]` each), and
    /// the cache for [`HostGate::backward`] (which keeps `x` and `y`).
    pub(crate) fn forward(&self, x: Buf, y: Buf) -> (Buf, GateCache) {
        let mut r = self.w_r.forward(&y);
        add_then(&mut r, &self.u_r.forward(&x), sigmoid);
        let mut z = self.w_z.forward(&y);
        add_then(&mut z, &self.u_z.forward(&x), sigmoid);
        let mut rx = Buf::scratch(x.len());
        for ((o, r), x) in rx.iter_mut().zip(&r[..]).zip(&x[..]) {
            *o = r * x;
        }
        let mut h = self.w_g.forward(&y);
        add_then(&mut h, &self.u_g.forward(&rx), tanh);
        let mut out = Buf::scratch(x.len());
        for (((o, x), z), h) in out.iter_mut().zip(&x[..]).zip(&z[..]).zip(&h[..]) {
            *o = (1.0 - z) * x + z * h;
        }
        (out, GateCache { x, y, r, z, rx, h })
    }

    /// `(dx, dy)` for `dout`, the output gradient of the cached forward; the six maps'
    /// gradients go to `list` (which adds them up where a gate is shared by several layers).
    pub(crate) fn backward(&self, c: &GateCache, dout: &[f32], list: &mut GradList) -> (Buf, Buf) {
        let n = dout.len();
        let mut dx = Buf::scratch(n);
        let mut dz_pre = Buf::scratch(n);
        let mut dh_pre = Buf::scratch(n);
        for i in 0..n {
            let (x, z, h, g) = (c.x[i], c.z[i], c.h[i], dout[i]);
            dx[i] = g * (1.0 - z);
            dz_pre[i] = g * (h - x) * z * (1.0 - z);
            dh_pre[i] = g * z * (1.0 - h * h);
        }
        let mut dy = Buf::scratch(n);
        let mut drx = Buf::scratch(n);
        self.w_g.backward(&c.y, &dh_pre, Some((&mut dy, false)), list);
        self.u_g.backward(&c.rx, &dh_pre, Some((&mut drx, false)), list);
        let mut dr_pre = Buf::scratch(n);
        for i in 0..n {
            let (r, x) = (c.r[i], c.x[i]);
            dx[i] += drx[i] * r;
            dr_pre[i] = drx[i] * x * r * (1.0 - r);
        }
        self.w_z.backward(&c.y, &dz_pre, Some((&mut dy, true)), list);
        self.u_z.backward(&c.x, &dz_pre, Some((&mut dx, true)), list);
        self.w_r.backward(&c.y, &dr_pre, Some((&mut dy, true)), list);
        self.u_r.backward(&c.x, &dr_pre, Some((&mut dx, true)), list);
        (dx, dy)
    }
}

/// `a = f(a + b)` elementwise.
fn add_then(a: &mut [f32], b: &[f32], f: fn(f32) -> f32) {
    for (a, b) in a.iter_mut().zip(b) {
        *a = f(*a + b);
    }
}
