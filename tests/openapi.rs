//! Keeps `proto/openapi.yaml` honest against the crate and the live server.
//!
//! The spec is read with a small parser for the plain YAML subset the file keeps
//! to (see its header), giving a `serde_json::Value`; schemas are checked with a
//! small JSON Schema validator covering the keywords the spec uses (an unknown
//! keyword is an error, so nothing is silently skipped). Then:
//! - static: version, the route list, operation ids, response descriptions,
//!   `$ref`s, and every example valid against its schema;
//! - live (the real `deformd` binary on 127.0.0.1:0 with a temporary data dir):
//!   every spec route is served (not the router's no-route answer, not 405),
//!   methods outside the spec are not, every request-body example is accepted
//!   against the built-in `bar` template, an unknown field is rejected where
//!   the spec says `additionalProperties: false`, and the answers validate
//!   against the spec's response schemas.

use serde_json::{json, Map, Value};
use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

const SPEC_PATH: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/proto/openapi.yaml");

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
// A parser for the YAML subset of proto/openapi.yaml.

/// Parses block mappings and sequences, one scalar per line (plain, single- or
/// double-quoted), one-line JSON flow collections, `|`/`|-` block scalars and
/// whole-line comments. Anything else is an error naming the line.
fn parse_yaml(src: &str) -> Result<Value, String> {
    let mut p = Yaml {
        lines: src.lines().map(str::to_owned).collect(),
        pos: 0,
    };
    let Some((indent, _)) = p.peek()? else {
        return Err("empty document".into());
    };
    let v = p.node(indent)?;
    if let Some((_, text)) = p.peek()? {
        return Err(format!("line {}: unexpected `{text}`", p.pos + 1));
    }
    Ok(v)
}

struct Yaml {
    lines: Vec<String>,
    pos: usize,
}

impl Yaml {
    /// The next significant line as (indent, text), skipping blanks and comments.
    fn peek(&mut self) -> Result<Option<(usize, String)>, String> {
        while self.pos < self.lines.len() {
            let line = &self.lines[self.pos];
            let trimmed = line.trim();
            if trimmed.is_empty() || trimmed.starts_with('#') {
                self.pos += 1;
                continue;
            }
            if line.starts_with('\t') || line.contains(" \t") {
                return Err(format!("line {}: tab in indentation", self.pos + 1));
            }
            let indent = line.len() - line.trim_start().len();
            return Ok(Some((indent, line.trim().to_owned())));
        }
        Ok(None)
    }

    fn node(&mut self, indent: usize) -> Result<Value, String> {
        match self.peek()? {
            Some((_, text)) if is_seq_item(&text) => self.seq(indent),
            Some(_) => self.map(indent),
            None => Ok(Value::Null),
        }
    }

    fn map(&mut self, indent: usize) -> Result<Value, String> {
        let mut m = Map::new();
        while let Some((ind, text)) = self.peek()? {
            if ind < indent || (ind == indent && is_seq_item(&text)) {
                break;
            }
            if ind > indent {
                return Err(format!("line {}: unexpected indentation", self.pos + 1));
            }
            let line_no = self.pos + 1;
            let (key, rest) =
                split_key(&text).ok_or(format!("line {line_no}: expected `key: value`"))?;
            self.pos += 1;
            let value = self.value_after_key(indent, &rest, line_no)?;
            if m.insert(key.clone(), value).is_some() {
                return Err(format!("line {line_no}: duplicate key `{key}`"));
            }
        }
        Ok(Value::Object(m))
    }

    fn seq(&mut self, indent: usize) -> Result<Value, String> {
        let mut items = Vec::new();
        while let Some((ind, text)) = self.peek()? {
            if ind != indent || !is_seq_item(&text) {
                if ind > indent {
                    return Err(format!("line {}: unexpected indentation", self.pos + 1));
                }
                break;
            }
            let line_no = self.pos + 1;
            let rest = text[1..].trim_start().to_owned();
            if rest.is_empty() {
                self.pos += 1;
                items.push(match self.peek()? {
                    Some((ind2, _)) if ind2 > indent => self.node(ind2)?,
                    _ => Value::Null,
                });
            } else if !rest.starts_with(['{', '[']) && split_key(&rest).is_some() {
                // `- key: value` opens a mapping whose keys sit where `key` does.
                let inner = indent + (text.len() - rest.len());
                self.lines[self.pos] = format!("{}{}", " ".repeat(inner), rest);
                items.push(self.map(inner)?);
            } else {
                self.pos += 1;
                items.push(scalar(&rest).map_err(|e| format!("line {line_no}: {e}"))?);
            }
        }
        Ok(Value::Array(items))
    }

    fn value_after_key(
        &mut self,
        indent: usize,
        rest: &str,
        line_no: usize,
    ) -> Result<Value, String> {
        if rest.is_empty() {
            return match self.peek()? {
                Some((ind, _)) if ind > indent => self.node(ind),
                Some((ind, text)) if ind == indent && is_seq_item(&text) => self.seq(ind),
                _ => Ok(Value::Null),
            };
        }
        if rest == "|" || rest == "|-" {
            return Ok(Value::String(self.block_scalar(indent, rest == "|")));
        }
        scalar(rest).map_err(|e| format!("line {line_no}: {e}"))
    }

    /// The lines of a `|` block scalar: everything indented deeper than its key.
    fn block_scalar(&mut self, indent: usize, keep_newline: bool) -> String {
        let mut body: Vec<String> = Vec::new();
        let mut block_indent = None;
        while self.pos < self.lines.len() {
            let line = &self.lines[self.pos];
            let ind = line.len() - line.trim_start().len();
            if line.trim().is_empty() {
                body.push(String::new());
            } else if ind > indent {
                let bi = *block_indent.get_or_insert(ind);
                body.push(line.get(bi.min(ind)..).unwrap_or("").to_owned());
            } else {
                break;
            }
            self.pos += 1;
        }
        while body.last().is_some_and(String::is_empty) {
            body.pop();
        }
        let mut s = body.join("\n");
        if keep_newline {
            s.push('\n');
        }
        s
    }
}

fn is_seq_item(text: &str) -> bool {
    text == "-" || text.starts_with("- ")
}

/// Splits `key: rest` (key plain or quoted); None when the text is not a mapping entry.
fn split_key(text: &str) -> Option<(String, String)> {
    let (key, after) = if text.starts_with(['"', '\'']) {
        let q = text.chars().next()?;
        let end = text[1..].find(q)? + 1;
        let raw = &text[..=end];
        let key = if q == '"' {
            serde_json::from_str::<String>(raw).ok()?
        } else {
            raw[1..raw.len() - 1].to_owned()
        };
        (key, &text[end + 1..])
    } else {
        let i = text
            .find(": ")
            .or_else(|| text.ends_with(':').then(|| text.len() - 1))?;
        (text[..i].to_owned(), &text[i..])
    };
    let after = after.strip_prefix(':')?;
    if !(after.is_empty() || after.starts_with(' ')) {
        return None;
    }
    Some((key, after.trim().to_owned()))
}

fn scalar(text: &str) -> Result<Value, String> {
    if text.starts_with(['{', '[']) {
        return serde_json::from_str(text)
            .map_err(|e| format!("flow value is not one-line JSON: {e}"));
    }
    if text.starts_with('"') {
        return serde_json::from_str::<String>(text)
            .map(Value::String)
            .map_err(|e| format!("bad double-quoted string: {e}"));
    }
    if let Some(inner) = text.strip_prefix('\'') {
        let inner = inner
            .strip_suffix('\'')
            .ok_or("unterminated single-quoted string")?;
        if inner.replace("''", "").contains('\'') {
            return Err("a single-quoted string holds a lone `'` (write `''`)".into());
        }
        return Ok(Value::String(inner.replace("''", "'")));
    }
    if text.starts_with(['`', '@', '&', '*', '!', '|', '>', '%', '?', ',']) {
        return Err(format!(
            "plain scalar `{text}` starts with a YAML indicator: quote it"
        ));
    }
    if text.contains(" #") || text.contains(": ") {
        return Err(format!(
            "plain scalar `{text}` holds ` #` or `: `: quote it"
        ));
    }
    Ok(match text {
        "true" => Value::Bool(true),
        "false" => Value::Bool(false),
        "null" | "~" => Value::Null,
        _ => {
            if let Ok(i) = text.parse::<i64>() {
                json!(i)
            } else if text.starts_with(|c: char| c.is_ascii_digit() || c == '-' || c == '.')
                && text.parse::<f64>().is_ok_and(f64::is_finite)
            {
                json!(text.parse::<f64>().unwrap_or_default())
            } else {
                Value::String(text.to_owned())
            }
        }
    })
}

#[test]
fn yaml_subset_parser_reads_what_it_claims() {
    let src = "a: 1\nb:\n  - x\n  - k: v\n    l: [1, 2]\nc: |\n  line one\n\n  # not a comment\nd: 'it''s'\n\"e f\": \"q\\n\"\ng:\n- 2.5\n- true\nh: 3.1.0\n";
    let v = parse_yaml(src).expect("parses");
    assert_eq!(
        v,
        json!({"a": 1, "b": ["x", {"k": "v", "l": [1, 2]}], "c": "line one\n\n# not a comment\n",
               "d": "it's", "e f": "q\n", "g": [2.5, true], "h": "3.1.0"})
    );
    for bad in [
        "a: `x`",
        "a: 'it's'",
        "a: b: c",
        "a: 1 # c",
        "a: {x: 1}",
        "a:\n   b: 1\n  c: 2",
        "a: 1\na: 2",
    ] {
        assert!(parse_yaml(bad).is_err(), "{bad:?} should be rejected");
    }
}

fn spec() -> Value {
    let src = std::fs::read_to_string(SPEC_PATH).expect("proto/openapi.yaml is readable");
    let v = parse_yaml(&src).unwrap_or_else(|e| panic!("proto/openapi.yaml: {e}"));
    if let Some(out) = std::env::var_os("OPENAPI_JSON_OUT") {
        std::fs::write(out, serde_json::to_string_pretty(&v).unwrap_or_default()).ok();
    }
    v
}

// ---------------------------------------------------------------------------
// A JSON Schema (2020-12) validator for the keywords the spec uses.

const ANNOTATIONS: &[&str] = &[
    "description",
    "summary",
    "title",
    "format",
    "default",
    "examples",
    "contentMediaType",
    "readOnly",
    "writeOnly",
    "deprecated",
];

fn resolve<'a>(root: &'a Value, reference: &str) -> Result<&'a Value, String> {
    let pointer = reference
        .strip_prefix('#')
        .ok_or(format!("only local $refs are supported: {reference}"))?;
    root.pointer(pointer)
        .ok_or(format!("$ref {reference} does not resolve"))
}

/// Follows a `$ref`-only object (a response, parameter, header) to its target.
fn deref<'a>(root: &'a Value, v: &'a Value) -> &'a Value {
    match v.get("$ref").and_then(Value::as_str) {
        Some(r) => resolve(root, r).map(|t| deref(root, t)).unwrap_or(v),
        None => v,
    }
}

fn type_matches(t: &str, v: &Value) -> bool {
    match t {
        "object" => v.is_object(),
        "array" => v.is_array(),
        "string" => v.is_string(),
        "boolean" => v.is_boolean(),
        "null" => v.is_null(),
        "number" => v.is_number(),
        "integer" => v.is_i64() || v.is_u64() || v.as_f64().is_some_and(|f| f.fract() == 0.0),
        _ => false,
    }
}

/// Validates `v` against `schema` (resolved in `root`); errors name the JSON pointer.
fn validate(root: &Value, schema: &Value, v: &Value, at: &str, errs: &mut Vec<String>) {
    let Some(s) = schema.as_object() else {
        if schema == &Value::Bool(false) {
            errs.push(format!("{at}: no value is allowed here"));
        }
        return;
    };
    for (k, kv) in s {
        match k.as_str() {
            "$ref" => match kv.as_str().map(|r| resolve(root, r)) {
                Some(Ok(target)) => validate(root, target, v, at, errs),
                Some(Err(e)) => errs.push(e),
                None => errs.push(format!("{at}: $ref is not a string")),
            },
            "type" => {
                let ok = match kv {
                    Value::String(t) => type_matches(t, v),
                    Value::Array(ts) => ts
                        .iter()
                        .filter_map(Value::as_str)
                        .any(|t| type_matches(t, v)),
                    _ => false,
                };
                if !ok {
                    errs.push(format!("{at}: {v} is not of type {kv}"));
                }
            }
            "enum" => {
                if !kv.as_array().is_some_and(|a| a.contains(v)) {
                    errs.push(format!("{at}: {v} is not one of {kv}"));
                }
            }
            "const" => {
                if kv != v {
                    errs.push(format!("{at}: {v} is not {kv}"));
                }
            }
            "properties" => {
                if let (Some(props), Some(obj)) = (kv.as_object(), v.as_object()) {
                    for (name, sub) in props {
                        if let Some(value) = obj.get(name) {
                            validate(root, sub, value, &format!("{at}/{name}"), errs);
                        }
                    }
                }
            }
            "required" => {
                if let Some(obj) = v.as_object() {
                    for name in kv
                        .as_array()
                        .into_iter()
                        .flatten()
                        .filter_map(Value::as_str)
                    {
                        if !obj.contains_key(name) {
                            errs.push(format!("{at}: required property `{name}` is missing"));
                        }
                    }
                }
            }
            "additionalProperties" => {
                if let Some(obj) = v.as_object() {
                    let props = s.get("properties").and_then(Value::as_object);
                    for (name, value) in obj {
                        if !props.is_some_and(|p| p.contains_key(name)) {
                            if kv == &Value::Bool(false) {
                                errs.push(format!("{at}: unknown property `{name}`"));
                            } else {
                                validate(root, kv, value, &format!("{at}/{name}"), errs);
                            }
                        }
                    }
                }
            }
            "items" => {
                for (i, item) in v.as_array().into_iter().flatten().enumerate() {
                    validate(root, kv, item, &format!("{at}/{i}"), errs);
                }
            }
            "minItems" | "maxItems" | "minLength" | "maxLength" => {
                let len = match (k.as_str(), v) {
                    ("minItems" | "maxItems", Value::Array(a)) => Some(a.len()),
                    ("minLength" | "maxLength", Value::String(s)) => Some(s.chars().count()),
                    _ => None,
                };
                let bound = kv.as_u64().unwrap_or(0) as usize;
                if let Some(len) = len {
                    let ok = if k.starts_with("min") {
                        len >= bound
                    } else {
                        len <= bound
                    };
                    if !ok {
                        errs.push(format!("{at}: length {len} violates {k} {bound}"));
                    }
                }
            }
            "minimum" | "maximum" | "exclusiveMinimum" | "exclusiveMaximum" => {
                if let (Some(x), Some(b)) = (v.as_f64(), kv.as_f64()) {
                    let ok = match k.as_str() {
                        "minimum" => x >= b,
                        "maximum" => x <= b,
                        "exclusiveMinimum" => x > b,
                        _ => x < b,
                    };
                    if !ok {
                        errs.push(format!("{at}: {x} violates {k} {b}"));
                    }
                }
            }
            "allOf" | "anyOf" | "oneOf" => {
                let subs = kv.as_array().cloned().unwrap_or_default();
                let results: Vec<Vec<String>> = subs
                    .iter()
                    .map(|sub| {
                        let mut e = Vec::new();
                        validate(root, sub, v, at, &mut e);
                        e
                    })
                    .collect();
                let valid = results.iter().filter(|e| e.is_empty()).count();
                match k.as_str() {
                    "allOf" => errs.extend(results.into_iter().flatten()),
                    "anyOf" if valid == 0 => {
                        errs.push(format!("{at}: matches none of anyOf: {results:?}"))
                    }
                    "oneOf" if valid != 1 => errs.push(format!(
                        "{at}: matches {valid} of oneOf (exactly one needed): {results:?}"
                    )),
                    _ => {}
                }
            }
            // Regular expressions are left to schemathesis (a real JSON Schema
            // engine); `spec_is_internally_consistent` keeps them out of bodies.
            "pattern" => {}
            other if ANNOTATIONS.contains(&other) => {}
            other => errs.push(format!("{at}: unsupported schema keyword `{other}`")),
        }
    }
}

fn errors(root: &Value, schema: &Value, v: &Value) -> Vec<String> {
    let mut e = Vec::new();
    validate(root, schema, v, "", &mut e);
    e
}

fn schema_ref(name: &str) -> Value {
    json!({ "$ref": format!("#/components/schemas/{name}") })
}

#[test]
fn validator_rejects_what_the_contract_rejects() {
    let spec = spec();
    let handle = schema_ref("Handle");
    let ok = json!({"vertices": [1], "translation": [0, 0, 1]});
    assert!(
        errors(&spec, &handle, &ok).is_empty(),
        "{:?}",
        errors(&spec, &handle, &ok)
    );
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
            !errors(&spec, &handle, &bad).is_empty(),
            "{bad} should be invalid"
        );
    }
    let create = schema_ref("SessionCreate");
    for bad in [
        json!({}),
        json!({"template": "bar", "method": "nope"}),
        json!({"template": 1}),
    ] {
        assert!(
            !errors(&spec, &create, &bad).is_empty(),
            "{bad} should be invalid"
        );
    }
    let update = schema_ref("HandlesUpdate");
    assert!(errors(&spec, &update, &json!({"handles": [], "weight": null})).is_empty());
    assert!(!errors(&spec, &update, &json!({"handles": [], "weight": 0})).is_empty());
    assert!(!errors(&spec, &update, &json!({"handles": [], "weight": "1"})).is_empty());
}

// ---------------------------------------------------------------------------
// Static checks.

/// (METHOD, path, operation) for every operation in the spec.
fn operations(spec: &Value) -> Vec<(String, String, Value)> {
    let mut ops = Vec::new();
    for (path, item) in spec["paths"].as_object().expect("paths is a mapping") {
        for (method, op) in item.as_object().expect("a path item is a mapping") {
            if HTTP_METHODS.contains(&method.as_str()) {
                ops.push((method.to_uppercase(), path.clone(), op.clone()));
            }
        }
    }
    ops
}

#[test]
fn spec_version_is_the_crate_version() {
    let spec = spec();
    assert_eq!(spec["openapi"], "3.1.0");
    assert_eq!(spec["info"]["version"], env!("CARGO_PKG_VERSION"));
    assert_eq!(spec["info"]["license"]["name"], env!("CARGO_PKG_LICENSE"));
}

#[test]
fn spec_routes_are_the_known_routes() {
    let spec = spec();
    let mut in_spec: Vec<(String, String)> = operations(&spec)
        .into_iter()
        .map(|(m, p, _)| (m, p))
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
    refs(&spec, &mut all);
    for r in &all {
        if let Err(e) = resolve(&spec, r) {
            problems.push(e);
        }
    }
    for (method, path, op) in operations(&spec) {
        let here = format!("{method} {path}");
        match op["operationId"].as_str() {
            Some(id) => ids.push(id.to_owned()),
            None => problems.push(format!("{here}: no operationId")),
        }
        let responses = op["responses"].as_object().cloned().unwrap_or_default();
        if responses.is_empty() {
            problems.push(format!("{here}: no responses"));
        }
        for (status, resp) in responses {
            let resp = deref(&spec, &resp);
            if resp["description"]
                .as_str()
                .is_none_or(|d| d.trim().is_empty())
            {
                problems.push(format!("{here} {status}: no description"));
            }
            if status.parse::<u16>().is_err() {
                problems.push(format!(
                    "{here}: status `{status}` is not a quoted status code"
                ));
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
        let item = &spec["paths"][&path];
        let declared: Vec<String> = item["parameters"]
            .as_array()
            .into_iter()
            .flatten()
            .chain(op["parameters"].as_array().into_iter().flatten())
            .map(|p| deref(&spec, p))
            .filter(|p| p["in"] == "path")
            .filter_map(|p| p["name"].as_str().map(str::to_owned))
            .collect();
        for seg in path.split('/').filter(|s| s.starts_with('{')) {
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
    // Every schema uses only keywords the validator knows (so the example checks mean something).
    for (name, schema) in spec["components"]["schemas"]
        .as_object()
        .expect("components.schemas")
    {
        let mut e = Vec::new();
        validate(&spec, schema, &json!(null), name, &mut e);
        problems.extend(
            e.into_iter()
                .filter(|e| e.contains("unsupported schema keyword")),
        );
        if schema.to_string().contains("\"pattern\"") {
            problems.push(format!(
                "schema {name}: `pattern` in a body schema is not checked by this test"
            ));
        }
    }
    assert!(problems.is_empty(), "{problems:#?}");
}

/// (operationId, media type, example name, example value, schema) for every request-body example.
fn request_examples(spec: &Value) -> Vec<(String, String, String, Value, Value)> {
    let mut out = Vec::new();
    for (_, _, op) in operations(spec) {
        let id = op["operationId"].as_str().unwrap_or_default().to_owned();
        for (media, content) in op["requestBody"]["content"]
            .as_object()
            .into_iter()
            .flatten()
        {
            for (name, ex) in content["examples"].as_object().into_iter().flatten() {
                let ex = deref(spec, ex);
                out.push((
                    id.clone(),
                    media.clone(),
                    name.clone(),
                    ex["value"].clone(),
                    content["schema"].clone(),
                ));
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
    for (op, media, name, value, schema) in &examples {
        for e in errors(&spec, schema, value) {
            problems.push(format!("{op} {media} example `{name}`: {e}"));
        }
    }
    // Every JSON request body has at least one example.
    for (method, path, op) in operations(&spec) {
        if let Some(c) = op["requestBody"]["content"].get("application/json") {
            if c["examples"].as_object().is_none_or(|m| m.is_empty()) {
                problems.push(format!(
                    "{method} {path}: JSON request body without examples"
                ));
            }
        }
    }
    // Parameter examples too.
    for (name, p) in spec["components"]["parameters"]
        .as_object()
        .into_iter()
        .flatten()
    {
        for (ex_name, ex) in p["examples"].as_object().into_iter().flatten() {
            for e in errors(&spec, &p["schema"], &ex["value"]) {
                problems.push(format!("parameter {name} example `{ex_name}`: {e}"));
            }
        }
    }
    assert!(problems.is_empty(), "{problems:#?}");
}

// ---------------------------------------------------------------------------
// The live server.

struct Server {
    child: Child,
    base: String,
    data_dir: PathBuf,
}

impl Server {
    fn start() -> Server {
        let data_dir = std::env::temp_dir().join(format!(
            "deformd-openapi-{}-{}",
            std::process::id(),
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map(|d| d.as_nanos())
                .unwrap_or(0)
        ));
        std::fs::create_dir_all(&data_dir).expect("temp data dir");
        let mut child = Command::new(env!("CARGO_BIN_EXE_deformd"))
            .env("DEFORMD_BIND", "127.0.0.1:0")
            .env("DEFORMD_DATA_DIR", &data_dir)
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
        let base = match rx.recv_timeout(Duration::from_secs(60)) {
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
            data_dir,
        };
        server.wait_ready();
        server
    }

    /// Polls `GET /ready` until 200: the server binds first and loads its
    /// templates and sessions after (503 `starting` until then).
    fn wait_ready(&mut self) {
        let addr = self.base.trim_start_matches("http://").to_owned();
        let deadline = Instant::now() + Duration::from_secs(60);
        let mut last = String::new();
        while Instant::now() < deadline {
            if let Ok(Some(status)) = self.child.try_wait() {
                panic!("deformd exited ({status}) before answering GET /ready with 200");
            }
            match raw_get(&addr, "/ready") {
                Ok(status_line) if status_line.contains(" 200 ") => return,
                Ok(status_line) => last = status_line,
                Err(e) => last = e.to_string(),
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        panic!(
            "deformd at {} never answered GET /ready with 200 (last: {last})",
            self.base
        );
    }

    fn url(&self, path: &str) -> String {
        format!("{}{}", self.base, path)
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        let _ = std::fs::remove_dir_all(&self.data_dir);
    }
}

/// The status line of a plain HTTP/1.1 GET (no client runtime needed).
fn raw_get(addr: &str, path: &str) -> std::io::Result<String> {
    use std::io::{Read, Write};
    let mut stream = std::net::TcpStream::connect(addr)?;
    stream.set_read_timeout(Some(Duration::from_secs(5)))?;
    write!(
        stream,
        "GET {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n"
    )?;
    let mut buf = Vec::new();
    stream.read_to_end(&mut buf)?;
    let text = String::from_utf8_lossy(&buf);
    Ok(text.lines().next().unwrap_or("").to_owned())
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

async fn send(
    client: &reqwest::Client,
    method: &str,
    url: &str,
    headers: &[(&str, &str)],
    body: Option<Vec<u8>>,
) -> Answer {
    let method = reqwest::Method::from_bytes(method.as_bytes()).expect("method");
    let mut req = client.request(method, url);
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
fn conformance(spec: &Value, op: &Value, what: &str, a: &Answer) -> Vec<String> {
    let Some(resp) = op["responses"].get(a.status.to_string()) else {
        return vec![format!(
            "{what}: status {} is not documented: {}",
            a.status,
            a.text()
        )];
    };
    let resp = deref(spec, resp);
    let Some(content) = resp["content"].as_object() else {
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
    let Some(c) = content.get(&mt) else {
        return vec![format!(
            "{what}: {} answered `{}`, documented: {:?}",
            a.status,
            a.content_type,
            content.keys().collect::<Vec<_>>()
        )];
    };
    if mt.ends_with("json") {
        let body: Value = match serde_json::from_slice(&a.body) {
            Ok(v) => v,
            Err(e) => return vec![format!("{what}: body is not JSON ({e}): {}", a.text())],
        };
        return errors(spec, &c["schema"], &body)
            .into_iter()
            .map(|e| format!("{what}: {} body: {e}", a.status))
            .collect();
    }
    if mt == "model/gltf-binary" && !a.body.starts_with(b"glTF") {
        return vec![format!("{what}: GLB body does not start with `glTF`")];
    }
    vec![]
}

fn op_by_id(spec: &Value, id: &str) -> Value {
    operations(spec)
        .into_iter()
        .find(|(_, _, op)| op["operationId"] == id)
        .map(|(_, _, op)| op)
        .unwrap_or_else(|| panic!("no operation {id}"))
}

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("tokio runtime")
}

#[test]
fn every_spec_route_is_served_and_no_other_method_is() {
    let spec = spec();
    let server = Server::start();
    runtime().block_on(async {
        let client = reqwest::Client::new();
        // The router's own answer for a path it does not serve.
        let fallback = send(
            &client,
            "GET",
            &server.url("/v1/no-such-route-from-openapi-test"),
            &[],
            None,
        )
        .await;
        assert_eq!(fallback.status, 404, "unknown path: {}", fallback.text());
        let fallback_type = fallback.json()["type"].clone();
        let is_fallback = |a: &Answer| a.status == 404 && a.json()["type"] == fallback_type;

        let mut problems = Vec::new();
        for (method, path, _) in operations(&spec) {
            let url = server.url(&path.replace("{id}", "openapi-probe-unknown-id"));
            let body = (method == "POST" || method == "PUT").then(|| b"{}".to_vec());
            let a = send(
                &client,
                &method,
                &url,
                &[("content-type", "application/json")],
                body,
            )
            .await;
            if a.status == 405 || is_fallback(&a) {
                problems.push(format!(
                    "{method} {path} is in the spec but not served: {} {}",
                    a.status,
                    a.text()
                ));
            }
        }
        for (path, item) in spec["paths"].as_object().into_iter().flatten() {
            let url = server.url(&path.replace("{id}", "openapi-probe-unknown-id"));
            for method in ["get", "put", "post", "delete", "patch"] {
                if item.get(method).is_some() {
                    continue;
                }
                let a = send(&client, &method.to_uppercase(), &url, &[], None).await;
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
    });
}

#[test]
fn request_examples_are_accepted_by_the_server() {
    let spec = spec();
    let server = Server::start();
    runtime().block_on(async {
        let client = reqwest::Client::new();
        let mut problems = Vec::new();
        let json_ct = [
            ("content-type", "application/json"),
            ("accept", "application/json"),
        ];

        // A session on `bar` that the handle and sketch examples are sent to.
        let created = send(
            &client,
            "POST",
            &server.url("/v1/sessions"),
            &json_ct,
            Some(br#"{"template": "bar", "method": "laplacian"}"#.to_vec()),
        )
        .await;
        assert_eq!(
            created.status,
            201,
            "create a session on bar: {}",
            created.text()
        );
        let session = created.json()["id"]
            .as_str()
            .expect("session id")
            .to_owned();

        for (op_id, media, name, value, _) in request_examples(&spec) {
            let op = op_by_id(&spec, &op_id);
            let what = format!("{op_id} {media} example `{name}`");
            let body = match &value {
                Value::String(s) => s.clone().into_bytes(),
                v => serde_json::to_vec(v).unwrap_or_default(),
            };
            let url = match op_id.as_str() {
                "uploadTemplate" => server.url(&format!("/v1/templates?name=example-{name}")),
                "createSession" => server.url("/v1/sessions"),
                "putHandles" => server.url(&format!("/v1/sessions/{session}/handles")),
                "alignSession" => server.url(&format!("/v1/sessions/{session}/align")),
                "addStrokes" => server.url(&format!("/v1/sessions/{session}/strokes")),
                other => panic!("no request is known for the examples of {other}"),
            };
            let method = operations(&spec)
                .into_iter()
                .find(|(_, _, o)| o["operationId"] == op_id.as_str())
                .map(|(m, _, _)| m)
                .unwrap_or_default();
            let headers = [
                ("content-type", media.as_str()),
                ("accept", "application/json"),
            ];
            let a = send(&client, &method, &url, &headers, Some(body)).await;
            let not_implemented = a.status == 501 && op["responses"].get("501").is_some();
            if !(200..300).contains(&a.status) && !not_implemented {
                problems.push(format!("{what}: answered {} {}", a.status, a.text()));
                continue;
            }
            problems.extend(conformance(&spec, &op, &what, &a));
            // Clean up what the example created, checking that works too.
            let created_path = match op_id.as_str() {
                "uploadTemplate" => Some("/v1/templates/"),
                "createSession" => Some("/v1/sessions/"),
                _ => None,
            };
            if let (Some(prefix), Some(id)) = (created_path, a.json()["id"].as_str()) {
                if a.headers.get("location").is_none() {
                    problems.push(format!("{what}: 201 without Location"));
                }
                let d = send(
                    &client,
                    "DELETE",
                    &server.url(&format!("{prefix}{id}")),
                    &[],
                    None,
                )
                .await;
                if d.status != 204 {
                    problems.push(format!(
                        "{what}: DELETE {prefix}{id} answered {} {}",
                        d.status,
                        d.text()
                    ));
                }
            }
            if op_id == "putHandles" {
                for h in ["etag", "server-timing"] {
                    if a.headers.get(h).is_none() {
                        problems.push(format!("{what}: no {h} header"));
                    }
                }
            }
        }
        assert!(problems.is_empty(), "{problems:#?}");
    });
}

/// Where the spec says `additionalProperties: false`, the server rejects an unknown field.
#[test]
fn unknown_fields_are_rejected_where_the_spec_forbids_them() {
    let spec = spec();
    let server = Server::start();
    runtime().block_on(async {
        let client = reqwest::Client::new();
        let json_ct = [
            ("content-type", "application/json"),
            ("accept", "application/json"),
        ];
        let created = send(
            &client,
            "POST",
            &server.url("/v1/sessions"),
            &json_ct,
            Some(br#"{"template": "bar", "method": "laplacian"}"#.to_vec()),
        )
        .await;
        assert_eq!(
            created.status,
            201,
            "create a session on bar: {}",
            created.text()
        );
        let session = created.json()["id"]
            .as_str()
            .expect("session id")
            .to_owned();
        let revision = created.json()["revision"].clone();

        let mut problems = Vec::new();
        for (op_id, media, name, value, schema) in request_examples(&spec) {
            if media != "application/json" || op_id == "alignSession" || op_id == "addStrokes" {
                continue;
            }
            let target = deref(&spec, &schema);
            assert_eq!(
                target["additionalProperties"], false,
                "{op_id}: the body schema forbids unknown fields"
            );
            let mut value = value.clone();
            value["unexpected_field"] = json!(1);
            let (method, url) = match op_id.as_str() {
                "createSession" => ("POST", server.url("/v1/sessions")),
                "putHandles" => (
                    "PUT",
                    server.url(&format!("/v1/sessions/{session}/handles")),
                ),
                other => panic!("no request is known for {other}"),
            };
            let a = send(
                &client,
                method,
                &url,
                &json_ct,
                serde_json::to_vec(&value).ok(),
            )
            .await;
            let what = format!("{op_id} example `{name}` + unexpected_field");
            if a.status != 422 && a.status != 400 {
                problems.push(format!(
                    "{what}: answered {} (400/422 expected) {}",
                    a.status,
                    a.text()
                ));
            }
            problems.extend(conformance(&spec, &op_by_id(&spec, &op_id), &what, &a));
        }
        // Nothing changed in the session.
        let now = send(
            &client,
            "GET",
            &server.url(&format!("/v1/sessions/{session}")),
            &json_ct,
            None,
        )
        .await;
        assert_eq!(
            now.json()["revision"],
            revision,
            "rejected requests must not change the session"
        );
        assert!(problems.is_empty(), "{problems:#?}");
    });
}

/// The read-only answers validate against their documented schemas, in every
/// negotiated format.
#[test]
fn answers_conform_to_the_spec() {
    let spec = spec();
    let server = Server::start();
    runtime().block_on(async {
        let client = reqwest::Client::new();
        let mut problems = Vec::new();
        let created = send(
            &client,
            "POST",
            &server.url("/v1/sessions"),
            &[("content-type", "application/json")],
            Some(br#"{"template": "bar", "method": "arap", "iterations": 3, "anchors": {"vertices": [0]}}"#.to_vec()),
        )
        .await;
        problems.extend(conformance(&spec, &op_by_id(&spec, "createSession"), "createSession", &created));
        let session = created.json()["id"].as_str().unwrap_or("missing").to_owned();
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
            ("getTemplate", "/v1/templates/bar".into(), vec![("accept", "application/json")]),
            ("getTemplate", "/v1/templates/bar?format=gltf".into(), vec![]),
            ("getTemplate", "/v1/templates/no-such-template".into(), vec![]),
            ("getTemplate", "/v1/templates/bar".into(), vec![("accept", "image/png")]),
            ("getSession", session_path.clone(), vec![]),
            ("getSession", "/v1/sessions/no-such-session".into(), vec![]),
            ("getSessionMesh", mesh_path.clone(), vec![]),
            ("getSessionMesh", mesh_path.clone(), vec![("accept", "model/gltf+json")]),
            ("getSessionMesh", format!("{mesh_path}?format=json"), vec![]),
            ("getSessionMesh", mesh_path.clone(), vec![("accept", "text/csv")]),
        ];
        for (op_id, path, headers) in cases {
            let a = send(&client, "GET", &server.url(&path), &headers, None).await;
            let what = format!("{op_id} GET {path} {headers:?}");
            problems.extend(conformance(&spec, &op_by_id(&spec, op_id), &what, &a));
            if op_id == "getSessionMesh" && a.status == 200 && a.headers.get("etag").is_none() {
                problems.push(format!("{what}: no ETag"));
            }
        }
        let d = send(&client, "DELETE", &server.url("/v1/templates/bar"), &[], None).await;
        problems.extend(conformance(&spec, &op_by_id(&spec, "deleteTemplate"), "DELETE builtin", &d));
        if d.status != 403 {
            problems.push(format!("DELETE /v1/templates/bar answered {} (403 expected)", d.status));
        }
        let d = send(&client, "DELETE", &server.url(&session_path), &[], None).await;
        problems.extend(conformance(&spec, &op_by_id(&spec, "deleteSession"), "deleteSession", &d));
        assert!(problems.is_empty(), "{problems:#?}");
    });
}
