//! End-to-end asset fidelity through the running service: every Khronos
//! sample in tests/data/gltf (both the `.gltf` and the `.glb` form; see
//! tests/data/gltf/SOURCES.md) is uploaded over HTTP, fetched back as a
//! template, deformed by an `arap` session and fetched as GLB, `.gltf` and
//! JSON. The answers are
//! read with the `gltf` crate and compared with the upload (structure,
//! subtrees, accessor data, node-local positions, seams, bounds), and run
//! through the Khronos glTF-Validator and three.js's GLTFLoader in one batch
//! per client. OBJ (spot.obj, a textured cube with `v/vt/vn`) and OFF uploads
//! get the same treatment in the formats they have.
//!
//! The two client tests (`*_clients_accept_*`) need the Node clients and are
//! `#[ignore]`d: `cargo test` reports them as ignored; after `npm ci` in
//! tests/clients, `cargo test --test http_assets -- --ignored` runs them
//! (`.ci/run` does). Each produces its files through the same checks as its
//! default-suite twin. Under `CI=true`, `node_clients_are_installed_under_ci`
//! fails when the clients are absent (tests/assets/mod.rs).
//!
//! Set `DEFORMD_ASSET_TABLE=1` to print the per-asset figures (counts,
//! validator and three.js results) on stderr.

mod common;

use std::collections::{BTreeMap, BTreeSet, HashMap};

use base64::Engine;
use common::*;
use nalgebra::{Matrix4, Quaternion, Translation3, UnitQuaternion, Vector3, Vector4};
use serde_json::{json, Value};

mod assets;
use assets::*;

/// Hard constraints hold to this (docs/http.md: hard handles are exact).
const HARD: f64 = 1e-9;

// ---------------------------------------------------------------------------
// Reading glTF with the `gltf` crate
// ---------------------------------------------------------------------------

/// A parsed glTF file: the JSON tree, the `gltf` crate's validated document
/// and every buffer's bytes (GLB BIN chunk or base64 data URI).
struct Doc {
    json: Value,
    gltf: gltf::Document,
    buffers: Vec<Vec<u8>>,
}

fn parse(bytes: &[u8], what: &str) -> Doc {
    let g = gltf::Gltf::from_slice(bytes)
        .unwrap_or_else(|e| panic!("{what}: the gltf crate refuses it: {e}"));
    let json: Value = if bytes.starts_with(b"glTF") {
        let glb = gltf::binary::Glb::from_slice(bytes).expect("GLB");
        serde_json::from_slice(&glb.json).expect("GLB JSON chunk")
    } else {
        serde_json::from_slice(bytes).expect("glTF JSON")
    };
    let buffers = g
        .buffers()
        .map(|b| match b.source() {
            gltf::buffer::Source::Bin => g.blob.clone().expect("BIN chunk"),
            gltf::buffer::Source::Uri(u) => decode_data_uri(u).1,
        })
        .collect();
    Doc {
        json,
        gltf: g.document,
        buffers,
    }
}

/// (media type, bytes) of a base64 data URI.
fn decode_data_uri(uri: &str) -> (String, Vec<u8>) {
    let (head, b64) = uri
        .split_once(";base64,")
        .unwrap_or_else(|| panic!("not a base64 data URI: {}", &uri[..uri.len().min(40)]));
    let mime = head.strip_prefix("data:").unwrap_or("").to_string();
    let bytes = base64::engine::general_purpose::STANDARD
        .decode(b64)
        .expect("base64");
    (mime, bytes)
}

/// Decoded values of an accessor (dense part, then sparse substitutions;
/// normalized integers mapped to [-1, 1] / [0, 1]), #count × components.
fn decode(acc: &gltf::Accessor, buffers: &[Vec<u8>]) -> Vec<f64> {
    use gltf::accessor::DataType;
    let n = acc.dimensions().multiplicity();
    let dt = acc.data_type();
    let comp = dt.size();
    let elem = n * comp;
    let read = |buf: &[u8], at: usize| -> f64 {
        let b = &buf[at..at + comp];
        match dt {
            DataType::I8 => b[0] as i8 as f64,
            DataType::U8 => b[0] as f64,
            DataType::I16 => i16::from_le_bytes([b[0], b[1]]) as f64,
            DataType::U16 => u16::from_le_bytes([b[0], b[1]]) as f64,
            DataType::U32 => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            DataType::F32 => f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
        }
    };
    let mut out = vec![0.0; acc.count() * n];
    if let Some(view) = acc.view() {
        let buf = &buffers[view.buffer().index()];
        let stride = view.stride().unwrap_or(elem);
        let base = view.offset() + acc.offset();
        for i in 0..acc.count() {
            for c in 0..n {
                out[i * n + c] = read(buf, base + i * stride + c * comp);
            }
        }
    }
    if let Some(sp) = acc.sparse() {
        let iv = sp.indices();
        let ib = &buffers[iv.view().buffer().index()];
        let ioff = iv.view().offset() + iv.offset();
        let vv = sp.values();
        let vb = &buffers[vv.view().buffer().index()];
        let voff = vv.view().offset() + vv.offset();
        for j in 0..sp.count() {
            let idx = match iv.index_type() {
                gltf::accessor::sparse::IndexType::U8 => ib[ioff + j] as usize,
                gltf::accessor::sparse::IndexType::U16 => {
                    u16::from_le_bytes([ib[ioff + 2 * j], ib[ioff + 2 * j + 1]]) as usize
                }
                gltf::accessor::sparse::IndexType::U32 => {
                    let b = &ib[ioff + 4 * j..ioff + 4 * j + 4];
                    u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize
                }
            };
            for c in 0..n {
                out[idx * n + c] = read(vb, voff + j * elem + c * comp);
            }
        }
    }
    if acc.normalized() {
        let scale = match dt {
            DataType::I8 => 127.0,
            DataType::U8 => 255.0,
            DataType::I16 => 32767.0,
            DataType::U16 => 65535.0,
            _ => 1.0,
        };
        for v in &mut out {
            *v = (*v / scale).max(-1.0);
        }
    }
    out
}

/// A node's local matrix from its JSON (`matrix`, or T × R × S), in f64.
fn local_matrix(node: &Value) -> Matrix4<f64> {
    let nums = |k: &str, d: &[f64]| -> Vec<f64> {
        node.get(k)
            .and_then(Value::as_array)
            .map(|a| a.iter().map(|x| x.as_f64().expect("number")).collect())
            .unwrap_or_else(|| d.to_vec())
    };
    if node.get("matrix").is_some() {
        return Matrix4::from_column_slice(&nums("matrix", &[]));
    }
    let t = nums("translation", &[0.0; 3]);
    let r = nums("rotation", &[0.0, 0.0, 0.0, 1.0]);
    let s = nums("scale", &[1.0; 3]);
    let q = UnitQuaternion::from_quaternion(Quaternion::new(r[3], r[0], r[1], r[2]));
    Translation3::new(t[0], t[1], t[2]).to_homogeneous()
        * q.to_homogeneous()
        * Matrix4::new_nonuniform_scaling(&Vector3::new(s[0], s[1], s[2]))
}

/// One primitive drawn by one node of the default scene (depth first, in
/// document order), as stored: node-local data decoded by the `gltf` crate.
#[derive(Debug, Clone)]
struct Drawn {
    node: usize,
    mesh: usize,
    prim: usize,
    world: Matrix4<f64>,
    positions: Vec<[f32; 3]>,
    /// POSITION accessor `min`/`max` (as f32), if given.
    bounds: Option<([f32; 3], [f32; 3])>,
    normals: Option<Vec<[f32; 3]>>,
    indices: Option<Vec<u32>>,
    texcoords: Option<Vec<[f32; 2]>>,
    joints: Option<Vec<[u16; 4]>>,
    weights: Option<Vec<[f32; 4]>>,
    /// Every attribute but POSITION / NORMAL / TANGENT, decoded generically.
    others: BTreeMap<String, Vec<f64>>,
    tangent: bool,
}

fn f32x3(v: &Value) -> Option<[f32; 3]> {
    let a = v.as_array()?;
    if a.len() != 3 {
        return None;
    }
    Some([
        a[0].as_f64()? as f32,
        a[1].as_f64()? as f32,
        a[2].as_f64()? as f32,
    ])
}

fn drawn(doc: &Doc) -> Vec<Drawn> {
    let scene = doc.json["scene"].as_u64().unwrap_or(0) as usize;
    let roots: Vec<usize> = doc.json["scenes"][scene]["nodes"]
        .as_array()
        .expect("scene nodes")
        .iter()
        .map(|n| n.as_u64().expect("node index") as usize)
        .collect();
    let mut out = Vec::new();
    for r in roots {
        visit(doc, r, Matrix4::identity(), &mut out);
    }
    out
}

fn visit(doc: &Doc, node: usize, parent: Matrix4<f64>, out: &mut Vec<Drawn>) {
    let nj = &doc.json["nodes"][node];
    let world = parent * local_matrix(nj);
    if let Some(m) = nj["mesh"].as_u64() {
        let mesh = doc.gltf.meshes().nth(m as usize).expect("mesh");
        for prim in mesh.primitives() {
            let r = prim.reader(|b| Some(&doc.buffers[b.index()][..]));
            let positions: Vec<[f32; 3]> = r.read_positions().expect("POSITION").collect();
            let pos_acc = prim.get(&gltf::Semantic::Positions).expect("POSITION");
            let bounds = match (pos_acc.min(), pos_acc.max()) {
                (Some(lo), Some(hi)) => Some((f32x3(&lo).expect("min"), f32x3(&hi).expect("max"))),
                _ => None,
            };
            let mut others = BTreeMap::new();
            let mut tangent = false;
            for (sem, acc) in prim.attributes() {
                match sem {
                    gltf::Semantic::Positions | gltf::Semantic::Normals => {}
                    gltf::Semantic::Tangents => tangent = true,
                    s => {
                        others.insert(s.to_string(), decode(&acc, &doc.buffers));
                    }
                }
            }
            out.push(Drawn {
                node,
                mesh: m as usize,
                prim: prim.index(),
                world,
                positions,
                bounds,
                normals: r.read_normals().map(|i| i.collect()),
                indices: r.read_indices().map(|i| i.into_u32().collect()),
                texcoords: r.read_tex_coords(0).map(|i| i.into_f32().collect()),
                joints: r.read_joints(0).map(|i| i.into_u16().collect()),
                weights: r.read_weights(0).map(|i| i.into_f32().collect()),
                others,
                tangent,
            });
        }
    }
    for c in nj["children"].as_array().into_iter().flatten() {
        visit(doc, c.as_u64().expect("child") as usize, world, out);
    }
}

fn to_world(m: &Matrix4<f64>, p: &[f32; 3]) -> [f64; 3] {
    let v = m * Vector4::new(p[0] as f64, p[1] as f64, p[2] as f64, 1.0);
    [v[0], v[1], v[2]]
}

fn dist(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

fn diagonal(p: &[[f64; 3]]) -> f64 {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for q in p {
        for k in 0..3 {
            lo[k] = lo[k].min(q[k]);
            hi[k] = hi[k].max(q[k]);
        }
    }
    dist(&lo, &hi)
}

/// Bit key of an f32 position (-0.0 == 0.0, as the importer's weld).
fn key(p: &[f32; 3]) -> [u32; 3] {
    p.map(|c| if c == 0.0 { 0 } else { c.to_bits() })
}

/// The encoded images of a document: (JSON without its storage fields,
/// media type, bytes), so a move from data URI to bufferView is no change.
fn images(doc: &Doc) -> Vec<(Value, String, Vec<u8>)> {
    doc.json["images"]
        .as_array()
        .into_iter()
        .flatten()
        .map(|img| {
            let mut meta = img.clone();
            let o = meta.as_object_mut().expect("image object");
            o.remove("uri");
            o.remove("bufferView");
            o.remove("mimeType");
            let (mime, bytes) = if let Some(uri) = img["uri"].as_str() {
                let (m, b) = decode_data_uri(uri);
                (img["mimeType"].as_str().map(str::to_string).unwrap_or(m), b)
            } else {
                let v = img["bufferView"].as_u64().expect("image bufferView") as usize;
                let view = doc.gltf.views().nth(v).expect("view");
                let buf = &doc.buffers[view.buffer().index()];
                (
                    img["mimeType"].as_str().expect("mimeType").to_string(),
                    buf[view.offset()..view.offset() + view.length()].to_vec(),
                )
            };
            (meta, mime, bytes)
        })
        .collect()
}

// ---------------------------------------------------------------------------
// Comparing an answer with the upload
// ---------------------------------------------------------------------------

/// A seam group's key: world matrix bits and local position bits.
type SeamKey = (Vec<u64>, [u32; 3]);

/// What an upload is compared against: its document, drawn primitives, the
/// solver vertices each glTF vertex is at rest (several only where distinct
/// solver vertices coincide, as SimpleMeshes' instances do at (1, 0, 0)),
/// and the seam groups (glTF vertices at one local position under one world
/// matrix: split copies of one solver vertex).
struct Upload {
    doc: Doc,
    drawn: Vec<Drawn>,
    candidates: Vec<Vec<Vec<u32>>>,
    seams: Vec<Vec<(usize, usize)>>,
    tol: f64,
}

impl Upload {
    fn new(name: &str, bytes: &[u8], rest: Vec<[f64; 3]>) -> Upload {
        let doc = parse(bytes, name);
        let drawn = drawn(&doc);
        let diag = diagonal(&rest);
        let tol = 1e-5 * diag.max(1e-30);
        // Solver vertices sorted by x, for a range search per glTF vertex.
        let mut by_x: Vec<u32> = (0..rest.len() as u32).collect();
        by_x.sort_by(|&a, &b| rest[a as usize][0].total_cmp(&rest[b as usize][0]));
        let xs: Vec<f64> = by_x.iter().map(|&i| rest[i as usize][0]).collect();
        let mut candidates = Vec::new();
        let mut used = vec![false; rest.len()];
        for d in &drawn {
            let per: Vec<Vec<u32>> = d
                .positions
                .iter()
                .map(|p| {
                    let w = to_world(&d.world, p);
                    let start = xs.partition_point(|&x| x < w[0] - tol);
                    let c: Vec<u32> = by_x[start..]
                        .iter()
                        .take_while(|&&i| rest[i as usize][0] <= w[0] + tol)
                        .copied()
                        .filter(|&i| dist(&rest[i as usize], &w) <= tol)
                        .collect();
                    assert!(
                        !c.is_empty(),
                        "{name}: glTF vertex at world {w:?} has no solver vertex"
                    );
                    for &i in &c {
                        used[i as usize] = true;
                    }
                    c
                })
                .collect();
            candidates.push(per);
        }
        assert!(
            used.iter().all(|&u| u),
            "{name}: a solver vertex is at no glTF vertex"
        );
        let mut groups: HashMap<SeamKey, Vec<(usize, usize)>> = HashMap::new();
        for (di, d) in drawn.iter().enumerate() {
            let m: Vec<u64> = d.world.as_slice().iter().map(|x| x.to_bits()).collect();
            for (k, p) in d.positions.iter().enumerate() {
                groups.entry((m.clone(), key(p))).or_default().push((di, k));
            }
        }
        let seams = groups.into_values().filter(|g| g.len() > 1).collect();
        Upload {
            doc,
            drawn,
            candidates,
            seams,
            tol,
        }
    }

    /// glTF vertices as stored (POSITION counts over the meshes' primitives).
    fn stored_vertices(&self) -> usize {
        self.doc
            .gltf
            .meshes()
            .flat_map(|m| m.primitives())
            .map(|p| p.get(&gltf::Semantic::Positions).expect("POSITION").count())
            .sum()
    }

    fn seam_copies(&self) -> usize {
        self.seams.iter().map(|g| g.len() - 1).sum()
    }
}

/// Attribute semantics other than POSITION / NORMAL / TANGENT of a mesh JSON
/// primitive, with the rest of the primitive (accessor indices removed).
fn primitive_shape(p: &Value) -> (Value, BTreeSet<String>) {
    let mut v = p.clone();
    let o = v.as_object_mut().expect("primitive");
    let attrs: BTreeSet<String> = o
        .remove("attributes")
        .and_then(|a| a.as_object().map(|a| a.keys().cloned().collect()))
        .unwrap_or_default();
    o.remove("indices");
    let attrs = attrs
        .into_iter()
        .filter(|s| !["POSITION", "NORMAL", "TANGENT"].contains(&s.as_str()))
        .collect();
    (v, attrs)
}

/// Document-level fidelity of `out` (an answer or a template GET) to the
/// upload: untouched subtrees, images by content, nodes, meshes (a copy per
/// further instance of an instanced mesh, as gltf_export.rs documents),
/// skin and animation accessor data.
fn check_document(up: &Upload, out: &Doc, what: &str) {
    let (ji, jo) = (&up.doc.json, &out.json);
    for k in [
        "materials",
        "textures",
        "samplers",
        "skins",
        "animations",
        "cameras",
        "scenes",
        "scene",
        "asset",
        "extensionsUsed",
        "extensionsRequired",
        "extras",
    ] {
        assert_eq!(ji.get(k), jo.get(k), "{what}: `{k}` changed");
    }
    assert_eq!(images(&up.doc), images(out), "{what}: images changed");

    // Nodes: everything but `mesh` identical; mesh indices map the original
    // meshes to themselves (first instance) or to fresh copies.
    let ni = ji["nodes"].as_array().expect("nodes");
    let no = jo["nodes"].as_array().expect("nodes");
    assert_eq!(ni.len(), no.len(), "{what}: node count");
    let strip = |n: &Value| {
        let mut n = n.clone();
        n.as_object_mut().expect("node").remove("mesh");
        n
    };
    let meshes_in = ji["meshes"].as_array().expect("meshes").len();
    let mut instances: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
    for (a, b) in ni.iter().zip(no) {
        assert_eq!(strip(a), strip(b), "{what}: node changed");
        match (a["mesh"].as_u64(), b["mesh"].as_u64()) {
            (None, None) => {}
            (Some(m), Some(m2)) => instances.entry(m as usize).or_default().push(m2 as usize),
            _ => panic!("{what}: a node gained or lost its mesh"),
        }
    }
    let mut copies = 0;
    let mut seen = BTreeSet::new();
    for (m, outs) in &instances {
        assert_eq!(
            outs.iter().filter(|&&o| o == *m).count(),
            1,
            "{what}: mesh {m} is kept by exactly one of its nodes: {outs:?}"
        );
        for &o in outs {
            assert!(o == *m || o >= meshes_in, "{what}: mesh {m} -> {o}");
            assert!(seen.insert(o), "{what}: mesh {o} used twice");
        }
        copies += outs.len() - 1;
    }
    let mo = jo["meshes"].as_array().expect("meshes");
    assert_eq!(mo.len(), meshes_in + copies, "{what}: mesh count");
    for (m, outs) in &instances {
        let a = &ji["meshes"][*m];
        for &o in outs {
            let b = &mo[o];
            for k in ["name", "weights", "extras", "extensions"] {
                assert_eq!(a.get(k), b.get(k), "{what}: mesh {m} `{k}`");
            }
            let (pa, pb) = (
                a["primitives"].as_array().expect("primitives"),
                b["primitives"].as_array().expect("primitives"),
            );
            assert_eq!(pa.len(), pb.len(), "{what}: primitives of mesh {m}");
            for (x, y) in pa.iter().zip(pb) {
                assert_eq!(primitive_shape(x), primitive_shape(y), "{what}: primitive");
                for sem in ["NORMAL", "TANGENT"] {
                    assert_eq!(
                        x["attributes"].get(sem).is_some(),
                        y["attributes"].get(sem).is_some(),
                        "{what}: {sem} only where the upload has it"
                    );
                }
                assert_eq!(
                    x.get("indices").is_some(),
                    y.get("indices").is_some(),
                    "{what}: indexed-ness"
                );
            }
        }
    }
    assert_eq!(
        up.doc.gltf.materials().len(),
        out.gltf.materials().len(),
        "{what}: materials"
    );

    // Skins: inverse bind matrices; animations: sampler inputs and outputs.
    for (si, so) in up.doc.gltf.skins().zip(out.gltf.skins()) {
        let ibm =
            |s: &gltf::Skin, d: &Doc| s.inverse_bind_matrices().map(|a| decode(&a, &d.buffers));
        assert_eq!(
            ibm(&si, &up.doc),
            ibm(&so, out),
            "{what}: inverse bind matrices"
        );
    }
    for (ai, ao) in up.doc.gltf.animations().zip(out.gltf.animations()) {
        for (si, so) in ai.samplers().zip(ao.samplers()) {
            assert_eq!(
                decode(&si.input(), &up.doc.buffers),
                decode(&so.input(), &out.buffers),
                "{what}: animation input"
            );
            assert_eq!(
                decode(&si.output(), &up.doc.buffers),
                decode(&so.output(), &out.buffers),
                "{what}: animation output"
            );
        }
    }
}

/// Per-primitive fidelity: counts, indices, kept attributes, NORMAL/TANGENT, exact
/// POSITION bounds, world positions equal to `solver` (the service's #W
/// solver positions), seams closed; at rest also the node-local positions.
fn check_primitives(up: &Upload, out: &Doc, what: &str, solver: &[[f64; 3]], at_rest: bool) {
    let d_out = drawn(out);
    assert_eq!(up.drawn.len(), d_out.len(), "{what}: drawn primitives");
    for (di, (a, b)) in up.drawn.iter().zip(&d_out).enumerate() {
        let w = format!("{what} node {} primitive {}", a.node, a.prim);
        assert_eq!((a.node, a.prim), (b.node, b.prim), "{w}");
        let meshes_in = up.doc.gltf.meshes().len();
        assert!(
            a.mesh == b.mesh || b.mesh >= meshes_in,
            "{w}: mesh {}",
            b.mesh
        );
        assert_eq!(a.positions.len(), b.positions.len(), "{w}: vertex count");
        assert_eq!(a.indices, b.indices, "{w}: indices");
        assert_eq!(a.texcoords, b.texcoords, "{w}: TEXCOORD_0");
        assert_eq!(a.joints, b.joints, "{w}: JOINTS_0");
        assert_eq!(a.weights, b.weights, "{w}: WEIGHTS_0");
        assert_eq!(a.others, b.others, "{w}: other attributes");
        assert_eq!(a.tangent, b.tangent, "{w}: TANGENT kept where it was");
        assert_eq!(
            a.normals.is_some(),
            b.normals.is_some(),
            "{w}: NORMAL where it was"
        );
        if at_rest {
            assert_eq!(a.normals, b.normals, "{w}: NORMAL at rest is the upload's");
        }
        for n in b.normals.iter().flatten() {
            let len = n.iter().map(|c| c * c).sum::<f32>().sqrt();
            assert!((len - 1.0).abs() < 1e-4, "{w}: normal {n:?}");
        }
        assert_eq!(
            b.bounds,
            Some(data_bounds(&b.positions)),
            "{w}: POSITION min/max are not the data's"
        );
        for (k, p) in b.positions.iter().enumerate() {
            assert!(p.iter().all(|c| c.is_finite()), "{w}: {p:?}");
            let world = to_world(&b.world, p);
            let cands = &up.candidates[di][k];
            let best = cands
                .iter()
                .map(|&c| dist(&world, &solver[c as usize]))
                .fold(f64::INFINITY, f64::min);
            assert!(
                best <= up.tol,
                "{w}: glTF vertex {k} at {world:?} is {best} from its solver vertex {:?}",
                cands
                    .iter()
                    .map(|&c| solver[c as usize])
                    .collect::<Vec<_>>()
            );
            if at_rest {
                assert!(
                    close32(&a.positions[k], p, 1e-6),
                    "{w}: local {:?} became {p:?}",
                    a.positions[k]
                );
            }
        }
    }
    for g in &up.seams {
        let (d0, k0) = g[0];
        for &(d, k) in &g[1..] {
            assert_eq!(
                d_out[d0].positions[k0], d_out[d].positions[k],
                "{what}: seam tore between glTF vertices {d0}:{k0} and {d}:{k}"
            );
        }
    }
}

// ---------------------------------------------------------------------------
// HTTP helpers
// ---------------------------------------------------------------------------

/// GET a body, asserting 200 and the content type.
async fn get_bytes(app: &TestApp, path: &str, content_type: &str) -> (String, Vec<u8>) {
    let r = app.get(path).await;
    let status = r.status().as_u16();
    let ct = header(&r, "content-type");
    let etag = header(&r, "etag");
    let body = r.bytes().await.expect("body").to_vec();
    assert_eq!(
        status,
        200,
        "GET {path}: {}",
        String::from_utf8_lossy(&body)
    );
    assert_eq!(ct, content_type, "GET {path}");
    (etag, body)
}

/// Anchors (the lowest third of the solver vertices by world y, at least
/// one), handles (the one or two highest, one for a single triangle) and a
/// translation of a tenth of the bounding-box diagonal.
fn pick(rest: &[[f64; 3]]) -> (Vec<u32>, Vec<u32>, [f64; 3]) {
    let n = rest.len();
    let mut order: Vec<u32> = (0..n as u32).collect();
    order.sort_by(|&a, &b| {
        rest[a as usize][1]
            .total_cmp(&rest[b as usize][1])
            .then(a.cmp(&b))
    });
    let na = (n / 3).max(1);
    let nh = if n <= 3 { 1 } else { 2 };
    let mut anchors = order[..na].to_vec();
    anchors.sort_unstable();
    let handles = order[n - nh..].to_vec();
    let d = 0.1 * diagonal(rest);
    (anchors, handles, [0.6 * d, 0.0, 0.8 * d])
}

/// The answer of an `arap` session with one handle move.
struct Deformed {
    glb: Vec<u8>,
    gltf: Vec<u8>,
    positions: Vec<[f64; 3]>,
}

/// Open an `arap` session on `template`, move the handles, fetch the
/// answer as GLB (the PUT's default), `.gltf` and JSON; check the hard
/// constraints in the JSON answer.
async fn deform(app: &TestApp, template: &str, rest: &[[f64; 3]], what: &str) -> Deformed {
    let (anchors, handles, t) = pick(rest);
    let s = app
        .session(json!({"template": template, "method": "arap", "anchors": {"vertices": anchors}}))
        .await;
    assert_eq!(s["anchors"], anchors.len(), "{what}");
    assert_eq!(s["vertices"], rest.len(), "{what}");
    let sid = s["id"].as_str().expect("session id").to_string();
    let body = json!({"handles": [{"name": "top", "vertices": handles, "translation": t}]});
    let r = app
        .client
        .put(app.at(&format!("/v1/sessions/{sid}/handles")))
        .json(&body)
        .send()
        .await
        .expect("PUT");
    let status = r.status().as_u16();
    let ct = header(&r, "content-type");
    let etag = header(&r, "etag");
    let glb = r.bytes().await.expect("body").to_vec();
    assert_eq!(status, 200, "{what}: {}", String::from_utf8_lossy(&glb));
    assert_eq!(ct, "model/gltf-binary", "{what}: default answer");
    assert_eq!(etag, "\"1\"", "{what}");
    let mesh = format!("/v1/sessions/{sid}/mesh");
    let (etag, gltf) = get_bytes(app, &format!("{mesh}?format=gltf"), "model/gltf+json").await;
    assert_eq!(etag, "\"1\"", "{what}");
    let (s, v) = app.get_json(&format!("{mesh}?format=json")).await;
    assert_eq!(s, 200, "{what}: {v}");
    assert_eq!(v["revision"], 1, "{what}");
    let err = v["max_constraint_error"]
        .as_f64()
        .expect("max_constraint_error");
    assert!(err <= HARD, "{what}: max_constraint_error {err}");
    let positions = common::positions(&v);
    assert_eq!(positions.len(), rest.len(), "{what}");
    assert!(positions.iter().flatten().all(|c| c.is_finite()), "{what}");
    for &a in &anchors {
        let e = dist(&positions[a as usize], &rest[a as usize]);
        assert!(e <= HARD, "{what}: anchor {a} moved by {e}");
    }
    for &h in &handles {
        let r = rest[h as usize];
        let e = dist(
            &positions[h as usize],
            &[r[0] + t[0], r[1] + t[1], r[2] + t[2]],
        );
        assert!(e <= HARD, "{what}: handle {h} is {e} off its target");
    }
    Deformed {
        glb,
        gltf,
        positions,
    }
}

/// Rest solver positions of a template.
async fn rest_positions(app: &TestApp, id: &str) -> Vec<[f64; 3]> {
    let (s, v) = app
        .get_json(&format!("/v1/templates/{id}?format=json"))
        .await;
    assert_eq!(s, 200, "{v}");
    common::positions(&v)
}

// ---------------------------------------------------------------------------
// The third-party clients
// ---------------------------------------------------------------------------

/// A file the service produced, with the upload it must be as good as
/// (validator warnings, three.js counts); `None` for converted OBJ/OFF.
struct Output {
    path: String,
    upload: Option<String>,
}

/// Validator: 0 errors and no warning code the upload did not already
/// have; three.js: loads with the upload's meshes, primitives, vertices
/// (for a converted file: `expect` = (meshes, vertices)).
fn check_clients(outputs: &[Output], expect: &HashMap<String, (u64, u64)>) -> ClientReports {
    let mut files: Vec<String> = outputs.iter().map(|o| o.path.clone()).collect();
    let uploads: BTreeSet<String> = outputs.iter().filter_map(|o| o.upload.clone()).collect();
    files.extend(uploads);
    let valid = run_node("validate.mjs", &files);
    let three = run_node("three_load.mjs", &files);
    for o in outputs {
        let r = &valid[&o.path];
        assert_eq!(r["errors"], 0, "validator errors in {}: {r}", o.path);
        let allowed = o
            .upload
            .as_ref()
            .map(|u| warning_codes(&valid[u]))
            .unwrap_or_default();
        let new: Vec<String> = warning_codes(r).difference(&allowed).cloned().collect();
        assert!(
            new.is_empty(),
            "{}: new validator warnings {new:?}: {r}",
            o.path
        );
        let t = &three[&o.path];
        assert!(t["error"].is_null(), "three.js cannot load {}: {t}", o.path);
        match &o.upload {
            Some(u) => {
                let tu = &three[u];
                assert!(tu["error"].is_null(), "three.js cannot load {u}: {tu}");
                for k in [
                    "meshes",
                    "primitives",
                    "vertices",
                    "triangles",
                    "skinned",
                    "animations",
                ] {
                    assert_eq!(t[k], tu[k], "three.js {k}: {} vs {u}", o.path);
                }
            }
            None => {
                let (m, v) = expect[&o.path];
                assert_eq!(t["meshes"], m, "three.js meshes of {}", o.path);
                assert_eq!(t["vertices"], v, "three.js vertices of {}", o.path);
            }
        }
    }
    ClientReports { valid, three }
}

struct ClientReports {
    valid: HashMap<String, Value>,
    three: HashMap<String, Value>,
}

impl ClientReports {
    fn validator(&self, f: &str) -> String {
        let r = &self.valid[f];
        format!("{}e/{}w", r["errors"], r["warnings"])
    }
    fn three(&self, f: &str) -> String {
        let r = &self.three[f];
        format!("{}/{}/{}", r["meshes"], r["primitives"], r["vertices"])
    }
}

// ---------------------------------------------------------------------------
// The tests
// ---------------------------------------------------------------------------

/// Figures of one shared asset for the summary table.
struct Row {
    file: String,
    upload: String,
    stored: usize,
    welded: usize,
    faces: usize,
    seams: usize,
    answer_glb: String,
}

/// Uploads every shared asset, checks its template and `arap` answers, and
/// writes them to `dir`: the files with their uploads, and the table rows.
async fn shared_asset_answers(app: &TestApp, dir: &TempDir) -> (Vec<Output>, Vec<Row>) {
    let mut outputs = Vec::new();
    let mut rows = Vec::new();
    for (stem, welded, faces) in MODELS {
        for (ext, media) in [("gltf", "model/gltf+json"), ("glb", "model/gltf-binary")] {
            let file = format!("{stem}.{ext}");
            let src = data_path(&format!("gltf/{file}")).display().to_string();
            let bytes = std::fs::read(&src).unwrap_or_else(|e| panic!("{src}: {e}"));

            // 1. Upload: welded vertices and triangles.
            let t = upload(app, bytes.clone(), media, &file).await;
            assert_eq!(t["name"], file.as_str());
            assert_eq!(t["vertices"], welded, "{file}: welded vertices");
            assert_eq!(t["faces"], faces, "{file}: faces");
            let tid = t["id"].as_str().expect("id").to_string();
            let rest = rest_positions(app, &tid).await;
            assert_eq!(rest.len(), welded, "{file}");
            let up = Upload::new(&file, &bytes, rest.clone());
            // One solver vertex per seam group (split copies + singletons).
            let drawn_vertices: usize = up.drawn.iter().map(|d| d.positions.len()).sum();
            assert_eq!(
                drawn_vertices - up.seam_copies(),
                welded,
                "{file}: seam groups are not the welded vertices"
            );

            // 2. The template comes back unchanged in meaning.
            let path = format!("/v1/templates/{tid}");
            let (_, tglb) = get_bytes(app, &path, "model/gltf-binary").await;
            let (_, tgltf) =
                get_bytes(app, &format!("{path}?format=gltf"), "model/gltf+json").await;
            for (body, form) in [(&tglb, "glb"), (&tgltf, "gltf")] {
                let what = format!("{file}: template as {form}");
                let out = parse(body, &what);
                check_document(&up, &out, &what);
                check_primitives(&up, &out, &what, &rest, true);
            }

            // 3. An arap session's answers.
            let d = deform(app, &tid, &rest, &file).await;
            for (body, form) in [(&d.glb, "glb"), (&d.gltf, "gltf")] {
                let what = format!("{file}: arap answer as {form}");
                let out = parse(body, &what);
                check_document(&up, &out, &what);
                check_primitives(&up, &out, &what, &d.positions, false);
            }

            for (body, tag) in [
                (&tglb, "template.glb"),
                (&tgltf, "template.gltf"),
                (&d.glb, "arap.glb"),
                (&d.gltf, "arap.gltf"),
            ] {
                let p = dir.path().join(format!("{file}.{tag}"));
                std::fs::write(&p, body).expect("write");
                outputs.push(Output {
                    path: p.display().to_string(),
                    upload: Some(src.clone()),
                });
            }
            rows.push(Row {
                file: file.clone(),
                upload: src,
                stored: up.stored_vertices(),
                welded,
                faces,
                seams: up.seam_copies(),
                answer_glb: dir
                    .path()
                    .join(format!("{file}.arap.glb"))
                    .display()
                    .to_string(),
            });
            // The kept-data comparisons above are not vacuous.
            let j = &up.doc.json;
            match stem {
                "Duck" | "BoxTextured" => {
                    assert!(up.drawn[0].texcoords.is_some(), "{file}: TEXCOORD_0");
                    assert_eq!(images(&up.doc).len(), 1, "{file}: one image");
                    if stem == "Duck" {
                        assert!(up.seam_copies() >= 163, "{file}: Duck has UV seams");
                    }
                }
                "RiggedSimple" => {
                    assert!(up.drawn[0].joints.is_some() && up.drawn[0].weights.is_some());
                    assert!(j["skins"].is_array() && j["animations"].is_array());
                }
                "BoxAnimated" => assert!(j["animations"].is_array(), "{file}"),
                "SimpleSparseAccessor" => {
                    assert!(j["accessors"]
                        .as_array()
                        .unwrap()
                        .iter()
                        .any(|a| a.get("sparse").is_some()))
                }
                _ => {}
            }
        }
    }
    (outputs, rows)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_shared_asset_survives_upload_template_and_arap_answers() {
    let app = spawn_app().await;
    let dir = TempDir::new("http-assets");
    let (outputs, _) = shared_asset_answers(&app, &dir).await;
    assert_eq!(outputs.len(), 4 * 2 * MODELS.len());
    app.stop().await;
}

#[test]
fn node_clients_are_installed_under_ci() {
    require_clients_under_ci();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs `npm ci` in tests/clients; run with -- --ignored"]
async fn validator_and_three_js_clients_accept_every_shared_asset_answer() {
    require_clients();
    let app = spawn_app().await;
    let dir = TempDir::new("http-assets");
    let (outputs, rows) = shared_asset_answers(&app, &dir).await;
    app.stop().await;
    let reports = check_clients(&outputs, &HashMap::new());
    if std::env::var_os("DEFORMD_ASSET_TABLE").is_some() {
        eprintln!(
            "| file | glTF vertices | welded | faces | seam copies | validator upload | validator answer | three.js upload | three.js answer |"
        );
        for r in &rows {
            eprintln!(
                "| {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                r.file,
                r.stored,
                r.welded,
                r.faces,
                r.seams,
                reports.validator(&r.upload),
                reports.validator(&r.answer_glb),
                reports.three(&r.upload),
                reports.three(&r.answer_glb),
            );
        }
    }
}

/// A unit cube of six quads with `v/vt/vn` corners; every face has its own
/// UV rectangle (24 texture coordinates), so 24 glTF vertices.
struct Cube {
    positions: Vec<[f64; 3]>,
    uvs: Vec<[f64; 2]>,
    /// Per face: four (position index, uv index), 0-based.
    faces: Vec<[(usize, usize); 4]>,
}

impl Cube {
    fn new() -> Cube {
        let positions = vec![
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [1.0, 1.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, 1.0],
            [1.0, 0.0, 1.0],
            [1.0, 1.0, 1.0],
            [0.0, 1.0, 1.0],
        ];
        let quads = [
            [0, 3, 2, 1],
            [4, 5, 6, 7],
            [0, 1, 5, 4],
            [3, 7, 6, 2],
            [0, 4, 7, 3],
            [1, 2, 6, 5],
        ];
        let mut uvs = Vec::new();
        let mut faces = Vec::new();
        for (f, q) in quads.iter().enumerate() {
            let u0 = f as f64 / 6.0;
            let corner = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]];
            let mut face = [(0, 0); 4];
            for (c, &p) in q.iter().enumerate() {
                uvs.push([u0 + corner[c][0] / 6.0, 0.1 + 0.7 * corner[c][1]]);
                face[c] = (p, uvs.len() - 1);
            }
            faces.push(face);
        }
        Cube {
            positions,
            uvs,
            faces,
        }
    }

    fn obj(&self) -> String {
        let mut s = String::from("# textured cube\n");
        for p in &self.positions {
            s += &format!("v {} {} {}\n", p[0], p[1], p[2]);
        }
        for t in &self.uvs {
            s += &format!("vt {} {}\n", t[0], t[1]);
        }
        for n in [
            [0, 0, -1],
            [0, 0, 1],
            [0, -1, 0],
            [0, 1, 0],
            [-1, 0, 0],
            [1, 0, 0],
        ] {
            s += &format!("vn {} {} {}\n", n[0], n[1], n[2]);
        }
        for (f, face) in self.faces.iter().enumerate() {
            s += "f";
            for (p, t) in face {
                s += &format!(" {}/{}/{}", p + 1, t + 1, f + 1);
            }
            s += "\n";
        }
        s
    }

    fn off(&self) -> String {
        let mut s = format!("OFF\n{} {} 0\n", self.positions.len(), self.faces.len());
        for p in &self.positions {
            s += &format!("{} {} {}\n", p[0], p[1], p[2]);
        }
        for face in &self.faces {
            s += &format!(
                "4 {} {} {} {}\n",
                face[0].0, face[1].0, face[2].0, face[3].0
            );
        }
        s
    }

    /// The glTF texture coordinate of an OBJ `vt`: `[u, 1 - v]`, the flip
    /// documented in src/mesh/io/surface.rs (glTF's UV origin is top-left).
    fn gltf_uv(&self, t: usize) -> [f32; 2] {
        [self.uvs[t][0] as f32, (1.0 - self.uvs[t][1]) as f32]
    }
}

/// The single primitive of a converted OBJ/OFF, read with the `gltf`
/// crate: identity node, exact POSITION bounds, NORMAL, indices in range.
fn check_converted(bytes: &[u8], what: &str) -> Drawn {
    let doc = parse(bytes, what);
    let d = drawn(&doc);
    assert_eq!(d.len(), 1, "{what}: one primitive");
    let p = d.into_iter().next().expect("primitive");
    assert_eq!(p.world, Matrix4::identity(), "{what}");
    assert_eq!(p.bounds, Some(data_bounds(&p.positions)), "{what}: min/max");
    let n = p.normals.as_ref().expect("NORMAL");
    assert_eq!(n.len(), p.positions.len(), "{what}");
    assert!(!p.tangent);
    let idx = p.indices.as_ref().expect("indexed");
    assert!(
        idx.iter().all(|&i| (i as usize) < p.positions.len()),
        "{what}"
    );
    p
}

/// Uploads spot.obj and a textured cube as OBJ and OFF, checks their `arap`
/// answers and writes them to `dir`: the files, and per file the (meshes,
/// vertices) three.js must count.
async fn converted_answers(
    app: &TestApp,
    dir: &TempDir,
) -> (Vec<Output>, HashMap<String, (u64, u64)>) {
    let mut outputs = Vec::new();
    let mut expect = HashMap::new();
    let mut keep = |name: &str, body: &[u8], meshes: u64, vertices: usize| {
        let p = dir.path().join(name);
        std::fs::write(&p, body).expect("write");
        let path = p.display().to_string();
        expect.insert(path.clone(), (meshes, vertices as u64));
        outputs.push(Output { path, upload: None });
    };

    // spot.obj (positions and triangles): glTF vertex i is solver vertex i.
    let spot = std::fs::read(data_path("meshes/spot.obj")).expect("spot.obj");
    let t = upload(app, spot, "model/obj", "spot").await;
    let tid = t["id"].as_str().expect("id").to_string();
    let rest = rest_positions(app, &tid).await;
    assert_eq!(t["vertices"], rest.len());
    let d = deform(app, &tid, &rest, "spot.obj").await;
    for (body, form) in [(&d.glb, "glb"), (&d.gltf, "gltf")] {
        let what = format!("spot.obj arap answer as {form}");
        let p = check_converted(body, &what);
        assert_eq!(p.positions.len(), rest.len(), "{what}");
        assert_eq!(
            p.indices.as_ref().map(Vec::len),
            Some(3 * t["faces"].as_u64().expect("faces") as usize),
            "{what}"
        );
        for (k, q) in p.positions.iter().enumerate() {
            let s = d.positions[k].map(|c| c as f32);
            assert!(close32(q, &s, 1e-6), "{what}: vertex {k} {q:?} vs {s:?}");
        }
        keep(&format!("spot.arap.{form}"), body, 1, rest.len());
    }

    // A textured cube: TEXCOORD_0 per glTF vertex is its OBJ corner's `vt`.
    let cube = Cube::new();
    let t = upload(app, cube.obj().into_bytes(), "model/obj", "cube").await;
    assert_eq!(t["vertices"], 8);
    assert_eq!(t["faces"], 12);
    let tid = t["id"].as_str().expect("id").to_string();
    let rest = rest_positions(app, &tid).await;
    assert_eq!(rest, cube.positions, "OBJ solver indices are the file's");
    // Distinct (position, uv) corners of the file.
    let corners: BTreeSet<(usize, usize)> = cube.faces.iter().flatten().copied().collect();
    let (_, tgltf) = get_bytes(
        app,
        &format!("/v1/templates/{tid}?format=gltf"),
        "model/gltf+json",
    )
    .await;
    let rest_prim = check_converted(&tgltf, "cube template");
    assert_eq!(
        rest_prim.positions.len(),
        corners.len(),
        "one glTF vertex per corner"
    );
    let uvs = rest_prim.texcoords.clone().expect("TEXCOORD_0");
    // glTF vertex -> the OBJ position it is at.
    let mut at_file = Vec::new();
    let mut matched = BTreeSet::new();
    for (k, (p, uv)) in rest_prim.positions.iter().zip(&uvs).enumerate() {
        let hit = corners.iter().find(|&&(pi, ti)| {
            close32(p, &cube.positions[pi].map(|c| c as f32), 1e-7)
                && (uv[0] - cube.gltf_uv(ti)[0]).abs() <= 1e-7
                && (uv[1] - cube.gltf_uv(ti)[1]).abs() <= 1e-7
        });
        let &(pi, ti) = hit.unwrap_or_else(|| {
            panic!("cube: glTF vertex {k} at {p:?} with uv {uv:?} is no corner of the OBJ")
        });
        matched.insert((pi, ti));
        at_file.push(pi);
    }
    assert_eq!(matched, corners, "every OBJ corner has its glTF vertex");
    // Every glTF triangle lies on one OBJ face.
    let idx = rest_prim.indices.clone().expect("indices");
    for tri in idx.chunks(3) {
        let on_face = cube.faces.iter().any(|f| {
            tri.iter().all(|&g| {
                f.iter().any(|&(pi, ti)| {
                    pi == at_file[g as usize] && cube.gltf_uv(ti) == uvs[g as usize]
                })
            })
        });
        assert!(on_face, "cube: triangle {tri:?} spans two faces");
    }
    let d = deform(app, &tid, &rest, "cube.obj").await;
    for (body, form) in [(&d.glb, "glb"), (&d.gltf, "gltf")] {
        let what = format!("cube.obj arap answer as {form}");
        let p = check_converted(body, &what);
        assert_eq!(p.indices.as_ref(), Some(&idx), "{what}: indices");
        assert_eq!(
            p.texcoords.as_ref(),
            Some(&uvs),
            "{what}: TEXCOORD_0 changed"
        );
        for (k, q) in p.positions.iter().enumerate() {
            let s = d.positions[at_file[k]].map(|c| c as f32);
            assert!(
                close32(q, &s, 1e-6),
                "{what}: glTF vertex {k}: {q:?} vs {s:?}"
            );
        }
        keep(&format!("cube-obj.arap.{form}"), body, 1, corners.len());
    }

    // The same cube as OFF: no UVs, glTF vertex i = file vertex i.
    let t = upload(app, cube.off().into_bytes(), "model/off", "cube-off").await;
    assert_eq!(t["vertices"], 8);
    assert_eq!(t["faces"], 12);
    let tid = t["id"].as_str().expect("id").to_string();
    let rest = rest_positions(app, &tid).await;
    assert_eq!(rest, cube.positions);
    let d = deform(app, &tid, &rest, "cube.off").await;
    for (body, form) in [(&d.glb, "glb"), (&d.gltf, "gltf")] {
        let what = format!("cube.off arap answer as {form}");
        let p = check_converted(body, &what);
        assert!(p.texcoords.is_none(), "{what}: OFF has no UVs");
        assert_eq!(p.positions.len(), 8, "{what}");
        assert_eq!(p.indices.as_ref().map(Vec::len), Some(36), "{what}");
        for (k, q) in p.positions.iter().enumerate() {
            let s = d.positions[k].map(|c| c as f32);
            assert!(close32(q, &s, 1e-6), "{what}: vertex {k}: {q:?} vs {s:?}");
        }
        keep(&format!("cube-off.arap.{form}"), body, 1, 8);
    }
    (outputs, expect)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn obj_and_off_uploads_answer_valid_gltf_with_their_uvs() {
    let app = spawn_app().await;
    let dir = TempDir::new("http-assets-obj");
    let (outputs, _) = converted_answers(&app, &dir).await;
    assert_eq!(outputs.len(), 3 * 2);
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs `npm ci` in tests/clients; run with -- --ignored"]
async fn validator_and_three_js_clients_accept_obj_and_off_answers() {
    require_clients();
    let app = spawn_app().await;
    let dir = TempDir::new("http-assets-obj");
    let (outputs, expect) = converted_answers(&app, &dir).await;
    app.stop().await;
    let reports = check_clients(&outputs, &expect);
    if std::env::var_os("DEFORMD_ASSET_TABLE").is_some() {
        for o in &outputs {
            eprintln!(
                "| {} | validator {} | three.js {} |",
                o.path,
                reports.validator(&o.path),
                reports.three(&o.path)
            );
        }
    }
}
