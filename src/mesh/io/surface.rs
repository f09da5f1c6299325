//! A polygon file as read (OBJ, OFF): positions, triangles and optional UVs,
//! before welding and before it becomes an [`Asset`](super::Asset).

/// Shapes: #P file positions, #T triangles (polygons fan-triangulated),
/// #U texture coordinates.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Surface {
    /// #P by 3 positions, in file order.
    pub positions: Vec<[f64; 3]>,
    /// #T by 3 indices into `positions`.
    pub triangles: Vec<[u32; 3]>,
    /// #U by 2 texture coordinates (OBJ `vt`, with v flipped to glTF's
    /// top-left origin: `[u, 1 - v]`); empty when the file has none.
    pub texcoords: Vec<[f32; 2]>,
    /// #T by 3 indices into `texcoords`, present only when every face corner
    /// has a texture coordinate.
    pub triangle_texcoords: Option<Vec<[u32; 3]>>,
}
