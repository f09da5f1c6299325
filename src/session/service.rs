//! The service core: its parts, readiness, counts and metrics, and the
//! lookups of a template and a session by id, where ownership is checked.
//! The operations live beside it: [`super::handles`], [`super::sessions`],
//! [`super::uploads`], [`super::load`].

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, RwLock};

use super::budget;
use super::cpu::{CpuPool, CpuStats};
use super::slot::{Slot, Snapshot};
use super::store::Store;
use super::template::{Registry, Template};
use super::tenant::Tenant;
use super::{wall_ms, Error, Location};
use crate::config::Config;

/// Counts for metrics.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Stats {
    pub sessions: usize,
    /// Sessions holding engine state (built on their first update, dropped
    /// by eviction).
    pub live_sessions: usize,
    pub templates: usize,
    /// Bytes of all sessions' engine state (factorizations, operators,
    /// buffers), as the memory budget counts them.
    pub engine_bytes: u64,
    /// Sessions whose engine state was evicted to make room, since start.
    pub evictions: u64,
}

/// The service core: templates, sessions, store, CPU pool.
pub struct Service {
    pub(super) config: Arc<Config>,
    pub(super) templates: Registry,
    pub(super) sessions: RwLock<HashMap<String, Arc<Slot>>>,
    pub(super) store: Store,
    pub(super) cpu: CpuPool,
    /// Sum of every session's accounted engine bytes.
    pub(super) engine_total: AtomicU64,
    /// Serialises new factorizations against the budget (see [`budget::FactorBudget`]).
    pub(super) factor_gate: std::sync::Mutex<()>,
    /// Evictions since start ([`Service::evict_idle`]).
    evictions: AtomicU64,
    /// Changes waiting for a session's mutex ([`super::queue`]).
    pub(super) changes_waiting: AtomicUsize,
    pub(super) loaded: AtomicBool,
    draining: AtomicBool,
    /// Upload order of the next template.
    pub(super) next_seq: AtomicU64,
}

impl Service {
    /// Open the store (an unreadable store is an error). Templates and
    /// sessions are loaded by [`Service::load`]; until then the service is
    /// not ready.
    pub fn open(config: Arc<Config>) -> Result<Arc<Service>, Error> {
        let store = Store::open(&config.data_dir)?;
        let cpu = CpuPool::new(
            config.cpu.inflight(),
            config.cpu.max_queue,
            config.cpu.max_wait,
        );
        Ok(Arc::new(Service {
            config,
            templates: Registry::default(),
            sessions: RwLock::new(HashMap::new()),
            store,
            cpu,
            engine_total: AtomicU64::new(0),
            factor_gate: std::sync::Mutex::new(()),
            evictions: AtomicU64::new(0),
            changes_waiting: AtomicUsize::new(0),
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
        self.is_loaded() && !self.draining.load(Ordering::SeqCst)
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

    /// Current counts. Scans the sessions, so it is meant for scrapes, not
    /// for request paths.
    pub fn stats(&self) -> Stats {
        let sessions = self.sessions.read().unwrap_or_else(|p| p.into_inner());
        Stats {
            sessions: sessions.len(),
            live_sessions: sessions
                .values()
                .filter(|s| s.engine_bytes.load(Ordering::Relaxed) > 0)
                .count(),
            templates: self.templates.len(),
            engine_bytes: self.engine_total.load(Ordering::SeqCst),
            evictions: self.evictions.load(Ordering::SeqCst),
        }
    }

    /// Set the service's gauges (sessions, templates, factor memory, CPU
    /// pool) from the current counts: the one place they are set, called
    /// when metrics are scraped.
    pub fn publish_gauges(&self) {
        let s = self.stats();
        metrics::gauge!("deformd_sessions").set(s.sessions as f64);
        metrics::gauge!("deformd_sessions_live").set(s.live_sessions as f64);
        metrics::gauge!("deformd_templates").set(s.templates as f64);
        metrics::gauge!("deformd_engine_bytes").set(s.engine_bytes as f64);
        metrics::gauge!("deformd_memory_budget_bytes")
            .set(self.config.sessions.memory_budget as f64);
        let c = self.cpu.stats();
        metrics::gauge!("deformd_cpu_in_use").set(c.in_use as f64);
        metrics::gauge!("deformd_cpu_waiting").set(c.waiting as f64);
    }

    /// Set a slot's accounted engine bytes, keeping the total in step.
    pub(super) fn account(&self, slot: &Slot, bytes: usize) {
        budget::account(&self.engine_total, &slot.engine_bytes, bytes);
    }

    /// Drop the engine state of the least recently used idle session other
    /// than `except` (idle: nothing holds or waits for its mutex); its
    /// record and acknowledged positions stay, and its next change rebuilds
    /// the state from them. Returns whether a session was evicted.
    pub(super) fn evict_idle(&self, except: &str) -> bool {
        let mut holding: Vec<Arc<Slot>> = self
            .sessions
            .read()
            .unwrap_or_else(|p| p.into_inner())
            .values()
            .filter(|s| s.id != except && s.engine_bytes.load(Ordering::SeqCst) > 0)
            .cloned()
            .collect();
        holding.sort_by_key(|s| s.last_access_ms());
        for slot in holding {
            let Ok(mut guarded) = slot.guarded.try_lock() else {
                continue;
            };
            if guarded.live.take().is_some() {
                self.account(&slot, 0);
                self.evictions.fetch_add(1, Ordering::SeqCst);
                metrics::counter!("deformd_evictions_total").increment(1);
                tracing::debug!(session = %slot.id, "evicted its engine state");
                return true;
            }
        }
        false
    }

    pub(super) fn check_loaded(&self) -> Result<(), Error> {
        if self.is_loaded() {
            Ok(())
        } else {
            Err(Error::Starting)
        }
    }

    /// Every template `tenant` sees, built-ins first.
    pub fn templates(&self, tenant: &Tenant) -> Vec<Arc<Template>> {
        let mut l = self.templates.list();
        l.retain(|t| t.visible_to(tenant));
        l
    }

    /// Template `id`, unless `tenant` does not see it: then it is not
    /// found, exactly like an unknown id.
    pub fn template(&self, id: &str, tenant: &Tenant) -> Result<Arc<Template>, Error> {
        self.template_at(id, tenant, None)
    }

    /// [`Service::template`], its refusal located at `at` in the request.
    pub(super) fn template_at(
        &self,
        id: &str,
        tenant: &Tenant,
        at: Option<Location>,
    ) -> Result<Arc<Template>, Error> {
        self.templates
            .get(id)
            .filter(|t| t.visible_to(tenant))
            .ok_or_else(|| Error::TemplateNotFound {
                id: id.to_string(),
                at,
            })
    }

    /// The slot of session `id`, marked as used now; another tenant's
    /// session is not found, exactly like an unknown id (and not touched).
    pub(super) fn slot(&self, id: &str, tenant: &Tenant) -> Result<Arc<Slot>, Error> {
        self.check_loaded()?;
        let s = self
            .sessions
            .read()
            .unwrap_or_else(|p| p.into_inner())
            .get(id)
            .filter(|s| tenant.sees(s.owner.as_deref()))
            .cloned()
            .ok_or_else(|| Error::SessionNotFound { id: id.to_string() })?;
        s.touch(wall_ms());
        Ok(s)
    }

    /// The acknowledged state of a session `tenant` sees.
    pub fn session(&self, id: &str, tenant: &Tenant) -> Result<(Arc<Slot>, Arc<Snapshot>), Error> {
        let s = self.slot(id, tenant)?;
        let snap = s.snapshot();
        Ok((s, snap))
    }

    /// Close the store. Every acknowledged change is already durable; this
    /// releases the file so another process (or a restarted test) can open it.
    pub fn close(&self) -> Result<(), Error> {
        self.store.close().map_err(Error::from)
    }
}
