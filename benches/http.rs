//! End-to-end HTTP latency benchmark of one handle move.
//!
//! Run: `cargo bench --bench http` (release profile, built under
//! `$CARGO_TARGET_DIR`, default `target`). Environment: `BENCH_REPS` (default
//! 15) handle moves per (mesh, method, format); `BENCH_MESHES` (default
//! `spot,bunny`).
//!
//! The real router is served in-process on 127.0.0.1:0 (loopback only) with a
//! fresh temporary data directory, exactly as the integration tests spawn it.
//! For each mesh of `tests/data/meshes/<mesh>.obj` (uploaded as `model/obj`)
//! and each method, `arap` (10 iterations, tolerance 0 so all 10 run) and
//! `laplacian`, one session is opened with `anchors` = the `fixed` list of
//! `tests/data/scenarios/<mesh>.json`. One warm-up `PUT /handles`
//! (which factorizes) is followed by `BENCH_REPS` moves of the same handle set
//! (the scenario's `handles`) with `positions` targets
//! `rest + t·k/N` (`t` = the `translate` scenario's vector, k = 1..N), so no
//! move refactorizes: first answered as GLB (`Accept: model/gltf-binary`),
//! then as JSON (`?format=json`) with k − ½ for k, so that no move repeats
//! the one before it (a repeat of the current set solves nothing).
//!
//! Per request the client wall time (request sent → whole body received) and
//! the `Server-Timing` phases are recorded; the table shows medians of:
//! client ms, `solve`, `encode`, `persist` (the store write), `wait` (session
//! lock + CPU slot), overhead = client − solve − encode (so persist, wait,
//! routing, HTTP and loopback), overhead as % of client, `http` = overhead −
//! persist − wait (routing, middleware, HTTP framing, loopback, client), and
//! the response size. `factorize` is the warm-up request's `factorize;dur`.
//!
//! Every answer is checked: status 200, the ETag is the previous one + 1, no
//! `factorize` phase after the warm-up; JSON answers say `refactorized: false`,
//! run 10 ARAP iterations and meet the hard constraints; GLB answers carry
//! the `glTF` magic and their declared length. Any failed check ends the run
//! with exit code 1. The bench ends by itself after a fixed number of requests.

use std::process::ExitCode;
use std::time::Instant;

use serde_json::{json, Value};

mod common;
#[path = "common/server.rs"]
mod server;
use common::{data_path, median, skip_absent};
use server::{BenchResult, Server};

fn load_avg() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|_| "unknown".into())
}

fn header(r: &reqwest::Response, name: &str) -> String {
    r.headers()
        .get(name)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("")
        .to_string()
}

/// `Server-Timing: wait;dur=0.01, solve;dur=1.2, ...` → (name, ms) pairs.
fn server_timing(h: &str) -> Vec<(String, f64)> {
    h.split(',')
        .filter_map(|m| {
            let mut parts = m.trim().split(';');
            let name = parts.next()?.trim().to_string();
            let dur = parts
                .filter_map(|p| p.trim().strip_prefix("dur="))
                .find_map(|d| d.parse::<f64>().ok())?;
            Some((name, dur))
        })
        .collect()
}

fn phase(t: &[(String, f64)], name: &str) -> Option<f64> {
    t.iter().find(|(n, _)| n == name).map(|(_, d)| *d)
}

fn etag_revision(etag: &str) -> BenchResult<u64> {
    etag.trim_matches('"')
        .parse()
        .map_err(|_| format!("ETag {etag:?} is not a quoted revision"))
}

fn as_index_list(v: &Value, what: &str) -> BenchResult<Vec<usize>> {
    v.as_array()
        .ok_or_else(|| format!("{what} is not a list"))?
        .iter()
        .map(|i| {
            i.as_u64()
                .map(|i| i as usize)
                .ok_or_else(|| format!("{what}: {i} is not an index"))
        })
        .collect()
}

fn as_points(v: &Value, what: &str) -> BenchResult<Vec<[f64; 3]>> {
    v.as_array()
        .ok_or_else(|| format!("{what} is not a list"))?
        .iter()
        .map(|p| {
            let a = p.as_array().filter(|a| a.len() == 3);
            let c = |k: usize| a.and_then(|a| a[k].as_f64());
            match (c(0), c(1), c(2)) {
                (Some(x), Some(y), Some(z)) => Ok([x, y, z]),
                _ => Err(format!("{what}: {p} is not a point")),
            }
        })
        .collect()
}

fn dist(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// The fixed and handle sets and the `translate` vector of a scenario file.
struct Scenario {
    fixed: Vec<usize>,
    handles: Vec<usize>,
    translate: [f64; 3],
    /// Rest + translate of each handle, as the scenario file states it.
    translate_targets: Vec<[f64; 3]>,
}

fn scenario(mesh: &str) -> BenchResult<Scenario> {
    let path = data_path(&format!("scenarios/{mesh}.json"))
        .display()
        .to_string();
    let text = std::fs::read_to_string(&path).map_err(|e| format!("{path}: {e}"))?;
    let v: Value = serde_json::from_str(&text).map_err(|e| format!("{path}: {e}"))?;
    let tr = v["scenarios"]
        .as_array()
        .and_then(|s| s.iter().find(|s| s["name"] == "translate"))
        .ok_or_else(|| format!("{path}: no translate scenario"))?;
    let t = as_points(&json!([tr["transform"]["vector"]]), "translate vector")?;
    Ok(Scenario {
        fixed: as_index_list(&v["fixed"], "fixed")?,
        handles: as_index_list(&v["handles"], "handles")?,
        translate: t[0],
        translate_targets: as_points(&tr["handle_targets"], "handle_targets")?,
    })
}

#[derive(Clone, Copy, PartialEq)]
enum Format {
    Glb,
    Json,
}

impl Format {
    fn name(self) -> &'static str {
        match self {
            Format::Glb => "glb",
            Format::Json => "json",
        }
    }
}

/// One timed request.
struct Sample {
    client_ms: f64,
    solve_ms: f64,
    encode_ms: f64,
    persist_ms: f64,
    wait_ms: f64,
    factorize_ms: Option<f64>,
    bytes: usize,
}

/// A table row: medians over the moves of one (mesh, method, format).
struct Row {
    mesh: String,
    method: &'static str,
    format: &'static str,
    vertices: usize,
    n: usize,
    client: f64,
    solve: f64,
    encode: f64,
    persist: f64,
    wait: f64,
    overhead: f64,
    http: f64,
    bytes: usize,
    factorize: f64,
}

/// A session under test and what a move must check.
struct Session<'a> {
    srv: &'a Server,
    id: String,
    method: &'static str,
    rest: &'a [[f64; 3]],
    sc: &'a Scenario,
    revision: u64,
}

impl Session<'_> {
    /// Targets `rest + t·s` for the handle set.
    fn body(&self, s: f64) -> BenchResult<Vec<u8>> {
        let t = self.sc.translate;
        let positions: Vec<[f64; 3]> = self
            .sc
            .handles
            .iter()
            .map(|&i| {
                let p = self.rest[i];
                [p[0] + s * t[0], p[1] + s * t[1], p[2] + s * t[2]]
            })
            .collect();
        let v = json!({"handles": [{"vertices": self.sc.handles, "positions": positions, "name": "top"}]});
        serde_json::to_vec(&v).map_err(|e| e.to_string())
    }

    /// One `PUT /handles` with targets at `s`; checks the answer.
    async fn put(&mut self, s: f64, format: Format, warmup: bool) -> BenchResult<Sample> {
        let body = self.body(s)?;
        let mut url = self.srv.at(&format!("/v1/sessions/{}/handles", self.id));
        let mut req = self.srv.client.put(&url);
        match format {
            Format::Glb => req = req.header("accept", "model/gltf-binary"),
            Format::Json => {
                url.push_str("?format=json");
                req = self.srv.client.put(&url);
            }
        }
        let req = req.header("content-type", "application/json").body(body);
        let t0 = Instant::now();
        let r = req.send().await.map_err(|e| format!("PUT: {e}"))?;
        let status = r.status().as_u16();
        let timing = server_timing(&header(&r, "server-timing"));
        let etag = header(&r, "etag");
        let ctype = header(&r, "content-type");
        let bytes = r.bytes().await.map_err(|e| format!("PUT body: {e}"))?;
        let client_ms = t0.elapsed().as_secs_f64() * 1e3;
        let what = format!("{} {} s={s}", self.method, format.name());
        if status != 200 {
            return Err(format!(
                "{what}: status {status}: {}",
                String::from_utf8_lossy(&bytes)
            ));
        }
        let rev = etag_revision(&etag)?;
        if rev != self.revision + 1 {
            return Err(format!(
                "{what}: ETag {rev} after revision {}",
                self.revision
            ));
        }
        self.revision = rev;
        let factorize_ms = phase(&timing, "factorize");
        if !warmup && factorize_ms.is_some() {
            return Err(format!("{what}: refactorized (Server-Timing {timing:?})"));
        }
        let need =
            |n: &str| phase(&timing, n).ok_or_else(|| format!("{what}: no {n} in Server-Timing"));
        let sample = Sample {
            client_ms,
            solve_ms: need("solve")?,
            encode_ms: need("encode")?,
            persist_ms: phase(&timing, "persist").unwrap_or(0.0),
            wait_ms: phase(&timing, "wait").unwrap_or(0.0),
            factorize_ms,
            bytes: bytes.len(),
        };
        match format {
            Format::Glb => {
                let declared = bytes
                    .get(8..12)
                    .and_then(|b| <[u8; 4]>::try_from(b).ok())
                    .map(u32::from_le_bytes);
                if ctype != "model/gltf-binary"
                    || bytes.get(0..4) != Some(b"glTF".as_slice())
                    || declared != Some(bytes.len() as u32)
                {
                    return Err(format!(
                        "{what}: not a GLB answer ({ctype}, {} bytes)",
                        bytes.len()
                    ));
                }
            }
            Format::Json => self.check_json(&bytes, s, rev, &what)?,
        }
        Ok(sample)
    }

    fn check_json(&self, bytes: &[u8], s: f64, rev: u64, what: &str) -> BenchResult<()> {
        let v: Value = serde_json::from_slice(bytes).map_err(|e| format!("{what}: {e}"))?;
        if v["revision"].as_u64() != Some(rev) {
            return Err(format!(
                "{what}: body revision {} vs ETag {rev}",
                v["revision"]
            ));
        }
        if v["refactorized"] != json!(false) {
            return Err(format!("{what}: refactorized = {}", v["refactorized"]));
        }
        if self.method == "arap" && v["iterations"].as_u64() != Some(10) {
            return Err(format!(
                "{what}: {} ARAP iterations, not 10",
                v["iterations"]
            ));
        }
        let pos = as_points(&v["positions"], "positions")?;
        if pos.len() != self.rest.len() {
            return Err(format!(
                "{what}: {} positions for {} vertices",
                pos.len(),
                self.rest.len()
            ));
        }
        let t = self.sc.translate;
        let mut err = 0.0f64;
        for &i in &self.sc.handles {
            let p = self.rest[i];
            err = err.max(dist(
                &pos[i],
                &[p[0] + s * t[0], p[1] + s * t[1], p[2] + s * t[2]],
            ));
        }
        for &i in &self.sc.fixed {
            err = err.max(dist(&pos[i], &self.rest[i]));
        }
        if err.is_nan() || err > 1e-9 {
            return Err(format!("{what}: hard constraints missed by {err:e}"));
        }
        Ok(())
    }
}

async fn upload(srv: &Server, mesh: &str) -> BenchResult<(String, Vec<[f64; 3]>)> {
    let path = data_path(&format!("meshes/{mesh}.obj"))
        .display()
        .to_string();
    let bytes = std::fs::read(&path).map_err(|e| format!("{path}: {e}"))?;
    let r = srv
        .client
        .post(srv.at(&format!("/v1/templates?name={mesh}")))
        .header("content-type", "model/obj")
        .body(bytes)
        .send()
        .await
        .map_err(|e| format!("upload {mesh}: {e}"))?;
    let status = r.status().as_u16();
    let v: Value = r.json().await.map_err(|e| format!("upload {mesh}: {e}"))?;
    if status != 201 {
        return Err(format!("upload {mesh}: status {status}: {v}"));
    }
    let id = v["id"].as_str().ok_or("upload: no id")?.to_string();
    let r = srv
        .client
        .get(srv.at(&format!("/v1/templates/{id}?format=json")))
        .send()
        .await
        .map_err(|e| format!("template {id}: {e}"))?;
    let status = r.status().as_u16();
    let v: Value = r.json().await.map_err(|e| format!("template {id}: {e}"))?;
    if status != 200 {
        return Err(format!("template {id}: status {status}: {v}"));
    }
    Ok((id, as_points(&v["positions"], "template positions")?))
}

async fn bench_mesh(srv: &Server, mesh: &str, reps: usize, rows: &mut Vec<Row>) -> BenchResult<()> {
    let sc = scenario(mesh)?;
    let (template, rest) = upload(srv, mesh).await?;
    // The scenario's translate targets are rest + t: the indices are solver indices.
    let mut off = 0.0f64;
    for (&i, q) in sc.handles.iter().zip(&sc.translate_targets) {
        let p = rest
            .get(i)
            .ok_or_else(|| format!("{mesh}: handle {i} out of range"))?;
        let t = sc.translate;
        off = off.max(dist(&[p[0] + t[0], p[1] + t[1], p[2] + t[2]], q));
    }
    if sc.handles.len() != sc.translate_targets.len() || off.is_nan() || off > 1e-6 {
        return Err(format!(
            "{mesh}: scenario handle targets do not match the rest mesh ({off:e})"
        ));
    }
    for method in ["arap", "laplacian"] {
        let mut create = json!({
            "template": template,
            "method": method,
            "anchors": {"vertices": sc.fixed},
        });
        if method == "arap" {
            create["iterations"] = json!(10);
            create["tolerance"] = json!(0.0);
        }
        let r = srv
            .client
            .post(srv.at("/v1/sessions"))
            .json(&create)
            .send()
            .await
            .map_err(|e| format!("create session: {e}"))?;
        let status = r.status().as_u16();
        let v: Value = r.json().await.map_err(|e| format!("create session: {e}"))?;
        if status != 201 {
            return Err(format!(
                "create {method} session on {mesh}: status {status}: {v}"
            ));
        }
        let mut s = Session {
            srv,
            id: v["id"].as_str().ok_or("session: no id")?.to_string(),
            method,
            rest: &rest,
            sc: &sc,
            revision: v["revision"].as_u64().ok_or("session: no revision")?,
        };
        let warm = s.put(0.5 / reps as f64, Format::Glb, true).await?;
        let factorize = warm
            .factorize_ms
            .ok_or_else(|| format!("{mesh} {method}: the warm-up did not factorize"))?;
        for (format, shift) in [(Format::Glb, 0.0), (Format::Json, 0.5)] {
            let mut samples = Vec::with_capacity(reps);
            for k in 1..=reps {
                let t = (k as f64 - shift) / reps as f64;
                samples.push(s.put(t, format, false).await?);
            }
            let m = |f: fn(&Sample) -> f64| median(samples.iter().map(f).collect());
            rows.push(Row {
                mesh: mesh.to_string(),
                method,
                format: format.name(),
                vertices: rest.len(),
                n: samples.len(),
                client: m(|x| x.client_ms),
                solve: m(|x| x.solve_ms),
                encode: m(|x| x.encode_ms),
                persist: m(|x| x.persist_ms),
                wait: m(|x| x.wait_ms),
                overhead: m(|x| x.client_ms - x.solve_ms - x.encode_ms),
                http: m(|x| x.client_ms - x.solve_ms - x.encode_ms - x.persist_ms - x.wait_ms),
                bytes: samples.iter().map(|x| x.bytes).max().unwrap_or(0),
                factorize,
            });
        }
        let r = srv
            .client
            .delete(srv.at(&format!("/v1/sessions/{}", s.id)))
            .send()
            .await
            .map_err(|e| format!("delete session: {e}"))?;
        if r.status().as_u16() != 204 {
            return Err(format!("delete session: status {}", r.status()));
        }
    }
    Ok(())
}

fn print_table(rows: &[Row]) {
    println!(
        "{:<6} {:>6} {:<9} {:<4} {:>3} {:>9} {:>9} {:>9} {:>9} {:>7} {:>9} {:>6} {:>7} {:>9} {:>10}",
        "mesh",
        "#V",
        "method",
        "fmt",
        "n",
        "client",
        "solve",
        "encode",
        "persist",
        "wait",
        "overhead",
        "ovh%",
        "http",
        "bytes",
        "factorize"
    );
    for r in rows {
        println!(
            "{:<6} {:>6} {:<9} {:<4} {:>3} {:>9.3} {:>9.3} {:>9.3} {:>9.3} {:>7.3} {:>9.3} {:>5.1}% {:>7.3} {:>9} {:>10.3}",
            r.mesh,
            r.vertices,
            r.method,
            r.format,
            r.n,
            r.client,
            r.solve,
            r.encode,
            r.persist,
            r.wait,
            r.overhead,
            100.0 * r.overhead / r.client,
            r.http,
            r.bytes,
            r.factorize
        );
    }
    println!(
        "(ms, medians; overhead = client - solve - encode, includes persist and wait; \
         http = overhead - persist - wait; factorize = the warm-up request's factorize;dur)"
    );
}

async fn run() -> BenchResult<()> {
    let reps = std::env::var("BENCH_REPS")
        .ok()
        .and_then(|s| s.parse::<usize>().ok())
        .filter(|&n| n > 0)
        .unwrap_or(15);
    let meshes = std::env::var("BENCH_MESHES").unwrap_or_else(|_| "spot,bunny".into());
    println!(
        "deformd HTTP bench: {reps} moves per row; load average {}",
        load_avg()
    );
    let srv = Server::start("http").await?;
    let mut rows = Vec::new();
    let mut result = Ok(());
    for mesh in meshes.split(',').map(str::trim).filter(|m| !m.is_empty()) {
        if let Some(line) = skip_absent(mesh) {
            println!("{line}");
            continue;
        }
        result = bench_mesh(&srv, mesh, reps, &mut rows).await;
        if result.is_err() {
            break;
        }
    }
    srv.stop().await?;
    result?;
    print_table(&rows);
    println!("load average after: {}", load_avg());
    Ok(())
}

fn main() -> ExitCode {
    let rt = match tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("http bench: runtime: {e}");
            return ExitCode::FAILURE;
        }
    };
    match rt.block_on(run()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("http bench: {e}");
            ExitCode::FAILURE
        }
    }
}
