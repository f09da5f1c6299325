//! Templates: the built-ins (generated in code, always present, listed first)
//! and uploads, each with its asset, welded solver mesh, topology and the
//! figures of its summary. Immutable once built, shared by sessions.

use std::sync::{Arc, RwLock};

use super::tenant::Tenant;
use crate::mesh::io::{Asset, Format, ImportError};
use crate::mesh::{templates, Topology, TriMesh};

/// One template, ready for sessions.
#[derive(Debug)]
pub struct Template {
    pub id: String,
    pub name: String,
    pub builtin: bool,
    pub asset: Asset,
    /// The welded solver mesh (a copy of `asset.mesh()`, shared with deformers).
    pub mesh: Arc<TriMesh>,
    pub topology: Arc<Topology>,
    pub components: usize,
    pub boundary_loops: usize,
    /// Axis-aligned bounds of the solver vertices (zeros for an empty mesh).
    pub bbox: ([f64; 3], [f64; 3]),
    /// Upload order (0 for built-ins), for listing.
    pub seq: u64,
    /// The tenant that uploaded it (`None`: a built-in, or uploaded with
    /// authentication off); see [`Template::visible_to`].
    pub owner: Option<String>,
}

impl Template {
    /// Build from an asset: its topology and summary figures.
    pub fn new(id: String, name: String, builtin: bool, asset: Asset, seq: u64) -> Template {
        let mesh = Arc::new(asset.mesh().clone());
        let topology = asset.topology().clone();
        let bbox = mesh.bbox();
        Template {
            id,
            name,
            builtin,
            components: topology.component_count(),
            boundary_loops: topology.boundary_loops().len(),
            asset,
            mesh,
            topology,
            bbox,
            seq,
            owner: None,
        }
    }

    /// Whether `tenant` may see (list, read, use) this template: a
    /// built-in always, an upload when the tenant sees its owner.
    pub fn visible_to(&self, tenant: &Tenant) -> bool {
        self.builtin || tenant.sees(self.owner.as_deref())
    }

    /// A built-in template by id.
    pub fn builtin(id: &str) -> Option<Template> {
        let mesh = templates::builtin(id)?;
        Some(Template::new(
            id.to_string(),
            id.to_string(),
            true,
            Asset::from_mesh(mesh),
            0,
        ))
    }

    /// Read an upload (format from the Content-Type, else sniffed).
    pub fn import(
        id: String,
        name: String,
        content_type: Option<&str>,
        bytes: &[u8],
        max_vertices: usize,
        seq: u64,
    ) -> Result<Template, ImportError> {
        let format = Format::detect(content_type, bytes)?;
        let asset = Asset::import(bytes, format, max_vertices)?;
        // No faces, or only zero-area ones: nothing to deform (422).
        asset.mesh().validate_geometry()?;
        Ok(Template::new(id, name, false, asset, seq))
    }
}

/// The set of templates, in listing order (built-ins, then uploads by time).
#[derive(Debug, Default)]
pub struct Registry {
    list: RwLock<Vec<Arc<Template>>>,
}

impl Registry {
    pub fn list(&self) -> Vec<Arc<Template>> {
        self.list.read().unwrap_or_else(|p| p.into_inner()).clone()
    }

    pub fn get(&self, id: &str) -> Option<Arc<Template>> {
        self.list
            .read()
            .unwrap_or_else(|p| p.into_inner())
            .iter()
            .find(|t| t.id == id)
            .cloned()
    }

    /// Add (or replace, by id), keeping built-ins first and uploads by `seq`.
    pub fn insert(&self, t: Arc<Template>) {
        let mut l = self.list.write().unwrap_or_else(|p| p.into_inner());
        l.retain(|x| x.id != t.id);
        l.push(t);
        l.sort_by_key(|x| (!x.builtin, x.seq));
    }

    pub fn remove(&self, id: &str) -> Option<Arc<Template>> {
        let mut l = self.list.write().unwrap_or_else(|p| p.into_inner());
        let i = l.iter().position(|t| t.id == id)?;
        Some(l.remove(i))
    }

    pub fn len(&self) -> usize {
        self.list.read().unwrap_or_else(|p| p.into_inner()).len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn max_seq(&self) -> u64 {
        self.list().iter().map(|t| t.seq).max().unwrap_or(0)
    }
}
