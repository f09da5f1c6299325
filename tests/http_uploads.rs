//! Uploads over real HTTP: a Content-Type that disagrees with the body, a GLB
//! altered in transit, required extensions that leave the geometry alone
//! (accepted and kept in every answer) or change it (refused), and empty or
//! inverted box selectors. Every refusal is checked for its exact status,
//! problem+json body and `field`, and for storing nothing.

mod common;

use common::*;
use serde_json::{json, Value};

async fn post(app: &TestApp, content_type: Option<&str>, body: Vec<u8>) -> reqwest::Response {
    let mut req = app.client.post(app.at("/v1/templates?name=upload"));
    if let Some(ct) = content_type {
        req = req.header("content-type", ct);
    }
    req.body(body).send().await.unwrap()
}

async fn template_ids(app: &TestApp) -> Vec<String> {
    let (status, v) = app.get_json("/v1/templates").await;
    assert_eq!(status, 200);
    v["templates"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["id"].as_str().unwrap().to_string())
        .collect()
}

/// A refusal of an upload: exact status, kind, detail and field.
async fn refused(r: reqwest::Response, status: u16, kind: &str, detail: &str, field: &str) {
    let p = problem(r, status, kind).await;
    assert_eq!(p["detail"], json!(detail), "{p}");
    assert_eq!(p["field"], json!(field), "{p}");
}

#[tokio::test]
async fn a_content_type_that_disagrees_with_the_body_names_the_right_one() {
    let app = spawn_app().await;
    let before = template_ids(&app).await;
    let glb = std::fs::read(data_path("gltf/Box.glb")).unwrap();
    let gltf = std::fs::read(data_path("gltf/Box.gltf")).unwrap();
    let obj = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n".to_vec();
    let off =
        b"OFF\n4 4 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n".to_vec();
    let cases: Vec<(&str, &Vec<u8>, &str, &str)> = vec![
        (
            "image/png",
            &glb,
            "a binary glTF (GLB)",
            "model/gltf-binary",
        ),
        (
            "model/obj",
            &glb,
            "a binary glTF (GLB)",
            "model/gltf-binary",
        ),
        (
            "model/off",
            &glb,
            "a binary glTF (GLB)",
            "model/gltf-binary",
        ),
        (
            "model/gltf+json",
            &glb,
            "a binary glTF (GLB)",
            "model/gltf-binary",
        ),
        (
            "application/json",
            &glb,
            "a binary glTF (GLB)",
            "model/gltf-binary",
        ),
        (
            "model/gltf-binary",
            &gltf,
            "a glTF JSON document",
            "model/gltf+json",
        ),
        (
            "model/obj",
            &gltf,
            "a glTF JSON document",
            "model/gltf+json",
        ),
        ("model/off", &obj, "a Wavefront OBJ file", "model/obj"),
        (
            "application/json",
            &obj,
            "a Wavefront OBJ file",
            "model/obj",
        ),
        ("model/obj", &off, "an OFF file", "model/off"),
        ("text/html", &off, "an OFF file", "model/off"),
    ];
    for (ct, body, what, want) in cases {
        let r = post(&app, Some(ct), body.clone()).await;
        let detail = format!(
            "Content-Type {ct} does not match the body, which is {what}: send it as {want}"
        );
        refused(r, 415, "unsupported-media-type", &detail, "Content-Type").await;
    }
    // Parameters are not part of the type named back.
    let r = post(&app, Some("Model/OBJ; charset=utf-8"), glb.clone()).await;
    let detail = "Content-Type model/obj does not match the body, which is a binary glTF (GLB): send it as model/gltf-binary";
    refused(r, 415, "unsupported-media-type", detail, "Content-Type").await;
    // A type that names no mesh format over bytes that are none.
    let r = post(&app, Some("image/png"), vec![0x89, b'P', b'N', b'G', 0, 0]).await;
    let detail = "Content-Type image/png is not a mesh format: send model/gltf-binary, \
                  model/gltf+json, model/obj or model/off (text/plain and \
                  application/octet-stream are sniffed)";
    refused(r, 415, "unsupported-media-type", detail, "Content-Type").await;
    assert_eq!(template_ids(&app).await, before, "nothing stored");

    // Sniffed types and no Content-Type still read every format; so does a
    // .gltf sent as application/json.
    for (ct, body, vertices) in [
        (Some("text/plain"), &glb, 8),
        (Some("application/octet-stream"), &glb, 8),
        (None, &glb, 8),
        (Some("application/json"), &gltf, 8),
        (None, &off, 4),
        (Some("text/plain"), &obj, 4),
    ] {
        let r = post(&app, ct, body.clone()).await;
        let status = r.status().as_u16();
        let v: Value = r.json().await.unwrap();
        assert_eq!(status, 201, "{ct:?}: {v}");
        assert_eq!(v["vertices"], json!(vertices), "{ct:?}: {v}");
    }
}

#[tokio::test]
async fn a_glb_altered_in_transit_is_malformed_with_the_way_to_send_it() {
    let app = spawn_app().await;
    let before = template_ids(&app).await;
    let glb = std::fs::read(data_path("gltf/Box.glb")).unwrap();
    // What `curl -d @Box.glb` sends: the file without its CR and LF bytes.
    let stripped: Vec<u8> = glb
        .iter()
        .copied()
        .filter(|b| *b != b'\r' && *b != b'\n')
        .collect();
    assert!(
        stripped.len() < glb.len(),
        "Box.glb has CR/LF bytes to lose"
    );
    let detail = format!(
        "glTF: GLB header length {} does not fit the {} bytes received; the file was \
         probably altered in transit: send it unchanged as binary (with curl, \
         --data-binary @file, not -d)",
        glb.len(),
        stripped.len()
    );
    for ct in ["model/gltf-binary", "application/octet-stream"] {
        let r = post(&app, Some(ct), stripped.clone()).await;
        let p = problem(r, 400, "malformed-mesh").await;
        assert_eq!(p["detail"], json!(detail), "{p}");
    }
    // A version word rewritten as well: still a damaged file, not a version.
    let mut garbled = stripped.clone();
    garbled[4..8].copy_from_slice(b"\x02ith");
    let r = post(&app, Some("model/gltf-binary"), garbled).await;
    let p = problem(r, 400, "malformed-mesh").await;
    let d = p["detail"].as_str().unwrap();
    assert!(d.contains("version 1752459522"), "{p}");
    assert!(d.contains("--data-binary @file"), "{p}");
    // A chunk length that disagrees with the bytes, the header length intact.
    let mut chunk = glb.clone();
    chunk[12..16].copy_from_slice(&u32::MAX.to_le_bytes());
    let r = post(&app, Some("model/gltf-binary"), chunk).await;
    let p = problem(r, 400, "malformed-mesh").await;
    assert!(
        p["detail"]
            .as_str()
            .unwrap()
            .contains("--data-binary @file"),
        "{p}"
    );
    // An intact GLB of another version is a version this service does not read.
    let mut v1 = glb.clone();
    v1[4..8].copy_from_slice(&1u32.to_le_bytes());
    let r = post(&app, Some("model/gltf-binary"), v1).await;
    let p = problem(r, 422, "unsupported-mesh").await;
    assert_eq!(
        p["detail"],
        json!("unsupported: GLB version 1 (only glTF 2.0 is read)"),
        "{p}"
    );
    assert_eq!(template_ids(&app).await, before, "nothing stored");
}

/// A 1×1 PNG.
const PNG: &str = "iVBORw0KGgoAAAANSUhEUgAAAAEAAAABCAYAAAAfFcSJAAAADUlEQVR42mP8z8BQDwAEhQGAhKmMIQAAAABJRU5ErkJggg==";

/// Box.gltf with a texture under KHR_texture_transform, material variants,
/// an emissive strength and a punctual light; the first two are required.
fn box_with_extensions() -> Value {
    let mut doc: Value =
        serde_json::from_slice(&std::fs::read(data_path("gltf/Box.gltf")).unwrap()).unwrap();
    doc["extensionsUsed"] = json!([
        "KHR_texture_transform",
        "KHR_materials_variants",
        "KHR_materials_emissive_strength",
        "KHR_lights_punctual"
    ]);
    doc["extensionsRequired"] = json!(["KHR_texture_transform", "KHR_materials_variants"]);
    doc["extensions"] = json!({
        "KHR_materials_variants": {"variants": [{"name": "red"}, {"name": "blue"}]},
        "KHR_lights_punctual": {"lights": [{"type": "point", "color": [1, 0.9, 0.8], "intensity": 20}]}
    });
    doc["images"] = json!([{"uri": format!("data:image/png;base64,{PNG}")}]);
    doc["samplers"] = json!([{"magFilter": 9728}]);
    doc["textures"] = json!([{"sampler": 0, "source": 0}]);
    doc["materials"] = json!([
        {
            "pbrMetallicRoughness": {
                "baseColorFactor": [0.8, 0, 0, 1],
                "baseColorTexture": {"index": 0, "extensions": {"KHR_texture_transform": {"offset": [0.5, 0], "rotation": 0.25, "scale": [2, 2]}}}
            },
            "emissiveFactor": [1, 0, 0],
            "extensions": {"KHR_materials_emissive_strength": {"emissiveStrength": 4}}
        },
        {"pbrMetallicRoughness": {"baseColorFactor": [0, 0, 0.8, 1]}}
    ]);
    doc["meshes"][0]["primitives"][0]["extensions"] = json!({
        "KHR_materials_variants": {"mappings": [{"material": 0, "variants": [0]}, {"material": 1, "variants": [1]}]}
    });
    doc["nodes"][0]["extensions"] = json!({"KHR_lights_punctual": {"light": 0}});
    doc
}

/// The JSON of a mesh answer (GLB JSON chunk or .gltf).
fn answer_json(bytes: &[u8]) -> Value {
    if bytes.starts_with(b"glTF") {
        let glb = gltf::binary::Glb::from_slice(bytes).unwrap();
        serde_json::from_slice(&glb.json).unwrap()
    } else {
        serde_json::from_slice(bytes).unwrap()
    }
}

/// Every extension object and list of `sent` is in `got`, unchanged.
fn assert_extensions_kept(sent: &Value, got: &Value, images: bool, what: &str) {
    let mut keys = vec![
        "/extensionsUsed",
        "/extensionsRequired",
        "/extensions",
        "/materials",
        "/textures",
        "/samplers",
        "/meshes/0/primitives/0/extensions",
        "/nodes/0/extensions",
    ];
    if images {
        keys.push("/images");
    }
    for k in keys {
        assert!(sent.pointer(k).is_some(), "{k} is in the upload");
        assert_eq!(got.pointer(k), sent.pointer(k), "{what}: {k}");
    }
}

#[tokio::test]
async fn required_extensions_that_leave_the_geometry_alone_are_kept() {
    let app = spawn_app().await;
    let doc = box_with_extensions();
    let t = upload(
        &app,
        serde_json::to_vec(&doc).unwrap(),
        "model/gltf+json",
        "ext",
    )
    .await;
    assert_eq!(t["vertices"], json!(8));
    let id = t["id"].as_str().unwrap().to_string();
    for format in ["gltf", "glb"] {
        let r = app
            .get(&format!("/v1/templates/{id}?format={format}"))
            .await;
        assert_eq!(r.status().as_u16(), 200);
        let got = answer_json(&r.bytes().await.unwrap());
        // In a GLB the PNG moves into the BIN chunk; in a .gltf it stays.
        assert_extensions_kept(&doc, &got, format == "gltf", &format!("rest {format}"));
    }
    // And in a deformed answer.
    let s = app
        .session(json!({"template": id, "method": "laplacian", "anchors": {"box": {"min": [-1, -1, -1], "max": [1, 1, -0.4]}}}))
        .await;
    let sid = s["id"].as_str().unwrap();
    for format in ["gltf", "glb"] {
        let r = app
            .client
            .put(app.at(&format!("/v1/sessions/{sid}/handles?format={format}")))
            .json(&json!({"handles": [{"box": {"min": [-1, -1, 0.4], "max": [1, 1, 1]}, "translation": [0, 0, 0.25]}]}))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status().as_u16(), 200);
        let got = answer_json(&r.bytes().await.unwrap());
        assert_extensions_kept(&doc, &got, format == "gltf", &format!("moved {format}"));
    }
}

#[tokio::test]
async fn extensions_that_change_the_geometry_are_refused_where_named() {
    let app = spawn_app().await;
    let before = template_ids(&app).await;
    let detail = |ext: &str, at: &str| {
        format!(
            "unsupported: extension {ext} (at {at}) compresses or quantizes the geometry, \
             which this service cannot read or rewrite; upload the asset without it"
        )
    };
    let draco = "KHR_draco_mesh_compression";
    let mut required = box_with_extensions();
    required["extensionsUsed"]
        .as_array_mut()
        .unwrap()
        .push(json!(draco));
    required["extensionsRequired"]
        .as_array_mut()
        .unwrap()
        .push(json!(draco));
    let r = post(
        &app,
        Some("model/gltf+json"),
        serde_json::to_vec(&required).unwrap(),
    )
    .await;
    let at = "/extensionsRequired/2";
    refused(r, 422, "unsupported-mesh", &detail(draco, at), at).await;

    let mut used = box_with_extensions();
    used["extensionsUsed"] = json!(["KHR_texture_transform", "EXT_meshopt_compression"]);
    let r = post(
        &app,
        Some("model/gltf+json"),
        serde_json::to_vec(&used).unwrap(),
    )
    .await;
    let at = "/extensionsUsed/1";
    refused(
        r,
        422,
        "unsupported-mesh",
        &detail("EXT_meshopt_compression", at),
        at,
    )
    .await;

    // Declared only on the primitive, as a glTF without the lists would.
    let mut on_primitive = box_with_extensions();
    on_primitive["meshes"][0]["primitives"][0]["extensions"][draco] =
        json!({"bufferView": 0, "attributes": {"POSITION": 0}});
    let r = post(
        &app,
        Some("model/gltf+json"),
        serde_json::to_vec(&on_primitive).unwrap(),
    )
    .await;
    let at = format!("/meshes/0/primitives/0/extensions/{draco}");
    refused(r, 422, "unsupported-mesh", &detail(draco, &at), &at).await;
    assert_eq!(template_ids(&app).await, before, "nothing stored");
}

#[tokio::test]
async fn an_empty_or_inverted_box_says_where_the_mesh_is() {
    let app = spawn_app().await;
    let (_, bar) = app.get_json("/v1/templates").await;
    let bar = bar["templates"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["id"] == "bar")
        .unwrap()
        .clone();
    let c = |k: &str, d: usize| bar["bbox"][k][d].as_f64().unwrap();
    let bounds = format!(
        "the mesh's bounding box is min [{}, {}, {}], max [{}, {}, {}]",
        c("min", 0),
        c("min", 1),
        c("min", 2),
        c("max", 0),
        c("max", 1),
        c("max", 2)
    );
    let r = app
        .post_json(
            "/v1/sessions",
            &json!({"template": "bar", "anchors": {"box": {"min": [-1, 0.5, -1], "max": [1, 0.2, 1]}}}),
        )
        .await;
    let detail = format!(
        "the box is inverted (min[1] = 0.5 > max[1] = 0.2) and selects no vertex; {bounds}"
    );
    refused(r, 422, "empty-selection", &detail, "/anchors/box").await;
    let r = app
        .post_json(
            "/v1/sessions",
            &json!({"template": "bar", "roi": {"box": {"min": [50, 50, 50], "max": [60, 60, 60]}}}),
        )
        .await;
    let detail = format!("the box selects no vertex; {bounds}");
    refused(r, 422, "empty-selection", &detail, "/roi/box").await;

    let s = app
        .session(json!({"template": "bar", "method": "laplacian"}))
        .await;
    let id = s["id"].as_str().unwrap();
    let before = app.state(id).await;
    let r = app
        .put_handles(
            id,
            &json!({"handles": [{"vertices": [0], "translation": [0, 0, 0]}, {"box": {"min": [2, 2, 2], "max": [3, 3, 3]}, "translation": [0, 0, 1]}]}),
        )
        .await;
    refused(r, 422, "empty-selection", &detail, "/handles/1/box").await;
    assert_eq!(app.state(id).await, before, "nothing changed");
}
