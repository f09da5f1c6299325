//! glTF 2.0 import: GLB and `.gltf` with embedded (data URI) buffers,
//! hardened against malformed uploads.
//!
//! The `gltf` crate (1.4.1) parses and validates, with the guards of
//! docs/crates.md §2 around its three known input panics:
//! 1. the GLB header length is checked (`>= 20`, `<= input`) before
//!    `Glb::from_slice`, which underflows on a length < 12 and refuses
//!    trailing bytes;
//! 2. the JSON is deserialised to `gltf::json::Root` first and every
//!    primitive's attribute / indices / morph-target accessor index is
//!    bounds-checked before `Document::from_json` (whose validator indexes
//!    the POSITION accessor unchecked);
//! 3. before the reader runs, POSITION (and NORMAL) must be FLOAT VEC3 not
//!    normalized, indices SCALAR u8/u16/u32, counts > 0, strides at least
//!    the element size, and the accessed byte range (checked arithmetic)
//!    inside the buffer. Index *values* are checked against the vertex count
//!    here (the crate does not).
//!
//! 4. the rules of `gltf_rules`, each refused with the JSON pointer at
//!    fault: `asset.version` 2.x and `minVersion` at most 2.0, a node
//!    hierarchy that is a forest, index counts that make whole triangles,
//!    sparse indices in range and strictly increasing.
//!
//! Geometry is read from the default scene (else scene 0, else every root
//! node), node transforms composed in f64; TRIANGLES, TRIANGLE_STRIP and
//! TRIANGLE_FAN are accepted (strips and fans triangulated with the spec's
//! winding), POINTS and LINES* refused. Sparse POSITION accessors are read
//! with their substitutions applied. Compressed or quantized geometry
//! (`KHR_draco_mesh_compression`, `KHR_mesh_quantization`,
//! `EXT_meshopt_compression`) is refused as
//! [`ImportError::GeometryExtension`]; every other extension, required or
//! not, leaves POSITION and indices as core glTF stores them, so it is
//! accepted and kept (with its data) as uploaded.
//!
//! A GLB whose header or chunk lengths disagree with the bytes received is
//! malformed ([`ImportError::Gltf`]) with a hint that the file was altered in
//! transit; only an intact GLB of another version is
//! [`ImportError::Unsupported`].
//!
//! Skinned meshes are placed with their node's world matrix like any other
//! mesh (the bind pose is not evaluated): deformation, export and re-import
//! stay consistent, and the skin data is kept untouched.
//!
//! All buffers are merged into one (buffer 0, each part 8-byte aligned,
//! bufferView offsets rewritten) so the exporter can write a GLB with a
//! single BIN chunk. Image data URIs and external image URIs are kept as
//! they are; nothing external (buffer or image URI, relative path, `file:`,
//! `http:`) is ever fetched or read: an external buffer is refused, an
//! external image stays the client's own reference.

use std::collections::HashSet;

use base64::engine::{DecodePaddingMode, GeneralPurpose, GeneralPurposeConfig};
use base64::Engine;
use gltf::accessor::{DataType, Dimensions};
use gltf::mesh::Mode;
use nalgebra::{Matrix4, Quaternion, UnitQuaternion, Vector3};
use serde_json::{json, Value};

use super::asset::{Document, PrimInstance};
use super::error::ImportError;
use super::gltf_rules;

/// Extensions whose geometry this service cannot read or rewrite.
const REFUSED_EXTENSIONS: [&str; 3] = [
    "KHR_draco_mesh_compression",
    "KHR_mesh_quantization",
    "EXT_meshopt_compression",
];

/// Deepest node hierarchy accepted.
const MAX_DEPTH: usize = 256;

/// One primitive instance as read: local positions and triangles.
pub(crate) struct ImportedPrim {
    pub instance: PrimInstance,
    /// #G by 3 local-space positions (sparse substitutions applied).
    pub local_positions: Vec<[f32; 3]>,
    /// #G by 3 local-space normals as stored, when the primitive has NORMAL.
    pub local_normals: Option<Vec<[f32; 3]>>,
    /// #G local-space tangents (xyz, handedness w) as stored, when the
    /// primitive has TANGENT.
    pub local_tangents: Option<Vec<[f32; 4]>>,
    /// #T by 3 indices into `local_positions`.
    pub triangles: Vec<[u32; 3]>,
}

/// A parsed document and its primitive instances in solver order
/// (meshes in document order, then each mesh's node instances in scene
/// traversal order, then primitives).
pub(crate) struct Imported {
    pub doc: Document,
    pub prims: Vec<ImportedPrim>,
}

fn gltf_err(msg: impl Into<String>) -> ImportError {
    ImportError::Gltf(msg.into())
}

/// glTF vertices (before welding) allowed per welded vertex of the limit:
/// seams and flat shading split a position into a few copies; a document
/// past this could not weld under the limit anyway. Checked on the accessor
/// counts before anything is read, so a tiny document that declares huge
/// (sparse-only or instanced) accessors cannot make the reader allocate.
pub(crate) const RAW_VERTICES_PER_WELDED: usize = 4;

/// Indices allowed per glTF vertex (a closed triangle mesh has about 6).
const INDICES_PER_VERTEX: usize = 8;

/// A GLB whose header or chunk lengths disagree with its bytes: most often
/// a file sent as text, which drops or rewrites bytes (`curl -d` strips
/// every CR and LF). Malformed input (400), with the way to send it intact.
fn altered(what: String) -> ImportError {
    gltf_err(format!(
        "{what}; the file was probably altered in transit: send it unchanged as binary \
         (with curl, --data-binary @file, not -d)"
    ))
}

/// Read a binary glTF whose welded mesh may have up to `max_vertices` vertices.
pub(crate) fn read_glb(bytes: &[u8], max_vertices: usize) -> Result<Imported, ImportError> {
    if bytes.len() < 20 {
        return Err(gltf_err(format!(
            "GLB is {} bytes; a header and a JSON chunk need at least 20",
            bytes.len()
        )));
    }
    if &bytes[0..4] != b"glTF" {
        return Err(gltf_err("GLB magic is not `glTF`"));
    }
    let word = |i: usize| u32::from_le_bytes([bytes[i], bytes[i + 1], bytes[i + 2], bytes[i + 3]]);
    let version = word(4);
    let length = word(8) as usize;
    if version != 2 {
        // An intact GLB of another version says exactly how long it is.
        if length == bytes.len() {
            return Err(ImportError::Unsupported(format!(
                "GLB version {version} (only glTF 2.0 is read)"
            )));
        }
        return Err(altered(format!(
            "the GLB header is inconsistent (version {version}, length {length}, {} bytes received)",
            bytes.len()
        )));
    }
    if length < 20 || length > bytes.len() {
        return Err(altered(format!(
            "GLB header length {length} does not fit the {} bytes received",
            bytes.len()
        )));
    }
    let glb = gltf::binary::Glb::from_slice(&bytes[..length])
        .map_err(|e| altered(format!("GLB chunks: {e}")))?;
    parse(&glb.json, glb.bin.map(|b| b.into_owned()), max_vertices)
}

/// Read a `.gltf` JSON document with embedded buffers.
pub(crate) fn read_gltf(bytes: &[u8], max_vertices: usize) -> Result<Imported, ImportError> {
    let text = bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes);
    parse(text, None, max_vertices)
}

fn parse(
    json_bytes: &[u8],
    blob: Option<Vec<u8>>,
    max_vertices: usize,
) -> Result<Imported, ImportError> {
    let mut value: Value =
        serde_json::from_slice(json_bytes).map_err(|e| gltf_err(e.to_string()))?;
    // The version first: a glTF 1.0 document is unsupported, not malformed.
    gltf_rules::check_asset(&value)?;
    let mut root: gltf::json::Root =
        gltf::json::deserialize::from_slice(json_bytes).map_err(|e| gltf_err(e.to_string()))?;
    check_accessor_indices(&root)?;
    refuse_extensions(&value)?;
    gltf_rules::check_node_forest(&value)?;
    // What is left of `extensionsRequired` leaves POSITION and indices as
    // core glTF stores them, so the geometry reads without it; the crate's
    // validator would refuse every name it does not implement. The list
    // stays in `value`, and so in every answer.
    root.extensions_required.clear();
    let doc = gltf::Document::from_json(root).map_err(|e| gltf_err(e.to_string()))?;

    let buffers = resolve_buffers(&doc, blob)?;
    let prims = read_scene(&doc, &buffers, max_vertices)?;
    if prims.is_empty() {
        return Err(ImportError::NoTriangles);
    }
    let bin = merge_buffers(&mut value, &buffers)?;
    repair_missing_strides(&mut value);
    Ok(Imported {
        doc: Document::new(value, bin),
        prims,
    })
}

/// Guard 2: every accessor a primitive names must exist.
fn check_accessor_indices(root: &gltf::json::Root) -> Result<(), ImportError> {
    let n = root.accessors.len();
    let check = |i: usize, what: &str, m: usize, p: usize| {
        if i >= n {
            Err(gltf_err(format!(
                "meshes[{m}].primitives[{p}] {what} names accessor {i}, but there are {n}"
            )))
        } else {
            Ok(())
        }
    };
    for (m, mesh) in root.meshes.iter().enumerate() {
        for (p, prim) in mesh.primitives.iter().enumerate() {
            for (sem, a) in &prim.attributes {
                let name = match sem {
                    gltf::json::validation::Checked::Valid(s) => s.to_string(),
                    gltf::json::validation::Checked::Invalid => "attribute".into(),
                };
                check(a.value(), &name, m, p)?;
            }
            if let Some(i) = &prim.indices {
                check(i.value(), "indices", m, p)?;
            }
            for t in prim.targets.iter().flatten() {
                for a in [&t.positions, &t.normals, &t.tangents]
                    .into_iter()
                    .flatten()
                {
                    check(a.value(), "morph target", m, p)?;
                }
            }
        }
    }
    Ok(())
}

/// Refuse compressed / quantized geometry, wherever it is declared: by name
/// in `extensionsRequired` or `extensionsUsed`, or as an extension object on
/// a primitive or a bufferView. The error points at the first place found,
/// in that order. Every other extension is kept as uploaded.
fn refuse_extensions(v: &Value) -> Result<(), ImportError> {
    let refused = |name: &str| REFUSED_EXTENSIONS.contains(&name);
    let found = |extension: &str, pointer: String| ImportError::GeometryExtension {
        extension: extension.to_string(),
        pointer,
    };
    for key in ["extensionsRequired", "extensionsUsed"] {
        let names = v.get(key).and_then(Value::as_array).into_iter().flatten();
        for (i, name) in names.enumerate() {
            if let Some(n) = name.as_str().filter(|n| refused(n)) {
                return Err(found(n, format!("/{key}/{i}")));
            }
        }
    }
    let objects = |key: &str| {
        v.get(key)
            .and_then(Value::as_array)
            .map(Vec::as_slice)
            .unwrap_or_default()
    };
    let on = |obj: &Value, at: String| -> Result<(), ImportError> {
        let keys = obj.get("extensions").and_then(Value::as_object);
        match keys.into_iter().flat_map(|e| e.keys()).find(|k| refused(k)) {
            Some(k) => Err(found(k, format!("{at}/extensions/{k}"))),
            None => Ok(()),
        }
    };
    for (m, mesh) in objects("meshes").iter().enumerate() {
        let prims = mesh.get("primitives").and_then(Value::as_array);
        for (p, prim) in prims.into_iter().flatten().enumerate() {
            on(prim, format!("/meshes/{m}/primitives/{p}"))?;
        }
    }
    for (i, view) in objects("bufferViews").iter().enumerate() {
        on(view, format!("/bufferViews/{i}"))?;
    }
    Ok(())
}

/// The bytes of every buffer (GLB BIN chunk or base64 data URI), each cut to
/// its declared `byteLength`.
fn resolve_buffers(
    doc: &gltf::Document,
    mut blob: Option<Vec<u8>>,
) -> Result<Vec<Vec<u8>>, ImportError> {
    let engine = GeneralPurpose::new(
        &base64::alphabet::STANDARD,
        GeneralPurposeConfig::new().with_decode_padding_mode(DecodePaddingMode::Indifferent),
    );
    let mut out = Vec::new();
    for b in doc.buffers() {
        let mut data = match b.source() {
            gltf::buffer::Source::Bin => blob.take().ok_or_else(|| {
                gltf_err(format!(
                    "buffer {} has no uri and there is no (unused) GLB BIN chunk",
                    b.index()
                ))
            })?,
            gltf::buffer::Source::Uri(uri) => {
                let payload = [
                    "data:application/octet-stream;base64,",
                    "data:application/gltf-buffer;base64,",
                ]
                .iter()
                .find_map(|p| uri.strip_prefix(p));
                match payload {
                    Some(p) => engine
                        .decode(p.trim())
                        .map_err(|e| gltf_err(format!("buffer {}: bad base64: {e}", b.index())))?,
                    None if uri.starts_with("data:") => {
                        return Err(ImportError::Unsupported(format!(
                            "buffer {} data URI type (expected application/octet-stream or application/gltf-buffer, base64)",
                            b.index()
                        )))
                    }
                    // Never fetched nor read: refused as sent.
                    None => {
                        return Err(ImportError::UnsupportedAt {
                            message: format!(
                                "buffer {} names an external file; it is never fetched or read \
                                 (embed buffers as data URIs or upload a GLB)",
                                b.index()
                            ),
                            pointer: format!("/buffers/{}/uri", b.index()),
                        })
                    }
                }
            }
        };
        if data.len() < b.length() {
            return Err(gltf_err(format!(
                "buffer {} holds {} bytes, byteLength says {}",
                b.index(),
                data.len(),
                b.length()
            )));
        }
        data.truncate(b.length());
        out.push(data);
    }
    Ok(out)
}

/// f64 local matrix of a node (column-major), validated finite.
fn local_matrix(node: &gltf::Node) -> Result<Matrix4<f64>, ImportError> {
    let m = match node.transform() {
        gltf::scene::Transform::Matrix { matrix } => {
            let cols: Vec<f64> = matrix.iter().flatten().map(|&c| f64::from(c)).collect();
            Matrix4::from_column_slice(&cols)
        }
        gltf::scene::Transform::Decomposed {
            translation: t,
            rotation: r,
            scale: s,
        } => {
            let q = Quaternion::new(
                f64::from(r[3]),
                f64::from(r[0]),
                f64::from(r[1]),
                f64::from(r[2]),
            );
            if !(q.norm() > 0.0 && q.norm().is_finite()) {
                return Err(gltf_err(format!(
                    "node {} has a zero or non-finite rotation quaternion",
                    node.index()
                )));
            }
            let rot = UnitQuaternion::from_quaternion(q).to_homogeneous();
            let scale = Matrix4::new_nonuniform_scaling(&Vector3::from(s.map(f64::from)));
            Matrix4::new_translation(&Vector3::from(t.map(f64::from))) * rot * scale
        }
    };
    if m.iter().any(|c| !c.is_finite()) {
        return Err(gltf_err(format!(
            "node {} has a non-finite transform",
            node.index()
        )));
    }
    Ok(m)
}

/// Nodes with a mesh, in depth-first scene order: (node, mesh, world).
fn mesh_nodes(doc: &gltf::Document) -> Result<Vec<(usize, usize, Matrix4<f64>)>, ImportError> {
    let roots: Vec<gltf::Node> = match doc.default_scene().or_else(|| doc.scenes().next()) {
        Some(scene) => scene.nodes().collect(),
        None => {
            let children: HashSet<usize> = doc
                .nodes()
                .flat_map(|n| n.children().map(|c| c.index()).collect::<Vec<_>>())
                .collect();
            doc.nodes()
                .filter(|n| !children.contains(&n.index()))
                .collect()
        }
    };
    let mut out = Vec::new();
    let mut visited = HashSet::new();
    let mut stack: Vec<(gltf::Node, Matrix4<f64>, usize)> = roots
        .into_iter()
        .rev()
        .map(|n| (n, Matrix4::identity(), 0))
        .collect();
    while let Some((node, parent, depth)) = stack.pop() {
        if !visited.insert(node.index()) {
            continue; // a node reached twice (invalid graph): use it once
        }
        if depth > MAX_DEPTH {
            return Err(gltf_err(format!("node hierarchy deeper than {MAX_DEPTH}")));
        }
        let world = parent * local_matrix(&node)?;
        if let Some(mesh) = node.mesh() {
            out.push((node.index(), mesh.index(), world));
        }
        let children: Vec<gltf::Node> = node.children().collect();
        for c in children.into_iter().rev() {
            stack.push((c, world, depth + 1));
        }
    }
    Ok(out)
}

/// Guard 3: an accessor the reader may walk safely, with `dims` / `types`.
fn check_accessor(
    acc: &gltf::Accessor,
    what: &str,
    dims: Dimensions,
    types: &[DataType],
    buffers: &[Vec<u8>],
) -> Result<(), ImportError> {
    let i = acc.index();
    if acc.dimensions() != dims || !types.contains(&acc.data_type()) || acc.normalized() {
        return Err(gltf_err(format!(
            "{what} accessor {i} is {:?} {:?}{}; expected {dims:?} of {types:?}",
            acc.dimensions(),
            acc.data_type(),
            if acc.normalized() { " normalized" } else { "" }
        )));
    }
    if acc.count() == 0 {
        return Err(gltf_err(format!("{what} accessor {i} is empty")));
    }
    let elem = acc.size();
    let fits = |view: gltf::buffer::View, offset: usize, count: usize, elem: usize| -> bool {
        let stride = view.stride().unwrap_or(elem);
        let end = (count - 1)
            .checked_mul(stride)
            .and_then(|x| x.checked_add(offset))
            .and_then(|x| x.checked_add(elem));
        stride >= elem
            && end.is_some_and(|e| e <= view.length())
            && view.offset().checked_add(view.length()).is_some_and(|e| {
                buffers
                    .get(view.buffer().index())
                    .is_some_and(|b| e <= b.len())
            })
    };
    let bad = || gltf_err(format!("{what} accessor {i} reaches outside its buffer"));
    if let Some(view) = acc.view() {
        if !fits(view, acc.offset(), acc.count(), elem) {
            return Err(bad());
        }
    } else if acc.sparse().is_none() {
        return Err(gltf_err(format!("{what} accessor {i} has no data")));
    }
    if let Some(sparse) = acc.sparse() {
        let n = sparse.count();
        if n == 0 || n > acc.count() {
            return Err(gltf_err(format!(
                "{what} accessor {i} has a sparse count of {n}"
            )));
        }
        let ix = sparse.indices();
        if !fits(ix.view(), ix.offset(), n, ix.index_type().size())
            || !fits(sparse.values().view(), sparse.values().offset(), n, elem)
        {
            return Err(bad());
        }
        gltf_rules::check_sparse_indices(acc, buffers)?;
    }
    Ok(())
}

/// Refuse a scene whose primitive instances together declare more glTF
/// vertices or indices than the limits allow, before reading any of them.
fn check_scene_size(
    meshes: &[gltf::Mesh],
    nodes: &[(usize, usize, Matrix4<f64>)],
    max_vertices: usize,
) -> Result<(), ImportError> {
    let vertex_limit = max_vertices.saturating_mul(RAW_VERTICES_PER_WELDED);
    let index_limit = vertex_limit.saturating_mul(INDICES_PER_VERTEX);
    let (mut vertices, mut indices) = (0usize, 0usize);
    for &(_, mesh, _) in nodes {
        for prim in meshes.get(mesh).into_iter().flat_map(|m| m.primitives()) {
            let count = prim
                .get(&gltf::Semantic::Positions)
                .map_or(0, |a| a.count());
            vertices = vertices.saturating_add(count);
            indices = indices.saturating_add(prim.indices().map_or(count, |a| a.count()));
        }
    }
    if vertices > vertex_limit {
        return Err(ImportError::TooManyVertices {
            count: vertices,
            limit: vertex_limit,
        });
    }
    if indices > index_limit {
        return Err(gltf_err(format!(
            "the scene declares {indices} indices; the limit is {index_limit}"
        )));
    }
    Ok(())
}

/// Read every primitive of every mesh node, in solver order.
fn read_scene(
    doc: &gltf::Document,
    buffers: &[Vec<u8>],
    max_vertices: usize,
) -> Result<Vec<ImportedPrim>, ImportError> {
    let mut nodes = mesh_nodes(doc)?;
    // Solver order: meshes in document order, then node instances in
    // traversal order (stable sort).
    nodes.sort_by_key(|&(_, mesh, _)| mesh);
    let mut out = Vec::new();
    let mut previous_mesh = None;
    let mut instance = 0;
    let meshes: Vec<gltf::Mesh> = doc.meshes().collect();
    check_scene_size(&meshes, &nodes, max_vertices)?;
    for (node, mesh_index, world) in nodes {
        instance = if previous_mesh == Some(mesh_index) {
            instance + 1
        } else {
            0
        };
        previous_mesh = Some(mesh_index);
        let lin = world.fixed_view::<3, 3>(0, 0).into_owned();
        let det = lin.determinant();
        let world_inv = world
            .try_inverse()
            .filter(|m| m.iter().all(|c| c.is_finite()));
        let world_inv = match world_inv {
            Some(inv) if det != 0.0 && det.is_finite() => inv,
            _ => {
                return Err(gltf_err(format!(
                    "node {node} has a singular world transform (determinant {det:e}); its geometry cannot be written back in local space"
                )))
            }
        };
        let identity = world == Matrix4::identity();
        let mesh = meshes
            .get(mesh_index)
            .ok_or_else(|| gltf_err(format!("node {node} names missing mesh {mesh_index}")))?;
        for prim in mesh.primitives() {
            let PrimData {
                positions: local_positions,
                normals: local_normals,
                tangents: local_tangents,
                triangles,
            } = read_primitive(&prim, mesh_index, buffers)?;
            out.push(ImportedPrim {
                instance: PrimInstance {
                    node,
                    mesh: mesh_index,
                    primitive: prim.index(),
                    instance,
                    world,
                    world_inv,
                    identity,
                    to_welded: Vec::new(),
                    rest: Default::default(),
                },
                local_positions,
                local_normals,
                local_tangents,
                triangles,
            });
        }
    }
    Ok(out)
}

/// One primitive's vertex data as stored (local space) and its triangles.
struct PrimData {
    positions: Vec<[f32; 3]>,
    normals: Option<Vec<[f32; 3]>>,
    tangents: Option<Vec<[f32; 4]>>,
    triangles: Vec<[u32; 3]>,
}

/// Positions (#G by 3), authored normals and tangents, and triangles of one
/// primitive.
fn read_primitive(
    prim: &gltf::Primitive,
    mesh: usize,
    buffers: &[Vec<u8>],
) -> Result<PrimData, ImportError> {
    let at = format!("meshes[{mesh}].primitives[{}]", prim.index());
    let mode = prim.mode();
    let mode_name = match mode {
        Mode::Points => Some("POINTS"),
        Mode::Lines => Some("LINES"),
        Mode::LineLoop => Some("LINE_LOOP"),
        Mode::LineStrip => Some("LINE_STRIP"),
        Mode::Triangles | Mode::TriangleStrip | Mode::TriangleFan => None,
    };
    if let Some(name) = mode_name {
        return Err(ImportError::Unsupported(format!(
            "primitive mode {name} ({at})"
        )));
    }
    let pos = prim
        .get(&gltf::Semantic::Positions)
        .ok_or_else(|| gltf_err(format!("{at} has no POSITION")))?;
    let what = format!("{at} POSITION");
    check_accessor(&pos, &what, Dimensions::Vec3, &[DataType::F32], buffers)?;
    if let Some(n) = prim.get(&gltf::Semantic::Normals) {
        let what = format!("{at} NORMAL");
        check_accessor(&n, &what, Dimensions::Vec3, &[DataType::F32], buffers)?;
    }
    if let Some(t) = prim.get(&gltf::Semantic::Tangents) {
        let what = format!("{at} TANGENT");
        check_accessor(&t, &what, Dimensions::Vec4, &[DataType::F32], buffers)?;
    }
    let indices_acc = prim.indices();
    if let Some(ix) = &indices_acc {
        let what = format!("{at} indices");
        check_accessor(
            ix,
            &what,
            Dimensions::Scalar,
            &[DataType::U8, DataType::U16, DataType::U32],
            buffers,
        )?;
    }

    match &indices_acc {
        Some(ix) => gltf_rules::check_index_count(mode, ix.count(), ix.index())?,
        None => gltf_rules::check_index_count(mode, pos.count(), pos.index())?,
    }
    let reader = prim.reader(|b| buffers.get(b.index()).map(Vec::as_slice));
    let positions: Vec<[f32; 3]> = reader
        .read_positions()
        .ok_or_else(|| gltf_err(format!("{at} POSITION data unreadable")))?
        .collect();
    if positions.len() != pos.count() {
        return Err(gltf_err(format!(
            "{at} POSITION: read {} of {} vertices",
            positions.len(),
            pos.count()
        )));
    }
    if let Some(v) = positions
        .iter()
        .position(|p| p.iter().any(|c| !c.is_finite()))
    {
        return Err(gltf_err(format!("{at} POSITION {v} is not finite")));
    }
    let n = positions.len();
    let normals: Option<Vec<[f32; 3]>> = match reader.read_normals() {
        Some(it) => {
            let v: Vec<[f32; 3]> = it.collect();
            (v.len() == n).then_some(v)
        }
        None => None,
    };
    let tangents: Option<Vec<[f32; 4]>> = reader
        .read_tangents()
        .map(|it| it.collect::<Vec<_>>())
        .filter(|v| v.len() == n);
    if n > u32::MAX as usize {
        return Err(gltf_err(format!("{at} has too many vertices")));
    }
    let indices: Vec<u32> = match &indices_acc {
        Some(ix) => {
            let read: Vec<u32> = reader
                .read_indices()
                .ok_or_else(|| gltf_err(format!("{at} indices unreadable")))?
                .into_u32()
                .collect();
            if read.len() != ix.count() {
                return Err(gltf_err(format!(
                    "{at} indices: read {} of {}",
                    read.len(),
                    ix.count()
                )));
            }
            if let Some(bad) = read.iter().find(|&&i| i as usize >= n) {
                return Err(gltf_err(format!(
                    "{at} index {bad} is out of range ({n} vertices)"
                )));
            }
            read
        }
        None => (0..n as u32).collect(),
    };
    let triangles = triangulate(mode, &indices);
    Ok(PrimData {
        positions,
        normals,
        tangents,
        triangles,
    })
}

/// Triangles of a TRIANGLES / TRIANGLE_STRIP / TRIANGLE_FAN index list
/// (glTF 2.0 §3.7.2.1: strip triangle i = (v_i, v_{i+1+i%2}, v_{i+2-i%2}),
/// fan triangle i = (v_{i+1}, v_{i+2}, v_0)). A trailing partial triangle is
/// ignored (`gltf_rules::check_index_count` refuses one before).
fn triangulate(mode: Mode, ix: &[u32]) -> Vec<[u32; 3]> {
    match mode {
        Mode::TriangleStrip => (0..ix.len().saturating_sub(2))
            .map(|i| [ix[i], ix[i + 1 + i % 2], ix[i + 2 - i % 2]])
            .collect(),
        Mode::TriangleFan => (0..ix.len().saturating_sub(2))
            .map(|i| [ix[i + 1], ix[i + 2], ix[0]])
            .collect(),
        _ => ix.chunks_exact(3).map(|t| [t[0], t[1], t[2]]).collect(),
    }
}

/// Concatenate the buffers into buffer 0 (each part 8-byte aligned) and
/// rewrite every bufferView's `buffer` and `byteOffset`.
fn merge_buffers(v: &mut Value, buffers: &[Vec<u8>]) -> Result<Vec<u8>, ImportError> {
    let mut bin = Vec::new();
    let mut base = Vec::with_capacity(buffers.len());
    for b in buffers {
        while !bin.len().is_multiple_of(8) {
            bin.push(0);
        }
        base.push(bin.len());
        bin.extend_from_slice(b);
    }
    if let Some(views) = v.get_mut("bufferViews").and_then(Value::as_array_mut) {
        for view in views {
            let b = view.get("buffer").and_then(Value::as_u64).unwrap_or(0) as usize;
            let off = view.get("byteOffset").and_then(Value::as_u64).unwrap_or(0) as usize;
            let start = base
                .get(b)
                .ok_or_else(|| gltf_err(format!("bufferView names missing buffer {b}")))?;
            view["buffer"] = json!(0);
            view["byteOffset"] = json!(start + off);
        }
    }
    if let Some(bufs) = v.get_mut("buffers").and_then(Value::as_array_mut) {
        if let Some(first) = bufs.first().cloned() {
            let mut first = first;
            if let Some(o) = first.as_object_mut() {
                o.remove("uri");
                o.insert("byteLength".into(), json!(bin.len()));
            }
            *bufs = vec![first];
        }
    }
    Ok(bin)
}

/// A bufferView read by several vertex-attribute accessors must declare
/// `byteStride` (validator error MESH_PRIMITIVE_ACCESSOR_WITHOUT_BYTESTRIDE;
/// the Box sample has it). When every accessor on such a view is a vertex
/// attribute with the same element size (a multiple of 4 in 4..=252), that
/// size is the implied stride, so it is written out; the data is unchanged.
fn repair_missing_strides(v: &mut Value) {
    let mut attribute_accessors = HashSet::new();
    for mesh in v
        .get("meshes")
        .and_then(Value::as_array)
        .into_iter()
        .flatten()
    {
        for prim in mesh
            .get("primitives")
            .and_then(Value::as_array)
            .into_iter()
            .flatten()
        {
            if let Some(attrs) = prim.get("attributes").and_then(Value::as_object) {
                attribute_accessors.extend(attrs.values().filter_map(Value::as_u64));
            }
        }
    }
    let n_views = v
        .get("bufferViews")
        .and_then(Value::as_array)
        .map_or(0, Vec::len);
    // Per view: (accessor count, all attributes, common element size).
    let mut per_view: Vec<(usize, bool, Option<usize>)> = vec![(0, true, None); n_views];
    for (i, a) in v
        .get("accessors")
        .and_then(Value::as_array)
        .into_iter()
        .flatten()
        .enumerate()
    {
        let Some(view) = a.get("bufferView").and_then(Value::as_u64) else {
            continue;
        };
        let Some(slot) = per_view.get_mut(view as usize) else {
            continue;
        };
        let size = match a.get("componentType").and_then(Value::as_u64) {
            Some(5120 | 5121) => 1,
            Some(5122 | 5123) => 2,
            _ => 4,
        } * match a.get("type").and_then(Value::as_str) {
            Some("VEC2") => 2,
            Some("VEC3") => 3,
            Some("VEC4") => 4,
            Some("SCALAR") => 1,
            _ => 0,
        };
        slot.0 += 1;
        slot.1 &= attribute_accessors.contains(&(i as u64));
        slot.2 = match slot.2 {
            None if slot.0 == 1 => Some(size),
            Some(s) if s == size => Some(s),
            _ => Some(0),
        };
    }
    let sparse_views: HashSet<u64> = v
        .get("accessors")
        .and_then(Value::as_array)
        .into_iter()
        .flatten()
        .filter_map(|a| a.get("sparse"))
        .flat_map(|s| {
            [
                s.pointer("/indices/bufferView").and_then(Value::as_u64),
                s.pointer("/values/bufferView").and_then(Value::as_u64),
            ]
        })
        .flatten()
        .collect();
    let image_views: HashSet<u64> = v
        .get("images")
        .and_then(Value::as_array)
        .into_iter()
        .flatten()
        .filter_map(|i| i.get("bufferView").and_then(Value::as_u64))
        .collect();
    if let Some(views) = v.get_mut("bufferViews").and_then(Value::as_array_mut) {
        for (i, view) in views.iter_mut().enumerate() {
            let (count, all_attr, size) = per_view[i];
            let free = !sparse_views.contains(&(i as u64)) && !image_views.contains(&(i as u64));
            if let (true, true, true, Some(s)) = (count >= 2, all_attr, free, size) {
                if (4..=252).contains(&s) && s % 4 == 0 && view.get("byteStride").is_none() {
                    view["byteStride"] = json!(s);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strips_and_fans_keep_the_winding() {
        assert_eq!(
            triangulate(Mode::TriangleStrip, &[0, 1, 2, 3, 4]),
            vec![[0, 1, 2], [1, 3, 2], [2, 3, 4]]
        );
        assert_eq!(
            triangulate(Mode::TriangleFan, &[0, 1, 2, 3]),
            vec![[1, 2, 0], [2, 3, 0]]
        );
        assert_eq!(triangulate(Mode::Triangles, &[0, 1, 2, 3]), vec![[0, 1, 2]]);
        assert!(triangulate(Mode::TriangleStrip, &[0, 1]).is_empty());
    }
}
