//! `pbvs experiment …`: studies made of many closed-loop runs.
//!
//! * [`forward_motion`]: the paper's observation that the 3-D sensor is noisier while the camera
//!   moves towards the target (experiment 2), mechanism by mechanism;
//! * [`robustness`]: Monte Carlo sweeps over noise, model errors and latency, for every
//!   estimator × filter × controller, parallel, deterministic and shardable.

pub mod forward_motion;
pub mod robustness;

use std::sync::atomic::{AtomicUsize, Ordering};

/// The most worker threads a study accepts (the CLI refuses larger `--threads`).
pub const MAX_THREADS: usize = 1024;

/// Workers started per core, at most: the studies are CPU-bound, so more threads than this add
/// only their stacks and working memory (512 of them under a 1 GB address-space limit aborted
/// on allocation failures), never speed. The results do not depend on the count.
pub const MAX_THREADS_PER_CORE: usize = 4;

/// `f` over `items` on `threads` threads, results in the items' order: the work is split by an
/// atomic counter, but each result only depends on its item, so the output is the same for any
/// thread count. `progress(done)` is called as items finish. At most [`MAX_THREADS`],
/// [`MAX_THREADS_PER_CORE`] per core and one per item are started; if the system refuses a
/// thread, the ones already running (or, with none, the calling thread) do the work.
pub fn parallel_map<T: Sync, R: Send>(
    items: &[T],
    threads: usize,
    f: impl Fn(&T) -> R + Sync,
    progress: impl Fn(usize) + Sync,
) -> Vec<R> {
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let cap = (MAX_THREADS_PER_CORE * available_threads()).min(MAX_THREADS);
    let threads = threads.clamp(1, items.len().clamp(1, cap));
    let work = || {
        let mut out = Vec::new();
        loop {
            let i = next.fetch_add(1, Ordering::Relaxed);
            let Some(item) = items.get(i) else { break };
            out.push((i, f(item)));
            progress(done.fetch_add(1, Ordering::Relaxed) + 1);
        }
        out
    };
    let work = &work;
    let mut results: Vec<(usize, R)> = std::thread::scope(|scope| {
        let mut workers = Vec::with_capacity(threads);
        for n in 0..threads {
            match std::thread::Builder::new().name(format!("pbvs-worker-{n}")).spawn_scoped(scope, work) {
                Ok(handle) => workers.push(handle),
                Err(_) => break,
            }
        }
        let mut results = if workers.is_empty() { work() } else { Vec::new() };
        for w in workers {
            match w.join() {
                Ok(part) => results.extend(part),
                Err(panic) => std::panic::resume_unwind(panic),
            }
        }
        results
    });
    results.sort_by_key(|(i, _)| *i);
    results.into_iter().map(|(_, r)| r).collect()
}

/// The machine's cores (at least 1).
#[must_use]
pub fn available_threads() -> usize {
    std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get)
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
        // A thread count far beyond the machine's (it used to panic: "failed to spawn thread").
        let many: Vec<u64> = (0..5000).collect();
        let names = std::sync::Mutex::new(std::collections::HashSet::new());
        let out = parallel_map(
            &many,
            100_000,
            |x| {
                names.lock().unwrap().insert(std::thread::current().name().map(str::to_owned));
                x + 1
            },
            |_| {},
        );
        assert_eq!(out, many.iter().map(|x| x + 1).collect::<Vec<_>>());
        // Four workers a core at most, whatever was asked.
        let workers = names.lock().unwrap().len();
        assert!(workers <= MAX_THREADS_PER_CORE * available_threads(), "{workers} workers");
    }
}
