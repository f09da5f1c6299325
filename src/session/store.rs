//! The embedded store: one redb file (`<data_dir>/deformd.redb`) holding the
//! uploaded templates (raw bytes + how to read them) and the session records
//! with their acknowledged positions. Every write is one durable transaction;
//! callers run these blocking calls off the async executor.

use std::path::{Path, PathBuf};
use std::sync::RwLock;

use redb::{Database, ReadableDatabase, ReadableTable, TableDefinition};
use thiserror::Error;

use super::record::{positions_from_bytes, positions_to_bytes, SessionRecord, TemplateMeta};

const TEMPLATES: TableDefinition<&str, &[u8]> = TableDefinition::new("templates");
const TEMPLATE_DATA: TableDefinition<&str, &[u8]> = TableDefinition::new("template_data");
const SESSIONS: TableDefinition<&str, &[u8]> = TableDefinition::new("sessions");
const POSITIONS: TableDefinition<&str, &[u8]> = TableDefinition::new("positions");

/// A store operation failed (I/O, corruption, closed).
#[derive(Debug, Error, Clone, PartialEq)]
#[error("store {path}: {reason}")]
pub struct StoreError {
    pub path: String,
    pub reason: String,
}

/// A stored uploaded template.
#[derive(Debug, Clone)]
pub struct StoredTemplate {
    pub id: String,
    pub meta: TemplateMeta,
    pub bytes: Vec<u8>,
}

/// A stored session: the record and the positions it acknowledged (`None`
/// when missing or unreadable: the session is then re-solved on first use).
#[derive(Debug, Clone)]
pub struct StoredSession {
    pub record: SessionRecord,
    pub positions: Option<Vec<[f64; 3]>>,
}

/// The redb database; `None` after [`Store::close`].
#[derive(Debug)]
pub struct Store {
    path: PathBuf,
    db: RwLock<Option<Database>>,
}

impl Store {
    /// Open (or create) `<dir>/deformd.redb`, creating `dir` when missing.
    pub fn open(dir: &Path) -> Result<Store, StoreError> {
        let path = dir.join("deformd.redb");
        let err = |reason: String| StoreError {
            path: path.display().to_string(),
            reason,
        };
        std::fs::create_dir_all(dir).map_err(|e| err(e.to_string()))?;
        let db = Database::create(&path).map_err(|e| err(redb::Error::from(e).to_string()))?;
        let store = Store {
            path: path.clone(),
            db: RwLock::new(Some(db)),
        };
        // Create every table once so readers never meet a missing table.
        store.write(|tx| {
            for t in [TEMPLATES, TEMPLATE_DATA, SESSIONS, POSITIONS] {
                tx.open_table(t)?;
            }
            Ok(())
        })?;
        Ok(store)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    fn fail(&self, e: impl Into<redb::Error>) -> StoreError {
        StoreError {
            path: self.path.display().to_string(),
            reason: e.into().to_string(),
        }
    }

    fn msg(&self, reason: impl ToString) -> StoreError {
        StoreError {
            path: self.path.display().to_string(),
            reason: reason.to_string(),
        }
    }

    fn write(
        &self,
        f: impl FnOnce(&redb::WriteTransaction) -> Result<(), redb::Error>,
    ) -> Result<(), StoreError> {
        let guard = self.db.read().unwrap_or_else(|p| p.into_inner());
        let db = guard.as_ref().ok_or_else(|| self.msg("database closed"))?;
        let tx = db.begin_write().map_err(|e| self.fail(e))?;
        f(&tx).map_err(|e| self.fail(e))?;
        tx.commit().map_err(|e| self.fail(e))
    }

    fn read<T>(
        &self,
        f: impl FnOnce(&redb::ReadTransaction) -> Result<T, redb::Error>,
    ) -> Result<T, StoreError> {
        let guard = self.db.read().unwrap_or_else(|p| p.into_inner());
        let db = guard.as_ref().ok_or_else(|| self.msg("database closed"))?;
        let tx = db.begin_read().map_err(|e| self.fail(e))?;
        f(&tx).map_err(|e| self.fail(e))
    }

    pub fn put_template(
        &self,
        id: &str,
        meta: &TemplateMeta,
        bytes: &[u8],
    ) -> Result<(), StoreError> {
        let meta = serde_json::to_vec(meta).map_err(|e| self.msg(e))?;
        self.write(|tx| {
            tx.open_table(TEMPLATES)?.insert(id, meta.as_slice())?;
            tx.open_table(TEMPLATE_DATA)?.insert(id, bytes)?;
            Ok(())
        })
    }

    pub fn delete_template(&self, id: &str) -> Result<(), StoreError> {
        self.write(|tx| {
            tx.open_table(TEMPLATES)?.remove(id)?;
            tx.open_table(TEMPLATE_DATA)?.remove(id)?;
            Ok(())
        })
    }

    /// Every stored template; entries that cannot be decoded are skipped
    /// (their ids are returned second, for a warning).
    pub fn templates(&self) -> Result<(Vec<StoredTemplate>, Vec<String>), StoreError> {
        self.read(|tx| {
            let meta = tx.open_table(TEMPLATES)?;
            let data = tx.open_table(TEMPLATE_DATA)?;
            let (mut ok, mut bad) = (Vec::new(), Vec::new());
            for row in meta.iter()? {
                let (k, v) = row?;
                let id = k.value().to_string();
                let m: Option<TemplateMeta> = serde_json::from_slice(v.value()).ok();
                let bytes = data.get(id.as_str())?.map(|b| b.value().to_vec());
                match (m, bytes) {
                    (Some(meta), Some(bytes)) => ok.push(StoredTemplate { id, meta, bytes }),
                    _ => bad.push(id),
                }
            }
            Ok((ok, bad))
        })
    }

    /// Write a session record and (when given) its positions in one transaction.
    pub fn put_session(
        &self,
        record: &SessionRecord,
        positions: Option<&[[f64; 3]]>,
    ) -> Result<(), StoreError> {
        let rec = serde_json::to_vec(record).map_err(|e| self.msg(e))?;
        let pos = positions.map(positions_to_bytes);
        self.write(|tx| {
            tx.open_table(SESSIONS)?
                .insert(record.id.as_str(), rec.as_slice())?;
            let mut t = tx.open_table(POSITIONS)?;
            match &pos {
                Some(p) => {
                    t.insert(record.id.as_str(), p.as_slice())?;
                }
                None => {
                    t.remove(record.id.as_str())?;
                }
            }
            Ok(())
        })
    }

    pub fn delete_session(&self, id: &str) -> Result<(), StoreError> {
        self.write(|tx| {
            tx.open_table(SESSIONS)?.remove(id)?;
            tx.open_table(POSITIONS)?.remove(id)?;
            Ok(())
        })
    }

    /// Every stored session; undecodable records are skipped (ids returned second).
    pub fn sessions(&self) -> Result<(Vec<StoredSession>, Vec<String>), StoreError> {
        self.read(|tx| {
            let recs = tx.open_table(SESSIONS)?;
            let pos = tx.open_table(POSITIONS)?;
            let (mut ok, mut bad) = (Vec::new(), Vec::new());
            for row in recs.iter()? {
                let (k, v) = row?;
                let id = k.value().to_string();
                match serde_json::from_slice::<SessionRecord>(v.value()) {
                    Ok(record) => {
                        let positions = pos
                            .get(id.as_str())?
                            .and_then(|p| positions_from_bytes(p.value()));
                        ok.push(StoredSession { record, positions });
                    }
                    Err(_) => bad.push(id),
                }
            }
            Ok((ok, bad))
        })
    }

    /// Close the database (every acknowledged write is already durable).
    /// Later calls fail with "database closed".
    pub fn close(&self) -> Result<(), StoreError> {
        let db = self.db.write().unwrap_or_else(|p| p.into_inner()).take();
        match db {
            Some(db) => db.close().map_err(|e| self.fail(e)),
            None => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::session::record::{LastSolve, RECORD_VERSION};

    fn tempdir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!(
            "deformd-store-{tag}-{}",
            uuid::Uuid::new_v4().simple()
        ));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn record(id: &str) -> SessionRecord {
        SessionRecord {
            version: RECORD_VERSION,
            id: id.into(),
            template: "bar".into(),
            method: crate::deform::Method::Arap,
            weights: crate::deform::Weights::Cotangent,
            iterations: 10,
            tolerance: 1e-4,
            anchors: vec![1, 2],
            roi: None,
            handles: vec![],
            weight: None,
            revision: 3,
            created_at: "2026-01-01T00:00:00.000Z".into(),
            updated_at: "2026-01-01T00:00:00.000Z".into(),
            last: LastSolve::default(),
            alignment: None,
            sketch: None,
            solved_revision: None,
            free_parts: Default::default(),
            owner: Some("ab".repeat(32)),
        }
    }

    #[test]
    fn records_survive_a_reopen() {
        let dir = tempdir("reopen");
        let s = Store::open(&dir).unwrap();
        s.put_session(&record("a"), Some(&[[1.0, 2.0, 3.0]]))
            .unwrap();
        s.put_session(&record("b"), None).unwrap();
        let meta = TemplateMeta {
            name: "tet".into(),
            content_type: Some("model/obj".into()),
            created_at: "x".into(),
            seq: 1,
            owner: Some("cd".repeat(32)),
        };
        s.put_template("t1", &meta, b"v 0 0 0").unwrap();
        s.delete_session("b").unwrap();
        s.close().unwrap();
        assert!(s.sessions().is_err());

        let s = Store::open(&dir).unwrap();
        let (sessions, bad) = s.sessions().unwrap();
        assert!(bad.is_empty());
        assert_eq!(sessions.len(), 1);
        assert_eq!(sessions[0].record, record("a"));
        assert_eq!(sessions[0].positions, Some(vec![[1.0, 2.0, 3.0]]));
        let (templates, _) = s.templates().unwrap();
        assert_eq!(templates.len(), 1);
        assert_eq!(templates[0].meta, meta);
        assert_eq!(templates[0].bytes, b"v 0 0 0");
        s.close().unwrap();
        let _ = std::fs::remove_dir_all(dir);
    }

    #[test]
    fn an_unreadable_store_is_an_error() {
        let dir = tempdir("bad");
        std::fs::write(
            dir.join("deformd.redb"),
            b"this is not a redb file at all........",
        )
        .unwrap();
        assert!(Store::open(&dir).is_err());
        let _ = std::fs::remove_dir_all(dir);
    }
}
