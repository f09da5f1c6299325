//! Sketch fitting end to end over real HTTP (`POST /align`, `/strokes`), on
//! sketches generated from known truth: a template moved by a known
//! similarity (and bent by a known smooth bend), its outline under the view
//! sent as strokes, correspondences at known outline vertices
//! (docs/algorithms.md §6–8, §10–11). The library recomputes what the answers
//! claim (the processed sketch, the outline RMS of the answered positions).
//! Also: robustness of the fit to noisy, partial, overlapping and dense
//! strokes; the sketch constraints and the alignment across a restart and a
//! `kill -9`; conditional requests and factorization reuse; every refusal
//! naming its field and changing nothing.
//!
//! Run with `--nocapture` to see the measured figures.

mod common;
use common::binary::{deformd, start, wait_ready};

use common::*;
use deformd::mesh::TriMesh;
use deformd::sketch::contour::{outline_rms, ContourExtractor};
use deformd::sketch::fit::Sketch;
use deformd::sketch::stroke::{Smoothing, Stroke};
use deformd::sketch::{Frame, Plane, View};
use nalgebra::{Matrix3, Matrix4, Rotation3, Vector3};
use serde_json::{json, Value};

// ---------------------------------------------------------------------------
// Known truth: similarities, bends, outlines as strokes.

/// `p ↦ s R p + t`.
#[derive(Clone, Copy)]
struct Similarity {
    s: f64,
    r: Matrix3<f64>,
    t: Vector3<f64>,
}

impl Similarity {
    fn new(s: f64, euler: [f64; 3], t: [f64; 3]) -> Similarity {
        Similarity {
            s,
            r: *Rotation3::from_euler_angles(euler[0], euler[1], euler[2]).matrix(),
            t: Vector3::from(t),
        }
    }

    fn apply(&self, p: [f64; 3]) -> [f64; 3] {
        let q = self.s * (self.r * Vector3::from(p)) + self.t;
        [q.x, q.y, q.z]
    }

    /// `self ∘ first`.
    fn after(&self, first: &Similarity) -> Similarity {
        Similarity {
            s: self.s * first.s,
            r: self.r * first.r,
            t: self.s * (self.r * first.t) + self.t,
        }
    }
}

/// Bend the +y axis (0..1 on the cylinder) onto an arc of radius `radius` in the xy plane.
fn bend_y(p: [f64; 3], radius: f64) -> [f64; 3] {
    let theta = p[1] / radius;
    let r = radius - p[0];
    [radius - r * theta.cos(), r * theta.sin(), p[2]]
}

/// Bend spot's long axis (+z) onto an arc of radius `radius` in the yz plane.
fn bend_z(p: [f64; 3], radius: f64) -> [f64; 3] {
    let theta = p[2] / radius;
    let r = radius - p[1];
    [p[0], radius - r * theta.cos(), r * theta.sin()]
}

/// An outline vertex: its index, its projection and the stroke it is on.
type OutlineVertex = (u32, [f64; 2], usize);

/// A user's pair: (stroke, click, vertex).
type PairSpec = (usize, [f64; 2], u32);

/// The outline of `positions` under `frame` as strokes, one per outline
/// chain in the chain's own direction (outward normals on the right, i.e.
/// counter-clockwise), and the outline's vertices.
fn outline_strokes(
    mesh: &TriMesh,
    positions: &[[f64; 3]],
    frame: &Frame,
) -> (Vec<Stroke>, Vec<OutlineVertex>) {
    let outline = ContourExtractor::new(mesh)
        .extract(positions, frame)
        .expect("outline")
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
    assert!(!strokes.is_empty(), "the truth has an outline");
    (strokes, points)
}

/// `k` outline vertices spread along the outline (every len/k-th).
fn spread(points: &[OutlineVertex], k: usize) -> Vec<PairSpec> {
    (0..k)
        .map(|i| {
            let (v, p, s) = points[i * points.len() / k];
            (s, p, v)
        })
        .collect()
}

/// Six outline vertices of a body along +y (rest axis from `y0` to `y1`)
/// seen in the xy plane: on both sides (rest x of either sign, z near 0)
/// near both ends and in the middle of the axis.
fn sides(rest: &[[f64; 3]], outline: &[OutlineVertex], y0: f64, y1: f64) -> Vec<PairSpec> {
    let mut out = Vec::new();
    for side in [-1.0, 1.0] {
        for f in [0.05, 0.5, 0.95] {
            let y = y0 + f * (y1 - y0);
            let &(v, p, s) = outline
                .iter()
                .filter(|(v, _, _)| rest[*v as usize][0] * side > 0.0)
                .min_by(|a, b| {
                    let d = |v: u32| {
                        let q = rest[v as usize];
                        (q[1] - y).abs() + q[2].abs()
                    };
                    d(a.0).total_cmp(&d(b.0))
                })
                .expect("an outline vertex on each side");
            out.push((s, p, v));
        }
    }
    out
}

// ---------------------------------------------------------------------------
// Requests and answers.

fn view_json(v: &View) -> Value {
    match *v {
        View::Plane(p) => json!({"type": "plane", "plane": match p {
            Plane::Xz => "xz",
            Plane::Xy => "xy",
            Plane::Yz => "yz",
        }}),
        View::Orthographic { eye, target, up } => {
            json!({"type": "orthographic", "eye": eye, "target": target, "up": up})
        }
    }
}

fn strokes_json(strokes: &[Stroke]) -> Value {
    Value::Array(
        strokes
            .iter()
            .map(|s| json!({"points": s.points, "closed": s.closed}))
            .collect(),
    )
}

fn pairs_json(pairs: &[PairSpec]) -> Value {
    Value::Array(
        pairs
            .iter()
            .map(|&(s, p, v)| json!({"stroke": s, "point": p, "vertex": v}))
            .collect(),
    )
}

/// A sketch as sent and as the library processes it.
struct SketchCase {
    view: View,
    strokes: Vec<Stroke>,
    pairs: Vec<PairSpec>,
    /// `None`: the server's default (light smoothing).
    smoothing: Option<Smoothing>,
}

impl SketchCase {
    fn smoothing(&self) -> Smoothing {
        self.smoothing.unwrap_or(Smoothing::LIGHT)
    }

    /// The request body, with `extra` fields (align, fit, ...) merged in.
    fn body(&self, extra: Value) -> Value {
        let mut b = json!({
            "view": view_json(&self.view),
            "strokes": strokes_json(&self.strokes),
            "correspondences": pairs_json(&self.pairs),
        });
        if let Some(s) = self.smoothing {
            b["smoothing"] = json!({"lambda": s.lambda, "iterations": s.iterations});
            if let Some(mu) = s.mu {
                b["smoothing"]["mu"] = json!(mu);
            }
        }
        for (k, v) in extra.as_object().expect("an object") {
            b[k] = v.clone();
        }
        b
    }

    /// The processed sketch the server fits to, for a mesh of `n` vertices.
    fn library(&self, n: usize) -> Sketch {
        Sketch::new(&self.view, &self.strokes, &self.smoothing(), &self.pairs, n)
            .expect("a valid sketch")
    }
}

/// Smoothing off.
fn no_smoothing() -> Option<Smoothing> {
    Some(Smoothing {
        iterations: 0,
        ..Smoothing::LIGHT
    })
}

/// RMS over the samples of `sketch` of the distance to the outline of
/// `positions`: the answers' `fit.rms`, recomputed.
fn rms_of(mesh: &TriMesh, positions: &[[f64; 3]], sketch: &Sketch) -> f64 {
    rms_to(mesh, positions, &sketch.frame, &sketch.samples())
}

fn rms_to(mesh: &TriMesh, positions: &[[f64; 3]], frame: &Frame, samples: &[[f64; 2]]) -> f64 {
    let outline = ContourExtractor::new(mesh)
        .extract(positions, frame)
        .expect("outline")
        .outline;
    outline_rms(samples, &outline).expect("rms")
}

/// A template's solver mesh at rest, over HTTP.
async fn template_mesh(app: &TestApp, id: &str) -> TriMesh {
    let (s, v) = app
        .get_json(&format!("/v1/templates/{id}?format=json"))
        .await;
    assert_eq!(s, 200, "{v}");
    let triangles = v["triangles"]
        .as_array()
        .expect("triangles")
        .iter()
        .map(|t| std::array::from_fn(|k| t[k].as_u64().expect("index") as u32))
        .collect();
    TriMesh::new(positions(&v), triangles).expect("a valid mesh")
}

async fn open(app: &TestApp, template: &str, method: &str) -> String {
    let s = app
        .session(json!({"template": template, "method": method}))
        .await;
    s["id"].as_str().expect("id").to_string()
}

/// An answer: status, headers, body.
struct Answer {
    status: u16,
    headers: reqwest::header::HeaderMap,
    body: bytes::Bytes,
}

impl Answer {
    fn json(&self) -> Value {
        serde_json::from_slice(&self.body).unwrap_or(Value::Null)
    }

    fn header(&self, name: &str) -> String {
        self.headers
            .get(name)
            .and_then(|v| v.to_str().ok())
            .unwrap_or("")
            .to_string()
    }
}

/// `POST /v1/sessions/{id}/{op}` with `accept` and optional `If-Match`.
async fn send(
    app: &TestApp,
    id: &str,
    op: &str,
    body: &Value,
    accept: &str,
    if_match: Option<&str>,
) -> Answer {
    let mut r = app
        .client
        .post(app.at(&format!("/v1/sessions/{id}/{op}")))
        .header("accept", accept)
        .json(body);
    if let Some(m) = if_match {
        r = r.header("if-match", m);
    }
    let r = r.send().await.expect("POST");
    Answer {
        status: r.status().as_u16(),
        headers: r.headers().clone(),
        body: r.bytes().await.expect("body"),
    }
}

/// A sketch request answered as JSON; panics unless 200.
async fn sketch_ok(app: &TestApp, id: &str, op: &str, body: &Value) -> (Answer, Value) {
    let a = send(app, id, op, body, "application/json", None).await;
    let v = a.json();
    assert_eq!(a.status, 200, "{op}: {}", String::from_utf8_lossy(&a.body));
    (a, v)
}

fn matrix16(v: &Value) -> [f64; 16] {
    let a = v.as_array().expect("16 numbers");
    assert_eq!(a.len(), 16, "{v}");
    std::array::from_fn(|k| a[k].as_f64().expect("a number"))
}

fn apply(m: &[f64; 16], p: [f64; 3]) -> [f64; 3] {
    std::array::from_fn(|r| m[r] * p[0] + m[4 + r] * p[1] + m[8 + r] * p[2] + m[12 + r])
}

fn dist_2d(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// Scale and rotation error (degrees) of a column-major similarity matrix against `truth`.
fn pose_error(m: &[f64; 16], truth: &Similarity) -> (f64, f64) {
    let a = Matrix3::from_fn(|i, j| m[4 * j + i]);
    let s = a.determinant().cbrt();
    let rel = (a / s).transpose() * truth.r;
    let angle = Rotation3::from_matrix(&rel).angle().to_degrees();
    ((s - truth.s).abs() / truth.s, angle)
}

fn diagonal(p: &[[f64; 3]]) -> f64 {
    let (lo, hi) = deformd::mesh::trimesh::bbox(p);
    (0..3).map(|d| (hi[d] - lo[d]).powi(2)).sum::<f64>().sqrt()
}

// ---------------------------------------------------------------------------
// 1. Alignment.

/// `/align` on similarity-only data recovers the similarity: the answer's
/// figures (JSON body and GLB headers alike), its positions, the session's
/// accumulated alignment and its rest pose.
#[tokio::test]
async fn align_recovers_known_similarities() {
    let app = spawn_app().await;
    let spot = upload(
        &app,
        std::fs::read(data_path("meshes/spot.obj")).unwrap(),
        "model/obj",
        "spot",
    )
    .await;
    let spot = spot["id"].as_str().unwrap().to_string();
    let cases = [
        (
            "cylinder",
            "cylinder",
            View::Plane(Plane::Xy),
            Similarity::new(1.3, [0.2, -0.3, 0.4], [0.5, -0.2, 0.1]),
            Similarity::new(0.9, [-0.1, 0.15, 0.05], [-0.1, 0.3, 0.2]),
        ),
        (
            "spot",
            spot.as_str(),
            View::Orthographic {
                eye: [2.5, 1.2, 2.0],
                target: [0.1, 0.1, 0.2],
                up: [0.0, 1.0, 0.0],
            },
            Similarity::new(0.8, [0.3, 0.25, -0.2], [0.2, 0.1, -0.3]),
            Similarity::new(1.15, [0.05, -0.2, 0.1], [0.1, -0.1, 0.05]),
        ),
    ];
    for (name, template, view, first, second) in cases {
        let mesh = template_mesh(&app, template).await;
        let frame = Frame::new(&view).unwrap();
        let n = mesh.vertex_count();
        let sketch_of = |truth: &Similarity| {
            let moved: Vec<[f64; 3]> = mesh.positions.iter().map(|&p| truth.apply(p)).collect();
            let (strokes, points) = outline_strokes(&mesh, &moved, &frame);
            SketchCase {
                view,
                pairs: spread(&points, 6),
                strokes,
                smoothing: None,
            }
        };
        let case = sketch_of(&first);
        let diag = case.library(n).diagonal();
        let body = case.body(json!({}));

        // JSON answer.
        let id = open(&app, template, "arap").await;
        let (a, v) = sketch_ok(&app, &id, "align", &body).await;
        let m = matrix16(&v["alignment"]["matrix"]);
        let answered = positions(&v);
        let worst = case
            .pairs
            .iter()
            .map(|&(_, p, vtx)| {
                let q = frame.project(apply(&m, mesh.positions[vtx as usize]));
                let r = frame.project(answered[vtx as usize]);
                dist_2d(q, p).max(dist_2d(r, p))
            })
            .fold(0.0, f64::max);
        let (ds, angle) = pose_error(&m, &first);
        println!(
            "{name}: projected pairs within {:.2e} of the diagonal, scale off by {:.3}%, rotation by {angle:.4} deg, rms {:.2e}",
            worst / diag,
            100.0 * ds,
            v["alignment"]["rms"].as_f64().unwrap_or(f64::NAN)
        );
        assert!(worst <= 1e-6 * diag, "{name}: projected error {worst}");
        assert!(ds < 0.01, "{name}: scale off by {ds}");
        assert!(angle < 1.0, "{name}: rotation off by {angle} degrees");
        let s = v["alignment"]["scale"].as_f64().unwrap();
        assert!((s - first.s).abs() < 0.01 * first.s, "{name}: scale {s}");
        assert!(v["alignment"]["rms"].as_f64().unwrap() <= 1e-6 * diag);
        assert_eq!(v["alignment"]["coplanar"], false);
        assert!(v["fit"].is_null(), "/align does not fit: {}", v["fit"]);
        // The answer is the rest pose moved by the alignment.
        let moved: Vec<[f64; 3]> = mesh.positions.iter().map(|&p| apply(&m, p)).collect();
        assert!(max_diff(&answered, &moved) < 1e-9 * diag);
        // Its headers say the same as its body.
        assert_eq!(
            a.header("deformd-alignment"),
            m.map(|x| x.to_string()).join(",")
        );

        // GLB answer on a twin session: the same figures as headers.
        let twin = open(&app, template, "arap").await;
        let g = send(&app, &twin, "align", &body, "model/gltf-binary", None).await;
        assert_eq!(g.status, 200);
        assert_eq!(g.header("content-type"), "model/gltf-binary");
        assert_eq!(&g.body[..4], b"glTF");
        let header_m: Vec<f64> = g
            .header("deformd-alignment")
            .split(',')
            .map(|x| x.parse().expect("a number"))
            .collect();
        assert_eq!(header_m, m.to_vec(), "{name}: GLB header vs JSON body");
        for (h, k) in [
            ("deformd-alignment-scale", "scale"),
            ("deformd-alignment-rms", "rms"),
        ] {
            let x: f64 = g.header(h).parse().expect(h);
            assert_eq!(x, v["alignment"][k].as_f64().unwrap(), "{h}");
        }
        assert_eq!(g.header("deformd-alignment-coplanar"), "false");
        assert_eq!(g.header("deformd-fit-rms"), "", "no fit on /align");

        // The session's alignment is this one; a second alignment composes.
        let (_, sum) = app.get_json(&format!("/v1/sessions/{id}")).await;
        assert_eq!(matrix16(&sum["alignment"]), m);
        let total = second.after(&first);
        let case2 = sketch_of(&total);
        let (_, v2) = sketch_ok(&app, &id, "align", &case2.body(json!({}))).await;
        let m2 = matrix16(&v2["alignment"]["matrix"]);
        let (_, sum) = app.get_json(&format!("/v1/sessions/{id}")).await;
        let product = Matrix4::from_column_slice(&m2) * Matrix4::from_column_slice(&m);
        let stored = matrix16(&sum["alignment"]);
        let gap = (Matrix4::from_column_slice(&stored) - product).amax();
        assert!(
            gap < 1e-12 * product.amax(),
            "{name}: stored vs product {gap}"
        );
        let (ds, angle) = pose_error(&stored, &total);
        println!(
            "{name}: composed alignment: scale off by {:.3}%, rotation by {angle:.4} deg",
            100.0 * ds
        );
        assert!(ds < 0.01 && angle < 1.0, "{name}: composed {ds} {angle}");

        // The rest pose is the aligned one: a translation target moves from it.
        let handle: Vec<u32> = case.pairs.iter().take(3).map(|p| p.2).collect();
        let t = [0.02, -0.01, 0.03];
        let (_, h) = app
            .move_ok(
                &id,
                &json!({"handles": [{"vertices": handle, "translation": t}]}),
            )
            .await;
        let p = positions(&h);
        for &i in &handle {
            let want = apply(&stored, mesh.positions[i as usize]);
            let want = [want[0] + t[0], want[1] + t[1], want[2] + t[2]];
            let e = max_diff(&[p[i as usize]], &[want]);
            assert!(
                e < 1e-9,
                "{name}: handle vertex {i} off the aligned rest by {e}"
            );
        }
    }
    app.stop().await;
}

// ---------------------------------------------------------------------------
// 2. Fitting bent bodies.

/// A closed capsule as OBJ text: radius `r`, straight axis along +y from 0
/// to 1, hemispherical caps beyond; `around` segments, `along` rings on the
/// straight part, `cap` rings per cap. Faces point outwards.
fn capsule_obj(r: f64, around: usize, along: usize, cap: usize) -> String {
    // Profile rings (radius, y) from the bottom pole to the top one, poles excluded.
    let mut rings = Vec::new();
    for i in 1..cap {
        let phi = -std::f64::consts::FRAC_PI_2 * (1.0 - i as f64 / cap as f64);
        rings.push((r * phi.cos(), r * phi.sin()));
    }
    for i in 0..=along {
        rings.push((r, i as f64 / along as f64));
    }
    for i in 1..cap {
        let phi = std::f64::consts::FRAC_PI_2 * i as f64 / cap as f64;
        rings.push((r * phi.cos(), 1.0 + r * phi.sin()));
    }
    let mut v: Vec<[f64; 3]> = vec![[0.0, -r, 0.0]];
    for &(rr, y) in &rings {
        for k in 0..around {
            let a = std::f64::consts::TAU * k as f64 / around as f64;
            v.push([rr * a.cos(), y, rr * a.sin()]);
        }
    }
    v.push([0.0, 1.0 + r, 0.0]);
    let top = v.len() - 1;
    let at = |ring: usize, k: usize| 1 + ring * around + k % around;
    let mut f: Vec<[usize; 3]> = Vec::new();
    for k in 0..around {
        f.push([0, at(0, k), at(0, k + 1)]);
        let last = rings.len() - 1;
        f.push([top, at(last, k + 1), at(last, k)]);
        for ring in 0..last {
            let (a, b, c, d) = (
                at(ring, k),
                at(ring, k + 1),
                at(ring + 1, k + 1),
                at(ring + 1, k),
            );
            f.push([a, d, c]);
            f.push([a, c, b]);
        }
    }
    // Orient outwards: positive signed volume.
    let vol: f64 = f
        .iter()
        .map(|t| {
            let (a, b, c) = (
                Vector3::from(v[t[0]]),
                Vector3::from(v[t[1]]),
                Vector3::from(v[t[2]]),
            );
            a.dot(&b.cross(&c))
        })
        .sum();
    if vol < 0.0 {
        for t in &mut f {
            t.swap(1, 2);
        }
    }
    let mut obj = String::new();
    for p in &v {
        obj += &format!("v {} {} {}\n", p[0], p[1], p[2]);
    }
    for t in &f {
        obj += &format!("f {} {} {}\n", t[0] + 1, t[1] + 1, t[2] + 1);
    }
    obj
}

/// A body along +y (its straight part from y = 0 to 1) bent by `bend_y`
/// and moved by a similarity, seen in the xy plane, with six pairs on its
/// sides; and the outline's vertices.
fn bent_case(mesh: &TriMesh, smoothing: Option<Smoothing>) -> (SketchCase, Vec<OutlineVertex>) {
    let view = View::Plane(Plane::Xy);
    let truth = Similarity::new(1.1, [0.0, 0.0, 0.3], [0.2, 0.1, 0.0]);
    let bent: Vec<[f64; 3]> = mesh
        .positions
        .iter()
        .map(|&p| truth.apply(bend_y(p, 1.5)))
        .collect();
    let (strokes, points) = outline_strokes(mesh, &bent, &Frame::new(&view).unwrap());
    let case = SketchCase {
        view,
        pairs: sides(&mesh.positions, &points, 0.0, 1.0),
        strokes,
        smoothing,
    };
    (case, points)
}

/// What a `/strokes` answer reports, checked against the library.
struct FitAnswer {
    rms: f64,
    positions: Vec<[f64; 3]>,
    rounds: u64,
    matched: u64,
}

/// `POST /strokes` on a fresh session; checks the answer's `fit` against
/// the RMS the library computes on the answered positions.
async fn fit_fresh(
    app: &TestApp,
    template: &str,
    mesh: &TriMesh,
    case: &SketchCase,
    extra: Value,
) -> FitAnswer {
    let id = open(app, template, "arap").await;
    let (a, v) = sketch_ok(app, &id, "strokes", &case.body(extra.clone())).await;
    let p = positions(&v);
    let sketch = case.library(mesh.vertex_count());
    let rms = v["fit"]["rms"].as_f64().expect("fit.rms");
    let own = rms_of(mesh, &p, &sketch);
    assert!(
        (own - rms).abs() <= 1e-9 * sketch.diagonal(),
        "fit.rms {rms} vs the library's {own} on the answered positions"
    );
    assert_eq!(a.header("deformd-fit-rms"), rms.to_string());
    let fit = extra["fit"].as_str().unwrap_or("gradient");
    assert_eq!(v["fit"]["method"], fit);
    FitAnswer {
        rms,
        positions: p,
        rounds: v["fit"]["rounds"].as_u64().expect("rounds"),
        matched: v["fit"]["matched"].as_u64().expect("matched"),
    }
}

/// `/strokes` with a known bend on thin bendable bodies (the built-in
/// cylinder and an uploaded capsule): gradient within 1% of the sketch
/// diagonal and at least 5 times below the template at rest; arap and lse
/// within 2%.
#[tokio::test]
async fn strokes_fit_known_bends() {
    let app = spawn_app().await;
    let capsule = upload(
        &app,
        capsule_obj(0.2, 48, 24, 8).into_bytes(),
        "model/obj",
        "capsule",
    )
    .await;
    assert_eq!(capsule["components"], 1);
    assert_eq!(capsule["boundary_loops"], 0);
    let capsule = capsule["id"].as_str().unwrap().to_string();
    for (name, template) in [("cylinder", "cylinder"), ("capsule", capsule.as_str())] {
        let mesh = template_mesh(&app, template).await;
        let case = bent_case(&mesh, no_smoothing()).0;
        let sketch = case.library(mesh.vertex_count());
        let diag = sketch.diagonal();
        let at_rest = rms_of(&mesh, &mesh.positions, &sketch);
        for (fit, bound) in [("gradient", 0.01), ("arap", 0.02), ("lse", 0.02)] {
            let f = fit_fresh(&app, template, &mesh, &case, json!({"fit": fit})).await;
            println!(
                "{name} {fit}: fit RMS {:.3}% of the diagonal, at rest {:.3}% ({:.1}x), rounds {}, matched {}",
                100.0 * f.rms / diag,
                100.0 * at_rest / diag,
                at_rest / f.rms,
                f.rounds,
                f.matched
            );
            assert!(f.rms < bound * diag, "{name} {fit}: RMS {}", f.rms);
            assert!(
                5.0 * f.rms <= at_rest,
                "{name} {fit}: {} vs {at_rest}",
                f.rms
            );
            assert_eq!((f.rounds, f.matched), (1, 6), "{name} {fit}");
            assert!(f.positions.iter().flatten().all(|c| c.is_finite()));
        }
    }
    app.stop().await;
}

// ---------------------------------------------------------------------------
// 3. Automatic correspondences.

async fn upload_spot(app: &TestApp) -> String {
    let t = upload(
        app,
        std::fs::read(data_path("meshes/spot.obj")).unwrap(),
        "model/obj",
        "spot",
    )
    .await;
    t["id"].as_str().unwrap().to_string()
}

/// Spot bent along its length (+z) by `bend_z` and moved by a similarity,
/// seen from the side (the yz plane), with `k` pairs spread along its outline.
fn bent_spot(mesh: &TriMesh, radius: f64, k: usize) -> SketchCase {
    let view = View::Plane(Plane::Yz);
    let truth = Similarity::new(1.2, [0.1, 0.2, -0.15], [0.1, -0.2, 0.3]);
    let bent: Vec<[f64; 3]> = mesh
        .positions
        .iter()
        .map(|&p| truth.apply(bend_z(p, radius)))
        .collect();
    let (strokes, points) = outline_strokes(mesh, &bent, &Frame::new(&view).unwrap());
    SketchCase {
        view,
        pairs: spread(&points, k),
        strokes,
        smoothing: None,
    }
}

/// With only 4 pairs, matching spot's silhouette to the strokes brings the
/// fit below 2% of the sketch diagonal for every method, and well below the
/// fit with the 4 pairs alone.
#[tokio::test]
async fn automatic_correspondences_fit_spot_from_four_pairs() {
    let app = spawn_app().await;
    let spot = upload_spot(&app).await;
    let mesh = template_mesh(&app, &spot).await;
    for radius in [2.0, 1.75] {
        let case = bent_spot(&mesh, radius, 4);
        let diag = case.library(mesh.vertex_count()).diagonal();
        for fit in ["gradient", "lse", "arap"] {
            let pairs_only = fit_fresh(&app, &spot, &mesh, &case, json!({"fit": fit})).await;
            let auto = fit_fresh(
                &app,
                &spot,
                &mesh,
                &case,
                json!({"fit": fit, "auto_correspond": true}),
            )
            .await;
            println!(
                "spot bent (radius {radius}) {fit}: 4 pairs {:.3}%, automatic {:.3}% of the diagonal ({} rounds, {} matched)",
                100.0 * pairs_only.rms / diag,
                100.0 * auto.rms / diag,
                auto.rounds,
                auto.matched
            );
            assert!(
                auto.rms < 0.02 * diag,
                "{fit} radius {radius}: {}",
                auto.rms
            );
            assert!(2.0 * auto.rms < pairs_only.rms, "{fit} radius {radius}");
            assert!(auto.rounds > 1 && auto.matched > 4, "{fit}");
        }
    }
    app.stop().await;
}

// ---------------------------------------------------------------------------
// 4. A sketch of the mesh as it is changes nothing.

/// The outline of the session's current mesh as strokes, with pins at 6
/// outline vertices at their own projections, smoothing off.
fn identity_case(mesh: &TriMesh, current: &[[f64; 3]], view: View) -> SketchCase {
    let (strokes, points) = outline_strokes(mesh, current, &Frame::new(&view).unwrap());
    SketchCase {
        view,
        pairs: spread(&points, 6),
        strokes,
        smoothing: no_smoothing(),
    }
}

/// A sketch equal to the projection of the current mesh, without alignment,
/// leaves the mesh where it is for `fit` none, lse and arap, on a fresh
/// session and (lse) on one its handles have deformed.
#[tokio::test]
async fn a_sketch_of_the_current_mesh_changes_nothing() {
    let app = spawn_app().await;
    let spot = upload_spot(&app).await;
    for (name, template, view) in [
        ("cylinder", "cylinder", View::Plane(Plane::Xy)),
        ("spot", spot.as_str(), View::Plane(Plane::Yz)),
    ] {
        let mesh = template_mesh(&app, template).await;
        let diag = diagonal(&mesh.positions);
        let case = identity_case(&mesh, &mesh.positions, view);
        for fit in ["none", "lse", "arap"] {
            let id = open(&app, template, "arap").await;
            let (_, v) = sketch_ok(
                &app,
                &id,
                "strokes",
                &case.body(json!({"align": false, "fit": fit})),
            )
            .await;
            let moved = max_diff(&positions(&v), &mesh.positions);
            println!(
                "{name} {fit}: largest displacement {:.2e} of the bbox diagonal, fit RMS {:.2e}",
                moved / diag,
                v["fit"]["rms"].as_f64().unwrap_or(f64::NAN)
            );
            assert!(moved <= 1e-9 * diag, "{name} {fit}: moved {moved}");
            assert!(v["fit"]["rms"].as_f64().unwrap() <= 1e-9 * diag);
        }
        // Deformed by handles first (lse), then sketched as it is.
        let id = open(&app, template, "lse").await;
        let (lo, hi) = deformd::mesh::trimesh::bbox(&mesh.positions);
        let long = if name == "spot" { 2 } else { 1 };
        let band = |f0: f64, f1: f64| -> Vec<u32> {
            (0..mesh.vertex_count() as u32)
                .filter(|&i| {
                    let x = (mesh.positions[i as usize][long] - lo[long]) / (hi[long] - lo[long]);
                    (f0..=f1).contains(&x)
                })
                .collect()
        };
        let (_, h) = app
            .move_ok(
                &id,
                &json!({"handles": [
                    {"vertices": band(0.0, 0.1), "translation": [0, 0, 0]},
                    {"vertices": band(0.9, 1.0), "translation": [0.05 * diag, 0.0, 0.0]},
                ]}),
            )
            .await;
        let current = positions(&h);
        let case = identity_case(&mesh, &current, view);
        let (_, v) = sketch_ok(
            &app,
            &id,
            "strokes",
            &case.body(json!({"align": false, "fit": "lse"})),
        )
        .await;
        let moved = max_diff(&positions(&v), &current);
        println!(
            "{name} lse after a handle move: largest displacement {:.2e} of the bbox diagonal",
            moved / diag
        );
        assert!(moved <= 1e-9 * diag, "{name}: moved {moved}");
    }
    app.stop().await;
}

// ---------------------------------------------------------------------------
// 5. Robustness to how the strokes are drawn.

/// xorshift64* with Box–Muller: a fixed sequence, so failures reproduce.
struct Rng(u64);

impl Rng {
    fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        let x = self.0.wrapping_mul(0x2545_f491_4f6c_dd1d);
        ((x >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }

    fn gauss(&mut self) -> f64 {
        let (u, v) = (self.uniform(), self.uniform());
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }
}

/// The stroke of `pairs`' points: the first of `strokes` that passes within
/// `tol` of the point.
fn restroke(pairs: &[PairSpec], strokes: &[Stroke], tol: f64) -> Vec<PairSpec> {
    pairs
        .iter()
        .map(|&(_, p, v)| {
            let s = strokes
                .iter()
                .position(|s| {
                    let n = s.points.len();
                    let segs = if s.closed { n } else { n - 1 };
                    (0..segs).any(|i| {
                        let (a, b) = (s.points[i], s.points[(i + 1) % n]);
                        let ab = [b[0] - a[0], b[1] - a[1]];
                        let t = (((p[0] - a[0]) * ab[0] + (p[1] - a[1]) * ab[1])
                            / (ab[0] * ab[0] + ab[1] * ab[1]))
                            .clamp(0.0, 1.0);
                        dist_2d(p, [a[0] + t * ab[0], a[1] + t * ab[1]]) <= tol
                    })
                })
                .expect("a stroke through the pair's point");
            (s, p, v)
        })
        .collect()
}

/// The variants of a clean one-stroke closed sketch: noisy, partial,
/// two overlapping strokes, double density.
fn variants(
    clean: &SketchCase,
    rest: &[[f64; 3]],
    outline: &[OutlineVertex],
) -> Vec<(&'static str, SketchCase)> {
    assert_eq!(clean.strokes.len(), 1, "one closed outline");
    let s = &clean.strokes[0];
    assert!(s.closed);
    let pts = &s.points;
    let n = pts.len();
    let diag = clean.library(rest.len()).diagonal();
    let with = |strokes: Vec<Stroke>, tol: f64| SketchCase {
        view: clean.view,
        pairs: restroke(&clean.pairs, &strokes, tol),
        strokes,
        smoothing: clean.smoothing,
    };
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
    let noisy = Stroke {
        points: pts
            .iter()
            .map(|p| {
                [
                    p[0] + 0.01 * diag * rng.gauss(),
                    p[1] + 0.01 * diag * rng.gauss(),
                ]
            })
            .collect(),
        closed: true,
    };
    let noisy_case = SketchCase {
        view: clean.view,
        pairs: clean.pairs.clone(),
        strokes: vec![noisy],
        smoothing: clean.smoothing,
    };
    // The long sides only (the caps left undrawn): maximal runs of outline
    // points away from the ends of the axis, as open strokes.
    let (y0, y1) = (0.04, 0.96);
    let keep: Vec<bool> = outline
        .iter()
        .map(|&(v, _, _)| (y0..=y1).contains(&rest[v as usize][1]))
        .collect();
    let start = (0..n).find(|&i| !keep[i]).expect("a cap point");
    let mut partial: Vec<Stroke> = Vec::new();
    let mut run: Vec<[f64; 2]> = Vec::new();
    for k in 1..=n {
        let i = (start + k) % n;
        if keep[i] {
            run.push(pts[i]);
        } else if run.len() >= 2 {
            partial.push(Stroke {
                points: std::mem::take(&mut run),
                closed: false,
            });
        } else {
            run.clear();
        }
    }
    if run.len() >= 2 {
        partial.push(Stroke {
            points: run,
            closed: false,
        });
    }
    let covered: usize = partial.iter().map(|s| s.points.len()).sum();
    assert!(
        partial.len() == 2 && covered < n * 9 / 10,
        "{} strokes, {covered} of {n}",
        partial.len()
    );
    // Two open strokes over the closed outline, overlapping by a fifth of it at both joins.
    let piece = |from: usize, len: usize| Stroke {
        points: (0..len).map(|k| pts[(from + k) % n]).collect(),
        closed: false,
    };
    let overlapping = vec![piece(0, 7 * n / 10), piece(n / 2, 7 * n / 10)];
    // Every segment split at its midpoint.
    let dense = Stroke {
        points: (0..n)
            .flat_map(|i| {
                let (a, b) = (pts[i], pts[(i + 1) % n]);
                [a, [(a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0]]
            })
            .collect(),
        closed: true,
    };
    vec![
        ("1% noise", noisy_case),
        ("partial", with(partial, 1e-12 * diag)),
        ("overlapping", with(overlapping, 1e-12 * diag)),
        ("double density", with(vec![dense], 1e-12 * diag)),
    ]
}

/// Smoothing for noisy strokes: 50 passes of the thesis' eq. 3.1.
fn strong_smoothing() -> Option<Smoothing> {
    Some(Smoothing {
        iterations: 50,
        ..Smoothing::LIGHT
    })
}

/// The bent cylinder's fit, drawn partially, in two overlapping strokes, at
/// double density (default smoothing) or with 1% noise (50 passes of
/// smoothing, for the noisy sketch and its clean twin alike: the default
/// light smoothing leaves the stroke normals at the pins tens of degrees
/// off, which the gradient method turns into rotations): measured against
/// the clean outline, each RMS stays within twice the clean RMS plus 0.2% of
/// the diagonal, for every method, with the 6 pairs alone and (but for the
/// partial sketch) with automatic correspondences.
#[tokio::test]
async fn fits_are_robust_to_how_strokes_are_drawn() {
    let app = spawn_app().await;
    let mesh = template_mesh(&app, "cylinder").await;
    let mut failed = Vec::new();
    for smoothing in [None, strong_smoothing()] {
        let (clean, outline) = bent_case(&mesh, smoothing);
        let sketch = clean.library(mesh.vertex_count());
        let (frame, samples, diag) = (sketch.frame, sketch.samples(), sketch.diagonal());
        let cases: Vec<_> = variants(&clean, &mesh.positions, &outline)
            .into_iter()
            .filter(|(what, _)| (*what == "1% noise") == smoothing.is_some())
            .collect();
        for (fit, auto) in ["gradient", "lse", "arap"]
            .into_iter()
            .flat_map(|f| [(f, false), (f, true)])
        {
            let body = json!({"fit": fit, "auto_correspond": auto});
            let fit = if auto {
                format!("{fit} auto")
            } else {
                fit.to_string()
            };
            let base = fit_fresh(&app, "cylinder", &mesh, &clean, body.clone())
                .await
                .rms;
            let bound = 2.0 * base + 0.002 * diag;
            // With automatic correspondences the clean sketch also fits the
            // caps, which a partial one leaves undrawn: no like for like.
            for (what, case) in cases.iter().filter(|(w, _)| !(auto && *w == "partial")) {
                let f = fit_fresh(&app, "cylinder", &mesh, case, body.clone()).await;
                let rms = rms_to(&mesh, &f.positions, &frame, &samples);
                println!(
                    "cylinder {fit} {what}: RMS to the clean outline {:.3}% of the diagonal (clean {:.3}%, bound {:.3}%; its own fit.rms {:.3}%)",
                    100.0 * rms / diag,
                    100.0 * base / diag,
                    100.0 * bound / diag,
                    100.0 * f.rms / diag
                );
                if rms > bound {
                    failed.push(format!("{fit} {what}: {rms} > {bound}"));
                }
            }
        }
    }
    app.stop().await;
    assert!(failed.is_empty(), "{failed:#?}");
}

// ---------------------------------------------------------------------------
// 6. State: persistence, conditional requests, factorization reuse.

/// Back-side vertices of the cylinder (rest z < −0.2) around two heights
/// between the pins: far from every pinned outline vertex (x = ±r, z = 0).
fn back_vertices(rest: &[[f64; 3]]) -> Vec<u32> {
    (0..rest.len() as u32)
        .filter(|&i| {
            let p = rest[i as usize];
            p[2] < -0.2 && p[0].abs() < 0.1 && [0.25, 0.75].iter().any(|y| (p[1] - y).abs() < 0.03)
        })
        .collect()
}

/// A handle holding `vertices` at `positions` moved by `delta`.
fn nudge(vertices: &[u32], positions: &[[f64; 3]], delta: [f64; 3]) -> Value {
    let targets: Vec<[f64; 3]> = vertices
        .iter()
        .map(|&i| {
            let p = positions[i as usize];
            [p[0] + delta[0], p[1] + delta[1], p[2] + delta[2]]
        })
        .collect();
    json!({"handles": [{"name": "back", "vertices": vertices, "positions": targets}]})
}

/// Largest move of the pinned vertices' projections from `before` to `after`.
fn pins_moved(case: &SketchCase, before: &[[f64; 3]], after: &[[f64; 3]]) -> f64 {
    let frame = Frame::new(&case.view).unwrap();
    case.pairs
        .iter()
        .map(|&(_, _, v)| {
            dist_2d(
                frame.project(before[v as usize]),
                frame.project(after[v as usize]),
            )
        })
        .fold(0.0, f64::max)
}

/// Largest distance of hard-handled vertices from their targets.
fn handle_error(handles: &Value, p: &[[f64; 3]]) -> f64 {
    let h = &handles["handles"][0];
    let vs = h["vertices"].as_array().unwrap();
    let ts = positions(&json!({"positions": h["positions"]}));
    vs.iter()
        .zip(&ts)
        .map(|(v, t)| max_diff(&[p[v.as_u64().unwrap() as usize]], &[*t]))
        .fold(0.0, f64::max)
}

async fn get_value(c: &reqwest::Client, url: &str) -> Value {
    let r = c.get(url).send().await.expect("GET");
    assert_eq!(r.status(), 200, "{url}");
    r.json().await.expect("json")
}

/// The sketch constraints and the alignment of a `/strokes` survive a
/// `kill -9` of the binary: the same positions, the same summary, and a
/// handle moved far from the fitted contour leaves it in place.
#[test]
fn sketch_constraints_and_alignment_survive_sigkill() {
    let dir = TempDir::new("sketch-sigkill");
    let mesh = templates_cylinder();
    let case = bent_case(&mesh, no_smoothing()).0;
    let rt = tokio::runtime::Runtime::new().unwrap();
    let c = reqwest::Client::new();
    let (mut child, url) = start(deformd(dir.path()));
    let (id, fitted, summary) = rt.block_on(async {
        wait_ready(&c, &url).await;
        let s: Value = c
            .post(format!("{url}/v1/sessions"))
            .json(&json!({"template": "cylinder", "method": "gradient"}))
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        let id = s["id"].as_str().unwrap().to_string();
        let r = c
            .post(format!("{url}/v1/sessions/{id}/strokes?format=json"))
            .json(&case.body(json!({})))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 200);
        let v: Value = r.json().await.unwrap();
        let summary = get_value(&c, &format!("{url}/v1/sessions/{id}")).await;
        assert_eq!(
            (
                summary["strokes"].as_u64(),
                summary["correspondences"].as_u64()
            ),
            (Some(1), Some(6))
        );
        assert_ne!(
            summary["alignment"],
            json!([1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1])
        );
        (id, positions(&v), summary)
    });
    child.kill().unwrap(); // SIGKILL: no drain, no flush
    child.wait().unwrap();

    let (mut child, url) = start(deformd(dir.path()));
    rt.block_on(async {
        wait_ready(&c, &url).await;
        let again = get_value(&c, &format!("{url}/v1/sessions/{id}")).await;
        assert_eq!(again, summary, "the summary survives");
        let m = get_value(&c, &format!("{url}/v1/sessions/{id}/mesh?format=json")).await;
        assert_eq!(m["revision"], 1);
        assert_eq!(positions(&m), fitted, "the positions survive exactly");
        // A handle far from the contour moves slightly: the contour stays.
        let back = back_vertices(&mesh.positions);
        assert!(back.len() >= 4, "{back:?}");
        let delta = [0.0, 0.0, -0.01];
        let handles = nudge(&back, &fitted, delta);
        let r = c
            .put(format!("{url}/v1/sessions/{id}/handles?format=json"))
            .json(&handles)
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 200);
        let v: Value = r.json().await.unwrap();
        let p = positions(&v);
        let moved = pins_moved(&case, &fitted, &p);
        let sketch = case.library(mesh.vertex_count());
        let rms = rms_of(&mesh, &p, &sketch);
        println!(
            "after the restart: pins' projections moved {:.3}% of the diagonal for a handle move of 1e-2; handle error {:.1e}; fit RMS {:.3}%",
            100.0 * moved / sketch.diagonal(),
            handle_error(&handles, &p),
            100.0 * rms / sketch.diagonal()
        );
        assert!(handle_error(&handles, &p) < 1e-9);
        assert!(moved < 0.002 * sketch.diagonal(), "the pins moved {moved}");
        assert!(rms < 0.01 * sketch.diagonal(), "the fit holds: {rms}");
    });
    child.kill().unwrap();
    child.wait().unwrap();
}

fn templates_cylinder() -> TriMesh {
    deformd::mesh::templates::builtin("cylinder").expect("the built-in cylinder")
}

/// Conditional requests, factorization reuse, and the two constraint sets
/// (`PUT /handles`, `/strokes`) each replacing only its own, both holding in
/// one solve, also after a graceful restart; an empty stroke list clears the
/// sketch's.
#[tokio::test]
async fn sketch_and_handle_constraints_hold_together() {
    let dir = TempDir::new("sketch-state");
    let app = spawn_in(dir.path(), |_| {}).await;
    let mesh = template_mesh(&app, "cylinder").await;
    let case = bent_case(&mesh, no_smoothing()).0;
    let sketch = case.library(mesh.vertex_count());
    let diag = sketch.diagonal();
    let id = open(&app, "cylinder", "gradient").await;
    let (a, v) = sketch_ok(&app, &id, "strokes", &case.body(json!({}))).await;
    assert_eq!(v["revision"], 1);
    assert_eq!(v["refactorized"], true);
    assert!(a.header("server-timing").contains("factorize;dur="));
    let fitted = positions(&v);

    // A stale If-Match changes nothing.
    for (op, body) in [
        ("align", case.body(json!({}))),
        ("strokes", case.body(json!({"align": false}))),
    ] {
        let r = send(&app, &id, op, &body, "application/json", Some("\"0\"")).await;
        assert_eq!(r.status, 412, "{op}");
        assert_eq!(r.json()["field"], "If-Match");
        assert!(r.json()["type"]
            .as_str()
            .unwrap()
            .ends_with("/stale-revision"));
        assert_eq!(
            app.state(&id).await,
            (1, fitted.clone()),
            "{op} changed the session"
        );
    }
    // The current revision is accepted.
    let again = case.body(json!({"align": false}));
    let r = send(
        &app,
        &id,
        "strokes",
        &again,
        "application/json",
        Some("\"1\""),
    )
    .await;
    assert_eq!(r.status, 200);
    // The same correspondence set again: the factorization is reused.
    let v = r.json();
    assert_eq!(v["refactorized"], false, "same pairs, same system");
    assert!(
        !r.header("server-timing").contains("factorize"),
        "{}",
        r.header("server-timing")
    );
    assert!(
        max_diff(&positions(&v), &fitted) < 1e-9 * diag,
        "same sketch, same fit"
    );

    // PUT /handles keeps the strokes: the contour holds while a far handle moves.
    let back = back_vertices(&mesh.positions);
    let handles = nudge(&back, &fitted, [0.0, 0.0, -0.01]);
    let (_, h) = app.move_ok(&id, &handles).await;
    let p = positions(&h);
    let (_, sum) = app.get_json(&format!("/v1/sessions/{id}")).await;
    assert_eq!(
        (sum["strokes"].as_u64(), sum["correspondences"].as_u64()),
        (Some(1), Some(6))
    );
    let moved = pins_moved(&case, &fitted, &p);
    println!(
        "PUT /handles: pins' projections moved {:.3}% of the diagonal for a handle move of 1e-2",
        100.0 * moved / diag
    );
    assert!(handle_error(&handles, &p) < 1e-9);
    assert!(moved < 0.002 * diag, "the pins moved {moved}");
    // Both constraint sets survive a graceful restart.
    app.stop().await;
    let app = spawn_in(dir.path(), |_| {}).await;
    assert_eq!(app.get_json(&format!("/v1/sessions/{id}")).await.1, sum);
    assert_eq!(app.state(&id).await, (3, p.clone()));
    // /strokes keeps the handles: both hold in the fit.
    let (_, s) = sketch_ok(&app, &id, "strokes", &again).await;
    let q = positions(&s);
    let (_, sum) = app.get_json(&format!("/v1/sessions/{id}")).await;
    assert_eq!(sum["handles"].as_array().map(Vec::len), Some(1), "{sum}");
    assert!(
        handle_error(&handles, &q) < 1e-9,
        "the handle holds in the fit"
    );
    assert!(
        pins_moved(&case, &p, &q) < 1e-9 * diag,
        "the same constraints, the same answer"
    );
    let rms = rms_of(&mesh, &q, &sketch);
    assert!(rms < 0.01 * diag, "the fit holds with the handle: {rms}");

    // No strokes: the sketch constraints are cleared, the handles solved alone,
    // as on a twin session with the same alignment and handles and no sketch.
    let (_, cleared) = sketch_ok(
        &app,
        &id,
        "strokes",
        &json!({"strokes": [], "align": false}),
    )
    .await;
    assert_eq!(cleared["fit"]["matched"], 0);
    let (_, sum) = app.get_json(&format!("/v1/sessions/{id}")).await;
    assert_eq!(
        (sum["strokes"].as_u64(), sum["correspondences"].as_u64()),
        (Some(0), Some(0))
    );
    assert_eq!(sum["handles"].as_array().map(Vec::len), Some(1));
    let twin = open(&app, "cylinder", "gradient").await;
    sketch_ok(&app, &twin, "align", &case.body(json!({}))).await;
    let (_, tsum) = app.get_json(&format!("/v1/sessions/{twin}")).await;
    assert_eq!(tsum["alignment"], sum["alignment"], "the same alignment");
    let (_, t) = app.move_ok(&twin, &handles).await;
    let gap = max_diff(&positions(&cleared), &positions(&t));
    let off = pins_moved(&case, &fitted, &positions(&cleared));
    println!(
        "cleared: {gap:.2e} from the twin without a sketch; pins' projections moved {:.3}% of the diagonal from the fit",
        100.0 * off / diag
    );
    assert!(gap < 1e-9 * diag, "cleared vs twin: {gap}");
    assert!(
        off > 0.01 * diag,
        "without the sketch the contour no longer holds: {off}"
    );
    app.stop().await;
}

// ---------------------------------------------------------------------------
// 7. Refusals.

/// Every refusal of a sketch is a 422 naming the field at fault, on `/align`
/// and `/strokes` alike, and leaves the session as it was.
#[tokio::test]
async fn sketch_refusals_name_their_field_and_change_nothing() {
    let app = spawn_app().await;
    let mesh = template_mesh(&app, "cylinder").await;
    let n = mesh.vertex_count();
    let case = bent_case(&mesh, no_smoothing()).0;
    let id = open(&app, "cylinder", "arap").await;
    // A session with something to lose: aligned and fitted.
    sketch_ok(&app, &id, "strokes", &case.body(json!({}))).await;
    let before = app.state(&id).await;
    let (_, summary) = app.get_json(&format!("/v1/sessions/{id}")).await;

    let good = case.body(json!({}));
    let edit = |f: &dyn Fn(&mut Value)| {
        let mut b = good.clone();
        f(&mut b);
        b
    };
    let square = json!([[0, 0], [1, 0], [1, 1], [0, 1]]);
    let cases: Vec<(Value, &str, &str)> = vec![
        (
            edit(&|b| b["strokes"][0]["points"][1] = json!([0.1, 0.2, 0.3])),
            "/strokes/0/points/1",
            "invalid-type",
        ),
        (
            edit(&|b| b["correspondences"][0]["stroke"] = json!(1)),
            "/correspondences/0/stroke",
            "index-out-of-range",
        ),
        (
            edit(&|b| b["correspondences"][1]["vertex"] = json!(n)),
            "/correspondences/1/vertex",
            "index-out-of-range",
        ),
        (
            edit(&|b| b["strokes"][0] = json!({"points": [[0.3, 0.4], [0.3, 0.4], [0.3, 0.4]]})),
            "/strokes/0/points",
            "invalid-stroke",
        ),
        (
            edit(&|b| {
                b["correspondences"] = json!([
                    {"stroke": 0, "point": [0, 0], "vertex": 0},
                    {"stroke": 0, "point": [1, 0], "vertex": 1},
                    {"stroke": 0, "point": [1, 1], "vertex": 2},
                ]);
                b["strokes"] = json!([{"points": square, "closed": true}]);
            }),
            "/correspondences",
            "too-few-correspondences",
        ),
        (
            edit(
                &|b| b["view"] = json!({"type": "orthographic", "eye": [0, 0, 2], "target": [0, 0, 0], "up": [0, 0, 1]}),
            ),
            "/view",
            "invalid-view",
        ),
        (
            edit(
                &|b| b["view"] = json!({"type": "orthographic", "eye": [1, 2, 3], "target": [1, 2, 3], "up": [0, 1, 0]}),
            ),
            "/view",
            "invalid-view",
        ),
    ];
    let mut checked = 0;
    for op in ["align", "strokes"] {
        for (body, field, kind) in &cases {
            let r = send(&app, &id, op, body, "application/json", None).await;
            let v = r.json();
            assert_eq!(r.status, 422, "{op} {field}: {v}");
            assert_eq!(r.header("content-type"), "application/problem+json");
            assert_eq!(v["field"], *field, "{op}: {v}");
            assert!(
                v["type"].as_str().unwrap().ends_with(&format!("/{kind}")),
                "{op} {field}: {v}"
            );
            assert_eq!(
                app.state(&id).await,
                before,
                "{op} {field} changed the session"
            );
            checked += 1;
        }
        // Non-finite numbers (too large for an f64) in a point, the view
        // and a weight: a placeholder number in the body is replaced in its text.
        let raw = |f: &dyn Fn(&mut Value), literal: &str| {
            let text = serde_json::to_string(&edit(f)).unwrap();
            assert_eq!(text.matches("987654321123").count(), 1);
            text.replace("987654321123", literal)
        };
        for (raw, field) in [
            (
                raw(
                    &|b| b["strokes"][0]["points"][0][0] = json!(987_654_321_123u64),
                    "1e999",
                ),
                "/strokes/0/points/0/0",
            ),
            (
                raw(
                    &|b| b["view"] = json!({"type": "orthographic", "eye": [0, 0, 2], "target": [0, 0, 0], "up": [0, 987_654_321_123u64, 0]}),
                    "-1e999",
                ),
                "/view/up/1",
            ),
            (
                raw(&|b| b["alpha"] = json!(987_654_321_123u64), "1e999"),
                "/alpha",
            ),
        ] {
            let r = app
                .client
                .post(app.at(&format!("/v1/sessions/{id}/{op}")))
                .header("content-type", "application/json")
                .body(raw.clone())
                .send()
                .await
                .unwrap();
            let v = problem(r, 422, "non-finite").await;
            assert_eq!(v["field"], field, "{op}: {v}");
            assert_eq!(
                app.state(&id).await,
                before,
                "{op} {field} changed the session"
            );
            checked += 1;
        }
    }
    let (_, after) = app.get_json(&format!("/v1/sessions/{id}")).await;
    assert_eq!(after, summary, "no refusal changed the session");
    println!("{checked} refusals, each naming its field, none changing the session");
    app.stop().await;
}

/// A request that factorizes in any round of its fit says so: an automatic
/// fit whose only accepted solve reused the factorization (the sketch of
/// the mesh as it is, with the same pins) still factorized for the round of
/// automatic pairs it then rejected.
#[tokio::test]
async fn every_factorization_of_a_fit_is_reported() {
    let app = spawn_app().await;
    let mesh = template_mesh(&app, "cylinder").await;
    let case = identity_case(&mesh, &mesh.positions, View::Plane(Plane::Xy));
    let id = open(&app, "cylinder", "arap").await;
    let body = case.body(json!({"align": false, "fit": "arap"}));
    let (a, v) = sketch_ok(&app, &id, "strokes", &body).await;
    assert_eq!(v["refactorized"], true);
    assert!(a.header("server-timing").contains("factorize;dur="));
    let mut auto = body.clone();
    auto["auto_correspond"] = json!(true);
    let (a, v) = sketch_ok(&app, &id, "strokes", &auto).await;
    let rounds = v["fit"]["rounds"].as_u64().unwrap();
    println!(
        "automatic fit of the mesh as it is: {rounds} rounds, refactorized {}, Server-Timing {}",
        v["refactorized"],
        a.header("server-timing")
    );
    assert!(rounds >= 2, "the automatic pairs were solved for");
    assert_eq!(v["refactorized"], true, "the automatic round factorized");
    assert!(a.header("server-timing").contains("factorize;dur="));
    assert!(v["timings_ms"]["factorize"].as_f64().unwrap() > 0.0);
    app.stop().await;
}
