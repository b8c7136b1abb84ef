//! Row-major `f32` kernels on host slices: matrix products through the `gemm` crate (the one
//! burn-flex itself calls) and the elementwise passes of a network fused into single loops.

//!
//! One job a file: `pool.rs` (the buffer pool every pass allocates from), `linear.rs` (matrix
//! products, linear layers and the bias/ReLU passes around them), `layer_norm.rs`, `softmax.rs`
//! (the exponential and the causal softmax of the attention), `lstm.rs` (the LSTM cell),
//! `gru.rs` (the GRU-type combine gate's elementwise passes). This file holds what they share:
//! the SIMD dispatch and the vectorised sums.

use std::sync::OnceLock;

/// 2: AVX-512, 1: AVX2 + FMA, 0: neither (or not x86-64).
pub(crate) fn simd_level() -> u8 {
    static LEVEL: OnceLock<u8> = OnceLock::new();
    *LEVEL.get_or_init(|| {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f")
                && std::arch::is_x86_feature_detected!("avx512vl")
                && std::arch::is_x86_feature_detected!("avx512bw")
                && std::arch::is_x86_feature_detected!("avx512dq")
                && std::arch::is_x86_feature_detected!("fma")
            {
                return 2;
            }
            if std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                return 1;
            }
        }
        0
    })
}

/// Defines a function whose body is also compiled for AVX-512 and AVX2 and picks the widest
/// the CPU has at run time, so that its loops vectorise without a target-cpu build flag.
macro_rules! multiversion {
    ($(#[$m:meta])* $vis:vis fn $name:ident($($a:ident: $t:ty),* $(,)?) $(-> $r:ty)? $body:block) => {
        $(#[$m])*
        $vis fn $name($($a: $t),*) $(-> $r)? {
            #[inline(always)]
            fn imp($($a: $t),*) $(-> $r)? $body
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,avx512vl,avx512bw,avx512dq,avx2,fma")]
                unsafe fn v4($($a: $t),*) $(-> $r)? { imp($($a),*) }
                #[target_feature(enable = "avx2,fma")]
                unsafe fn v3($($a: $t),*) $(-> $r)? { imp($($a),*) }
                match simd_level() {
                    // SAFETY: the features were detected on this CPU.
                    2 => return unsafe { v4($($a),*) },
                    1 => return unsafe { v3($($a),*) },
                    _ => {}
                }
            }
            imp($($a),*)
        }
    };
}

// Declared after the macro, so that the files below can use it.
mod gru;
mod layer_norm;
mod linear;
mod lstm;
mod pool;
mod softmax;

pub use gru::*;
pub use layer_norm::*;
pub use linear::*;
pub use lstm::*;
pub use pool::Buf;
pub use softmax::*;

/// Σ x with 16 independent partial sums, so that the loop vectorises (a plain running sum is
/// a sequential chain the compiler may not reorder).
#[inline(always)]
fn sum(x: &[f32]) -> f32 {
    let mut acc = [0.0f32; 16];
    let chunks = x.chunks_exact(16);
    let rest = chunks.remainder();
    for c in chunks {
        for i in 0..16 {
            acc[i] += c[i];
        }
    }
    tree(acc) + rest.iter().sum::<f32>()
}

/// The sum of 16 partial sums as a balanced tree (4 dependent adds instead of 16).
#[inline(always)]
fn tree(acc: [f32; 16]) -> f32 {
    let mut a = [0.0f32; 8];
    for i in 0..8 {
        a[i] = acc[i] + acc[i + 8];
    }
    let b = [a[0] + a[4], a[1] + a[5], a[2] + a[6], a[3] + a[7]];
    (b[0] + b[2]) + (b[1] + b[3])
}

/// Σ a·b, as [`sum`].
#[inline(always)]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0.0f32; 16];
    let (ca, cb) = (a.chunks_exact(16), b.chunks_exact(16));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for i in 0..16 {
            acc[i] += x[i] * y[i];
        }
    }
    tree(acc) + ra.iter().zip(rb).map(|(x, y)| x * y).sum::<f32>()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_matches_the_standard_library() {
        let mut worst = 0.0f32;
        for i in -8000..=2000 {
            let x = i as f32 * 0.01;
            let (a, b) = (exp(x), x.exp());
            worst = worst.max((a - b).abs() / b);
        }
        assert!(worst < 5e-7, "relative error {worst}");
        assert_eq!(exp(-200.0), exp(-87.0));
    }

    #[test]
    fn lstm_cell_backward_matches_finite_differences() {
        let n = 3;
        let pre: Vec<f32> = (0..4 * n).map(|x| ((x * 7) % 11) as f32 * 0.2 - 1.0).collect();
        let cp = [0.3f32, -0.5, 0.8];
        let (wh, wc) = ([0.5f32, -1.0, 0.7], [0.2f32, 0.4, -0.6]);
        let loss = |pre: &[f32], cp: &[f32]| -> f64 {
            let (mut g, mut c, mut h) = (pre.to_vec(), vec![0.0; n], vec![0.0; n]);
            lstm_cell(&mut g, Some(cp), &mut c, &mut h);
            (0..n).map(|j| f64::from(h[j] * wh[j] + c[j] * wc[j])).sum()
        };
        let (mut g, mut c, mut h) = (pre.clone(), vec![0.0; n], vec![0.0; n]);
        lstm_cell(&mut g, Some(&cp), &mut c, &mut h);
        let mut dc = wc.to_vec();
        let mut dg = vec![0.0; 4 * n];
        lstm_cell_backward(&g, Some(&cp), &c, &wh, &mut dc, &mut dg);
        for x in 0..4 * n {
            let (mut hi, mut lo) = (pre.clone(), pre.clone());
            hi[x] += 1e-3;
            lo[x] -= 1e-3;
            let num = (loss(&hi, &cp) - loss(&lo, &cp)) / 2e-3;
            assert!((num - f64::from(dg[x])).abs() < 1e-3, "gate {x}: {num} vs {}", dg[x]);
        }
        for j in 0..n {
            let (mut hi, mut lo) = (cp, cp);
            hi[j] += 1e-3;
            lo[j] -= 1e-3;
            let num = (loss(&pre, &hi) - loss(&pre, &lo)) / 2e-3;
            assert!((num - f64::from(dc[j])).abs() < 1e-3, "c_prev {j}: {num} vs {}", dc[j]);
        }
    }

    #[test]
    fn matmul_handles_transposed_and_offset_views() {
        // a: 2×3, b: 3×2 stored transposed (2×3), dst 2×2 inside a wider buffer.
        let a = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        let bt = [1.0, 0.0, -1.0, 2.0, 1.0, 0.0];
        let mut dst = vec![10.0; 6];
        matmul(&mut dst, 1, 3, true, (2, 2, 3), MatRef::rows(&a, 3), MatRef::rows(&bt, 3).t(), 2.0);
        // a·b = [[-2, 4], [-2, 13]]; doubled and added to 10.
        assert_eq!(dst, vec![10.0, 6.0, 18.0, 10.0, 6.0, 36.0]);
    }

    #[test]
    fn layer_norm_backward_matches_finite_differences() {
        let x: Vec<f32> = (0..12).map(|i| ((i * 7) % 5) as f32 * 0.3 - 0.4).collect();
        let gamma = [0.5, 1.5, -1.0, 2.0];
        let beta = [0.1, 0.0, 0.2, -0.3];
        let dy: Vec<f32> = (0..12).map(|i| ((i * 3) % 7) as f32 * 0.1 - 0.2).collect();
        let loss = |x: &[f32]| -> f64 {
            let (y, _) = layer_norm(x, None, &gamma, Some(&beta), 1e-5, false);
            y.iter().zip(&dy).map(|(a, b)| f64::from(a * b)).sum()
        };
        let (_, cache) = layer_norm(&x, None, &gamma, Some(&beta), 1e-5, true);
        let (mut dg, mut db) = ([0.0; 4], [0.0; 4]);
        let mut dx = vec![7.0; 12];
        layer_norm_backward(&dy, &cache, &gamma, &mut dg, Some(&mut db), &mut dx, false);
        for i in 0..x.len() {
            let (mut hi, mut lo) = (x.clone(), x.clone());
            hi[i] += 1e-3;
            lo[i] -= 1e-3;
            let num = (loss(&hi) - loss(&lo)) / 2e-3;
            assert!((num - f64::from(dx[i])).abs() < 2e-3, "dx[{i}]: {num} vs {}", dx[i]);
        }
        assert!((db[0] - (dy[0] + dy[4] + dy[8])).abs() < 1e-6);
    }

    #[test]
    fn transposed_causal_softmax_normalises_each_query_over_its_past() {
        // Scores s[i][j] = i + j for 3 queries; stored transposed with row stride 16:
        // st[j·16 + i], padding columns filled with garbage.
        let mut st = vec![f32::NAN; 3 * 16];
        for j in 0..3 {
            for i in 0..3 {
                st[j * 16 + i] = (i + j) as f32;
            }
        }
        causal_softmax_t(&mut st, 3, 0.5);
        // Query 0 sees key 0 only; query 1 keys 0, 1; keys after the query get 0.
        assert_eq!((st[0], st[16], st[32]), (1.0, 0.0, 0.0));
        assert!((st[1] + st[17] - 1.0).abs() < 1e-6 && st[33] == 0.0);
        let e = [2.0f32, 3.0, 4.0].map(|v| (0.5 * v).exp());
        let total: f32 = e.iter().sum();
        assert!((st[34] - e[2] / total).abs() < 1e-6);
        assert!(st.iter().enumerate().all(|(x, v)| x % 16 < 3 || *v == 0.0), "padding zeroed");
    }

    #[test]
    fn transposed_softmax_backward_matches_finite_differences() {
        let (l, lp) = (4, 16);
        let mut scores = vec![0.0f32; l * lp];
        let mut w = vec![0.0f32; l * lp];
        for x in 0..l * lp {
            scores[x] = ((x * 5) % 7) as f32 * 0.3;
            w[x] = if x % lp < l { ((x * 3) % 5) as f32 * 0.2 - 0.4 } else { 0.0 };
        }
        let loss = |s: &[f32]| -> f64 {
            let mut p = s.to_vec();
            causal_softmax_t(&mut p, l, 0.7);
            p.iter().zip(&w).map(|(a, b)| f64::from(a * b)).sum()
        };
        let mut p = scores.clone();
        causal_softmax_t(&mut p, l, 0.7);
        let mut g = w.clone();
        causal_softmax_t_backward(&mut g, &p, l);
        for x in (0..l * lp).filter(|x| x % lp < l) {
            let (mut hi, mut lo) = (scores.clone(), scores.clone());
            hi[x] += 1e-3;
            lo[x] -= 1e-3;
            // The backward gives d/d(scaled score); the loss sees raw scores (× 0.7).
            let num = (loss(&hi) - loss(&lo)) / 2e-3 / 0.7;
            assert!((num - f64::from(g[x])).abs() < 1e-3, "{x}: {num} vs {}", g[x]);
        }
    }
}
