//! glTF asset round trips over the Khronos sample models (tests/data/gltf,
//! see tests/data/gltf/SOURCES.md), the built-in templates and OBJ/OFF
//! conversions: welded counts, zero-displacement fidelity, seam coherence,
//! accessor bounds, preserved materials/images/UVs/skins, malformed-input
//! refusals, and the Khronos validator and three.js over every export.
//!
//! The validator/three.js test needs the Node clients and is `#[ignore]`d:
//! `cargo test` reports it as ignored; after `npm ci` in tests/clients,
//! `cargo test --test gltf_assets -- --ignored` runs it (`.ci/run` does).
//! Under `CI=true`, `node_clients_are_installed_under_ci` fails when the
//! clients are absent (tests/assets/mod.rs).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use base64::Engine;
use deformd::mesh::io::{Asset, ExportFormat, Format, ImportError};
use deformd::mesh::templates;
use serde_json::Value;

mod assets;
mod common;
use assets::*;
use common::data_path;

/// Path of a sample of `tests/data/gltf`, as the clients' reports name it.
fn sample_path(name: &str) -> String {
    data_path(&format!("gltf/{name}")).display().to_string()
}

fn shared(name: &str) -> Vec<u8> {
    std::fs::read(sample_path(name)).unwrap_or_else(|e| panic!("{name}: {e}"))
}

fn formats() -> [(&'static str, Format, ExportFormat); 2] {
    [
        ("gltf", Format::Gltf, ExportFormat::Gltf),
        ("glb", Format::Glb, ExportFormat::Glb),
    ]
}

/// Every model file with its format.
fn model_files() -> Vec<(String, Vec<u8>, Format, ExportFormat)> {
    let mut out = Vec::new();
    for (stem, _, _) in MODELS {
        for (ext, f, e) in formats() {
            let name = format!("{stem}.{ext}");
            out.push((name.clone(), shared(&name), f, e));
        }
    }
    out
}

/// Deterministic pseudo-random numbers in [-1, 1).
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }
}

fn displaced(asset: &Asset, seed: u64, scale: f64) -> Vec<[f64; 3]> {
    let mut rng = Rng(seed | 1);
    asset
        .mesh()
        .positions
        .iter()
        .map(|p| p.map(|c| c + scale * rng.next()))
        .collect()
}

/// One primitive of one node as stored in a file: local-space data.
#[derive(Debug, Clone)]
struct Drawn {
    node: usize,
    mesh: usize,
    positions: Vec<[f32; 3]>,
    normals: Option<Vec<[f32; 3]>>,
    uvs: Option<Vec<[f32; 2]>>,
    indices: Vec<u32>,
    bounds: ([f32; 3], [f32; 3]),
    has_tangent: bool,
}

/// Parse a GLB or .gltf with the `gltf` crate (buffers: BIN chunk or data
/// URIs) and list the primitives drawn by the default scene, depth first.
fn read_with_gltf(bytes: &[u8]) -> (Value, Vec<Drawn>) {
    let (g, json, buffers) = parse_gltf(bytes);
    let mut out = Vec::new();
    let scene = g.default_scene().or_else(|| g.scenes().next()).unwrap();
    let mut stack: Vec<gltf::Node> = scene.nodes().collect();
    stack.reverse();
    while let Some(node) = stack.pop() {
        if let Some(mesh) = node.mesh() {
            for prim in mesh.primitives() {
                let r = prim.reader(|b| Some(&buffers[b.index()][..]));
                let positions: Vec<[f32; 3]> = r.read_positions().unwrap().collect();
                let n = positions.len() as u32;
                let bb = prim.bounding_box();
                out.push(Drawn {
                    node: node.index(),
                    mesh: mesh.index(),
                    normals: r.read_normals().map(|i| i.collect()),
                    uvs: r.read_tex_coords(0).map(|i| i.into_f32().collect()),
                    indices: r
                        .read_indices()
                        .map(|i| i.into_u32().collect())
                        .unwrap_or_else(|| (0..n).collect()),
                    positions,
                    bounds: (bb.min, bb.max),
                    has_tangent: prim.get(&gltf::Semantic::Tangents).is_some(),
                });
            }
        }
        let mut children: Vec<gltf::Node> = node.children().collect();
        children.reverse();
        stack.extend(children);
    }
    (json, out)
}

#[test]
fn welded_counts_match_the_sources_table() {
    for (stem, welded, tris) in MODELS {
        for (ext, f, _) in formats() {
            let a = Asset::import(&shared(&format!("{stem}.{ext}")), f, 1_000_000)
                .unwrap_or_else(|e| panic!("{stem}.{ext}: {e}"));
            assert_eq!(a.mesh().vertex_count(), welded, "{stem}.{ext} welded");
            assert_eq!(a.mesh().face_count(), tris, "{stem}.{ext} triangles");
            assert_eq!(a.degenerate_faces(), 0, "{stem}.{ext}");
        }
    }
    let duck = shared("Duck.glb");
    assert_eq!(
        Asset::import(&duck, Format::Glb, 2107).unwrap_err(),
        ImportError::TooManyVertices {
            count: 2108,
            limit: 2107
        }
    );
}

#[test]
fn zero_displacement_reproduces_the_input() {
    for (name, bytes, f, e) in model_files() {
        let a = Asset::import(&bytes, f, 1_000_000).unwrap();
        let (_, input) = read_with_gltf(&bytes);
        for out_format in [e, ExportFormat::Glb, ExportFormat::Gltf] {
            let (_, output) = read_with_gltf(&a.export_rest(out_format).unwrap());
            assert_eq!(input.len(), output.len(), "{name}: drawn primitives");
            for (i, o) in input.iter().zip(&output) {
                assert_eq!(i.node, o.node, "{name}");
                assert_eq!(i.indices, o.indices, "{name}: indices");
                assert_eq!(i.positions.len(), o.positions.len(), "{name}");
                // Nothing moved: every stored value comes back bit for bit.
                assert_eq!(i.positions, o.positions, "{name}: POSITION changed");
                assert_eq!(i.uvs, o.uvs, "{name}: TEXCOORD_0 changed");
                assert_eq!(i.normals, o.normals, "{name}: NORMAL changed");
                assert_eq!(i.has_tangent, o.has_tangent, "{name}: TANGENT");
            }
        }
    }
}

#[test]
fn round_trip_keeps_topology_and_positions() {
    for (name, bytes, f, e) in model_files() {
        let a = Asset::import(&bytes, f, 1_000_000).unwrap();
        let moved = displaced(&a, 7, 0.05);
        for (out_format, in_format) in [(e, f), (ExportFormat::Glb, Format::Glb)] {
            let out = a.export(&moved, out_format).unwrap();
            let b = Asset::import(&out, in_format, 1_000_000)
                .unwrap_or_else(|err| panic!("{name}: re-import: {err}"));
            assert_eq!(a.mesh().triangles, b.mesh().triangles, "{name}");
            assert_eq!(b.mesh().vertex_count(), moved.len(), "{name}");
            for (p, q) in moved.iter().zip(&b.mesh().positions) {
                let (p, q) = (p.map(|c| c as f32), q.map(|c| c as f32));
                assert!(close32(&p, &q, 1e-5), "{name}: {p:?} came back as {q:?}");
            }
        }
    }
}

#[test]
fn seam_copies_move_together_and_bounds_are_exact() {
    for (name, bytes, f, e) in model_files() {
        let a = Asset::import(&bytes, f, 1_000_000).unwrap();
        let (_, input) = read_with_gltf(&bytes);
        let (json, output) = read_with_gltf(&a.export(&displaced(&a, 11, 0.1), e).unwrap());
        let mut seams = 0;
        for (i, o) in input.iter().zip(&output) {
            let mut first: HashMap<[u32; 3], usize> = HashMap::new();
            for (k, p) in i.positions.iter().enumerate() {
                let key = p.map(|c| if c == 0.0 { 0 } else { c.to_bits() });
                let j = *first.entry(key).or_insert(k);
                if j != k {
                    seams += 1;
                    assert_eq!(o.positions[j], o.positions[k], "{name}: seam {j}/{k} tore");
                }
            }
            assert_eq!(
                o.bounds,
                data_bounds(&o.positions),
                "{name}: POSITION min/max"
            );
        }
        if name.starts_with("Duck") {
            assert!(seams >= 163, "{name}: {seams} seam copies");
        }
        // Every appended or rewritten accessor is 4-byte aligned.
        for acc in json["accessors"].as_array().unwrap() {
            if let Some(v) = acc["bufferView"].as_u64() {
                let view = &json["bufferViews"][v as usize];
                let off = view["byteOffset"].as_u64().unwrap_or(0)
                    + acc["byteOffset"].as_u64().unwrap_or(0);
                let size = if acc["componentType"] == 5126 || acc["componentType"] == 5125 {
                    4
                } else {
                    1
                };
                assert_eq!(off % size, 0, "{name}: misaligned accessor");
            }
        }
    }
}

/// The subtrees the exporter must not touch.
const KEPT: [&str; 9] = [
    "materials",
    "textures",
    "images",
    "samplers",
    "skins",
    "animations",
    "cameras",
    "scenes",
    "asset",
];

#[test]
fn materials_images_skins_and_attributes_survive() {
    for (name, bytes, f, e) in model_files() {
        let a = Asset::import(&bytes, f, 1_000_000).unwrap();
        let out = a.export(&displaced(&a, 3, 0.2), e).unwrap();
        let (json_in, _) = read_with_gltf(&bytes);
        let (json_out, _) = read_with_gltf(&out);
        for key in KEPT {
            assert_eq!(
                json_in.get(key),
                json_out.get(key),
                "{name}: `{key}` changed"
            );
        }
        // Node hierarchy, names and transforms (only an instance's `mesh`
        // may change).
        let strip = |v: &Value| {
            let mut v = v.clone();
            if let Some(n) = v.get_mut("nodes").and_then(Value::as_array_mut) {
                for node in n {
                    node.as_object_mut().unwrap().remove("mesh");
                }
            }
            v["nodes"].clone()
        };
        assert_eq!(strip(&json_in), strip(&json_out), "{name}: nodes");
        // Every attribute other than POSITION/NORMAL/TANGENT still points to
        // an accessor with the same declaration and the same data bytes.
        let meshes_in = json_in["meshes"].as_array().unwrap();
        let meshes_out = json_out["meshes"].as_array().unwrap();
        assert!(meshes_out.len() >= meshes_in.len());
        let bin_in = accessor_bytes(&bytes, &json_in);
        let bin_out = accessor_bytes(&out, &json_out);
        for (mi, mo) in meshes_in.iter().zip(meshes_out) {
            assert_eq!(mi.get("name"), mo.get("name"), "{name}: mesh name");
            for (pi, po) in mi["primitives"]
                .as_array()
                .unwrap()
                .iter()
                .zip(mo["primitives"].as_array().unwrap())
            {
                for k in [
                    "material",
                    "indices",
                    "mode",
                    "targets",
                    "extras",
                    "extensions",
                ] {
                    assert_eq!(pi.get(k), po.get(k), "{name}: primitive `{k}`");
                }
                for (sem, acc) in pi["attributes"].as_object().unwrap() {
                    if ["POSITION", "NORMAL", "TANGENT"].contains(&sem.as_str()) {
                        continue;
                    }
                    let (ai, ao) = (
                        acc.as_u64().unwrap(),
                        po["attributes"][sem].as_u64().unwrap(),
                    );
                    let (ji, jo) = (
                        &json_in["accessors"][ai as usize],
                        &json_out["accessors"][ao as usize],
                    );
                    assert_eq!(ji, jo, "{name}: {sem} accessor");
                    assert_eq!(bin_in(ji), bin_out(jo), "{name}: {sem} data bytes");
                }
            }
        }
    }
}

/// The encoded bytes of every image (data URI or bufferView).
fn image_bytes(file: &[u8]) -> Vec<(Option<String>, Vec<u8>)> {
    let (json, _) = read_with_gltf(file);
    let bin: Vec<u8> = if file.starts_with(b"glTF") {
        gltf::binary::Glb::from_slice(file)
            .unwrap()
            .bin
            .unwrap()
            .into_owned()
    } else {
        let uri = json["buffers"][0]["uri"].as_str().unwrap();
        base64::engine::general_purpose::STANDARD
            .decode(uri.split_once(";base64,").unwrap().1)
            .unwrap()
    };
    json["images"]
        .as_array()
        .map(|imgs| {
            imgs.iter()
                .map(|img| {
                    if let Some(uri) = img["uri"].as_str() {
                        let (head, b64) = uri.split_once(";base64,").unwrap();
                        let mime = head.strip_prefix("data:").map(str::to_string);
                        let bytes = base64::engine::general_purpose::STANDARD
                            .decode(b64)
                            .unwrap();
                        (img["mimeType"].as_str().map(str::to_string).or(mime), bytes)
                    } else {
                        let view =
                            &json["bufferViews"][img["bufferView"].as_u64().unwrap() as usize];
                        let off = view["byteOffset"].as_u64().unwrap_or(0) as usize;
                        let len = view["byteLength"].as_u64().unwrap() as usize;
                        (
                            img["mimeType"].as_str().map(str::to_string),
                            bin[off..off + len].to_vec(),
                        )
                    }
                })
                .collect()
        })
        .unwrap_or_default()
}

#[test]
fn images_survive_a_change_of_container() {
    let mut seen = 0;
    for (name, bytes, f, _) in model_files() {
        let a = Asset::import(&bytes, f, 1_000_000).unwrap();
        let before = image_bytes(&bytes);
        seen += before.len();
        for e in [ExportFormat::Glb, ExportFormat::Gltf] {
            let out = a.export_rest(e).unwrap();
            assert_eq!(image_bytes(&out), before, "{name} -> {e:?}");
            if e == ExportFormat::Glb {
                let (json, _) = read_with_gltf(&out);
                for img in json["images"].as_array().into_iter().flatten() {
                    assert!(img.get("uri").is_none(), "{name}: data URI left in a GLB");
                }
            }
        }
    }
    assert!(seen >= 4, "BoxTextured and Duck carry images");
}

/// The first bytes of a KTX2 file: its 12-byte identifier and a little more.
const KTX2: &[u8] = b"\xABKTX 20\xBB\r\n\x1A\n\0\0\0\0";

/// BoxTextured.gltf with its image replaced by a data URI of `mime` holding
/// `bytes`; with `extension`, the texture takes its source through that
/// extension (KHR_texture_basisu, EXT_texture_webp), which is used and
/// required.
fn box_with_image(mime: &str, bytes: &[u8], extension: Option<&str>) -> Vec<u8> {
    let mut doc: Value = serde_json::from_slice(&shared("BoxTextured.gltf")).unwrap();
    let b64 = base64::engine::general_purpose::STANDARD.encode(bytes);
    doc["images"] = serde_json::json!([{"uri": format!("data:{mime};base64,{b64}")}]);
    if let Some(ext) = extension {
        doc["extensionsUsed"] = serde_json::json!([ext]);
        doc["extensionsRequired"] = serde_json::json!([ext]);
        doc["textures"] = serde_json::json!([{"sampler": 0, "extensions": {ext: {"source": 0}}}]);
    }
    serde_json::to_vec(&doc).unwrap()
}

/// The JSON chunk of a GLB.
fn glb_json(glb: &[u8]) -> Value {
    serde_json::from_slice(&gltf::binary::Glb::from_slice(glb).unwrap().json).unwrap()
}

#[test]
fn glb_answers_move_an_image_only_where_its_type_is_valid_in_a_buffer_view() {
    let png = image_bytes(&shared("BoxTextured.gltf")).remove(0).1;
    // (media type, bytes, extension, moves into the BIN chunk)
    let cases: [(&str, &[u8], Option<&str>, bool); 6] = [
        ("image/png", &png, None, true),
        ("image/ktx2", KTX2, None, false),
        ("image/ktx2", KTX2, Some("KHR_texture_basisu"), true),
        ("image/webp", b"RIFF\0\0\0\0WEBP", None, false),
        (
            "image/webp",
            b"RIFF\0\0\0\0WEBP",
            Some("EXT_texture_webp"),
            true,
        ),
        ("image/gif", b"GIF89a", None, false),
    ];
    for (mime, bytes, ext, moves) in cases {
        let upload = box_with_image(mime, bytes, ext);
        let sent: Value = serde_json::from_slice(&upload).unwrap();
        let a = Asset::import(&upload, Format::Gltf, 1000).unwrap();
        let out = a.export_rest(ExportFormat::Glb).unwrap();
        let got = glb_json(&out);
        let what = format!("{mime} with {ext:?}");
        if moves {
            let img = &got["images"][0];
            assert!(img.get("uri").is_none(), "{what}: {img}");
            assert_eq!(img["mimeType"], serde_json::json!(mime), "{what}");
            assert!(img["bufferView"].is_u64(), "{what}: {img}");
        } else {
            assert_eq!(
                got["images"], sent["images"],
                "{what}: left as its data URI"
            );
        }
        assert_eq!(
            image_bytes(&out),
            vec![(Some(mime.to_string()), bytes.to_vec())],
            "{what}: the image bytes"
        );
        // The extension lists and the texture's extension are kept as sent.
        for k in ["/extensionsUsed", "/extensionsRequired", "/textures"] {
            assert_eq!(got.pointer(k), sent.pointer(k), "{what}: {k}");
        }
    }
}

/// A closure returning the raw element bytes of an accessor (dense part).
fn accessor_bytes<'a>(file: &[u8], json: &'a Value) -> impl Fn(&Value) -> Vec<u8> + 'a {
    let bin: Vec<u8> = if file.starts_with(b"glTF") {
        gltf::binary::Glb::from_slice(file)
            .unwrap()
            .bin
            .unwrap()
            .into_owned()
    } else {
        let uri = json["buffers"][0]["uri"].as_str().unwrap();
        base64::engine::general_purpose::STANDARD
            .decode(uri.split_once(";base64,").unwrap().1)
            .unwrap()
    };
    move |acc: &Value| {
        let Some(v) = acc["bufferView"].as_u64() else {
            return Vec::new();
        };
        let view = &json["bufferViews"][v as usize];
        let comp = match acc["componentType"].as_u64().unwrap() {
            5120 | 5121 => 1,
            5122 | 5123 => 2,
            _ => 4,
        };
        let n = match acc["type"].as_str().unwrap() {
            "SCALAR" => 1,
            "VEC2" => 2,
            "VEC3" => 3,
            "VEC4" => 4,
            "MAT4" => 16,
            _ => 9,
        };
        let elem = comp * n;
        let stride = view["byteStride"].as_u64().map_or(elem, |s| s as usize);
        let start = (view["byteOffset"].as_u64().unwrap_or(0)
            + acc["byteOffset"].as_u64().unwrap_or(0)) as usize;
        let count = acc["count"].as_u64().unwrap() as usize;
        (0..count)
            .flat_map(|i| bin[start + i * stride..start + i * stride + elem].to_vec())
            .collect()
    }
}

#[test]
fn instances_of_one_mesh_deform_independently() {
    for (ext, f, e) in formats() {
        let bytes = shared(&format!("SimpleMeshes.{ext}"));
        let a = Asset::import(&bytes, f, 100).unwrap();
        let (_, input) = read_with_gltf(&bytes);
        assert_eq!(input.len(), 2);
        // Move only the first instance (solver vertices 0..3).
        let mut moved = a.mesh().positions.clone();
        for p in &mut moved[..3] {
            p[2] += 0.5;
        }
        let (json, output) = read_with_gltf(&a.export(&moved, e).unwrap());
        assert_eq!(json["meshes"].as_array().unwrap().len(), 2, "a mesh copy");
        assert_ne!(output[0].mesh, output[1].mesh);
        for (p, q) in input[0].positions.iter().zip(&output[0].positions) {
            assert!(close32(&[p[0], p[1], p[2] + 0.5], q, 1e-6));
        }
        for (p, q) in input[1].positions.iter().zip(&output[1].positions) {
            assert!(close32(p, q, 1e-6), "the second instance stays");
        }
        // The second instance (translated by +1 in x) is solver vertices 3..6.
        for (k, p) in a.mesh().positions[3..].iter().enumerate() {
            let local = input[1].positions[k];
            assert!(close32(
                &p.map(|c| c as f32),
                &[local[0] + 1.0, local[1], local[2]],
                1e-6
            ));
        }
    }
}

#[test]
fn world_transforms_are_applied() {
    // Box: a Z-up root matrix rotates local Y into world Z (and back).
    let a = Asset::import(&shared("Box.glb"), Format::Glb, 100).unwrap();
    let (_, input) = read_with_gltf(&shared("Box.glb"));
    let (lo, hi) = data_bounds(&input[0].positions);
    let world: Vec<[f32; 3]> = a
        .mesh()
        .positions
        .iter()
        .map(|p| p.map(|c| c as f32))
        .collect();
    let (wlo, whi) = data_bounds(&world);
    // The box is symmetric, so check extents along axes.
    let ext = |l: [f32; 3], h: [f32; 3]| [h[0] - l[0], h[1] - l[1], h[2] - l[2]];
    let (le, we) = (ext(lo, hi), ext(wlo, whi));
    assert!(
        close32(&[le[0], le[2], le[1]], &we, 1e-6),
        "{le:?} vs {we:?}"
    );

    // Duck: a 0.01 scale on its node.
    let d = Asset::import(&shared("Duck.glb"), Format::Glb, 10_000).unwrap();
    let (_, duck) = read_with_gltf(&shared("Duck.glb"));
    let (lo, hi) = data_bounds(&duck[0].positions);
    let world: Vec<[f32; 3]> = d
        .mesh()
        .positions
        .iter()
        .map(|p| p.map(|c| c as f32))
        .collect();
    let (wlo, whi) = data_bounds(&world);
    let span = |l: [f32; 3], h: [f32; 3]| (0..3).map(|k| h[k] - l[k]).fold(0.0f32, f32::max);
    let ratio = span(wlo, whi) / span(lo, hi);
    assert!(
        (ratio - 0.01).abs() < 1e-4,
        "Duck world/local scale {ratio}"
    );
}

#[test]
fn obj_with_uvs_becomes_a_textured_gltf() {
    // A unit square of two triangles whose shared edge is a UV seam.
    let obj = b"v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\n\
                vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvt 0.5 0.5\nvt 0.25 0.25\n\
                f 1/1 2/2 3/3\nf 1/5 3/6 4/4\n";
    let a = Asset::import(obj, Format::detect(None, obj).unwrap(), 100).unwrap();
    assert_eq!(a.mesh().vertex_count(), 4, "solver indices are the file's");
    assert_eq!(a.mesh().triangles, vec![[0, 1, 2], [0, 2, 3]]);
    let moved = displaced(&a, 5, 0.3);
    let (_, out) = read_with_gltf(&a.export(&moved, ExportFormat::Glb).unwrap());
    let p = &out[0];
    assert_eq!(p.positions.len(), 6, "vertices split by (position, uv)");
    let uvs = p.uvs.as_ref().expect("TEXCOORD_0");
    assert_eq!(uvs[0], [0.0, 1.0], "v flipped to glTF's origin");
    // The (position, uv) pairs ordered by file position: vertices 0 and 2 on
    // the seam appear twice each with different UVs, same place.
    assert_eq!(p.positions[0], p.positions[1]);
    assert_eq!(p.positions[3], p.positions[4]);
    assert!(close32(&p.positions[2], &moved[1].map(|c| c as f32), 1e-7));
    assert!(close32(&p.positions[5], &moved[3].map(|c| c as f32), 1e-7));

    let off = b"OFF\n4 2 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n3 0 1 2\n3 0 2 3\n";
    let b = Asset::import(off, Format::Off, 100).unwrap();
    let (_, out) = read_with_gltf(&b.export_rest(ExportFormat::Gltf).unwrap());
    assert_eq!(out[0].positions.len(), 4);
    assert!(out[0].uvs.is_none());
    assert_eq!(out[0].indices, vec![0, 1, 2, 0, 2, 3]);
}

#[test]
fn builtin_templates_round_trip() {
    for id in templates::BUILTIN_IDS {
        let mesh = templates::builtin(id).unwrap();
        let a = Asset::from_mesh(mesh.clone());
        assert_eq!(a.mesh(), &mesh);
        let moved = displaced(&a, 9, 0.01);
        for (e, f) in [
            (ExportFormat::Glb, Format::Glb),
            (ExportFormat::Gltf, Format::Gltf),
        ] {
            let out = a.export(&moved, e).unwrap();
            let b = Asset::import(&out, Format::detect(None, &out).unwrap(), 1_000_000).unwrap();
            assert_eq!(f, Format::detect(Some(e.media_type()), &out).unwrap());
            assert_eq!(b.mesh().triangles, mesh.triangles, "{id}");
            for (p, q) in moved.iter().zip(&b.mesh().positions) {
                assert!(
                    close32(&p.map(|c| c as f32), &q.map(|c| c as f32), 1e-7),
                    "{id}"
                );
            }
        }
    }
}

fn json_doc(s: &str) -> Vec<u8> {
    s.as_bytes().to_vec()
}

/// A minimal valid triangle .gltf, with hooks to break it.
fn triangle_gltf(mode: u32, extra_root: &str, normal: Option<&str>, index: u16) -> Vec<u8> {
    let pos: [f32; 9] = [0., 0., 0., 1., 0., 0., 0., 1., 0.];
    let mut bin: Vec<u8> = bytemuck::cast_slice(&pos).to_vec();
    bin.extend_from_slice(bytemuck::cast_slice(&[0u16, 1, index, 0]));
    let b64 = base64::engine::general_purpose::STANDARD.encode(&bin);
    let normal_attr = normal.map_or(String::new(), |_| ",\"NORMAL\":2".into());
    let normal_acc = normal.map_or(String::new(), |t| {
        format!(",{{\"bufferView\":0,\"componentType\":5126,\"count\":3,\"type\":\"{t}\"}}")
    });
    json_doc(&format!(
        r#"{{"asset":{{"version":"2.0"}}{extra_root},"scene":0,"scenes":[{{"nodes":[0]}}],"nodes":[{{"mesh":0}}],
        "meshes":[{{"primitives":[{{"attributes":{{"POSITION":0{normal_attr}}},"indices":1,"mode":{mode}}}]}}],
        "accessors":[{{"bufferView":0,"componentType":5126,"count":3,"type":"VEC3","min":[0,0,0],"max":[1,1,0]}},
        {{"bufferView":1,"componentType":5123,"count":3,"type":"SCALAR"}}{normal_acc}],
        "bufferViews":[{{"buffer":0,"byteOffset":0,"byteLength":36}},{{"buffer":0,"byteOffset":36,"byteLength":6}}],
        "buffers":[{{"byteLength":44,"uri":"data:application/octet-stream;base64,{b64}"}}]}}"#
    ))
}

#[test]
fn malformed_inputs_are_refused_not_panicking() {
    assert!(Asset::import(&triangle_gltf(4, "", None, 2), Format::Gltf, 10).is_ok());
    let glb = shared("Box.glb");
    let mut short_len = glb.clone();
    short_len[8..12].copy_from_slice(&8u32.to_le_bytes());
    let mut long_len = glb.clone();
    long_len[8..12].copy_from_slice(&(glb.len() as u32 + 4).to_le_bytes());
    let mut bad_chunk = glb.clone();
    bad_chunk[12..16].copy_from_slice(&u32::MAX.to_le_bytes());
    let cases: Vec<(&str, Vec<u8>, Format)> = vec![
        ("truncated GLB", glb[..glb.len() / 2].to_vec(), Format::Glb),
        ("GLB header only", glb[..12].to_vec(), Format::Glb),
        ("GLB length < 12", short_len, Format::Glb),
        ("GLB length > data", long_len, Format::Glb),
        ("GLB chunk length overflow", bad_chunk, Format::Glb),
        ("empty", Vec::new(), Format::Glb),
        (
            "POSITION accessor out of range",
            json_doc(
                r#"{"asset":{"version":"2.0"},"meshes":[{"primitives":[{"attributes":{"POSITION":0}}]}]}"#,
            ),
            Format::Gltf,
        ),
        (
            "SCALAR NORMAL",
            triangle_gltf(4, "", Some("SCALAR"), 2),
            Format::Gltf,
        ),
        (
            "index >= vertex count",
            triangle_gltf(4, "", None, 3),
            Format::Gltf,
        ),
        (
            "Draco required",
            triangle_gltf(
                4,
                r#","extensionsUsed":["KHR_draco_mesh_compression"],"extensionsRequired":["KHR_draco_mesh_compression"]"#,
                None,
                2,
            ),
            Format::Gltf,
        ),
        (
            "quantized",
            triangle_gltf(4, r#","extensionsUsed":["KHR_mesh_quantization"]"#, None, 2),
            Format::Gltf,
        ),
        ("LINES", triangle_gltf(1, "", None, 2), Format::Gltf),
        ("POINTS", triangle_gltf(0, "", None, 2), Format::Gltf),
        (
            "external URI",
            String::from_utf8(triangle_gltf(4, "", None, 2))
                .unwrap()
                .replace(
                    "data:application/octet-stream;base64,",
                    "https://example.com/x.bin#",
                )
                .into_bytes(),
            Format::Gltf,
        ),
        ("not JSON", b"{\"asset\":".to_vec(), Format::Gltf),
        (
            "no meshes",
            json_doc(r#"{"asset":{"version":"2.0"}}"#),
            Format::Gltf,
        ),
    ];
    for (what, bytes, f) in cases {
        match Asset::import(&bytes, f, 1000) {
            Ok(_) => panic!("{what}: accepted"),
            Err(e) => {
                let msg = e.to_string();
                match what {
                    "Draco required" => assert_eq!(
                        e,
                        ImportError::GeometryExtension {
                            extension: "KHR_draco_mesh_compression".into(),
                            pointer: "/extensionsRequired/0".into()
                        }
                    ),
                    "LINES" => assert!(
                        matches!(e, ImportError::Unsupported(_)) && msg.contains("LINES"),
                        "{msg}"
                    ),
                    "quantized" => assert_eq!(
                        e,
                        ImportError::GeometryExtension {
                            extension: "KHR_mesh_quantization".into(),
                            pointer: "/extensionsUsed/0".into()
                        }
                    ),
                    "POINTS" => {
                        assert!(matches!(e, ImportError::Unsupported(_)), "{what}: {msg}")
                    }
                    "external URI" => assert!(
                        matches!(&e, ImportError::UnsupportedAt { pointer, .. } if pointer == "/buffers/0/uri"),
                        "{what}: {msg}"
                    ),
                    "no meshes" => assert_eq!(e, ImportError::NoTriangles),
                    _ => assert!(matches!(e, ImportError::Gltf(_)), "{what}: {e:?}"),
                }
            }
        }
    }
    // Every truncation of a GLB is refused, none panics.
    let small = shared("TriangleWithoutIndices.glb");
    for n in 0..small.len() {
        assert!(
            Asset::import(&small[..n], Format::Glb, 10).is_err(),
            "prefix {n}"
        );
    }
}

/// Exports of every built-in template and shared model, written to a temp
/// dir: (path, input path for comparison if any).
fn write_exports(dir: &Path) -> Vec<(PathBuf, Option<String>)> {
    let mut out = Vec::new();
    for id in templates::BUILTIN_IDS {
        let a = Asset::from_mesh(templates::builtin(id).unwrap());
        let moved = displaced(&a, 13, 0.01);
        for (e, ext) in [(ExportFormat::Glb, "glb"), (ExportFormat::Gltf, "gltf")] {
            let p = dir.join(format!("template-{id}.{ext}"));
            std::fs::write(&p, a.export(&moved, e).unwrap()).unwrap();
            out.push((p, None));
        }
    }
    for (name, bytes, f, _) in model_files() {
        let a = Asset::import(&bytes, f, 1_000_000).unwrap();
        let moved = displaced(&a, 17, 0.02);
        for (e, ext) in [(ExportFormat::Glb, "glb"), (ExportFormat::Gltf, "gltf")] {
            let p = dir.join(format!("{name}.{ext}"));
            std::fs::write(&p, a.export(&moved, e).unwrap()).unwrap();
            out.push((p, Some(sample_path(&name))));
        }
    }
    // Authored normals, tangents and a normal texture (tests/assets/authored.rs):
    // each upload is written beside its exports, to be validated with them.
    for (name, bytes) in assets::authored::authored_assets() {
        let input = dir.join(format!("{name}-upload.gltf"));
        std::fs::write(&input, &bytes).unwrap();
        let a = Asset::import(&bytes, Format::Gltf, 1_000_000).unwrap();
        let moved = displaced(&a, 19, 0.05);
        for (e, ext) in [(ExportFormat::Glb, "glb"), (ExportFormat::Gltf, "gltf")] {
            let p = dir.join(format!("{name}.{ext}"));
            std::fs::write(&p, a.export(&moved, e).unwrap()).unwrap();
            out.push((p, Some(input.display().to_string())));
        }
    }
    out
}

#[test]
fn node_clients_are_installed_under_ci() {
    require_clients_under_ci();
}

#[test]
#[ignore = "needs `npm ci` in tests/clients; run with -- --ignored"]
fn khronos_validator_and_three_js_accept_every_export() {
    require_clients();
    let dir = std::env::temp_dir().join(format!("deformd-gltf-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let exports = write_exports(&dir);
    let inputs: Vec<String> = MODELS
        .iter()
        .flat_map(|(s, _, _)| {
            [
                sample_path(&format!("{s}.gltf")),
                sample_path(&format!("{s}.glb")),
            ]
        })
        .collect();
    let files: Vec<String> = exports
        .iter()
        .map(|(p, _)| p.display().to_string())
        .collect();
    let mut all = files.clone();
    all.extend(inputs.iter().cloned());
    all.extend(
        exports
            .iter()
            .filter_map(|(_, i)| i.clone())
            .filter(|i| !all.contains(i))
            .collect::<Vec<_>>(),
    );
    let reports = run_node("validate.mjs", &all);
    for (p, input) in &exports {
        let f = p.display().to_string();
        let r = &reports[&f];
        assert_eq!(r["errors"], 0, "{f}: {r}");
        if let Some(i) = input {
            let ri = &reports[i];
            for k in ["errors", "warnings", "infos"] {
                assert!(
                    r[k].as_u64() <= ri[k].as_u64(),
                    "{f}: more {k} than {i}: {r} vs {ri}"
                );
            }
        }
        let allowed = input
            .as_ref()
            .map(|i| warning_codes(&reports[i]))
            .unwrap_or_default();
        for code in warning_codes(r) {
            assert!(allowed.contains(&code), "{f}: new warning {code}: {r}");
        }
    }
    let loaded = run_node("three_load.mjs", &all);
    for (p, input) in &exports {
        let f = p.display().to_string();
        let r = &loaded[&f];
        assert!(r["error"].is_null(), "three.js failed on {f}: {r}");
        if let Some(i) = input {
            let ri = &loaded[i];
            for k in ["meshes", "vertices", "triangles"] {
                assert_eq!(r[k], ri[k], "three.js {k}: {f} vs {i}");
            }
        }
    }
    if std::env::var_os("DEFORMD_KEEP_EXPORTS").is_none() {
        std::fs::remove_dir_all(&dir).ok();
    } else {
        eprintln!("exports kept in {}", dir.display());
    }
}

/// A .gltf with embedded buffers repacked as a GLB, as it is: buffer 0 in
/// the BIN chunk, images untouched.
fn repacked_as_glb(gltf: &[u8]) -> Vec<u8> {
    let mut doc: Value = serde_json::from_slice(gltf).unwrap();
    let uri = doc["buffers"][0]["uri"].as_str().unwrap().to_string();
    let bin = base64::engine::general_purpose::STANDARD
        .decode(uri.split_once(";base64,").unwrap().1)
        .unwrap();
    doc["buffers"][0].as_object_mut().unwrap().remove("uri");
    gltf::binary::Glb {
        header: gltf::binary::Header {
            magic: *b"glTF",
            version: 2,
            length: 0,
        },
        json: serde_json::to_vec(&doc).unwrap().into(),
        bin: Some(bin.into()),
    }
    .to_vec()
    .unwrap()
}

/// A GLB answer is never less valid than its upload. For a .gltf with a KTX2
/// data-URI image, with and without KHR_texture_basisu, the Khronos
/// validator finds in the GLB answer no more errors and warnings than in the
/// upload repacked as a GLB as it is (a data URI in a GLB is the warning
/// DATA_URI_GLB, whichever side has it), and no more errors than in the
/// .gltf upload. (With KHR_texture_basisu the image moves into the BIN
/// chunk; the validator does not implement that extension and warns about
/// `image/ktx2` there as it would about the data URI.)
#[test]
#[ignore = "needs `npm ci` in tests/clients; run with -- --ignored"]
fn khronos_validator_finds_no_new_issue_in_glb_answers_of_data_uri_images() {
    require_clients();
    let dir = std::env::temp_dir().join(format!("deformd-images-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut cases = Vec::new();
    for ext in [None, Some("KHR_texture_basisu")] {
        let tag = ext.unwrap_or("plain");
        let upload = box_with_image("image/ktx2", KTX2, ext);
        let a = Asset::import(&upload, Format::Gltf, 1000).unwrap();
        let files = [
            ("upload.gltf", upload.clone()),
            ("upload.glb", repacked_as_glb(&upload)),
            ("answer.glb", a.export_rest(ExportFormat::Glb).unwrap()),
        ]
        .map(|(name, bytes)| {
            let p = dir.join(format!("ktx2-{tag}-{name}"));
            std::fs::write(&p, bytes).unwrap();
            p.display().to_string()
        });
        cases.push(files);
    }
    let all: Vec<String> = cases.iter().flatten().cloned().collect();
    let reports = run_node("validate.mjs", &all);
    let count = |f: &str, keys: &[&str]| -> u64 {
        keys.iter()
            .map(|k| reports[f][*k].as_u64().expect("a count"))
            .sum()
    };
    let both = ["errors", "warnings"];
    for [gltf, glb, answer] in &cases {
        let shown = format!("{}\n{}\n{}", reports[answer], reports[glb], reports[gltf]);
        assert!(
            count(answer, &both) <= count(glb, &both),
            "{answer}: more issues than the upload as a GLB:\n{shown}"
        );
        assert!(
            count(answer, &["errors"]) <= count(gltf, &["errors"]),
            "{answer}: more errors than the upload:\n{shown}"
        );
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn asset_is_send_and_sync() {
    fn check<T: Send + Sync>() {}
    check::<Asset>();
}

#[test]
fn shared_accessors_strips_tangents_sparse_and_multiple_buffers() {
    use serde_json::json;
    // Buffer 0: a quad's 4 positions; buffer 1: tangents, strip indices and
    // sparse data. Mesh 0 draws the quad as a TRIANGLE_STRIP with TANGENT;
    // mesh 1 reuses the same POSITION accessor under a rotated node; mesh 2
    // is a sparse accessor without a bufferView (all values substituted).
    let quad: [f32; 12] = [0., 0., 0., 1., 0., 0., 0., 1., 0., 1., 1., 0.];
    let b0 = f32_bytes(&quad);
    let mut b1 = f32_bytes(&[1., 0., 0., 1.].repeat(4));
    b1.extend_from_slice(bytemuck::cast_slice(&[0u16, 1, 2, 3])); // 64..72
    b1.extend_from_slice(bytemuck::cast_slice(&[0u16, 1, 2, 0])); // sparse indices 72..78 (+pad)
    b1.extend(f32_bytes(&[5., 0., 0., 6., 0., 0., 5., 1., 0.])); // sparse values 80..116
    let doc = json!({
        "scene": 0,
        "scenes": [{"nodes": [0, 1, 2]}],
        "nodes": [
            {"mesh": 0, "name": "strip"},
            {"mesh": 1, "rotation": [0.0, 0.0, 0.70710677, 0.70710677], "translation": [0, 0, 2]},
            {"mesh": 2, "scale": [2, 2, 2]}
        ],
        "meshes": [
            {"primitives": [{"attributes": {"POSITION": 0, "TANGENT": 1}, "indices": 2, "mode": 5}]},
            {"primitives": [{"attributes": {"POSITION": 0}, "indices": 2, "mode": 5}]},
            {"primitives": [{"attributes": {"POSITION": 3}, "mode": 4}]}
        ],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3", "min": [0, 0, 0], "max": [1, 1, 0]},
            {"bufferView": 1, "componentType": 5126, "count": 4, "type": "VEC4"},
            {"bufferView": 2, "componentType": 5123, "count": 4, "type": "SCALAR"},
            {"componentType": 5126, "count": 3, "type": "VEC3", "min": [5, 0, 0], "max": [6, 1, 0],
             "sparse": {"count": 3, "indices": {"bufferView": 3, "componentType": 5123},
                        "values": {"bufferView": 4}}}
        ],
        "bufferViews": [
            {"buffer": 0, "byteLength": 48, "target": 34962},
            {"buffer": 1, "byteLength": 64, "target": 34962},
            {"buffer": 1, "byteOffset": 64, "byteLength": 8, "target": 34963},
            {"buffer": 1, "byteOffset": 72, "byteLength": 6},
            {"buffer": 1, "byteOffset": 80, "byteLength": 36}
        ]
    });
    let bytes = gltf_with_buffers(doc, &[b0, b1]);
    let a = Asset::import(&bytes, Format::Gltf, 100).unwrap();
    // Strip: 2 triangles per quad mesh, 1 sparse triangle; 4 + 4 + 3 vertices
    // (the rotated instance is a different transform, so it is not welded).
    assert_eq!(a.mesh().vertex_count(), 11);
    assert_eq!(a.mesh().face_count(), 5);
    assert_eq!(&a.mesh().triangles[..2], &[[0, 1, 2], [1, 3, 2]]);
    // Node 1: rotation of +90 degrees about z, then +2 in z: (1,0,0) -> (0,1,2).
    let p = a.mesh().positions[5];
    assert!((p[0]).abs() < 1e-6 && (p[1] - 1.0).abs() < 1e-6 && (p[2] - 2.0).abs() < 1e-6);
    // Sparse values, scaled by 2.
    assert_eq!(a.mesh().positions[8], [10.0, 0.0, 0.0]);

    let moved = displaced(&a, 23, 0.1);
    for (e, f) in [
        (ExportFormat::Gltf, Format::Gltf),
        (ExportFormat::Glb, Format::Glb),
    ] {
        let out = a.export(&moved, e).unwrap();
        let (json, drawn) = read_with_gltf(&out);
        assert_eq!(
            json["buffers"].as_array().unwrap().len(),
            1,
            "buffers merged"
        );
        assert_eq!(drawn.len(), 3);
        // The strip keeps its TANGENT (turned with the deformation); no
        // primitive gains a NORMAL the upload did not have.
        let tangents: Vec<bool> = drawn.iter().map(|d| d.has_tangent).collect();
        assert_eq!(tangents, [true, false, false], "TANGENT kept where it was");
        assert!(drawn.iter().all(|d| d.normals.is_none()), "no NORMAL added");
        assert_eq!(json["meshes"][0]["primitives"][0]["mode"], 5);
        // The shared POSITION accessor cannot hold both nodes' local data.
        let p0 = &json["meshes"][0]["primitives"][0]["attributes"]["POSITION"];
        let p1 = &json["meshes"][1]["primitives"][0]["attributes"]["POSITION"];
        assert_ne!(p0, p1);
        // The sparse accessor gains a base view and keeps its substitutes
        // (rewritten), so no bufferView is left unused.
        assert!(
            json["accessors"][3].get("bufferView").is_some(),
            "base view"
        );
        assert!(json["accessors"][3].get("sparse").is_some(), "still sparse");
        if std::env::var_os("DEFORMD_KEEP_EXPORTS").is_some() {
            std::fs::write(
                std::env::temp_dir().join(format!("deformd-shared.{f:?}")),
                &out,
            )
            .unwrap();
        }
        let b = Asset::import(&out, f, 100).unwrap();
        assert_eq!(b.mesh().triangles, a.mesh().triangles);
        for (p, q) in moved.iter().zip(&b.mesh().positions) {
            assert!(close32(&p.map(|c| c as f32), &q.map(|c| c as f32), 1e-5));
        }
    }

    // A singular node matrix cannot be written back in local space.
    let singular = String::from_utf8(bytes)
        .unwrap()
        .replace("\"scale\":[2,2,2]", "\"scale\":[2,0,2]");
    assert!(matches!(
        Asset::import(singular.as_bytes(), Format::Gltf, 100),
        Err(ImportError::Gltf(m)) if m.contains("singular")
    ));
}

/// A tiny document may not declare huge geometry: a sparse-only POSITION
/// accessor (no bufferView bounds its count) or many instances of one mesh
/// are refused from the declared counts, before the reader allocates.
#[test]
fn declared_geometry_over_the_limit_is_refused_before_reading() {
    let path = data_path("gltf/TriangleWithoutIndices.gltf");
    let base: serde_json::Value = serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap();

    let mut sparse = base.clone();
    let acc = &mut sparse["accessors"][0];
    acc.as_object_mut().unwrap().remove("bufferView");
    acc["count"] = serde_json::json!(400_000_000u64);
    acc["sparse"] = serde_json::json!({
        "count": 1,
        "indices": {"bufferView": 0, "componentType": 5123},
        "values": {"bufferView": 0}
    });
    let t0 = std::time::Instant::now();
    let Err(e) = Asset::import(
        &serde_json::to_vec(&sparse).unwrap(),
        Format::Gltf,
        1_000_000,
    ) else {
        panic!("refused")
    };
    assert!(
        matches!(
            e,
            ImportError::TooManyVertices {
                count: 400_000_000,
                ..
            }
        ),
        "{e:?}"
    );
    assert!(t0.elapsed().as_secs_f64() < 1.0, "refused without reading");

    let mut instanced = base.clone();
    let n = 2000;
    instanced["nodes"] = serde_json::Value::Array(vec![serde_json::json!({"mesh": 0}); n]);
    instanced["scenes"][0]["nodes"] = serde_json::json!((0..n).collect::<Vec<_>>());
    let doc = serde_json::to_vec(&instanced).unwrap();
    let Err(e) = Asset::import(&doc, Format::Gltf, 1000) else {
        panic!("refused")
    };
    assert!(
        matches!(
            e,
            ImportError::TooManyVertices {
                count: 6000,
                limit: 4000
            }
        ),
        "{e:?}"
    );
    // Within the limit the same document imports (each instance its own geometry).
    assert!(Asset::import(&doc, Format::Gltf, 1500).is_ok());
}
