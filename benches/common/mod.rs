//! What the bench binaries share: the test data paths and the median.

use std::path::{Path, PathBuf};

/// Path of a file of the repository's test data, `tests/data/{rel}`, e.g.
/// `data_path("meshes/bunny.obj")`, `data_path("scenarios/bunny.json")`.
pub fn data_path(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(rel)
}

/// The mesh of `tests/data/meshes` that is generated rather than committed
/// (15 MB), and the script that writes it there.
const GENERATED: (&str, &str) = ("armadillo_loop1", "tests/data/make_armadillo_loop1.sh");

/// The line a bench prints when it skips `mesh` because it is the generated
/// mesh and has not been generated; `None` otherwise.
pub fn skip_absent(mesh: &str) -> Option<String> {
    let path = data_path(&format!("meshes/{mesh}.obj"));
    (mesh == GENERATED.0 && !path.exists()).then(|| {
        format!(
            "skipping {mesh}: {} is absent (not committed; `bash {}` generates it)",
            path.display(),
            GENERATED.1
        )
    })
}

/// Median of the samples (NaN for none).
pub fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        return f64::NAN;
    }
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}
