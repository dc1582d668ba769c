//! `pbvs experiment …`: studies made of many closed-loop runs.
//!
//! * [`forward_motion`]: the paper's observation that the 3-D sensor is noisier while the camera
//!   moves towards the target (experiment 2), mechanism by mechanism;
//! * [`robustness`]: Monte Carlo sweeps over noise, model errors and latency, for every
//!   estimator × filter × controller, parallel, deterministic and shardable.

pub mod forward_motion;
pub mod robustness;

use std::sync::atomic::{AtomicUsize, Ordering};

/// `f` over `items` on `threads` threads, results in the items' order: the work is split by an
/// atomic counter, but each result only depends on its item, so the output is the same for any
/// thread count. `progress(done)` is called as items finish.
pub fn parallel_map<T: Sync, R: Send>(
    items: &[T],
    threads: usize,
    f: impl Fn(&T) -> R + Sync,
    progress: impl Fn(usize) + Sync,
) -> Vec<R> {
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let threads = threads.clamp(1, items.len().max(1));
    let mut results: Vec<(usize, R)> = std::thread::scope(|scope| {
        let workers: Vec<_> = (0..threads)
            .map(|_| {
                scope.spawn(|| {
                    let mut out = Vec::new();
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        let Some(item) = items.get(i) else { break };
                        out.push((i, f(item)));
                        progress(done.fetch_add(1, Ordering::Relaxed) + 1);
                    }
                    out
                })
            })
            .collect();
        workers.into_iter().flat_map(|w| w.join().expect("a worker panicked")).collect()
    });
    results.sort_by_key(|(i, _)| *i);
    results.into_iter().map(|(_, r)| r).collect()
}

/// The machine's cores (at least 1).
#[must_use]
pub fn available_threads() -> usize {
    std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get)
}

/// Mean and the half-width of its 95 % confidence interval (normal approximation).
#[must_use]
pub fn mean_ci95(values: &[f64]) -> (f64, f64) {
    let n = values.len() as f64;
    if values.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let mean = values.iter().sum::<f64>() / n;
    if values.len() < 2 {
        return (mean, f64::NAN);
    }
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, 1.96 * (var / n).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parallel_map_keeps_order_for_any_thread_count() {
        let items: Vec<u64> = (0..257).collect();
        let one = parallel_map(&items, 1, |x| x * x, |_| {});
        for threads in [2, 3, 8] {
            assert_eq!(parallel_map(&items, threads, |x| x * x, |_| {}), one);
        }
        assert!(parallel_map(&[] as &[u64], 4, |x| *x, |_| {}).is_empty());
    }

    #[test]
    fn ci_of_a_known_sample() {
        let (m, h) = mean_ci95(&[1.0, 2.0, 3.0, 4.0]);
        assert_eq!(m, 2.5);
        assert!((h - 1.96 * (1.666_666_666_666_666_7f64 / 4.0).sqrt()).abs() < 1e-12);
    }
}
