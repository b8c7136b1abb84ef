//! Reading PyTorch `state_dict` files (`torch.save`, as the reference saves policies) into our
//! modules: names are mapped by each network, PyTorch's `[out, in]` linear layout is transposed
//! to burn's `[in, out]`. The file is parsed by burn-store's PyTorch reader.

use burn::module::Param;
use burn::nn::{Embedding, LayerNorm, Linear};
use burn::store::pytorch_reader::{DType, PytorchReader};
use burn::tensor::{Device, Tensor, TensorData};
use std::collections::HashMap;
use std::path::Path;

/// What can go wrong while importing a state dict.
#[derive(Debug, thiserror::Error)]
pub enum TorchError {
    /// The file could not be read or parsed.
    #[error("{path}: not a readable PyTorch state_dict: {message}")]
    Read {
        /// The file.
        path: String,
        /// The reader's message.
        message: String,
    },
    /// A tensor the network needs is absent.
    #[error("state_dict has no tensor `{0}` (is it a state_dict of this network?)")]
    Missing(String),
    /// A tensor has another shape than the network needs.
    #[error("tensor `{name}` has shape {found:?}, the network needs {expected:?}")]
    Shape {
        /// The tensor.
        name: String,
        /// Its shape in the file.
        found: Vec<usize>,
        /// The shape our network needs.
        expected: Vec<usize>,
    },
    /// A tensor is of an element type we cannot use.
    #[error("tensor `{name}` has element type {dtype}, expected a float type")]
    DType {
        /// The tensor.
        name: String,
        /// Its type.
        dtype: String,
    },
}

/// A loaded state dict: tensor name → (shape, values as f32).
#[derive(Clone, Debug, Default)]
pub struct StateDict {
    tensors: HashMap<String, (Vec<usize>, Vec<f32>)>,
}

impl StateDict {
    /// Reads a `.pt`/`.pth` file written by `torch.save(model.state_dict())`.
    pub fn load(path: &Path) -> Result<Self, TorchError> {
        let err = |message: String| TorchError::Read { path: path.display().to_string(), message };
        let reader = PytorchReader::new(path).map_err(|e| err(e.to_string()))?;
        let mut tensors = HashMap::new();
        for (name, t) in reader.into_tensors() {
            let bytes = t.read().map_err(|e| err(e.to_string()))?;
            let values: Vec<f32> = match t.dtype() {
                DType::F32 => bytes
                    .chunks_exact(4)
                    .map(|c| f32::from_ne_bytes([c[0], c[1], c[2], c[3]]))
                    .collect(),
                DType::F64 => bytes
                    .chunks_exact(8)
                    .map(|c| f64::from_ne_bytes(c.try_into().expect("8 bytes")) as f32)
                    .collect(),
                // Integer and boolean tensors (none in the reference networks) are skipped.
                DType::I64 | DType::I32 | DType::I16 | DType::I8 | DType::U64 | DType::U32 => {
                    continue;
                }
                DType::U16 | DType::U8 | DType::Bool => continue,
                other @ (DType::F16 | DType::BF16) => {
                    return Err(TorchError::DType { name, dtype: format!("{other:?}") });
                }
            };
            tensors.insert(name, (t.shape().to_vec(), values));
        }
        Ok(Self { tensors })
    }

    /// Builds a state dict from named tensors (for tests and converters).
    pub fn from_tensors(tensors: impl IntoIterator<Item = (String, Vec<usize>, Vec<f32>)>) -> Self {
        Self { tensors: tensors.into_iter().map(|(n, s, v)| (n, (s, v))).collect() }
    }

    /// This state dict with every value set to `fill`, then the tensors of `over` put in
    /// (replacing those of the same name): e.g. gradients laid over a policy's `state_dict`, so
    /// that loading it marks the tensors without a gradient with `fill`.
    pub fn overlaid(&self, over: &StateDict, fill: f32) -> Self {
        let mut tensors: HashMap<String, (Vec<usize>, Vec<f32>)> = self
            .tensors
            .iter()
            .map(|(n, (shape, v))| (n.clone(), (shape.clone(), vec![fill; v.len()])))
            .collect();
        tensors.extend(over.tensors.iter().map(|(n, t)| (n.clone(), t.clone())));
        Self { tensors }
    }

    /// Whether `name` is present.
    pub fn contains(&self, name: &str) -> bool {
        self.tensors.contains_key(name)
    }

    /// Tensor names, sorted.
    pub fn names(&self) -> Vec<&str> {
        let mut v: Vec<&str> = self.tensors.keys().map(String::as_str).collect();
        v.sort_unstable();
        v
    }

    /// Values of `name`, checked against `shape` (a leading 1 in the file is accepted, as in
    /// the reference's `[1, k, d]` position table).
    pub fn values(&self, name: &str, shape: &[usize]) -> Result<Vec<f32>, TorchError> {
        let (found, v) = self.tensors.get(name).ok_or_else(|| TorchError::Missing(name.into()))?;
        let squeezed: Vec<usize> = match found.split_first() {
            Some((1, rest)) if found.len() > shape.len() => rest.to_vec(),
            _ => found.clone(),
        };
        if squeezed != shape {
            return Err(TorchError::Shape {
                name: name.into(),
                found: found.clone(),
                expected: shape.to_vec(),
            });
        }
        Ok(v.clone())
    }

    /// A rank-1 tensor.
    pub fn tensor1(
        &self,
        name: &str,
        len: usize,
        device: &Device,
    ) -> Result<Tensor<1>, TorchError> {
        Ok(Tensor::from_data(TensorData::new(self.values(name, &[len])?, [len]), device))
    }

    /// A rank-2 tensor in the file's layout.
    pub fn tensor2(
        &self,
        name: &str,
        shape: [usize; 2],
        device: &Device,
    ) -> Result<Tensor<2>, TorchError> {
        Ok(Tensor::from_data(TensorData::new(self.values(name, &shape)?, shape), device))
    }

    /// A PyTorch weight `[out, in]` as burn's `[in, out]`.
    pub fn transposed(
        &self,
        name: &str,
        d_in: usize,
        d_out: usize,
        device: &Device,
    ) -> Result<Tensor<2>, TorchError> {
        Ok(self.tensor2(name, [d_out, d_in], device)?.transpose())
    }

    /// `nn.Linear` stored as `{weight_name}` / `{bias_name}`, replacing `linear`'s parameters.
    pub fn linear_named(
        &self,
        linear: &Linear,
        weight_name: &str,
        bias_name: Option<&str>,
        device: &Device,
    ) -> Result<Linear, TorchError> {
        let [d_in, d_out] = linear.weight.dims();
        let weight = Param::from_tensor(self.transposed(weight_name, d_in, d_out, device)?);
        let bias = match (bias_name, &linear.bias) {
            (Some(b), Some(_)) => Some(Param::from_tensor(self.tensor1(b, d_out, device)?)),
            _ => None,
        };
        Ok(Linear { weight, bias })
    }

    /// `nn.Linear` under `prefix` (`prefix.weight`, `prefix.bias` when `linear` has a bias).
    pub fn linear(
        &self,
        linear: &Linear,
        prefix: &str,
        device: &Device,
    ) -> Result<Linear, TorchError> {
        let bias = format!("{prefix}.bias");
        self.linear_named(linear, &format!("{prefix}.weight"), Some(&bias), device)
    }

    /// `nn.Embedding` at `prefix.weight`.
    pub fn embedding(
        &self,
        emb: &Embedding,
        prefix: &str,
        device: &Device,
    ) -> Result<Embedding, TorchError> {
        let [v, d] = emb.weight.dims();
        Ok(Embedding {
            weight: Param::from_tensor(self.tensor2(
                &format!("{prefix}.weight"),
                [v, d],
                device,
            )?),
        })
    }

    /// `nn.LayerNorm` under `prefix`, replacing the scale and shift of `ln`.
    pub fn layer_norm(
        &self,
        mut ln: LayerNorm,
        prefix: &str,
        device: &Device,
    ) -> Result<LayerNorm, TorchError> {
        let [d] = ln.gamma.dims();
        ln.gamma = Param::from_tensor(self.tensor1(&format!("{prefix}.weight"), d, device)?);
        if ln.beta.is_some() {
            ln.beta =
                Some(Param::from_tensor(self.tensor1(&format!("{prefix}.bias"), d, device)?));
        }
        Ok(ln)
    }
}

/// A network that can take its parameters from a reference `state_dict`.
pub trait FromTorch: Sized {
    /// Replaces every parameter with the reference's tensor of the same role.
    fn load_torch(self, state: &StateDict, device: &Device) -> Result<Self, TorchError>;
}
