//! What is persisted about a session and a template: everything needed to
//! rebuild it after a restart, and nothing that can be recomputed (no
//! operators, no factorization).

use serde::{Deserialize, Serialize};

use super::spec::ResolvedHandle;
use nalgebra::Matrix3;

use crate::deform::{Constraints, FreeParts, Method, Params, Projection, Weight, Weights};

/// Format version of [`SessionRecord`]; bumped on incompatible changes.
pub const RECORD_VERSION: u32 = 1;

/// The durable state of one session. Fields added after the first release
/// are `#[serde(default)]`, so older records stay readable.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SessionRecord {
    pub version: u32,
    pub id: String,
    pub template: String,
    pub method: Method,
    pub weights: Weights,
    pub iterations: usize,
    pub tolerance: f64,
    /// #A anchored solver vertices (the anchor selector, resolved at creation).
    pub anchors: Vec<u32>,
    /// The ROI selector resolved at creation; `None`: every vertex may move.
    pub roi: Option<Vec<u32>>,
    /// The current handle set, resolved to vertices and absolute targets.
    pub handles: Vec<ResolvedHandle>,
    /// `None`: hard handles; `Some(w)`: soft with weight w.
    pub weight: Option<f64>,
    pub revision: u64,
    /// RFC 3339 (UTC).
    pub created_at: String,
    pub updated_at: String,
    /// Figures of the last solve, answered again by `GET /mesh`.
    #[serde(default)]
    pub last: LastSolve,
    /// The similarity every alignment so far applied to the template
    /// (column-major 4×4; `None`: none yet). The session's rest pose is the
    /// template moved by it.
    #[serde(default)]
    pub alignment: Option<[f64; 16]>,
    /// The sketch constraints of the last `/strokes`, if any.
    #[serde(default)]
    pub sketch: Option<SketchRecord>,
    /// The revision whose positions are the answer of a `PUT /handles`
    /// solve of this record's own resolved constraints: its `handles`,
    /// `weight`, `sketch`, anchors and ROI, under its method parameters.
    /// While it equals `revision`, a `PUT /handles` resolving to the same
    /// handles and weight is a repeat and changes nothing
    /// (`session::repeat`). Every other change (`/align`, `/strokes`, a
    /// record older than this field) leaves it behind the revision.
    #[serde(default)]
    pub solved_revision: Option<u64>,
    /// What parts that nothing holds do; records written before the option
    /// existed read as the default, `follow`.
    #[serde(default)]
    pub free_parts: FreeParts,
    /// The tenant that opened the session (SHA-256 hex of its token, see
    /// `session::tenant`); `None`: opened with authentication off, or
    /// written before owners existed — visible only while it is off.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub owner: Option<String>,
}

/// The sketch constraints a session keeps: they hold in every solve (handle
/// moves included) until the next `/strokes` replaces them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SketchRecord {
    /// Rows of the view rotation and its origin.
    pub axes: [[f64; 3]; 3],
    pub origin: [f64; 3],
    /// (vertex, sketch target (u, v), weight) of the projection constraints.
    pub points: Vec<(u32, [f64; 2], f64)>,
    /// Rotation anchors of a gradient fit: (vertices, rotation rows).
    #[serde(default)]
    pub rotations: Vec<(Vec<u32>, [[f64; 3]; 3])>,
    /// The fit that made them, and the sketch's counts (for the summary).
    pub fit: super::sketch_spec::Fit,
    pub strokes: usize,
    pub correspondences: usize,
}

impl SketchRecord {
    /// Add these constraints to `c`: the projection, and with `rotations`
    /// (the gradient method) the rotation anchors. Weights that are not
    /// finite and positive (a damaged record) are skipped.
    pub fn apply_to(&self, c: &mut Constraints, rotations: bool) {
        c.projection = Some(Projection {
            axes: self.axes,
            origin: self.origin,
            points: self
                .points
                .iter()
                .filter_map(|&(v, t, w)| Weight::new(w).map(|w| (v, t, w)))
                .collect(),
        });
        if rotations {
            c.rotations.extend(
                self.rotations
                    .iter()
                    .map(|(set, r)| (set.clone(), Matrix3::from_fn(|i, j| r[i][j]))),
            );
        }
    }
}

/// What the last acknowledged solve reported.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct LastSolve {
    pub energy: Option<f64>,
    pub max_constraint_error: f64,
    pub iterations: usize,
}

impl From<&super::encode::SolveFigures> for LastSolve {
    fn from(f: &super::encode::SolveFigures) -> LastSolve {
        LastSolve {
            energy: f.energy,
            max_constraint_error: f.max_constraint_error,
            iterations: f.iterations,
        }
    }
}

/// An uploaded template: the raw file and how to read it again.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TemplateMeta {
    pub name: String,
    /// The upload's Content-Type (re-detected on load, like the upload was).
    pub content_type: Option<String>,
    pub created_at: String,
    /// Upload order, for listing.
    pub seq: u64,
    /// The tenant that uploaded it, as for [`SessionRecord::owner`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub owner: Option<String>,
}

impl SessionRecord {
    /// The engine parameters (the session's defaults for every solve).
    pub fn params(&self) -> Params {
        Params {
            method: self.method,
            weights: self.weights,
            iterations: self.iterations,
            tolerance: self.tolerance,
        }
    }
}

/// Now as RFC 3339 with milliseconds (UTC).
pub fn now_rfc3339() -> String {
    humantime::format_rfc3339_millis(std::time::SystemTime::now()).to_string()
}

/// #V by 3 positions as little-endian f64 bytes (24 bytes per vertex).
pub fn positions_to_bytes(p: &[[f64; 3]]) -> Vec<u8> {
    let mut out = Vec::with_capacity(p.len() * 24);
    for c in p.iter().flatten() {
        out.extend_from_slice(&c.to_le_bytes());
    }
    out
}

/// Inverse of [`positions_to_bytes`]; `None` when the length is not a
/// multiple of 24 or a value is not finite.
pub fn positions_from_bytes(b: &[u8]) -> Option<Vec<[f64; 3]>> {
    if !b.len().is_multiple_of(24) {
        return None;
    }
    let mut out = Vec::with_capacity(b.len() / 24);
    for v in b.chunks_exact(24) {
        let mut p = [0.0; 3];
        for (d, c) in v.chunks_exact(8).enumerate() {
            let mut a = [0u8; 8];
            a.copy_from_slice(c);
            p[d] = f64::from_le_bytes(a);
        }
        if p.iter().any(|c| !c.is_finite()) {
            return None;
        }
        out.push(p);
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn positions_round_trip_bit_exactly() {
        let p = vec![[0.1, -2.5e-300, 3.0], [f64::MIN_POSITIVE, 1e300, -0.0]];
        let back = positions_from_bytes(&positions_to_bytes(&p)).unwrap();
        assert_eq!(
            back.iter()
                .flatten()
                .map(|c| c.to_bits())
                .collect::<Vec<_>>(),
            p.iter().flatten().map(|c| c.to_bits()).collect::<Vec<_>>()
        );
        assert!(positions_from_bytes(&[0u8; 23]).is_none());
        assert!(positions_from_bytes(&positions_to_bytes(&[[f64::NAN, 0.0, 0.0]])).is_none());
    }

    #[test]
    fn a_record_written_before_free_parts_reads_as_follow() {
        let old = serde_json::json!({
            "version": 1, "id": "s", "template": "bar", "method": "arap",
            "weights": "cotangent", "iterations": 10, "tolerance": 1e-4,
            "anchors": [1, 2], "roi": null, "handles": [], "weight": null,
            "revision": 3, "created_at": "2026-01-01T00:00:00.000Z",
            "updated_at": "2026-01-01T00:00:00.000Z"
        });
        let r: SessionRecord = serde_json::from_value(old).unwrap();
        assert_eq!(r.free_parts, FreeParts::Follow);
        let mut rest = r.clone();
        rest.free_parts = FreeParts::Rest;
        let json = serde_json::to_value(&rest).unwrap();
        assert_eq!(json["free_parts"], "rest");
        assert_eq!(serde_json::from_value::<SessionRecord>(json).unwrap(), rest);
        assert!(serde_json::from_str::<FreeParts>("\"stay\"").is_err());
    }

    #[test]
    fn records_without_an_owner_read_as_owned_by_nobody() {
        let old = serde_json::json!({
            "version": 1, "id": "s", "template": "bar", "method": "arap",
            "weights": "cotangent", "iterations": 10, "tolerance": 1e-4,
            "anchors": [], "roi": null, "handles": [], "weight": null,
            "revision": 0, "created_at": "2026-01-01T00:00:00.000Z",
            "updated_at": "2026-01-01T00:00:00.000Z"
        });
        let r: SessionRecord = serde_json::from_value(old).unwrap();
        assert_eq!(r.owner, None);
        // Owned by nobody: written as before, without the field.
        assert!(serde_json::to_value(&r).unwrap().get("owner").is_none());
        let mut owned = r.clone();
        owned.owner = Some("ab".repeat(32));
        let json = serde_json::to_value(&owned).unwrap();
        assert_eq!(json["owner"], "ab".repeat(32));
        assert_eq!(
            serde_json::from_value::<SessionRecord>(json).unwrap(),
            owned
        );

        let meta: TemplateMeta = serde_json::from_value(serde_json::json!({
            "name": "spot", "content_type": null,
            "created_at": "2026-01-01T00:00:00.000Z", "seq": 1
        }))
        .unwrap();
        assert_eq!(meta.owner, None);
        let owned = TemplateMeta {
            owner: Some("cd".repeat(32)),
            ..meta
        };
        let json = serde_json::to_value(&owned).unwrap();
        assert_eq!(serde_json::from_value::<TemplateMeta>(json).unwrap(), owned);
    }

    #[test]
    fn methods_and_weights_are_stored_by_name() {
        for &m in Method::ALL {
            let json = serde_json::to_string(&m).unwrap();
            assert_eq!(json, format!("{:?}", m.name()));
            assert_eq!(serde_json::from_str::<Method>(&json).unwrap(), m);
        }
        for &w in Weights::ALL {
            assert_eq!(Weights::from_name(w.name()), Some(w));
        }
        assert!(serde_json::from_str::<Method>("\"poisson\"").is_err());
        assert_eq!(
            Method::names(),
            "\"arap\", \"laplacian\", \"lse\" or \"gradient\""
        );
    }
}
