//! The encoder stage: positions → the negotiated representation (GLB, .gltf
//! with embedded buffers, or the API's JSON). Runs on the CPU pool; reports
//! how long it took so the answer's Server-Timing can show it.

use std::time::Instant;

use serde::Serialize;

use super::template::Template;
use crate::media;
use crate::mesh::io::{ExportError, ExportFormat};

/// A mesh representation the server can answer with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Encoding {
    Glb,
    Gltf,
    Json,
}

impl Encoding {
    pub fn media_type(self) -> &'static str {
        match self {
            Encoding::Glb => media::GLB,
            Encoding::Gltf => media::GLTF,
            Encoding::Json => media::JSON,
        }
    }
}

/// The figures of a session's JSON answer (docs/http.md "application/json").
#[derive(Debug, Clone, Serialize)]
pub struct SolveFigures {
    pub revision: u64,
    pub refactorized: bool,
    pub energy: Option<f64>,
    pub max_constraint_error: f64,
    pub iterations: usize,
    /// What a sketch answer (`/align`, `/strokes`) adds; `None` otherwise.
    pub sketch: Option<SketchFigures>,
}

impl SolveFigures {
    /// The figures of the acknowledged state of `record`: its revision and
    /// its last solve's figures, nothing factorized by this request
    /// (`GET /mesh`, and a `PUT /handles` that repeats the current set).
    pub fn acknowledged(record: &super::record::SessionRecord) -> SolveFigures {
        let last = &record.last;
        SolveFigures {
            revision: record.revision,
            refactorized: false,
            energy: last.energy,
            max_constraint_error: last.max_constraint_error,
            iterations: last.iterations,
            sketch: None,
        }
    }
}

/// The figures of a sketch answer.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SketchFigures {
    /// The alignment this request computed (`None`: it computed none).
    pub alignment: Option<AlignmentFigures>,
    /// The fit (`/strokes` only).
    pub fit: Option<FitFigures>,
}

/// A similarity alignment: its column-major 4×4, scale, the RMS residual of
/// the correspondences in sketch units, and whether they were coplanar.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AlignmentFigures {
    pub matrix: [f64; 16],
    pub scale: f64,
    pub rms: f64,
    pub coplanar: bool,
}

/// A fit: its method, the RMS from the stroke samples to the answer's
/// projected outline (sketch units), the vertices the sketch constrains and
/// the correspond–deform rounds.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FitFigures {
    pub method: super::sketch_spec::Fit,
    pub rms: f64,
    pub matched: usize,
    pub rounds: usize,
}

#[derive(Serialize)]
struct JsonHead<'a> {
    session: &'a str,
    revision: u64,
    refactorized: bool,
    energy: Option<f64>,
    max_constraint_error: f64,
    iterations: usize,
    timings_ms: serde_json::Map<String, serde_json::Value>,
    #[serde(skip_serializing_if = "Option::is_none")]
    alignment: Option<Option<&'a AlignmentFigures>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    fit: Option<&'a FitFigures>,
}

/// Encode a session's positions (#V by 3). `timings_ms` are the phases so
/// far (factorize, solve, ...); the JSON answer adds `encode`. Returns the
/// body and the seconds spent encoding.
pub fn encode_session(
    template: &Template,
    session: &str,
    positions: &[[f64; 3]],
    figures: &SolveFigures,
    timings_ms: &[(&str, f64)],
    enc: Encoding,
) -> Result<(Vec<u8>, f64), ExportError> {
    let t0 = Instant::now();
    match enc {
        Encoding::Glb | Encoding::Gltf => {
            let f = if enc == Encoding::Glb {
                ExportFormat::Glb
            } else {
                ExportFormat::Gltf
            };
            let body = template.asset.export(positions, f)?;
            Ok((body, t0.elapsed().as_secs_f64()))
        }
        Encoding::Json => {
            let pos =
                serde_json::to_vec(positions).map_err(|e| ExportError::Serialize(e.to_string()))?;
            let encode_s = t0.elapsed().as_secs_f64();
            let mut t: serde_json::Map<String, serde_json::Value> = timings_ms
                .iter()
                .map(|(k, v)| (k.to_string(), finite_or_zero(*v).into()))
                .collect();
            t.insert("encode".into(), (encode_s * 1e3).into());
            let head = JsonHead {
                session,
                revision: figures.revision,
                refactorized: figures.refactorized,
                energy: figures.energy.filter(|e| e.is_finite()),
                max_constraint_error: finite_or_zero(figures.max_constraint_error),
                iterations: figures.iterations,
                timings_ms: t,
                alignment: figures.sketch.as_ref().map(|s| s.alignment.as_ref()),
                fit: figures.sketch.as_ref().and_then(|s| s.fit.as_ref()),
            };
            Ok((splice(&head, "positions", &pos)?, encode_s))
        }
    }
}

/// Encode a template at rest; JSON is `{"template", "positions", "triangles"}`.
pub fn encode_template(template: &Template, enc: Encoding) -> Result<(Vec<u8>, f64), ExportError> {
    let t0 = Instant::now();
    let body = match enc {
        Encoding::Glb => template.asset.export_rest(ExportFormat::Glb)?,
        Encoding::Gltf => template.asset.export_rest(ExportFormat::Gltf)?,
        Encoding::Json => {
            #[derive(Serialize)]
            struct Body<'a> {
                template: &'a str,
                positions: &'a [[f64; 3]],
                triangles: &'a [[u32; 3]],
            }
            serde_json::to_vec(&Body {
                template: &template.id,
                positions: &template.mesh.positions,
                triangles: &template.mesh.triangles,
            })
            .map_err(|e| ExportError::Serialize(e.to_string()))?
        }
    };
    Ok((body, t0.elapsed().as_secs_f64()))
}

fn finite_or_zero(x: f64) -> f64 {
    if x.is_finite() {
        x
    } else {
        0.0
    }
}

/// `head` serialized as a JSON object with one more member `key: raw`.
fn splice<T: Serialize>(head: &T, key: &str, raw: &[u8]) -> Result<Vec<u8>, ExportError> {
    let mut out = serde_json::to_vec(head).map_err(|e| ExportError::Serialize(e.to_string()))?;
    if out.last() != Some(&b'}') {
        return Err(ExportError::Serialize("head is not an object".into()));
    }
    out.pop();
    if out.len() > 1 {
        out.push(b',');
    }
    out.extend_from_slice(
        &serde_json::to_vec(key).map_err(|e| ExportError::Serialize(e.to_string()))?,
    );
    out.push(b':');
    out.extend_from_slice(raw);
    out.push(b'}');
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn json_answer_is_one_valid_object() {
        let t = Template::builtin("plane").unwrap();
        let fig = SolveFigures {
            revision: 2,
            refactorized: true,
            energy: Some(f64::NAN),
            max_constraint_error: 0.0,
            iterations: 1,
            sketch: None,
        };
        let (body, _) = encode_session(
            &t,
            "abc",
            &t.mesh.positions,
            &fig,
            &[("solve", 1.5)],
            Encoding::Json,
        )
        .unwrap();
        let v: serde_json::Value = serde_json::from_slice(&body).unwrap();
        assert_eq!(v["session"], "abc");
        assert_eq!(v["revision"], 2);
        assert!(v["energy"].is_null());
        assert_eq!(v["timings_ms"]["solve"], 1.5);
        assert!(v["timings_ms"]["encode"].as_f64().unwrap() >= 0.0);
        assert_eq!(
            v["positions"].as_array().unwrap().len(),
            t.mesh.positions.len()
        );
        assert_eq!(
            v["positions"][3][0].as_f64().unwrap(),
            t.mesh.positions[3][0]
        );
    }
}
