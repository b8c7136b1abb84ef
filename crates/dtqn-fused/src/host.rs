//! Host copies of burn parameters and layers, and the gradient list handed back to burn.

use crate::kernels::{Buf, linear, linear_backward, relu_mask};
use burn::module::{Param, ParamId};
use burn::nn::Linear;
use burn::optim::GradientsParams;
use burn::tensor::{Device, Tensor, TensorData};
use dtqn_model::embedding::ObservationEmbedding;
use dtqn_model::update::{RankJob, for_rank};

/// A parameter's values on the host, with the id of the burn parameter they came from.
pub struct HostParam {
    /// The burn parameter's id (the key of its gradient).
    pub id: ParamId,
    /// Its shape.
    pub shape: Vec<usize>,
    /// Its values, row-major.
    pub value: Vec<f32>,
}

impl HostParam {
    /// Copies `p` to the host.
    pub fn new<const D: usize>(p: &Param<Tensor<D>>) -> Self {
        let value = p.val().into_data().try_into_vec::<f32>().expect("f32 parameter");
        Self { id: p.id, shape: p.dims().to_vec(), value }
    }
}

/// A `Linear` layer on the host (weight `[d_in, d_out]`, as burn stores it).
pub struct HostLinear {
    /// Weight.
    pub w: HostParam,
    /// Bias, if any.
    pub b: Option<HostParam>,
    /// Input width.
    pub d_in: usize,
    /// Output width.
    pub d_out: usize,
}

impl HostLinear {
    /// Copies `l` to the host.
    pub fn new(l: &Linear) -> Self {
        let [d_in, d_out] = l.weight.dims();
        Self { w: HostParam::new(&l.weight), b: l.bias.as_ref().map(HostParam::new), d_in, d_out }
    }

    /// `x · w + b` for rows `x` of width `d_in`.
    pub fn forward(&self, x: &[f32]) -> Buf {
        self.forward_act(x, false)
    }

    /// `x · w` without the bias (for callers that fuse it into the next pass).
    pub fn forward_unbiased(&self, x: &[f32]) -> Buf {
        linear(x, &self.w.value, None, self.d_in, self.d_out, false)
    }

    /// The bias values, if any.
    pub fn bias(&self) -> Option<&[f32]> {
        self.b.as_ref().map(|b| b.value.as_slice())
    }

    /// The bias values, or zeros when there is none.
    pub fn bias_or_zero(&self) -> std::borrow::Cow<'_, [f32]> {
        match &self.b {
            Some(b) => std::borrow::Cow::Borrowed(&b.value),
            None => std::borrow::Cow::Owned(vec![0.0; self.d_out]),
        }
    }

    /// The output, through a ReLU when `relu`.
    pub fn forward_act(&self, x: &[f32], relu: bool) -> Buf {
        let b = self.b.as_ref().map(|b| b.value.as_slice());
        linear(x, &self.w.value, b, self.d_in, self.d_out, relu)
    }

    /// Adds the parameter gradients for `dy` (the output gradient of the rows `x`) to `list`,
    /// and writes `dx` into (or, with its flag, adds it to) the given buffer.
    pub fn backward(
        &self,
        x: &[f32],
        dy: &[f32],
        dx: Option<(&mut [f32], bool)>,
        list: &mut GradList,
    ) {
        let mut dw = vec![0.0; self.w.value.len()];
        let mut db = self.b.as_ref().map(|b| vec![0.0; b.value.len()]);
        let (w, (d_in, d_out)) = (&self.w.value, (self.d_in, self.d_out));
        linear_backward(x, dy, w, d_in, d_out, &mut dw, db.as_deref_mut(), dx);
        list.push(&self.w, dw);
        if let (Some(p), Some(g)) = (&self.b, db) {
            list.push(p, g);
        }
    }
}

/// The `Linear → ReLU → Linear` head most networks end with, on the host.
pub struct HostHead {
    /// The hidden layer.
    pub hidden: HostLinear,
    /// The output layer (one value per action).
    pub out: HostLinear,
}

impl HostHead {
    /// Copies the two layers to the host.
    pub fn new(hidden: &Linear, out: &Linear) -> Self {
        Self { hidden: HostLinear::new(hidden), out: HostLinear::new(out) }
    }

    /// The hidden activations and the Q-values for rows `x`.
    pub fn forward(&self, x: &[f32]) -> (Buf, Buf) {
        let hid = self.hidden.forward_act(x, true);
        let q = self.out.forward(&hid);
        (hid, q)
    }

    /// Adds both layers' gradients for `dq` to `list` and returns the input gradient, given
    /// the forward's input `x` and hidden activations `hid` (the first `dq` rows are used).
    pub fn backward(&self, x: &[f32], hid: &[f32], dq: &[f32], list: &mut GradList) -> Buf {
        let rows = dq.len() / self.out.d_out;
        let mut dhid = Buf::scratch(rows * self.hidden.d_out);
        self.out.backward(hid, dq, Some((&mut dhid, false)), list);
        relu_mask(&mut dhid, hid);
        let mut dx = Buf::scratch(rows * self.hidden.d_in);
        self.hidden.backward(x, &dhid, Some((&mut dx, false)), list);
        dx
    }
}

/// Gradients keyed by parameter id, on the host.
#[derive(Default)]
pub struct GradList(Vec<(ParamId, Vec<usize>, Vec<f32>)>);

impl GradList {
    /// Adds the gradient `g` of `p`: to the one already listed for `p` where a parameter is
    /// used more than once (DTQN's shared GRU gates), as autodiff sums its uses.
    pub fn push(&mut self, p: &HostParam, g: Vec<f32>) {
        debug_assert_eq!(p.value.len(), g.len());
        match self.0.iter_mut().find(|(id, ..)| *id == p.id) {
            Some((_, _, sum)) => sum.iter_mut().zip(&g).for_each(|(s, v)| *s += v),
            None => self.0.push((p.id, p.shape.clone(), g)),
        }
    }

    /// PyTorch's `clip_grad_norm_`: the global L2 norm, and every gradient scaled by
    /// `max_norm / (norm + 1e-6)` when that is below 1. Returns the norm before clipping.
    pub fn clip(&mut self, max_norm: Option<f32>) -> f64 {
        let sq: f64 = self
            .0
            .iter()
            .map(|(_, _, g)| g.iter().map(|v| f64::from(*v) * f64::from(*v)).sum::<f64>())
            .sum();
        let norm = sq.sqrt();
        if let Some(max) = max_norm {
            let coef = f64::from(max) / (norm + 1e-6);
            if coef < 1.0 {
                for (_, _, g) in &mut self.0 {
                    g.iter_mut().for_each(|v| *v *= coef as f32);
                }
            }
        }
        norm
    }

    /// The gradients as burn tensors on `device`.
    pub fn into_params(self, device: &Device) -> GradientsParams {
        /// Registers one gradient as a tensor of its shape's rank.
        struct Register<'a> {
            out: &'a mut GradientsParams,
            id: ParamId,
            shape: Vec<usize>,
            values: Vec<f32>,
            device: &'a Device,
        }
        impl RankJob for Register<'_> {
            type Output = ();
            fn run<const D: usize>(self) {
                let data = TensorData::new(self.values, self.shape);
                self.out.register::<D>(self.id, Tensor::from_data(data, self.device));
            }
        }
        let mut out = GradientsParams::new();
        for (id, shape, values) in self.0 {
            let rank = shape.len();
            for_rank(rank, Register { out: &mut out, id, shape, values, device });
        }
        out
    }
}

/// An [`ObservationEmbedding`] on the host.
pub enum HostEmbedding {
    /// Shared table `[vocab, per]` looked up per feature, then a projection.
    Discrete {
        /// The table.
        table: HostParam,
        /// Values per feature.
        per: usize,
        /// `Linear(features · per, d)`.
        proj: HostLinear,
    },
    /// `Linear(features, d)` on the raw values.
    Continuous(HostLinear),
}

/// What the embedding backward needs.
pub struct EmbeddingCache {
    /// The projection's input rows (the looked-up table rows, or the raw observations).
    input: Buf,
    /// Values per row of `input`.
    width: usize,
    /// Table rows looked up (discrete).
    ids: Vec<usize>,
}

impl HostEmbedding {
    /// Copies `e` to the host.
    pub fn new(e: &ObservationEmbedding) -> Self {
        match e {
            ObservationEmbedding::Discrete(e) => Self::Discrete {
                table: HostParam::new(&e.table.weight),
                per: e.table.weight.dims()[1],
                proj: HostLinear::new(&e.proj),
            },
            ObservationEmbedding::Continuous(l) => Self::Continuous(HostLinear::new(l)),
        }
    }

    /// Tokens `[rows, d]` for `rows` observations `obs` (`[rows, features]` row-major).
    pub fn forward(&self, obs: &[f32], rows: usize) -> (Buf, EmbeddingCache) {
        match self {
            Self::Discrete { table, per, proj } => {
                let ids: Vec<usize> = obs.iter().map(|&v| v as usize).collect();
                let vocab = table.shape[0];
                let mut input = Buf::with_capacity(ids.len() * per);
                for &i in &ids {
                    assert!(i < vocab, "observation value {i} outside the embedding table");
                    input.extend_from_slice(&table.value[i * per..(i + 1) * per]);
                }
                let x = proj.forward(&input);
                (x, EmbeddingCache { width: input.len() / rows, input, ids })
            }
            Self::Continuous(proj) => {
                let c = EmbeddingCache { input: Buf::copy(obs), width: proj.d_in, ids: Vec::new() };
                (proj.forward(obs), c)
            }
        }
    }

    /// Adds the parameter gradients for `dx` (`[rows, d]`, the first `rows` rows of the cached
    /// forward) to `list`.
    pub fn backward(&self, cache: &EmbeddingCache, dx: &[f32], rows: usize, list: &mut GradList) {
        match self {
            Self::Discrete { table, per, proj } => {
                let mut de = Buf::scratch(rows * cache.width);
                proj.backward(&cache.input, dx, Some((&mut de, false)), list);
                let mut tg = vec![0.0; table.value.len()];
                for (r, &i) in cache.ids[..de.len() / per].iter().enumerate() {
                    let src = &de[r * per..(r + 1) * per];
                    for (g, v) in tg[i * per..(i + 1) * per].iter_mut().zip(src) {
                        *g += v;
                    }
                }
                list.push(table, tg);
            }
            Self::Continuous(proj) => {
                proj.backward(&cache.input, dx, None, list);
            }
        }
    }
}
