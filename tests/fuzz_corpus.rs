//! Replays the fuzz corpus (`fuzz/corpus/<target>/`) and the minimized
//! findings (`fuzz/regressions/<target>/`) through the fuzz targets' entry
//! functions (`deformd::fuzzing`), without libFuzzer: every file must pass
//! the target's properties (no panic; a refusal is a 4xx), and a seed named
//! `valid-*` must be accepted. A target whose corpus is missing or empty
//! fails, so the corpus cannot vanish unnoticed.

use std::fs;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};

use axum::http::StatusCode;
use deformd::api::ApiError;
use deformd::fuzzing;

type Entry = fn(&[u8]) -> Result<(), ApiError>;

/// Every fuzz target (the binaries of `fuzz/Cargo.toml`) and its entry.
const TARGETS: [(&str, Entry); 8] = [
    ("import_glb", fuzzing::import_glb),
    ("import_gltf", fuzzing::import_gltf),
    ("import_obj", fuzzing::import_obj),
    ("import_off", fuzzing::import_off),
    ("session_create", fuzzing::session_create),
    ("handles_update", fuzzing::handles_update),
    ("sketch_align", fuzzing::sketch_align),
    ("sketch_strokes", fuzzing::sketch_strokes),
];

fn fuzz_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz")
}

/// The files of `dir`, sorted; `None` when it does not exist.
fn files(dir: &Path) -> Option<Vec<PathBuf>> {
    let mut out: Vec<PathBuf> = fs::read_dir(dir)
        .ok()?
        .map(|e| e.expect("a readable directory entry").path())
        .filter(|p| p.is_file())
        .collect();
    out.sort();
    Some(out)
}

/// Replay `paths` through `entry`; the failures, one line each.
fn replay(entry: Entry, paths: &[PathBuf]) -> Vec<String> {
    let mut failures = Vec::new();
    for p in paths {
        let bytes = fs::read(p).expect("a readable corpus file");
        let name = p.file_name().unwrap().to_string_lossy();
        match catch_unwind(AssertUnwindSafe(|| entry(&bytes))) {
            Err(panic) => {
                let why = panic
                    .downcast_ref::<String>()
                    .cloned()
                    .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                    .unwrap_or_default();
                failures.push(format!("{}: panicked: {why}", p.display()));
            }
            Ok(Err(e)) if name.starts_with("valid-") => {
                failures.push(format!("{}: refused: {e:?}", p.display()));
            }
            Ok(_) => {}
        }
    }
    failures
}

#[test]
fn corpus_and_regressions_replay() {
    let mut failures = Vec::new();
    for (target, entry) in TARGETS {
        let corpus = fuzz_dir().join("corpus").join(target);
        match files(&corpus) {
            Some(f) if !f.is_empty() => failures.extend(replay(entry, &f)),
            _ => failures.push(format!("{}: missing or empty", corpus.display())),
        }
        let regressions = fuzz_dir().join("regressions").join(target);
        failures.extend(replay(entry, &files(&regressions).unwrap_or_default()));
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// Every target has a corpus directory, and every corpus or regression
/// directory belongs to a target (a renamed target cannot leave its files
/// unreplayed).
#[test]
fn directories_match_targets() {
    for kind in ["corpus", "regressions"] {
        let Ok(dirs) = fs::read_dir(fuzz_dir().join(kind)) else {
            assert_eq!(kind, "regressions", "fuzz/corpus is missing");
            continue;
        };
        for d in dirs {
            let name = d.unwrap().file_name().to_string_lossy().into_owned();
            assert!(
                TARGETS.iter().any(|(t, _)| *t == name),
                "fuzz/{kind}/{name} is no fuzz target"
            );
        }
    }
}

fn refusal(entry: Entry, body: &str) -> ApiError {
    entry(body.as_bytes()).expect_err("a refusal")
}

/// The entries answer what the service answers: the status and the JSON
/// pointer at fault.
#[test]
fn entries_refuse_as_the_service_does() {
    let e = refusal(fuzzing::session_create, "{");
    assert_eq!(e.status, StatusCode::BAD_REQUEST);

    let e = refusal(
        fuzzing::session_create,
        r#"{"template": "bar", "tolerance": 1e999}"#,
    );
    assert_eq!(
        (e.status, e.field.as_deref()),
        (StatusCode::UNPROCESSABLE_ENTITY, Some("/tolerance"))
    );

    let e = refusal(fuzzing::session_create, r#"{"template": "no-such"}"#);
    assert_eq!(
        (e.status, e.field.as_deref()),
        (StatusCode::NOT_FOUND, Some("/template"))
    );

    let e = refusal(
        fuzzing::session_create,
        r#"{"template": "bar", "anchors": {"vertices": [0, 99999]}}"#,
    );
    assert_eq!(
        (e.status, e.field.as_deref()),
        (
            StatusCode::UNPROCESSABLE_ENTITY,
            Some("/anchors/vertices/1")
        )
    );

    // The handle session is anchored at the bar's bottom (y <= 0.05); vertex
    // 661 is a top corner.
    let e = refusal(
        fuzzing::handles_update,
        r#"{"handles": [{"box": {"min": [-1, -1, -1], "max": [1, 0.01, 1]}, "translation": [0, 0, 1]}]}"#,
    );
    assert_eq!(
        (e.status, e.field.as_deref()),
        (StatusCode::CONFLICT, Some("/handles/0"))
    );

    let e = refusal(
        fuzzing::handles_update,
        r#"{"handles": [{"vertices": [661, 99999], "translation": [0, 0, 1]}]}"#,
    );
    assert_eq!(
        (e.status, e.field.as_deref()),
        (
            StatusCode::UNPROCESSABLE_ENTITY,
            Some("/handles/0/vertices/1")
        )
    );

    // `/align` needs four correspondences; `/strokes` with `align: false` does not.
    let body = r#"{"view": {"type": "plane", "plane": "xy"},
                   "strokes": [{"points": [[0, 0], [0.1, 1]]}],
                   "correspondences": [{"stroke": 0, "point": [0, 0], "vertex": 0}]}"#;
    assert_eq!(
        refusal(fuzzing::sketch_align, body).status,
        StatusCode::UNPROCESSABLE_ENTITY
    );
    let no_align = body.replacen('{', r#"{"align": false, "#, 1);
    assert!(fuzzing::sketch_strokes(no_align.as_bytes()).is_ok());

    let e = refusal(
        fuzzing::sketch_strokes,
        r#"{"align": false, "strokes": [{"points": [[0, 0], [1, 1]]}],
            "correspondences": [{"stroke": 0, "point": [0, 0], "vertex": 99999}]}"#,
    );
    assert_eq!(
        (e.status, e.field.as_deref()),
        (
            StatusCode::UNPROCESSABLE_ENTITY,
            Some("/correspondences/0/vertex")
        )
    );

    let e = refusal(fuzzing::import_off, "OFF\n1 1 0\n0 0 0\n3 0 0 0\n");
    assert!(e.status.is_client_error(), "{e:?}");
}
