//! DTQN's forward and backward passes written out by hand on host buffers, and ATTN's: its
//! block is DTQN's identity-map block without the two LayerNorms, followed by one linear layer
//! instead of the final LayerNorm and the two-layer head (`crate::attn` makes the host copy).
//! The GRU-type combine gates, where a DTQN has them, are `crate::gate`'s.

use crate::attn16;
use crate::causal;
use crate::gate::{GateCache, HostGate};
use crate::host::{EmbeddingCache, GradList, HostEmbedding, HostHead, HostLinear, HostParam};
use crate::kernels::{
    Buf, MatRef, NormCache, Residual, add_relu, layer_norm, layer_norm_backward, padded, relu_mask,
    relu_masked, relu_masked_bias,
};
use crate::{HostNet, Inputs};
use burn::nn::{LayerNorm, Linear};
use dtqn_model::Dtqn;
use dtqn_model::attention::CausalSelfAttention;
use dtqn_model::position::{PositionEncoding, PositionKind};
use dtqn_model::transformer::LayerOrder;

/// burn's default LayerNorm ε, which every DTQN LayerNorm uses.
const LN_EPS: f32 = 1e-5;

pub(crate) struct HostNorm {
    gamma: HostParam,
    beta: Option<HostParam>,
}

impl HostNorm {
    fn new(n: &LayerNorm) -> Self {
        Self { gamma: HostParam::new(&n.gamma), beta: n.beta.as_ref().map(HostParam::new) }
    }

    fn forward(&self, x: &[f32], keep: bool) -> (Buf, NormCache) {
        self.forward_res(x, None, keep)
    }

    /// LN(x + relu(res)), keeping the backward's cache when `keep`.
    fn forward_res(&self, x: &[f32], res: Option<Residual<'_>>, keep: bool) -> (Buf, NormCache) {
        let beta = self.beta.as_ref().map(|b| b.value.as_slice());
        layer_norm(x, res, &self.gamma.value, beta, LN_EPS, keep)
    }

    /// `dx` as a new buffer; the parameter gradients go to `list`.
    fn backward(&self, dy: &[f32], c: &NormCache, list: &mut GradList) -> Buf {
        let mut dx = Buf::scratch(dy.len());
        self.backward_into(dy, c, &mut dx, false, list);
        dx
    }

    /// `dx` written into (or, with `accumulate`, added to) `dx`.
    fn backward_into(
        &self,
        dy: &[f32],
        c: &NormCache,
        dx: &mut [f32],
        accumulate: bool,
        list: &mut GradList,
    ) {
        let mut dgamma = vec![0.0; self.gamma.value.len()];
        let mut dbeta = self.beta.as_ref().map(|b| vec![0.0; b.value.len()]);
        let gamma = &self.gamma.value;
        layer_norm_backward(dy, c, gamma, &mut dgamma, dbeta.as_deref_mut(), dx, accumulate);
        list.push(&self.gamma, dgamma);
        if let (Some(p), Some(g)) = (&self.beta, dbeta) {
            list.push(p, g);
        }
    }
}

pub(crate) struct HostLayer {
    in_proj: HostLinear,
    out_proj: HostLinear,
    /// DTQN's LayerNorms (both, or neither in ATTN's block).
    norms: Option<(HostNorm, HostNorm)>,
    ffn1: HostLinear,
    ffn2: HostLinear,
}

impl HostLayer {
    /// ATTN's block (no LayerNorms) from its attention and FFN layers.
    pub(crate) fn bare(attention: &CausalSelfAttention, ffn1: &Linear, ffn2: &Linear) -> Self {
        Self {
            in_proj: HostLinear::new(&attention.in_proj),
            out_proj: HostLinear::new(&attention.out_proj),
            norms: None,
            ffn1: HostLinear::new(ffn1),
            ffn2: HostLinear::new(ffn2),
        }
    }
}

/// What turns the last block's output into Q-values.
pub(crate) enum HostOutput {
    /// DTQN: the final LayerNorm, then `Linear → ReLU → Linear`.
    NormHead(Box<(HostNorm, HostHead)>),
    /// ATTN: one linear layer.
    Linear(HostLinear),
}

/// The host copy of a position encoding's table, if it has one, and whether it is trained.
pub(crate) fn host_position(p: &PositionEncoding) -> Option<(HostParam, bool)> {
    p.table.as_ref().map(|t| (HostParam::new(t), p.kind == PositionKind::Learned))
}

/// A DTQN's (or ATTN's) parameters copied to the host, in burn's layouts.
pub(crate) struct HostDtqn {
    pub(crate) embedding: HostEmbedding,
    /// The position table and whether it is trained.
    pub(crate) position: Option<(HostParam, bool)>,
    pub(crate) layers: Vec<HostLayer>,
    /// The GRU-type gates (attention, FFN) of each layer, empty for the residual combine; the
    /// last pair serves the layers beyond it (one shared pair in the reference).
    pub(crate) gates: Vec<(HostGate, HostGate)>,
    pub(crate) output: HostOutput,
    pub(crate) heads: usize,
    /// The blocks' order (ATTN's block: `IdentityMap` without LayerNorms).
    pub(crate) order: LayerOrder,
    pub(crate) d: usize,
    pub(crate) n_actions: usize,
}

/// The activations one cached forward keeps for its backward.
struct LayerCache {
    /// The block input.
    x: Buf,
    /// The input of the q/k/v projection where it is not `x`: LN1's output in the identity-map
    /// order with LayerNorms.
    n1: Option<Buf>,
    ln1: Option<NormCache>,
    qkv: Buf,
    /// Attention probabilities, each `L × L` block transposed (`[B, heads, key, query]`), rows
    /// [`padded`]`(L)` apart.
    p: Buf,
    ctx: Buf,
    ao: Buf,
    /// The FFN input (LN1 output for post-norm, LN2 output for identity-map, `x1` in ATTN's
    /// block).
    ffn_in: Buf,
    ln2: Option<NormCache>,
    h1: Buf,
    f: Buf,
    /// The two gates' caches (attention, FFN) where the combine is gated; `ao` and `f` then
    /// hold the biased outputs after their ReLU (the gates' inputs).
    gates: Option<(GateCache, GateCache)>,
}

pub(crate) struct Cache {
    embedding: EmbeddingCache,
    layers: Vec<LayerCache>,
    /// The final LayerNorm's cache (DTQN only).
    ln_f: Option<NormCache>,
    /// The input of the output layer(s).
    z: Buf,
    /// The head's hidden activations (DTQN only).
    g: Option<Buf>,
}

impl HostDtqn {
    /// What in `net` the fused passes do not implement, if anything.
    pub(crate) fn unsupported(net: &Dtqn) -> Result<(), &'static str> {
        if net.dropout.prob != 0.0 || net.layers.iter().any(|l| l.dropout.prob != 0.0) {
            return Err("DTQN with dropout has no fused update");
        }
        if net.gates.iter().any(|g| g.attention.gru.is_some() != g.ffn.gru.is_some()) {
            return Err("DTQN with one gated and one residual combine has no fused update");
        }
        let order = net.layers.first().map_or(LayerOrder::PostNorm, |l| l.order);
        if net.layers.iter().any(|l| l.order != order) {
            return Err("DTQN with mixed layer orders has no fused update");
        }
        Ok(())
    }

    /// The host copy of `net`, or why the fused passes cannot run it.
    pub(crate) fn new(net: &Dtqn) -> Result<Self, &'static str> {
        Self::unsupported(net)?;
        let embedding = HostEmbedding::new(&net.embedding);
        let position = host_position(&net.position);
        let layers: Vec<HostLayer> = net
            .layers
            .iter()
            .map(|l| HostLayer {
                in_proj: HostLinear::new(&l.attention.in_proj),
                out_proj: HostLinear::new(&l.attention.out_proj),
                norms: Some((HostNorm::new(&l.norm1), HostNorm::new(&l.norm2))),
                ffn1: HostLinear::new(&l.ffn1),
                ffn2: HostLinear::new(&l.ffn2),
            })
            .collect();
        let order = net.layers.first().map_or(LayerOrder::PostNorm, |l| l.order);
        let gates = net
            .gates
            .iter()
            .filter_map(|g| {
                Some((HostGate::new(g.attention.gru.as_ref()?), HostGate::new(g.ffn.gru.as_ref()?)))
            })
            .collect();
        Ok(Self {
            embedding,
            gates,
            position,
            heads: net.layers.first().map_or(1, |l| l.attention.n_heads),
            order,
            d: net.head1.weight.dims()[0],
            n_actions: net.n_actions,
            layers,
            output: HostOutput::NormHead(Box::new((
                HostNorm::new(&net.norm),
                HostHead::new(&net.head1, &net.head2),
            ))),
        })
    }

    /// Q-values `[B·L, n_actions]` for windows `obs` (`[B, L, obs_dim]` row-major), and the
    /// activations for [`HostDtqn::backward`].
    fn run(&self, obs: &[f32], b: usize, l: usize, keep: bool) -> (Buf, Cache) {
        let n = b * l;
        let (mut x, embedding) = self.embedding.forward(obs, n);
        let d = self.d;
        if let Some((table, _)) = &self.position {
            for row in 0..n {
                let t = row % l;
                for (v, p) in x[row * d..(row + 1) * d].iter_mut().zip(&table.value[t * d..]) {
                    *v += p;
                }
            }
        }
        let mut layers = Vec::with_capacity(self.layers.len());
        for (i, layer) in self.layers.iter().enumerate() {
            let (y, c) = match self.gate(i) {
                Some(gate) => self.gated_layer_forward(layer, gate, x, b, l, keep),
                None => self.layer_forward(layer, x, b, l, keep),
            };
            layers.push(c);
            x = y;
        }
        let (q, ln_f, z, g) = match &self.output {
            HostOutput::NormHead(out) => {
                let (norm, head) = &**out;
                let (z, ln_f) = norm.forward(&x, keep);
                let (g, q) = head.forward(&z);
                (q, Some(ln_f), z, Some(g))
            }
            HostOutput::Linear(out) => (out.forward(&x), None, x, None),
        };
        debug_assert_eq!(q.len(), n * self.n_actions);
        (q, Cache { embedding, layers, ln_f, z, g })
    }

    /// `norm(x)` and its cache, as options (for the identity map's pre-LayerNorms).
    fn normed(norm: &HostNorm, x: &[f32], keep: bool) -> (Option<Buf>, Option<NormCache>) {
        let (y, c) = norm.forward(x, keep);
        (Some(y), Some(c))
    }

    /// What follows a gate's combine `c`: post-norm's LayerNorm (its output and cache), or in the
    /// identity map `c` itself with the cache `pre` of the LayerNorm before the sublayer.
    fn after_gate(
        post: bool,
        norm: &HostNorm,
        c: Buf,
        pre: Option<NormCache>,
        keep: bool,
    ) -> (Buf, Option<NormCache>) {
        if post {
            let (y, cache) = norm.forward(&c, keep);
            (y, Some(cache))
        } else {
            (c, pre)
        }
    }

    /// Layer `i`'s gates, if the combine is gated.
    fn gate(&self, i: usize) -> Option<&(HostGate, HostGate)> {
        self.gates.get(i.min(self.gates.len().saturating_sub(1)))
    }

    fn layer_forward(
        &self,
        w: &HostLayer,
        x: Buf,
        b: usize,
        l: usize,
        keep: bool,
    ) -> (Buf, LayerCache) {
        match self.order {
            LayerOrder::PostNorm => {
                let (norm1, norm2) = w.norms.as_ref().expect("post-norm blocks have LayerNorms");
                let qkv = w.in_proj.forward(&x);
                let (p, ctx) = self.attention(&qkv, b, l);
                // The output projection's and the FFN's biases are added inside the combine.
                let ao = w.out_proj.forward_unbiased(&ctx);
                let res = Residual { y: &ao, bias: w.out_proj.bias() };
                let (x1, ln1) = norm1.forward_res(&x, Some(res), keep);
                let h1 = w.ffn1.forward_act(&x1, true);
                let f = w.ffn2.forward_unbiased(&h1);
                let res = Residual { y: &f, bias: w.ffn2.bias() };
                let (x2, ln2) = norm2.forward_res(&x1, Some(res), keep);
                let (ln1, ln2) = (Some(ln1), Some(ln2));
                let ffn_in = x1;
                let gates = None;
                (x2, LayerCache { x, n1: None, ln1, qkv, p, ctx, ao, ffn_in, ln2, h1, f, gates })
            }
            LayerOrder::IdentityMap => {
                // Without LayerNorms (ATTN) LN1 and LN2 are the identity.
                let (n1, ln1) = w.norms.as_ref().map(|(n, _)| n.forward(&x, keep)).unzip();
                let qkv = w.in_proj.forward(n1.as_ref().map_or(&x[..], |n| &n[..]));
                let (p, ctx) = self.attention(&qkv, b, l);
                let ao = w.out_proj.forward(&ctx);
                let x1 = add_relu(&x, &ao);
                let (n2, ln2) = w.norms.as_ref().map(|(_, n)| n.forward(&x1, keep)).unzip();
                let h1 = w.ffn1.forward_act(n2.as_ref().map_or(&x1[..], |n| &n[..]), true);
                let f = w.ffn2.forward(&h1);
                let x2 = add_relu(&x1, &f);
                let ffn_in = n2.unwrap_or(x1);
                let gates = None;
                (x2, LayerCache { x, n1, ln1, qkv, p, ctx, ao, ffn_in, ln2, h1, f, gates })
            }
        }
    }

    /// [`HostDtqn::layer_forward`] with GRU-type gates `g1` (attention) and `g2` (FFN) in place
    /// of the residual: post-norm `x1 = LN1(g1(x, relu(ao)))`, `x2 = LN2(g2(x1, relu(f)))`;
    /// identity map `x1 = g1(x, relu(ao(LN1(x))))`, `x2 = g2(x1, relu(f(LN2(x1))))`.
    fn gated_layer_forward(
        &self,
        w: &HostLayer,
        (g1, g2): &(HostGate, HostGate),
        x: Buf,
        b: usize,
        l: usize,
        keep: bool,
    ) -> (Buf, LayerCache) {
        let (norm1, norm2) = w.norms.as_ref().expect("a gated DTQN block has LayerNorms");
        let post = self.order == LayerOrder::PostNorm;
        // Pre-LayerNorms (identity map only).
        let (n1, pre1) = if post { (None, None) } else { Self::normed(norm1, &x, keep) };
        let qkv = w.in_proj.forward(n1.as_ref().map_or(&x[..], |n| &n[..]));
        let (p, ctx) = self.attention(&qkv, b, l);
        let ao = w.out_proj.forward_act(&ctx, true);
        let (c1, gc1) = g1.forward(Buf::copy(&x), Buf::copy(&ao));
        let (x1, ln1) = Self::after_gate(post, norm1, c1, pre1, keep);
        let (n2, pre2) = if post { (None, None) } else { Self::normed(norm2, &x1, keep) };
        let h1 = w.ffn1.forward_act(n2.as_ref().map_or(&x1[..], |n| &n[..]), true);
        let f = w.ffn2.forward_act(&h1, true);
        let (c2, gc2) = g2.forward(Buf::copy(&x1), Buf::copy(&f));
        let (x2, ln2) = Self::after_gate(post, norm2, c2, pre2, keep);
        let ffn_in = n2.unwrap_or(x1);
        let gates = Some((gc1, gc2));
        (x2, LayerCache { x, n1, ln1, qkv, p, ctx, ao, ffn_in, ln2, h1, f, gates })
    }

    /// Causal multi-head attention on packed `qkv` (`[B·L, 3d]`, q then k then v): the
    /// probabilities `[B, H, L, L]` and the context `[B·L, d]`. 16-wide heads use the AVX-512
    /// kernels of [`attn16`] where the CPU has them; others [`causal`]'s products on the causal
    /// block.
    fn attention(&self, qkv: &[f32], b: usize, l: usize) -> (Buf, Buf) {
        let (d, h) = (self.d, self.heads);
        let dh = d / h;
        let scale = 1.0 / (dh as f32).sqrt();
        let lp = padded(l);
        let mut p = Buf::scratch(b * h * l * lp);
        let mut ctx = Buf::scratch(b * l * d);
        if dh == 16 && attn16::available() {
            let mut qt = Buf::scratch(16 * lp);
            for bi in 0..b {
                for hi in 0..h {
                    let head = attn16::Head { base: bi * l * 3 * d + hi * dh, d, l };
                    let po = (bi * h + hi) * l * lp;
                    let pt = &mut p[po..po + l * lp];
                    let at = bi * l * d + hi * dh;
                    attn16::forward(qkv, head, scale, pt, &mut ctx, at, &mut qt);
                }
            }
            return (p, ctx);
        }
        let qkv_m = MatRef::rows(qkv, 3 * d);
        for bi in 0..b {
            for hi in 0..h {
                let base = bi * l * 3 * d + hi * dh;
                let po = (bi * h + hi) * l * lp;
                let (q, k, v) = (qkv_m.at(base), qkv_m.at(base + d), qkv_m.at(base + 2 * d));
                let views = causal::HeadViews { q, k, v, l, dh };
                let pt = &mut p[po..po + l * lp];
                causal::forward(views, scale, pt, &mut ctx, bi * l * d + hi * dh, d);
            }
        }
        (p, ctx)
    }

    /// `dqkv` from `dctx` through the attention of [`HostDtqn::attention`].
    fn attention_backward(&self, qkv: &[f32], p: &[f32], dctx: &[f32], b: usize, l: usize) -> Buf {
        let (d, h) = (self.d, self.heads);
        let dh = d / h;
        let scale = 1.0 / (dh as f32).sqrt();
        let mut dqkv = Buf::scratch(b * l * 3 * d);
        let lp = padded(l);
        if dh == 16 && attn16::available() {
            let mut work = Buf::scratch(16 * lp + l * lp);
            for bi in 0..b {
                for hi in 0..h {
                    let head = attn16::Head { base: bi * l * 3 * d + hi * dh, d, l };
                    let po = (bi * h + hi) * l * lp;
                    let pt = &p[po..po + l * lp];
                    let at = bi * l * d + hi * dh;
                    attn16::backward(qkv, head, scale, pt, dctx, at, &mut dqkv, &mut work);
                }
            }
            return dqkv;
        }
        let mut ds = Buf::scratch(l * lp);
        let qkv_m = MatRef::rows(qkv, 3 * d);
        let dctx_m = MatRef::rows(dctx, d);
        for bi in 0..b {
            for hi in 0..h {
                let base = bi * l * 3 * d + hi * dh;
                let po = (bi * h + hi) * l * lp;
                let (q, k, v) = (qkv_m.at(base), qkv_m.at(base + d), qkv_m.at(base + 2 * d));
                let views = causal::HeadViews { q, k, v, l, dh };
                let dc = dctx_m.at(bi * l * d + hi * dh);
                let pt = &p[po..po + l * lp];
                causal::backward(views, scale, pt, dc, &mut ds, &mut dqkv, (base, d, 3 * d));
            }
        }
        dqkv
    }

    /// Parameter gradients for `dq` (`[b·L, n_actions]`, the loss gradient of the Q-values of
    /// the first `b` windows of the cached forward; later windows do not enter the loss).
    fn grads(&self, cache: &Cache, dq: &[f32], b: usize, l: usize) -> GradList {
        let d = self.d;
        let n = b * l;
        let mut list = GradList::default();
        let mut dx = match (&self.output, &cache.ln_f, &cache.g) {
            (HostOutput::NormHead(out), Some(ln_f), Some(g)) => {
                let (norm, head) = &**out;
                let dz = head.backward(&cache.z, g, dq, &mut list);
                norm.backward(&dz, ln_f, &mut list)
            }
            (HostOutput::Linear(out), ..) => {
                let mut dz = Buf::scratch(dq.len() / self.n_actions * d);
                out.backward(&cache.z, dq, Some((&mut dz, false)), &mut list);
                dz
            }
            _ => unreachable!("the cache of a forward of this network"),
        };
        for (i, (w, c)) in self.layers.iter().zip(&cache.layers).enumerate().rev() {
            dx = match self.gate(i) {
                Some(gate) => self.gated_layer_backward(w, gate, c, dx, &mut list, b, l),
                None => self.layer_backward(w, c, dx, &mut list, b, l),
            };
        }
        if let Some((table, true)) = &self.position {
            let mut g = vec![0.0; table.value.len()];
            for row in 0..n {
                let t = row % l;
                let src = &dx[row * d..(row + 1) * d];
                for (g, v) in g[t * d..(t + 1) * d].iter_mut().zip(src) {
                    *g += v;
                }
            }
            list.push(table, g);
        }
        self.embedding.backward(&cache.embedding, &dx, n, &mut list);
        list
    }

    fn layer_backward(
        &self,
        w: &HostLayer,
        c: &LayerCache,
        dy: Buf,
        list: &mut GradList,
        b: usize,
        l: usize,
    ) -> Buf {
        match self.order {
            LayerOrder::PostNorm => {
                // x2 = LN2(x1 + relu(f)), f = ffn2(relu(ffn1(x1))), x1 = LN1(x + relu(ao)).
                let (norm1, norm2) = w.norms.as_ref().expect("post-norm blocks have LayerNorms");
                let (ln1, ln2) = (c.ln1.as_ref(), c.ln2.as_ref());
                let (ln1, ln2) = (ln1.expect("LN1 cache"), ln2.expect("LN2 cache"));
                let du2 = norm2.backward(&dy, ln2, list);
                let df = relu_masked_bias(&du2, &c.f, &w.ffn2.bias_or_zero());
                let mut dh1 = Buf::scratch(df.len() * 4);
                w.ffn2.backward(&c.h1, &df, Some((&mut dh1, false)), list);
                relu_mask(&mut dh1, &c.h1);
                let mut dx1 = du2;
                w.ffn1.backward(&c.ffn_in, &dh1, Some((&mut dx1, true)), list);
                let du1 = norm1.backward(&dx1, ln1, list);
                let dao = relu_masked_bias(&du1, &c.ao, &w.out_proj.bias_or_zero());
                let mut dctx = Buf::scratch(dao.len());
                w.out_proj.backward(&c.ctx, &dao, Some((&mut dctx, false)), list);
                let dqkv = self.attention_backward(&c.qkv, &c.p, &dctx, b, l);
                let mut dx = du1;
                w.in_proj.backward(&c.x, &dqkv, Some((&mut dx, true)), list);
                dx
            }
            LayerOrder::IdentityMap => {
                // x2 = x1 + relu(f(LN2(x1))), x1 = x + relu(ao(LN1(x))); without LayerNorms
                // (ATTN) the projections' input gradients add straight into dx1 and dx.
                let norms = w.norms.as_ref();
                let df = relu_masked(&dy, &c.f);
                let mut dh1 = Buf::scratch(df.len() * 4);
                w.ffn2.backward(&c.h1, &df, Some((&mut dh1, false)), list);
                relu_mask(&mut dh1, &c.h1);
                let mut dx1 = dy;
                match (norms, &c.ln2) {
                    (Some((_, norm2)), Some(ln2)) => {
                        let mut dn2 = Buf::scratch(dx1.len());
                        w.ffn1.backward(&c.ffn_in, &dh1, Some((&mut dn2, false)), list);
                        norm2.backward_into(&dn2, ln2, &mut dx1, true, list);
                    }
                    _ => w.ffn1.backward(&c.ffn_in, &dh1, Some((&mut dx1, true)), list),
                }
                let dao = relu_masked(&dx1, &c.ao);
                let mut dctx = Buf::scratch(dao.len());
                w.out_proj.backward(&c.ctx, &dao, Some((&mut dctx, false)), list);
                let dqkv = self.attention_backward(&c.qkv, &c.p, &dctx, b, l);
                let mut dx = dx1;
                match (norms, &c.n1, &c.ln1) {
                    (Some((norm1, _)), Some(n1), Some(ln1)) => {
                        let mut dn1 = Buf::scratch(dx.len());
                        w.in_proj.backward(n1, &dqkv, Some((&mut dn1, false)), list);
                        norm1.backward_into(&dn1, ln1, &mut dx, true, list);
                    }
                    _ => w.in_proj.backward(&c.x, &dqkv, Some((&mut dx, true)), list),
                }
                dx
            }
        }
    }

    /// [`HostDtqn::layer_backward`] through [`HostDtqn::gated_layer_forward`].
    #[allow(clippy::too_many_arguments)]
    fn gated_layer_backward(
        &self,
        w: &HostLayer,
        (g1, g2): &(HostGate, HostGate),
        c: &LayerCache,
        dy: Buf,
        list: &mut GradList,
        b: usize,
        l: usize,
    ) -> Buf {
        let (norm1, norm2) = w.norms.as_ref().expect("a gated DTQN block has LayerNorms");
        let (gc1, gc2) = c.gates.as_ref().expect("the cache of a gated forward");
        let (ln1, ln2) = (c.ln1.as_ref().expect("LN1 cache"), c.ln2.as_ref().expect("LN2 cache"));
        let post = self.order == LayerOrder::PostNorm;
        // The FFN half: through LN2 (post-norm), the gate, the ReLU and the two layers.
        let dc2 = if post { norm2.backward(&dy, ln2, list) } else { dy };
        let (mut dx1, dyf) = g2.backward(gc2, &dc2, list);
        let df = relu_masked(&dyf, &c.f);
        let mut dh1 = Buf::scratch(c.h1.len());
        w.ffn2.backward(&c.h1, &df, Some((&mut dh1, false)), list);
        relu_mask(&mut dh1, &c.h1);
        if post {
            w.ffn1.backward(&c.ffn_in, &dh1, Some((&mut dx1, true)), list);
        } else {
            let mut dn2 = Buf::scratch(dx1.len());
            w.ffn1.backward(&c.ffn_in, &dh1, Some((&mut dn2, false)), list);
            norm2.backward_into(&dn2, ln2, &mut dx1, true, list);
        }
        // The attention half, the same way.
        let dc1 = if post { norm1.backward(&dx1, ln1, list) } else { dx1 };
        let (mut dx, dya) = g1.backward(gc1, &dc1, list);
        let dao = relu_masked(&dya, &c.ao);
        let mut dctx = Buf::scratch(dao.len());
        w.out_proj.backward(&c.ctx, &dao, Some((&mut dctx, false)), list);
        let dqkv = self.attention_backward(&c.qkv, &c.p, &dctx, b, l);
        match &c.n1 {
            None => w.in_proj.backward(&c.x, &dqkv, Some((&mut dx, true)), list),
            Some(n1) => {
                let mut dn1 = Buf::scratch(dx.len());
                w.in_proj.backward(n1, &dqkv, Some((&mut dn1, false)), list);
                norm1.backward_into(&dn1, ln1, &mut dx, true, list);
            }
        }
        dx
    }
}

impl HostNet for HostDtqn {
    type Cache = Cache;

    fn forward(&self, x: Inputs<'_>, b: usize, l: usize, keep: bool) -> (Buf, Cache) {
        self.run(x.obs, b, l, keep)
    }

    fn backward(&self, cache: &Cache, dq: &[f32], _: &[f32], b: usize, l: usize) -> GradList {
        self.grads(cache, dq, b, l)
    }

    fn n_actions(&self) -> usize {
        self.n_actions
    }
}
