//! Positional encodings (REFERENCE-BEHAVIOUR §2.2).

use crate::torch::{StateDict, TorchError};
use burn::module::{Module, Param};
use burn::tensor::{Device, Tensor, TensorData};
use serde::{Deserialize, Serialize};

/// Which positional encoding DTQN adds to its tokens.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PositionKind {
    /// A trainable `[k, d]` table initialised to zeros (the paper's default).
    #[default]
    Learned,
    /// The fixed sine/cosine table of the PyTorch tutorial.
    Sinusoidal,
    /// No positional information.
    None,
}

/// The encoding added to the first `L` tokens.
#[derive(Module, Debug)]
pub struct PositionEncoding {
    /// The `[k, d]` table (trainable, or the fixed sinusoidal table with gradients off);
    /// `None` adds nothing.
    pub table: Option<Param<Tensor<2>>>,
    /// Which encoding this is.
    #[module(skip)]
    pub kind: PositionKind,
}

/// The sinusoidal table: `P[p, 2i] = sin(p · 10000^(−2i/d))`, `P[p, 2i+1] = cos(…)`.
pub fn sinusoidal_table(k: usize, d: usize) -> Vec<f32> {
    let mut out = vec![0f32; k * d];
    for p in 0..k {
        for i in (0..d).step_by(2) {
            // PyTorch computes the frequency in f32: exp(2i · (−ln 10000 / d)).
            let freq = ((i as f32) * (-(10000f32).ln() / d as f32)).exp();
            let angle = p as f32 * freq;
            out[p * d + i] = angle.sin();
            if i + 1 < d {
                out[p * d + i + 1] = angle.cos();
            }
        }
    }
    out
}

impl PositionEncoding {
    /// Builds the encoding for context length `k` and width `d`.
    pub fn new(kind: PositionKind, k: usize, d: usize, device: &Device) -> Self {
        let table = match kind {
            PositionKind::Learned => Some(Param::from_tensor(Tensor::zeros([k, d], device))),
            PositionKind::Sinusoidal => Some(
                Param::from_tensor(Tensor::from_data(
                    TensorData::new(sinusoidal_table(k, d), [k, d]),
                    device,
                ))
                .set_require_grad(false),
            ),
            PositionKind::None => None,
        };
        Self { table, kind }
    }

    /// Adds the encoding of positions `0..L` to `x` (`[B, L, d]`).
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        match &self.table {
            Some(table) => {
                let [_, l, d] = x.dims();
                x + table.val().slice(0..l).reshape([1, l, d])
            }
            None => x,
        }
    }

    /// Scalars of a fixed (non-trainable) table: the sinusoidal one.
    pub fn fixed_len(&self) -> usize {
        match (&self.table, self.kind) {
            (Some(t), PositionKind::Sinusoidal) => t.dims().iter().product(),
            _ => 0,
        }
    }

    /// The table `[k, d]`, if any (for the positional-encoding similarity plots).
    pub fn table(&self) -> Option<Tensor<2>> {
        self.table.as_ref().map(|t| t.val())
    }
}

impl PositionEncoding {
    /// Takes the reference's `position_embedding` `[1, k, d]` (learned or sinusoidal).
    pub fn load_torch(
        mut self,
        state: &StateDict,
        name: &str,
        device: &Device,
    ) -> Result<Self, TorchError> {
        if let Some(t) = &self.table {
            let [k, d] = t.dims();
            let fixed = self.kind == PositionKind::Sinusoidal;
            let p = Param::from_tensor(state.tensor2(name, [k, d], device)?);
            self.table = Some(if fixed { p.set_require_grad(false) } else { p });
        }
        Ok(self)
    }
}
