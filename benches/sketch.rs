//! End-to-end HTTP benchmark of sketch fitting (`POST /strokes`).
//!
//! Run: `cargo bench --bench sketch` (release profile, built under
//! `$CARGO_TARGET_DIR`, default `target`). Environment: `BENCH_REPS` (default
//! 7) requests per row.
//!
//! The real router is served in-process on 127.0.0.1:0 (loopback only) with a
//! fresh temporary data directory, as the integration tests spawn it. Two
//! sketches generated from known truth (as `tests/http_sketch.rs` makes them):
//!
//! - `cylinder` (built in): bent onto an arc of radius 1.5 and moved by a
//!   similarity, its outline in the xy view as one closed stroke, six pairs on
//!   its sides;
//! - `spot` (`tests/data/meshes/spot.obj`, uploaded as `model/obj`): its long
//!   axis bent onto an arc of radius 1.75 and moved by a similarity, its
//!   outline in the yz view as one stroke per outline chain, four pairs spread
//!   along it.
//!
//! Both with the default light smoothing. Per (mesh, `fit`, `auto_correspond`)
//! row, `BENCH_REPS` times: a fresh session (its method is the fit's, `arap`
//! for `fit: none`), one `POST /strokes` (align, then fit) answered as JSON,
//! timed from sending to the whole body received, then the session is
//! deleted. The table shows the fit RMS (% of the sketch diagonal), rounds,
//! the answer's `iterations` (those of its last solve), the vertices matched,
//! and the medians of the client time and of the `Server-Timing` `solve`
//! (every solve of the fit) and `factorize` phases.
//!
//! Every answer is checked: status 200, the `fit` figures present and equal
//! across the repetitions, finite positions. Any failed check ends the run
//! with exit code 1. The bench ends by itself after a fixed number of
//! requests.

use std::process::ExitCode;
use std::time::Instant;

use deformd::mesh::io::{Asset, Format};
use deformd::mesh::{templates, TriMesh};
use deformd::sketch::contour::ContourExtractor;
use deformd::sketch::fit::Sketch;
use deformd::sketch::stroke::{Smoothing, Stroke};
use deformd::sketch::{Frame, Plane, View};
use nalgebra::{Rotation3, Vector3};
use serde_json::{json, Value};

// Shared with the other benches; this one skips no generated mesh.
#[allow(dead_code)]
mod common;
#[path = "common/server.rs"]
mod server;
use common::{data_path, median};
use server::{BenchResult, Server};

impl Server {
    /// `POST` a JSON body; (status, Server-Timing, JSON answer).
    async fn post(&self, path: &str, body: &Value) -> BenchResult<(u16, String, Value)> {
        let r = self
            .client
            .post(self.at(path))
            .header("accept", "application/json")
            .json(body)
            .send()
            .await
            .map_err(|e| format!("POST {path}: {e}"))?;
        let status = r.status().as_u16();
        let timing = r
            .headers()
            .get("server-timing")
            .and_then(|v| v.to_str().ok())
            .unwrap_or("")
            .to_string();
        let v = r
            .json()
            .await
            .map_err(|e| format!("POST {path}: body: {e}"))?;
        Ok((status, timing, v))
    }
}

/// `Server-Timing: wait;dur=0.01, solve;dur=1.2, ...` → the `dur` of `name`.
fn phase(h: &str, name: &str) -> Option<f64> {
    h.split(',').find_map(|m| {
        let mut parts = m.trim().split(';');
        (parts.next()?.trim() == name).then_some(())?;
        parts
            .filter_map(|p| p.trim().strip_prefix("dur="))
            .find_map(|d| d.parse::<f64>().ok())
    })
}

/// `p ↦ s R p + t` with `R` from Euler angles.
fn similarity(s: f64, euler: [f64; 3], t: [f64; 3]) -> impl Fn([f64; 3]) -> [f64; 3] {
    let r = *Rotation3::from_euler_angles(euler[0], euler[1], euler[2]).matrix();
    let t = Vector3::from(t);
    move |p| {
        let q = s * (r * Vector3::from(p)) + t;
        [q.x, q.y, q.z]
    }
}

/// The outline of `positions` under `view` as strokes in the outline's
/// direction (counter-clockwise), and its vertices: (vertex, point, stroke).
type Outline = (Vec<Stroke>, Vec<(u32, [f64; 2], usize)>);

fn outline_strokes(mesh: &TriMesh, positions: &[[f64; 3]], view: &View) -> BenchResult<Outline> {
    let frame = Frame::new(view).map_err(|e| e.to_string())?;
    let outline = ContourExtractor::new(mesh)
        .extract(positions, &frame)
        .map_err(|e| e.to_string())?
        .outline;
    let mut strokes = Vec::new();
    let mut points = Vec::new();
    for c in 0..outline.chains.len() {
        let chain = outline.chain_points(c);
        points.extend(chain.iter().map(|p| (p.vertex, p.position, c)));
        strokes.push(Stroke {
            points: chain.iter().map(|p| p.position).collect(),
            closed: outline.chains[c].closed,
        });
    }
    if strokes.is_empty() {
        return Err("the truth has no outline".into());
    }
    Ok((strokes, points))
}

/// A generated sketch: the request body (without `fit`, `auto_correspond`)
/// and its diagonal.
struct Case {
    mesh: &'static str,
    template: String,
    vertices: usize,
    body: Value,
    diagonal: f64,
}

fn case(
    name: &'static str,
    template: String,
    mesh: &TriMesh,
    view: View,
    truth: impl Fn([f64; 3]) -> [f64; 3],
    pick: impl Fn(&[(u32, [f64; 2], usize)]) -> Vec<(usize, [f64; 2], u32)>,
) -> BenchResult<Case> {
    let moved: Vec<[f64; 3]> = mesh.positions.iter().map(|&p| truth(p)).collect();
    let (strokes, points) = outline_strokes(mesh, &moved, &view)?;
    let pairs = pick(&points);
    let sketch = Sketch::new(
        &view,
        &strokes,
        &Smoothing::LIGHT,
        &pairs,
        mesh.vertex_count(),
    )
    .map_err(|e| e.to_string())?;
    let view_json = match view {
        View::Plane(Plane::Xy) => json!({"type": "plane", "plane": "xy"}),
        View::Plane(Plane::Yz) => json!({"type": "plane", "plane": "yz"}),
        View::Plane(Plane::Xz) => json!({"type": "plane", "plane": "xz"}),
        View::Orthographic { eye, target, up } => {
            json!({"type": "orthographic", "eye": eye, "target": target, "up": up})
        }
    };
    let body = json!({
        "view": view_json,
        "strokes": strokes.iter().map(|s| json!({"points": s.points, "closed": s.closed})).collect::<Vec<_>>(),
        "correspondences": pairs.iter().map(|&(s, p, v)| json!({"stroke": s, "point": p, "vertex": v})).collect::<Vec<_>>(),
    });
    Ok(Case {
        mesh: name,
        template,
        vertices: mesh.vertex_count(),
        body,
        diagonal: sketch.diagonal(),
    })
}

/// The bent cylinder, seen in the xy plane, six pairs on its sides.
fn cylinder_case() -> BenchResult<Case> {
    let mesh = templates::builtin("cylinder").ok_or("no built-in cylinder")?;
    let moved = similarity(1.1, [0.0, 0.0, 0.3], [0.2, 0.1, 0.0]);
    let truth = move |p: [f64; 3]| {
        let (radius, theta) = (1.5, p[1] / 1.5);
        let r = radius - p[0];
        moved([radius - r * theta.cos(), r * theta.sin(), p[2]])
    };
    let rest = mesh.positions.clone();
    let pick = move |outline: &[(u32, [f64; 2], usize)]| {
        let mut out = Vec::new();
        for side in [-1.0, 1.0] {
            for y in [0.05, 0.5, 0.95] {
                let d = |v: u32| {
                    let q = rest[v as usize];
                    (q[1] - y).abs() + q[2].abs()
                };
                if let Some(&(v, p, s)) = outline
                    .iter()
                    .filter(|(v, _, _)| rest[*v as usize][0] * side > 0.0)
                    .min_by(|a, b| d(a.0).total_cmp(&d(b.0)))
                {
                    out.push((s, p, v));
                }
            }
        }
        out
    };
    case(
        "cylinder",
        "cylinder".into(),
        &mesh,
        View::Plane(Plane::Xy),
        truth,
        pick,
    )
}

/// Spot bent along its length, seen from the side (yz), four pairs spread
/// along its outline.
fn spot_case(template: String) -> BenchResult<Case> {
    let path = data_path("meshes/spot.obj");
    let bytes = std::fs::read(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mesh = Asset::import(&bytes, Format::Obj, usize::MAX)
        .map_err(|e| format!("spot.obj: {e}"))?
        .mesh()
        .clone();
    let moved = similarity(1.2, [0.1, 0.2, -0.15], [0.1, -0.2, 0.3]);
    let truth = move |p: [f64; 3]| {
        let (radius, theta) = (1.75, p[2] / 1.75);
        let r = radius - p[1];
        moved([p[0], radius - r * theta.cos(), r * theta.sin()])
    };
    let pick = |outline: &[(u32, [f64; 2], usize)]| {
        (0..4)
            .map(|i| {
                let (v, p, s) = outline[i * outline.len() / 4];
                (s, p, v)
            })
            .collect()
    };
    case("spot", template, &mesh, View::Plane(Plane::Yz), truth, pick)
}

/// A table row: one (mesh, fit, auto) over the repetitions.
struct Row {
    rms_pct: f64,
    rounds: u64,
    iterations: u64,
    matched: u64,
    client_ms: f64,
    solve_ms: f64,
    factorize_ms: f64,
}

async fn row(srv: &Server, c: &Case, fit: &str, auto: bool, reps: usize) -> BenchResult<Row> {
    let method = if fit == "none" { "arap" } else { fit };
    let mut body = c.body.clone();
    body["fit"] = json!(fit);
    body["auto_correspond"] = json!(auto);
    let what = format!("{} fit {fit} auto {auto}", c.mesh);
    let (mut client, mut solve, mut factorize) = (Vec::new(), Vec::new(), Vec::new());
    let mut figures: Option<Value> = None;
    let mut iterations = 0;
    for _ in 0..reps {
        let (status, _, s) = srv
            .post(
                "/v1/sessions",
                &json!({"template": c.template, "method": method}),
            )
            .await?;
        if status != 201 {
            return Err(format!("{what}: create session: {status} {s}"));
        }
        let id = s["id"].as_str().ok_or("no session id")?.to_string();
        let path = format!("/v1/sessions/{id}/strokes");
        let t0 = Instant::now();
        let (status, timing, v) = srv.post(&path, &body).await?;
        client.push(t0.elapsed().as_secs_f64() * 1e3);
        if status != 200 {
            return Err(format!("{what}: {status} {v}"));
        }
        let positions = v["positions"].as_array().ok_or("no positions")?;
        let finite = positions.len() == c.vertices
            && positions.iter().all(|p| {
                p.as_array()
                    .is_some_and(|a| a.iter().all(|x| x.as_f64().is_some_and(f64::is_finite)))
            });
        if !finite {
            return Err(format!("{what}: positions missing or not finite"));
        }
        solve.push(phase(&timing, "solve").ok_or(format!("{what}: no solve in {timing}"))?);
        factorize.push(phase(&timing, "factorize").unwrap_or(0.0));
        iterations = v["iterations"].as_u64().ok_or("no iterations")?;
        match &figures {
            None => figures = Some(v["fit"].clone()),
            Some(f) if *f != v["fit"] => {
                return Err(format!("{what}: fit {} then {}", f, v["fit"]));
            }
            Some(_) => {}
        }
        let r = srv
            .client
            .delete(srv.at(&format!("/v1/sessions/{id}")))
            .send()
            .await
            .map_err(|e| format!("DELETE: {e}"))?;
        if r.status().as_u16() != 204 {
            return Err(format!("{what}: delete: {}", r.status()));
        }
    }
    let f = figures.ok_or("no repetitions")?;
    let rms = f["rms"].as_f64().ok_or(format!("{what}: no fit.rms"))?;
    Ok(Row {
        rms_pct: 100.0 * rms / c.diagonal,
        rounds: f["rounds"].as_u64().ok_or("no rounds")?,
        iterations,
        matched: f["matched"].as_u64().ok_or("no matched")?,
        client_ms: median(client),
        solve_ms: median(solve),
        factorize_ms: median(factorize),
    })
}

async fn run(reps: usize) -> BenchResult<()> {
    let srv = Server::start("sketch").await?;
    let bytes = std::fs::read(data_path("meshes/spot.obj")).map_err(|e| format!("spot: {e}"))?;
    let r = srv
        .client
        .post(srv.at("/v1/templates?name=spot"))
        .header("content-type", "model/obj")
        .body(bytes)
        .send()
        .await
        .map_err(|e| format!("upload spot: {e}"))?;
    let status = r.status().as_u16();
    let v: Value = r.json().await.map_err(|e| format!("upload spot: {e}"))?;
    if status != 201 {
        return Err(format!("upload spot: {status} {v}"));
    }
    let spot = v["id"].as_str().ok_or("upload: no id")?.to_string();
    let cases = [spot_case(spot)?, cylinder_case()?];
    println!(
        "POST /strokes, median of {reps} (fresh session each); load average {}",
        std::fs::read_to_string("/proc/loadavg")
            .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
            .unwrap_or_else(|_| "unknown".into())
    );
    println!(
        "| mesh | #V | fit | auto | fit RMS (% diag) | rounds | iterations | matched | request ms | solve ms | factorize ms |"
    );
    println!("|---|---:|---|---|---:|---:|---:|---:|---:|---:|---:|");
    for c in &cases {
        for fit in ["gradient", "lse", "arap", "none"] {
            for auto in [false, true] {
                let r = row(&srv, c, fit, auto, reps).await?;
                println!(
                    "| {} | {} | {fit} | {} | {:.3} | {} | {} | {} | {:.1} | {:.1} | {:.1} |",
                    c.mesh,
                    c.vertices,
                    if auto { "yes" } else { "no" },
                    r.rms_pct,
                    r.rounds,
                    r.iterations,
                    r.matched,
                    r.client_ms,
                    r.solve_ms,
                    r.factorize_ms
                );
            }
        }
    }
    srv.stop().await
}

fn main() -> ExitCode {
    let reps = std::env::var("BENCH_REPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .filter(|&n: &usize| n > 0)
        .unwrap_or(7);
    let rt = match tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("runtime: {e}");
            return ExitCode::FAILURE;
        }
    };
    match rt.block_on(run(reps)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("bench failed: {e}");
            ExitCode::FAILURE
        }
    }
}
