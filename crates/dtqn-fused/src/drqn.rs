//! The LSTM baselines' training update on burn-flex without autodiff (see the crate's docs):
//! DRQN, ADRQN (the previous action's embedding appended to the features) and DARQN (soft
//! attention between the features and the LSTM, `soft_attention.rs`). Without attention the
//! input projection of every step is one product; the recurrence is one `[B, h] · [h, 4h]`
//! product per step, the gate nonlinearities and the cell update fused per row, and the
//! backward pass through time written out.

use crate::host::{EmbeddingCache, GradList, HostEmbedding, HostHead, HostParam};
use crate::kernels::{Buf, MatRef, add_bias, col_sums, lstm_cell, lstm_cell_backward, matmul};
use crate::soft_attention::{AttentionCache, HostSoftAttention};
use crate::{HostNet, Inputs};
use dtqn_baselines::RecurrentQNet;

/// A DRQN, ADRQN or DARQN on the host.
pub(crate) struct HostDrqn {
    embedding: HostEmbedding,
    /// ADRQN's previous-action table `[A, e]`.
    action: Option<HostParam>,
    /// DARQN's soft attention.
    attention: Option<HostSoftAttention>,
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
    /// The features `[n, d_in]`: the embedding, with the previous action's appended (ADRQN).
    x: Buf,
    /// What the LSTM received where that is not `x` (DARQN), and the attention's cache.
    attention: Option<(Buf, AttentionCache)>,
    /// Previous actions `[n]` (ADRQN; `-1` = none, the zero vector).
    prev: Vec<i64>,
    /// Gate activations `[n, 4h]`.
    gates: Buf,
    c: Buf,
    h: Buf,
    /// The head input (h, or the padding value at padded positions) `[n, h]`.
    out: Buf,
    hid: Buf,
}

impl HostDrqn {
    /// Every DRQN, ADRQN and DARQN has a fused form.
    pub(crate) fn unsupported(_net: &RecurrentQNet) -> Result<(), &'static str> {
        Ok(())
    }

    /// The host copy of `net`, or why the fused passes cannot run it.
    pub(crate) fn new(net: &RecurrentQNet) -> Result<Self, &'static str> {
        Self::unsupported(net)?;
        Ok(Self {
            embedding: HostEmbedding::new(&net.embedding),
            action: net.action_embedding.as_ref().map(|e| HostParam::new(&e.weight)),
            attention: net.attention.as_ref().map(HostSoftAttention::new),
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

    /// The LSTM features `[n, d_in]`: the embedding of `obs`, with the embedding of each
    /// row's previous action appended for ADRQN (zeros where it is `-1`).
    fn features(&self, obs: &[f32], prev: &[i64], n: usize) -> (Buf, EmbeddingCache) {
        let (emb, cache) = self.embedding.forward(obs, n);
        let Some(table) = &self.action else { return (emb, cache) };
        let (d, e) = (emb.len() / n, table.shape[1]);
        let mut x = Buf::with_capacity(n * (d + e));
        for (r, &a) in prev.iter().enumerate().take(n) {
            x.extend_from_slice(&emb[r * d..(r + 1) * d]);
            if a < 0 {
                x.extend(std::iter::repeat_n(0.0, e));
            } else {
                let a = a as usize;
                assert!(a < table.shape[0], "previous action {a} out of range");
                x.extend_from_slice(&table.value[a * e..(a + 1) * e]);
            }
        }
        (x, cache)
    }

    /// Q-values `[B·L, A]` of windows `obs` (previous actions `prev`) from a zero state,
    /// padded positions' LSTM outputs replaced by the padding value where the network fills
    /// them.
    fn run(&self, obs: &[f32], prev: &[i64], valid: &[f32], b: usize, l: usize) -> (Buf, Cache) {
        let (n, h) = (b * l, self.hidden);
        let g4 = 4 * h;
        let (x, embedding) = self.features(obs, prev, n);
        let d_in = x.len() / n;
        let bias: Vec<f32> =
            self.b_ih.value.iter().zip(&self.b_hh.value).map(|(a, b)| a + b).collect();
        let mut gates = Buf::scratch(n * g4);
        let mut c = Buf::scratch(n * h);
        let mut hs = Buf::scratch(n * h);
        let w_ih = MatRef::rows(&self.w_ih.value, g4);
        let mut attention = match &self.attention {
            None => {
                // Every step's input projection in one product.
                let all = (n, g4, d_in);
                matmul(&mut gates, 0, g4, false, all, MatRef::rows(&x, d_in), w_ih, 1.0);
                add_bias(&mut gates, &bias, false);
                None
            }
            Some(att) => Some((att.start(&x), Buf::scratch(n * d_in))),
        };
        for t in 0..l {
            if let (Some(att), Some((pass, z))) = (&self.attention, attention.as_mut()) {
                // The step's input depends on h_{t−1}: attention, then its projection.
                att.step(pass, &x, &hs, z, b, l, t);
                let zt = MatRef::rows(z, l * d_in).at(t * d_in);
                matmul(&mut gates, t * g4, l * g4, false, (b, g4, d_in), zt, w_ih, 1.0);
                for bi in 0..b {
                    let r = bi * l + t;
                    gates[r * g4..(r + 1) * g4].iter_mut().zip(&bias).for_each(|(g, c)| *g += c);
                }
            }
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
        let attention = match (&self.attention, attention.take()) {
            (Some(att), Some((pass, z))) => Some((z, att.finish(pass))),
            _ => None,
        };
        let prev = if self.action.is_some() { prev[..n].to_vec() } else { Vec::new() };
        (q, Cache { embedding, x, attention, prev, gates, c, h: hs, out, hid })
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
        let d_in = cache.x.len() / n;
        let w_ih_t = MatRef::rows(&self.w_ih.value, g4).t();
        let mut dgates = Buf::scratch(n * g4);
        let mut dc = vec![0.0f32; b * h];
        let mut dh_rec = Buf::zeros(b * h);
        let mut dh_t = vec![0.0f32; h];
        // DARQN: the gradients of the LSTM inputs, the scores and the attention's
        // pre-activations, row by row as the recurrence goes back.
        let mut att_grads = cache
            .attention
            .as_ref()
            .map(|_| (Buf::scratch(n * d_in), Buf::scratch(n * d_in), Buf::scratch(n * d_in)));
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
            let dg = MatRef::rows(&dgates, l * g4).at(t * g4);
            if t > 0 {
                // dh[·, t−1] = dgates[·, t] · W_hhᵀ.
                let wt = MatRef::rows(&self.w_hh.value, g4).t();
                matmul(&mut dh_rec, 0, h, false, (b, h, g4), dg, wt, 1.0);
            }
            if let (Some(att), Some((_, att_cache)), Some((dz, ds, dpre))) =
                (&self.attention, &cache.attention, att_grads.as_mut())
            {
                // dz[·, t] = dgates[·, t] · W_ihᵀ; then back through the attention, which adds
                // its share to dh[·, t−1].
                matmul(dz, t * d_in, l * d_in, false, (b, d_in, g4), dg, w_ih_t, 1.0);
                att.step_backward(att_cache, &cache.x, dz, (ds, dpre), &mut dh_rec, b, l, t);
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
        let lstm_input = match &cache.attention {
            Some((z, _)) => z,
            None => &cache.x,
        };
        let mut dw_ih = vec![0.0; self.w_ih.value.len()];
        let zt = MatRef::rows(lstm_input, d_in).t();
        matmul(&mut dw_ih, 0, g4, false, (d_in, g4, n), zt, dg_all, 1.0);
        let mut db = vec![0.0; g4];
        col_sums(&dgates, g4, &mut db);
        let mut dx = match (&self.attention, &cache.attention, &att_grads) {
            (Some(att), Some((_, att_cache)), Some((dz, ds, dpre))) => {
                let mut dx = Buf::zeros(n * d_in);
                let grads = (&ds[..], &dpre[..]);
                att.backward(att_cache, &cache.x, &h_prev, dz, grads, &mut dx, &mut list);
                dx
            }
            _ => {
                let mut dx = Buf::scratch(n * d_in);
                matmul(&mut dx, 0, d_in, false, (n, d_in, g4), dg_all, w_ih_t, 1.0);
                dx
            }
        };
        list.push(&self.w_hh, dw_hh);
        list.push(&self.w_ih, dw_ih);
        list.push(&self.b_ih, db.clone());
        list.push(&self.b_hh, db);
        if let Some(table) = &self.action {
            // ADRQN: the last e columns of dx go to the previous actions' table rows.
            let e = table.shape[1];
            let d = d_in - e;
            let mut tg = vec![0.0; table.value.len()];
            let mut demb = Buf::scratch(n * d);
            for (r, &a) in cache.prev.iter().enumerate() {
                let row = &dx[r * d_in..(r + 1) * d_in];
                demb[r * d..(r + 1) * d].copy_from_slice(&row[..d]);
                if a >= 0 {
                    let a = a as usize;
                    tg[a * e..(a + 1) * e].iter_mut().zip(&row[d..]).for_each(|(g, v)| *g += v);
                }
            }
            list.push(table, tg);
            dx = demb;
        }
        self.embedding.backward(&cache.embedding, &dx, n, &mut list);
        list
    }
}

impl HostNet for HostDrqn {
    type Cache = Cache;

    fn forward(&self, x: Inputs<'_>, b: usize, l: usize, _: bool) -> (Buf, Cache) {
        self.run(x.obs, x.prev_actions, x.valid, b, l)
    }

    fn backward(&self, cache: &Cache, dq: &[f32], valid: &[f32], b: usize, l: usize) -> GradList {
        self.grads(cache, dq, valid, b, l)
    }

    fn n_actions(&self) -> usize {
        self.head.out.d_out
    }
}
