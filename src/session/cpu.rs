//! The bounded CPU pool: solves and encodes run on tokio's blocking pool, at
//! most `max_inflight` at once, with at most `max_queue` requests waiting for a
//! slot. One more waiter is refused at once ([`Busy`]) so overload turns into
//! 503 + Retry-After instead of an unbounded queue and growing latency.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::Instant;

use tokio::sync::{OwnedSemaphorePermit, Semaphore};

/// Every CPU slot is taken and the wait queue is full.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Busy;

/// Why a CPU job produced no value.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum JobError {
    /// Over capacity.
    Busy,
    /// The request's deadline passed while waiting for a slot.
    Timeout,
    /// The job panicked (the message, when it was a string).
    Panicked(String),
}

/// Semaphore-bounded access to the blocking pool.
#[derive(Debug)]
pub struct CpuPool {
    permits: Arc<Semaphore>,
    size: usize,
    waiting: AtomicUsize,
    max_queue: usize,
}

/// Occupancy of the pool.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct CpuStats {
    pub in_use: usize,
    pub waiting: usize,
    pub size: usize,
}

impl CpuPool {
    pub fn new(size: usize, max_queue: usize) -> Self {
        let size = size.max(1);
        CpuPool {
            permits: Arc::new(Semaphore::new(size)),
            size,
            waiting: AtomicUsize::new(0),
            max_queue,
        }
    }

    pub fn stats(&self) -> CpuStats {
        CpuStats {
            in_use: self.size - self.permits.available_permits(),
            waiting: self.waiting.load(Ordering::SeqCst),
            size: self.size,
        }
    }

    /// Take a slot, waiting (FIFO: tokio's semaphore is fair) when all are
    /// busy, unless `max_queue` requests already wait or `deadline` passes.
    pub async fn acquire(&self, deadline: Instant) -> Result<OwnedSemaphorePermit, JobError> {
        if let Ok(p) = self.permits.clone().try_acquire_owned() {
            return Ok(p);
        }
        let queued = self.waiting.fetch_add(1, Ordering::SeqCst);
        let _leave = Leave(&self.waiting);
        if queued >= self.max_queue {
            return Err(JobError::Busy);
        }
        let acquire = self.permits.clone().acquire_owned();
        match tokio::time::timeout_at(deadline.into(), acquire).await {
            Ok(Ok(p)) => Ok(p),
            // The semaphore is never closed.
            Ok(Err(_)) => Err(JobError::Busy),
            Err(_) => Err(JobError::Timeout),
        }
    }

    /// Run `f` on the blocking pool once a slot is free. A panic in `f` is
    /// caught and reported as [`JobError::Panicked`]; the process lives on.
    pub async fn run<T, F>(&self, deadline: Instant, f: F) -> Result<T, JobError>
    where
        T: Send + 'static,
        F: FnOnce() -> T + Send + 'static,
    {
        let permit = self.acquire(deadline).await?;
        let job = tokio::task::spawn_blocking(move || {
            let _permit = permit;
            f()
        });
        job.await.map_err(|e| {
            let msg = if e.is_panic() {
                let p = e.into_panic();
                p.downcast_ref::<&str>()
                    .map(|s| s.to_string())
                    .or_else(|| p.downcast_ref::<String>().cloned())
                    .unwrap_or_else(|| "panic".to_string())
            } else {
                "cancelled".to_string()
            };
            JobError::Panicked(msg)
        })
    }
}

struct Leave<'a>(&'a AtomicUsize);

impl Drop for Leave<'_> {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::SeqCst);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    fn later() -> Instant {
        Instant::now() + Duration::from_secs(10)
    }

    #[tokio::test]
    async fn refuses_beyond_the_queue_bound() {
        let pool = Arc::new(CpuPool::new(1, 1));
        let held = pool.acquire(later()).await.unwrap();
        let p2 = pool.clone();
        let waiter = tokio::spawn(async move { p2.acquire(later()).await.map(|_| ()) });
        while pool.stats().waiting == 0 {
            tokio::task::yield_now().await;
        }
        assert_eq!(pool.acquire(later()).await.unwrap_err(), JobError::Busy);
        drop(held);
        assert_eq!(waiter.await.unwrap(), Ok(()));
        assert_eq!(pool.stats().waiting, 0);
        assert_eq!(pool.stats().in_use, 0);
    }

    #[tokio::test]
    async fn deadline_and_panics_are_reported() {
        let pool = CpuPool::new(1, 4);
        let _held = pool.acquire(later()).await.unwrap();
        let soon = Instant::now() + Duration::from_millis(20);
        assert_eq!(pool.acquire(soon).await.unwrap_err(), JobError::Timeout);
        drop(_held);
        let r: Result<(), _> = pool.run(later(), || panic!("boom")).await;
        assert_eq!(r, Err(JobError::Panicked("boom".into())));
        assert_eq!(pool.run(later(), || 7).await, Ok(7));
    }
}
