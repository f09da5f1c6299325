//! One session in memory: its acknowledged snapshot (record + positions,
//! readable without waiting), its FIFO mutex (one change at a time, in
//! arrival order), and the live engine state (a [`Deformer`] holding the
//! factorization: a cache, rebuilt from the record when missing).

use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, RwLock};

use crate::deform::Deformer;

use super::record::SessionRecord;
use super::template::Template;

/// What a session has acknowledged: the durable record and its positions.
#[derive(Debug, Clone)]
pub struct Snapshot {
    pub record: SessionRecord,
    /// #V by 3 current positions.
    pub positions: Arc<Vec<[f64; 3]>>,
}

/// The engine side of a session: the deformer, which knows *before*
/// solving whether a factorization is coming
/// ([`Deformer::needs_factorization`]).
pub struct Live {
    pub deformer: Deformer,
}

impl Live {
    /// The engine state of a session with `record` on `template`, continuing
    /// from the acknowledged `positions` (#V by 3), so a rebuilt session —
    /// after a restart or an eviction — answers as the original would.
    pub fn new(template: &Template, record: &SessionRecord, positions: &[[f64; 3]]) -> Live {
        let mut deformer = Deformer::new(
            template.mesh.clone(),
            template.topology.clone(),
            record.params(),
        );
        deformer.set_positions(positions);
        Live { deformer }
    }
}

/// State guarded by the session's FIFO mutex.
#[derive(Default)]
pub struct Guarded {
    pub live: Option<Live>,
    /// Set once the session is deleted or expired: queued requests see 404.
    pub deleted: bool,
}

/// A session slot in the service.
pub struct Slot {
    pub id: String,
    pub template: Arc<Template>,
    /// tokio's mutex is fair: waiters are served in arrival order.
    pub guarded: Arc<tokio::sync::Mutex<Guarded>>,
    snapshot: RwLock<Arc<Snapshot>>,
    /// Milliseconds since the Unix epoch of the last request.
    last_access_ms: AtomicU64,
    /// Bytes of the live factorization, as accounted in the global total.
    pub factor_bytes: AtomicUsize,
}

impl Slot {
    pub fn new(template: Arc<Template>, snapshot: Snapshot, last_access_ms: u64) -> Slot {
        Slot {
            id: snapshot.record.id.clone(),
            template,
            guarded: Arc::new(tokio::sync::Mutex::new(Guarded::default())),
            snapshot: RwLock::new(Arc::new(snapshot)),
            last_access_ms: AtomicU64::new(last_access_ms),
            factor_bytes: AtomicUsize::new(0),
        }
    }

    pub fn snapshot(&self) -> Arc<Snapshot> {
        self.snapshot
            .read()
            .unwrap_or_else(|p| p.into_inner())
            .clone()
    }

    /// Replace the acknowledged state (only under the session mutex).
    pub fn publish(&self, s: Snapshot) {
        *self.snapshot.write().unwrap_or_else(|p| p.into_inner()) = Arc::new(s);
    }

    pub fn touch(&self, now_ms: u64) {
        self.last_access_ms.fetch_max(now_ms, Ordering::Relaxed);
    }

    pub fn last_access_ms(&self) -> u64 {
        self.last_access_ms.load(Ordering::Relaxed)
    }
}
