//! Deterministic parallel reductions.
//!
//! Work is split into fixed-size chunks (independent of the thread count), each chunk is folded
//! sequentially, and the chunk results are merged in chunk order on the calling thread. The
//! result is therefore bit-identical for any number of rayon threads.

use rayon::prelude::*;

/// Points per chunk. Fixed, so reductions do not depend on the thread count.
pub const CHUNK: usize = 256;

/// Folds `items` in fixed chunks in parallel and merges the partial results in order.
pub fn map_reduce<T, A, I, F, M>(items: &[T], init: I, fold: F, merge: M) -> A
where
    T: Sync,
    A: Send,
    I: Fn() -> A + Sync,
    F: Fn(&mut A, &T) + Sync,
    M: Fn(&mut A, A),
{
    // Zero-sized state: no allocation.
    let mut none = vec![(); items.len()];
    map_reduce_with_state(
        items,
        &mut none,
        init,
        |acc, item, _| fold(acc, item),
        merge,
    )
}

/// Like [`map_reduce`], with one mutable state slot per item (e.g. a search hint) that the fold
/// may update. Chunking and merge order are the same, so results stay thread-count independent.
pub fn map_reduce_with_state<T, S, A, I, F, M>(
    items: &[T],
    state: &mut [S],
    init: I,
    fold: F,
    merge: M,
) -> A
where
    T: Sync,
    S: Send,
    A: Send,
    I: Fn() -> A + Sync,
    F: Fn(&mut A, &T, &mut S) + Sync,
    M: Fn(&mut A, A),
{
    let partials: Vec<A> = items
        .par_chunks(CHUNK)
        .zip(state.par_chunks_mut(CHUNK))
        .map(|(chunk, st)| {
            let mut acc = init();
            for (item, s) in chunk.iter().zip(st.iter_mut()) {
                fold(&mut acc, item, s);
            }
            acc
        })
        .collect();
    let mut total = init();
    for p in partials {
        merge(&mut total, p);
    }
    total
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sum_is_identical_across_thread_counts() {
        let xs: Vec<f64> = (0..100_000)
            .map(|i| ((i as f64) * 0.37).sin() * 1e-3)
            .collect();
        let run = |threads: usize| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| map_reduce(&xs, || 0.0, |a, x| *a += x, |a, b| *a += b))
        };
        let one = run(1);
        assert_eq!(one.to_bits(), run(2).to_bits());
        assert_eq!(one.to_bits(), run(3).to_bits());
    }
}
