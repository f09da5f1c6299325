//! The real binary on a damaged data dir: a store file that is truncated,
//! overwritten, empty or no redb file at all stops the start with exit 3 and
//! one line on stderr naming the file and what to do, never a panic; a store
//! left by a crash is repaired and says so; undecodable records and sessions
//! of a missing template are skipped with a warning and the rest is served.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::Command;
use std::time::Duration;

use common::{spawn_in, TempDir};
use redb::ReadableTable;
use serde_json::{json, Value};

mod common;
use common::binary::{deformd, start, wait_ready};

const TET: &str = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n";

/// A store with an uploaded template and two sessions (one on it, one on
/// the bar), closed cleanly; returns (template id, session ids).
fn filled(dir: &Path) -> (String, Vec<String>) {
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        let app = spawn_in(dir, |_| {}).await;
        let t = common::upload(&app, TET.into(), "model/obj", "tet").await;
        let t = t["id"].as_str().unwrap().to_string();
        let mut ids = Vec::new();
        for template in [t.as_str(), "bar"] {
            let s = app
                .session(json!({"template": template, "method": "laplacian"}))
                .await;
            ids.push(s["id"].as_str().unwrap().to_string());
        }
        app.stop().await;
        (t, ids)
    })
}

/// Run to its exit; a binary still running after 60 s (it started) is
/// killed and the test fails.
fn exit_within(mut cmd: Command, name: &str) -> std::process::Output {
    let mut child = cmd.spawn().unwrap();
    for _ in 0..600 {
        if child.try_wait().unwrap().is_some() {
            return child.wait_with_output().unwrap();
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    child.kill().unwrap();
    let out = child.wait_with_output().unwrap();
    panic!(
        "{name}: still running after 60 s: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn a_damaged_store_stops_the_start_with_exit_3_and_one_line() {
    let good = TempDir::new("store-good");
    filled(good.path());
    let bytes = std::fs::read(good.path().join("deformd.redb")).unwrap();
    let mid = bytes.len() / 2;
    // Bytes overwritten inside live data: in the middle of the stored OBJ
    // (overwriting free pages is harmless and not detected).
    let at = bytes
        .windows(TET.len())
        .position(|w| w == TET.as_bytes())
        .expect("the upload is stored as sent");
    let mut overwritten = bytes.clone();
    for b in &mut overwritten[at + 10..at + 40] {
        *b = b'#';
    }
    let cases: [(&str, Vec<u8>); 5] = [
        ("truncated-half", bytes[..mid].to_vec()),
        ("truncated-few", bytes[..5].to_vec()),
        ("empty", Vec::new()),
        ("overwritten", overwritten),
        (
            "not-redb",
            b"PK\x03\x04 an archive, not a store ".repeat(200),
        ),
    ];
    for (name, damaged) in cases {
        let dir = TempDir::new(name);
        let file = dir.path().join("deformd.redb");
        std::fs::write(&file, &damaged).unwrap();
        let out = exit_within(deformd(dir.path()), name);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(3), "{name}: {err}");
        assert!(out.stdout.is_empty(), "{name}: never listened");
        assert!(!err.contains("panicked"), "{name}: {err}");
        let line = err.trim();
        assert_eq!(line.lines().count(), 1, "{name}: {err}");
        assert!(
            line.starts_with("deformd: cannot open the store "),
            "{name}: {line}"
        );
        assert!(line.contains(&file.display().to_string()), "{name}: {line}");
        assert!(line.contains("move it aside"), "{name}: {line}");
        assert_eq!(
            std::fs::read(&file).unwrap(),
            damaged,
            "{name}: file untouched"
        );
        // Moved aside as the line says, the service starts empty.
        std::fs::rename(&file, dir.path().join("deformd.redb.damaged")).unwrap();
        let mut child = deformd(dir.path()).spawn().unwrap();
        let mut first = String::new();
        BufReader::new(child.stdout.take().unwrap())
            .read_line(&mut first)
            .unwrap();
        assert!(
            first.starts_with("listening on http://"),
            "{name}: {first:?}"
        );
        child.kill().unwrap();
        child.wait().unwrap();
    }
}

/// SIGTERM, then the whole stderr.
fn stop(mut child: std::process::Child) -> String {
    let st = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(st.success());
    assert_eq!(child.wait().unwrap().code(), Some(0));
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
    err
}

#[test]
fn bad_records_are_skipped_with_a_warning_and_the_rest_served() {
    let dir = TempDir::new("store-records");
    let (template, ids) = filled(dir.path());
    {
        let db = redb::Database::open(dir.path().join("deformd.redb")).unwrap();
        let sessions: redb::TableDefinition<&str, &[u8]> = redb::TableDefinition::new("sessions");
        let tx = db.begin_write().unwrap();
        {
            let mut t = tx.open_table(sessions).unwrap();
            let rec = t.get(ids[1].as_str()).unwrap().unwrap().value().to_vec();
            let mut orphan: Value = serde_json::from_slice(&rec).unwrap();
            orphan["id"] = json!("orphan");
            orphan["template"] = json!("gone");
            let orphan = serde_json::to_vec(&orphan).unwrap();
            t.insert("orphan", orphan.as_slice()).unwrap();
            t.insert("broken", b"{\"version\": 1, \"id\": \"bro".as_slice())
                .unwrap();
        }
        tx.commit().unwrap();
    }
    let (child, url) = start(deformd(dir.path()));
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        let c = reqwest::Client::new();
        wait_ready(&c, &url).await;
        for id in &ids {
            let r = c
                .get(format!("{url}/v1/sessions/{id}"))
                .send()
                .await
                .unwrap();
            assert_eq!(r.status(), 200, "{id} still served");
        }
        for id in ["orphan", "broken"] {
            let r = c
                .get(format!("{url}/v1/sessions/{id}"))
                .send()
                .await
                .unwrap();
            assert_eq!(r.status(), 404, "{id} skipped");
        }
        let r = c
            .get(format!("{url}/v1/templates/{template}"))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 200);
    });
    let err = stop(child);
    assert!(!err.contains("panicked"), "{err}");
    assert!(
        err.lines()
            .any(|l| l.contains("session=broken") && l.contains("undecodable")),
        "{err}"
    );
    assert!(
        err.lines()
            .any(|l| l.contains("session=orphan") && l.contains("missing template")),
        "{err}"
    );
    assert!(err.contains("skipped=2"), "{err}");
}

#[test]
fn a_store_left_by_a_crash_is_repaired_and_logged() {
    let dir = TempDir::new("store-crash");
    let (_, ids) = filled(dir.path());
    let (mut child, url) = start(deformd(dir.path()));
    let rt = tokio::runtime::Runtime::new().unwrap();
    let c = reqwest::Client::new();
    let moved = rt.block_on(async {
        wait_ready(&c, &url).await;
        let r = c
            .put(format!("{url}/v1/sessions/{}/handles?format=json", ids[1]))
            .json(
                &json!({"handles": [{"box": {"min": [-1, 0.95, -1], "max": [1, 1.01, 1]},
                                        "translation": [0.2, 0, 0]}]}),
            )
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 200);
        let v: Value = r.json().await.unwrap();
        v["revision"].clone()
    });
    child.kill().unwrap(); // SIGKILL: the store is not closed
    child.wait().unwrap();
    let (child, url) = start(deformd(dir.path()));
    rt.block_on(async {
        wait_ready(&c, &url).await;
        let v: Value = c
            .get(format!("{url}/v1/sessions/{}", ids[1]))
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        assert_eq!(v["revision"], moved, "{v}");
    });
    let err = stop(child);
    assert!(!err.contains("panicked"), "{err}");
    assert!(err.contains("store repaired"), "{err}");
}
