//! Typed parsing of JSON request bodies into [`crate::session::spec`]
//! commands, by hand over a `serde_json::Value` so that every refusal names
//! the JSON pointer at fault (`/handles/2/transform/15`).
//!
//! Valid JSON that is not a valid request (unknown or missing field, wrong
//! type, bad value) is a 422, as the contract says; only unparsable JSON is a
//! 400. This is the one place request values are checked for what they can
//! be checked without a mesh (finite numbers, ranges, limits, names); the
//! layers below take the typed values as given.

use serde_json::{Map, Value};

use super::error::ApiError;
use crate::config::Limits;
use crate::deform::{FreeParts, Method, Params, Weight, Weights};
use crate::session::sketch_spec::{
    CorrespondenceSpec, Fit, FitWeights, SketchSpec, StrokeSpec, MIN_ALIGN_PAIRS,
};
use crate::session::{HandleSpec, HandlesSpec, Selector, SessionSpec, Target};
use crate::sketch::stroke::Smoothing;
use crate::sketch::{Plane, View};

type Obj = Map<String, Value>;

fn wrong(at: &str, what: &str) -> ApiError {
    ApiError::invalid("invalid-type", format!("{} must be {what}", name(at)), at)
}

fn name(at: &str) -> String {
    if at.is_empty() {
        "the body".to_string()
    } else {
        at.to_string()
    }
}

fn object<'a>(v: &'a Value, at: &str) -> Result<&'a Obj, ApiError> {
    v.as_object().ok_or_else(|| wrong(at, "an object"))
}

fn only_keys(o: &Obj, allowed: &[&str], at: &str) -> Result<(), ApiError> {
    match o.keys().find(|k| !allowed.contains(&k.as_str())) {
        Some(k) => Err(ApiError::invalid(
            "unknown-field",
            format!(
                "unknown field {k:?}; expected one of {}",
                allowed.join(", ")
            ),
            format!("{at}/{}", escape(k)),
        )),
        None => Ok(()),
    }
}

/// RFC 6901 escaping of one pointer segment.
fn escape(k: &str) -> String {
    k.replace('~', "~0").replace('/', "~1")
}

fn present<'a>(o: &'a Obj, key: &str) -> Option<&'a Value> {
    o.get(key).filter(|v| !v.is_null())
}

fn number(v: &Value, at: &str) -> Result<f64, ApiError> {
    let x = v.as_f64().ok_or_else(|| wrong(at, "a number"))?;
    if x.is_finite() {
        Ok(x)
    } else {
        Err(ApiError::invalid(
            "non-finite",
            format!("{at} is not finite"),
            at,
        ))
    }
}

fn vec3(v: &Value, at: &str) -> Result<[f64; 3], ApiError> {
    let a = v
        .as_array()
        .filter(|a| a.len() == 3)
        .ok_or_else(|| wrong(at, "an array of 3 numbers"))?;
    Ok([
        number(&a[0], &format!("{at}/0"))?,
        number(&a[1], &format!("{at}/1"))?,
        number(&a[2], &format!("{at}/2"))?,
    ])
}

fn vec2(v: &Value, at: &str) -> Result<[f64; 2], ApiError> {
    let a = v
        .as_array()
        .filter(|a| a.len() == 2)
        .ok_or_else(|| wrong(at, "an array of 2 numbers [u, v]"))?;
    Ok([
        number(&a[0], &format!("{at}/0"))?,
        number(&a[1], &format!("{at}/1"))?,
    ])
}

fn boolean(v: &Value, at: &str) -> Result<bool, ApiError> {
    v.as_bool().ok_or_else(|| wrong(at, "true or false"))
}

/// A finite number > 0 at `at`.
fn positive(v: &Value, at: &str) -> Result<f64, ApiError> {
    let x = number(v, at)?;
    if x > 0.0 {
        Ok(x)
    } else {
        Err(ApiError::invalid(
            "invalid-value",
            format!("{at} must be > 0"),
            at,
        ))
    }
}

fn count(v: &Value, at: &str) -> Result<usize, ApiError> {
    v.as_u64()
        .and_then(|n| usize::try_from(n).ok())
        .ok_or_else(|| wrong(at, "a non-negative integer"))
}

fn string<'a>(v: &'a Value, at: &str) -> Result<&'a str, ApiError> {
    v.as_str().ok_or_else(|| wrong(at, "a string"))
}

/// Parse a selector from the selector keys of `o` (which may hold other keys).
fn selector_in(o: &Obj, at: &str) -> Result<Selector, ApiError> {
    let forms: Vec<&str> = ["vertices", "sphere", "box"]
        .into_iter()
        .filter(|k| present(o, k).is_some())
        .collect();
    let form = match forms.as_slice() {
        [one] => *one,
        [] => {
            return Err(ApiError::invalid(
                "missing-selector",
                "a selector is needed: one of vertices, sphere, box",
                at,
            ))
        }
        _ => {
            return Err(ApiError::invalid(
                "ambiguous-selector",
                format!(
                    "exactly one selector is allowed, got {}",
                    forms.join(" and ")
                ),
                at,
            ))
        }
    };
    let v = &o[form];
    let here = format!("{at}/{form}");
    Ok(match form {
        "vertices" => {
            let a = v
                .as_array()
                .ok_or_else(|| wrong(&here, "an array of vertex indices"))?;
            let mut out = Vec::with_capacity(a.len());
            for (j, x) in a.iter().enumerate() {
                let p = format!("{here}/{j}");
                let i = x
                    .as_u64()
                    .ok_or_else(|| wrong(&p, "a non-negative integer"))?;
                match u32::try_from(i) {
                    Ok(i) => out.push(i),
                    Err(_) => {
                        return Err(ApiError::invalid(
                            "index-out-of-range",
                            format!("vertex index {i} is out of range"),
                            p,
                        )
                        .index(i))
                    }
                }
            }
            Selector::Vertices(out)
        }
        "sphere" => {
            let s = object(v, &here)?;
            only_keys(s, &["center", "radius"], &here)?;
            let center = vec3(
                s.get("center").ok_or_else(|| missing(&here, "center"))?,
                &format!("{here}/center"),
            )?;
            let rp = format!("{here}/radius");
            let radius = number(
                s.get("radius").ok_or_else(|| missing(&here, "radius"))?,
                &rp,
            )?;
            if radius < 0.0 {
                return Err(ApiError::invalid(
                    "invalid-value",
                    "radius must be >= 0",
                    rp,
                ));
            }
            Selector::Sphere { center, radius }
        }
        _ => {
            let b = object(v, &here)?;
            only_keys(b, &["min", "max"], &here)?;
            let min = vec3(
                b.get("min").ok_or_else(|| missing(&here, "min"))?,
                &format!("{here}/min"),
            )?;
            let max = vec3(
                b.get("max").ok_or_else(|| missing(&here, "max"))?,
                &format!("{here}/max"),
            )?;
            Selector::Box { min, max }
        }
    })
}

fn missing(at: &str, key: &str) -> ApiError {
    ApiError::invalid(
        "missing-field",
        format!("{key} is required"),
        format!("{at}/{key}"),
    )
}

/// A standalone selector (`anchors`, `roi`).
fn selector(v: &Value, at: &str) -> Result<Selector, ApiError> {
    let o = object(v, at)?;
    only_keys(o, &["vertices", "sphere", "box"], at)?;
    selector_in(o, at)
}

/// A name of `T`'s table at `at` (`T::from_name`), or a 422 listing the names.
fn named<T: Copy>(
    v: &Value,
    at: &str,
    what: &str,
    from_name: fn(&str) -> Option<T>,
    names: fn() -> String,
) -> Result<T, ApiError> {
    let s = string(v, at)?;
    from_name(s).ok_or_else(|| {
        ApiError::invalid(
            "invalid-value",
            format!("unknown {what} {s:?}; expected {}", names()),
            at,
        )
    })
}

/// `POST /v1/sessions` body (the contract's `SessionCreate`), within `limits`.
pub fn session_create(v: &Value, limits: &Limits) -> Result<SessionSpec, ApiError> {
    let o = object(v, "")?;
    only_keys(
        o,
        &[
            "template",
            "method",
            "weights",
            "iterations",
            "tolerance",
            "anchors",
            "roi",
            "free_parts",
        ],
        "",
    )?;
    let template = string(
        o.get("template").ok_or_else(|| missing("", "template"))?,
        "/template",
    )?
    .to_string();
    let defaults = Params::default();
    let method = match present(o, "method") {
        None => defaults.method,
        Some(m) => named(m, "/method", "method", Method::from_name, Method::names)?,
    };
    let weights = match present(o, "weights") {
        None => defaults.weights,
        Some(w) => named(w, "/weights", "weights", Weights::from_name, Weights::names)?,
    };
    let iterations = match present(o, "iterations") {
        None => defaults.iterations,
        Some(i) => {
            let i = count(i, "/iterations")?;
            if i == 0 || i > limits.max_iterations {
                return Err(ApiError::invalid(
                    "invalid-value",
                    format!("iterations must be between 1 and {}", limits.max_iterations),
                    "/iterations",
                ));
            }
            i
        }
    };
    let tolerance = match present(o, "tolerance") {
        None => defaults.tolerance,
        Some(t) => {
            let t = number(t, "/tolerance")?;
            if t < 0.0 {
                return Err(ApiError::invalid(
                    "invalid-value",
                    "tolerance must be >= 0",
                    "/tolerance",
                ));
            }
            t
        }
    };
    let anchors = present(o, "anchors")
        .map(|a| selector(a, "/anchors"))
        .transpose()?;
    let roi = present(o, "roi").map(|r| selector(r, "/roi")).transpose()?;
    let free_parts = match present(o, "free_parts") {
        None => FreeParts::default(),
        Some(f) => named(
            f,
            "/free_parts",
            "free_parts",
            FreeParts::from_name,
            FreeParts::names,
        )?,
    };
    Ok(SessionSpec {
        template,
        method,
        weights,
        iterations,
        tolerance,
        anchors,
        roi,
        free_parts,
    })
}

/// `PUT /v1/sessions/{id}/handles` body (docs/http.md `HandlesUpdate`).
pub fn handles_update(v: &Value) -> Result<HandlesSpec, ApiError> {
    let o = object(v, "")?;
    only_keys(o, &["handles", "weight"], "")?;
    let list = o
        .get("handles")
        .ok_or_else(|| missing("", "handles"))?
        .as_array()
        .ok_or_else(|| wrong("/handles", "an array of handles"))?;
    let weight = match present(o, "weight") {
        None => None,
        Some(w) => Some(Weight::new(number(w, "/weight")?).ok_or_else(|| {
            ApiError::invalid(
                "invalid-value",
                "weight must be > 0 (or null for hard constraints)",
                "/weight",
            )
        })?),
    };
    let mut handles = Vec::with_capacity(list.len());
    for (i, h) in list.iter().enumerate() {
        handles.push(handle(h, &format!("/handles/{i}"))?);
    }
    Ok(HandlesSpec { handles, weight })
}

fn handle(v: &Value, at: &str) -> Result<HandleSpec, ApiError> {
    let o = object(v, at)?;
    only_keys(
        o,
        &[
            "name",
            "vertices",
            "sphere",
            "box",
            "translation",
            "transform",
            "positions",
        ],
        at,
    )?;
    let name = present(o, "name")
        .map(|n| string(n, &format!("{at}/name")).map(str::to_string))
        .transpose()?;
    let selector = selector_in(o, at)?;
    let targets: Vec<&str> = ["translation", "transform", "positions"]
        .into_iter()
        .filter(|k| present(o, k).is_some())
        .collect();
    let target = match targets.as_slice() {
        ["translation"] => {
            Target::Translation(vec3(&o["translation"], &format!("{at}/translation"))?)
        }
        ["transform"] => {
            let here = format!("{at}/transform");
            let a = o["transform"]
                .as_array()
                .filter(|a| a.len() == 16)
                .ok_or_else(|| wrong(&here, "an array of 16 numbers (column-major 4x4)"))?;
            let mut m = [0.0; 16];
            for (k, x) in a.iter().enumerate() {
                m[k] = number(x, &format!("{here}/{k}"))?;
            }
            Target::Transform(m)
        }
        ["positions"] => {
            let here = format!("{at}/positions");
            let a = o["positions"]
                .as_array()
                .ok_or_else(|| wrong(&here, "an array of [x, y, z] positions"))?;
            let mut p = Vec::with_capacity(a.len());
            for (k, x) in a.iter().enumerate() {
                p.push(vec3(x, &format!("{here}/{k}"))?);
            }
            Target::Positions(p)
        }
        [] => {
            return Err(ApiError::invalid(
                "missing-target",
                "a handle needs one target: translation, transform or positions",
                at,
            ))
        }
        _ => {
            return Err(ApiError::invalid(
                "ambiguous-target",
                format!(
                    "exactly one target is allowed, got {}",
                    targets.join(" and ")
                ),
                at,
            ))
        }
    };
    Ok(HandleSpec {
        name,
        selector,
        target,
    })
}

/// The sketch's `View`.
fn view(v: &Value, at: &str) -> Result<View, ApiError> {
    let o = object(v, at)?;
    let kind = string(
        o.get("type").ok_or_else(|| missing(at, "type"))?,
        &format!("{at}/type"),
    )?;
    match kind {
        "plane" => {
            only_keys(o, &["type", "plane"], at)?;
            let pp = format!("{at}/plane");
            let plane = match string(o.get("plane").ok_or_else(|| missing(at, "plane"))?, &pp)? {
                "xz" => Plane::Xz,
                "xy" => Plane::Xy,
                "yz" => Plane::Yz,
                other => {
                    return Err(ApiError::invalid(
                        "invalid-value",
                        format!("unknown plane {other:?}; expected \"xz\", \"xy\" or \"yz\""),
                        pp,
                    ))
                }
            };
            Ok(View::Plane(plane))
        }
        "orthographic" => {
            only_keys(o, &["type", "eye", "target", "up"], at)?;
            let get = |k: &str| -> Result<[f64; 3], ApiError> {
                vec3(
                    o.get(k).ok_or_else(|| missing(at, k))?,
                    &format!("{at}/{k}"),
                )
            };
            let view = View::Orthographic {
                eye: get("eye")?,
                target: get("target")?,
                up: get("up")?,
            };
            crate::sketch::Frame::new(&view)
                .map_err(|e| ApiError::invalid("invalid-view", e.to_string(), at))?;
            Ok(view)
        }
        other => Err(ApiError::invalid(
            "invalid-value",
            format!("unknown view type {other:?}; expected \"plane\" or \"orthographic\""),
            format!("{at}/type"),
        )),
    }
}

fn stroke(v: &Value, at: &str) -> Result<StrokeSpec, ApiError> {
    let o = object(v, at)?;
    only_keys(o, &["points", "closed"], at)?;
    let here = format!("{at}/points");
    let list = o
        .get("points")
        .ok_or_else(|| missing(at, "points"))?
        .as_array()
        .ok_or_else(|| wrong(&here, "an array of [u, v] points"))?;
    let points = list
        .iter()
        .enumerate()
        .map(|(j, p)| vec2(p, &format!("{here}/{j}")))
        .collect::<Result<Vec<_>, _>>()?;
    let closed = match present(o, "closed") {
        None => false,
        Some(c) => boolean(c, &format!("{at}/closed"))?,
    };
    Ok(StrokeSpec { points, closed })
}

fn smoothing(v: &Value, at: &str) -> Result<Smoothing, ApiError> {
    let o = object(v, at)?;
    only_keys(o, &["lambda", "iterations", "mu"], at)?;
    let mut s = Smoothing::LIGHT;
    if let Some(l) = present(o, "lambda") {
        s.lambda = number(l, &format!("{at}/lambda"))?;
    }
    if let Some(i) = present(o, "iterations") {
        s.iterations = count(i, &format!("{at}/iterations"))?;
    }
    if let Some(m) = present(o, "mu") {
        s.mu = Some(number(m, &format!("{at}/mu"))?);
    }
    // The stroke module's ranges (λ in (0, 1], a non-amplifying Taubin μ).
    s.validate().map_err(|e| match e {
        crate::sketch::stroke::StrokeError::BadSmoothing { field, reason } => ApiError::invalid(
            "invalid-value",
            format!("smoothing {field} {reason}"),
            format!("{at}/{field}"),
        ),
        other => ApiError::invalid("invalid-value", other.to_string(), at),
    })?;
    Ok(s)
}

fn correspondence(v: &Value, at: &str, strokes: usize) -> Result<CorrespondenceSpec, ApiError> {
    let o = object(v, at)?;
    only_keys(o, &["stroke", "point", "vertex"], at)?;
    let sp = format!("{at}/stroke");
    let stroke = count(o.get("stroke").ok_or_else(|| missing(at, "stroke"))?, &sp)?;
    if stroke >= strokes {
        return Err(ApiError::invalid(
            "index-out-of-range",
            format!("stroke {stroke} does not exist (the sketch has {strokes} strokes)"),
            sp,
        )
        .index(stroke as u64));
    }
    let point = vec2(
        o.get("point").ok_or_else(|| missing(at, "point"))?,
        &format!("{at}/point"),
    )?;
    let vp = format!("{at}/vertex");
    let vertex = count(o.get("vertex").ok_or_else(|| missing(at, "vertex"))?, &vp)?;
    let vertex = u32::try_from(vertex).map_err(|_| {
        ApiError::invalid(
            "index-out-of-range",
            format!("vertex index {vertex} is out of range"),
            vp.clone(),
        )
        .index(vertex as u64)
    })?;
    Ok(CorrespondenceSpec {
        stroke,
        point,
        vertex,
    })
}

/// `POST /v1/sessions/{id}/align` and `/strokes` body (the contract's `SketchUpdate`).
pub fn sketch_update(v: &Value) -> Result<SketchSpec, ApiError> {
    let o = object(v, "")?;
    only_keys(
        o,
        &[
            "view",
            "strokes",
            "smoothing",
            "correspondences",
            "align",
            "fit",
            "alpha",
            "beta",
            "auto_correspond",
        ],
        "",
    )?;
    let view = present(o, "view")
        .map(|x| view(x, "/view"))
        .transpose()?
        .unwrap_or_default();
    let list = o
        .get("strokes")
        .ok_or_else(|| missing("", "strokes"))?
        .as_array()
        .ok_or_else(|| wrong("/strokes", "an array of strokes"))?;
    let strokes = list
        .iter()
        .enumerate()
        .map(|(i, s)| stroke(s, &format!("/strokes/{i}")))
        .collect::<Result<Vec<_>, _>>()?;
    let smoothing = present(o, "smoothing")
        .map(|x| smoothing(x, "/smoothing"))
        .transpose()?
        .unwrap_or(Smoothing::LIGHT);
    let correspondences = match present(o, "correspondences") {
        None => Vec::new(),
        Some(c) => c
            .as_array()
            .ok_or_else(|| wrong("/correspondences", "an array of correspondences"))?
            .iter()
            .enumerate()
            .map(|(k, c)| correspondence(c, &format!("/correspondences/{k}"), strokes.len()))
            .collect::<Result<Vec<_>, _>>()?,
    };
    let align = match present(o, "align") {
        None => true,
        Some(a) => boolean(a, "/align")?,
    };
    if align && correspondences.len() < MIN_ALIGN_PAIRS {
        return Err(ApiError::invalid(
            "too-few-correspondences",
            format!(
                "a similarity alignment needs at least {MIN_ALIGN_PAIRS} correspondences, got {}; \
                 add pairs or send \"align\": false",
                correspondences.len()
            ),
            "/correspondences",
        ));
    }
    let fit = match present(o, "fit") {
        None => Fit::Gradient,
        Some(f) => named(f, "/fit", "fit", Fit::from_name, Fit::names)?,
    };
    let defaults = FitWeights::default();
    let alpha = present(o, "alpha")
        .map(|a| positive(a, "/alpha"))
        .transpose()?
        .unwrap_or(defaults.alpha);
    let beta = present(o, "beta")
        .map(|b| positive(b, "/beta"))
        .transpose()?
        .unwrap_or(defaults.beta);
    let auto_correspond = match present(o, "auto_correspond") {
        None => false,
        Some(a) => boolean(a, "/auto_correspond")?,
    };
    Ok(SketchSpec {
        view,
        strokes,
        smoothing,
        correspondences,
        align,
        fit,
        weights: FitWeights { alpha, beta },
        auto_correspond,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn field(e: ApiError) -> String {
        assert_eq!(e.status.as_u16(), 422, "{e:?}");
        e.field.unwrap_or_default()
    }

    fn limits() -> Limits {
        crate::config::Config::default().limits
    }

    fn session_create(v: &Value) -> Result<SessionSpec, ApiError> {
        super::session_create(v, &limits())
    }

    #[test]
    fn session_create_defaults_and_errors() {
        let s = session_create(&json!({"template": "bar"})).unwrap();
        assert_eq!(s.method, Method::Arap);
        assert_eq!(s.iterations, 10);
        assert!(s.anchors.is_none());
        let s = session_create(&json!({"template": "bar", "method": "lse", "anchors": {"box": {"min": [0,0,0], "max": [1,1,1]}}})).unwrap();
        assert_eq!(s.method, Method::Lse);
        assert!(matches!(s.anchors, Some(Selector::Box { .. })));
        assert_eq!(
            session_create(&json!({"template": "bar", "method": "gradient"}))
                .unwrap()
                .method,
            Method::Gradient
        );
        assert_eq!(
            field(session_create(&json!({"template": "bar", "method": "poisson"})).unwrap_err()),
            "/method"
        );
        assert_eq!(
            field(session_create(&json!({"template": "bar", "metod": "lse"})).unwrap_err()),
            "/metod"
        );
        assert_eq!(
            field(session_create(&json!({"method": "lse"})).unwrap_err()),
            "/template"
        );
        assert_eq!(
            field(session_create(&json!({"template": 3})).unwrap_err()),
            "/template"
        );
        for bad in [json!(-1), json!(0), json!(limits().max_iterations + 1)] {
            assert_eq!(
                field(session_create(&json!({"template": "bar", "iterations": bad})).unwrap_err()),
                "/iterations"
            );
        }
        assert_eq!(
            field(session_create(&json!({"template": "bar", "weights": "cot"})).unwrap_err()),
            "/weights"
        );
        assert_eq!(
            field(
                session_create(
                    &json!({"template": "bar", "roi": {"sphere": {"center": [0,0], "radius": 1}}})
                )
                .unwrap_err()
            ),
            "/roi/sphere/center"
        );
        assert_eq!(field(session_create(&json!([])).unwrap_err()), "");
    }

    #[test]
    fn handles_forms_and_pointers() {
        let u = handles_update(&json!({"handles": [
            {"name": "a", "vertices": [1, 2], "translation": [0, 0, 1]},
            {"sphere": {"center": [0,0,0], "radius": 0.5}, "transform": [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]},
            {"box": {"min": [0,0,0], "max": [1,1,1]}, "positions": [[0,0,0]]}
        ], "weight": 10})).unwrap();
        assert_eq!(u.handles.len(), 3);
        assert_eq!(u.weight.map(Weight::get), Some(10.0));
        assert_eq!(u.handles[0].name.as_deref(), Some("a"));
        assert!(handles_update(&json!({"handles": [], "weight": null}))
            .unwrap()
            .weight
            .is_none());

        let e = |v: Value| field(handles_update(&v).unwrap_err());
        assert_eq!(
            e(
                json!({"handles": [{"vertices": [1], "translation": [0,0,1], "positions": [[0,0,0]]}]})
            ),
            "/handles/0"
        );
        assert_eq!(
            e(json!({"handles": [{"translation": [0,0,1]}]})),
            "/handles/0"
        );
        assert_eq!(
            e(
                json!({"handles": [{"vertices": [1], "sphere": {"center": [0,0,0], "radius": 1}, "translation": [0,0,1]}]})
            ),
            "/handles/0"
        );
        assert_eq!(
            e(json!({"handles": [{"vertices": [1, -2], "translation": [0,0,1]}]})),
            "/handles/0/vertices/1"
        );
        assert_eq!(
            e(json!({"handles": [{"vertices": [1], "transform": [1,0,0]}]})),
            "/handles/0/transform"
        );
        assert_eq!(
            e(json!({"handles": [{"vertices": [1], "translation": [0,0,1], "colour": 1}]})),
            "/handles/0/colour"
        );
        assert_eq!(e(json!({"handles": [], "weight": 0})), "/weight");
        assert_eq!(e(json!({"handels": []})), "/handels");
        let big = handles_update(
            &json!({"handles": [{"vertices": [5000000000u64], "translation": [0,0,0]}]}),
        )
        .unwrap_err();
        assert_eq!(big.kind, "index-out-of-range");
        assert_eq!(big.index, Some(5_000_000_000));
    }

    #[test]
    fn sketch_update_defaults_and_pointers() {
        let pairs: Vec<Value> = (0..4)
            .map(|k| json!({"stroke": 0, "point": [k, 0], "vertex": k}))
            .collect();
        let u = sketch_update(&json!({
            "strokes": [{"points": [[0, 0], [1, 0], [1, 1]]}],
            "correspondences": pairs,
        }))
        .unwrap();
        assert_eq!(u.view, View::Plane(Plane::Xz));
        assert!(u.align && !u.auto_correspond && !u.strokes[0].closed);
        assert_eq!(u.fit, Fit::Gradient);
        assert_eq!(
            u.weights,
            FitWeights {
                alpha: 0.2,
                beta: 1.0
            }
        );
        assert_eq!(u.correspondences[3].vertex, 3);

        let e = |v: Value| field(sketch_update(&v).unwrap_err());
        let stroke = json!([{"points": [[0, 0], [1, 0]]}]);
        // Fewer than 4 pairs with the default align.
        assert_eq!(e(json!({"strokes": stroke})), "/correspondences");
        let no_align = |extra: Value| {
            let mut o = json!({"strokes": stroke, "align": false});
            for (k, v) in extra.as_object().unwrap() {
                o[k] = v.clone();
            }
            o
        };
        assert!(sketch_update(&no_align(json!({}))).is_ok());
        assert_eq!(
            e(json!({"strokes": [{"points": [[0, 0], [1, 0, 2]]}], "align": false})),
            "/strokes/0/points/1"
        );
        assert_eq!(
            e(no_align(
                json!({"correspondences": [{"stroke": 1, "point": [0, 0], "vertex": 0}]})
            )),
            "/correspondences/0/stroke"
        );
        assert_eq!(
            e(no_align(
                json!({"correspondences": [{"stroke": 0, "point": [0], "vertex": 0}]})
            )),
            "/correspondences/0/point"
        );
        assert_eq!(
            e(no_align(json!({"view": {"type": "plane", "plane": "xw"}}))),
            "/view/plane"
        );
        assert_eq!(
            e(no_align(
                json!({"view": {"type": "orthographic", "eye": [0, 0, 0], "target": [0, 0, 0], "up": [0, 0, 1]}})
            )),
            "/view"
        );
        assert_eq!(e(no_align(json!({"fit": "poisson"}))), "/fit");
        assert_eq!(e(no_align(json!({"beta": 0}))), "/beta");
        assert_eq!(
            e(no_align(json!({"smoothing": {"lambda": 2}}))),
            "/smoothing/lambda"
        );
        assert_eq!(
            e(no_align(json!({"smoothing": {"lambda": 0.5, "mu": -0.4}}))),
            "/smoothing/mu"
        );
        assert_eq!(e(no_align(json!({"strokes": 3}))), "/strokes");
        assert_eq!(e(json!({"align": false})), "/strokes");
    }
}
