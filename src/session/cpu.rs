//! The bounded CPU pool: solves and encodes run on tokio's blocking pool, at
//! most `max_inflight` at once. Load is shed instead of queued: a request is
//! refused at once ([`JobError::Busy`], so 503 + Retry-After) when
//! `max_queue` requests already wait, or when the wait it would face —
//! the jobs ahead of it times the mean job duration, over the pool size —
//! exceeds `max_wait`. Overload thus turns into quick refusals, not into an
//! unbounded queue and growing latency, and the pool recovers by itself as
//! soon as the load drops.

use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use tokio::sync::{OwnedSemaphorePermit, Semaphore};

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
    max_wait: Duration,
    /// Exponential moving average of job durations, nanoseconds (0 until
    /// the first job ends).
    mean_job_ns: Arc<AtomicU64>,
}

/// Occupancy of the pool.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct CpuStats {
    pub in_use: usize,
    pub waiting: usize,
    pub size: usize,
    /// Mean duration of recent jobs, microseconds.
    pub mean_job_us: u64,
}

/// A CPU slot; its hold time feeds the pool's mean job duration.
#[derive(Debug)]
pub struct CpuPermit {
    _permit: OwnedSemaphorePermit,
    since: Instant,
    mean_job_ns: Arc<AtomicU64>,
}

impl Drop for CpuPermit {
    fn drop(&mut self) {
        let took = self.since.elapsed().as_nanos().min(u64::MAX as u128) as u64;
        // Weight 1/8 for the newest job: a few jobs move the estimate.
        let _ = self
            .mean_job_ns
            .fetch_update(Ordering::Relaxed, Ordering::Relaxed, |m| {
                Some(if m == 0 { took } else { m - m / 8 + took / 8 })
            });
    }
}

impl CpuPool {
    pub fn new(size: usize, max_queue: usize, max_wait: Duration) -> Self {
        let size = size.max(1);
        CpuPool {
            permits: Arc::new(Semaphore::new(size)),
            size,
            waiting: AtomicUsize::new(0),
            max_queue,
            max_wait,
            mean_job_ns: Arc::new(AtomicU64::new(0)),
        }
    }

    pub fn stats(&self) -> CpuStats {
        CpuStats {
            in_use: self.size - self.permits.available_permits(),
            waiting: self.waiting.load(Ordering::SeqCst),
            size: self.size,
            mean_job_us: self.mean_job_ns.load(Ordering::Relaxed) / 1000,
        }
    }

    /// Whether a request with `ahead` other requests before it (waiting for
    /// this pool, or for a session that will then wait for it) would be
    /// admitted: there is a free slot and nobody ahead, or the queue has
    /// room and the expected wait is within `max_wait`.
    pub fn admits(&self, ahead: usize) -> bool {
        if ahead == 0 && self.permits.available_permits() > 0 {
            return true;
        }
        ahead < self.max_queue && self.expected_wait(ahead) <= self.max_wait
    }

    /// The wait of a request with `ahead` requests queued before it: every
    /// slot's job and every job ahead run, `size` at a time, for the mean
    /// job duration each.
    pub fn expected_wait(&self, ahead: usize) -> Duration {
        let mean = self.mean_job_ns.load(Ordering::Relaxed);
        let rounds = (ahead + 1).div_ceil(self.size) as u64;
        Duration::from_nanos(mean.saturating_mul(rounds))
    }

    /// Take a slot, waiting (FIFO: tokio's semaphore is fair) when all are
    /// busy, unless admission refuses ([`admits`](Self::admits)) or
    /// `deadline` passes.
    pub async fn acquire(&self, deadline: Instant) -> Result<CpuPermit, JobError> {
        self.take(deadline, true).await
    }

    /// Take a slot for a request admitted earlier (a session change, whose
    /// admission counted it among those ahead): it waits its turn until
    /// `deadline`, so refusals happen only on arrival, at once.
    pub async fn acquire_admitted(&self, deadline: Instant) -> Result<CpuPermit, JobError> {
        self.take(deadline, false).await
    }

    async fn take(&self, deadline: Instant, admit: bool) -> Result<CpuPermit, JobError> {
        let permit = match self.permits.clone().try_acquire_owned() {
            Ok(p) => p,
            Err(_) => {
                let queued = self.waiting.fetch_add(1, Ordering::SeqCst);
                let _leave = Leave(&self.waiting);
                if admit && !self.admits(queued) {
                    return Err(JobError::Busy);
                }
                let acquire = self.permits.clone().acquire_owned();
                match tokio::time::timeout_at(deadline.into(), acquire).await {
                    Ok(Ok(p)) => p,
                    // The semaphore is never closed.
                    Ok(Err(_)) => return Err(JobError::Busy),
                    Err(_) => return Err(JobError::Timeout),
                }
            }
        };
        Ok(CpuPermit {
            _permit: permit,
            since: Instant::now(),
            mean_job_ns: self.mean_job_ns.clone(),
        })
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
        let pool = Arc::new(CpuPool::new(1, 1, Duration::from_secs(60)));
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
        let pool = CpuPool::new(1, 4, Duration::from_secs(60));
        let _held = pool.acquire(later()).await.unwrap();
        let soon = Instant::now() + Duration::from_millis(20);
        assert_eq!(pool.acquire(soon).await.unwrap_err(), JobError::Timeout);
        drop(_held);
        let r: Result<(), _> = pool.run(later(), || panic!("boom")).await;
        assert_eq!(r, Err(JobError::Panicked("boom".into())));
        assert_eq!(pool.run(later(), || 7).await, Ok(7));
    }

    #[tokio::test]
    async fn a_wait_longer_than_max_wait_is_refused_at_once() {
        let pool = Arc::new(CpuPool::new(1, 64, Duration::from_millis(100)));
        // One 60 ms job teaches the pool its mean.
        pool.run(later(), || std::thread::sleep(Duration::from_millis(60)))
            .await
            .unwrap();
        let mean = pool.stats().mean_job_us;
        assert!((60_000..1_000_000).contains(&mean), "{mean}");
        assert!(pool.admits(0), "a free slot admits");
        let held = pool.acquire(later()).await.unwrap();
        // Behind the running job: one mean (< 100 ms) is admitted, two are not.
        assert!(pool.admits(0));
        assert!(!pool.admits(1));
        let p2 = pool.clone();
        let waiter = tokio::spawn(async move { p2.acquire(later()).await.map(|_| ()) });
        while pool.stats().waiting == 0 {
            tokio::task::yield_now().await;
        }
        let t0 = Instant::now();
        assert_eq!(pool.acquire(later()).await.unwrap_err(), JobError::Busy);
        assert!(
            t0.elapsed() < Duration::from_millis(50),
            "refused without waiting"
        );
        drop(held);
        assert_eq!(waiter.await.unwrap(), Ok(()));
        // The load is gone: admitted again.
        assert!(pool.admits(0));
    }
}
