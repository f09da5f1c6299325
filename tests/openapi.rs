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
//!   `additionalProperties: false`, and the answers validate against the
//!   spec's response schemas (formats such as `date-time` included).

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
/// documented, the media type is one of its content types, and a JSON body
/// validates against its schema. Returns the problems found.
fn conformance(spec: &Spec, op: &Op, what: &str, a: &Answer) -> Vec<String> {
    if op.op["responses"].get(a.status.to_string()).is_none() {
        return vec![format!(
            "{what}: status {} is not documented: {}",
            a.status,
            a.text()
        )];
    }
    let resp = spec.deref(&format!("{}/responses/{}", op.pointer, a.status));
    let Some(content) = spec.at(&resp)["content"].as_object() else {
        if !a.body.is_empty() {
            return vec![format!(
                "{what}: {} should have no body, got {}",
                a.status,
                a.text()
            )];
        }
        return vec![];
    };
    let mt = media_type(&a.content_type);
    if !content.contains_key(&mt) {
        return vec![format!(
            "{what}: {} answered `{}`, documented: {:?}",
            a.status,
            a.content_type,
            content.keys().collect::<Vec<_>>()
        )];
    }
    if mt.ends_with("json") {
        let body: Value = match serde_json::from_slice(&a.body) {
            Ok(v) => v,
            Err(e) => return vec![format!("{what}: body is not JSON ({e}): {}", a.text())],
        };
        let schema = format!("{resp}/content/{}/schema", token(&mt));
        return spec
            .errors(&schema, &body)
            .into_iter()
            .map(|e| format!("{what}: {} body {e}", a.status))
            .collect();
    }
    if mt == "model/gltf-binary" && !a.body.starts_with(b"glTF") {
        return vec![format!("{what}: GLB body does not start with `glTF`")];
    }
    vec![]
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
    // A session on `bar` that the handle and sketch examples are sent to.
    let (session, _) = bar_session(&server).await;

    for x in request_examples(&spec) {
        let op = op_by_id(&spec, &x.op_id);
        let what = format!("{} {} example `{}`", x.op_id, x.media, x.name);
        let body = match &x.value {
            Value::String(s) => s.clone().into_bytes(),
            v => serde_json::to_vec(v).unwrap_or_default(),
        };
        let path = match x.op_id.as_str() {
            "uploadTemplate" => format!("/v1/templates?name=example-{}", x.name),
            "createSession" => "/v1/sessions".to_owned(),
            "putHandles" => format!("/v1/sessions/{session}/handles"),
            "alignSession" => format!("/v1/sessions/{session}/align"),
            "addStrokes" => format!("/v1/sessions/{session}/strokes"),
            other => panic!("no request is known for the examples of {other}"),
        };
        let headers = [
            ("content-type", x.media.as_str()),
            ("accept", "application/json"),
        ];
        let a = server.send(&op.method, &path, &headers, Some(body)).await;
        let not_implemented = a.status == 501 && op.op["responses"].get("501").is_some();
        if !(200..300).contains(&a.status) && !not_implemented {
            problems.push(format!("{what}: answered {} {}", a.status, a.text()));
            continue;
        }
        problems.extend(conformance(&spec, &op, &what, &a));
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
        if x.op_id == "putHandles" {
            for h in ["etag", "server-timing"] {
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
        if x.media != "application/json" || x.op_id == "alignSession" || x.op_id == "addStrokes" {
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
        let (method, path) = match x.op_id.as_str() {
            "createSession" => ("POST", "/v1/sessions".to_owned()),
            "putHandles" => ("PUT", format!("/v1/sessions/{session}/handles")),
            other => panic!("no request is known for {other}"),
        };
        let a = server
            .send(method, &path, &json_ct, serde_json::to_vec(&value).ok())
            .await;
        let what = format!("{} example `{}` + unexpected_field", x.op_id, x.name);
        if a.status != 422 && a.status != 400 {
            problems.push(format!(
                "{what}: answered {} (400/422 expected) {}",
                a.status,
                a.text()
            ));
        }
        problems.extend(conformance(&spec, &op_by_id(&spec, &x.op_id), &what, &a));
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
