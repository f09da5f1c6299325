//! Engine benchmark (`cargo bench --bench engine`): operator assembly,
//! factorization, solves and GLB encoding on the test meshes
//! (`tests/data/meshes/{bar,spot,bunny,armadillo}.obj`) with the fixed/handle
//! sets of `tests/data/scenarios/<mesh>.json`.
//!
//! Environment:
//! - `BENCH_REPS` (default 5): repeats per timing; medians are printed.
//! - `BENCH_MESHES` (default `bar,spot,bunny,armadillo`): comma list.
//! - `BENCH_SKIP_ARAP=1`: skip the ARAP columns.
//! - `BENCH_JSONL=FILE`: also write one JSON line per (mesh, scenario, method,
//!   iterations): `precompute_s`, `solve_s`, `iterations_run`,
//!   `energy_clamped`, `max_constraint_err`, `flipped_triangles` and the mesh
//!   size, so runs (or other implementations measured the same way) can be
//!   compared by a script.
//! - `BENCH_POSITIONS_DIR=DIR`: also write the deformed positions of the
//!   Laplacian solve and of the 10-iteration ARAP solve of every scenario to
//!   `DIR/<mesh>/deformd_<method>_<scenario>.f64` (raw little-endian f64,
//!   #V × 3), for scoring by other tools (`benches/compare/`).
//!
//! What is timed:
//! - `precompute_s` = topology + method construction (operators, `LᵀL` or
//!   the clamped cot matrix) + `prepare` (symbolic analysis and numeric
//!   Cholesky for the fixed ∪ handle set);
//! - `solve_s` = one `solve` for the scenario's handle targets from a cold
//!   start (rest positions as the initial guess), with 1 or 10 iterations
//!   (tolerance 0) for ARAP on one prepared system.
//!
//! `energy_clamped` is one distortion measure for every method: the ARAP
//! spokes energy against the rest mesh with every ½cot clamped at 0 per
//! corner, optimal rotations by SVD with the reflection fix on the smallest
//! singular value (docs/algorithms.md §4), so energies of different methods
//! and runs can be compared.

use std::sync::Arc;
use std::time::Instant;

use deformd::deform::operators::{cotangent_entries, cotangent_laplacian};
use deformd::deform::{build_method, Constraints, Layout, Method, Params, PreparedMethod, Weights};
use deformd::mesh::io::obj::read_obj;
use deformd::mesh::io::{Asset, ExportFormat, Format};
use deformd::mesh::{Topology, TriMesh};
use nalgebra::{Matrix3, Vector3};

mod common;
use common::{data_path, median, skip_absent};

/// Median seconds of `reps` runs of `f`, and the last result.
fn timed<T>(reps: usize, mut f: impl FnMut() -> T) -> (f64, T) {
    let mut samples = Vec::with_capacity(reps);
    let mut last = None;
    for _ in 0..reps.max(1) {
        let t = Instant::now();
        let r = f();
        samples.push(t.elapsed().as_secs_f64());
        last = Some(r);
    }
    (median(samples), last.expect("at least one repeat"))
}

/// Median seconds of `reps` runs of `f` on a fresh value from `setup` (not timed).
fn timed_with<S, T>(
    reps: usize,
    mut setup: impl FnMut() -> S,
    mut f: impl FnMut(&mut S) -> T,
) -> (f64, S, T) {
    let mut samples = Vec::with_capacity(reps);
    let mut last = None;
    for _ in 0..reps.max(1) {
        let mut s = setup();
        let t = Instant::now();
        let r = f(&mut s);
        samples.push(t.elapsed().as_secs_f64());
        last = Some((s, r));
    }
    let (s, r) = last.expect("at least one repeat");
    (median(samples), s, r)
}

struct Scenario {
    name: String,
    targets: Vec<(u32, [f64; 3])>,
}

struct Case {
    name: String,
    mesh: TriMesh,
    fixed: Vec<u32>,
    scenarios: Vec<Scenario>,
}

impl Case {
    fn constraints(&self, s: &Scenario) -> Constraints {
        Constraints {
            anchors: self.fixed.clone(),
            handles: s.targets.clone(),
            ..Constraints::default()
        }
    }
}

fn load(name: &str) -> Result<Case, String> {
    let obj_path = data_path(&format!("meshes/{name}.obj"));
    let obj = std::fs::read(&obj_path).map_err(|e| format!("{}: {e}", obj_path.display()))?;
    let surface = read_obj(&obj).map_err(|e| e.to_string())?;
    let mesh = TriMesh::new(surface.positions, surface.triangles).map_err(|e| e.to_string())?;
    let scenario_path = data_path(&format!("scenarios/{name}.json"));
    let text = std::fs::read_to_string(&scenario_path)
        .map_err(|e| format!("{}: {e}", scenario_path.display()))?;
    let doc: serde_json::Value = serde_json::from_str(&text).map_err(|e| e.to_string())?;
    if doc["n_vertices"].as_u64() != Some(mesh.positions.len() as u64) {
        return Err(format!(
            "{name}: vertex count differs from the scenario file"
        ));
    }
    let ids = |k: &str| -> Result<Vec<u32>, String> {
        doc[k]
            .as_array()
            .ok_or(format!("{name}: no {k}"))?
            .iter()
            .map(|v| {
                v.as_u64()
                    .map(|x| x as u32)
                    .ok_or(format!("{name}: bad {k}"))
            })
            .collect()
    };
    let fixed = ids("fixed")?;
    let handles = ids("handles")?;
    let mut scenarios = Vec::new();
    for s in doc["scenarios"].as_array().ok_or("no scenarios")? {
        let targets = s["handle_targets"]
            .as_array()
            .ok_or("no handle_targets")?
            .iter()
            .zip(&handles)
            .map(|(t, &v)| {
                let c: Vec<f64> = t
                    .as_array()
                    .map(|a| a.iter().filter_map(|x| x.as_f64()).collect())
                    .unwrap_or_default();
                if c.len() == 3 {
                    Ok((v, [c[0], c[1], c[2]]))
                } else {
                    Err(format!("{name}: bad target"))
                }
            })
            .collect::<Result<Vec<_>, String>>()?;
        scenarios.push(Scenario {
            name: s["name"].as_str().unwrap_or("?").to_string(),
            targets,
        });
    }
    Ok(Case {
        name: name.to_string(),
        mesh,
        fixed,
        scenarios,
    })
}

/// ARAP energy of `u` against the rest mesh with per-corner clamped ½cot
/// weights and SVD-fitted rotations, as `deform_metrics.py` computes
/// `energy_clamped`.
fn energy_clamped(mesh: &TriMesh, u: &[[f64; 3]]) -> f64 {
    let n = mesh.positions.len();
    let cots = cotangent_entries(mesh);
    let v3 = |p: [f64; 3]| Vector3::new(p[0], p[1], p[2]);
    let mut s = vec![Matrix3::<f64>::zeros(); n];
    let pairs = || {
        mesh.triangles.iter().zip(&cots).flat_map(|(t, c)| {
            (0..3).flat_map(move |k| {
                let (a, b) = (t[(k + 1) % 3] as usize, t[(k + 2) % 3] as usize);
                let w = c[k].max(0.0);
                [(a, b, w), (b, a, w)]
            })
        })
    };
    for (i, j, w) in pairs() {
        let e = v3(mesh.positions[i]) - v3(mesh.positions[j]);
        let ed = v3(u[i]) - v3(u[j]);
        s[i] += w * e * ed.transpose();
    }
    let rot: Vec<Matrix3<f64>> = s
        .iter()
        .map(|m| {
            let svd = m.svd(true, true);
            match (svd.u, svd.v_t) {
                (Some(mut a), Some(bt)) => {
                    let r = bt.transpose() * a.transpose();
                    if r.determinant() < 0.0 {
                        a.column_mut(2).neg_mut();
                        bt.transpose() * a.transpose()
                    } else {
                        r
                    }
                }
                _ => Matrix3::identity(),
            }
        })
        .collect();
    pairs()
        .map(|(i, j, w)| {
            let e = v3(mesh.positions[i]) - v3(mesh.positions[j]);
            let ed = v3(u[i]) - v3(u[j]);
            w * (ed - rot[i] * e).norm_squared()
        })
        .sum()
}

/// Faces whose deformed normal opposes the rest normal.
fn flipped(mesh: &TriMesh, u: &[[f64; 3]]) -> usize {
    let v3 = |p: [f64; 3]| Vector3::new(p[0], p[1], p[2]);
    let nrm = |p: &[[f64; 3]], t: &[u32; 3]| {
        let (a, b, c) = (
            v3(p[t[0] as usize]),
            v3(p[t[1] as usize]),
            v3(p[t[2] as usize]),
        );
        (b - a).cross(&(c - a))
    };
    mesh.triangles
        .iter()
        .filter(|t| nrm(&mesh.positions, t).dot(&nrm(u, t)) < 0.0)
        .count()
}

/// One result row (one `BENCH_JSONL` line).
struct Row {
    scenario: String,
    method: &'static str,
    iterations: Option<usize>,
    iterations_run: usize,
    precompute_s: f64,
    solve_s: f64,
    energy_clamped: f64,
    max_constraint_err: f64,
    flipped: usize,
}

/// Prepare `method` for `layout` (not timed) and time its solve from `rest`
/// with at most `iterations` (tolerance 0: run them all).
fn solve_row(
    method: &mut dyn PreparedMethod,
    layout: &Layout,
    rest: &[[f64; 3]],
    reps: usize,
    iterations: usize,
) -> Result<(f64, Vec<[f64; 3]>, usize), String> {
    method.prepare(layout).map_err(|e| e.to_string())?;
    let (t, sol) = timed(reps, || method.solve(layout, rest, iterations, 0.0));
    let sol = sol.map_err(|e| e.to_string())?;
    Ok((t, sol.positions, sol.iterations))
}

/// Write `x` as raw little-endian f64 to `dir/<mesh>/deformd_<method>_<scenario>.f64`.
fn write_positions(dir: &str, mesh: &str, method: &str, scenario: &str, x: &[[f64; 3]]) {
    let sub = std::path::Path::new(dir).join(mesh);
    let path = sub.join(format!("deformd_{method}_{scenario}.f64"));
    let bytes: Vec<u8> = x.iter().flatten().flat_map(|c| c.to_le_bytes()).collect();
    if let Err(e) = std::fs::create_dir_all(&sub).and_then(|()| std::fs::write(&path, bytes)) {
        eprintln!("could not write {}: {e}", path.display());
    }
}

fn ms(s: f64) -> String {
    if s.is_nan() {
        "-".into()
    } else {
        format!("{:.2}", s * 1e3)
    }
}

fn main() {
    let reps: usize = std::env::var("BENCH_REPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(5);
    let skip_arap = std::env::var("BENCH_SKIP_ARAP").is_ok_and(|v| v != "0" && !v.is_empty());
    let meshes =
        std::env::var("BENCH_MESHES").unwrap_or_else(|_| "bar,spot,bunny,armadillo".into());
    let jsonl = std::env::var("BENCH_JSONL").ok();
    let positions_dir = std::env::var("BENCH_POSITIONS_DIR").ok();
    let mut lines: Vec<String> = Vec::new();

    println!("engine bench: {reps} repeats, medians in ms; scenario translate (fixed anchors, hard handles)");
    let header = [
        "mesh",
        "V",
        "F",
        "cotL",
        "topo",
        "lap ops",
        "lap fact",
        "lap solve",
        "arap ops",
        "arap fact",
        "arap 1it",
        "arap 10it",
        "glb",
        "glb authored",
        "glb KiB",
        "lap nnzL",
        "arap nnzL",
        "Ec lap",
        "Ec arap10",
    ];
    println!("{}", header.join(" | "));
    for name in meshes.split(',').map(str::trim).filter(|s| !s.is_empty()) {
        if let Some(line) = skip_absent(name) {
            println!("{line}");
            continue;
        }
        let case = match load(name) {
            Ok(c) => c,
            Err(e) => {
                eprintln!("skipping {name}: {e}");
                continue;
            }
        };
        let mesh = &case.mesh;
        let rest = &mesh.positions;
        let (t_cot, _) = timed(reps, || cotangent_laplacian(mesh, false));
        let (t_topo, topo) = timed(reps, || Topology::build(mesh));
        let topo = Arc::new(topo);
        let layouts: Vec<(String, Layout)> = case
            .scenarios
            .iter()
            .map(|s| {
                let l = Layout::resolve(rest, &topo, &case.constraints(s)).expect("valid scenario");
                (s.name.clone(), l)
            })
            .collect();
        let translate = layouts
            .iter()
            .position(|(n, _)| n == "translate")
            .unwrap_or(0);
        let mut rows: Vec<Row> = Vec::new();

        // Naive Laplacian editing, cotangent weights.
        let lap_params = Params {
            method: Method::Laplacian,
            weights: Weights::Cotangent,
            ..Params::default()
        };
        let (t_lap_ops, _) = timed(reps, || build_method(mesh, &topo, &lap_params));
        let (t_lap_fact, mut lap, ok) = timed_with(
            reps,
            || build_method(mesh, &topo, &lap_params),
            |m| m.prepare(&layouts[translate].1),
        );
        if let Err(e) = ok {
            eprintln!("{name}: laplacian prepare failed: {e}");
            continue;
        }
        let mut t_lap_solve = f64::NAN;
        let mut ec_lap = f64::NAN;
        for (k, (sname, layout)) in layouts.iter().enumerate() {
            match solve_row(lap.as_mut(), layout, rest, reps, 1) {
                Ok((t, x, _)) => {
                    let ec = energy_clamped(mesh, &x);
                    if let Some(dir) = &positions_dir {
                        write_positions(dir, name, "laplacian", sname, &x);
                    }
                    if k == translate {
                        t_lap_solve = t;
                        ec_lap = ec;
                    }
                    rows.push(Row {
                        scenario: sname.clone(),
                        method: "laplacian",
                        iterations: None,
                        iterations_run: 1,
                        precompute_s: t_topo + t_lap_ops + t_lap_fact,
                        solve_s: t,
                        energy_clamped: ec,
                        max_constraint_err: layout.max_error(&x),
                        flipped: flipped(mesh, &x),
                    });
                }
                Err(e) => eprintln!("{name}/{sname}: laplacian solve failed: {e}"),
            }
        }
        let lap_len = lap.factor_len();

        // ARAP, 1 and 10 iterations from rest (tolerance 0: run them all).
        let (mut t_arap_ops, mut t_arap_fact, mut t1, mut t10, mut ec10) =
            (f64::NAN, f64::NAN, f64::NAN, f64::NAN, f64::NAN);
        let mut arap_len = 0;
        if !skip_arap {
            let params = Params {
                method: Method::Arap,
                weights: Weights::Cotangent,
                ..Params::default()
            };
            t_arap_ops = timed(reps, || build_method(mesh, &topo, &params)).0;
            let (tf, mut arap, ok) = timed_with(
                reps,
                || build_method(mesh, &topo, &params),
                |m| m.prepare(&layouts[translate].1),
            );
            t_arap_fact = tf;
            arap_len = arap.factor_len();
            match ok {
                Ok(_) => {
                    for (k, (sname, layout)) in layouts.iter().enumerate() {
                        for it in [1usize, 10] {
                            match solve_row(arap.as_mut(), layout, rest, reps, it) {
                                Ok((t, x, iters)) => {
                                    let ec = energy_clamped(mesh, &x);
                                    if let (Some(dir), 10) = (&positions_dir, it) {
                                        write_positions(dir, name, "arap", sname, &x);
                                    }
                                    if k == translate {
                                        if it == 1 {
                                            t1 = t;
                                        } else {
                                            t10 = t;
                                            ec10 = ec;
                                        }
                                    }
                                    rows.push(Row {
                                        scenario: sname.clone(),
                                        method: "arap",
                                        iterations: Some(it),
                                        iterations_run: iters,
                                        precompute_s: t_topo + t_arap_ops + t_arap_fact,
                                        solve_s: t,
                                        energy_clamped: ec,
                                        max_constraint_err: layout.max_error(&x),
                                        flipped: flipped(mesh, &x),
                                    });
                                }
                                Err(e) => eprintln!("{name}/{sname}: arap solve failed: {e}"),
                            }
                        }
                    }
                }
                Err(e) => eprintln!("{name}: arap prepare failed: {e}"),
            }
        }

        // GLB encoding of the translate result (the Laplacian one).
        let asset = Asset::from_mesh(mesh.clone());
        let x = solve_row(lap.as_mut(), &layouts[translate].1, rest, 1, 1)
            .map(|(_, x, _)| x)
            .unwrap_or_else(|_| rest.clone());
        let (t_glb, glb) = timed(reps, || asset.export(&x, ExportFormat::Glb));
        // The same mesh uploaded as glTF: its stored normals are turned with
        // the deformation (one fitted rotation per vertex) instead of being
        // recomputed.
        let t_authored = glb
            .as_ref()
            .ok()
            .and_then(|_| asset.export_rest(ExportFormat::Glb).ok())
            .and_then(|b| Asset::import(&b, Format::Glb, usize::MAX).ok())
            .map_or(f64::NAN, |uploaded| {
                timed(reps, || uploaded.export(&x, ExportFormat::Glb)).0
            });
        let glb_kib = glb.map(|b| b.len() as f64 / 1024.0).unwrap_or(f64::NAN);

        println!(
            "{} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {:.0} | {} | {} | {:.6} | {:.6}",
            case.name,
            mesh.positions.len(),
            mesh.triangles.len(),
            ms(t_cot),
            ms(t_topo),
            ms(t_lap_ops),
            ms(t_lap_fact),
            ms(t_lap_solve),
            ms(t_arap_ops),
            ms(t_arap_fact),
            ms(t1),
            ms(t10),
            ms(t_glb),
            ms(t_authored),
            glb_kib,
            lap_len,
            arap_len,
            ec_lap,
            ec10,
        );
        for r in rows {
            let row = serde_json::json!({
                "mesh": case.name,
                "scenario": r.scenario,
                "library": "deformd",
                "method": r.method,
                "iterations": r.iterations,
                "iterations_run": r.iterations_run,
                "precompute_s": r.precompute_s,
                "solve_s": r.solve_s,
                "energy_clamped": if r.energy_clamped.is_finite() { Some(r.energy_clamped) } else { None },
                "max_constraint_err": r.max_constraint_err,
                "flipped_triangles": r.flipped,
                "n_vertices": mesh.positions.len(),
                "n_faces": mesh.triangles.len(),
                "n_fixed": case.fixed.len(),
                "n_handles": case.scenarios.first().map_or(0, |s| s.targets.len()),
                "weights": "cotangent",
                "reps": reps,
            });
            lines.push(row.to_string());
        }
    }
    if let Some(path) = jsonl {
        let mut text = lines.join("\n");
        text.push('\n');
        match std::fs::write(&path, text) {
            Ok(()) => println!("wrote {} rows to {path}", lines.len()),
            Err(e) => eprintln!("could not write {path}: {e}"),
        }
    }
}
