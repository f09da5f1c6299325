//! The source asset: every template, whatever its input format, held as one
//! glTF document plus the map from each glTF vertex to its welded solver
//! vertex (docs/architecture.md "Core types", docs/http.md "Vertex indices").
//!
//! * glTF input (GLB or `.gltf` with embedded buffers) is kept as uploaded
//!   ([`gltf_import`](super::gltf_import)); its buffers are merged into one.
//! * Built-in templates ([`Asset::from_mesh`]) and OBJ/OFF files
//!   ([`Asset::from_surface`]) are converted once into a glTF with one mesh,
//!   one primitive (POSITION, NORMAL, TEXCOORD_0 when the file had UVs) and a
//!   default-scene node.
//!
//! So there is a single exporter ([`gltf_export`](super::gltf_export)): it
//! writes the *same* document back with new POSITION, NORMAL and TANGENT
//! data ([`Shading`] says where normals come from).
//!
//! The solver mesh ([`Asset::mesh`]) is in world space (node transforms
//! applied), f64, with one vertex per distinct position in order of first
//! appearance over (meshes, node instances of each mesh, primitives,
//! vertices); positions under different node world matrices are never
//! merged (see `weld_by_transform`). Triangles that collapse when welded (a repeated index) are
//! dropped from the solver mesh only; the glTF keeps them.

use std::collections::HashMap;
use std::sync::Arc;

use nalgebra::{Matrix3, Matrix4, Vector3, Vector4};
use serde_json::Value;

use super::error::{ExportError, ImportError};
use super::frames;
use super::gltf_export::{self, Attribute, PrimAttributes};
use super::gltf_import;
use super::surface::Surface;
use crate::media;
use crate::mesh::normals::vertex_normals;
use crate::mesh::weld::weld;
use crate::mesh::{Topology, TriMesh};

/// An input file format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Format {
    /// Binary glTF (`model/gltf-binary`).
    Glb,
    /// glTF JSON with embedded (data URI) buffers (`model/gltf+json`).
    Gltf,
    /// Wavefront OBJ (`model/obj`).
    Obj,
    /// Object File Format (`model/off`).
    Off,
}

impl Format {
    /// The format of an upload, from its Content-Type and its bytes
    /// (docs/http.md "Templates"; parameters such as `; charset=utf-8` are
    /// ignored). The bytes are sniffed in every case ([`sniff`]: the GLB magic
    /// `glTF`, a leading `{`, an `OFF` header line, `v` and `f` lines):
    ///
    /// * a mesh type (`model/gltf-binary`, `model/gltf+json`, `model/obj`,
    ///   `model/off`) is taken at its word unless the bytes clearly are
    ///   another mesh format, which is [`ImportError::ContentTypeMismatch`]
    ///   (a GLB labelled `model/gltf+json`, say); bytes that sniff as nothing
    ///   go to the declared format's reader, which says what is wrong;
    /// * `text/plain`, `application/octet-stream` or no Content-Type: the
    ///   sniffed format, else [`ImportError::UnknownFormat`];
    /// * `application/json`: a glTF JSON document, the one mesh format that
    ///   is JSON; any other mesh format is a mismatch;
    /// * any other type: a mismatch when the bytes are a mesh format, else
    ///   [`ImportError::UnsupportedMediaType`].
    pub fn detect(content_type: Option<&str>, bytes: &[u8]) -> Result<Format, ImportError> {
        let essence = content_type
            .map(|c| {
                c.split(';')
                    .next()
                    .unwrap_or("")
                    .trim()
                    .to_ascii_lowercase()
            })
            .unwrap_or_default();
        let sniffed = sniff(bytes);
        let mismatch = |body: Format| ImportError::ContentTypeMismatch {
            received: essence.clone(),
            body,
        };
        let declared = match essence.as_str() {
            "" | "text/plain" | "application/octet-stream" => {
                return sniffed.ok_or(ImportError::UnknownFormat)
            }
            media::GLB => Format::Glb,
            media::GLTF | media::JSON => Format::Gltf,
            media::OBJ => Format::Obj,
            media::OFF => Format::Off,
            _ => {
                return Err(match sniffed {
                    Some(body) => mismatch(body),
                    None => ImportError::UnsupportedMediaType(essence.clone()),
                })
            }
        };
        match sniffed {
            Some(body) if body != declared => Err(mismatch(body)),
            _ => Ok(declared),
        }
    }

    /// What the format is, for messages: "a binary glTF (GLB)", ...
    pub fn describe(self) -> &'static str {
        match self {
            Format::Glb => "a binary glTF (GLB)",
            Format::Gltf => "a glTF JSON document",
            Format::Obj => "a Wavefront OBJ file",
            Format::Off => "an OFF file",
        }
    }

    /// The IANA media type of the format.
    pub fn media_type(self) -> &'static str {
        match self {
            Format::Glb => media::GLB,
            Format::Gltf => media::GLTF,
            Format::Obj => media::OBJ,
            Format::Off => media::OFF,
        }
    }
}

/// Guess the format from the bytes of a file; None when they look like no
/// mesh format.
fn sniff(bytes: &[u8]) -> Option<Format> {
    if bytes.starts_with(b"glTF") {
        return Some(Format::Glb);
    }
    let text = bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes);
    let start = text.iter().position(|b| !b.is_ascii_whitespace());
    let start = start?;
    if text[start] == b'{' {
        return Some(Format::Gltf);
    }
    // OFF: the first non-comment line is the header keyword (OFF, COFF, NOFF,
    // CNOFF, STOFF, 4OFF, nOFF, ...), possibly followed by the counts.
    let mut lines = text
        .split(|&b| b == b'\n')
        .map(|l| l.trim_ascii())
        .filter(|l| !l.is_empty());
    let first_code = lines.clone().find(|l| !l.starts_with(b"#"));
    if let Some(line) = first_code {
        let word = line
            .split(|b| b.is_ascii_whitespace())
            .next()
            .unwrap_or(b"");
        if word.ends_with(b"OFF") && word.len() <= 6 && word.iter().all(u8::is_ascii_alphanumeric) {
            return Some(Format::Off);
        }
    }
    let is_kw = |l: &[u8], kw: u8| {
        l.first() == Some(&kw) && l.get(1).is_some_and(|b| b.is_ascii_whitespace())
    };
    let (mut has_v, mut has_f) = (false, false);
    for l in lines.by_ref() {
        has_v |= is_kw(l, b'v');
        has_f |= is_kw(l, b'f');
        if has_v && has_f {
            return Some(Format::Obj);
        }
    }
    None
}

/// glTF vertices of a converted surface: #G file position index, optional
/// #G UVs, #T triangles over glTF vertices.
type GlVertices = (Vec<u32>, Option<Vec<[f32; 2]>>, Vec<[u32; 3]>);

/// An output format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ExportFormat {
    /// Binary glTF: one BIN chunk buffer.
    Glb,
    /// glTF JSON, buffer embedded as a base64 data URI.
    Gltf,
}

impl ExportFormat {
    /// The IANA media type of the format.
    pub fn media_type(self) -> &'static str {
        match self {
            ExportFormat::Glb => media::GLB,
            ExportFormat::Gltf => media::GLTF,
        }
    }
}

/// A glTF document as kept by an [`Asset`]: the JSON tree (edited as a
/// `serde_json::Value`, so unknown extensions and extras survive) and its
/// single binary buffer (buffer 0).
/// Also what the exporter needs to know of the *original* document (who
/// references each accessor, which bytes each one owns), computed once here
/// rather than on every answer.
#[derive(Debug, Clone)]
pub(crate) struct Document {
    pub json: Value,
    pub bin: Vec<u8>,
    pub plan: gltf_export::ExportPlan,
}

impl Document {
    pub fn new(json: Value, bin: Vec<u8>) -> Document {
        let plan = gltf_export::ExportPlan::of(&json);
        Document { json, bin, plan }
    }
}

/// One primitive of one node instance of a mesh, as seen by the solver.
#[derive(Debug, Clone)]
pub(crate) struct PrimInstance {
    /// Node that instantiates the mesh.
    pub node: usize,
    /// Mesh index in the document.
    pub mesh: usize,
    /// Primitive index in the mesh.
    pub primitive: usize,
    /// 0 for the first node instance of `mesh` (in scene traversal order),
    /// 1, 2, ... for further instances.
    pub instance: usize,
    /// Node world matrix (local -> world).
    pub world: Matrix4<f64>,
    /// Inverse of `world` (world -> local).
    pub world_inv: Matrix4<f64>,
    /// `world` is exactly the identity (no arithmetic on export).
    pub identity: bool,
    /// #G glTF vertex of this primitive -> welded solver vertex.
    pub to_welded: Vec<u32>,
    /// What the primitive stores at rest.
    pub rest: RestAttributes,
}

/// A primitive instance's vertex data as stored (local space, f32): written
/// back bit for bit where nothing moved, and the authored frames that
/// [`frames`](super::frames) turns where something did.
#[derive(Debug, Clone, Default)]
pub(crate) struct RestAttributes {
    /// #G positions.
    pub positions: Vec<[f32; 3]>,
    /// #G normals, when the primitive has NORMAL.
    pub normals: Option<Vec<[f32; 3]>>,
    /// #G tangents (xyz, handedness w), when the primitive has TANGENT.
    pub tangents: Option<Vec<[f32; 4]>>,
}

/// Where exported normals come from.
#[derive(Debug, Clone)]
enum Shading {
    /// Area-weighted normals of the deformed welded mesh, recomputed on
    /// every export (built-in templates, OBJ, OFF: they have no authored
    /// normals; every glTF vertex of a welded vertex gets its normal).
    Smooth,
    /// The glTF's own NORMAL and TANGENT, turned with the local rotation of
    /// the deformation ([`frames`](super::frames)); a primitive without
    /// NORMAL gets none. The one-rings come from the asset's topology.
    Authored,
}

impl PrimInstance {
    /// World -> local for a point.
    pub fn to_local_point(&self, p: &[f64; 3]) -> [f64; 3] {
        if self.identity {
            return *p;
        }
        let v = self.world_inv * Vector4::new(p[0], p[1], p[2], 1.0);
        [v[0], v[1], v[2]]
    }

    /// How this instance's stored normals and tangents turn with a
    /// world-space rotation (through its node transform).
    fn frame_transform(&self) -> frames::FrameTransform {
        frames::FrameTransform::new((!self.identity).then(|| {
            let l: Matrix3<f64> = self.world.fixed_view::<3, 3>(0, 0).into_owned();
            let l_inv: Matrix3<f64> = self.world_inv.fixed_view::<3, 3>(0, 0).into_owned();
            (l, l_inv)
        }))
    }

    /// World -> local for a normal: the transpose of the linear part of the
    /// world matrix (normals map local -> world by the inverse transpose),
    /// renormalised. A zero or non-finite result falls back to +Z.
    pub fn to_local_normal(&self, n: &[f64; 3]) -> [f64; 3] {
        let v = if self.identity {
            Vector3::new(n[0], n[1], n[2])
        } else {
            let lin: Matrix3<f64> = self.world.fixed_view::<3, 3>(0, 0).into_owned();
            lin.transpose() * Vector3::new(n[0], n[1], n[2])
        };
        let len = v.norm();
        if len > 0.0 && len.is_finite() {
            [v[0] / len, v[1] / len, v[2] / len]
        } else {
            [0.0, 0.0, 1.0]
        }
    }
}

/// A template's source asset: glTF document, vertex map and welded solver
/// mesh. Immutable once built; shared across threads.
#[derive(Debug, Clone)]
pub struct Asset {
    doc: Document,
    prims: Vec<PrimInstance>,
    mesh: TriMesh,
    degenerate: usize,
    shading: Shading,
    /// Topology of `mesh`, built once (the sessions of a template share it).
    topology: Arc<Topology>,
}

impl Asset {
    /// Import an uploaded file. `max_vertices` bounds the *welded* vertex
    /// count ([`ImportError::TooManyVertices`]); a glTF's declared vertices
    /// (before welding, over all node instances) are also capped at
    /// `4 × max_vertices` before anything is read.
    pub fn import(bytes: &[u8], format: Format, max_vertices: usize) -> Result<Asset, ImportError> {
        let asset = match format {
            Format::Glb => Self::from_gltf(gltf_import::read_glb(bytes, max_vertices)?)?,
            Format::Gltf => Self::from_gltf(gltf_import::read_gltf(bytes, max_vertices)?)?,
            Format::Obj => Self::from_surface(super::obj::read_obj(bytes)?)?,
            Format::Off => Self::from_surface(super::off::read_off(bytes)?)?,
        };
        if asset.mesh.vertex_count() > max_vertices {
            return Err(ImportError::TooManyVertices {
                count: asset.mesh.vertex_count(),
                limit: max_vertices,
            });
        }
        Ok(asset)
    }

    /// Wrap an already-welded mesh (a built-in template): glTF vertex *i* is
    /// solver vertex *i*; positions are stored as f32, normals computed.
    pub fn from_mesh(mesh: TriMesh) -> Asset {
        let positions: Vec<[f32; 3]> = mesh.positions.iter().map(|p| p.map(|c| c as f32)).collect();
        let normals = gltf_export::normals_f32(&vertex_normals(&mesh.positions, &mesh.triangles));
        let doc = gltf_export::single_primitive(&positions, &normals, None, &mesh.triangles);
        let prims = vec![identity_instance(
            (0..mesh.vertex_count() as u32).collect(),
            positions,
            normals,
        )];
        let degenerate = count_zero_area(&mesh);
        let topology = Arc::new(Topology::build(&mesh));
        Asset {
            doc,
            prims,
            mesh,
            degenerate,
            shading: Shading::Smooth,
            topology,
        }
    }

    /// Convert a polygon file (OBJ, OFF) into an asset. Solver vertices are
    /// the file's distinct positions in file order (so a file without
    /// duplicate positions keeps its indices). When the file has UVs on every
    /// corner, glTF vertices are the distinct (position, uv) pairs, ordered by
    /// position (see [`uv_vertices`]), and carry TEXCOORD_0; otherwise glTF
    /// vertex *i* is file position *i*. Either way the exported document
    /// imports again with the same solver vertices, in the same order.
    pub fn from_surface(s: Surface) -> Result<Asset, ImportError> {
        if s.triangles.is_empty() {
            return Err(ImportError::NoTriangles);
        }
        let checked = TriMesh::new(s.positions, s.triangles)?;
        let (file_positions, file_triangles) = (checked.positions, checked.triangles);
        let welded = weld(&file_positions);

        let uv = match &s.triangle_texcoords {
            Some(tt) if tt.len() == file_triangles.len() && !s.texcoords.is_empty() => {
                if let Some(bad) = tt
                    .iter()
                    .flatten()
                    .find(|&&i| i as usize >= s.texcoords.len())
                {
                    return Err(ImportError::Syntax {
                        format: "surface",
                        line: 0,
                        message: format!(
                            "texture coordinate {bad} out of range ({} given)",
                            s.texcoords.len()
                        ),
                    });
                }
                Some(tt)
            }
            _ => None,
        };

        // glTF vertices: (position, uv) pairs when there are UVs.
        let (gl_pos_index, gl_uv, gl_triangles): GlVertices = match uv {
            None => (
                (0..file_positions.len() as u32).collect(),
                None,
                file_triangles.clone(),
            ),
            Some(tt) => uv_vertices(file_positions.len(), &file_triangles, tt, &s.texcoords),
        };
        if gl_pos_index.len() > u32::MAX as usize {
            return Err(ImportError::TooManyVertices {
                count: gl_pos_index.len(),
                limit: u32::MAX as usize,
            });
        }

        let to_welded: Vec<u32> = gl_pos_index
            .iter()
            .map(|&p| welded.original_to_welded[p as usize])
            .collect();
        let welded_triangles = welded.remap(&file_triangles);
        let (mesh, dropped) = solver_mesh(welded.positions, welded_triangles)?;

        let gl_positions: Vec<[f32; 3]> = gl_pos_index
            .iter()
            .map(|&p| file_positions[p as usize].map(|c| c as f32))
            .collect();
        let welded_normals = vertex_normals(&mesh.positions, &mesh.triangles);
        let gl_normals: Vec<[f64; 3]> = to_welded
            .iter()
            .map(|&w| welded_normals[w as usize])
            .collect();
        let gl_normals = gltf_export::normals_f32(&gl_normals);
        let doc = gltf_export::single_primitive(
            &gl_positions,
            &gl_normals,
            gl_uv.as_deref(),
            &gl_triangles,
        );
        let degenerate = dropped + count_zero_area(&mesh);
        let topology = Arc::new(Topology::build(&mesh));
        Ok(Asset {
            doc,
            prims: vec![identity_instance(to_welded, gl_positions, gl_normals)],
            mesh,
            degenerate,
            shading: Shading::Smooth,
            topology,
        })
    }

    /// Build from an imported glTF: weld over every primitive instance, in
    /// order (see [`weld_by_transform`]).
    fn from_gltf(g: gltf_import::Imported) -> Result<Asset, ImportError> {
        let gltf_import::Imported { doc, prims } = g;
        let welded = weld_by_transform(&prims);
        let mut instances = Vec::with_capacity(prims.len());
        let mut triangles = Vec::new();
        let mut base = 0usize;
        for p in prims {
            let n = p.local_positions.len();
            let map = welded.original_to_welded[base..base + n].to_vec();
            triangles.extend(p.triangles.iter().map(|t| t.map(|v| map[v as usize])));
            let mut inst = p.instance;
            inst.to_welded = map;
            inst.rest = RestAttributes {
                positions: p.local_positions,
                normals: p.local_normals,
                tangents: p.local_tangents,
            };
            instances.push(inst);
            base += n;
        }
        let (mesh, dropped) = solver_mesh(welded.positions, triangles)?;
        let degenerate = dropped + count_zero_area(&mesh);
        let topology = Arc::new(Topology::build(&mesh));
        Ok(Asset {
            doc,
            prims: instances,
            mesh,
            degenerate,
            shading: Shading::Authored,
            topology,
        })
    }

    /// The welded solver mesh: world space, f64, #W vertices.
    pub fn mesh(&self) -> &TriMesh {
        &self.mesh
    }

    /// The topology of [`mesh`](Self::mesh).
    pub fn topology(&self) -> &Arc<Topology> {
        &self.topology
    }

    /// Number of degenerate faces: triangles that collapsed when welded
    /// (dropped from the solver mesh) plus kept triangles of zero area
    /// ([`TriMesh::degenerate_faces`]).
    pub fn degenerate_faces(&self) -> usize {
        self.degenerate
    }

    /// Number of glTF primitive instances (node × primitive) in the asset.
    pub fn primitive_count(&self) -> usize {
        self.prims.len()
    }

    /// Write the asset with new solver positions (#W by 3, world space, one
    /// per welded vertex): POSITION in each node's local space, NORMAL and
    /// TANGENT as [`Shading`] says. Vertices that did not move keep their
    /// stored f32 values exactly.
    pub fn export(
        &self,
        positions: &[[f64; 3]],
        format: ExportFormat,
    ) -> Result<Vec<u8>, ExportError> {
        if positions.len() != self.mesh.vertex_count() {
            return Err(ExportError::WrongLength {
                expected: self.mesh.vertex_count(),
                got: positions.len(),
            });
        }
        let moved: Vec<bool> = positions
            .iter()
            .zip(&self.mesh.positions)
            .map(|(x, rest)| x != rest)
            .collect();
        let frames = match &self.shading {
            Shading::Smooth => Frames::Smooth(vertex_normals(positions, &self.mesh.triangles)),
            Shading::Authored => Frames::Turned(frames::vertex_rotations(
                &self.mesh.positions,
                positions,
                &moved,
                &self.topology,
            )),
        };
        let attributes = self
            .prims
            .iter()
            .map(|p| prim_attributes(p, positions, &moved, &frames))
            .collect::<Result<Vec<_>, _>>()?;
        gltf_export::write(&self.doc, &self.prims, &attributes, format)
    }

    /// Write the asset at rest (the solver positions of the import).
    pub fn export_rest(&self, format: ExportFormat) -> Result<Vec<u8>, ExportError> {
        self.export(&self.mesh.positions, format)
    }
}

/// The glTF vertices of a polygon file with UVs on every corner: one per
/// distinct (position, uv) pair of the `triangles` (#T, file positions) and
/// their `corner_uvs` (#T, indices into `texcoords`), ordered by file position
/// (pairs of one position in order of first use), and one with a zero UV for
/// each of the `positions` no triangle uses. So the first glTF vertex of each
/// position comes in file order, and a re-import welds the same solver
/// vertices in the same order, unreferenced ones included.
fn uv_vertices(
    positions: usize,
    triangles: &[[u32; 3]],
    corner_uvs: &[[u32; 3]],
    texcoords: &[[f32; 2]],
) -> GlVertices {
    let mut pair: HashMap<(u32, u32), u32> = HashMap::new();
    let mut pairs: Vec<(u32, u32)> = Vec::new();
    let corners: Vec<[u32; 3]> = triangles
        .iter()
        .zip(corner_uvs)
        .map(|(t, u)| {
            std::array::from_fn(|k| {
                *pair.entry((t[k], u[k])).or_insert_with(|| {
                    pairs.push((t[k], u[k]));
                    (pairs.len() - 1) as u32
                })
            })
        })
        .collect();
    let mut used = vec![false; positions];
    for &(p, _) in &pairs {
        used[p as usize] = true;
    }
    // (position, pair in order of first use, or none for an unused position)
    let mut order: Vec<(u32, Option<u32>)> = (0..pairs.len() as u32)
        .map(|k| (pairs[k as usize].0, Some(k)))
        .chain(
            (0..positions as u32)
                .filter(|&p| !used[p as usize])
                .map(|p| (p, None)),
        )
        .collect();
    order.sort_by_key(|&(p, k)| (p, k));
    let mut new_index = vec![0u32; pairs.len()];
    for (i, &(_, k)) in order.iter().enumerate() {
        if let Some(k) = k {
            new_index[k as usize] = i as u32;
        }
    }
    let pos_index = order.iter().map(|&(p, _)| p).collect();
    let uvs = order
        .iter()
        .map(|&(_, k)| k.map_or([0.0, 0.0], |k| texcoords[pairs[k as usize].1 as usize]))
        .collect();
    let tris = corners
        .iter()
        .map(|t| t.map(|k| new_index[k as usize]))
        .collect();
    (pos_index, Some(uvs), tris)
}

/// Weld glTF vertices into solver vertices: one per distinct
/// (world transform, local f32 position), in order of first appearance over
/// the primitive instances (docs/http.md "Vertex indices"), positions compared
/// bit for bit with -0.0 == 0.0 (as [`weld`]). Vertices under *different*
/// world matrices are never welded, even where they coincide in world space:
/// their positions are stored in f32 local space, so coincidence would not
/// survive an export and re-import (and two instances of one mesh stay
/// independent). Nodes sharing one world matrix (typically the identity)
/// weld together. Solver positions are world = M × local, in f64.
fn weld_by_transform(prims: &[gltf_import::ImportedPrim]) -> crate::mesh::Welded {
    let mut groups: HashMap<[u64; 16], u32> = HashMap::new();
    let mut first: HashMap<(u32, [u32; 3]), u32> = HashMap::new();
    let mut positions = Vec::new();
    let mut map = Vec::new();
    for p in prims {
        let bits: [u64; 16] = std::array::from_fn(|k| p.instance.world[k].to_bits());
        let next = groups.len() as u32;
        let group = *groups.entry(bits).or_insert(next);
        for l in &p.local_positions {
            let key = l.map(|c| if c == 0.0 { 0 } else { c.to_bits() });
            let w = *first.entry((group, key)).or_insert_with(|| {
                let world = if p.instance.identity {
                    l.map(f64::from)
                } else {
                    let v = p.instance.world
                        * Vector4::new(f64::from(l[0]), f64::from(l[1]), f64::from(l[2]), 1.0);
                    [v[0], v[1], v[2]]
                };
                positions.push(world);
                (positions.len() - 1) as u32
            });
            map.push(w);
        }
    }
    crate::mesh::Welded {
        positions,
        original_to_welded: map,
    }
}

/// A primitive instance with the identity transform (node 0, mesh 0,
/// primitive 0), as built by [`gltf_export::single_primitive`].
fn identity_instance(
    to_welded: Vec<u32>,
    positions: Vec<[f32; 3]>,
    normals: Vec<[f32; 3]>,
) -> PrimInstance {
    PrimInstance {
        node: 0,
        mesh: 0,
        primitive: 0,
        instance: 0,
        world: Matrix4::identity(),
        world_inv: Matrix4::identity(),
        identity: true,
        to_welded,
        rest: RestAttributes {
            positions,
            normals: Some(normals),
            tangents: None,
        },
    }
}

/// The normals an export writes, per welded vertex.
enum Frames {
    /// World-space unit normals ([`Shading::Smooth`]).
    Smooth(Vec<[f64; 3]>),
    /// World-space rotations of the stored frames ([`Shading::Authored`]).
    Turned(Vec<Option<Matrix3<f64>>>),
}

/// One primitive instance's POSITION, NORMAL and TANGENT for an export
/// (local space), each flagged unchanged when equal to what is stored.
fn prim_attributes(
    p: &PrimInstance,
    positions: &[[f64; 3]],
    moved: &[bool],
    frames: &Frames,
) -> Result<PrimAttributes, ExportError> {
    let welded = |k: usize| p.to_welded[k] as usize;
    let mut local = Vec::with_capacity(p.to_welded.len());
    for (k, stored) in p.rest.positions.iter().enumerate() {
        let w = welded(k);
        if !moved[w] {
            local.push(*stored);
            continue;
        }
        let l = p.to_local_point(&positions[w]).map(|c| c as f32);
        if l.iter().any(|c| !c.is_finite()) {
            return Err(ExportError::Serialize(format!(
                "vertex {w} is outside the f32 range in local space"
            )));
        }
        local.push(l);
    }
    let position = Attribute::new(local, &p.rest.positions);
    let (normal, tangent) = match frames {
        Frames::Smooth(normals) => {
            let n: Vec<[f64; 3]> = p
                .to_welded
                .iter()
                .map(|&w| p.to_local_normal(&normals[w as usize]))
                .collect();
            let n = gltf_export::normals_f32(&n);
            let normal = match &p.rest.normals {
                Some(stored) => Attribute::new(n, stored),
                None => Attribute::changed(n),
            };
            (Some(normal), None)
        }
        Frames::Turned(rotations) => {
            let turn = p.frame_transform();
            let r = |k: usize| rotations[welded(k)].as_ref();
            let normal = p.rest.normals.as_ref().map(|stored| {
                let n = stored
                    .iter()
                    .enumerate()
                    .map(|(k, &n)| turn.normal(n, r(k)))
                    .collect();
                Attribute::new(n, stored)
            });
            let tangent = p.rest.tangents.as_ref().map(|stored| {
                let t = stored
                    .iter()
                    .enumerate()
                    .map(|(k, &t)| turn.tangent(t, r(k)))
                    .collect();
                Attribute::new(t, stored)
            });
            (normal, tangent)
        }
    };
    Ok(PrimAttributes {
        position,
        normal,
        tangent,
    })
}

/// Drop triangles with a repeated (welded) index; returns the validated mesh
/// and the number dropped. No triangle left is [`ImportError::NoTriangles`].
fn solver_mesh(
    positions: Vec<[f64; 3]>,
    triangles: Vec<[u32; 3]>,
) -> Result<(TriMesh, usize), ImportError> {
    let total = triangles.len();
    let kept: Vec<[u32; 3]> = triangles
        .into_iter()
        .filter(|t| t[0] != t[1] && t[1] != t[2] && t[0] != t[2])
        .collect();
    let dropped = total - kept.len();
    if kept.is_empty() {
        return Err(ImportError::NoTriangles);
    }
    Ok((TriMesh::new(positions, kept)?, dropped))
}

/// Kept triangles of (numerically) zero area, as [`TriMesh::degenerate_faces`].
fn count_zero_area(mesh: &TriMesh) -> usize {
    mesh.degenerate_faces().len()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn detect_by_content_type() {
        assert_eq!(
            Format::detect(Some("model/gltf-binary"), b"").unwrap(),
            Format::Glb
        );
        assert_eq!(
            Format::detect(Some("Model/GLTF+JSON; charset=utf-8"), b"").unwrap(),
            Format::Gltf
        );
        assert_eq!(Format::detect(Some("model/obj"), b"").unwrap(), Format::Obj);
        assert_eq!(Format::detect(Some("model/off"), b"").unwrap(), Format::Off);
        assert_eq!(
            Format::detect(Some("image/png"), b"\x89PNG"),
            Err(ImportError::UnsupportedMediaType("image/png".into()))
        );
    }

    #[test]
    fn a_content_type_that_disagrees_with_the_bytes_is_a_mismatch() {
        let mismatch = |received: &str, body| {
            Err(ImportError::ContentTypeMismatch {
                received: received.into(),
                body,
            })
        };
        let glb = b"glTF\x02\0\0\0";
        for ct in ["image/png", "model/obj", "model/off", "model/gltf+json"] {
            assert_eq!(Format::detect(Some(ct), glb), mismatch(ct, Format::Glb));
        }
        assert_eq!(
            Format::detect(Some("Application/JSON; charset=utf-8"), glb),
            mismatch("application/json", Format::Glb)
        );
        assert_eq!(
            Format::detect(Some("model/gltf-binary"), b" {\"asset\":{}}"),
            mismatch("model/gltf-binary", Format::Gltf)
        );
        assert_eq!(
            Format::detect(Some("model/obj"), b"OFF\n3 1 0\n"),
            mismatch("model/obj", Format::Off)
        );
        assert_eq!(
            Format::detect(Some("model/off"), b"v 0 0 0\nf 1 1 1\n"),
            mismatch("model/off", Format::Obj)
        );
        // JSON is a .gltf; bytes that sniff as nothing go to the declared reader.
        assert_eq!(
            Format::detect(Some("application/json"), b"{}").unwrap(),
            Format::Gltf
        );
        assert_eq!(
            Format::detect(Some("model/obj"), b"v 0 0 0\n").unwrap(),
            Format::Obj
        );
        assert_eq!(
            Format::detect(Some("model/gltf-binary"), b"glTX").unwrap(),
            Format::Glb
        );
        let e = Format::detect(Some("model/obj"), glb).unwrap_err();
        assert_eq!(
            e.to_string(),
            "Content-Type model/obj does not match the body, which is a binary glTF (GLB): \
             send it as model/gltf-binary"
        );
    }

    #[test]
    fn detect_by_sniffing() {
        let s = |b: &[u8]| Format::detect(Some("text/plain"), b);
        assert_eq!(s(b"glTF\x02\0\0\0").unwrap(), Format::Glb);
        assert_eq!(s(b"\xEF\xBB\xBF  {\"asset\":{}}").unwrap(), Format::Gltf);
        assert_eq!(s(b"# c\nOFF\n3 1 0\n").unwrap(), Format::Off);
        assert_eq!(s(b"COFF 3 1 0\n").unwrap(), Format::Off);
        assert_eq!(
            Format::detect(None, b"# obj\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n").unwrap(),
            Format::Obj
        );
        assert_eq!(
            Format::detect(Some("application/octet-stream"), b"vt 0 0\nhello\n"),
            Err(ImportError::UnknownFormat)
        );
        assert_eq!(s(b"   \n"), Err(ImportError::UnknownFormat));
        assert_eq!(s(b""), Err(ImportError::UnknownFormat));
    }

    #[test]
    fn from_mesh_exports_a_readable_glb() {
        let asset = Asset::from_mesh(TriMesh::unit_tetrahedron());
        assert_eq!(asset.mesh().vertex_count(), 4);
        let moved: Vec<[f64; 3]> = asset
            .mesh()
            .positions
            .iter()
            .map(|p| [p[0] * 2.0, p[1] - 1.0, p[2] + 0.5])
            .collect();
        let glb = asset.export(&moved, ExportFormat::Glb).unwrap();
        let g = gltf::Gltf::from_slice(&glb).unwrap();
        let blob = g.blob.clone().unwrap();
        let prim = g.meshes().next().unwrap().primitives().next().unwrap();
        let r = prim.reader(|_| Some(&blob[..]));
        let pos: Vec<[f32; 3]> = r.read_positions().unwrap().collect();
        let want: Vec<[f32; 3]> = moved.iter().map(|p| p.map(|c| c as f32)).collect();
        assert_eq!(pos, want);
        let bb = prim.bounding_box();
        assert_eq!((bb.min, bb.max), ([0.0, -1.0, 0.5], [2.0, 0.0, 1.5]));
        let idx: Vec<u32> = r.read_indices().unwrap().into_u32().collect();
        assert_eq!(idx, vec![0, 2, 1, 0, 1, 3, 0, 3, 2, 1, 2, 3]);
        for n in r.read_normals().unwrap() {
            let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
            assert!((len - 1.0).abs() < 1e-6);
        }
        assert_eq!(
            asset.export(&moved[..3], ExportFormat::Glb),
            Err(ExportError::WrongLength {
                expected: 4,
                got: 3
            })
        );
    }

    #[test]
    fn gltf_export_embeds_the_buffer() {
        let asset = Asset::from_mesh(TriMesh::unit_tetrahedron());
        let text = asset.export_rest(ExportFormat::Gltf).unwrap();
        let v: Value = serde_json::from_slice(&text).unwrap();
        let uri = v["buffers"][0]["uri"].as_str().unwrap();
        assert!(uri.starts_with("data:application/octet-stream;base64,"));
        assert!(gltf::Gltf::from_slice(&text).is_ok());
    }
}
