//! One head's causal attention on the portable path (CPUs without AVX-512, heads of any
//! width): the four products of the backward and the two of the forward computed on the causal
//! block only, around the transposed softmax of `crate::kernels`.
//!
//! The products are split into [`blocks`] of rows. A block of key rows skips the queries
//! before its first key, a block of query rows the keys after its last query: those entries
//! are exact zeros of the causal mask, or entries the softmax masks, and they sit at the ends of
//! each sum (gemm sums each entry in index order from +0), so every entry is the same sum as in
//! the full product, to the bit, with about 40 % fewer multiply-adds at `l = 50`.

use crate::attn16;
use crate::kernels::{MatRef, matmul, padded};

/// The row blocks: 16 rows each, then the rest (17–32 rows), or all `l` rows when `l ≤ 32`.
/// Every block's product has more than 256 entries: at 256 or fewer, gemm uses a kernel that
/// sums in another order, which would change the bits.
fn blocks(l: usize) -> impl Iterator<Item = (usize, usize)> {
    let mut start = 0;
    std::iter::from_fn(move || {
        if start >= l {
            return None;
        }
        let end = if l - start > 32 { start + 16 } else { l };
        let block = (start, end);
        start = end;
        Some(block)
    })
}

/// One head's views into the packed `qkv` (each `l × dh`) and its sizes.
#[derive(Clone, Copy)]
pub(crate) struct HeadViews<'a> {
    pub q: MatRef<'a>,
    pub k: MatRef<'a>,
    pub v: MatRef<'a>,
    pub l: usize,
    pub dh: usize,
}

/// Forward: the transposed probabilities into `pt` (`l × padded(l)`: `pt[j·lp + i]` is query
/// `i`'s weight on key `j`), the context rows into `ctx[at + i·ld ..][..dh]`.
///
/// # Shapes
/// - `pt`: `[l, padded(l)]`; `ctx`: rows of stride `ld`.
pub(crate) fn forward(
    h: HeadViews<'_>,
    scale: f32,
    pt: &mut [f32],
    ctx: &mut [f32],
    at: usize,
    ld: usize,
) {
    let (l, dh, lp) = (h.l, h.dh, padded(h.l));
    // Pᵀ = K·Qᵀ: key rows j, query columns i ≥ the block's first key.
    for (j0, j1) in blocks(l) {
        let (k, qt) = (h.k.rows_from(j0), h.q.rows_from(j0).t());
        matmul(pt, j0 * lp + j0, lp, false, (j1 - j0, l - j0, dh), k, qt, 1.0);
    }
    attn16::softmax(&mut pt[..l * lp], l, scale);
    // ctx = P·V: query rows i, keys up to the block's last query.
    let p = MatRef::rows(pt, lp).t();
    for (i0, i1) in blocks(l) {
        matmul(ctx, at + i0 * ld, ld, false, (i1 - i0, dh, i1), p.rows_from(i0), h.v, 1.0);
    }
}

/// Backward: the gradients of q, k and v into `dqkv` (rows of stride `ld`; q at `at`, k at
/// `at + kv`, v at `at + 2·kv`) from the context gradient `dc` (`l × dh`) and the forward's
/// `pt`. `ds`: `[l, padded(l)]` scratch.
pub(crate) fn backward(
    h: HeadViews<'_>,
    scale: f32,
    pt: &[f32],
    dc: MatRef<'_>,
    ds: &mut [f32],
    dqkv: &mut [f32],
    (at, kv, ld): (usize, usize, usize),
) {
    let (l, dh, lp) = (h.l, h.dh, padded(h.l));
    let ptm = MatRef::rows(pt, lp);
    // With Pᵀ stored: dV = Pᵀ·dC, dPᵀ = V·dCᵀ, dSᵀ = softmax'(dPᵀ), dQ = (dSᵀ)ᵀ·K·s,
    // dK = dSᵀ·Q·s.
    for (j0, j1) in blocks(l) {
        let (pb, dcb) = (ptm.rows_from(j0).cols_from(j0), dc.rows_from(j0));
        matmul(dqkv, at + 2 * kv + j0 * ld, ld, false, (j1 - j0, dh, l - j0), pb, dcb, 1.0);
        let (vb, dct) = (h.v.rows_from(j0), dc.rows_from(j0).t());
        matmul(ds, j0 * lp + j0, lp, false, (j1 - j0, l - j0, dh), vb, dct, 1.0);
    }
    attn16::softmax_backward(&mut ds[..l * lp], &pt[..l * lp], l);
    let dst = MatRef::rows(ds, lp);
    for (i0, i1) in blocks(l) {
        matmul(dqkv, at + i0 * ld, ld, false, (i1 - i0, dh, i1), dst.t().rows_from(i0), h.k, scale);
    }
    for (j0, j1) in blocks(l) {
        let (sb, qb) = (dst.rows_from(j0).cols_from(j0), h.q.rows_from(j0));
        matmul(dqkv, at + kv + j0 * ld, ld, false, (j1 - j0, dh, l - j0), sb, qb, scale);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blocks_cover_the_rows_once_with_no_small_tail() {
        for l in 1..=130 {
            let b: Vec<_> = blocks(l).collect();
            assert_eq!(b.first().unwrap().0, 0);
            assert_eq!(b.last().unwrap().1, l);
            assert!(b.windows(2).all(|w| w[0].1 == w[1].0), "l {l}: {b:?}");
            assert!(b.iter().all(|&(s, _)| s % 16 == 0), "starts on the softmax's groups");
            if l > 32 {
                let (s, e) = *b.last().unwrap();
                assert!(e - s > 16 && e - s <= 32, "l {l}: last block {s}..{e}");
            } else {
                assert_eq!(b, vec![(0, l)]);
            }
        }
    }
}
