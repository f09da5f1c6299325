//! Admission of a session change, before it waits for anything: load is
//! shed, not queued.
//!
//! - A change is refused at once ([`Error::Busy`], 503 + Retry-After) when
//!   the CPU pool would not admit it behind every change already waiting
//!   (for a session or for a CPU slot; see [`super::cpu::CpuPool::admits`]).
//! - At most `sessions.max_waiting` changes wait for one session; one more
//!   is refused the same way.
//! - A handle move waiting for its session is superseded by the next move of
//!   that session: the waiting one answers [`Error::Superseded`] (409) and is
//!   not applied, the new one takes its place. A dragging client thus gets
//!   its latest target solved next, and a session never has more than one
//!   move waiting.

use std::future::Future;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

use tokio::sync::oneshot;

use super::service::Service;
use super::slot::Slot;
use super::Error;

/// What kind of change asks to wait for a session.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ChangeKind {
    /// `PUT /handles`: superseded by a later move while it waits.
    Move,
    /// `/align`, `/strokes`: waits its turn, within the session's bound.
    Other,
}

/// The waiting room of one session.
#[derive(Debug, Default)]
pub struct SessionQueue {
    /// Changes waiting for the session's mutex.
    waiting: AtomicUsize,
    /// The move waiting now, if any: its ticket and the way to supersede it.
    pending_move: Mutex<Option<(u64, oneshot::Sender<()>)>>,
    next_ticket: AtomicU64,
}

impl SessionQueue {
    /// Changes waiting for the session now.
    pub fn waiting(&self) -> usize {
        self.waiting.load(Ordering::SeqCst)
    }
}

/// A change admitted to wait for its session. It counts as waiting (in the
/// service's and the session's totals) until [`wait`](Self::wait) ends.
pub(super) struct Admission {
    svc: Arc<Service>,
    slot: Arc<Slot>,
    /// A move's ticket and the signal that a later move superseded it.
    superseded: Option<(u64, oneshot::Receiver<()>)>,
}

impl Admission {
    /// Admit a change of `slot`, or refuse it at once.
    pub fn enter(svc: &Arc<Service>, slot: &Arc<Slot>, kind: ChangeKind) -> Result<Self, Error> {
        let q = &slot.queue;
        let ahead = svc.changes_waiting.load(Ordering::SeqCst) + svc.cpu.stats().waiting;
        let superseded = match kind {
            ChangeKind::Move => {
                let mut pending = q.pending_move.lock().unwrap_or_else(|p| p.into_inner());
                // A move that supersedes another takes its place in the line.
                let ahead = ahead.saturating_sub(usize::from(pending.is_some()));
                if !svc.cpu.admits(ahead) {
                    return Err(Error::Busy);
                }
                let (tx, rx) = oneshot::channel();
                let ticket = q.next_ticket.fetch_add(1, Ordering::SeqCst);
                if let Some((_, earlier)) = pending.replace((ticket, tx)) {
                    let _ = earlier.send(());
                }
                Some((ticket, rx))
            }
            ChangeKind::Other => {
                if q.waiting() >= svc.config.sessions.max_waiting || !svc.cpu.admits(ahead) {
                    return Err(Error::Busy);
                }
                None
            }
        };
        svc.changes_waiting.fetch_add(1, Ordering::SeqCst);
        q.waiting.fetch_add(1, Ordering::SeqCst);
        Ok(Admission {
            svc: svc.clone(),
            slot: slot.clone(),
            superseded,
        })
    }

    /// Wait for the session (`locked`: taking its mutex), unless a later
    /// move supersedes this one first.
    pub async fn wait<T>(
        mut self,
        locked: impl Future<Output = Result<T, Error>>,
    ) -> Result<T, Error> {
        let Some((ticket, mut superseded)) = self.superseded.take() else {
            return locked.await;
        };
        let result = tokio::select! {
            biased;
            Ok(()) = &mut superseded => {
                metrics::counter!("deformd_superseded_total").increment(1);
                Err(Error::Superseded)
            }
            r = locked => r,
        };
        let mut pending = self
            .slot
            .queue
            .pending_move
            .lock()
            .unwrap_or_else(|p| p.into_inner());
        if pending.as_ref().is_some_and(|(t, _)| *t == ticket) {
            *pending = None;
        }
        result
    }
}

impl Drop for Admission {
    fn drop(&mut self) {
        self.svc.changes_waiting.fetch_sub(1, Ordering::SeqCst);
        self.slot.queue.waiting.fetch_sub(1, Ordering::SeqCst);
    }
}
