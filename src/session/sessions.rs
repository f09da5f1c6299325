//! Session lifecycle: open (resolve anchors and ROI, store the record,
//! register), read the acknowledged mesh, delete, and expire idle sessions.
//! No factorization happens here: the first handle update builds it.

use std::sync::Arc;
use std::time::{Duration, Instant};

use super::encode::{self, Encoding, SolveFigures};
use super::error::{Location, SelectorPart};
use super::record::{now_rfc3339, LastSolve, SessionRecord, RECORD_VERSION};
use super::service::Service;
use super::slot::{Slot, Snapshot};
use super::spec::{check_vertex_list, Selector, SessionSpec};
use super::template::Template;
use super::tenant::Tenant;
use super::{blocking, wall_ms, Answer, Error};
use crate::deform::Method;

impl Service {
    /// Open a session owned by `tenant` on a template it sees: resolve
    /// anchors and ROI, store the record, register it.
    pub async fn create_session(
        self: &Arc<Self>,
        spec: SessionSpec,
        tenant: &Tenant,
    ) -> Result<(Arc<Slot>, Arc<Snapshot>), Error> {
        self.check_loaded()?;
        let t = self.template_at(&spec.template, tenant, Some(Location::Template))?;
        self.check_method_size(&spec, &t)?;
        let mut record = new_record(&spec, &t)?;
        record.owner = tenant.owner();
        let slot = Arc::new(Slot::new(
            t.clone(),
            Snapshot {
                positions: Arc::new(t.mesh.positions.clone()),
                record,
                rest: t.mesh.clone(),
            },
            wall_ms(),
        ));
        self.register(&slot)?;
        let svc = self.clone();
        let snap = slot.snapshot();
        let rec = snap.clone();
        let stored = blocking(move || svc.store.put_session(&rec.record, None)).await;
        if let Err(e) = stored.and_then(|r| r.map_err(Error::from)) {
            self.sessions
                .write()
                .unwrap_or_else(|p| p.into_inner())
                .remove(&slot.id);
            return Err(e);
        }
        Ok((slot, snap))
    }

    /// LSE's coupled 3n×3n system grows fastest (bunny, 35k vertices: a
    /// 526 MB factor); refuse it up front on meshes it cannot serve.
    fn check_method_size(&self, spec: &SessionSpec, t: &Template) -> Result<(), Error> {
        let limit = self.config.limits.max_lse_vertices;
        if spec.method == Method::Lse && t.mesh.vertex_count() > limit {
            return Err(Error::TooLargeForMethod {
                method: Method::Lse.name(),
                vertices: t.mesh.vertex_count(),
                limit,
            });
        }
        Ok(())
    }

    /// Add a new session under the session limit, unless its template was
    /// deleted meanwhile (template deletion checks users under the same lock).
    fn register(&self, slot: &Arc<Slot>) -> Result<(), Error> {
        let mut map = self.sessions.write().unwrap_or_else(|p| p.into_inner());
        let limit = self.config.sessions.max;
        if map.len() >= limit {
            return Err(Error::TooManySessions { limit });
        }
        if self.templates.get(&slot.template.id).is_none() {
            return Err(Error::TemplateNotFound {
                id: slot.template.id.clone(),
                at: Some(Location::Template),
            });
        }
        map.insert(slot.id.clone(), slot.clone());
        Ok(())
    }

    /// Delete a session (waits for its in-flight change, if any).
    pub async fn delete_session(self: &Arc<Self>, id: &str, tenant: &Tenant) -> Result<(), Error> {
        let slot = self.slot(id, tenant)?;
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
        Ok(())
    }

    /// The session's acknowledged mesh.
    pub async fn session_mesh(
        self: &Arc<Self>,
        id: &str,
        tenant: &Tenant,
        enc: Encoding,
        deadline: Instant,
    ) -> Result<Answer, Error> {
        let (slot, snap) = self.session(id, tenant)?;
        let revision = snap.record.revision;
        let (body, encode_s) = self
            .cpu
            .run(deadline, move || {
                let figures = SolveFigures::acknowledged(&snap.record);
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
            sketch: None,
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
}

/// The record of a new session on `t`: anchors and ROI resolved to sorted
/// vertex sets, no handles yet, revision 0.
pub(crate) fn new_record(spec: &SessionSpec, t: &Template) -> Result<SessionRecord, Error> {
    let rest = &t.mesh.positions;
    let sorted = |s: &Selector, at: fn(SelectorPart) -> Location| -> Result<Vec<u32>, Error> {
        check_vertex_list(s, rest.len(), at)?;
        let mut v = s.resolve(rest, at)?;
        v.sort_unstable();
        v.dedup();
        Ok(v)
    };
    let anchors = match &spec.anchors {
        Some(s) => sorted(s, Location::Anchors)?,
        None => Vec::new(),
    };
    let roi = spec
        .roi
        .as_ref()
        .map(|s| sorted(s, Location::Roi))
        .transpose()?;
    let now = now_rfc3339();
    Ok(SessionRecord {
        version: RECORD_VERSION,
        id: uuid::Uuid::new_v4().simple().to_string(),
        template: t.id.clone(),
        method: spec.method,
        weights: spec.weights,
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
        alignment: None,
        sketch: None,
        solved_revision: None,
        free_parts: spec.free_parts,
        owner: None,
    })
}
