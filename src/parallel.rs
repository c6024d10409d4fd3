//! Cores and workers: the one place that reads how many cores there are, and the one worker
//! pool (scoped threads pulling items from a shared queue, longest first when the caller sorts).

use std::collections::VecDeque;
use std::sync::Mutex;

/// The number of cores this process may use (`std::thread::available_parallelism`, 1 when
/// unknown).
pub fn cores() -> usize {
    std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
}

/// Threads per worker when `workers` jobs share the cores (at least 1).
pub fn threads_per_worker(workers: usize) -> usize {
    (cores() / workers.max(1)).max(1)
}

/// Runs `work` on every item with at most `workers` scoped threads pulling from one queue in
/// order; returns when all items are done. `work` is called once per item, from any thread.
pub fn for_each_queued<T: Send>(items: Vec<T>, workers: usize, work: impl Fn(T) + Sync) {
    let total = items.len();
    let queue = Mutex::new(items.into_iter().collect::<VecDeque<T>>());
    std::thread::scope(|scope| {
        for _ in 0..workers.max(1).min(total.max(1)) {
            scope.spawn(|| {
                loop {
                    let next = queue.lock().unwrap().pop_front();
                    let Some(item) = next else { break };
                    work(item);
                }
            });
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_item_runs_once_whatever_the_worker_count() {
        for workers in [0, 1, 3, 50] {
            let seen = Mutex::new(Vec::new());
            for_each_queued((0..20).collect(), workers, |i| seen.lock().unwrap().push(i));
            let mut v = seen.into_inner().unwrap();
            v.sort();
            assert_eq!(v, (0..20).collect::<Vec<_>>(), "workers = {workers}");
        }
    }

    #[test]
    fn threads_per_worker_is_at_least_one() {
        assert_eq!(threads_per_worker(cores() * 4), 1);
        assert_eq!(threads_per_worker(0), cores());
        assert_eq!(threads_per_worker(1), cores());
    }
}
