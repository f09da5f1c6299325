//! The hostile-upload catalogue: glTF documents that break a rule of the
//! format (index counts, sparse indices, node hierarchy, version) or name
//! external files, each built here as a small JSON document with an embedded
//! buffer. Every one is refused with its exact status, problem kind and
//! `field` (a JSON pointer into the glTF), and stores nothing. External
//! image URIs are accepted as the client's own references and never read or
//! fetched.

mod common;

use std::io::ErrorKind;
use std::net::TcpListener;

use base64::Engine;
use common::*;
use serde_json::{json, Value};

/// A tetrahedron: POSITION (accessor 0, 4 vertices) and u16 indices
/// (accessor 1, 12), plus sparse data for POSITION after them (views 2, 3:
/// two u16 indices, then two VEC3 values), all in one data-URI buffer.
fn tetrahedron(sparse_indices: [u16; 2]) -> (Value, Vec<u8>) {
    let mut bin = Vec::new();
    for p in [[0f32, 0., 0.], [1., 0., 0.], [0., 1., 0.], [0., 0., 1.]] {
        for c in p {
            bin.extend_from_slice(&c.to_le_bytes());
        }
    }
    for i in [0u16, 2, 1, 0, 1, 3, 0, 3, 2, 1, 2, 3] {
        bin.extend_from_slice(&i.to_le_bytes());
    }
    for i in sparse_indices {
        bin.extend_from_slice(&i.to_le_bytes());
    }
    for c in [0.5f32, 0., 0., 0., 0.5, 0.] {
        bin.extend_from_slice(&c.to_le_bytes());
    }
    let doc = json!({
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1}]}],
        "buffers": [{"byteLength": bin.len()}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": 48, "target": 34962},
            {"buffer": 0, "byteOffset": 48, "byteLength": 24, "target": 34963},
            {"buffer": 0, "byteOffset": 72, "byteLength": 4},
            {"buffer": 0, "byteOffset": 76, "byteLength": 24}
        ],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3",
             "min": [0, 0, 0], "max": [1, 1, 1]},
            {"bufferView": 1, "componentType": 5123, "count": 12, "type": "SCALAR"}
        ]
    });
    (doc, bin)
}

/// The document as a `.gltf` body, its buffer embedded (unless it has a uri).
fn body(mut doc: Value, bin: &[u8]) -> Vec<u8> {
    if doc["buffers"][0].get("uri").is_none() {
        let b64 = base64::engine::general_purpose::STANDARD.encode(bin);
        doc["buffers"][0]["uri"] = json!(format!("data:application/octet-stream;base64,{b64}"));
    }
    serde_json::to_vec(&doc).unwrap()
}

fn with_sparse(indices: [u16; 2]) -> Vec<u8> {
    let (mut doc, bin) = tetrahedron(indices);
    doc["accessors"][0]["sparse"] = json!({
        "count": 2,
        "indices": {"bufferView": 2, "componentType": 5123},
        "values": {"bufferView": 3}
    });
    body(doc, &bin)
}

fn edited(f: impl FnOnce(&mut Value)) -> Vec<u8> {
    let (mut doc, bin) = tetrahedron([1, 2]);
    f(&mut doc);
    body(doc, &bin)
}

async fn post_gltf(app: &TestApp, bytes: Vec<u8>) -> reqwest::Response {
    app.client
        .post(app.at("/v1/templates?name=hostile"))
        .header("content-type", "model/gltf+json")
        .body(bytes)
        .send()
        .await
        .unwrap()
}

/// Nothing connected to the listener (non-blocking accept finds no one).
fn assert_never_contacted(l: &TcpListener) {
    match l.accept() {
        Err(e) if e.kind() == ErrorKind::WouldBlock => {}
        Ok((_, peer)) => panic!("the server connected to the test listener from {peer}"),
        Err(e) => panic!("accept: {e}"),
    }
}

#[tokio::test]
async fn hostile_gltf_uploads_are_refused_where_they_break_the_rules() {
    let app = spawn_app().await;
    let dir = TempDir::new("hostile");
    let secret = b"SECRET-BYTES-OF-A-LOCAL-FILE-0123456789";
    let local = dir.path().join("tet.bin");
    std::fs::write(&local, secret).unwrap();
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    listener.set_nonblocking(true).unwrap();
    let port = listener.local_addr().unwrap().port();
    let external = |uri: String| {
        edited(move |d| {
            d["buffers"][0]["uri"] = json!(uri);
        })
    };
    let (_, before) = app.get_json("/v1/templates").await;

    // (what, body, status, kind, field)
    let cases: Vec<(&str, Vec<u8>, u16, &str, &str)> = vec![
        (
            "TRIANGLES with 11 indices",
            edited(|d| d["accessors"][1]["count"] = json!(11)),
            422,
            "invalid-mesh",
            "/accessors/1/count",
        ),
        (
            "TRIANGLES without indices, 4 vertices",
            edited(|d| {
                d["meshes"][0]["primitives"][0]
                    .as_object_mut()
                    .unwrap()
                    .remove("indices");
            }),
            422,
            "invalid-mesh",
            "/accessors/0/count",
        ),
        (
            "TRIANGLE_STRIP with 2 indices",
            edited(|d| {
                d["meshes"][0]["primitives"][0]["mode"] = json!(5);
                d["accessors"][1]["count"] = json!(2);
            }),
            422,
            "invalid-mesh",
            "/accessors/1/count",
        ),
        (
            "TRIANGLE_FAN with 2 indices",
            edited(|d| {
                d["meshes"][0]["primitives"][0]["mode"] = json!(6);
                d["accessors"][1]["count"] = json!(2);
            }),
            422,
            "invalid-mesh",
            "/accessors/1/count",
        ),
        (
            "sparse index = count",
            with_sparse([1, 4]),
            422,
            "invalid-mesh",
            "/accessors/0/sparse/indices",
        ),
        (
            "sparse indices decreasing",
            with_sparse([2, 1]),
            422,
            "invalid-mesh",
            "/accessors/0/sparse/indices",
        ),
        (
            "sparse index repeated",
            with_sparse([3, 3]),
            422,
            "invalid-mesh",
            "/accessors/0/sparse/indices",
        ),
        (
            "a node its own child",
            edited(|d| d["nodes"][0]["children"] = json!([0])),
            422,
            "invalid-mesh",
            "/nodes/0/children/0",
        ),
        (
            "a cycle of two nodes",
            edited(|d| d["nodes"] = json!([{"mesh": 0, "children": [1]}, {"children": [0]}])),
            422,
            "invalid-mesh",
            "/nodes/1/children/0",
        ),
        (
            "a node with two parents",
            edited(|d| {
                d["nodes"] = json!([{"children": [2]}, {"children": [2]}, {"mesh": 0}]);
                d["scenes"][0]["nodes"] = json!([0, 1]);
            }),
            422,
            "invalid-mesh",
            "/nodes/1/children/0",
        ),
        (
            "a child listed twice",
            edited(|d| d["nodes"] = json!([{"children": [1, 1]}, {"mesh": 0}])),
            422,
            "invalid-mesh",
            "/nodes/0/children/1",
        ),
        (
            "asset.version 1.0",
            edited(|d| d["asset"]["version"] = json!("1.0")),
            422,
            "unsupported-mesh",
            "/asset/version",
        ),
        (
            "asset.version 3.0",
            edited(|d| d["asset"]["version"] = json!("3.0")),
            422,
            "unsupported-mesh",
            "/asset/version",
        ),
        (
            "asset.version not MAJOR.MINOR",
            edited(|d| d["asset"]["version"] = json!("2")),
            422,
            "invalid-mesh",
            "/asset/version",
        ),
        (
            "asset.minVersion 2.1",
            edited(|d| d["asset"]["minVersion"] = json!("2.1")),
            422,
            "unsupported-mesh",
            "/asset/minVersion",
        ),
        (
            "external buffer, relative path of an existing file",
            external(local.display().to_string()),
            422,
            "unsupported-mesh",
            "/buffers/0/uri",
        ),
        (
            "external buffer, file: URI",
            external(format!("file://{}", local.display())),
            422,
            "unsupported-mesh",
            "/buffers/0/uri",
        ),
        (
            "external buffer, http: URI",
            external(format!("http://127.0.0.1:{port}/tet.bin")),
            422,
            "unsupported-mesh",
            "/buffers/0/uri",
        ),
    ];
    for (what, bytes, status, kind, field) in cases {
        let r = post_gltf(&app, bytes).await;
        let p = problem(r, status, kind).await;
        assert_eq!(p["field"], json!(field), "{what}: {p}");
        let (_, now) = app.get_json("/v1/templates").await;
        assert_eq!(now, before, "{what}: nothing stored");
    }
    assert_never_contacted(&listener);
    // The unedited document is accepted: the refusals are the edits'.
    let (doc, bin) = tetrahedron([1, 2]);
    upload(&app, body(doc, &bin), "model/gltf+json", "tet").await;
    upload(&app, with_sparse([1, 3]), "model/gltf+json", "sparse").await;
    app.stop().await;
}

#[tokio::test]
async fn external_image_uris_are_kept_and_never_read_or_fetched() {
    let app = spawn_app().await;
    let dir = TempDir::new("hostile-images");
    let secret = b"\x89PNG-SECRET-BYTES-OF-A-LOCAL-IMAGE-0123456789";
    let local = dir.path().join("texture.png");
    std::fs::write(&local, secret).unwrap();
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    listener.set_nonblocking(true).unwrap();
    let port = listener.local_addr().unwrap().port();
    let uris = [
        local.display().to_string(),
        "texture.png".to_string(),
        format!("file://{}", local.display()),
        format!("http://127.0.0.1:{port}/x.png"),
    ];
    let sent = edited(|d| {
        d["images"] = json!(uris.iter().map(|u| json!({"uri": u})).collect::<Vec<_>>());
        d["textures"] = json!([{"source": 0}]);
        d["materials"] = json!([{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}]);
        d["meshes"][0]["primitives"][0]["material"] = json!(0);
    });
    let t = upload(&app, sent, "model/gltf+json", "textured").await;
    let s = app
        .session(json!({"template": t["id"], "method": "laplacian"}))
        .await;
    let id = s["id"].as_str().unwrap();
    for format in ["glb", "gltf"] {
        let r = app
            .get(&format!("/v1/sessions/{id}/mesh?format={format}"))
            .await;
        assert_eq!(r.status(), 200);
        let bytes = r.bytes().await.unwrap();
        assert!(
            !bytes.windows(secret.len()).any(|w| w == secret),
            "{format}: the answer holds the file's bytes"
        );
        let doc = if format == "glb" {
            let n = u32::from_le_bytes(bytes[12..16].try_into().unwrap()) as usize;
            serde_json::from_slice::<Value>(&bytes[20..20 + n]).unwrap()
        } else {
            serde_json::from_slice::<Value>(&bytes).unwrap()
        };
        let kept: Vec<&str> = doc["images"]
            .as_array()
            .unwrap()
            .iter()
            .map(|i| i["uri"].as_str().unwrap())
            .collect();
        assert_eq!(
            kept,
            uris.iter().map(String::as_str).collect::<Vec<_>>(),
            "{format}"
        );
    }
    assert_never_contacted(&listener);
    app.stop().await;
}
