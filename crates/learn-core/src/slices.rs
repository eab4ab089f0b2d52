//! Splitting a minibatch into slices whose gradients are computed side by
//! side (the DAgger student's and the encoder's `grad_shards`).

/// `n` items in `parts` contiguous slices as even as can be, as
/// `(start, len)`: each holds `⌊n / parts⌋` items, the first `n mod parts`
/// one more. `parts` is clamped to `1..=n` (no empty slice; one empty
/// slice for `n = 0`).
///
/// ```
/// assert_eq!(learn_core::even_slices(7, 3), vec![(0, 3), (3, 2), (5, 2)]);
/// assert_eq!(learn_core::even_slices(2, 4), vec![(0, 1), (1, 1)]);
/// ```
pub fn even_slices(n: usize, parts: usize) -> Vec<(usize, usize)> {
    let parts = parts.clamp(1, n.max(1));
    let (base, rem) = (n / parts, n % parts);
    (0..parts)
        .map(|k| (k * base + k.min(rem), base + usize::from(k < rem)))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The slices tile the items in order, lengths differing by at most one.
    #[test]
    fn slices_tile_the_items_evenly() {
        for n in 0..40 {
            for parts in 1..9 {
                let s = even_slices(n, parts);
                assert_eq!(s.len(), parts.min(n.max(1)), "n {n}, parts {parts}");
                let mut next = 0;
                for &(start, len) in &s {
                    assert_eq!(start, next, "n {n}, parts {parts}: {s:?}");
                    next += len;
                }
                assert_eq!(next, n, "n {n}, parts {parts}: {s:?}");
                let (lo, hi) = (
                    s.iter().map(|x| x.1).min().unwrap_or(0),
                    s.iter().map(|x| x.1).max().unwrap_or(0),
                );
                assert!(hi - lo <= 1, "n {n}, parts {parts}: {s:?}");
            }
        }
    }
}
