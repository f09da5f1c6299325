//! Fitting a template to a 2D sketch: plain library code (no tokio, no HTTP)
//! beside [`crate::deform`], one algorithm per file.
//!
//! - [`view`]: the sketch's view of the template (a coordinate plane or an
//!   orthographic camera) as an orthonormal frame: projection, depth, camera
//!   coordinates.
//! - [`stroke`]: strokes as drawn: validation, arc-length resampling,
//!   smoothing, tangents and outward normals, snapping a click.
//! - [`align`]: the similarity that puts the template onto the sketch from
//!   point correspondences (weak perspective), and Umeyama's 3D–3D similarity.
//! - [`contour`]: the template's contour (silhouette) edges and outer outline
//!   under a view, chained into polylines with 2D normals; nearest-outline
//!   queries and the fit RMS.
//! - [`correspond`]: automatic stroke-to-contour correspondences by HMM
//!   (Viterbi) matching.
//! - [`fit`]: the pipeline — a processed [`fit::Sketch`] with snapped
//!   correspondences, its alignment, and the fit with projection
//!   constraints, alternating automatic correspondences and deformation.

pub mod align;
pub mod contour;
pub mod correspond;
pub mod fit;
mod grid;
pub mod stroke;
pub mod view;

pub use view::{Frame, Plane, View, ViewError};
