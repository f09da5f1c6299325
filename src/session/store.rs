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

/// A store operation failed: the file, what went wrong, and which kind of
/// fault it is (what an operator should do about it differs).
#[derive(Debug, Error, Clone, PartialEq)]
#[error("store {path}: {reason}")]
pub struct StoreError {
    pub path: String,
    pub reason: String,
    pub fault: StoreFault,
}

/// The kinds of store failure (docs/operations.md "Recovering the store").
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StoreFault {
    /// The file is damaged or is no store of this service: truncated,
    /// overwritten, empty, another program's file, or a redb repair failed.
    /// Only moving it aside brings the service up (with an empty store).
    Damaged,
    /// Another process holds the file open.
    InUse,
    /// Anything else: I/O, permissions, a closed database.
    Io,
}

impl StoreFault {
    fn of(e: &redb::Error) -> StoreFault {
        use redb::Error as E;
        match e {
            E::Corrupted(_)
            | E::RepairAborted
            | E::UpgradeRequired(_)
            | E::TableTypeMismatch(_)
            | E::TableIsMultimap(_)
            | E::TypeDefinitionChanged(_) => StoreFault::Damaged,
            // redb reports "not a redb database" (bad magic) as InvalidData.
            E::Io(io) if io.kind() == std::io::ErrorKind::InvalidData => StoreFault::Damaged,
            E::DatabaseAlreadyOpen | E::LockProtocolMismatch => StoreFault::InUse,
            _ => StoreFault::Io,
        }
    }
}

impl StoreError {
    /// What an operator should do, one sentence naming the file.
    pub fn remedy(&self) -> String {
        let p = &self.path;
        match self.fault {
            StoreFault::Damaged => format!(
                "the store file is damaged or not a deformd store: move it aside \
                 (mv {p} {p}.damaged) and start again with an empty store; the uploaded \
                 templates and sessions it held are lost (docs/operations.md)"
            ),
            StoreFault::InUse => {
                format!("another process has {p} open: stop it, or give this one its own data_dir")
            }
            StoreFault::Io => format!("check that {p} and its directory are readable and writable"),
        }
    }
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
    repaired: bool,
}

impl Store {
    /// Open (or create) `<dir>/deformd.redb`, creating `dir` when missing.
    ///
    /// Every page of the file is checked on open (redb's integrity check):
    /// a truncated or overwritten file, an empty one (0 bytes: a new store is
    /// only ever created where no file is), or a file that is no redb
    /// database is [`StoreFault::Damaged`]. A file redb can repair (left by a
    /// crash) is repaired, and the repair logged.
    pub fn open(dir: &Path) -> Result<Store, StoreError> {
        let path = dir.join("deformd.redb");
        let err = |fault: StoreFault, reason: String| StoreError {
            path: path.display().to_string(),
            reason,
            fault,
        };
        std::fs::create_dir_all(dir).map_err(|e| err(StoreFault::Io, e.to_string()))?;
        let existed = match std::fs::metadata(&path) {
            Ok(m) if m.is_file() && m.len() == 0 => {
                return Err(err(
                    StoreFault::Damaged,
                    "the file is empty (0 bytes): it was truncated".into(),
                ))
            }
            Ok(_) => true,
            Err(_) => false,
        };
        let fail = |e: redb::DatabaseError| {
            let e = redb::Error::from(e);
            err(StoreFault::of(&e), e.to_string())
        };
        // A verified read-only open first: it passes only for a file closed
        // cleanly whose every page checks out. Anything else (a crash, or
        // damage) goes to the writable open, which verifies and repairs: its
        // success is a repair, its failure the damage.
        // A new file needs no check.
        let probe = existed.then(|| {
            Database::builder()
                .set_check_integrity_on_open(true)
                .open_read_only(&path)
        });
        // Why the probe failed: the writable open repairs it, or fails.
        let unclean = match probe {
            None => None,
            Some(Ok(db)) => {
                db.close().map_err(fail)?;
                None
            }
            Some(Err(e)) => {
                let e = redb::Error::from(e);
                if StoreFault::of(&e) == StoreFault::InUse {
                    return Err(err(StoreFault::InUse, e.to_string()));
                }
                tracing::debug!(store = %path.display(), reason = %e, "store check failed; repairing");
                Some(e.to_string())
            }
        };
        let db = Database::builder()
            .set_check_integrity_on_open(unclean.is_some())
            .create(&path)
            .map_err(fail)?;
        let repaired = unclean.is_some();
        if let Some(reason) = unclean {
            tracing::warn!(store = %path.display(), %reason,
                "store repaired (not closed cleanly); it holds what its last committed write left");
        }
        let store = Store {
            path: path.clone(),
            db: RwLock::new(Some(db)),
            repaired,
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

    /// Whether the open had to repair the file (it was not closed cleanly).
    pub fn repaired(&self) -> bool {
        self.repaired
    }

    fn fail(&self, e: impl Into<redb::Error>) -> StoreError {
        let e = e.into();
        StoreError {
            path: self.path.display().to_string(),
            reason: e.to_string(),
            fault: StoreFault::of(&e),
        }
    }

    fn msg(&self, reason: impl ToString) -> StoreError {
        StoreError {
            path: self.path.display().to_string(),
            reason: reason.to_string(),
            fault: StoreFault::Io,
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

    /// A store with a few templates and sessions, closed; its file's bytes.
    fn filled(dir: &Path) -> Vec<u8> {
        let s = Store::open(dir).unwrap();
        let meta = TemplateMeta {
            name: "t".into(),
            content_type: Some("model/obj".into()),
            created_at: "x".into(),
            seq: 1,
            owner: None,
        };
        for i in 0..40 {
            s.put_template(&format!("t{i}"), &meta, &vec![i as u8; 3000])
                .unwrap();
            s.put_session(&record(&format!("s{i}")), Some(&[[1.0, 2.0, 3.0]]))
                .unwrap();
        }
        s.close().unwrap();
        std::fs::read(dir.join("deformd.redb")).unwrap()
    }

    #[test]
    fn every_kind_of_damage_is_refused_as_damaged() {
        let good = tempdir("good");
        let bytes = filled(&good);
        assert!(bytes.len() > 64 * 1024, "{} bytes", bytes.len());
        let mut overwritten = bytes.clone();
        let mid = bytes.len() / 2;
        for b in &mut overwritten[mid..mid + 256] {
            *b ^= 0x5a;
        }
        let mut pages = bytes.clone();
        for q in 1..8 {
            let at = bytes.len() * q / 8;
            for b in &mut pages[at..at + 64] {
                *b ^= 0xa5;
            }
        }
        let cases: [(&str, Vec<u8>, &str); 7] = [
            ("half", bytes[..mid].to_vec(), "truncated"),
            ("few-bytes", bytes[..7].to_vec(), "redb"),
            ("empty", Vec::new(), "empty"),
            ("overwritten-middle", overwritten, "corrupted"),
            ("overwritten-pages", pages, "corrupted"),
            ("not-redb", b"{\"not\": \"a store\"}\n".repeat(400), "redb"),
            ("zeros", vec![0u8; 8192], "redb"),
        ];
        for (name, damaged, says) in cases {
            let dir = tempdir(name);
            let file = dir.join("deformd.redb");
            std::fs::write(&file, &damaged).unwrap();
            let e = Store::open(&dir).expect_err(name);
            assert_eq!(e.fault, StoreFault::Damaged, "{name}: {e}");
            assert_eq!(e.path, file.display().to_string(), "{name}");
            assert!(e.reason.to_lowercase().contains(says), "{name}: {e}");
            assert!(e.remedy().contains("move it aside"), "{name}");
            // Refusing changes nothing: the damaged file is left as it was.
            assert_eq!(std::fs::read(&file).unwrap(), damaged, "{name}");
            let _ = std::fs::remove_dir_all(dir);
        }
        // The undamaged file still opens, with everything in it.
        let s = Store::open(&good).unwrap();
        assert!(!s.repaired());
        assert_eq!(s.templates().unwrap().0.len(), 40);
        assert_eq!(s.sessions().unwrap().0.len(), 40);
        s.close().unwrap();
        let _ = std::fs::remove_dir_all(good);
    }

    #[test]
    fn a_store_left_open_by_a_crash_is_repaired_with_its_commits() {
        let dir = tempdir("open");
        let s = Store::open(&dir).unwrap();
        s.put_session(&record("a"), Some(&[[1.0, 2.0, 3.0]]))
            .unwrap();
        // A copy taken while the file is open is what a crash leaves.
        let crashed = tempdir("crashed");
        std::fs::copy(dir.join("deformd.redb"), crashed.join("deformd.redb")).unwrap();
        s.close().unwrap();
        let r = Store::open(&crashed).unwrap();
        assert!(r.repaired());
        let (sessions, bad) = r.sessions().unwrap();
        assert!(bad.is_empty());
        assert_eq!(sessions.len(), 1);
        assert_eq!(sessions[0].record, record("a"));
        r.close().unwrap();
        // Once closed cleanly it opens without repair.
        assert!(!Store::open(&crashed).unwrap().repaired());
        let _ = std::fs::remove_dir_all(dir);
        let _ = std::fs::remove_dir_all(crashed);
    }

    #[test]
    fn a_store_in_use_says_so() {
        let dir = tempdir("busy");
        let s = Store::open(&dir).unwrap();
        let e = Store::open(&dir).expect_err("second open");
        assert_eq!(e.fault, StoreFault::InUse, "{e}");
        assert!(e.remedy().contains("another process"));
        s.close().unwrap();
        let _ = std::fs::remove_dir_all(dir);
    }

    #[test]
    fn undecodable_records_are_returned_apart() {
        let dir = tempdir("undecodable");
        let s = Store::open(&dir).unwrap();
        s.put_session(&record("good"), None).unwrap();
        s.write(|tx| {
            tx.open_table(SESSIONS)?
                .insert("bad", b"{\"version\": 1, \"id\": ".as_slice())?;
            tx.open_table(TEMPLATES)?
                .insert("t-bad", b"[]".as_slice())?;
            Ok(())
        })
        .unwrap();
        let (ok, bad) = s.sessions().unwrap();
        assert_eq!(ok.len(), 1);
        assert_eq!(ok[0].record.id, "good");
        assert_eq!(bad, vec!["bad".to_string()]);
        let (ok, bad) = s.templates().unwrap();
        assert!(ok.is_empty());
        assert_eq!(bad, vec!["t-bad".to_string()]);
        s.close().unwrap();
        let _ = std::fs::remove_dir_all(dir);
    }
}
