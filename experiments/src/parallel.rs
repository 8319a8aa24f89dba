//! Independent runs on all cores, with a progress bar.

use std::sync::atomic::{AtomicUsize, Ordering};

use indicatif::ProgressBar;

/// Threads to use when the caller does not say: every online CPU.
pub fn default_threads() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// Runs `job(0..jobs)` on `threads` threads and returns the results in job order. Each
/// finished job advances `progress` by one. Jobs are independent and seeded by their index,
/// so the result does not depend on the thread count.
pub fn run_jobs<T: Send>(
    jobs: usize,
    threads: usize,
    progress: &ProgressBar,
    job: impl Fn(usize) -> T + Sync,
) -> Vec<T> {
    let next = AtomicUsize::new(0);
    let mut results: Vec<Option<T>> = (0..jobs).map(|_| None).collect();
    let threads = threads.clamp(1, jobs.max(1));
    std::thread::scope(|scope| {
        let workers: Vec<_> = (0..threads)
            .map(|_| {
                scope.spawn(|| {
                    let mut done = Vec::new();
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        if i >= jobs {
                            break done;
                        }
                        done.push((i, job(i)));
                        progress.inc(1);
                    }
                })
            })
            .collect();
        for w in workers {
            // A panicking job is a bug in the experiment code: re-raise it here.
            let done = w.join().unwrap_or_else(|e| std::panic::resume_unwind(e));
            for (i, r) in done {
                results[i] = Some(r);
            }
        }
    });
    results.into_iter().flatten().collect()
}

/// A seed for one independent stream: `base` mixed with a run index and a stream name
/// (splitmix64 finalizer), so runs and streams never share a sequence.
pub fn derive_seed(base: u64, run: u64, stream: &str) -> u64 {
    let mut z =
        reflex_runtime::node::node_seed(base, stream) ^ run.wrapping_mul(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn results_come_back_in_job_order_whatever_the_threads() {
        let bar = ProgressBar::hidden();
        let one = run_jobs(50, 1, &bar, |i| i * i);
        let four = run_jobs(50, 4, &bar, |i| i * i);
        assert_eq!(one, four);
        assert_eq!(one[7], 49);
        assert_eq!(bar.position(), 100);
        assert!(run_jobs(0, 4, &bar, |i| i).is_empty());
    }

    #[test]
    fn derived_seeds_differ_by_run_and_stream() {
        let a = derive_seed(1, 0, "world");
        assert_ne!(a, derive_seed(1, 1, "world"));
        assert_ne!(a, derive_seed(1, 0, "learner"));
        assert_ne!(a, derive_seed(2, 0, "world"));
        assert_eq!(a, derive_seed(1, 0, "world"));
    }
}
