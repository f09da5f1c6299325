//! The load test: the real `deformd` binary on loopback, driven by closed-loop
//! clients moving handles, then restarted from its store and driven again.
//!
//! ```sh
//! cargo bench --bench load                          # 32 sessions, mixed methods
//! cargo bench --bench load -- --scenario overload   # 48 clients on 8 arap bunny sessions
//! cargo bench --bench load -- --sessions 16 --seconds 10 --clients-per-session 2
//! ```
//!
//! `mixed` (the default) opens `--sessions` sessions round-robin on the
//! built-in templates and spot with the methods arap, laplacian, lse and
//! gradient; one client per session sends `PUT /handles` (GLB answers) in a
//! closed loop for `--seconds`. The server runs with `cpu.max_queue` at least
//! the number of clients, so every request is within capacity and none may
//! fail. Then the server is stopped (SIGTERM), started again on the same data
//! directory and the same load runs again (each session's first move rebuilds
//! its factorization).
//!
//! `overload` puts 48 clients on 8 arap sessions of the bunny (34,834
//! vertices), far more than two cores serve: moves are answered 200, 409
//! `superseded` (the client sends its next move) or 503 `busy` (the client
//! waits Retry-After), and the figures show how fast refusals come and how
//! long admitted moves take.
//!
//! A client sends its next move when the previous answer arrives, but at
//! most one per 16 ms: pointer events of a drag come at display rate.
//!
//! Each phase prints throughput, latency percentiles per status, and the
//! server's peak resident memory (VmHWM) beside its memory budget.

#[allow(dead_code)]
mod common;

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitCode, Stdio};
use std::time::{Duration, Instant};

use common::data_path;
use serde_json::{json, Value};

type BenchResult<T> = Result<T, String>;

#[derive(Clone, Copy, PartialEq)]
enum Scenario {
    Mixed,
    Overload,
}

struct Args {
    scenario: Scenario,
    sessions: usize,
    clients_per_session: usize,
    seconds: f64,
    budget: u64,
}

impl Args {
    fn parse() -> BenchResult<Args> {
        let mut a = Args {
            scenario: Scenario::Mixed,
            sessions: 32,
            clients_per_session: 1,
            seconds: 20.0,
            budget: 1 << 30,
        };
        let mut it = std::env::args().skip(1);
        let mut overrides = Vec::new();
        while let Some(k) = it.next() {
            let mut value = || it.next().ok_or(format!("{k} needs a value"));
            match k.as_str() {
                "--bench" => {}
                "--scenario" => {
                    a.scenario = match value()?.as_str() {
                        "mixed" => Scenario::Mixed,
                        "overload" => Scenario::Overload,
                        s => return Err(format!("unknown scenario {s} (mixed | overload)")),
                    }
                }
                "--sessions" | "--clients-per-session" | "--seconds" | "--budget-mb" => {
                    overrides.push((k.clone(), value()?))
                }
                other => return Err(format!("unknown argument {other}")),
            }
        }
        if a.scenario == Scenario::Overload {
            (a.sessions, a.clients_per_session, a.budget) = (8, 6, 2 << 30);
        }
        for (k, v) in overrides {
            let bad = |_| format!("{k}: not a number: {v}");
            match k.as_str() {
                "--sessions" => a.sessions = v.parse().map_err(bad)?,
                "--clients-per-session" => a.clients_per_session = v.parse().map_err(bad)?,
                "--seconds" => a.seconds = v.parse().map_err(|_| format!("{k}: {v}"))?,
                _ => a.budget = v.parse::<u64>().map_err(bad)? << 20,
            }
        }
        Ok(a)
    }

    fn clients(&self) -> usize {
        self.sessions * self.clients_per_session
    }
}

/// The `deformd` binary running on a data directory.
struct Server {
    child: Child,
    url: String,
}

impl Server {
    fn start(data: &Path, args: &Args) -> BenchResult<Server> {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_deformd"));
        cmd.env("DEFORMD_BIND", "127.0.0.1:0")
            .env("DEFORMD_DATA_DIR", data)
            .env("DEFORMD_LOG", "warn")
            .env("DEFORMD_SESSIONS__MEMORY_BUDGET", args.budget.to_string())
            .env("DEFORMD_LIMITS__MAX_BODY_BYTES", (64u64 << 20).to_string())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit());
        if args.scenario == Scenario::Mixed {
            // Within capacity: every client may wait.
            cmd.env("DEFORMD_CPU__MAX_QUEUE", (args.clients() + 8).to_string())
                .env("DEFORMD_CPU__MAX_WAIT", "30s");
        }
        let mut child = cmd.spawn().map_err(|e| format!("spawn deformd: {e}"))?;
        let stdout = child.stdout.take().ok_or("no stdout")?;
        let mut line = String::new();
        BufReader::new(stdout)
            .read_line(&mut line)
            .map_err(|e| format!("read stdout: {e}"))?;
        let addr = line
            .trim()
            .strip_prefix("listening on ")
            .ok_or(format!("unexpected first line: {line:?}"))?;
        Ok(Server {
            child,
            url: addr.to_string(),
        })
    }

    /// Peak resident memory of the process so far (VmHWM), bytes.
    fn peak_rss(&self) -> u64 {
        let status = std::fs::read_to_string(format!("/proc/{}/status", self.child.id()));
        status
            .ok()
            .and_then(|s| {
                s.lines()
                    .find_map(|l| l.strip_prefix("VmHWM:"))
                    .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
            })
            .map_or(0, |kb| kb * 1024)
    }

    /// SIGTERM, then wait for the graceful exit (Drop's kill then finds
    /// the child already gone).
    fn stop(mut self) -> BenchResult<()> {
        let pid = self.child.id().to_string();
        Command::new("kill")
            .args(["-TERM", &pid])
            .status()
            .map_err(|e| format!("kill: {e}"))?;
        let status = self.child.wait().map_err(|e| format!("wait: {e}"))?;
        if !status.success() {
            return Err(format!("deformd exited with {status}"));
        }
        Ok(())
    }
}

impl Drop for Server {
    /// A bench that fails midway leaves no server behind.
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

async fn wait_ready(client: &reqwest::Client, url: &str) -> BenchResult<()> {
    for _ in 0..600 {
        if let Ok(r) = client.get(format!("{url}/ready")).send().await {
            if r.status() == 200 {
                return Ok(());
            }
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    Err("the server never became ready".into())
}

/// One session as the clients drive it: its id and the handle selector.
#[derive(Clone)]
struct Target {
    id: String,
    handle: Value,
    /// Longest bbox extent: moves are a fraction of it.
    extent: f64,
    axis: usize,
}

async fn upload(client: &reqwest::Client, url: &str, mesh: &str) -> BenchResult<String> {
    let bytes = std::fs::read(data_path(&format!("meshes/{mesh}.obj")))
        .map_err(|e| format!("read {mesh}: {e}"))?;
    let r = client
        .post(format!("{url}/v1/templates?name={mesh}"))
        .header("content-type", "model/obj")
        .body(bytes)
        .send()
        .await
        .map_err(|e| e.to_string())?;
    let v: Value = r.json().await.map_err(|e| e.to_string())?;
    v["id"]
        .as_str()
        .map(str::to_string)
        .ok_or(format!("upload {mesh}: {v}"))
}

/// Open a session on `template` with `method`: the lowest 15 % along the
/// longest axis anchored, the highest 15 % the handle.
async fn open(
    client: &reqwest::Client,
    url: &str,
    template: &str,
    method: &str,
) -> BenchResult<Target> {
    let list: Value = client
        .get(format!("{url}/v1/templates"))
        .send()
        .await
        .map_err(|e| e.to_string())?
        .json()
        .await
        .map_err(|e| e.to_string())?;
    let t = list["templates"]
        .as_array()
        .and_then(|ts| ts.iter().find(|t| t["id"] == template))
        .ok_or(format!("template {template} is not listed"))?;
    let bbox = |k: &str| -> BenchResult<[f64; 3]> {
        let a = t["bbox"][k].as_array().ok_or(format!("no bbox in {t}"))?;
        Ok(std::array::from_fn(|i| a[i].as_f64().unwrap_or(0.0)))
    };
    let (lo, hi) = (bbox("min")?, bbox("max")?);
    let axis = (0..3)
        .max_by(|&a, &b| (hi[a] - lo[a]).total_cmp(&(hi[b] - lo[b])))
        .unwrap_or(1);
    let extent = hi[axis] - lo[axis];
    let slab = |from: f64, to: f64| {
        let (mut min, mut max) = (lo.map(|x| x - 1.0), hi.map(|x| x + 1.0));
        min[axis] = from;
        max[axis] = to;
        json!({"box": {"min": min, "max": max}})
    };
    let anchors = slab(lo[axis] - 1.0, lo[axis] + 0.15 * extent);
    let handle = slab(hi[axis] - 0.15 * extent, hi[axis] + 1.0);
    let body =
        json!({"template": template, "method": method, "iterations": 10, "anchors": anchors});
    let r = client
        .post(format!("{url}/v1/sessions"))
        .json(&body)
        .send()
        .await
        .map_err(|e| e.to_string())?;
    let v: Value = r.json().await.map_err(|e| e.to_string())?;
    let id = v["id"]
        .as_str()
        .ok_or(format!("open {template}/{method}: {v}"))?;
    Ok(Target {
        id: id.to_string(),
        handle,
        extent,
        axis,
    })
}

/// What one phase's clients saw.
#[derive(Default)]
struct Tally {
    ok: Vec<f64>,
    superseded: Vec<f64>,
    busy: Vec<f64>,
    /// 503 `factor-budget`: no idle session left to evict.
    budget: Vec<f64>,
    other: Vec<(u16, f64)>,
    transport: usize,
    refactorized: usize,
}

impl Tally {
    fn merge(&mut self, o: Tally) {
        self.ok.extend(o.ok);
        self.superseded.extend(o.superseded);
        self.busy.extend(o.busy);
        self.budget.extend(o.budget);
        self.other.extend(o.other);
        self.transport += o.transport;
        self.refactorized += o.refactorized;
    }
}

/// The shortest interval between two moves of one client: pointer events of
/// a drag come at display rate, 60 Hz.
const FRAME: Duration = Duration::from_millis(16);

/// One closed-loop client: move the handle back and forth until `until`,
/// sending the next move when the answer arrives, but no sooner than a frame
/// after the last one (a superseded move is answered at once).
async fn client_loop(
    client: reqwest::Client,
    url: String,
    t: Target,
    seed: usize,
    until: Instant,
) -> Tally {
    let mut tally = Tally::default();
    let mut k = seed;
    let mut next = Instant::now();
    while next < until {
        tokio::time::sleep_until(next.into()).await;
        next = Instant::now() + FRAME;
        k += 1;
        // A drag: a different target each time, within 10 % of the extent.
        let mut translation = [0.0; 3];
        translation[(t.axis + 1) % 3] = 0.1 * t.extent * ((k % 20) as f64 / 20.0 - 0.5);
        let body = json!({"handles": [{"name": "drag", "box": t.handle["box"], "translation": translation}]});
        let t0 = Instant::now();
        let r = client
            .put(format!("{url}/v1/sessions/{}/handles", t.id))
            .json(&body)
            .send()
            .await;
        let r = match r {
            Ok(r) => r,
            Err(_) => {
                tally.transport += 1;
                continue;
            }
        };
        let status = r.status().as_u16();
        let refactorized = r
            .headers()
            .get("server-timing")
            .and_then(|h| h.to_str().ok())
            .is_some_and(|h| h.contains("factorize"));
        let retry = r
            .headers()
            .get("retry-after")
            .and_then(|h| h.to_str().ok())
            .and_then(|h| h.parse::<u64>().ok());
        let Ok(body) = r.bytes().await else {
            tally.transport += 1;
            continue;
        };
        let ms = t0.elapsed().as_secs_f64() * 1e3;
        match status {
            200 => {
                tally.ok.push(ms);
                tally.refactorized += usize::from(refactorized);
            }
            409 => tally.superseded.push(ms),
            503 => {
                let kind: Value = serde_json::from_slice(&body).unwrap_or_default();
                if kind["type"]
                    .as_str()
                    .is_some_and(|t| t.ends_with("/factor-budget"))
                {
                    tally.budget.push(ms);
                } else {
                    tally.busy.push(ms);
                }
                let wait = Duration::from_secs(retry.unwrap_or(1).min(1));
                tokio::time::sleep(wait.min(until.saturating_duration_since(Instant::now()))).await;
            }
            s => tally.other.push((s, ms)),
        }
    }
    tally
}

fn percentile(v: &[f64], p: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s[((p / 100.0) * (s.len() - 1) as f64).round() as usize]
}

fn line(what: &str, v: &[f64]) {
    println!(
        "  {what:<11} {:>7}   p50 {:>8.1} ms   p99 {:>8.1} ms   max {:>8.1} ms",
        v.len(),
        percentile(v, 50.0),
        percentile(v, 99.0),
        v.iter().copied().fold(f64::NAN, f64::max)
    );
}

/// The templates and methods of the sessions, round-robin.
async fn plan(
    client: &reqwest::Client,
    url: &str,
    args: &Args,
) -> BenchResult<Vec<(String, &'static str)>> {
    Ok(match args.scenario {
        Scenario::Mixed => {
            let spot = upload(client, url, "spot").await?;
            let templates = ["bar", "cylinder", "sphere", "plane", "torus", spot.as_str()];
            let methods = ["arap", "laplacian", "lse", "gradient"];
            (0..args.sessions)
                .map(|i| (templates[i % 6].to_string(), methods[(i / 6 + i) % 4]))
                .collect()
        }
        Scenario::Overload => {
            let bunny = upload(client, url, "bunny").await?;
            (0..args.sessions)
                .map(|_| (bunny.clone(), "arap"))
                .collect()
        }
    })
}

async fn phase(
    client: &reqwest::Client,
    server: &Server,
    targets: &[Target],
    args: &Args,
    name: &str,
) -> BenchResult<Tally> {
    let until = Instant::now() + Duration::from_secs_f64(args.seconds);
    let t0 = Instant::now();
    let mut tasks = Vec::new();
    for (i, t) in targets.iter().enumerate() {
        for c in 0..args.clients_per_session {
            tasks.push(tokio::spawn(client_loop(
                client.clone(),
                server.url.clone(),
                t.clone(),
                i * 7 + c * 3,
                until,
            )));
        }
    }
    let mut tally = Tally::default();
    for task in tasks {
        tally.merge(task.await.map_err(|e| e.to_string())?);
    }
    let wall = t0.elapsed().as_secs_f64();
    let rss = server.peak_rss();
    let metrics = client
        .get(format!("{}/metrics", server.url))
        .send()
        .await
        .map_err(|e| e.to_string())?
        .text()
        .await
        .map_err(|e| e.to_string())?;
    let gauge = |name: &str| {
        metrics
            .lines()
            .find_map(|l| l.strip_prefix(name)?.strip_prefix(' ')?.parse::<f64>().ok())
            .unwrap_or(0.0)
    };
    println!(
        "{name}: {} clients on {} sessions for {wall:.1} s: {:.1} moves/s acknowledged, {} refactorized",
        args.clients(),
        targets.len(),
        tally.ok.len() as f64 / wall,
        tally.refactorized
    );
    line("200", &tally.ok);
    line("409 supers.", &tally.superseded);
    line("503 busy", &tally.busy);
    line("503 budget", &tally.budget);
    println!(
        "  errors      {} other statuses {:?}, {} transport failures",
        tally.other.len(),
        tally.other.iter().take(5).collect::<Vec<_>>(),
        tally.transport
    );
    println!(
        "  peak RSS    {:.0} MB (memory budget {:.0} MB; engine state at the end {:.0} MB, {} evictions so far)",
        rss as f64 / 1048576.0,
        args.budget as f64 / 1048576.0,
        gauge("deformd_engine_bytes") / 1048576.0,
        gauge("deformd_evictions_total")
    );
    Ok(tally)
}

async fn run() -> BenchResult<()> {
    let args = Args::parse()?;
    let data = std::env::temp_dir().join(format!("deformd-load-{}", std::process::id()));
    let _cleanup = Cleanup(data.clone());
    let client = reqwest::Client::builder()
        .pool_max_idle_per_host(args.clients() + 4)
        .build()
        .map_err(|e| e.to_string())?;

    let server = Server::start(&data, &args)?;
    wait_ready(&client, &server.url).await?;
    let mut targets = Vec::new();
    for (template, method) in plan(&client, &server.url, &args).await? {
        targets.push(open(&client, &server.url, &template, method).await?);
    }
    let first = phase(&client, &server, &targets, &args, "phase 1").await?;
    server.stop()?;

    let server = Server::start(&data, &args)?;
    let t0 = Instant::now();
    wait_ready(&client, &server.url).await?;
    println!("restart: ready after {:.2} s", t0.elapsed().as_secs_f64());
    let second = phase(&client, &server, &targets, &args, "phase 2 (after restart)").await?;
    server.stop()?;

    // Within capacity nothing may fail; a budget smaller than the sessions'
    // engine state may refuse moves (503 factor-budget) while every other
    // session is busy, which the figures show apart.
    if args.scenario == Scenario::Mixed {
        for (name, t) in [("phase 1", &first), ("phase 2", &second)] {
            let errors = t.other.len() + t.transport + t.busy.len() + t.superseded.len();
            if errors > 0 {
                return Err(format!("{name}: {errors} failed requests within capacity"));
            }
        }
    }
    Ok(())
}

struct Cleanup(PathBuf);

impl Drop for Cleanup {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn main() -> ExitCode {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("runtime");
    match rt.block_on(run()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("load: {e}");
            ExitCode::FAILURE
        }
    }
}
