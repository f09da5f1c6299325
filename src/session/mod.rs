//! Sessions and the session store: the service core below the HTTP layer.
//!
//! [`Service`] owns the templates ([`template::Registry`]), the sessions
//! (`id → Arc<Slot>`), the embedded [`store::Store`], the bounded
//! [`cpu::CpuPool`] and the factorization memory accounting. The HTTP layer
//! (`api`) only parses requests into [`spec`] commands and calls it.
//!
//! Rules it keeps:
//! - one change at a time per session, in arrival order (a fair tokio mutex
//!   per session); sessions run in parallel; reads see the last acknowledged
//!   [`state::Snapshot`] without waiting;
//! - CPU work (import, solve, encode) runs on the blocking pool behind the CPU
//!   pool's bound; over it, [`Error::Busy`];
//! - a change is written to the store before it is acknowledged, and a failed
//!   request changes nothing (the engine state, a cache, is dropped when a
//!   failure may have touched it);
//! - the factorization (inside the session's `Deformer`) is rebuilt lazily
//!   from the record after a restart; the acknowledged positions are stored,
//!   so `GET /mesh` answers exactly what was acknowledged. After a restart the
//!   next ARAP solve starts from rest rather than from the stored positions.
//!
//! Strokes and alignment (a later release) join as further commands next to
//! [`spec::HandlesSpec`] and further fields of [`record::SessionRecord`].

pub mod cpu;
pub mod encode;
pub mod record;
pub mod spec;
pub mod state;
pub mod store;
pub mod template;

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, RwLock};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use thiserror::Error;

use crate::config::Config;
use crate::deform::Method;
use crate::mesh::io::{Format, ImportError};
use crate::mesh::templates::BUILTIN_IDS;

pub use cpu::{CpuPool, CpuStats, JobError};
pub use encode::{Encoding, SolveFigures};
pub use record::SessionRecord;
pub use spec::{HandleSpec, HandlesSpec, Selector, SessionSpec, Target, TargetKind};
pub use state::{Slot, Snapshot};
pub use store::{Store, StoreError};
pub use template::Template;

use record::{method_name, now_rfc3339, weights_name, LastSolve, TemplateMeta, RECORD_VERSION};
use state::{compute_handles, elapsed_ms, last_solve, FactorBudget};

/// Why a service operation failed. The HTTP layer maps each to a status.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum Error {
    #[error("no template {id:?}")]
    TemplateNotFound { id: String, field: Option<String> },
    #[error("no session {id:?}")]
    SessionNotFound { id: String },
    #[error("template {id:?} is built in and cannot be deleted")]
    BuiltinTemplate { id: String },
    #[error("{detail}")]
    Conflict {
        kind: &'static str,
        detail: String,
        field: Option<String>,
        index: Option<u64>,
    },
    #[error("If-Match names revision(s) {given:?} (strong tags only); the session is at revision {current}")]
    StaleRevision { current: u64, given: Vec<u64> },
    #[error("{detail}")]
    Invalid {
        kind: &'static str,
        detail: String,
        field: Option<String>,
    },
    #[error("vertex index {index} is out of range (the mesh has {count} vertices)")]
    IndexOutOfRange {
        index: u64,
        count: usize,
        field: String,
    },
    #[error(transparent)]
    Import(#[from] ImportError),
    #[error("{what} is not implemented in this release")]
    NotImplemented { what: String, field: Option<String> },
    #[error("too many sessions: the limit is {limit}; delete one or retry later")]
    TooManySessions { limit: usize },
    #[error("the factorization memory budget is used up by other sessions; retry later")]
    FactorBudget,
    #[error(
        "this constraint set needs a {needed}-byte factorization, more than the whole budget of {limit} bytes"
    )]
    FactorTooLarge { needed: u64, limit: u64 },
    #[error("{method} serves meshes of up to {limit} vertices; this one has {vertices}")]
    TooLargeForMethod {
        method: &'static str,
        vertices: usize,
        limit: usize,
    },
    #[error("every CPU worker is busy and the queue is full; retry later")]
    Busy,
    #[error("the request ran out of time and changed nothing")]
    Timeout,
    #[error("the service is starting")]
    Starting,
    #[error("storage failed: {0}")]
    Storage(String),
    #[error("internal error: {0}")]
    Internal(String),
}

impl Error {
    pub(crate) fn invalid(kind: &'static str, detail: impl Into<String>, field: String) -> Error {
        Error::Invalid {
            kind,
            detail: detail.into(),
            field: Some(field),
        }
    }
}

impl From<JobError> for Error {
    fn from(e: JobError) -> Error {
        match e {
            JobError::Busy => Error::Busy,
            JobError::Timeout => Error::Timeout,
            JobError::Panicked(m) => Error::Internal(format!("a worker panicked: {m}")),
        }
    }
}

impl From<StoreError> for Error {
    fn from(e: StoreError) -> Error {
        Error::Storage(e.to_string())
    }
}

/// A mesh answer, ready for HTTP.
#[derive(Debug, Clone)]
pub struct Answer {
    pub body: Vec<u8>,
    pub content_type: &'static str,
    pub revision: u64,
    /// `Some` for answers of a solve.
    pub refactorized: Option<bool>,
    /// Phases in milliseconds, for Server-Timing (factorize only when it ran).
    pub timings_ms: Vec<(&'static str, f64)>,
}

/// What [`Service::load`] found in the store.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct LoadReport {
    pub builtins: usize,
    pub templates: usize,
    pub sessions: usize,
    pub skipped: usize,
}

/// Counts for metrics and `/debug`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Stats {
    pub sessions: usize,
    pub live_sessions: usize,
    pub templates: usize,
    pub factor_bytes: u64,
}

/// The service core: templates, sessions, store, CPU pool.
pub struct Service {
    config: Arc<Config>,
    templates: template::Registry,
    sessions: RwLock<HashMap<String, Arc<Slot>>>,
    store: Store,
    cpu: CpuPool,
    factor_total: AtomicU64,
    /// Serialises new factorizations against the budget (see `FactorBudget`).
    factor_gate: std::sync::Mutex<()>,
    loaded: AtomicBool,
    draining: AtomicBool,
    next_seq: AtomicU64,
}

fn wall_ms() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_millis() as u64)
        .unwrap_or(0)
}

async fn blocking<T: Send + 'static>(f: impl FnOnce() -> T + Send + 'static) -> Result<T, Error> {
    tokio::task::spawn_blocking(f)
        .await
        .map_err(|e| Error::Internal(format!("a blocking task failed: {e}")))
}

impl Service {
    /// Open the store (an unreadable store is an error). Templates and
    /// sessions are loaded by [`Service::load`]; until then the service is
    /// not ready.
    pub fn open(config: Arc<Config>) -> Result<Arc<Service>, Error> {
        let store = Store::open(&config.data_dir)?;
        let cpu = CpuPool::new(config.cpu.inflight(), config.cpu.max_queue);
        Ok(Arc::new(Service {
            config,
            templates: template::Registry::default(),
            sessions: RwLock::new(HashMap::new()),
            store,
            cpu,
            factor_total: AtomicU64::new(0),
            factor_gate: std::sync::Mutex::new(()),
            loaded: AtomicBool::new(false),
            draining: AtomicBool::new(false),
            next_seq: AtomicU64::new(1),
        }))
    }

    pub fn config(&self) -> &Config {
        &self.config
    }

    /// Ready: loaded and not draining.
    pub fn is_ready(&self) -> bool {
        self.loaded.load(Ordering::SeqCst) && !self.draining.load(Ordering::SeqCst)
    }

    pub fn is_loaded(&self) -> bool {
        self.loaded.load(Ordering::SeqCst)
    }

    /// Mark the service as draining (readiness answers 503 from now on).
    pub fn start_draining(&self) {
        self.draining.store(true, Ordering::SeqCst);
    }

    pub fn cpu_stats(&self) -> CpuStats {
        self.cpu.stats()
    }

    pub fn cpu(&self) -> &CpuPool {
        &self.cpu
    }

    pub fn stats(&self) -> Stats {
        let sessions = self.sessions.read().unwrap_or_else(|p| p.into_inner());
        Stats {
            sessions: sessions.len(),
            live_sessions: sessions
                .values()
                .filter(|s| s.factor_bytes.load(Ordering::Relaxed) > 0)
                .count(),
            templates: self.templates.len(),
            factor_bytes: self.factor_total.load(Ordering::SeqCst),
        }
    }

    /// Load the built-in templates, then the stored templates and sessions.
    /// Entries that cannot be read back are skipped with a warning.
    pub async fn load(self: &Arc<Self>) -> Result<LoadReport, Error> {
        let svc = self.clone();
        let report = blocking(move || svc.load_blocking()).await??;
        self.loaded.store(true, Ordering::SeqCst);
        self.publish_gauges();
        Ok(report)
    }

    fn load_blocking(&self) -> Result<LoadReport, Error> {
        let mut report = LoadReport::default();
        for id in BUILTIN_IDS {
            match Template::builtin(id) {
                Some(t) => {
                    self.templates.insert(Arc::new(t));
                    report.builtins += 1;
                }
                None => tracing::warn!(template = id, "built-in template missing"),
            }
        }
        let (stored, bad) = self.store.templates()?;
        report.skipped += bad.len();
        for s in stored {
            match Template::import(
                s.id.clone(),
                s.meta.name.clone(),
                s.meta.content_type.as_deref(),
                &s.bytes,
                usize::MAX,
                s.meta.seq,
            ) {
                Ok(t) => {
                    self.templates.insert(Arc::new(t));
                    report.templates += 1;
                }
                Err(e) => {
                    tracing::warn!(template = %s.id, error = %e, "stored template unreadable; skipped");
                    report.skipped += 1;
                }
            }
        }
        self.next_seq
            .store(self.templates.max_seq() + 1, Ordering::SeqCst);
        let (sessions, bad) = self.store.sessions()?;
        report.skipped += bad.len();
        let now = wall_ms();
        let mut map = self.sessions.write().unwrap_or_else(|p| p.into_inner());
        for s in sessions {
            let rec = s.record;
            let Some(t) = self.templates.get(&rec.template) else {
                tracing::warn!(session = %rec.id, template = %rec.template, "session of a missing template; skipped");
                report.skipped += 1;
                continue;
            };
            if rec.params().is_none() || rec.version > RECORD_VERSION {
                tracing::warn!(session = %rec.id, "unreadable session record; skipped");
                report.skipped += 1;
                continue;
            }
            let positions = match s.positions {
                Some(p) if p.len() == t.mesh.positions.len() => p,
                _ => t.mesh.positions.clone(),
            };
            // Idle time counts from the last acknowledged change.
            let last = humantime::parse_rfc3339(&rec.updated_at)
                .ok()
                .and_then(|t| t.duration_since(UNIX_EPOCH).ok())
                .map(|d| d.as_millis() as u64)
                .unwrap_or(now)
                .min(now);
            let slot = Slot::new(
                t,
                Snapshot {
                    record: rec,
                    positions: Arc::new(positions),
                },
                last,
            );
            map.insert(slot.id.clone(), Arc::new(slot));
            report.sessions += 1;
        }
        Ok(report)
    }

    fn check_loaded(&self) -> Result<(), Error> {
        if self.is_loaded() {
            Ok(())
        } else {
            Err(Error::Starting)
        }
    }

    fn publish_gauges(&self) {
        let s = self.stats();
        metrics::gauge!("deformd_sessions").set(s.sessions as f64);
        metrics::gauge!("deformd_sessions_live").set(s.live_sessions as f64);
        metrics::gauge!("deformd_templates").set(s.templates as f64);
        metrics::gauge!("deformd_factor_bytes").set(s.factor_bytes as f64);
    }

    /// Set a slot's accounted factor bytes, keeping the total in step.
    fn account(&self, slot: &Slot, bytes: usize) {
        state::account(&self.factor_total, &slot.factor_bytes, bytes);
        self.publish_gauges();
    }

    // ---- templates ----

    pub fn templates(&self) -> Vec<Arc<Template>> {
        self.templates.list()
    }

    pub fn template(&self, id: &str) -> Result<Arc<Template>, Error> {
        self.templates
            .get(id)
            .ok_or_else(|| Error::TemplateNotFound {
                id: id.to_string(),
                field: None,
            })
    }

    /// Import, store and register an upload.
    pub async fn upload_template(
        self: &Arc<Self>,
        name: Option<String>,
        content_type: Option<String>,
        bytes: bytes::Bytes,
        deadline: Instant,
    ) -> Result<Arc<Template>, Error> {
        self.check_loaded()?;
        if let Some(n) = &name {
            if n.is_empty() || n.chars().count() > 200 {
                return Err(Error::Invalid {
                    kind: "invalid-value",
                    detail: "name must have 1 to 200 characters".into(),
                    field: None,
                });
            }
        }
        // Cheap: refuse an unknown media type before queueing for a CPU slot.
        Format::detect(content_type.as_deref(), &bytes)?;
        let id = uuid::Uuid::new_v4().simple().to_string();
        let seq = self.next_seq.fetch_add(1, Ordering::SeqCst);
        let name = name.unwrap_or_else(|| id.clone());
        let max_vertices = self.config.limits.max_vertices;
        let (tid, tname, ct, b) = (
            id.clone(),
            name.clone(),
            content_type.clone(),
            bytes.clone(),
        );
        let t = self
            .cpu
            .run(deadline, move || {
                Template::import(tid, tname, ct.as_deref(), &b, max_vertices, seq)
            })
            .await??;
        let meta = TemplateMeta {
            name,
            content_type,
            created_at: now_rfc3339(),
            seq,
        };
        let svc = self.clone();
        let sid = id.clone();
        blocking(move || svc.store.put_template(&sid, &meta, &bytes)).await??;
        let t = Arc::new(t);
        self.templates.insert(t.clone());
        self.publish_gauges();
        Ok(t)
    }

    /// Delete an upload: 403 for a built-in, 409 while a session uses it.
    pub async fn delete_template(self: &Arc<Self>, id: &str) -> Result<(), Error> {
        self.check_loaded()?;
        let t = self.template(id)?;
        if t.builtin {
            return Err(Error::BuiltinTemplate { id: id.to_string() });
        }
        {
            // Creating a session checks its template under the write lock, so
            // no session can appear on this template while we hold the read lock.
            let sessions = self.sessions.read().unwrap_or_else(|p| p.into_inner());
            let users = sessions.values().filter(|s| s.template.id == id).count();
            if users > 0 {
                return Err(Error::Conflict {
                    kind: "template-in-use",
                    detail: format!("{users} session(s) use template {id:?}; delete them first"),
                    field: None,
                    index: None,
                });
            }
            self.templates.remove(id);
        }
        let svc = self.clone();
        let sid = id.to_string();
        match blocking(move || svc.store.delete_template(&sid)).await {
            Ok(Ok(())) => {
                self.publish_gauges();
                Ok(())
            }
            Ok(Err(e)) => {
                self.templates.insert(t);
                Err(e.into())
            }
            Err(e) => {
                self.templates.insert(t);
                Err(e)
            }
        }
    }

    pub async fn template_mesh(
        self: &Arc<Self>,
        id: &str,
        enc: Encoding,
        deadline: Instant,
    ) -> Result<Answer, Error> {
        self.check_loaded()?;
        let t = self.template(id)?;
        let (body, encode_s) = self
            .cpu
            .run(deadline, move || encode::encode_template(&t, enc))
            .await?
            .map_err(|e| Error::Internal(e.to_string()))?;
        Ok(Answer {
            body,
            content_type: enc.media_type(),
            revision: 0,
            refactorized: None,
            timings_ms: vec![("encode", encode_s * 1e3)],
        })
    }

    // ---- sessions ----

    fn slot(&self, id: &str) -> Result<Arc<Slot>, Error> {
        self.check_loaded()?;
        let s = self
            .sessions
            .read()
            .unwrap_or_else(|p| p.into_inner())
            .get(id)
            .cloned()
            .ok_or_else(|| Error::SessionNotFound { id: id.to_string() })?;
        s.touch(wall_ms());
        Ok(s)
    }

    /// The acknowledged state of a session.
    pub fn session(&self, id: &str) -> Result<(Arc<Slot>, Arc<Snapshot>), Error> {
        let s = self.slot(id)?;
        let snap = s.snapshot();
        Ok((s, snap))
    }

    /// Open a session: resolve anchors and ROI, store the record, register it.
    /// No factorization yet: the first handle update builds it.
    pub async fn create_session(
        self: &Arc<Self>,
        spec: SessionSpec,
    ) -> Result<(Arc<Slot>, Arc<Snapshot>), Error> {
        self.check_loaded()?;
        let t = self
            .templates
            .get(&spec.template)
            .ok_or_else(|| Error::TemplateNotFound {
                id: spec.template.clone(),
                field: Some("/template".into()),
            })?;
        let max_it = self.config.limits.max_iterations;
        if spec.iterations == 0 || spec.iterations > max_it {
            return Err(Error::invalid(
                "invalid-value",
                format!("iterations must be between 1 and {max_it}"),
                "/iterations".into(),
            ));
        }
        if !(spec.tolerance.is_finite() && spec.tolerance >= 0.0) {
            return Err(Error::invalid(
                "invalid-value",
                "tolerance must be a finite number >= 0",
                "/tolerance".into(),
            ));
        }
        // LSE's coupled 3n×3n system grows fastest (bunny, 35k vertices:
        // a 526 MB factor); refuse it up front on meshes it cannot serve.
        let lse_limit = self.config.limits.max_lse_vertices;
        if spec.method == Method::Lse && t.mesh.vertex_count() > lse_limit {
            return Err(Error::TooLargeForMethod {
                method: "lse",
                vertices: t.mesh.vertex_count(),
                limit: lse_limit,
            });
        }
        let rest = &t.mesh.positions;
        let sorted = |s: &Selector, at: &str| -> Result<Vec<u32>, Error> {
            let mut v = s.resolve(rest, at)?;
            v.sort_unstable();
            v.dedup();
            Ok(v)
        };
        let anchors = match &spec.anchors {
            Some(s) => sorted(s, "/anchors")?,
            None => Vec::new(),
        };
        let roi = match &spec.roi {
            Some(s) => Some(sorted(s, "/roi")?),
            None => None,
        };
        let now = now_rfc3339();
        let record = SessionRecord {
            version: RECORD_VERSION,
            id: uuid::Uuid::new_v4().simple().to_string(),
            template: t.id.clone(),
            method: method_name(spec.method).to_string(),
            weights: weights_name(spec.weights).to_string(),
            iterations: spec.iterations,
            tolerance: spec.tolerance,
            anchors,
            roi,
            handles: Vec::new(),
            weight: None,
            revision: 0,
            created_at: now.clone(),
            updated_at: now,
            last: LastSolve::default(),
        };
        let slot = Arc::new(Slot::new(
            t.clone(),
            Snapshot {
                record: record.clone(),
                positions: Arc::new(rest.clone()),
            },
            wall_ms(),
        ));
        {
            let mut map = self.sessions.write().unwrap_or_else(|p| p.into_inner());
            let limit = self.config.sessions.max;
            if map.len() >= limit {
                return Err(Error::TooManySessions { limit });
            }
            if self.templates.get(&t.id).is_none() {
                return Err(Error::TemplateNotFound {
                    id: t.id.clone(),
                    field: Some("/template".into()),
                });
            }
            map.insert(record.id.clone(), slot.clone());
        }
        let svc = self.clone();
        let rec = record.clone();
        let stored = blocking(move || svc.store.put_session(&rec, None)).await;
        if let Err(e) = stored.and_then(|r| r.map_err(Error::from)) {
            self.sessions
                .write()
                .unwrap_or_else(|p| p.into_inner())
                .remove(&record.id);
            return Err(e);
        }
        self.publish_gauges();
        let snap = slot.snapshot();
        Ok((slot, snap))
    }

    /// Delete a session (waits for its in-flight change, if any).
    pub async fn delete_session(self: &Arc<Self>, id: &str) -> Result<(), Error> {
        let slot = self.slot(id)?;
        self.sessions
            .write()
            .unwrap_or_else(|p| p.into_inner())
            .remove(id);
        let mut g = slot.guarded.lock().await;
        g.deleted = true;
        g.live = None;
        self.account(&slot, 0);
        let svc = self.clone();
        let sid = id.to_string();
        let r = blocking(move || svc.store.delete_session(&sid)).await;
        if let Err(e) = r.and_then(|r| r.map_err(Error::from)) {
            // Not deleted after all: put it back.
            g.deleted = false;
            self.sessions
                .write()
                .unwrap_or_else(|p| p.into_inner())
                .insert(id.to_string(), slot.clone());
            return Err(e);
        }
        drop(g);
        self.publish_gauges();
        Ok(())
    }

    /// Replace the handle set and deform. The critical section runs in its own
    /// task, so a request dropped midway (client gone, timeout) cannot leave a
    /// change half-applied: it either commits (stored, then published) or
    /// changes nothing.
    pub async fn set_handles(
        self: &Arc<Self>,
        id: &str,
        spec: HandlesSpec,
        if_match: Option<Vec<u64>>,
        enc: Encoding,
        deadline: Instant,
    ) -> Result<Answer, Error> {
        let slot = self.slot(id)?;
        let svc = self.clone();
        tokio::spawn(async move {
            svc.set_handles_locked(slot, spec, if_match, enc, deadline)
                .await
        })
        .await
        .map_err(|e| Error::Internal(format!("update task failed: {e}")))?
    }

    async fn set_handles_locked(
        self: Arc<Self>,
        slot: Arc<Slot>,
        spec: HandlesSpec,
        if_match: Option<Vec<u64>>,
        enc: Encoding,
        deadline: Instant,
    ) -> Result<Answer, Error> {
        let t0 = Instant::now();
        let mut guard = tokio::time::timeout_at(deadline.into(), slot.guarded.clone().lock_owned())
            .await
            .map_err(|_| Error::Timeout)?;
        if guard.deleted {
            return Err(Error::SessionNotFound {
                id: slot.id.clone(),
            });
        }
        let snap = slot.snapshot();
        if let Some(given) = if_match {
            if !given.contains(&snap.record.revision) {
                return Err(Error::StaleRevision {
                    current: snap.record.revision,
                    given,
                });
            }
        }
        let permit = self.cpu.acquire(deadline).await?;
        let wait_ms = elapsed_ms(t0);
        let live = guard.live.take();
        let record = snap.record.clone();
        let current = snap.positions.clone();
        let weight = spec.weight;
        let (svc, job_slot) = (self.clone(), slot.clone());
        let job = tokio::task::spawn_blocking(move || {
            let _permit = permit;
            let budget = FactorBudget {
                total: svc.config.sessions.max_factor_bytes,
                used: &svc.factor_total,
                mine: &job_slot.factor_bytes,
                gate: &svc.factor_gate,
            };
            compute_handles(
                &job_slot.template,
                &record,
                &current,
                live,
                &spec,
                &budget,
                enc,
            )
        })
        .await;
        let (live, result) = match job {
            Ok(x) => x,
            Err(e) => {
                self.account(&slot, 0);
                return Err(Error::Internal(format!("the solver task failed: {e}")));
            }
        };
        let bytes = live.as_ref().map_or(0, |l| l.deformer.factor_bytes());
        let computed = match result {
            Ok(c) => c,
            Err(e) => {
                guard.live = live;
                self.account(&slot, bytes);
                return Err(e);
            }
        };
        if Instant::now() > deadline {
            // Too late to acknowledge; the engine moved on, so drop its state.
            self.account(&slot, 0);
            return Err(Error::Timeout);
        }
        let mut record = snap.record.clone();
        record.revision += 1;
        record.handles = computed.handles;
        record.weight = weight;
        record.updated_at = now_rfc3339();
        record.last = last_solve(&computed.figures);
        let positions = Arc::new(computed.positions);
        let tp = Instant::now();
        let svc = self.clone();
        let (rec, pos) = (record.clone(), positions.clone());
        let stored = blocking(move || svc.store.put_session(&rec, Some(&pos))).await;
        if let Err(e) = stored.and_then(|r| r.map_err(Error::from)) {
            self.account(&slot, 0);
            return Err(e);
        }
        let persist_ms = elapsed_ms(tp);
        let revision = record.revision;
        slot.publish(Snapshot { record, positions });
        guard.live = live;
        self.account(&slot, bytes);
        let refactorized = computed.figures.refactorized;
        if refactorized {
            metrics::counter!("deformd_factorizations_total").increment(1);
        }
        let method = slot.snapshot().record.method.clone();
        metrics::histogram!("deformd_solve_seconds", "method" => method).record(computed.solve_s);
        let mut timings = vec![("wait", wait_ms)];
        if refactorized {
            timings.push(("factorize", computed.factorize_s * 1e3));
        }
        timings.push(("solve", computed.solve_s * 1e3));
        timings.push(("encode", computed.encode_s * 1e3));
        timings.push(("persist", persist_ms));
        Ok(Answer {
            body: computed.body,
            content_type: enc.media_type(),
            revision,
            refactorized: Some(refactorized),
            timings_ms: timings,
        })
    }

    /// The session's acknowledged mesh.
    pub async fn session_mesh(
        self: &Arc<Self>,
        id: &str,
        enc: Encoding,
        deadline: Instant,
    ) -> Result<Answer, Error> {
        let (slot, snap) = self.session(id)?;
        let revision = snap.record.revision;
        let (body, encode_s) = self
            .cpu
            .run(deadline, move || {
                let figures = SolveFigures {
                    revision: snap.record.revision,
                    refactorized: false,
                    energy: snap.record.last.energy,
                    max_constraint_error: snap.record.last.max_constraint_error,
                    iterations: snap.record.last.iterations,
                };
                encode::encode_session(
                    &slot.template,
                    &slot.id,
                    &snap.positions,
                    &figures,
                    &[],
                    enc,
                )
            })
            .await?
            .map_err(|e| Error::Internal(e.to_string()))?;
        Ok(Answer {
            body,
            content_type: enc.media_type(),
            revision,
            refactorized: None,
            timings_ms: vec![("encode", encode_s * 1e3)],
        })
    }

    /// Delete sessions idle for longer than the TTL (skipping any busy one).
    pub async fn expire_idle(self: &Arc<Self>) -> usize {
        let ttl = self.config.sessions.ttl.as_millis() as u64;
        let now = wall_ms();
        let idle: Vec<Arc<Slot>> = self
            .sessions
            .read()
            .unwrap_or_else(|p| p.into_inner())
            .values()
            .filter(|s| now.saturating_sub(s.last_access_ms()) > ttl)
            .cloned()
            .collect();
        let mut n = 0;
        for slot in idle {
            let Ok(mut g) = slot.guarded.clone().try_lock_owned() else {
                continue;
            };
            if wall_ms().saturating_sub(slot.last_access_ms()) <= ttl {
                continue;
            }
            {
                let mut map = self.sessions.write().unwrap_or_else(|p| p.into_inner());
                match map.get(&slot.id) {
                    Some(s) if Arc::ptr_eq(s, &slot) => {
                        map.remove(&slot.id);
                    }
                    _ => continue,
                }
            }
            g.deleted = true;
            g.live = None;
            self.account(&slot, 0);
            let svc = self.clone();
            let id = slot.id.clone();
            if let Ok(Err(e)) = blocking(move || svc.store.delete_session(&id)).await {
                tracing::warn!(session = %slot.id, error = %e, "could not delete an expired session");
            }
            tracing::info!(session = %slot.id, "session expired");
            n += 1;
        }
        if n > 0 {
            self.publish_gauges();
        }
        n
    }

    /// Run [`Service::expire_idle`] periodically until the service is dropped.
    pub fn spawn_sweeper(self: &Arc<Self>) -> tokio::task::JoinHandle<()> {
        let weak = Arc::downgrade(self);
        let every = (self.config.sessions.ttl / 4)
            .clamp(Duration::from_millis(50), Duration::from_secs(30));
        tokio::spawn(async move {
            loop {
                tokio::time::sleep(every).await;
                let Some(svc) = weak.upgrade() else { break };
                svc.expire_idle().await;
            }
        })
    }

    /// Close the store. Every acknowledged change is already durable; this
    /// releases the file so another process (or a restarted test) can open it.
    pub fn close(&self) -> Result<(), Error> {
        self.store.close().map_err(Error::from)
    }
}
