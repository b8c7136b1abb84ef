//! ATTN's host copy: the DTQN passes of `dtqn.rs` with ATTN's block (the identity-map order
//! without LayerNorms) and its one-layer output.

use crate::dtqn::{HostDtqn, HostLayer, HostOutput, host_position};
use crate::host::{HostEmbedding, HostLinear};
use dtqn_baselines::Attn;
use dtqn_model::transformer::LayerOrder;

/// Every ATTN has a fused form (it has no dropout and no gates).
pub(crate) fn unsupported(_net: &Attn) -> Result<(), &'static str> {
    Ok(())
}

/// The host copy of `net`: a [`HostDtqn`] of one bare block and a linear output.
pub(crate) fn host_copy(net: &Attn) -> Result<HostDtqn, &'static str> {
    unsupported(net)?;
    Ok(HostDtqn {
        embedding: HostEmbedding::new(&net.embedding),
        position: host_position(&net.position),
        layers: vec![HostLayer::bare(&net.attention, &net.ffn1, &net.ffn2)],
        gates: Vec::new(),
        output: HostOutput::Linear(HostLinear::new(&net.to_actions)),
        heads: net.attention.n_heads,
        order: LayerOrder::IdentityMap,
        d: net.ffn1.weight.dims()[0],
        n_actions: net.n_actions,
    })
}
