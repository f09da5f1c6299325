//! The typed sketch command (`POST /align`, `POST /strokes`): what a request
//! asks for, checked by the request parser for everything that needs no mesh.
//! Strokes, correspondences and options mirror the contract's `SketchUpdate`.

use crate::sketch::stroke::Smoothing;
use crate::sketch::View;

/// How the aligned template is then deformed to the strokes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(into = "&'static str", try_from = "String")]
pub enum Fit {
    /// Deformation gradients with rotations propagated from the strokes'
    /// normals (the sketch-fitting thesis; docs/algorithms.md §5).
    Gradient,
    /// Laplacian surface editing with the same projection constraints.
    Lse,
    /// As-rigid-as-possible with the same projection constraints.
    Arap,
    /// Align only.
    None,
}

crate::names::named!(Fit {
    Gradient => "gradient",
    Lse => "lse",
    Arap => "arap",
    None => "none",
});

/// One stroke as drawn: points in sketch coordinates (v up).
#[derive(Debug, Clone, PartialEq)]
pub struct StrokeSpec {
    pub points: Vec<[f64; 2]>,
    pub closed: bool,
}

/// A click tying a stroke point to a template vertex.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CorrespondenceSpec {
    /// Index into the strokes (checked against their count by the parser).
    pub stroke: usize,
    /// Snapped to the nearest point of that stroke.
    pub point: [f64; 2],
    /// Solver vertex (checked against the mesh by the session).
    pub vertex: u32,
}

/// Weights of the fit (the thesis' eq. 4.4: `α` on the shape term, `β` on the
/// position term; only `β / α` matters).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitWeights {
    pub alpha: f64,
    pub beta: f64,
}

impl Default for FitWeights {
    /// The thesis' experiments: α = 0.2, β = 1.0.
    fn default() -> Self {
        FitWeights {
            alpha: 0.2,
            beta: 1.0,
        }
    }
}

/// The whole sketch command.
#[derive(Debug, Clone, PartialEq)]
pub struct SketchSpec {
    pub view: View,
    pub strokes: Vec<StrokeSpec>,
    /// Stroke smoothing ([`Smoothing::LIGHT`] unless the request says).
    pub smoothing: Smoothing,
    pub correspondences: Vec<CorrespondenceSpec>,
    /// Similarity alignment first (needs at least [`MIN_ALIGN_PAIRS`] pairs).
    pub align: bool,
    pub fit: Fit,
    pub weights: FitWeights,
    pub auto_correspond: bool,
}

/// Correspondences a similarity alignment needs (the thesis' minimum; a
/// weak-perspective pose has 6 degrees of freedom plus scale).
pub const MIN_ALIGN_PAIRS: usize = 4;
