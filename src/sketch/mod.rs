//! Fitting a template to a 2D sketch: plain library code (no tokio, no HTTP)
//! beside [`crate::deform`], one algorithm per file.
//!
//! - [`view`]: the sketch's view of the template (a coordinate plane or an
//!   orthographic camera) as an orthonormal frame: projection, depth, camera
//!   coordinates.
//! - [`contour`]: the template's contour (silhouette) edges and outer outline
//!   under a view, chained into polylines with 2D normals; nearest-outline
//!   queries and the fit RMS.
//! - [`correspond`]: automatic stroke-to-contour correspondences by HMM
//!   (Viterbi) matching.

pub mod contour;
pub mod correspond;
mod grid;
pub mod view;

pub use view::{Frame, Plane, View, ViewError};
