//! Triangle meshes: the solver mesh, its topology, welding, normals, built-in
//! templates, and file formats ([`io`]).

pub mod io;
pub mod normals;
pub mod rotation;
pub mod templates;
pub mod topology;
pub mod trimesh;
pub mod weld;

pub use topology::{Connectivity, Topology};
pub use trimesh::{MeshError, TriMesh};
pub use weld::{weld, Welded};
