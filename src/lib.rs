//! deformd: interactive mesh deformation, as a library and as an HTTP service.
//!
//! A client opens a *session* on a template mesh, moves handles, and gets the
//! deformed mesh back as glTF. The sparse system of the chosen method is built
//! and factorized once per session; moving handles only changes right-hand sides.
//!
//! # Layout
//!
//! - [`mesh`]: the triangle mesh ([`mesh::TriMesh`]), its topology, welding of
//!   split glTF vertices, normals, the built-in templates, and [`mesh::io`]
//!   (glTF/GLB, OBJ and OFF import; glTF/GLB export of the *same* asset).
//! - [`deform`]: plain-Rust deformation engine: Laplacian operators, the
//!   factorize-once sparse Cholesky solver, constraints, and one file per method
//!   (`laplacian`, `lse`, `arap`). No tokio, no HTTP: embed it directly.
//! - [`sketch`]: plain-Rust sketch fitting: views, strokes, alignment,
//!   contours and correspondences (no tokio, no HTTP).
//! - [`session`]: sessions (template + method + constraints + prepared system),
//!   the session store with expiry and memory accounting.
//! - [`api`]: the axum router, request/response types, problem+json errors and
//!   content negotiation; `app` builds the router for the binary and the tests.
//! - [`auth`]: bearer tokens as SHA-256 digests; the tenant a token stands for.
//! - [`fuzzing`]: one entry per fuzz target (`fuzz/`), bytes in, the
//!   handlers' parse and validation path, panics when a property fails.
//! - [`config`]: typed configuration: embedded defaults, a TOML file, `DEFORMD_*`
//!   environment overrides.

pub mod api;
pub mod auth;
pub mod config;
pub mod deform;
pub mod fuzzing;
pub mod media;
pub mod memory;
pub mod mesh;
mod names;
pub mod session;
pub mod sketch;

pub use api::app;

/// The README's Rust example is compiled and run as a doctest, so it stays true.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;
