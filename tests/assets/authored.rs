//! Small glTF assets built in code for the shading rules (docs/http.md
//! "The same asset back"): a flat-shaded cube without NORMAL, a cube with
//! hard-edge authored normals (one face flipped) under a scaled and rotated
//! node, and a normal-mapped grid with NORMAL, TANGENT and a normal texture.

use base64::Engine;
use serde_json::{json, Value};

/// A 1×1 PNG (the normal texture of [`normal_mapped_grid`]).
const PNG_1X1: &str =
    "iVBORw0KGgoAAAANSUhEUgAAAAEAAAABCAQAAAC1HAwCAAAAC0lEQVR42mNkYAAAAAYAAjCB0C8AAAAASUVORK5CYII=";

/// Build a .gltf from a JSON value whose buffers are given as raw bytes
/// (embedded as base64 data URIs).
pub fn gltf_with_buffers(mut doc: Value, buffers: &[Vec<u8>]) -> Vec<u8> {
    doc["asset"] = json!({"version": "2.0"});
    doc["buffers"] = buffers
        .iter()
        .map(|b| {
            json!({"byteLength": b.len(), "uri": format!(
                "data:application/octet-stream;base64,{}",
                base64::engine::general_purpose::STANDARD.encode(b))})
        })
        .collect();
    serde_json::to_vec(&doc).unwrap()
}

/// A glTF file as parsed by the `gltf` crate: its JSON tree and the bytes of
/// every buffer (the GLB BIN chunk or decoded data URIs).
pub fn parse_gltf(bytes: &[u8]) -> (gltf::Gltf, Value, Vec<Vec<u8>>) {
    let g = gltf::Gltf::from_slice(bytes).expect("the file parses with the gltf crate");
    let json: Value = if bytes.starts_with(b"glTF") {
        serde_json::from_slice(&gltf::binary::Glb::from_slice(bytes).unwrap().json).unwrap()
    } else {
        serde_json::from_slice(bytes).unwrap()
    };
    let buffers = g
        .buffers()
        .map(|b| match b.source() {
            gltf::buffer::Source::Bin => g.blob.clone().unwrap(),
            gltf::buffer::Source::Uri(u) => {
                let p = u.split_once(";base64,").unwrap().1;
                base64::engine::general_purpose::STANDARD.decode(p).unwrap()
            }
        })
        .collect();
    (g, json, buffers)
}

pub fn f32_bytes(v: &[f32]) -> Vec<u8> {
    bytemuck::cast_slice(v).to_vec()
}

/// The 24 corners (4 per face, counter-clockwise seen from outside) and
/// face normals of a unit cube centred at the origin, and its 36 indices.
fn cube() -> (Vec<[f32; 3]>, Vec<[f32; 3]>, Vec<u16>) {
    // (normal, u, v) with u × v = normal.
    let faces: [([f32; 3], [f32; 3], [f32; 3]); 6] = [
        ([1., 0., 0.], [0., 1., 0.], [0., 0., 1.]),
        ([-1., 0., 0.], [0., 0., 1.], [0., 1., 0.]),
        ([0., 1., 0.], [0., 0., 1.], [1., 0., 0.]),
        ([0., -1., 0.], [1., 0., 0.], [0., 0., 1.]),
        ([0., 0., 1.], [1., 0., 0.], [0., 1., 0.]),
        ([0., 0., -1.], [0., 1., 0.], [1., 0., 0.]),
    ];
    let (mut p, mut n, mut ix) = (Vec::new(), Vec::new(), Vec::new());
    for (f, (nf, u, v)) in faces.iter().enumerate() {
        for (a, b) in [(-0.5, -0.5), (0.5, -0.5), (0.5, 0.5), (-0.5, 0.5)] {
            p.push(std::array::from_fn(|k| 0.5 * nf[k] + a * u[k] + b * v[k]));
            n.push(*nf);
        }
        let o = 4 * f as u16;
        ix.extend([o, o + 1, o + 2, o, o + 2, o + 3]);
    }
    (p, n, ix)
}

/// One mesh, one primitive: `attributes` names accessors 0.. in order of
/// `data` (each FLOAT VEC3 or VEC4 of one bufferView), indices last.
fn one_primitive(
    attributes: &[(&str, &[f32], usize)],
    indices: &[u16],
    node: Value,
    extra: Value,
) -> Vec<u8> {
    let mut bin = Vec::new();
    let (mut views, mut accessors, mut attrs) = (Vec::new(), Vec::new(), serde_json::Map::new());
    for (k, (semantic, data, width)) in attributes.iter().enumerate() {
        let off = bin.len();
        bin.extend(f32_bytes(data));
        views.push(
            json!({"buffer": 0, "byteOffset": off, "byteLength": data.len() * 4, "target": 34962}),
        );
        let ty = if *width == 4 {
            "VEC4"
        } else if *width == 2 {
            "VEC2"
        } else {
            "VEC3"
        };
        let mut acc = json!({"bufferView": k, "componentType": 5126, "count": data.len() / width, "type": ty});
        if *semantic == "POSITION" {
            let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
            for c in data.chunks(3) {
                for i in 0..3 {
                    lo[i] = lo[i].min(c[i]);
                    hi[i] = hi[i].max(c[i]);
                }
            }
            acc["min"] = json!(lo);
            acc["max"] = json!(hi);
        }
        accessors.push(acc);
        attrs.insert(semantic.to_string(), json!(k));
    }
    let off = bin.len();
    bin.extend_from_slice(bytemuck::cast_slice(indices));
    while bin.len() % 4 != 0 {
        bin.push(0);
    }
    views.push(
        json!({"buffer": 0, "byteOffset": off, "byteLength": indices.len() * 2, "target": 34963}),
    );
    accessors.push(json!({"bufferView": views.len() - 1, "componentType": 5123, "count": indices.len(), "type": "SCALAR"}));
    let mut prim = json!({"attributes": attrs, "indices": accessors.len() - 1, "mode": 4});
    if extra.get("materials").is_some() {
        prim["material"] = json!(0);
    }
    let mut doc = json!({
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [node],
        "meshes": [{"primitives": [prim]}],
        "accessors": accessors,
        "bufferViews": views,
    });
    if let (Some(d), Some(e)) = (doc.as_object_mut(), extra.as_object()) {
        for (k, v) in e {
            d.insert(k.clone(), v.clone());
        }
    }
    gltf_with_buffers(doc, &[bin])
}

/// A flat-shaded cube with no NORMAL at all (glTF clients draw it flat).
pub fn flat_cube() -> Vec<u8> {
    let (p, _, ix) = cube();
    one_primitive(
        &[("POSITION", p.as_flattened(), 3)],
        &ix,
        json!({"mesh": 0}),
        json!({}),
    )
}

/// The node matrix of [`hard_edge_cube`] (column-major): a rotation of 90°
/// about z after a scale of 2 along x, then a translation (1, 2, 3).
pub const HARD_EDGE_NODE: [f32; 16] = [
    0., 2., 0., 0., -1., 0., 0., 0., 0., 0., 1., 0., 1., 2., 3., 1.,
];

/// A cube with per-face (hard-edge) authored normals, the +z face's normals
/// flipped inwards, under the node [`HARD_EDGE_NODE`].
pub fn hard_edge_cube() -> Vec<u8> {
    let (p, mut n, ix) = cube();
    for v in &mut n[16..20] {
        *v = v.map(|c| -c);
    }
    one_primitive(
        &[
            ("POSITION", p.as_flattened(), 3),
            ("NORMAL", n.as_flattened(), 3),
        ],
        &ix,
        json!({"mesh": 0, "matrix": HARD_EDGE_NODE}),
        json!({}),
    )
}

/// A 5×5 grid in z = 0.1·sin(x)·cos(y) with NORMAL, TANGENT (handedness −1:
/// u runs along −x), TEXCOORD_0 and a material whose normal texture is a
/// data-URI PNG.
pub fn normal_mapped_grid() -> Vec<u8> {
    let m = 5;
    let (mut p, mut n, mut t, mut uv, mut ix) = (vec![], vec![], vec![], vec![], vec![]);
    for j in 0..m {
        for i in 0..m {
            let (x, y) = (i as f32 * 0.5 - 1.0, j as f32 * 0.5 - 1.0);
            let z = 0.1 * x.sin() * y.cos();
            p.extend([x, y, z]);
            // Surface (x, y, z(x, y)): tangent along −x (u), normal ∝ (−zx, −zy, 1).
            let (zx, zy) = (0.1 * x.cos() * y.cos(), -0.1 * x.sin() * y.sin());
            let nl = (zx * zx + zy * zy + 1.0).sqrt();
            n.extend([-zx / nl, -zy / nl, 1.0 / nl]);
            let tl = (1.0 + zx * zx).sqrt();
            t.extend([-1.0 / tl, 0.0, -zx / tl, -1.0]);
            uv.extend([1.0 - i as f32 / (m - 1) as f32, j as f32 / (m - 1) as f32]);
        }
    }
    for j in 0..m - 1 {
        for i in 0..m - 1 {
            let a = (j * m + i) as u16;
            ix.extend([
                a,
                a + 1,
                a + m as u16 + 1,
                a,
                a + m as u16 + 1,
                a + m as u16,
            ]);
        }
    }
    one_primitive(
        &[
            ("POSITION", &p, 3),
            ("NORMAL", &n, 3),
            ("TANGENT", &t, 4),
            ("TEXCOORD_0", &uv, 2),
        ],
        &ix,
        json!({"mesh": 0}),
        json!({
            "materials": [{"normalTexture": {"index": 0}, "pbrMetallicRoughness": {"metallicFactor": 0}}],
            "textures": [{"source": 0}],
            "images": [{"uri": format!("data:image/png;base64,{PNG_1X1}")}],
        }),
    )
}

/// The assets above by name.
pub fn authored_assets() -> Vec<(&'static str, Vec<u8>)> {
    vec![
        ("flat-cube", flat_cube()),
        ("hard-edge-cube", hard_edge_cube()),
        ("normal-mapped-grid", normal_mapped_grid()),
    ]
}
