//! The SLAM's use of the machine's cores: work that only reads the map, split across threads
//! so that the result is the same as one thread's, to the bit, on any number of cores.
//!
//! The threads are rayon's pool: a scan's two halves of work take about a millisecond each,
//! and spawning a thread for each costs a fifth of that.

use rayon::prelude::*;

/// `f` of every item, in the items' order, each item on whichever of the pool's threads is
/// free.
pub(super) fn in_parallel<T: Sync, R: Send>(
    items: &[T],
    f: impl Fn(&T) -> R + Sync + Send,
) -> Vec<R> {
    items.par_iter().with_max_len(1).map(f).collect()
}

/// `(a(), b())`, `b` on a second thread when one is free.
pub(super) fn join<A: Send, B: Send>(
    a: impl FnOnce() -> A + Send,
    b: impl FnOnce() -> B + Send,
) -> (A, B) {
    rayon::join(a, b)
}

/// `f` of every item, in place, the items spread over the pool's threads.
pub(super) fn for_each_mut<T: Send>(items: &mut [T], f: impl Fn(&mut T) + Sync + Send) {
    items.par_iter_mut().with_max_len(1).for_each(f);
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_parallel_map_keeps_the_items_order() {
        for n in [0, 1, 2, 3, 7, 100] {
            let items: Vec<u64> = (0..n).collect();
            let square = |x: &u64| x * x + 1;
            assert_eq!(
                super::in_parallel(&items, square),
                items.iter().map(square).collect::<Vec<_>>()
            );
        }
    }

    #[test]
    fn join_returns_each_result_in_its_place() {
        let (a, b) = super::join(|| "first", || 2 + 2);
        assert_eq!((a, b), ("first", 4));
    }

    #[test]
    fn for_each_mut_reaches_every_item() {
        for n in [0, 1, 2, 5] {
            let mut items: Vec<u64> = (0..n).collect();
            super::for_each_mut(&mut items, |x| *x = *x * 10 + 1);
            assert_eq!(items, (0..n).map(|x| x * 10 + 1).collect::<Vec<_>>());
        }
    }
}
