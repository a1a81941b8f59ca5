//! Independent jobs spread over a few scoped threads, results in job order.
//!
//! OMA's SSI work is a handful of projections and then a hundred or more
//! eigenproblems of different sizes; handing them out one at a time from a
//! shared counter, largest first (the caller orders them), keeps two cores
//! busy to the end where one thread per SSI setting left one idle. Each job's
//! result lands in its own slot, so the output does not depend on the thread
//! count or on which thread ran what.

use std::sync::atomic::{AtomicUsize, Ordering};

/// `f` on every job, on up to `threads` threads (1: on the caller's), in the
/// order given; results in job order.
pub(crate) fn run<J: Sync, R: Send>(
    jobs: &[J],
    threads: usize,
    f: impl Fn(&J) -> R + Sync,
) -> Vec<R> {
    let threads = threads.clamp(1, jobs.len().max(1));
    if threads == 1 {
        return jobs.iter().map(f).collect();
    }
    let next = AtomicUsize::new(0);
    let mut done: Vec<(usize, R)> = std::thread::scope(|s| {
        let workers: Vec<_> = (0..threads)
            .map(|_| {
                s.spawn(|| {
                    let mut mine = Vec::new();
                    loop {
                        let k = next.fetch_add(1, Ordering::Relaxed);
                        let Some(job) = jobs.get(k) else { break };
                        mine.push((k, f(job)));
                    }
                    mine
                })
            })
            .collect();
        workers
            .into_iter()
            .flat_map(|w| match w.join() {
                Ok(mine) => mine,
                // A job that panicked is a bug: let it surface as one.
                Err(p) => std::panic::resume_unwind(p),
            })
            .collect()
    });
    done.sort_by_key(|(k, _)| *k);
    done.into_iter().map(|(_, r)| r).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn results_are_in_job_order_whatever_the_thread_count() {
        let jobs: Vec<u64> = (0..97).collect();
        let want: Vec<u64> = jobs.iter().map(|j| j * j + 1).collect();
        for threads in [0, 1, 2, 3, 8, 200] {
            assert_eq!(
                run(&jobs, threads, |j| j * j + 1),
                want,
                "{threads} threads"
            );
        }
        assert!(run(&[] as &[u64], 2, |j| *j).is_empty());
    }
}
