//! ATTN's host copy: the DTQN passes of `dtqn.rs` with ATTN's block (the identity-map order
//! without LayerNorms) and its one-layer output.

use crate::HostNet;
use crate::dtqn::{HostDtqn, HostLayer, HostOutput};
use crate::host::{GradList, HostEmbedding, HostLinear, HostParam};
use crate::kernels::Buf;
use dtqn_baselines::Attn;
use dtqn_model::position::PositionKind;
use dtqn_model::transformer::LayerOrder;

/// An ATTN's parameters copied to the host.
pub(crate) struct HostAttn(HostDtqn);

impl HostAttn {
    /// Every ATTN has a fused form (it has no dropout and no gates).
    pub(crate) fn unsupported(_net: &Attn) -> Result<(), &'static str> {
        Ok(())
    }

    /// The host copy of `net`.
    pub(crate) fn new(net: &Attn) -> Result<Self, &'static str> {
        Self::unsupported(net)?;
        let position = net
            .position
            .table
            .as_ref()
            .map(|t| (HostParam::new(t), net.position.kind == PositionKind::Learned));
        Ok(Self(HostDtqn {
            embedding: HostEmbedding::new(&net.embedding),
            position,
            layers: vec![HostLayer::bare(&net.attention, &net.ffn1, &net.ffn2)],
            output: HostOutput::Linear(HostLinear::new(&net.to_actions)),
            heads: net.attention.n_heads,
            order: LayerOrder::IdentityMap,
            d: net.ffn1.weight.dims()[0],
            n_actions: net.n_actions,
        }))
    }
}

impl HostNet for HostAttn {
    type Cache = <HostDtqn as HostNet>::Cache;

    fn forward(
        &self,
        obs: &[f32],
        valid: &[f32],
        b: usize,
        l: usize,
        keep: bool,
    ) -> (Buf, Self::Cache) {
        self.0.forward(obs, valid, b, l, keep)
    }

    fn backward(
        &self,
        cache: &Self::Cache,
        dq: &[f32],
        valid: &[f32],
        b: usize,
        l: usize,
    ) -> GradList {
        self.0.backward(cache, dq, valid, b, l)
    }

    fn n_actions(&self) -> usize {
        self.0.n_actions
    }
}
