//! Restoring the service at start: the built-in templates, then the stored
//! templates and sessions. Entries that cannot be read back are skipped with a
//! warning (and counted), so one bad record cannot keep the service down.

use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::UNIX_EPOCH;

use super::record::RECORD_VERSION;
use super::service::Service;
use super::slot::{rest_pose, Slot, Snapshot};
use super::template::Template;
use super::{blocking, wall_ms, Error};
use crate::mesh::templates::BUILTIN_IDS;

/// What [`Service::load`] found in the store.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct LoadReport {
    pub builtins: usize,
    pub templates: usize,
    pub sessions: usize,
    pub skipped: usize,
}

impl Service {
    /// Load the built-in templates, then the stored templates and sessions;
    /// the service is ready afterwards.
    pub async fn load(self: &Arc<Self>) -> Result<LoadReport, Error> {
        let svc = self.clone();
        let report = blocking(move || svc.load_blocking()).await??;
        self.loaded.store(true, Ordering::SeqCst);
        Ok(report)
    }

    fn load_blocking(&self) -> Result<LoadReport, Error> {
        let mut report = LoadReport::default();
        self.load_builtins(&mut report);
        self.load_templates(&mut report)?;
        self.load_sessions(&mut report)?;
        Ok(report)
    }

    fn load_builtins(&self, report: &mut LoadReport) {
        for id in BUILTIN_IDS {
            match Template::builtin(id) {
                Some(t) => {
                    self.templates.insert(Arc::new(t));
                    report.builtins += 1;
                }
                None => tracing::warn!(template = id, "built-in template missing"),
            }
        }
    }

    fn load_templates(&self, report: &mut LoadReport) -> Result<(), Error> {
        let (stored, bad) = self.store.templates()?;
        for id in &bad {
            tracing::warn!(template = %id, "stored template record undecodable; skipped (kept in the store)");
        }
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
                Ok(mut t) => {
                    t.owner = s.meta.owner.clone();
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
        Ok(())
    }

    fn load_sessions(&self, report: &mut LoadReport) -> Result<(), Error> {
        let (sessions, bad) = self.store.sessions()?;
        for id in &bad {
            tracing::warn!(session = %id, "stored session record undecodable; skipped (kept in the store)");
        }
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
            if rec.version > RECORD_VERSION {
                tracing::warn!(session = %rec.id, version = rec.version, "session record from a newer release; skipped");
                report.skipped += 1;
                continue;
            }
            let rest = rest_pose(&t, rec.alignment.as_ref());
            let positions = match s.positions {
                Some(p) if p.len() == rest.positions.len() => p,
                _ => rest.positions.clone(),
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
                    rest,
                },
                last,
            );
            map.insert(slot.id.clone(), Arc::new(slot));
            report.sessions += 1;
        }
        Ok(())
    }
}
