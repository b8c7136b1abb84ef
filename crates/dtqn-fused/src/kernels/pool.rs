//! The buffer pool: activation buffers go back to a per-thread pool instead of the allocator.

use std::cell::RefCell;
use std::ops::{Deref, DerefMut};

thread_local! {
    static POOL: RefCell<Vec<Vec<f32>>> = const { RefCell::new(Vec::new()) };
}

/// Buffers below this many floats come from the allocator directly.
const POOLED: usize = 4096;

/// An `f32` buffer that goes back to a per-thread pool when dropped: the update allocates the
/// same few dozen activation buffers every time, and fresh memory costs page faults.
#[derive(Debug, Default)]
pub struct Buf(Vec<f32>);

impl Buf {
    fn take(n: usize) -> Vec<f32> {
        if n >= POOLED {
            let hit = POOL.with(|p| {
                let mut p = p.borrow_mut();
                let best = p
                    .iter()
                    .enumerate()
                    .filter(|(_, v)| v.capacity() >= n)
                    .min_by_key(|(_, v)| v.capacity())
                    .map(|(i, _)| i);
                best.map(|i| p.swap_remove(i))
            });
            if let Some(v) = hit {
                return v;
            }
        }
        Vec::with_capacity(n)
    }

    /// `n` zeros.
    pub fn zeros(n: usize) -> Self {
        let mut v = Self::take(n);
        v.clear();
        v.resize(n, 0.0);
        Self(v)
    }

    /// `n` values of unspecified content, for outputs that are written in full.
    pub fn scratch(n: usize) -> Self {
        let mut v = Self::take(n);
        v.truncate(n);
        v.resize(n, 0.0);
        Self(v)
    }

    /// An empty buffer with room for `n` values.
    pub fn with_capacity(n: usize) -> Self {
        let mut v = Self::take(n);
        v.clear();
        Self(v)
    }

    /// A copy of `s`.
    pub fn copy(s: &[f32]) -> Self {
        let mut b = Self::with_capacity(s.len());
        b.extend_from_slice(s);
        b
    }
}

impl Clone for Buf {
    fn clone(&self) -> Self {
        Self::copy(&self.0)
    }
}

impl Drop for Buf {
    fn drop(&mut self) {
        let v = std::mem::take(&mut self.0);
        if v.capacity() >= POOLED {
            // During thread teardown the pool may be gone; the buffer is then simply freed.
            let _ = POOL.try_with(|p| {
                let mut p = p.borrow_mut();
                if p.len() < 256 {
                    p.push(v);
                }
            });
        }
    }
}

impl Deref for Buf {
    type Target = Vec<f32>;
    fn deref(&self) -> &Vec<f32> {
        &self.0
    }
}

impl DerefMut for Buf {
    fn deref_mut(&mut self) -> &mut Vec<f32> {
        &mut self.0
    }
}
