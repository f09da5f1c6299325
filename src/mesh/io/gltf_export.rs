//! glTF 2.0 export: the *same* document as imported (or as built for a
//! template / OBJ / OFF), with new POSITION, NORMAL and TANGENT data.
//!
//! # Why a `serde_json::Value` and not gltf-json's typed `Root`
//! The typed model drops what it does not know (unknown extensions, some
//! extras), and re-serialising it rewrites the whole document. Keeping the
//! JSON tree and editing only what must change (accessor `min`/`max`/
//! `count`/`bufferView`/`byteOffset`/`sparse`, new bufferViews and accessors,
//! the buffer's `byteLength`/`uri`) makes every other property survive:
//! materials, textures, images, samplers, node hierarchy, names, extras,
//! extensions, skins, animations, cameras. (Object keys come out sorted:
//! serde_json without `preserve_order`; key order has no meaning in glTF.)
//!
//! # How POSITION / NORMAL are written
//! For each primitive instance (see [`PrimInstance`]):
//! * the accessor currently bound to the semantic is **overwritten in place**
//!   when it is referenced only as that semantic by primitives, is FLOAT VEC3
//!   with a bufferView (dense, or sparse with a base view: the dense data is
//!   written over the base and `sparse` removed), tightly packed or strided,
//!   and its bytes overlap no other accessor or image in the view;
//! * when it is exclusive but cannot be overwritten (sparse without a base
//!   view, overlapping data), it is **re-pointed** to a new tightly packed
//!   bufferView appended to the buffer;
//! * when it is shared with other uses (another semantic, a morph target,
//!   an animation, ...), or the primitive belongs to a mesh *copy*, a **new
//!   accessor** and bufferView are appended and the primitive re-pointed;
//! * two writers of one accessor with different data (a POSITION accessor
//!   shared by primitives under different nodes) also get a new accessor.
//!
//! The values come from the asset ([`PrimAttributes`]): positions in each
//! node's local space, the upload's own NORMAL and TANGENT turned with the
//! deformation (`frames.rs`) or recomputed normals for OBJ / OFF / built-in
//! templates. An attribute equal bit for bit to what the upload stores is
//! left untouched (its accessor, bounds and bytes), so an answer at zero
//! displacement is the upload's geometry; a primitive gets no attribute it
//! did not have. A sparse accessor rewritten keeps its substitutes (rewritten
//! with the same values), so its index and value views stay in use.
//! POSITION always gets exact `min`/`max` computed from the f32 values
//! written; NORMAL and TANGENT keep `min`/`max` only when they had them
//! (recomputed).
//!
//! **Instancing:** a mesh used by several nodes is separate world-space
//! geometry for the solver per node. The first instance keeps the original
//! mesh; each further node gets a copy of the mesh (same name, materials,
//! other attributes shared) whose moved attributes point to new accessors.
//!
//! Output: GLB (one BIN chunk holding buffer 0, via [`gltf::binary::Glb`])
//! or `.gltf` with buffer 0 embedded as a base64 data URI. In GLB output,
//! images given as data URIs move into the BIN chunk (a bufferView plus
//! `mimeType`: a data URI inside a GLB draws the validator warning
//! DATA_URI_GLB) when their media type is one a bufferView image may have
//! in that document (PNG, JPEG; KTX2 with KHR_texture_basisu, WebP with
//! EXT_texture_webp), else they stay data URIs; in `.gltf` output images
//! stay as they were (data URI or bufferView). Every appended bufferView starts on a 4-byte boundary.

use std::borrow::Cow;
use std::collections::HashMap;

use base64::Engine;
use serde_json::{json, Map, Value};

use super::asset::{Document, ExportFormat, PrimInstance};
use super::error::ExportError;

const FLOAT: u64 = 5126;
const ARRAY_BUFFER: u64 = 34962;
const ELEMENT_ARRAY_BUFFER: u64 = 34963;

/// #V by 3 f64 unit normals -> f32 (a zero or non-finite vector becomes +Z).
pub(crate) fn normals_f32(n: &[[f64; 3]]) -> Vec<[f32; 3]> {
    n.iter()
        .map(|v| {
            let f = v.map(|c| c as f32);
            if f.iter().all(|c| c.is_finite()) && f.iter().any(|&c| c != 0.0) {
                f
            } else {
                [0.0, 0.0, 1.0]
            }
        })
        .collect()
}

/// Build a one-mesh, one-primitive glTF (identity node in the default
/// scene): #G positions, #G normals, optional #G UVs (TEXCOORD_0) and #T
/// triangles (indices u16 when every index fits below 65535, else u32).
pub(crate) fn single_primitive(
    positions: &[[f32; 3]],
    normals: &[[f32; 3]],
    uvs: Option<&[[f32; 2]]>,
    triangles: &[[u32; 3]],
) -> Document {
    let mut bin = Vec::new();
    let mut views = Vec::new();
    let mut accessors = Vec::new();
    let mut attributes = Map::new();

    let (min, max) = bounds(positions);
    let off = push_bytes(&mut bin, bytemuck::cast_slice(positions));
    views.push(view_json(off, positions.len() * 12, Some(ARRAY_BUFFER)));
    accessors.push(
        json!({"bufferView": 0, "componentType": FLOAT, "count": positions.len(),
        "type": "VEC3", "min": min, "max": max}),
    );
    attributes.insert("POSITION".into(), json!(0));

    let off = push_bytes(&mut bin, bytemuck::cast_slice(normals));
    views.push(view_json(off, normals.len() * 12, Some(ARRAY_BUFFER)));
    accessors.push(
        json!({"bufferView": 1, "componentType": FLOAT, "count": normals.len(),
        "type": "VEC3"}),
    );
    attributes.insert("NORMAL".into(), json!(1));

    if let Some(uvs) = uvs {
        let off = push_bytes(&mut bin, bytemuck::cast_slice(uvs));
        views.push(view_json(off, uvs.len() * 8, Some(ARRAY_BUFFER)));
        accessors.push(
            json!({"bufferView": views.len() - 1, "componentType": FLOAT,
            "count": uvs.len(), "type": "VEC2"}),
        );
        attributes.insert("TEXCOORD_0".into(), json!(accessors.len() - 1));
    }

    let flat: Vec<u32> = triangles.iter().flatten().copied().collect();
    let small = positions.len() <= 65535;
    let (off, len, component) = if small {
        let idx: Vec<u16> = flat.iter().map(|&i| i as u16).collect();
        (
            push_bytes(&mut bin, bytemuck::cast_slice(&idx)),
            idx.len() * 2,
            5123,
        )
    } else {
        (
            push_bytes(&mut bin, bytemuck::cast_slice(&flat)),
            flat.len() * 4,
            5125,
        )
    };
    pad4(&mut bin);
    views.push(view_json(off, len, Some(ELEMENT_ARRAY_BUFFER)));
    accessors.push(
        json!({"bufferView": views.len() - 1, "componentType": component,
        "count": flat.len(), "type": "SCALAR"}),
    );

    let json = json!({
        "asset": {"version": "2.0", "generator": concat!("deformd ", env!("CARGO_PKG_VERSION"))},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": attributes, "indices": accessors.len() - 1,
            "mode": 4}]}],
        "accessors": accessors,
        "bufferViews": views,
        "buffers": [{"byteLength": bin.len()}],
    });
    Document::new(json, bin)
}

fn view_json(offset: usize, len: usize, target: Option<u64>) -> Value {
    let mut v = json!({"buffer": 0, "byteOffset": offset, "byteLength": len});
    if let Some(t) = target {
        v["target"] = json!(t);
    }
    v
}

/// Append `bytes` at the next 4-byte boundary; returns their offset.
fn push_bytes(bin: &mut Vec<u8>, bytes: &[u8]) -> usize {
    pad4(bin);
    let off = bin.len();
    bin.extend_from_slice(bytes);
    off
}

fn pad4(bin: &mut Vec<u8>) {
    while !bin.len().is_multiple_of(4) {
        bin.push(0);
    }
}

/// Component-wise min and max of #N by 3 f32 values.
fn bounds(values: &[[f32; 3]]) -> ([f32; 3], [f32; 3]) {
    let mut min = [f32::INFINITY; 3];
    let mut max = [f32::NEG_INFINITY; 3];
    for v in values {
        for k in 0..3 {
            min[k] = min[k].min(v[k]);
            max[k] = max[k].max(v[k]);
        }
    }
    if values.is_empty() {
        return ([0.0; 3], [0.0; 3]);
    }
    (min, max)
}

fn get_usize(v: &Value, key: &str) -> Option<usize> {
    v.get(key)
        .and_then(Value::as_u64)
        .and_then(|u| usize::try_from(u).ok())
}

fn component_size(ct: u64) -> usize {
    match ct {
        5120 | 5121 => 1,
        5122 | 5123 => 2,
        _ => 4,
    }
}

fn type_components(t: &str) -> usize {
    match t {
        "SCALAR" => 1,
        "VEC2" => 2,
        "VEC3" => 3,
        "VEC4" | "MAT2" => 4,
        "MAT3" => 9,
        "MAT4" => 16,
        _ => 1,
    }
}

/// What the exporter reads of the original document, computed once per asset.
#[derive(Debug, Clone)]
pub(crate) struct ExportPlan {
    uses: HashMap<usize, Vec<Use>>,
    footprints: Vec<Footprint>,
}

impl ExportPlan {
    pub(crate) fn of(json: &Value) -> ExportPlan {
        ExportPlan {
            uses: accessor_uses(json),
            footprints: footprints(json),
        }
    }
}

/// How an accessor is referenced.
#[derive(Debug, Clone, PartialEq)]
enum Use {
    /// A primitive attribute with this semantic.
    Attribute(String),
    /// Anything else: indices, morph target, skin, animation, extension.
    Other,
}

/// Every reference to every accessor (by index).
fn accessor_uses(json: &Value) -> HashMap<usize, Vec<Use>> {
    let mut uses: HashMap<usize, Vec<Use>> = HashMap::new();
    let mut add = |a: Option<usize>, u: Use| {
        if let Some(a) = a {
            uses.entry(a).or_default().push(u);
        }
    };
    let arr = |v: &Value, k: &str| {
        v.get(k)
            .and_then(Value::as_array)
            .cloned()
            .unwrap_or_default()
    };
    for mesh in arr(json, "meshes") {
        for prim in arr(&mesh, "primitives") {
            if let Some(attrs) = prim.get("attributes").and_then(Value::as_object) {
                for (sem, a) in attrs {
                    add(
                        a.as_u64().and_then(|u| usize::try_from(u).ok()),
                        Use::Attribute(sem.clone()),
                    );
                }
            }
            add(get_usize(&prim, "indices"), Use::Other);
            for target in arr(&prim, "targets") {
                if let Some(t) = target.as_object() {
                    for a in t.values() {
                        add(a.as_u64().and_then(|u| usize::try_from(u).ok()), Use::Other);
                    }
                }
            }
        }
    }
    for skin in arr(json, "skins") {
        add(get_usize(&skin, "inverseBindMatrices"), Use::Other);
    }
    for anim in arr(json, "animations") {
        for s in arr(&anim, "samplers") {
            add(get_usize(&s, "input"), Use::Other);
            add(get_usize(&s, "output"), Use::Other);
        }
    }
    for node in arr(json, "nodes") {
        if let Some(attrs) = node
            .pointer("/extensions/EXT_mesh_gpu_instancing/attributes")
            .and_then(Value::as_object)
        {
            for a in attrs.values() {
                add(a.as_u64().and_then(|u| usize::try_from(u).ok()), Use::Other);
            }
        }
    }
    uses
}

/// A byte range inside a bufferView used by someone.
#[derive(Debug, Clone)]
struct Footprint {
    view: usize,
    start: usize,
    end: usize,
    /// Element size when the range is strided (one element per stride).
    elem: usize,
    owner: Option<usize>,
}

/// Byte ranges of every accessor (base data and sparse parts) and every
/// image stored in a bufferView.
fn footprints(json: &Value) -> Vec<Footprint> {
    let views = json.get("bufferViews").and_then(Value::as_array);
    let stride_of = |v: usize| {
        views
            .and_then(|vs| vs.get(v))
            .and_then(|vj| get_usize(vj, "byteStride"))
    };
    let mut out = Vec::new();
    let accessors = json.get("accessors").and_then(Value::as_array);
    for (i, a) in accessors.into_iter().flatten().enumerate() {
        let count = get_usize(a, "count").unwrap_or(0);
        let elem = component_size(a.get("componentType").and_then(Value::as_u64).unwrap_or(0))
            * type_components(a.get("type").and_then(Value::as_str).unwrap_or(""));
        if let Some(v) = get_usize(a, "bufferView") {
            let start = get_usize(a, "byteOffset").unwrap_or(0);
            let stride = stride_of(v).unwrap_or(elem);
            let end = start.saturating_add(count.saturating_sub(1).saturating_mul(stride) + elem);
            out.push(Footprint {
                view: v,
                start,
                end,
                elem,
                owner: Some(i),
            });
        }
        if let Some(s) = a.get("sparse") {
            let n = get_usize(s, "count").unwrap_or(0);
            if let Some(ix) = s.get("indices") {
                if let Some(v) = get_usize(ix, "bufferView") {
                    let start = get_usize(ix, "byteOffset").unwrap_or(0);
                    let size = component_size(
                        ix.get("componentType").and_then(Value::as_u64).unwrap_or(0),
                    );
                    out.push(Footprint {
                        view: v,
                        start,
                        end: start.saturating_add(n.saturating_mul(size)),
                        elem: usize::MAX,
                        owner: Some(i),
                    });
                }
            }
            if let Some(vals) = s.get("values") {
                if let Some(v) = get_usize(vals, "bufferView") {
                    let start = get_usize(vals, "byteOffset").unwrap_or(0);
                    out.push(Footprint {
                        view: v,
                        start,
                        end: start.saturating_add(n.saturating_mul(elem)),
                        elem: usize::MAX,
                        owner: Some(i),
                    });
                }
            }
        }
    }
    let images = json.get("images").and_then(Value::as_array);
    for img in images.into_iter().flatten() {
        if let Some(v) = get_usize(img, "bufferView") {
            out.push(Footprint {
                view: v,
                start: 0,
                end: usize::MAX,
                elem: usize::MAX,
                owner: None,
            });
        }
    }
    out
}

/// Where an accessor's elements live in buffer 0: absolute offset of the
/// first element and the stride.
#[derive(Debug, Clone, Copy)]
struct Layout {
    start: usize,
    stride: usize,
}

/// The export state: the document being edited.
struct Writer<'a> {
    json: Value,
    bin: Vec<u8>,
    uses: &'a HashMap<usize, Vec<Use>>,
    footprints: &'a [Footprint],
    /// Accessor -> the data (bytes) it holds for this export: written into
    /// it, or claimed unchanged by a primitive that keeps it.
    written: HashMap<usize, Vec<u8>>,
    /// Node -> its mesh copy (further instances of an instanced mesh).
    node_copy: HashMap<usize, usize>,
}

impl<'a> Writer<'a> {
    fn new(doc: &'a Document) -> Self {
        Writer {
            json: doc.json.clone(),
            bin: doc.bin.clone(),
            uses: &doc.plan.uses,
            footprints: &doc.plan.footprints,
            written: HashMap::new(),
            node_copy: HashMap::new(),
        }
    }

    fn array_mut(&mut self, key: &str) -> Result<&mut Vec<Value>, ExportError> {
        let root = self
            .json
            .as_object_mut()
            .ok_or_else(|| ExportError::Serialize("document root is not an object".into()))?;
        root.entry(key)
            .or_insert_with(|| Value::Array(Vec::new()))
            .as_array_mut()
            .ok_or_else(|| ExportError::Serialize(format!("`{key}` is not an array")))
    }

    /// The mesh a primitive instance writes into (a copy for instance > 0).
    fn mesh_for(&mut self, p: &PrimInstance) -> Result<usize, ExportError> {
        if p.instance == 0 {
            return Ok(p.mesh);
        }
        if let Some(&m) = self.node_copy.get(&p.node) {
            return Ok(m);
        }
        let original = self
            .json
            .get("meshes")
            .and_then(|m| m.get(p.mesh))
            .cloned()
            .ok_or_else(|| ExportError::Serialize(format!("mesh {} missing", p.mesh)))?;
        let meshes = self.array_mut("meshes")?;
        meshes.push(original);
        let m = meshes.len() - 1;
        let node = self
            .array_mut("nodes")?
            .get_mut(p.node)
            .ok_or_else(|| ExportError::Serialize(format!("node {} missing", p.node)))?;
        node["mesh"] = json!(m);
        self.node_copy.insert(p.node, m);
        Ok(m)
    }

    fn attributes_mut(
        &mut self,
        mesh: usize,
        prim: usize,
    ) -> Result<&mut Map<String, Value>, ExportError> {
        self.json
            .get_mut("meshes")
            .and_then(|m| m.get_mut(mesh))
            .and_then(|m| m.get_mut("primitives"))
            .and_then(|p| p.get_mut(prim))
            .and_then(|p| p.get_mut("attributes"))
            .and_then(Value::as_object_mut)
            .ok_or_else(|| ExportError::Serialize(format!("mesh {mesh} primitive {prim} missing")))
    }

    /// Is accessor `a` referenced only as attribute `semantic`?
    fn exclusive(&self, a: usize, semantic: &str) -> bool {
        self.uses
            .get(&a)
            .is_some_and(|u| u.iter().all(|x| *x == Use::Attribute(semantic.to_string())))
    }

    /// The in-place layout of accessor `a` for `n` FLOAT elements of `kind`,
    /// if its bytes can be overwritten without touching any other data.
    fn in_place(&self, a: usize, n: usize, kind: Kind) -> Option<Layout> {
        let size = kind.size();
        let acc = self.json.get("accessors")?.get(a)?;
        if acc.get("componentType")?.as_u64()? != FLOAT
            || acc.get("type")?.as_str()? != kind.name()
            || get_usize(acc, "count")? != n
            || n == 0
        {
            return None;
        }
        let v = get_usize(acc, "bufferView")?;
        let view = self.json.get("bufferViews")?.get(v)?;
        if get_usize(view, "buffer")? != 0 {
            return None;
        }
        let stride = get_usize(view, "byteStride").unwrap_or(size);
        let acc_off = get_usize(acc, "byteOffset").unwrap_or(0);
        let view_off = get_usize(view, "byteOffset").unwrap_or(0);
        let view_len = get_usize(view, "byteLength")?;
        let rel_end = acc_off
            .checked_add((n - 1).checked_mul(stride)?)?
            .checked_add(size)?;
        let start = view_off.checked_add(acc_off)?;
        if stride < size || rel_end > view_len || view_off.checked_add(rel_end)? > self.bin.len() {
            return None;
        }
        if !start.is_multiple_of(4) || !stride.is_multiple_of(4) {
            return None;
        }
        let strided = get_usize(view, "byteStride").is_some();
        let clash = self.footprints.iter().any(|f| {
            f.view == v && f.owner != Some(a) && f.start < rel_end && acc_off < f.end && {
                // Interleaved data in a strided view: elements overlap only
                // if their byte intervals modulo the stride intersect.
                !strided || f.elem == usize::MAX || {
                    let a0 = acc_off % stride;
                    let b0 = f.start % stride;
                    (b0 + stride - a0) % stride < size || (a0 + stride - b0) % stride < f.elem
                }
            }
        });
        (!clash).then_some(Layout { start, stride })
    }

    /// A sparse accessor made dense in place: give its bufferView the
    /// vertex-attribute target when nothing else lives in that view (a base
    /// view of a sparse accessor often has none).
    fn mark_vertex_view(&mut self, a: usize) {
        let Some(v) = self
            .json
            .get("accessors")
            .and_then(|x| x.get(a))
            .and_then(|acc| get_usize(acc, "bufferView"))
        else {
            return;
        };
        let alone = self
            .footprints
            .iter()
            .all(|f| f.view != v || f.owner == Some(a));
        if let Some(view) = self
            .json
            .get_mut("bufferViews")
            .and_then(|x| x.get_mut(v))
            .and_then(Value::as_object_mut)
        {
            if alone && !view.contains_key("target") {
                view.insert("target".into(), json!(ARRAY_BUFFER));
            }
        }
    }

    /// For a sparse accessor `a` whose dense data (`data`, elements of
    /// `size` bytes) is being written over its base view: write the same
    /// values into its sparse substitutes, so the accessor still decodes to
    /// `data`. False (nothing written) when it has no sparse part or its
    /// parts are not readable and writable as such.
    fn rewrite_sparse_values(&mut self, a: usize, data: &[u8], size: usize) -> bool {
        let Some(places) = self.sparse_places(a, data.len() / size, size) else {
            return false;
        };
        for (index, at) in places {
            self.bin[at..at + size].copy_from_slice(&data[index * size..(index + 1) * size]);
        }
        true
    }

    /// (element index, absolute byte offset of its substitute) for every
    /// sparse substitute of accessor `a` with `count` elements of `size`
    /// bytes, when the indices are in range and the values lie in buffer 0.
    fn sparse_places(&self, a: usize, count: usize, size: usize) -> Option<Vec<(usize, usize)>> {
        let acc = self.json.get("accessors")?.get(a)?;
        let sparse = acc.get("sparse")?;
        let n = get_usize(sparse, "count")?;
        let absolute = |part: &Value| -> Option<usize> {
            let view = self
                .json
                .get("bufferViews")?
                .get(get_usize(part, "bufferView")?)?;
            (get_usize(view, "buffer")? == 0).then_some(())?;
            get_usize(view, "byteOffset")
                .unwrap_or(0)
                .checked_add(get_usize(part, "byteOffset").unwrap_or(0))
        };
        let ix = sparse.get("indices")?;
        let width = component_size(ix.get("componentType")?.as_u64()?);
        let ix_start = absolute(ix)?;
        let values_start = absolute(sparse.get("values")?)?;
        let ix_end = ix_start.checked_add(n.checked_mul(width)?)?;
        let values_end = values_start.checked_add(n.checked_mul(size)?)?;
        if ix_end > self.bin.len() || values_end > self.bin.len() {
            return None;
        }
        (0..n)
            .map(|k| {
                let b = &self.bin[ix_start + k * width..ix_start + (k + 1) * width];
                let index = match width {
                    1 => usize::from(b[0]),
                    2 => usize::from(u16::from_le_bytes([b[0], b[1]])),
                    _ => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize,
                };
                (index < count).then_some((index, values_start + k * size))
            })
            .collect()
    }

    /// Append `bytes` as a new tightly packed bufferView; returns its index.
    fn append_view(&mut self, bytes: &[u8]) -> Result<usize, ExportError> {
        let off = push_bytes(&mut self.bin, bytes);
        let view = view_json(off, bytes.len(), Some(ARRAY_BUFFER));
        let views = self.array_mut("bufferViews")?;
        views.push(view);
        Ok(views.len() - 1)
    }

    fn accessor_mut(&mut self, a: usize) -> Result<&mut Map<String, Value>, ExportError> {
        self.array_mut("accessors")?
            .get_mut(a)
            .and_then(Value::as_object_mut)
            .ok_or_else(|| ExportError::Serialize(format!("accessor {a} missing")))
    }

    /// Bind `attribute` (#G elements, local space) to `semantic` of a
    /// primitive (see the module doc for in place / re-pointed / new). An
    /// unchanged attribute keeps its accessor untouched unless another
    /// writer of this export changed that accessor's data.
    fn set_attribute<T: bytemuck::Pod>(
        &mut self,
        mesh: usize,
        prim: usize,
        semantic: &str,
        attribute: &Attribute<T>,
        fresh: bool,
    ) -> Result<(), ExportError> {
        let kind = Kind::of::<T>();
        let data = bytemuck::cast_slice::<T, u8>(&attribute.data);
        let count = attribute.data.len();
        let with_bounds = semantic == "POSITION";
        let current = self
            .attributes_mut(mesh, prim)?
            .get(semantic)
            .and_then(Value::as_u64)
            .and_then(|u| usize::try_from(u).ok());
        if let Some(a) = current.filter(|_| attribute.unchanged) {
            // The accessor holds these values already, unless this export
            // has rewritten it for another primitive. Only exclusive
            // accessors are ever rewritten, so a shared one is kept as is.
            match self.written.get(&a) {
                Some(prev) if prev.as_slice() != data => {} // new accessor below
                Some(_) => return Ok(()),
                None => {
                    if self.exclusive(a, semantic) {
                        self.written.insert(a, data.to_vec());
                    }
                    return Ok(());
                }
            }
        } else if let Some(a) = current.filter(|&a| !fresh && self.exclusive(a, semantic)) {
            match self.written.get(&a) {
                Some(prev) if prev.as_slice() == data => return Ok(()),
                Some(_) => {} // conflicting writer: new accessor below
                None => {
                    if let Some(l) = self.in_place(a, count, kind) {
                        let size = kind.size();
                        for (i, v) in data.chunks_exact(size).enumerate() {
                            let at = l.start + i * l.stride;
                            self.bin[at..at + size].copy_from_slice(v);
                        }
                        // A sparse accessor stays sparse, its substitutes
                        // rewritten too, so its index and value views stay
                        // in use; where they cannot be, it becomes dense.
                        let kept_sparse = self.rewrite_sparse_values(a, data, kind.size());
                        let acc = self.accessor_mut(a)?;
                        let was_sparse = !kept_sparse && acc.remove("sparse").is_some();
                        update_bounds(acc, attribute, with_bounds);
                        if was_sparse {
                            self.mark_vertex_view(a);
                        }
                    } else {
                        let v = self.append_view(data)?;
                        let kept_sparse = self.rewrite_sparse_values(a, data, kind.size());
                        let acc = self.accessor_mut(a)?;
                        if !kept_sparse {
                            acc.remove("sparse");
                        }
                        acc.remove("byteOffset");
                        acc.remove("normalized");
                        acc.insert("bufferView".into(), json!(v));
                        acc.insert("componentType".into(), json!(FLOAT));
                        acc.insert("type".into(), json!(kind.name()));
                        acc.insert("count".into(), json!(count));
                        update_bounds(acc, attribute, with_bounds);
                    }
                    self.written.insert(a, data.to_vec());
                    return Ok(());
                }
            }
        }
        let v = self.append_view(data)?;
        let mut acc = Map::new();
        acc.insert("bufferView".into(), json!(v));
        acc.insert("componentType".into(), json!(FLOAT));
        acc.insert("count".into(), json!(count));
        acc.insert("type".into(), json!(kind.name()));
        update_bounds(&mut acc, attribute, with_bounds);
        let accessors = self.array_mut("accessors")?;
        accessors.push(Value::Object(acc));
        let a = accessors.len() - 1;
        self.attributes_mut(mesh, prim)?
            .insert(semantic.to_string(), json!(a));
        Ok(())
    }
}

/// The FLOAT accessor types the exporter writes.
#[derive(Debug, Clone, Copy)]
enum Kind {
    Vec3,
    Vec4,
}

impl Kind {
    fn of<T>() -> Kind {
        if std::mem::size_of::<T>() == 16 {
            Kind::Vec4
        } else {
            Kind::Vec3
        }
    }

    fn name(self) -> &'static str {
        match self {
            Kind::Vec3 => "VEC3",
            Kind::Vec4 => "VEC4",
        }
    }

    /// Bytes per element.
    fn size(self) -> usize {
        match self {
            Kind::Vec3 => 12,
            Kind::Vec4 => 16,
        }
    }
}

/// The values of one vertex attribute of one primitive for an export.
pub(crate) struct Attribute<T> {
    /// #G elements, local space.
    pub data: Vec<T>,
    /// Equal, bit for bit, to what the upload stores for the primitive.
    pub unchanged: bool,
}

impl<T: PartialEq + bytemuck::Pod> Attribute<T> {
    /// `data`, compared bit for bit with the `stored` values.
    pub fn new(data: Vec<T>, stored: &[T]) -> Attribute<T> {
        let unchanged =
            bytemuck::cast_slice::<T, u8>(&data) == bytemuck::cast_slice::<T, u8>(stored);
        Attribute { data, unchanged }
    }

    /// `data` the upload does not have.
    pub fn changed(data: Vec<T>) -> Attribute<T> {
        Attribute {
            data,
            unchanged: false,
        }
    }
}

/// What one primitive instance writes: POSITION, and NORMAL / TANGENT where
/// it has them.
pub(crate) struct PrimAttributes {
    pub position: Attribute<[f32; 3]>,
    pub normal: Option<Attribute<[f32; 3]>>,
    pub tangent: Option<Attribute<[f32; 4]>>,
}

/// Set exact `min`/`max` from the f32 data (always when `force`, otherwise
/// only if the accessor already declared them).
fn update_bounds<T: bytemuck::Pod>(
    acc: &mut Map<String, Value>,
    attribute: &Attribute<T>,
    force: bool,
) {
    if force || acc.contains_key("min") || acc.contains_key("max") {
        let flat: &[f32] = bytemuck::cast_slice(&attribute.data);
        let n = Kind::of::<T>().size() / 4;
        let mut min = vec![f32::INFINITY; n];
        let mut max = vec![f32::NEG_INFINITY; n];
        for v in flat.chunks_exact(n) {
            for k in 0..n {
                min[k] = min[k].min(v[k]);
                max[k] = max[k].max(v[k]);
            }
        }
        if flat.is_empty() {
            (min, max) = (vec![0.0; n], vec![0.0; n]);
        }
        acc.insert("min".into(), json!(min));
        acc.insert("max".into(), json!(max));
    }
}

/// Write `doc` with new geometry: one [`PrimAttributes`] per primitive
/// instance, in the order of `prims`.
pub(crate) fn write(
    doc: &Document,
    prims: &[PrimInstance],
    attributes: &[PrimAttributes],
    format: ExportFormat,
) -> Result<Vec<u8>, ExportError> {
    let mut w = Writer::new(doc);
    for (p, a) in prims.iter().zip(attributes) {
        let mesh = w.mesh_for(p)?;
        let fresh = p.instance > 0;
        w.set_attribute(mesh, p.primitive, "POSITION", &a.position, fresh)?;
        if let Some(n) = &a.normal {
            w.set_attribute(mesh, p.primitive, "NORMAL", n, fresh)?;
        }
        if let Some(t) = &a.tangent {
            w.set_attribute(mesh, p.primitive, "TANGENT", t, fresh)?;
        }
    }
    serialize(w.json, w.bin, format)
}

/// Whether `mime` is a valid `mimeType` for a bufferView image in a document
/// whose `extensionsUsed` is `used`: glTF 2.0 §5.18 allows `image/png` and
/// `image/jpeg`; KHR_texture_basisu adds `image/ktx2` and EXT_texture_webp
/// `image/webp`.
fn buffer_view_image_type(mime: &str, used: &[&str]) -> bool {
    match mime {
        "image/png" | "image/jpeg" => true,
        "image/ktx2" => used.contains(&"KHR_texture_basisu"),
        "image/webp" => used.contains(&"EXT_texture_webp"),
        _ => false,
    }
}

/// GLB output: move images given as base64 data URIs into the BIN chunk
/// (a bufferView plus `mimeType`), since data URIs in a GLB draw the
/// validator warning DATA_URI_GLB. An answer is never less valid than its
/// upload, so an image moves only when its media type is one a bufferView
/// image may have in this document ([`buffer_view_image_type`]); any other
/// image, or one whose URI cannot be decoded, is left as it is.
fn embed_data_uri_images(json: &mut Value, bin: &mut Vec<u8>) -> Result<(), ExportError> {
    let Some(images) = json.get("images").and_then(Value::as_array).cloned() else {
        return Ok(());
    };
    let used: Vec<String> = json
        .get("extensionsUsed")
        .and_then(Value::as_array)
        .into_iter()
        .flatten()
        .filter_map(|e| e.as_str().map(str::to_string))
        .collect();
    let used: Vec<&str> = used.iter().map(String::as_str).collect();
    for (i, img) in images.iter().enumerate() {
        let Some(uri) = img.get("uri").and_then(Value::as_str) else {
            continue;
        };
        let Some((head, payload)) = uri
            .strip_prefix("data:")
            .and_then(|u| u.split_once(";base64,"))
        else {
            continue;
        };
        let mime = img
            .get("mimeType")
            .and_then(Value::as_str)
            .unwrap_or(head)
            .to_string();
        if !buffer_view_image_type(&mime, &used) {
            continue;
        }
        let Ok(bytes) = base64::engine::general_purpose::STANDARD.decode(payload.trim()) else {
            continue;
        };
        let off = push_bytes(bin, &bytes);
        let views = json
            .as_object_mut()
            .ok_or_else(|| ExportError::Serialize("document root is not an object".into()))?
            .entry("bufferViews")
            .or_insert_with(|| Value::Array(Vec::new()))
            .as_array_mut()
            .ok_or_else(|| ExportError::Serialize("`bufferViews` is not an array".into()))?;
        views.push(view_json(off, bytes.len(), None));
        let view = views.len() - 1;
        if let Some(o) = json["images"][i].as_object_mut() {
            o.remove("uri");
            o.insert("bufferView".into(), json!(view));
            o.insert("mimeType".into(), json!(mime));
        }
    }
    Ok(())
}

/// Final form: buffer 0 as the GLB BIN chunk or as a base64 data URI.
fn serialize(
    mut json: Value,
    mut bin: Vec<u8>,
    format: ExportFormat,
) -> Result<Vec<u8>, ExportError> {
    if format == ExportFormat::Glb {
        embed_data_uri_images(&mut json, &mut bin)?;
    }
    let has_buffer = json
        .get("buffers")
        .and_then(Value::as_array)
        .is_some_and(|b| !b.is_empty());
    if !has_buffer && !bin.is_empty() {
        json["buffers"] = json!([{}]);
    }
    if let Some(buffer) = json
        .get_mut("buffers")
        .and_then(|b| b.get_mut(0))
        .and_then(Value::as_object_mut)
    {
        buffer.insert("byteLength".into(), json!(bin.len()));
        match format {
            ExportFormat::Glb => {
                buffer.remove("uri");
            }
            ExportFormat::Gltf => {
                let b64 = base64::engine::general_purpose::STANDARD.encode(&bin);
                buffer.insert(
                    "uri".into(),
                    json!(format!("data:application/octet-stream;base64,{b64}")),
                );
            }
        }
    }
    let with_bin = json
        .get("buffers")
        .and_then(Value::as_array)
        .is_some_and(|b| !b.is_empty());
    let text = serde_json::to_vec(&json).map_err(|e| ExportError::Serialize(e.to_string()))?;
    match format {
        ExportFormat::Gltf => Ok(text),
        ExportFormat::Glb => gltf::binary::Glb {
            header: gltf::binary::Header {
                magic: *b"glTF",
                version: 2,
                length: 0,
            },
            json: Cow::Owned(text),
            bin: with_bin.then_some(Cow::Owned(bin)),
        }
        .to_vec()
        .map_err(|e| ExportError::Serialize(e.to_string())),
    }
}
