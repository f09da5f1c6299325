//! Keeps `proto/openapi.yaml` honest against the crate and the live server.
//!
//! The spec is read with `serde_norway` (YAML) into a `serde_json::Value`
//! and registered, whole, as one JSON Schema 2020-12 resource with the
//! `jsonschema` crate, so every schema is checked at its place in the spec
//! (by JSON pointer) and its `$ref`s resolve there. Then:
//! - static: version, the route list, operation ids, response descriptions,
//!   `$ref`s, every schema valid against a strict 2020-12 meta-schema (a
//!   misspelt keyword, which a validator would ignore, is an error), and
//!   every example valid against its schema;
//! - live (the real `deformd` binary on 127.0.0.1:0 with a temporary data dir,
//!   spoken to with `reqwest`): every spec route is served (not the router's
//!   no-route answer, not 405), methods outside the spec are not, every
//!   request-body example is accepted against the built-in `bar` template, an
//!   unknown field is rejected where the spec says
//!   `additionalProperties: false` (a 422 naming the field), and the answers
//!   and their headers validate against the spec's response schemas (formats
//!   such as `date-time` included);
//! - sketches (`/align`, `/strokes`), live: each example on a fresh `bar`
//!   session is answered with its figures (`alignment`, `fit`) in the JSON
//!   body and the same in the `Deformd-Alignment*` / `Deformd-Fit-*`
//!   headers, in JSON and GLB alike; the `/align` example `corners_xy` has its
//!   known answer (scale 1.5, rms 0); the session summary takes the
//!   alignment and the stored sketch; every refusal is a 422 naming its
//!   field, and a stale `If-Match` a 412.

mod common;

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use common::TempDir;
use jsonschema::{Draft, Registry, Validator};
use serde_json::{json, Value};

const SPEC_PATH: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/proto/openapi.yaml");

/// The URI the spec is registered under: schemas are referenced as
/// `SPEC_URI#<JSON pointer>`, and the spec's own `#/...` references resolve
/// against it.
const SPEC_URI: &str = "urn:deformd:openapi";

/// The URI of [`strict_dialect`].
const STRICT_URI: &str = "urn:deformd:strict-dialect";

/// The routes the service serves: (method, path). Must equal the spec's list.
const KNOWN_ROUTES: &[(&str, &str)] = &[
    ("GET", "/health"),
    ("GET", "/ready"),
    ("GET", "/metrics"),
    ("GET", "/v1/templates"),
    ("POST", "/v1/templates"),
    ("GET", "/v1/templates/{id}"),
    ("DELETE", "/v1/templates/{id}"),
    ("POST", "/v1/sessions"),
    ("GET", "/v1/sessions/{id}"),
    ("DELETE", "/v1/sessions/{id}"),
    ("GET", "/v1/sessions/{id}/mesh"),
    ("PUT", "/v1/sessions/{id}/handles"),
    ("POST", "/v1/sessions/{id}/align"),
    ("POST", "/v1/sessions/{id}/strokes"),
];

const HTTP_METHODS: &[&str] = &[
    "get", "put", "post", "delete", "patch", "head", "options", "trace",
];

// ---------------------------------------------------------------------------
// The spec and its schemas.

/// JSON Schema 2020-12 as OpenAPI 3.1 writes it (the 2020-12 vocabularies plus
/// OpenAPI's `example`, `discriminator`, `xml`, `externalDocs`), refusing any
/// other keyword. `$dynamicAnchor: meta` puts this schema in place of the
/// 2020-12 meta-schema for every subschema too, the way a dialect extends it
/// (JSON Schema 2020-12 Core §8.2.3.2; the OpenAPI 3.1 dialect does the same).
fn strict_dialect() -> Value {
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": STRICT_URI,
        "$dynamicAnchor": "meta",
        "$ref": "https://json-schema.org/draft/2020-12/schema",
        "properties": {
            "example": true,
            "discriminator": {"type": "object"},
            "xml": {"type": "object"},
            "externalDocs": {"type": "object"}
        },
        "unevaluatedProperties": false
    })
}

/// The parsed spec and a registry holding it (and [`strict_dialect`]).
struct Spec {
    doc: Value,
    registry: Registry<'static>,
}

fn spec() -> Spec {
    let src = std::fs::read_to_string(SPEC_PATH).expect("proto/openapi.yaml is readable");
    let doc: Value =
        serde_norway::from_str(&src).unwrap_or_else(|e| panic!("proto/openapi.yaml: {e}"));
    if let Some(out) = std::env::var_os("OPENAPI_JSON_OUT") {
        std::fs::write(out, serde_json::to_string_pretty(&doc).unwrap_or_default()).ok();
    }
    let registry = Registry::new()
        .draft(Draft::Draft202012)
        .add(SPEC_URI, doc.clone())
        .and_then(|r| r.add(STRICT_URI, strict_dialect()))
        .and_then(|r| r.prepare())
        .unwrap_or_else(|e| panic!("proto/openapi.yaml as a JSON Schema resource: {e}"));
    Spec { doc, registry }
}

/// `s` as one JSON pointer token (RFC 6901: `~` → `~0`, `/` → `~1`).
fn token(s: &str) -> String {
    s.replace('~', "~0").replace('/', "~1")
}

/// A JSON pointer as a URI fragment: the characters a fragment may not hold
/// (`{`, `}` of path templates among them) percent-encoded (RFC 3986 §3.5).
fn fragment(pointer: &str) -> String {
    let mut out = String::new();
    for b in pointer.bytes() {
        if b.is_ascii_alphanumeric() || b"-._~!$&'()*+,;=:@/?".contains(&b) {
            out.push(b as char);
        } else {
            out.push_str(&format!("%{b:02X}"));
        }
    }
    out
}

impl Spec {
    /// The value at a JSON pointer of the spec (`Null` when absent).
    fn at(&self, pointer: &str) -> &Value {
        self.doc.pointer(pointer).unwrap_or(&Value::Null)
    }

    /// Follows `$ref`-only objects (a response, parameter, header) from
    /// `pointer` to the pointer of their target.
    fn deref(&self, pointer: &str) -> String {
        let mut p = pointer.to_owned();
        for _ in 0..16 {
            match self.at(&p).get("$ref").and_then(Value::as_str) {
                Some(r) if r.starts_with('#') => p = r[1..].to_owned(),
                _ => break,
            }
        }
        p
    }

    /// A validator for `schema`, its references resolved in the registry;
    /// an error when it does not compile (an unresolvable `$ref`, a bad
    /// `pattern`).
    fn compile(&self, schema: &Value) -> Result<Validator, String> {
        jsonschema::draft202012::options()
            .with_registry(&self.registry)
            .should_validate_formats(true)
            .build(schema)
            .map_err(|e| format!("schema {schema}: {e}"))
    }

    /// [`compile`](Self::compile) the schema at `pointer` of the spec.
    fn compile_at(&self, pointer: &str) -> Result<Validator, String> {
        self.compile(&json!({ "$ref": format!("{SPEC_URI}#{}", fragment(pointer)) }))
    }

    fn validator_for(&self, schema: &Value) -> Validator {
        self.compile(schema).unwrap_or_else(|e| panic!("{e}"))
    }

    fn validator(&self, pointer: &str) -> Validator {
        self.compile_at(pointer).unwrap_or_else(|e| panic!("{e}"))
    }

    /// Why `v` is not valid against the schema at `pointer` (empty: valid).
    fn errors(&self, pointer: &str, v: &Value) -> Vec<String> {
        self.validator(pointer)
            .iter_errors(v)
            .map(|e| format!("at `{}`: {e}", e.instance_path()))
            .collect()
    }
}

/// JSON pointers of every schema of the spec: the `components.schemas`
/// entries and every `schema` of a parameter, header or media type.
fn schema_pointers(doc: &Value) -> Vec<String> {
    fn walk(v: &Value, at: &str, out: &mut Vec<String>) {
        let Some(m) = v.as_object() else {
            if let Some(a) = v.as_array() {
                for (i, x) in a.iter().enumerate() {
                    walk(x, &format!("{at}/{i}"), out);
                }
            }
            return;
        };
        for (k, x) in m {
            let here = format!("{at}/{}", token(k));
            match k.as_str() {
                "schema" => out.push(here),
                // Example payloads and the schemas below are not walked.
                "examples" | "example" | "schemas" => {}
                _ => walk(x, &here, out),
            }
        }
    }
    let mut out: Vec<String> = doc["components"]["schemas"]
        .as_object()
        .into_iter()
        .flatten()
        .map(|(name, _)| format!("/components/schemas/{}", token(name)))
        .collect();
    walk(doc, "", &mut out);
    out
}

#[test]
fn validator_rejects_what_the_contract_rejects() {
    let spec = spec();
    let handle = "/components/schemas/Handle";
    let ok = json!({"vertices": [1], "translation": [0, 0, 1]});
    assert_eq!(spec.errors(handle, &ok), Vec::<String>::new());
    for bad in [
        json!({"vertices": [1], "sphere": {"center": [0, 0, 0], "radius": 1}, "translation": [0, 0, 0]}),
        json!({"vertices": [1]}),
        json!({"vertices": [1], "translation": [0, 0, 0], "transform": vec![0; 16]}),
        json!({"vertices": [1], "translation": [0, 0, 0], "extra": 1}),
        json!({"vertices": [], "translation": [0, 0, 0]}),
        json!({"vertices": [-1], "translation": [0, 0, 0]}),
        json!({"vertices": [1], "transform": vec![0; 15]}),
        json!({"vertices": [1], "translation": [0, 0]}),
    ] {
        assert!(
            !spec.errors(handle, &bad).is_empty(),
            "{bad} should be invalid"
        );
    }
    let create = "/components/schemas/SessionCreate";
    for bad in [
        json!({}),
        json!({"template": "bar", "method": "nope"}),
        json!({"template": 1}),
    ] {
        assert!(
            !spec.errors(create, &bad).is_empty(),
            "{bad} should be invalid"
        );
    }
    assert!(spec
        .errors(create, &json!({"template": "bar", "method": "gradient"}))
        .is_empty());
    let update = "/components/schemas/HandlesUpdate";
    assert!(spec
        .errors(update, &json!({"handles": [], "weight": null}))
        .is_empty());
    assert!(!spec
        .errors(update, &json!({"handles": [], "weight": 0}))
        .is_empty());
    assert!(!spec
        .errors(update, &json!({"handles": [], "weight": "1"}))
        .is_empty());
    sketch_schemas_reject_what_the_parser_rejects(&spec);
    // The strict dialect refuses a misspelt keyword, at any depth.
    let strict = spec.validator_for(&json!({ "$ref": STRICT_URI }));
    assert!(strict.is_valid(&json!({"type": "object", "properties": {"a": {"minimum": 0}}})));
    assert!(!strict.is_valid(&json!({"type": "object", "requierd": ["a"]})));
    assert!(!strict.is_valid(&json!({"properties": {"a": {"minimun": 0}}})));
    assert!(!strict.is_valid(&json!({"items": {"type": "nope"}})));
    // `pattern` and `format` are checked.
    let if_match = "/components/parameters/IfMatch/schema";
    assert!(spec.errors(if_match, &json!("\"3\"")).is_empty());
    assert!(!spec.errors(if_match, &json!("3")).is_empty());
    let dt = spec.validator_for(&json!({"type": "string", "format": "date-time"}));
    assert!(dt.is_valid(&json!("2026-01-02T03:04:05Z")));
    assert!(!dt.is_valid(&json!("yesterday")));
}

/// `SketchUpdate` and the sketch answers: what the body parser refuses for
/// want of a mesh (ranges, the 4 correspondences an alignment needs) the
/// schema refuses too, and the answers must carry their figures.
fn sketch_schemas_reject_what_the_parser_rejects(spec: &Spec) {
    let sketch = "/components/schemas/SketchUpdate";
    let line = json!([{"points": [[0, 0], [1, 0]]}]);
    let pairs: Vec<Value> = (0..4)
        .map(|k| json!({"stroke": 0, "point": [k, 0], "vertex": k}))
        .collect();
    let three = json!(pairs[..3]);
    for ok in [
        json!({"strokes": line, "align": false}),
        json!({"strokes": line, "correspondences": pairs}),
        json!({"strokes": line, "correspondences": pairs, "align": true, "fit": "none"}),
        json!({"strokes": [], "align": false, "smoothing": {"lambda": 0.5, "mu": -0.53, "iterations": 1000}}),
        json!({"strokes": line, "align": false, "smoothing": {"iterations": 0}, "alpha": 1e-3, "beta": 5}),
        json!({"strokes": line, "align": false, "view": {"type": "orthographic", "eye": [0, 0, 5], "target": [0, 0, 0], "up": [0, 1, 0]}}),
    ] {
        assert_eq!(spec.errors(sketch, &ok), Vec::<String>::new(), "{ok}");
    }
    for bad in [
        // An alignment (the default) needs 4 correspondences.
        json!({"strokes": line}),
        json!({"strokes": line, "correspondences": three}),
        json!({"strokes": line, "correspondences": three, "align": true}),
        json!({"align": false}),
        json!({"strokes": [{"points": [[0, 0]]}], "align": false}),
        json!({"strokes": [{"points": [[0, 0], [1, 0, 2]]}], "align": false}),
        json!({"strokes": line, "align": false, "smoothing": {"lambda": 1.5}}),
        json!({"strokes": line, "align": false, "smoothing": {"iterations": 1001}}),
        json!({"strokes": line, "align": false, "smoothing": {"mu": 0.2}}),
        json!({"strokes": line, "align": false, "smoothing": {"mu": -1.5}}),
        json!({"strokes": line, "align": false, "alpha": 0}),
        json!({"strokes": line, "align": false, "beta": -1}),
        json!({"strokes": line, "align": false, "fit": "poisson"}),
        json!({"strokes": line, "align": false, "view": {"type": "plane", "plane": "xw"}}),
        json!({"strokes": line, "align": false, "colour": 1}),
        json!({"strokes": line, "align": "no"}),
    ] {
        assert!(
            !spec.errors(sketch, &bad).is_empty(),
            "{bad} should be invalid"
        );
    }

    let mesh = json!({"session": "s", "revision": 1, "refactorized": false,
        "positions": [[0, 0, 0]], "energy": null, "max_constraint_error": 0,
        "iterations": 1, "timings_ms": {"solve": 0.5}});
    let with = |extra: Value| {
        let mut m = mesh.clone();
        for (k, v) in extra.as_object().into_iter().flatten() {
            m[k] = v.clone();
        }
        m
    };
    let identity = json!([1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]);
    let alignment = json!({"matrix": identity, "scale": 1.0, "rms": 0.0, "coplanar": false});
    let fit = json!({"method": "gradient", "rms": 0.01, "matched": 12, "rounds": 1});
    let aligned = "/components/schemas/AlignMeshJson";
    let fitted = "/components/schemas/StrokesMeshJson";
    for (schema, ok) in [
        (aligned, with(json!({"alignment": alignment}))),
        (aligned, with(json!({"alignment": null}))),
        (fitted, with(json!({"alignment": alignment, "fit": fit}))),
        (fitted, with(json!({"alignment": null, "fit": fit}))),
    ] {
        assert_eq!(spec.errors(schema, &ok), Vec::<String>::new(), "{ok}");
    }
    let mut fifteen = alignment.clone();
    fifteen["matrix"] = json!(identity.as_array().map(|m| m[..15].to_vec()));
    let mut negative_rounds = fit.clone();
    negative_rounds["rounds"] = json!(-1);
    for (schema, bad) in [
        (aligned, mesh.clone()),
        (aligned, with(json!({"alignment": fifteen}))),
        (
            aligned,
            with(
                json!({"alignment": {"matrix": identity, "scale": 0, "rms": 0, "coplanar": false}}),
            ),
        ),
        (fitted, with(json!({"alignment": alignment}))),
        (
            fitted,
            with(json!({"alignment": null, "fit": negative_rounds})),
        ),
        (
            fitted,
            with(
                json!({"alignment": null, "fit": {"method": "poisson", "rms": 0, "matched": 0, "rounds": 1}}),
            ),
        ),
    ] {
        assert!(
            !spec.errors(schema, &bad).is_empty(),
            "{bad} should not be a {schema}"
        );
    }
    // A sketch refusal names its field.
    let refusal =
        "/components/responses/SketchUnprocessable/content/application~1problem+json/schema";
    let problem = json!({"type": "urn:x:too-few-correspondences", "title": "t", "status": 422});
    assert!(!spec.errors(refusal, &problem).is_empty());
    let mut named = problem.clone();
    named["field"] = json!("/correspondences");
    assert!(spec.errors(refusal, &named).is_empty());
}

// ---------------------------------------------------------------------------
// Static checks.

/// One operation of the spec.
struct Op {
    /// Upper case, e.g. `PUT`.
    method: String,
    path: String,
    /// JSON pointer of the operation object.
    pointer: String,
    op: Value,
}

/// Every operation in the spec.
fn operations(spec: &Spec) -> Vec<Op> {
    let mut ops = Vec::new();
    for (path, item) in spec.doc["paths"].as_object().expect("paths is a mapping") {
        for (method, op) in item.as_object().expect("a path item is a mapping") {
            if HTTP_METHODS.contains(&method.as_str()) {
                ops.push(Op {
                    method: method.to_uppercase(),
                    path: path.clone(),
                    pointer: format!("/paths/{}/{method}", token(path)),
                    op: op.clone(),
                });
            }
        }
    }
    ops
}

#[test]
fn spec_version_is_the_crate_version() {
    let spec = spec();
    assert_eq!(spec.doc["openapi"], "3.1.0");
    assert_eq!(spec.doc["info"]["version"], env!("CARGO_PKG_VERSION"));
    assert_eq!(
        spec.doc["info"]["license"]["name"],
        env!("CARGO_PKG_LICENSE")
    );
}

#[test]
fn spec_routes_are_the_known_routes() {
    let spec = spec();
    let mut in_spec: Vec<(String, String)> = operations(&spec)
        .into_iter()
        .map(|o| (o.method, o.path))
        .collect();
    let mut known: Vec<(String, String)> = KNOWN_ROUTES
        .iter()
        .map(|(m, p)| (m.to_string(), p.to_string()))
        .collect();
    in_spec.sort();
    known.sort();
    assert_eq!(in_spec, known);
}

#[test]
fn spec_is_internally_consistent() {
    let spec = spec();
    let mut ids = Vec::new();
    let mut problems = Vec::new();
    // Every $ref anywhere resolves.
    fn refs(v: &Value, out: &mut Vec<String>) {
        match v {
            Value::Object(m) => {
                if let Some(Value::String(r)) = m.get("$ref") {
                    out.push(r.clone());
                }
                m.values().for_each(|x| refs(x, out));
            }
            Value::Array(a) => a.iter().for_each(|x| refs(x, out)),
            _ => {}
        }
    }
    let mut all = Vec::new();
    refs(&spec.doc, &mut all);
    for r in &all {
        match r.strip_prefix('#') {
            Some(p) if spec.doc.pointer(p).is_some() => {}
            Some(_) => problems.push(format!("$ref {r} does not resolve")),
            None => problems.push(format!("$ref {r} is not local to the spec")),
        }
    }
    for o in operations(&spec) {
        let here = format!("{} {}", o.method, o.path);
        match o.op["operationId"].as_str() {
            Some(id) => ids.push(id.to_owned()),
            None => problems.push(format!("{here}: no operationId")),
        }
        let responses = o.op["responses"].as_object().cloned().unwrap_or_default();
        if responses.is_empty() {
            problems.push(format!("{here}: no responses"));
        }
        for (status, _) in responses {
            let resp = spec.at(&spec.deref(&format!("{}/responses/{status}", o.pointer)));
            if resp["description"]
                .as_str()
                .is_none_or(|d| d.trim().is_empty())
            {
                problems.push(format!("{here} {status}: no description"));
            }
            if status.parse::<u16>().is_err() {
                problems.push(format!("{here}: `{status}` is not a status code"));
            }
            let code: u16 = status.parse().unwrap_or(0);
            for (media, _) in resp["content"].as_object().into_iter().flatten() {
                if code >= 400 && media != "application/problem+json" {
                    problems.push(format!(
                        "{here} {status}: errors are application/problem+json, not {media}"
                    ));
                }
            }
        }
        // Every `{param}` in the path is declared as a path parameter.
        let item = format!("/paths/{}", token(&o.path));
        let mut declared = Vec::new();
        for base in [
            format!("{item}/parameters"),
            format!("{}/parameters", o.pointer),
        ] {
            for i in 0..spec.at(&base).as_array().map_or(0, Vec::len) {
                let p = spec.at(&spec.deref(&format!("{base}/{i}")));
                if p["in"] == "path" {
                    declared.extend(p["name"].as_str().map(str::to_owned));
                }
            }
        }
        for seg in o.path.split('/').filter(|s| s.starts_with('{')) {
            let name = seg.trim_matches(['{', '}']);
            if !declared.iter().any(|d| d == name) {
                problems.push(format!("{here}: path parameter `{name}` is not declared"));
            }
        }
    }
    let mut sorted = ids.clone();
    sorted.sort();
    sorted.dedup();
    if sorted.len() != ids.len() {
        problems.push(format!("operationIds are not unique: {ids:?}"));
    }
    // Every schema is a strict 2020-12 schema and compiles (its `$ref`s
    // resolve, its patterns are regular expressions).
    let strict = spec.validator_for(&json!({ "$ref": STRICT_URI }));
    let pointers = schema_pointers(&spec.doc);
    assert!(
        pointers.len() >= 40,
        "only {} schemas found",
        pointers.len()
    );
    for p in &pointers {
        for e in strict.iter_errors(spec.at(p)) {
            problems.push(format!("schema {p}: at `{}`: {e}", e.instance_path()));
        }
        if let Err(e) = spec.compile_at(p) {
            problems.push(format!("{p}: {e}"));
        }
    }
    assert!(problems.is_empty(), "{problems:#?}");
}

/// A request-body example: (operationId, media type, example name, value,
/// JSON pointer of the body schema).
struct RequestExample {
    op_id: String,
    media: String,
    name: String,
    value: Value,
    schema: String,
}

/// Every request-body example of the spec.
fn request_examples(spec: &Spec) -> Vec<RequestExample> {
    let mut out = Vec::new();
    for o in operations(spec) {
        let id = o.op["operationId"].as_str().unwrap_or_default().to_owned();
        for (media, content) in o.op["requestBody"]["content"]
            .as_object()
            .into_iter()
            .flatten()
        {
            let at = format!("{}/requestBody/content/{}", o.pointer, token(media));
            for (name, _) in content["examples"].as_object().into_iter().flatten() {
                let ex = spec.at(&spec.deref(&format!("{at}/examples/{}", token(name))));
                out.push(RequestExample {
                    op_id: id.clone(),
                    media: media.clone(),
                    name: name.clone(),
                    value: ex["value"].clone(),
                    schema: format!("{at}/schema"),
                });
            }
        }
    }
    out
}

#[test]
fn examples_validate_against_their_schemas() {
    let spec = spec();
    let examples = request_examples(&spec);
    assert!(
        examples.len() >= 10,
        "the spec should carry examples for every JSON body"
    );
    let mut problems = Vec::new();
    for x in &examples {
        for e in spec.errors(&x.schema, &x.value) {
            problems.push(format!("{} {} example `{}`: {e}", x.op_id, x.media, x.name));
        }
    }
    // Every JSON request body has at least one example.
    for o in operations(&spec) {
        if let Some(c) = o.op["requestBody"]["content"].get("application/json") {
            if c["examples"].as_object().is_none_or(|m| m.is_empty()) {
                problems.push(format!(
                    "{} {}: JSON request body without examples",
                    o.method, o.path
                ));
            }
        }
    }
    // Parameter examples too.
    let mut parameter_examples = 0;
    for (name, p) in spec.doc["components"]["parameters"]
        .as_object()
        .into_iter()
        .flatten()
    {
        let schema = format!("/components/parameters/{}/schema", token(name));
        for (ex_name, ex) in p["examples"].as_object().into_iter().flatten() {
            parameter_examples += 1;
            for e in spec.errors(&schema, &ex["value"]) {
                problems.push(format!("parameter {name} example `{ex_name}`: {e}"));
            }
        }
    }
    assert!(
        parameter_examples >= 3,
        "{parameter_examples} parameter examples"
    );
    assert!(problems.is_empty(), "{problems:#?}");
}

// ---------------------------------------------------------------------------
// The live server.

/// The `deformd` binary on 127.0.0.1:0 with a temporary data dir, and a
/// client for it.
struct Server {
    child: Child,
    base: String,
    client: reqwest::Client,
    _data_dir: TempDir,
}

impl Server {
    async fn start() -> Server {
        let data_dir = TempDir::new("openapi");
        let mut child = Command::new(env!("CARGO_BIN_EXE_deformd"))
            .env("DEFORMD_BIND", "127.0.0.1:0")
            .env("DEFORMD_DATA_DIR", data_dir.path())
            .env("DEFORMD_LOG", "warn")
            .env_remove("DEFORMD_AUTH_TOKENS")
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("spawn deformd");
        let stdout = child.stdout.take().expect("piped stdout");
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            // Keep draining stdout so the server never blocks on a full pipe.
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                if let Some(addr) = line.trim().strip_prefix("listening on ") {
                    let _ = tx.send(addr.to_owned());
                }
            }
        });
        let addr = tokio::task::spawn_blocking(move || rx.recv_timeout(Duration::from_secs(60)))
            .await
            .expect("stdout reader");
        let base = match addr {
            Ok(addr) => addr.trim_end_matches('/').to_owned(),
            Err(_) => {
                let _ = child.kill();
                let status = child.wait().ok();
                panic!(
                    "deformd printed no `listening on http://ADDR` within 60 s (exit: {status:?})"
                );
            }
        };
        let mut server = Server {
            child,
            base,
            client: reqwest::Client::new(),
            _data_dir: data_dir,
        };
        server.wait_ready().await;
        server
    }

    /// Polls `GET /ready` until 200: the server binds first and loads its
    /// templates and sessions after (503 `starting` until then).
    async fn wait_ready(&mut self) {
        let deadline = Instant::now() + Duration::from_secs(60);
        let mut last = String::new();
        while Instant::now() < deadline {
            if let Ok(Some(status)) = self.child.try_wait() {
                panic!("deformd exited ({status}) before answering GET /ready with 200");
            }
            let r = self
                .client
                .get(self.url("/ready"))
                .timeout(Duration::from_secs(5))
                .send()
                .await;
            match r {
                Ok(r) if r.status() == 200 => return,
                Ok(r) => last = r.status().to_string(),
                Err(e) => last = e.to_string(),
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        panic!(
            "deformd at {} never answered GET /ready with 200 (last: {last})",
            self.base
        );
    }

    fn url(&self, path: &str) -> String {
        format!("{}{}", self.base, path)
    }

    /// One request to `path`; the whole answer.
    async fn send(
        &self,
        method: &str,
        path: &str,
        headers: &[(&str, &str)],
        body: Option<Vec<u8>>,
    ) -> Answer {
        let url = self.url(path);
        let method = reqwest::Method::from_bytes(method.as_bytes()).expect("method");
        let mut req = self.client.request(method, &url);
        for (k, v) in headers {
            req = req.header(*k, *v);
        }
        if let Some(b) = body {
            req = req.body(b);
        }
        let resp = req.send().await.unwrap_or_else(|e| panic!("{url}: {e}"));
        let status = resp.status().as_u16();
        let headers = resp.headers().clone();
        let content_type = headers
            .get("content-type")
            .and_then(|v| v.to_str().ok())
            .unwrap_or("")
            .to_owned();
        let body = resp.bytes().await.map(|b| b.to_vec()).unwrap_or_default();
        Answer {
            status,
            content_type,
            headers,
            body,
        }
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

struct Answer {
    status: u16,
    content_type: String,
    headers: reqwest::header::HeaderMap,
    body: Vec<u8>,
}

impl Answer {
    fn json(&self) -> Value {
        serde_json::from_slice(&self.body).unwrap_or(Value::Null)
    }
    fn text(&self) -> String {
        String::from_utf8_lossy(&self.body)
            .chars()
            .take(600)
            .collect()
    }
}

fn media_type(content_type: &str) -> String {
    content_type
        .split(';')
        .next()
        .unwrap_or("")
        .trim()
        .to_ascii_lowercase()
}

/// Checks an answer against the operation's documented responses: the status is
/// documented, every documented header it carries holds a value of the
/// header's schema, the media type is one of its content types, and a JSON
/// body validates against its schema. Returns the problems found.
fn conformance(spec: &Spec, op: &Op, what: &str, a: &Answer) -> Vec<String> {
    if op.op["responses"].get(a.status.to_string()).is_none() {
        return vec![format!(
            "{what}: status {} is not documented: {}",
            a.status,
            a.text()
        )];
    }
    let resp = spec.deref(&format!("{}/responses/{}", op.pointer, a.status));
    let mut problems = header_problems(spec, &resp, what, a);
    let Some(content) = spec.at(&resp)["content"].as_object() else {
        if !a.body.is_empty() {
            problems.push(format!(
                "{what}: {} should have no body, got {}",
                a.status,
                a.text()
            ));
        }
        return problems;
    };
    let mt = media_type(&a.content_type);
    if !content.contains_key(&mt) {
        problems.push(format!(
            "{what}: {} answered `{}`, documented: {:?}",
            a.status,
            a.content_type,
            content.keys().collect::<Vec<_>>()
        ));
        return problems;
    }
    if mt.ends_with("json") {
        let body: Value = match serde_json::from_slice(&a.body) {
            Ok(v) => v,
            Err(e) => {
                problems.push(format!("{what}: body is not JSON ({e}): {}", a.text()));
                return problems;
            }
        };
        let schema = format!("{resp}/content/{}/schema", token(&mt));
        problems.extend(
            spec.errors(&schema, &body)
                .into_iter()
                .map(|e| format!("{what}: {} body {e}", a.status)),
        );
    } else if mt == "model/gltf-binary" && !a.body.starts_with(b"glTF") {
        problems.push(format!("{what}: GLB body does not start with `glTF`"));
    }
    problems
}

/// The documented headers of the response at `resp` that the answer carries,
/// each read the way OpenAPI 3.1 serializes a header (`simple` style: an
/// array is its items separated by `,`) and validated against its schema.
fn header_problems(spec: &Spec, resp: &str, what: &str, a: &Answer) -> Vec<String> {
    let mut problems = Vec::new();
    for (name, _) in spec.at(resp)["headers"].as_object().into_iter().flatten() {
        let Some(raw) = a.headers.get(name.to_ascii_lowercase()) else {
            continue;
        };
        let Ok(text) = raw.to_str() else {
            problems.push(format!("{what}: header {name} is not visible ASCII"));
            continue;
        };
        let header = spec.deref(&format!("{resp}/headers/{}", token(name)));
        let schema = format!("{header}/schema");
        let kind = spec.at(&spec.deref(&schema))["type"].clone();
        let item_kind = spec.at(&spec.deref(&schema))["items"]["type"].clone();
        let value = match kind.as_str() {
            Some("array") => {
                Value::Array(text.split(',').map(|t| wire_value(&item_kind, t)).collect())
            }
            _ => wire_value(&kind, text),
        };
        problems.extend(
            spec.errors(&schema, &value)
                .into_iter()
                .map(|e| format!("{what}: header {name}: {text:?} {e}")),
        );
    }
    problems
}

/// One header value (or array item) of JSON type `kind`: numbers and booleans
/// are parsed, as JSON, and left as a string when they do not parse (which
/// the schema then refuses).
fn wire_value(kind: &Value, text: &str) -> Value {
    match kind.as_str() {
        Some("number" | "integer" | "boolean") => {
            serde_json::from_str::<Value>(text).unwrap_or_else(|_| Value::String(text.to_owned()))
        }
        _ => Value::String(text.to_owned()),
    }
}

fn op_by_id(spec: &Spec, id: &str) -> Op {
    operations(spec)
        .into_iter()
        .find(|o| o.op["operationId"] == id)
        .unwrap_or_else(|| panic!("no operation {id}"))
}

/// `POST /v1/sessions` of a laplacian session on `bar`: (id, revision).
async fn bar_session(server: &Server) -> (String, Value) {
    let created = server
        .send(
            "POST",
            "/v1/sessions",
            &[
                ("content-type", "application/json"),
                ("accept", "application/json"),
            ],
            Some(br#"{"template": "bar", "method": "laplacian"}"#.to_vec()),
        )
        .await;
    assert_eq!(
        created.status,
        201,
        "create a session on bar: {}",
        created.text()
    );
    let v = created.json();
    let id = v["id"].as_str().expect("session id").to_owned();
    (id, v["revision"].clone())
}

/// Whether `op_id` is one of the two sketch operations (`/align`, `/strokes`).
fn is_sketch(op_id: &str) -> bool {
    op_id == "alignSession" || op_id == "addStrokes"
}

/// The request-body example `name` of `op_id`.
fn example(spec: &Spec, op_id: &str, name: &str) -> Value {
    request_examples(spec)
        .into_iter()
        .find(|x| x.op_id == op_id && x.name == name)
        .map(|x| x.value)
        .unwrap_or_else(|| panic!("{op_id} has no example `{name}`"))
}

/// The headers that carry a sketch answer's `alignment` (in this order:
/// matrix, scale, rms, coplanar) and its `fit` (rms, matched, rounds).
const ALIGNMENT_HEADERS: [&str; 4] = [
    "deformd-alignment",
    "deformd-alignment-scale",
    "deformd-alignment-rms",
    "deformd-alignment-coplanar",
];
const FIT_HEADERS: [&str; 3] = [
    "deformd-fit-rms",
    "deformd-fit-matched",
    "deformd-fit-rounds",
];

/// The figures of a sketch answer's headers, as the `alignment` and `fit` of
/// its JSON answer would hold them (`null` for a group that is absent; `fit`
/// without its `method`, which no header carries), or what does not parse.
fn header_figures(a: &Answer) -> Result<(Value, Value), String> {
    let get = |name: &str| -> Option<&str> { a.headers.get(name).and_then(|v| v.to_str().ok()) };
    let number = |name: &str| -> Result<Value, String> {
        let text = get(name).unwrap_or_default();
        match text.parse::<f64>() {
            Ok(x) if x.is_finite() => Ok(json!(x)),
            _ => Err(format!("{name}: {text:?} is not a finite number")),
        }
    };
    let count = |name: &str| -> Result<Value, String> {
        let text = get(name).unwrap_or_default();
        text.parse::<u64>()
            .map(|n| json!(n))
            .map_err(|_| format!("{name}: {text:?} is not a non-negative integer"))
    };
    let group = |names: &[&str]| -> Result<bool, String> {
        let present: Vec<&str> = names.iter().copied().filter(|n| get(n).is_some()).collect();
        match present.len() {
            0 => Ok(false),
            n if n == names.len() => Ok(true),
            _ => Err(format!("only {present:?} of {names:?}")),
        }
    };
    let alignment = if group(&ALIGNMENT_HEADERS)? {
        let text = get(ALIGNMENT_HEADERS[0]).unwrap_or_default();
        let matrix = text
            .split(',')
            .map(|t| t.parse::<f64>().ok().filter(|x| x.is_finite()))
            .collect::<Option<Vec<f64>>>()
            .filter(|m| m.len() == 16)
            .ok_or_else(|| format!("{}: {text:?} is not 16 numbers", ALIGNMENT_HEADERS[0]))?;
        let coplanar = match get(ALIGNMENT_HEADERS[3]) {
            Some("true") => true,
            Some("false") => false,
            other => return Err(format!("{}: {other:?}", ALIGNMENT_HEADERS[3])),
        };
        json!({
            "matrix": matrix,
            "scale": number(ALIGNMENT_HEADERS[1])?,
            "rms": number(ALIGNMENT_HEADERS[2])?,
            "coplanar": coplanar,
        })
    } else {
        Value::Null
    };
    let fit = if group(&FIT_HEADERS)? {
        json!({
            "rms": number(FIT_HEADERS[0])?,
            "matched": count(FIT_HEADERS[1])?,
            "rounds": count(FIT_HEADERS[2])?,
        })
    } else {
        Value::Null
    };
    Ok((alignment, fit))
}

/// Whether `b` holds every figure of `a` (numbers to 1e-9, relative), that
/// is: a header's figures are the JSON answer's, or two answers' agree.
fn same_figures(a: &Value, b: &Value) -> bool {
    match (a, b) {
        (Value::Number(x), Value::Number(y)) => {
            let (x, y) = (
                x.as_f64().unwrap_or(f64::NAN),
                y.as_f64().unwrap_or(f64::NAN),
            );
            (x - y).abs() <= 1e-9 * x.abs().max(y.abs()).max(1.0)
        }
        (Value::Array(x), Value::Array(y)) => {
            x.len() == y.len() && x.iter().zip(y).all(|(x, y)| same_figures(x, y))
        }
        (Value::Object(x), Value::Object(y)) => x
            .iter()
            .all(|(k, v)| y.get(k).is_some_and(|w| same_figures(v, w))),
        _ => a == b,
    }
}

/// Problems of a 200 answer to the sketch `request` sent to `op_id`: it
/// carries the alignment's figures exactly when the request aligns, the
/// fit's exactly on `/strokes`, and (for a JSON answer) its headers say what
/// its body says.
fn sketch_answer_problems(what: &str, op_id: &str, request: &Value, a: &Answer) -> Vec<String> {
    let (alignment, fit) = match header_figures(a) {
        Ok(f) => f,
        Err(e) => return vec![format!("{what}: sketch headers: {e}")],
    };
    let mut problems = Vec::new();
    let aligns = request["align"] != json!(false);
    if alignment.is_null() == aligns {
        problems.push(format!(
            "{what}: Deformd-Alignment headers {} (the request {} align)",
            if aligns { "missing" } else { "present" },
            if aligns { "does" } else { "does not" }
        ));
    }
    let fits = op_id == "addStrokes";
    if fit.is_null() == fits {
        problems.push(format!(
            "{what}: Deformd-Fit-* headers {}",
            if fits { "missing" } else { "present on /align" }
        ));
    }
    if media_type(&a.content_type) != "application/json" {
        return problems;
    }
    let body = a.json();
    if alignment.is_null() != body["alignment"].is_null()
        || !same_figures(&alignment, &body["alignment"])
    {
        problems.push(format!(
            "{what}: headers say alignment {alignment}, the body {}",
            body["alignment"]
        ));
    }
    if fits {
        if !same_figures(&fit, &body["fit"]) {
            problems.push(format!(
                "{what}: headers say fit {fit}, the body {}",
                body["fit"]
            ));
        }
        let method = request.get("fit").cloned().unwrap_or(json!("gradient"));
        if body["fit"]["method"] != method {
            problems.push(format!(
                "{what}: fit.method {} for a request with fit {method}",
                body["fit"]["method"]
            ));
        }
        let rounds = if method == json!("none") && request["strokes"] != json!([]) {
            0
        } else {
            1
        };
        if request["auto_correspond"] != json!(true) && body["fit"]["rounds"] != json!(rounds) {
            problems.push(format!(
                "{what}: {} rounds without auto_correspond",
                body["fit"]["rounds"]
            ));
        }
    }
    problems
}

#[tokio::test]
async fn every_spec_route_is_served_and_no_other_method_is() {
    let spec = spec();
    let server = Server::start().await;
    // The router's own answer for a path it does not serve.
    let fallback = server
        .send("GET", "/v1/no-such-route-from-openapi-test", &[], None)
        .await;
    assert_eq!(fallback.status, 404, "unknown path: {}", fallback.text());
    let fallback_type = fallback.json()["type"].clone();
    let is_fallback = |a: &Answer| a.status == 404 && a.json()["type"] == fallback_type;

    let mut problems = Vec::new();
    for o in operations(&spec) {
        let path = o.path.replace("{id}", "openapi-probe-unknown-id");
        let body = (o.method == "POST" || o.method == "PUT").then(|| b"{}".to_vec());
        let a = server
            .send(
                &o.method,
                &path,
                &[("content-type", "application/json")],
                body,
            )
            .await;
        if a.status == 405 || is_fallback(&a) {
            problems.push(format!(
                "{} {} is in the spec but not served: {} {}",
                o.method,
                o.path,
                a.status,
                a.text()
            ));
        }
    }
    for (path, item) in spec.doc["paths"].as_object().into_iter().flatten() {
        let probe = path.replace("{id}", "openapi-probe-unknown-id");
        for method in ["get", "put", "post", "delete", "patch"] {
            if item.get(method).is_some() {
                continue;
            }
            let a = server.send(&method.to_uppercase(), &probe, &[], None).await;
            if a.status != 405 && !is_fallback(&a) {
                problems.push(format!(
                    "{} {path} is served ({}) but not in the spec: {}",
                    method.to_uppercase(),
                    a.status,
                    a.text()
                ));
            }
        }
    }
    assert!(problems.is_empty(), "{problems:#?}");
}

#[tokio::test]
async fn request_examples_are_accepted_by_the_server() {
    let spec = spec();
    let server = Server::start().await;
    let mut problems = Vec::new();
    // A session on `bar` that the handle examples are sent to, one after the
    // other; each sketch example gets a session of its own, so that it is
    // a request on `bar` as the template is, not on what an earlier example
    // made of it.
    let (session, _) = bar_session(&server).await;

    for x in request_examples(&spec) {
        let op = op_by_id(&spec, &x.op_id);
        let what = format!("{} {} example `{}`", x.op_id, x.media, x.name);
        let body = match &x.value {
            Value::String(s) => s.clone().into_bytes(),
            v => serde_json::to_vec(v).unwrap_or_default(),
        };
        let sketch = is_sketch(&x.op_id);
        let path = match x.op_id.as_str() {
            "uploadTemplate" => format!("/v1/templates?name=example-{}", x.name),
            "createSession" => "/v1/sessions".to_owned(),
            "putHandles" => format!("/v1/sessions/{session}/handles"),
            _ if sketch => op.path.replace("{id}", &bar_session(&server).await.0),
            other => panic!("no request is known for the examples of {other}"),
        };
        let headers = [
            ("content-type", x.media.as_str()),
            ("accept", "application/json"),
        ];
        let a = server.send(&op.method, &path, &headers, Some(body)).await;
        if !(200..300).contains(&a.status) {
            problems.push(format!("{what}: answered {} {}", a.status, a.text()));
            continue;
        }
        problems.extend(conformance(&spec, &op, &what, &a));
        if sketch {
            problems.extend(sketch_answer_problems(&what, &x.op_id, &x.value, &a));
        }
        // Clean up what the example created, checking that works too.
        let created_path = match x.op_id.as_str() {
            "uploadTemplate" => Some("/v1/templates/"),
            "createSession" => Some("/v1/sessions/"),
            _ => None,
        };
        if let (Some(prefix), Some(id)) = (created_path, a.json()["id"].as_str()) {
            if a.headers.get("location").is_none() {
                problems.push(format!("{what}: 201 without Location"));
            }
            let d = server
                .send("DELETE", &format!("{prefix}{id}"), &[], None)
                .await;
            if d.status != 204 {
                problems.push(format!(
                    "{what}: DELETE {prefix}{id} answered {} {}",
                    d.status,
                    d.text()
                ));
            }
        }
        if x.op_id == "putHandles" || sketch {
            for h in ["etag", "deformd-revision", "server-timing"] {
                if a.headers.get(h).is_none() {
                    problems.push(format!("{what}: no {h} header"));
                }
            }
        }
    }
    assert!(problems.is_empty(), "{problems:#?}");
}

/// Where the spec says `additionalProperties: false`, the server rejects an unknown field.
#[tokio::test]
async fn unknown_fields_are_rejected_where_the_spec_forbids_them() {
    let spec = spec();
    let server = Server::start().await;
    let json_ct = [
        ("content-type", "application/json"),
        ("accept", "application/json"),
    ];
    let (session, revision) = bar_session(&server).await;

    let mut problems = Vec::new();
    for x in request_examples(&spec) {
        if x.media != "application/json" {
            continue;
        }
        let target = spec.at(&spec.deref(&x.schema));
        assert_eq!(
            target["additionalProperties"], false,
            "{}: the body schema forbids unknown fields",
            x.op_id
        );
        let mut value = x.value.clone();
        value["unexpected_field"] = json!(1);
        let op = op_by_id(&spec, &x.op_id);
        let path = match x.op_id.as_str() {
            "createSession" => "/v1/sessions".to_owned(),
            id if id == "putHandles" || is_sketch(id) => op.path.replace("{id}", &session),
            other => panic!("no request is known for {other}"),
        };
        let a = server
            .send(&op.method, &path, &json_ct, serde_json::to_vec(&value).ok())
            .await;
        let what = format!("{} example `{}` + unexpected_field", x.op_id, x.name);
        if a.status != 422 || a.json()["field"] != "/unexpected_field" {
            problems.push(format!(
                "{what}: answered {} (422 naming /unexpected_field expected) {}",
                a.status,
                a.text()
            ));
        }
        problems.extend(conformance(&spec, &op, &what, &a));
    }
    // Nothing changed in the session.
    let now = server
        .send("GET", &format!("/v1/sessions/{session}"), &json_ct, None)
        .await;
    assert_eq!(
        now.json()["revision"],
        revision,
        "rejected requests must not change the session"
    );
    assert!(problems.is_empty(), "{problems:#?}");
}

/// The read-only answers validate against their documented schemas, in every
/// negotiated format.
#[tokio::test]
async fn answers_conform_to_the_spec() {
    let spec = spec();
    let server = Server::start().await;
    let mut problems = Vec::new();
    let created = server
        .send(
            "POST",
            "/v1/sessions",
            &[("content-type", "application/json")],
            Some(br#"{"template": "bar", "method": "arap", "iterations": 3, "anchors": {"vertices": [0]}}"#.to_vec()),
        )
        .await;
    problems.extend(conformance(
        &spec,
        &op_by_id(&spec, "createSession"),
        "createSession",
        &created,
    ));
    // A new session has no alignment and no sketch.
    let identity = json!([1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]);
    let summary = created.json();
    if !same_figures(&identity, &summary["alignment"])
        || summary["strokes"] != 0
        || summary["correspondences"] != 0
    {
        problems.push(format!(
            "createSession: a new session's alignment {}, strokes {}, correspondences {}",
            summary["alignment"], summary["strokes"], summary["correspondences"]
        ));
    }
    let session = created.json()["id"]
        .as_str()
        .unwrap_or("missing")
        .to_owned();
    let session_path = format!("/v1/sessions/{session}");
    let mesh_path = format!("/v1/sessions/{session}/mesh");
    // (operationId, path, request headers)
    type Case<'a> = (&'a str, String, Vec<(&'a str, &'a str)>);
    let cases: Vec<Case> = vec![
        ("getHealth", "/health".into(), vec![]),
        ("getReady", "/ready".into(), vec![]),
        ("getMetrics", "/metrics".into(), vec![]),
        ("listTemplates", "/v1/templates".into(), vec![]),
        ("getTemplate", "/v1/templates/bar".into(), vec![]),
        (
            "getTemplate",
            "/v1/templates/bar".into(),
            vec![("accept", "application/json")],
        ),
        (
            "getTemplate",
            "/v1/templates/bar?format=gltf".into(),
            vec![],
        ),
        (
            "getTemplate",
            "/v1/templates/no-such-template".into(),
            vec![],
        ),
        (
            "getTemplate",
            "/v1/templates/bar".into(),
            vec![("accept", "image/png")],
        ),
        ("getSession", session_path.clone(), vec![]),
        ("getSession", "/v1/sessions/no-such-session".into(), vec![]),
        ("getSessionMesh", mesh_path.clone(), vec![]),
        (
            "getSessionMesh",
            mesh_path.clone(),
            vec![("accept", "model/gltf+json")],
        ),
        ("getSessionMesh", format!("{mesh_path}?format=json"), vec![]),
        (
            "getSessionMesh",
            mesh_path.clone(),
            vec![("accept", "text/csv")],
        ),
    ];
    for (op_id, path, headers) in cases {
        let a = server.send("GET", &path, &headers, None).await;
        let what = format!("{op_id} GET {path} {headers:?}");
        problems.extend(conformance(&spec, &op_by_id(&spec, op_id), &what, &a));
        if op_id == "getSessionMesh" && a.status == 200 && a.headers.get("etag").is_none() {
            problems.push(format!("{what}: no ETag"));
        }
    }
    let d = server.send("DELETE", "/v1/templates/bar", &[], None).await;
    problems.extend(conformance(
        &spec,
        &op_by_id(&spec, "deleteTemplate"),
        "DELETE builtin",
        &d,
    ));
    if d.status != 403 {
        problems.push(format!(
            "DELETE /v1/templates/bar answered {} (403 expected)",
            d.status
        ));
    }
    let d = server.send("DELETE", &session_path, &[], None).await;
    problems.extend(conformance(
        &spec,
        &op_by_id(&spec, "deleteSession"),
        "deleteSession",
        &d,
    ));
    assert!(problems.is_empty(), "{problems:#?}");
}

/// One `/align` and one `/strokes` example, each on fresh `bar` sessions and
/// answered as JSON and as GLB: the answers and their headers conform to the
/// spec, both formats carry the same figures, the revision moves by one, the
/// session summary takes the alignment and the stored sketch, and the
/// `/align` example has its known answer.
#[tokio::test]
async fn sketch_answers_conform_to_the_spec() {
    let spec = spec();
    let server = Server::start().await;
    let mut problems = Vec::new();
    let rest: Vec<[f64; 3]> = serde_json::from_value(
        server
            .send("GET", "/v1/templates/bar?format=json", &[], None)
            .await
            .json()["positions"]
            .clone(),
    )
    .expect("bar's rest positions");
    for (op_id, name) in [("alignSession", "corners_xy"), ("addStrokes", "bend")] {
        let op = op_by_id(&spec, op_id);
        let request = example(&spec, op_id, name);
        let mut figures = Vec::new();
        for accept in ["application/json", "model/gltf-binary"] {
            let (id, revision) = bar_session(&server).await;
            let what = format!("{op_id} example `{name}` as {accept}");
            let a = server
                .send(
                    "POST",
                    &op.path.replace("{id}", &id),
                    &[("content-type", "application/json"), ("accept", accept)],
                    serde_json::to_vec(&request).ok(),
                )
                .await;
            if a.status != 200 {
                problems.push(format!("{what}: answered {} {}", a.status, a.text()));
                continue;
            }
            if media_type(&a.content_type) != accept {
                problems.push(format!("{what}: answered {}", a.content_type));
            }
            problems.extend(conformance(&spec, &op, &what, &a));
            problems.extend(sketch_answer_problems(&what, op_id, &request, &a));
            let next = revision.as_u64().map(|r| r + 1);
            let etag = a.headers.get("etag").and_then(|v| v.to_str().ok());
            if etag != next.map(|r| format!("\"{r}\"")).as_deref() {
                problems.push(format!("{what}: ETag {etag:?} after revision {revision}"));
            }
            let (alignment, fit) = header_figures(&a).unwrap_or_default();
            figures.push((alignment.clone(), fit));
            if accept == "application/json" && name == "corners_xy" {
                problems.extend(corners_xy_answer(&what, &request, &rest, &a.json()));
            }
            // The summary: the revision, the alignment (the first one, so the
            // accumulated one) and the stored sketch.
            let summary = server
                .send("GET", &format!("/v1/sessions/{id}"), &[], None)
                .await;
            problems.extend(conformance(
                &spec,
                &op_by_id(&spec, "getSession"),
                &format!("{what}, then getSession"),
                &summary,
            ));
            let summary = summary.json();
            if summary["revision"].as_u64() != next {
                problems.push(format!(
                    "{what}: revision {} after {revision}",
                    summary["revision"]
                ));
            }
            if !same_figures(&alignment["matrix"], &summary["alignment"]) {
                problems.push(format!(
                    "{what}: the summary's alignment {} is not the answer's {}",
                    summary["alignment"], alignment["matrix"]
                ));
            }
            let stored = |k: &str| match op_id {
                "addStrokes" => json!(request[k].as_array().map_or(0, Vec::len)),
                _ => json!(0),
            };
            for k in ["strokes", "correspondences"] {
                if summary[k] != stored(k) {
                    problems.push(format!(
                        "{what}: the summary keeps {} {k}, {} expected",
                        summary[k],
                        stored(k)
                    ));
                }
            }
        }
        if let [(a1, f1), (a2, f2)] = figures.as_slice() {
            if !same_figures(a1, a2) || !same_figures(f1, f2) {
                problems.push(format!(
                    "{op_id} example `{name}`: JSON and GLB answers differ: {a1} {f1} / {a2} {f2}"
                ));
            }
        }
    }
    assert!(problems.is_empty(), "{problems:#?}");
}

/// The known answer of the `/align` example `corners_xy` on `bar` as it is.
/// Its sketch is `bar`'s outline in the xy view scaled by 1.5 about the
/// origin, its corners tied to four non-coplanar corner vertices, so the
/// similarity is exact: scale 1.5, rms 0, not coplanar, each corresponded
/// vertex lands on its sketch point, and the answer is the rest mesh moved
/// by the matrix (the session has no handles).
fn corners_xy_answer(what: &str, request: &Value, rest: &[[f64; 3]], body: &Value) -> Vec<String> {
    let alignment = &body["alignment"];
    let m: Vec<f64> = serde_json::from_value(alignment["matrix"].clone()).unwrap_or_default();
    if m.len() != 16 {
        return vec![format!("{what}: no alignment matrix in {alignment}")];
    }
    let apply = |p: [f64; 3]| -> [f64; 3] {
        [0, 1, 2].map(|r| m[r] * p[0] + m[4 + r] * p[1] + m[8 + r] * p[2] + m[12 + r])
    };
    let mut problems = Vec::new();
    if [m[3], m[7], m[11], m[15]] != [0.0, 0.0, 0.0, 1.0] {
        problems.push(format!(
            "{what}: the matrix's last row is not 0 0 0 1: {m:?}"
        ));
    }
    if alignment["scale"]
        .as_f64()
        .is_none_or(|s| (s - 1.5).abs() > 1e-6)
    {
        problems.push(format!(
            "{what}: scale {} (1.5 expected)",
            alignment["scale"]
        ));
    }
    if alignment["rms"].as_f64().is_none_or(|r| r > 1e-6) {
        problems.push(format!("{what}: rms {} (0 expected)", alignment["rms"]));
    }
    if alignment["coplanar"] != json!(false) {
        problems.push(format!("{what}: coplanar {}", alignment["coplanar"]));
    }
    for c in request["correspondences"].as_array().into_iter().flatten() {
        let Some(&p) = c["vertex"].as_u64().and_then(|v| rest.get(v as usize)) else {
            problems.push(format!("{what}: {c} names no vertex of bar"));
            continue;
        };
        let q = apply(p);
        let (u, v) = (c["point"][0].as_f64(), c["point"][1].as_f64());
        if u.is_none_or(|u| (q[0] - u).abs() > 1e-6) || v.is_none_or(|v| (q[1] - v).abs() > 1e-6) {
            problems.push(format!("{what}: {c} is aligned to {q:?}"));
        }
    }
    let positions: Vec<[f64; 3]> =
        serde_json::from_value(body["positions"].clone()).unwrap_or_default();
    if positions.len() != rest.len() {
        problems.push(format!(
            "{what}: {} positions for {} vertices",
            positions.len(),
            rest.len()
        ));
    }
    let worst = positions
        .iter()
        .zip(rest)
        .map(|(p, r)| {
            let q = apply(*r);
            (0..3).map(|k| (p[k] - q[k]).abs()).fold(0.0, f64::max)
        })
        .fold(0.0, f64::max);
    if worst > 1e-6 {
        problems.push(format!(
            "{what}: the answer is {worst} away from the rest mesh moved by the alignment"
        ));
    }
    problems
}

/// Every sketch refusal is a 422 naming the field at fault (the spec's
/// `SketchUnprocessable`), a stale `If-Match` is 412, and none changes the
/// session.
#[tokio::test]
async fn sketch_refusals_name_the_field_at_fault() {
    let spec = spec();
    let server = Server::start().await;
    let json_ct = [
        ("content-type", "application/json"),
        ("accept", "application/json"),
    ];
    let (session, revision) = bar_session(&server).await;
    let vertices = server
        .send("GET", &format!("/v1/sessions/{session}"), &json_ct, None)
        .await
        .json()["vertices"]
        .as_u64()
        .expect("the summary counts the vertices");
    let line = json!({"points": [[0, 0], [1, 0], [1, 1]]});
    // Four pairs on stroke 0, pair 1 tied to `vertex_1`.
    let pairs = |vertex_1: u64| -> Value {
        json!([
            {"stroke": 0, "point": [0, 0], "vertex": 0},
            {"stroke": 0, "point": [1, 0], "vertex": vertex_1},
            {"stroke": 0, "point": [1, 1], "vertex": 2},
            {"stroke": 0, "point": [0.5, 0], "vertex": 3},
        ])
    };
    let bad_point = json!({"points": [[0, 0], [0, 1], [0, 2], [0, 3], [0, 4], [0, 5, 6]]});
    let cases: Vec<(Value, &str)> = vec![
        (json!({"strokes": [line]}), "/correspondences"),
        (
            json!({"strokes": [line], "correspondences": pairs(vertices)}),
            "/correspondences/1/vertex",
        ),
        (
            json!({"strokes": [line], "correspondences": [{"stroke": 1, "point": [0, 0], "vertex": 0}]}),
            "/correspondences/0/stroke",
        ),
        (
            json!({"strokes": [line, line, bad_point], "correspondences": pairs(1)}),
            "/strokes/2/points/5",
        ),
        (
            json!({"strokes": [line, {"points": [[0.5, 0.5], [0.5, 0.5]]}], "correspondences": pairs(1)}),
            "/strokes/1/points",
        ),
        (
            json!({"strokes": [line], "correspondences": pairs(1),
                   "view": {"type": "orthographic", "eye": [0, 0, 1], "target": [0, 0, 1], "up": [0, 1, 0]}}),
            "/view",
        ),
        (
            json!({"strokes": [line], "correspondences": pairs(1), "smoothing": {"lambda": 0.5, "mu": -0.4}}),
            "/smoothing/mu",
        ),
        (
            json!({"strokes": [line], "correspondences": pairs(1), "alpha": 0}),
            "/alpha",
        ),
    ];
    let mut problems = Vec::new();
    for op_id in ["alignSession", "addStrokes"] {
        let op = op_by_id(&spec, op_id);
        let path = op.path.replace("{id}", &session);
        for (body, field) in &cases {
            let a = server
                .send("POST", &path, &json_ct, serde_json::to_vec(body).ok())
                .await;
            let what = format!("{op_id} {body}");
            if a.status != 422 || a.json()["field"] != *field {
                problems.push(format!(
                    "{what}: answered {} (422 naming {field} expected) {}",
                    a.status,
                    a.text()
                ));
            }
            if *field == "/correspondences"
                && !a.json()["type"]
                    .as_str()
                    .is_some_and(|t| t.ends_with("too-few-correspondences"))
            {
                problems.push(format!("{what}: type {}", a.json()["type"]));
            }
            problems.extend(conformance(&spec, &op, &what, &a));
        }
        let valid = json!({"strokes": [line], "correspondences": pairs(1)});
        let stale = server
            .send(
                "POST",
                &path,
                &[
                    ("content-type", "application/json"),
                    ("accept", "application/json"),
                    ("if-match", "\"999\""),
                ],
                serde_json::to_vec(&valid).ok(),
            )
            .await;
        let what = format!("{op_id} with a stale If-Match");
        if stale.status != 412 || stale.json()["field"] != "If-Match" {
            problems.push(format!(
                "{what}: answered {} (412 naming If-Match expected) {}",
                stale.status,
                stale.text()
            ));
        }
        problems.extend(conformance(&spec, &op, &what, &stale));
    }
    let now = server
        .send("GET", &format!("/v1/sessions/{session}"), &json_ct, None)
        .await
        .json();
    assert_eq!(
        now["revision"], revision,
        "refused requests must not change the session"
    );
    assert!(problems.is_empty(), "{problems:#?}");
}

/// The checks the live sketch tests rely on, on answers made up here: a
/// consistent `/strokes` answer passes, and each kind of disagreement between
/// its headers, its body and the spec is found.
#[test]
fn sketch_answer_checks_find_disagreements() {
    let spec = spec();
    let op = op_by_id(&spec, "addStrokes");
    let request = example(&spec, "addStrokes", "bend");
    let matrix = [
        1.5, 0.0, 0.0, 0.0, 0.0, 1.5, 0.0, 0.0, 0.0, 0.0, 1.5, 0.0, 0.25, 0.0, 0.0, 1.0,
    ];
    let body = json!({"session": "s", "revision": 1, "refactorized": true,
        "positions": [[0, 0, 0]], "energy": 0.5, "max_constraint_error": 0,
        "iterations": 1, "timings_ms": {"solve": 1.0},
        "alignment": {"matrix": matrix, "scale": 1.5, "rms": 0.001, "coplanar": false},
        "fit": {"method": "gradient", "rms": 0.002, "matched": 40, "rounds": 1}});
    let text = matrix.map(|x| x.to_string()).join(",");
    let headers = vec![
        ("etag", "\"1\"".to_owned()),
        ("deformd-revision", "1".to_owned()),
        ("deformd-alignment", text.clone()),
        ("deformd-alignment-scale", "1.5".to_owned()),
        ("deformd-alignment-rms", "0.001".to_owned()),
        ("deformd-alignment-coplanar", "false".to_owned()),
        ("deformd-fit-rms", "0.002".to_owned()),
        ("deformd-fit-matched", "40".to_owned()),
        ("deformd-fit-rounds", "1".to_owned()),
    ];
    let answer = |headers: &[(&str, String)], body: &Value| {
        let mut map = reqwest::header::HeaderMap::new();
        for (k, v) in headers {
            map.insert(
                reqwest::header::HeaderName::from_bytes(k.as_bytes()).expect("header name"),
                reqwest::header::HeaderValue::from_str(v).expect("header value"),
            );
        }
        Answer {
            status: 200,
            content_type: "application/json".to_owned(),
            headers: map,
            body: serde_json::to_vec(body).unwrap_or_default(),
        }
    };
    let check = |headers: &[(&str, String)], body: &Value| {
        let a = answer(headers, body);
        let mut p = conformance(&spec, &op, "made up", &a);
        p.extend(sketch_answer_problems(
            "made up",
            "addStrokes",
            &request,
            &a,
        ));
        p
    };
    assert_eq!(check(&headers, &body), Vec::<String>::new());
    let with = |name: &str, value: &str| -> Vec<(&'static str, String)> {
        headers
            .iter()
            .map(|(k, v)| {
                (
                    *k,
                    if *k == name {
                        value.to_owned()
                    } else {
                        v.clone()
                    },
                )
            })
            .collect()
    };
    for (name, value) in [
        ("deformd-alignment-scale", "1.25"),  // not the body's figure
        ("deformd-fit-rounds", "0"),          // under the header schema's minimum
        ("deformd-fit-matched", "forty"),     // not a number
        ("deformd-alignment-coplanar", "no"), // not a boolean
        ("deformd-alignment", &text.replace(',', ", ")), // spaces
        ("deformd-alignment", "1,0,0"),       // not 16 numbers
    ] {
        assert!(
            !check(&with(name, value), &body).is_empty(),
            "{name}: {value} should be found"
        );
    }
    let without = |name: &str| -> Vec<(&'static str, String)> {
        headers
            .iter()
            .filter(|(k, _)| *k != name)
            .cloned()
            .collect()
    };
    assert!(!check(&without("deformd-fit-rms"), &body).is_empty());
    let alignment_only: Vec<(&str, String)> = headers
        .iter()
        .filter(|(k, _)| !k.starts_with("deformd-alignment"))
        .cloned()
        .collect();
    assert!(
        !check(&alignment_only, &body).is_empty(),
        "an aligning request without alignment headers"
    );
    let mut no_fit = body.clone();
    no_fit.as_object_mut().map(|o| o.remove("fit"));
    assert!(!check(&headers, &no_fit).is_empty());
    let mut other_method = body.clone();
    other_method["fit"]["method"] = json!("arap");
    assert!(!check(&headers, &other_method).is_empty());
}
