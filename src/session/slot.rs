//! One session in memory: its acknowledged snapshot (record + positions,
//! readable without waiting), its FIFO mutex (one change at a time, in
//! arrival order), and the live engine state (a [`Deformer`] holding the
//! factorization: a cache, rebuilt from the record when missing).

use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, RwLock};

use crate::deform::{Deformer, Method, Params};
use crate::mesh::TriMesh;

use super::queue::SessionQueue;
use super::record::SessionRecord;
use super::template::Template;

/// What a session has acknowledged: the durable record and its positions.
#[derive(Debug, Clone)]
pub struct Snapshot {
    pub record: SessionRecord,
    /// #V by 3 current positions.
    pub positions: Arc<Vec<[f64; 3]>>,
    /// The session's rest pose: the template moved by the record's alignment
    /// (the template's own mesh when there is none).
    pub rest: Arc<TriMesh>,
}

/// The rest pose of a session with `alignment` on `template`.
pub fn rest_pose(template: &Template, alignment: Option<&[f64; 16]>) -> Arc<TriMesh> {
    match alignment {
        None => template.mesh.clone(),
        Some(m) => Arc::new(TriMesh {
            positions: template
                .mesh
                .positions
                .iter()
                .map(|&p| apply_affine(m, p))
                .collect(),
            triangles: template.mesh.triangles.clone(),
        }),
    }
}

/// `M · [p, 1]` for a column-major affine 4×4 `m`.
pub fn apply_affine(m: &[f64; 16], p: [f64; 3]) -> [f64; 3] {
    std::array::from_fn(|r| m[r] * p[0] + m[4 + r] * p[1] + m[8 + r] * p[2] + m[12 + r])
}

/// The engine side of a session: the deformer of its method, which knows
/// *before* solving whether a factorization is coming
/// ([`Deformer::needs_factorization`]), and the deformer of the last sketch
/// fit when that used another method.
pub struct Live {
    pub deformer: Deformer,
    pub fit: Option<Deformer>,
}

impl Live {
    /// The engine state of a session with `record` on `template` at rest
    /// pose `rest`, continuing from the acknowledged `positions` (#V by 3),
    /// so a rebuilt session — after a restart or an eviction — answers as
    /// the original would.
    pub fn new(
        template: &Template,
        rest: &Arc<TriMesh>,
        record: &SessionRecord,
        positions: &[[f64; 3]],
    ) -> Live {
        let mut deformer = Deformer::new(rest.clone(), template.topology.clone(), record.params());
        deformer.set_positions(positions);
        Live {
            deformer,
            fit: None,
        }
    }

    /// The deformer for `method`: the session's own, or the fit deformer
    /// (built on `rest` for that method, from `positions`, when missing).
    pub fn deformer_for(
        &mut self,
        method: Method,
        template: &Template,
        rest: &Arc<TriMesh>,
        positions: &[[f64; 3]],
    ) -> &mut Deformer {
        if method == self.deformer.params().method {
            return &mut self.deformer;
        }
        if self
            .fit
            .as_ref()
            .is_none_or(|d| d.params().method != method)
        {
            let params = Params {
                method,
                ..*self.deformer.params()
            };
            let mut d = Deformer::new(rest.clone(), template.topology.clone(), params);
            d.set_positions(positions);
            self.fit = Some(d);
        }
        let d = self.fit.as_mut().expect("just built");
        d.set_positions(positions);
        d
    }

    /// Bytes held by the deformers: factorizations and engine state.
    pub fn bytes(&self) -> usize {
        self.deformer.bytes() + self.fit.as_ref().map_or(0, Deformer::bytes)
    }

    /// Continue every deformer from `positions` (#V by 3).
    pub fn set_positions(&mut self, positions: &[[f64; 3]]) {
        self.deformer.set_positions(positions);
        if let Some(d) = &mut self.fit {
            d.set_positions(positions);
        }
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
    /// The record's owner (fixed for the session's life), for lookups.
    pub owner: Option<String>,
    /// tokio's mutex is fair: waiters are served in arrival order.
    pub guarded: Arc<tokio::sync::Mutex<Guarded>>,
    snapshot: RwLock<Arc<Snapshot>>,
    /// Milliseconds since the Unix epoch of the last request.
    last_access_ms: AtomicU64,
    /// Bytes of the engine state ([`Live::bytes`]), as accounted in the
    /// service's memory total.
    pub engine_bytes: AtomicUsize,
    /// Changes waiting for the session ([`super::queue`]).
    pub queue: SessionQueue,
}

impl Slot {
    pub fn new(template: Arc<Template>, snapshot: Snapshot, last_access_ms: u64) -> Slot {
        Slot {
            id: snapshot.record.id.clone(),
            owner: snapshot.record.owner.clone(),
            template,
            guarded: Arc::new(tokio::sync::Mutex::new(Guarded::default())),
            snapshot: RwLock::new(Arc::new(snapshot)),
            last_access_ms: AtomicU64::new(last_access_ms),
            engine_bytes: AtomicUsize::new(0),
            queue: SessionQueue::default(),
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
