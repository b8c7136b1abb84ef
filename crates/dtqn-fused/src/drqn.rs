//! DRQN's training update on burn-flex without autodiff (see the crate's docs): the
//! input projection of every step in one product, the recurrence as one `[B, h] · [h, 4h]`
//! product per step, the gate nonlinearities and the cell update fused per row, and the
//! backward pass through time written out.

use crate::HostNet;
use crate::host::{EmbeddingCache, GradList, HostEmbedding, HostHead, HostParam};
use crate::kernels::{Buf, MatRef, add_bias, col_sums, lstm_cell, lstm_cell_backward, matmul};
use dtqn_baselines::RecurrentQNet;

/// A DRQN on the host.
pub(crate) struct HostDrqn {
    embedding: HostEmbedding,
    w_ih: HostParam,
    w_hh: HostParam,
    b_ih: HostParam,
    b_hh: HostParam,
    head: HostHead,
    hidden: usize,
    pad_value: f32,
    fill_padding: bool,
}

pub(crate) struct Cache {
    embedding: EmbeddingCache,
    /// LSTM inputs `[n, d_in]`.
    x: Buf,
    /// Gate activations `[n, 4h]`.
    gates: Buf,
    c: Buf,
    h: Buf,
    /// The head input (h, or the padding value at padded positions) `[n, h]`.
    out: Buf,
    hid: Buf,
}

impl HostDrqn {
    /// Why the fused passes cannot run `net` (ADRQN's previous-action embedding, DARQN's soft
    /// attention), if they cannot.
    pub(crate) fn unsupported(net: &RecurrentQNet) -> Result<(), &'static str> {
        if net.action_embedding.is_some() {
            return Err("ADRQN has no fused update");
        }
        if net.attention.is_some() {
            return Err("DARQN has no fused update");
        }
        Ok(())
    }

    /// The host copy of `net`, or why the fused passes cannot run it.
    pub(crate) fn new(net: &RecurrentQNet) -> Result<Self, &'static str> {
        Self::unsupported(net)?;
        Ok(Self {
            embedding: HostEmbedding::new(&net.embedding),
            w_ih: HostParam::new(&net.lstm.weight_ih),
            w_hh: HostParam::new(&net.lstm.weight_hh),
            b_ih: HostParam::new(&net.lstm.bias_ih),
            b_hh: HostParam::new(&net.lstm.bias_hh),
            head: HostHead::new(&net.head.hidden, &net.head.out),
            hidden: net.lstm.hidden(),
            pad_value: net.pad_value,
            fill_padding: net.fill_padding,
        })
    }

    /// Q-values `[B·L, A]` of windows `obs` from a zero state, padded positions' LSTM outputs
    /// replaced by the padding value.
    fn run(&self, obs: &[f32], valid: &[f32], b: usize, l: usize) -> (Buf, Cache) {
        let (n, h) = (b * l, self.hidden);
        let g4 = 4 * h;
        let (x, embedding) = self.embedding.forward(obs, n);
        let d_in = x.len() / n;
        let bias: Vec<f32> =
            self.b_ih.value.iter().zip(&self.b_hh.value).map(|(a, b)| a + b).collect();
        let mut gates = Buf::scratch(n * g4);
        let all = (n, g4, d_in);
        matmul(
            &mut gates,
            0,
            g4,
            false,
            all,
            MatRef::rows(&x, d_in),
            MatRef::rows(&self.w_ih.value, g4),
            1.0,
        );
        add_bias(&mut gates, &bias, false);
        let mut c = Buf::scratch(n * h);
        let mut hs = Buf::scratch(n * h);
        for t in 0..l {
            if t > 0 {
                // gates[·, t] += h[·, t−1] · W_hh, rows L apart.
                let prev = MatRef::rows(&hs, l * h).at((t - 1) * h);
                let w = MatRef::rows(&self.w_hh.value, g4);
                matmul(&mut gates, t * g4, l * g4, true, (b, g4, h), prev, w, 1.0);
            }
            for bi in 0..b {
                let r = bi * l + t;
                let (c_before, c_rest) = c.split_at_mut(r * h);
                let c_prev = (t > 0).then(|| &c_before[(r - 1) * h..]);
                lstm_cell(
                    &mut gates[r * g4..(r + 1) * g4],
                    c_prev,
                    &mut c_rest[..h],
                    &mut hs[r * h..(r + 1) * h],
                );
            }
        }
        let mut out = Buf::copy(&hs);
        if self.fill_padding {
            for (row, v) in out.chunks_exact_mut(h).zip(valid) {
                if *v == 0.0 {
                    row.fill(self.pad_value);
                }
            }
        }
        let (hid, q) = self.head.forward(&out);
        (q, Cache { embedding, x, gates, c, h: hs, out, hid })
    }

    fn grads(&self, cache: &Cache, dq: &[f32], valid: &[f32], b: usize, l: usize) -> GradList {
        let (n, h) = (b * l, self.hidden);
        let g4 = 4 * h;
        let mut list = GradList::default();
        let mut dh = self.head.backward(&cache.out, &cache.hid, dq, &mut list);
        if self.fill_padding {
            for (row, v) in dh.chunks_exact_mut(h).zip(valid) {
                if *v == 0.0 {
                    row.fill(0.0);
                }
            }
        }
        let mut dgates = Buf::scratch(n * g4);
        let mut dc = vec![0.0f32; b * h];
        let mut dh_rec = Buf::zeros(b * h);
        let mut dh_t = vec![0.0f32; h];
        for t in (0..l).rev() {
            for bi in 0..b {
                let r = bi * l + t;
                for ((o, a), c) in
                    dh_t.iter_mut().zip(&dh[r * h..(r + 1) * h]).zip(&dh_rec[bi * h..(bi + 1) * h])
                {
                    *o = a + c;
                }
                let c_prev = (t > 0).then(|| &cache.c[(r - 1) * h..r * h]);
                lstm_cell_backward(
                    &cache.gates[r * g4..(r + 1) * g4],
                    c_prev,
                    &cache.c[r * h..(r + 1) * h],
                    &dh_t,
                    &mut dc[bi * h..(bi + 1) * h],
                    &mut dgates[r * g4..(r + 1) * g4],
                );
            }
            if t > 0 {
                // dh[·, t−1] += dgates[·, t] · W_hhᵀ.
                let dg = MatRef::rows(&dgates, l * g4).at(t * g4);
                let wt = MatRef::rows(&self.w_hh.value, g4).t();
                matmul(&mut dh_rec, 0, h, false, (b, h, g4), dg, wt, 1.0);
            }
        }
        // dW_hh = Σ_t h_{t−1}ᵀ · dgates_t: h shifted down one step within each window.
        let mut h_prev = Buf::scratch(n * h);
        for bi in 0..b {
            let base = bi * l * h;
            h_prev[base..base + h].fill(0.0);
            h_prev[base + h..base + l * h].copy_from_slice(&cache.h[base..base + (l - 1) * h]);
        }
        let mut dw_hh = vec![0.0; self.w_hh.value.len()];
        let dg_all = MatRef::rows(&dgates, g4);
        matmul(&mut dw_hh, 0, g4, false, (h, g4, n), MatRef::rows(&h_prev, h).t(), dg_all, 1.0);
        let d_in = cache.x.len() / n;
        let mut dw_ih = vec![0.0; self.w_ih.value.len()];
        matmul(
            &mut dw_ih,
            0,
            g4,
            false,
            (d_in, g4, n),
            MatRef::rows(&cache.x, d_in).t(),
            dg_all,
            1.0,
        );
        let mut db = vec![0.0; g4];
        col_sums(&dgates, g4, &mut db);
        let mut dx = Buf::scratch(n * d_in);
        let w_ih_t = MatRef::rows(&self.w_ih.value, g4).t();
        matmul(&mut dx, 0, d_in, false, (n, d_in, g4), dg_all, w_ih_t, 1.0);
        list.push(&self.w_hh, dw_hh);
        list.push(&self.w_ih, dw_ih);
        list.push(&self.b_ih, db.clone());
        list.push(&self.b_hh, db);
        self.embedding.backward(&cache.embedding, &dx, n, &mut list);
        list
    }
}

impl HostNet for HostDrqn {
    type Cache = Cache;

    fn forward(&self, obs: &[f32], valid: &[f32], b: usize, l: usize, _: bool) -> (Buf, Cache) {
        self.run(obs, valid, b, l)
    }

    fn backward(&self, cache: &Cache, dq: &[f32], valid: &[f32], b: usize, l: usize) -> GradList {
        self.grads(cache, dq, valid, b, l)
    }

    fn n_actions(&self) -> usize {
        self.head.out.d_out
    }
}
