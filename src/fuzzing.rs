//! Entry points for the fuzz targets (`fuzz/`) and their replay test
//! (`tests/fuzz_corpus.rs`): one function per target, from raw bytes through
//! the code path the HTTP handlers run, to a validated typed value.
//!
//! Each function returns `Ok(())` when the input is accepted and the
//! problem+json answer the service would give when it is refused. It
//! **panics** when a property fails, so that libFuzzer reports it:
//!
//! - a refusal is always a 4xx (a bad input is never a 5xx);
//! - an imported mesh has finite positions, exports as GLB and as `.gltf`,
//!   and the exported GLB imports again with the same solver vertices (as
//!   f32, in order) and face count;
//! - an accepted body yields finite values only (selectors, targets, the
//!   resolved handle targets, processed strokes, pins and the alignment).
//!
//! Nothing here stores anything: the templates are the built-ins, and the
//! session records are built in memory once per process.

use std::collections::HashMap;
use std::sync::OnceLock;

use crate::api::error::from_service;
use crate::api::extract::json_value;
use crate::api::parse;
use crate::api::ApiError;
use crate::config::{Config, Limits};
use crate::deform::Layout;
use crate::mesh::io::{ExportFormat, Format};
use crate::mesh::templates::BUILTIN_IDS;
use crate::session::sessions::new_record;
use crate::session::sketch::{process_sketch, sketch_error};
use crate::session::sketch_spec::SketchSpec;
use crate::session::spec::{constraint_error, constraints, resolve_handles};
use crate::session::{Error, Selector, SessionRecord, Target, Template};

/// Retry-After of the mapped errors (irrelevant to the properties).
const RETRY: u64 = 1;

/// The service's default limits (`config/default.toml`).
fn limits() -> &'static Limits {
    static LIMITS: OnceLock<Limits> = OnceLock::new();
    LIMITS.get_or_init(|| Config::default().limits)
}

/// The built-in templates, by id, built once.
fn builtins() -> &'static HashMap<&'static str, Template> {
    static TEMPLATES: OnceLock<HashMap<&'static str, Template>> = OnceLock::new();
    TEMPLATES.get_or_init(|| {
        BUILTIN_IDS
            .iter()
            .filter_map(|&id| Some((id, Template::builtin(id)?)))
            .collect()
    })
}

fn builtin(id: &str) -> &'static Template {
    builtins()
        .get(id)
        .unwrap_or_else(|| panic!("built-in template {id:?} is missing"))
}

/// A session record opened on a built-in by a body that must be accepted.
fn session(body: &str) -> (&'static Template, SessionRecord) {
    let v = json_value(body.as_bytes()).expect("the session body is JSON");
    let spec = parse::session_create(&v, limits()).expect("the session body is valid");
    let t = builtin(&spec.template);
    let record = new_record(&spec, t).expect("the session body resolves");
    (t, record)
}

/// The session the handle updates run against: ARAP on `bar` with its
/// bottom end anchored (the README's session).
fn handles_session() -> &'static (&'static Template, SessionRecord) {
    static S: OnceLock<(&'static Template, SessionRecord)> = OnceLock::new();
    S.get_or_init(|| {
        session(
            r#"{"template": "bar", "method": "arap", "iterations": 10,
                "anchors": {"box": {"min": [-1, -0.01, -1], "max": [1, 0.05, 1]}}}"#,
        )
    })
}

/// The session the sketch updates run against: ARAP on `cylinder` (the
/// README's sketch example, whose correspondences name its vertices).
fn sketch_session() -> &'static (&'static Template, SessionRecord) {
    static S: OnceLock<(&'static Template, SessionRecord)> = OnceLock::new();
    S.get_or_init(|| session(r#"{"template": "cylinder", "method": "arap"}"#))
}

/// Panic unless a refusal is a client error; hand it back.
fn client_error(e: ApiError) -> ApiError {
    assert!(
        e.status.is_client_error(),
        "bad input answered {} (not a 4xx): {e:?}",
        e.status
    );
    e
}

fn service_error(e: Error) -> ApiError {
    client_error(from_service(e, RETRY))
}

fn assert_finite<'a>(what: &str, values: impl IntoIterator<Item = &'a f64>) {
    for x in values {
        assert!(
            x.is_finite(),
            "accepted {what} holds a non-finite value {x}"
        );
    }
}

fn assert_selector_finite(s: &Selector) {
    match s {
        Selector::Vertices(_) => {}
        Selector::Sphere { center, radius } => {
            assert_finite("sphere", center.iter().chain([radius]))
        }
        Selector::Box { min, max } => assert_finite("box", min.iter().chain(max)),
    }
}

fn import(bytes: &[u8], content_type: &str) -> Result<(), ApiError> {
    let max = limits().max_vertices;
    let t = Template::import(
        String::new(),
        String::new(),
        Some(content_type),
        bytes,
        max,
        1,
    )
    .map_err(|e| service_error(e.into()))?;
    assert_finite("mesh", t.mesh.positions.iter().flatten());
    let glb = t
        .asset
        .export_rest(ExportFormat::Glb)
        .unwrap_or_else(|e| panic!("an imported mesh does not export as GLB: {e}"));
    t.asset
        .export_rest(ExportFormat::Gltf)
        .unwrap_or_else(|e| panic!("an imported mesh does not export as .gltf: {e}"));
    let again = Template::import(String::new(), String::new(), None, &glb, max, 2)
        .unwrap_or_else(|e| panic!("the exported GLB of an imported mesh does not import: {e}"));
    let as_stored = |t: &Template| -> Vec<[f32; 3]> {
        t.mesh
            .positions
            .iter()
            .map(|p| p.map(|c| c as f32))
            .collect()
    };
    assert_eq!(
        again.mesh.triangles.len(),
        t.mesh.triangles.len(),
        "the exported GLB imports with another face count"
    );
    assert!(
        as_stored(&again) == as_stored(&t),
        "the exported GLB imports with other solver vertices ({} for {})",
        again.mesh.vertex_count(),
        t.mesh.vertex_count()
    );
    Ok(())
}

/// `POST /v1/templates` with `Content-Type: model/gltf-binary`.
pub fn import_glb(bytes: &[u8]) -> Result<(), ApiError> {
    import(bytes, Format::Glb.media_type())
}

/// `POST /v1/templates` with `Content-Type: model/gltf+json`.
pub fn import_gltf(bytes: &[u8]) -> Result<(), ApiError> {
    import(bytes, Format::Gltf.media_type())
}

/// `POST /v1/templates` with `Content-Type: model/obj`.
pub fn import_obj(bytes: &[u8]) -> Result<(), ApiError> {
    import(bytes, Format::Obj.media_type())
}

/// `POST /v1/templates` with `Content-Type: model/off`.
pub fn import_off(bytes: &[u8]) -> Result<(), ApiError> {
    import(bytes, Format::Off.media_type())
}

/// `POST /v1/sessions`: the body parsed, its template looked up among the
/// built-ins, anchors and ROI resolved into a session record.
pub fn session_create(bytes: &[u8]) -> Result<(), ApiError> {
    let v = json_value(bytes).map_err(client_error)?;
    let spec = parse::session_create(&v, limits()).map_err(client_error)?;
    assert!(
        spec.tolerance.is_finite(),
        "accepted a non-finite tolerance"
    );
    for s in spec.anchors.iter().chain(&spec.roi) {
        assert_selector_finite(s);
    }
    let t = builtins().get(spec.template.as_str()).ok_or_else(|| {
        service_error(Error::TemplateNotFound {
            id: spec.template.clone(),
            at: Some(crate::session::Location::Template),
        })
    })?;
    let record = new_record(&spec, t).map_err(service_error)?;
    let n = t.mesh.vertex_count();
    for v in record.anchors.iter().chain(record.roi.iter().flatten()) {
        assert!(
            (*v as usize) < n,
            "accepted vertex {v} of a {n}-vertex mesh"
        );
    }
    Ok(())
}

/// `PUT /v1/sessions/{id}/handles` on an ARAP session of `bar`: the body
/// parsed, the handles resolved against the rest pose and anchors, and the
/// constraints through the engine's `Layout::resolve` (index range, finite
/// targets, the ROI).
pub fn handles_update(bytes: &[u8]) -> Result<(), ApiError> {
    let (t, record) = handles_session();
    let v = json_value(bytes).map_err(client_error)?;
    let spec = parse::handles_update(&v).map_err(client_error)?;
    for h in &spec.handles {
        assert_selector_finite(&h.selector);
        match &h.target {
            Target::Translation(x) => assert_finite("translation", x),
            Target::Transform(m) => assert_finite("transform", m),
            Target::Positions(p) => assert_finite("positions", p.iter().flatten()),
        }
    }
    assert_finite("weight", spec.weight.map(|w| w.get()).iter());
    let rest = &t.mesh.positions;
    let handles = resolve_handles(rest, &record.anchors, &spec).map_err(service_error)?;
    let c = constraints(
        &record.anchors,
        record.roi.as_deref(),
        &handles,
        spec.weight,
        false,
    );
    Layout::resolve(rest, &t.topology, &c)
        .map_err(|e| service_error(constraint_error(e, &handles, &spec)))?;
    for h in &handles {
        assert_finite("handle targets", h.targets.iter().flatten());
        assert_finite("handle rotation", h.rotation.iter().flatten().flatten());
    }
    Ok(())
}

/// The parsed sketch and its processing on the sketch session: strokes
/// resampled and smoothed, correspondences snapped.
fn sketch(bytes: &[u8]) -> Result<(SketchSpec, crate::sketch::fit::Sketch), ApiError> {
    let (t, _) = sketch_session();
    let v = json_value(bytes).map_err(client_error)?;
    let spec = parse::sketch_update(&v).map_err(client_error)?;
    for s in &spec.strokes {
        assert_finite("stroke", s.points.iter().flatten());
    }
    for c in &spec.correspondences {
        assert_finite("correspondence", &c.point);
    }
    assert_finite("weights", [&spec.weights.alpha, &spec.weights.beta]);
    let sketch = process_sketch(&spec, t.mesh.vertex_count()).map_err(service_error)?;
    for s in &sketch.strokes {
        assert_finite(
            "processed stroke",
            s.points()
                .iter()
                .chain(s.tangents())
                .chain(s.normals())
                .flatten(),
        );
    }
    for p in &sketch.pins {
        assert_finite("pin", p.point.iter().chain(&p.normal));
    }
    assert_finite("view frame", sketch.frame.rotation.iter());
    assert_finite("view frame", sketch.frame.origin.iter());
    Ok((spec, sketch))
}

/// The similarity of the pins on the session's rest pose, about its
/// centroid (what `/align` applies).
fn align(sketch: &crate::sketch::fit::Sketch) -> Result<(), ApiError> {
    let (t, _) = sketch_session();
    let p = &t.mesh.positions;
    let n = p.len() as f64;
    let mut centroid = [0.0; 3];
    for q in p {
        for d in 0..3 {
            centroid[d] += q[d] / n;
        }
    }
    let a = sketch
        .align(p, centroid)
        .map_err(|e| service_error(sketch_error(e)))?;
    assert_finite("alignment", a.matrix().iter());
    assert_finite("alignment rms", [&a.rms, &a.similarity.scale]);
    Ok(())
}

/// `POST /v1/sessions/{id}/align` on an ARAP session of `cylinder`: the
/// body parsed, the sketch processed and the similarity fitted.
pub fn sketch_align(bytes: &[u8]) -> Result<(), ApiError> {
    let (_, sketch) = sketch(bytes)?;
    align(&sketch)
}

/// `POST /v1/sessions/{id}/strokes` on the same session, up to the fit
/// itself: the body parsed, the sketch processed, the similarity fitted
/// unless `align: false`, and the fit weight `β / α` checked.
pub fn sketch_strokes(bytes: &[u8]) -> Result<(), ApiError> {
    let (spec, sketch) = sketch(bytes)?;
    if spec.align {
        align(&sketch)?;
    }
    if !spec.strokes.is_empty() && spec.fit != crate::session::sketch_spec::Fit::None {
        crate::deform::Weight::new(spec.weights.beta / spec.weights.alpha).ok_or_else(|| {
            service_error(Error::Invalid {
                kind: "invalid-value",
                detail: "beta / alpha must be a finite number > 0".into(),
                at: None,
            })
        })?;
    }
    Ok(())
}
