//! Template operations: upload (import, store, register), read at rest, and
//! delete (refused for built-ins and while a session uses the template).

use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::Instant;

use super::encode::{self, Encoding};
use super::record::{now_rfc3339, TemplateMeta};
use super::service::Service;
use super::template::Template;
use super::tenant::Tenant;
use super::{blocking, Answer, Error};
use crate::mesh::io::Format;

/// Longest template name accepted, in characters.
const MAX_NAME_CHARS: usize = 200;

impl Service {
    /// Import, store and register an upload, owned by `tenant`.
    pub async fn upload_template(
        self: &Arc<Self>,
        tenant: &Tenant,
        name: Option<String>,
        content_type: Option<String>,
        bytes: bytes::Bytes,
        deadline: Instant,
    ) -> Result<Arc<Template>, Error> {
        self.check_loaded()?;
        if let Some(n) = &name {
            if n.is_empty() || n.chars().count() > MAX_NAME_CHARS {
                return Err(Error::Invalid {
                    kind: "invalid-value",
                    detail: format!("name must have 1 to {MAX_NAME_CHARS} characters"),
                    at: None,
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
        let mut t = self
            .cpu
            .run(deadline, move || {
                Template::import(tid, tname, ct.as_deref(), &b, max_vertices, seq)
            })
            .await??;
        t.owner = tenant.owner();
        let meta = TemplateMeta {
            name,
            content_type,
            created_at: now_rfc3339(),
            seq,
            owner: t.owner.clone(),
        };
        let svc = self.clone();
        blocking(move || svc.store.put_template(&id, &meta, &bytes)).await??;
        let t = Arc::new(t);
        self.templates.insert(t.clone());
        Ok(t)
    }

    /// Delete an upload: 403 for a built-in, 409 while a session uses it,
    /// 404 when `tenant` does not see it.
    pub async fn delete_template(self: &Arc<Self>, id: &str, tenant: &Tenant) -> Result<(), Error> {
        self.check_loaded()?;
        let t = self.template(id, tenant)?;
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
                    at: None,
                    index: None,
                });
            }
            self.templates.remove(id);
        }
        let svc = self.clone();
        let sid = id.to_string();
        let deleted = blocking(move || svc.store.delete_template(&sid)).await;
        if let Err(e) = deleted.and_then(|r| r.map_err(Error::from)) {
            self.templates.insert(t);
            return Err(e);
        }
        Ok(())
    }

    /// A template at rest, encoded as asked.
    pub async fn template_mesh(
        self: &Arc<Self>,
        id: &str,
        tenant: &Tenant,
        enc: Encoding,
        deadline: Instant,
    ) -> Result<Answer, Error> {
        self.check_loaded()?;
        let t = self.template(id, tenant)?;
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
            sketch: None,
        })
    }
}
