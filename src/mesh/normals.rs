//! Area-weighted vertex normals and unit face normals.
//!
//! On the hot path of every answer (the encoder recomputes NORMAL for each
//! deformed mesh): one pass over the faces scattering un-normalised cross
//! products, one pass normalising, no allocation beyond the output (and none
//! at all with [`vertex_normals_into`] on a reused buffer).
//!
//! Never returns NaN: vertices whose accumulated normal vanishes (unreferenced,
//! only degenerate faces, or cancelling faces) get [`FALLBACK_NORMAL`].

/// Normal given where none is defined (zero-area neighbourhood).
pub const FALLBACK_NORMAL: [f64; 3] = [0.0, 0.0, 1.0];

#[inline]
fn face_cross(p0: &[f64; 3], p1: &[f64; 3], p2: &[f64; 3]) -> [f64; 3] {
    let a = [p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]];
    let b = [p2[0] - p0[0], p2[1] - p0[1], p2[2] - p0[2]];
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// Unit vector along `n`, or [`FALLBACK_NORMAL`] when `n` is zero or not finite.
///
/// Rescales by the largest component first so that finite vectors whose
/// squared norm would overflow (or underflow) still normalise correctly.
#[inline]
pub fn normalize_or_fallback(n: [f64; 3]) -> [f64; 3] {
    if !(n[0].is_finite() && n[1].is_finite() && n[2].is_finite()) {
        return FALLBACK_NORMAL;
    }
    let m = n[0].abs().max(n[1].abs()).max(n[2].abs());
    if m > 0.0 {
        let s = [n[0] / m, n[1] / m, n[2] / m];
        let l = (s[0] * s[0] + s[1] * s[1] + s[2] * s[2]).sqrt();
        [s[0] / l, s[1] / l, s[2] / l]
    } else {
        FALLBACK_NORMAL
    }
}

/// Area-weighted vertex normals: n_v = normalize(Σ_{f ∋ v} (p1 − p0) × (p2 − p0)),
/// the sum of the un-normalised face normals (each twice the face area) of the
/// faces around v; counter-clockwise faces give outward normals.
///
/// Input: #V by 3 `positions`, #F by 3 `triangles` (faces with an out-of-range
/// index are skipped). Output: #V by 3 unit normals, [`FALLBACK_NORMAL`] where
/// undefined.
pub fn vertex_normals(positions: &[[f64; 3]], triangles: &[[u32; 3]]) -> Vec<[f64; 3]> {
    let mut out = Vec::new();
    vertex_normals_into(positions, triangles, &mut out);
    out
}

/// [`vertex_normals`] into a reused buffer: `out` is resized to #V.
pub fn vertex_normals_into(
    positions: &[[f64; 3]],
    triangles: &[[u32; 3]],
    out: &mut Vec<[f64; 3]>,
) {
    let nv = positions.len();
    out.clear();
    out.resize(nv, [0.0; 3]);
    for t in triangles {
        let (i0, i1, i2) = (t[0] as usize, t[1] as usize, t[2] as usize);
        if i0 >= nv || i1 >= nv || i2 >= nv {
            continue;
        }
        let n = face_cross(&positions[i0], &positions[i1], &positions[i2]);
        for i in [i0, i1, i2] {
            let o = &mut out[i];
            o[0] += n[0];
            o[1] += n[1];
            o[2] += n[2];
        }
    }
    for o in out.iter_mut() {
        *o = normalize_or_fallback(*o);
    }
}

/// Unit face normals normalize((p1 − p0) × (p2 − p0)).
///
/// Input: #V by 3 `positions`, #F by 3 `triangles`. Output: #F by 3 unit
/// normals; [`FALLBACK_NORMAL`] for degenerate faces and faces with an
/// out-of-range index.
pub fn face_normals(positions: &[[f64; 3]], triangles: &[[u32; 3]]) -> Vec<[f64; 3]> {
    triangles
        .iter()
        .map(|t| {
            match (
                positions.get(t[0] as usize),
                positions.get(t[1] as usize),
                positions.get(t[2] as usize),
            ) {
                (Some(p0), Some(p1), Some(p2)) => normalize_or_fallback(face_cross(p0, p1, p2)),
                _ => FALLBACK_NORMAL,
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: [f64; 3], b: [f64; 3]) -> bool {
        (0..3).all(|k| (a[k] - b[k]).abs() < 1e-12)
    }

    /// Unit cube with outward CCW faces: corner normals are (±1, ±1, ±1)/√3.
    #[test]
    fn cube_corner_normals_point_outward() {
        let p: Vec<[f64; 3]> = (0..8)
            .map(|i| [(i & 1) as f64, ((i >> 1) & 1) as f64, ((i >> 2) & 1) as f64])
            .collect();
        let quads = [
            [0, 2, 3, 1], // z = 0, normal -z
            [4, 5, 7, 6], // z = 1
            [0, 1, 5, 4], // y = 0
            [2, 6, 7, 3], // y = 1
            [0, 4, 6, 2], // x = 0
            [1, 3, 7, 5], // x = 1
        ];
        let t: Vec<[u32; 3]> = quads
            .iter()
            .flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]])
            .collect();
        // Each corner touches 3 quads, split into 1 or 2 triangles each; the
        // area weighting gives equal weight per quad only when both halves
        // touch the corner, so compare the direction sign only.
        let n = vertex_normals(&p, &t);
        for (i, ni) in n.iter().enumerate() {
            let len = (ni[0] * ni[0] + ni[1] * ni[1] + ni[2] * ni[2]).sqrt();
            assert!((len - 1.0).abs() < 1e-12);
            for k in 0..3 {
                let out = p[i][k] - 0.5;
                assert!(ni[k] * out > 0.0, "vertex {i} normal {ni:?}");
            }
        }
        let f = face_normals(&p, &t);
        assert!(close(f[0], [0.0, 0.0, -1.0]));
        assert!(close(f[2], [0.0, 0.0, 1.0]));
        assert!(close(f[11], [1.0, 0.0, 0.0]));
    }

    #[test]
    fn area_weighting() {
        // A big triangle in z=0 and a small one in x=0 sharing vertex 0.
        let p = vec![
            [0.0, 0.0, 0.0],
            [2.0, 0.0, 0.0],
            [0.0, 2.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, 1.0],
        ];
        let t = vec![[0, 1, 2], [0, 3, 4]];
        let n = vertex_normals(&p, &t);
        // Sum of crosses: (0,0,4) + (1,0,0).
        let l = 17f64.sqrt();
        assert!(close(n[0], [1.0 / l, 0.0, 4.0 / l]));
        assert!(close(n[1], [0.0, 0.0, 1.0]));
        assert!(close(n[4], [1.0, 0.0, 0.0]));
    }

    #[test]
    fn never_nan() {
        let p = vec![
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [2.0, 0.0, 0.0],
            [5.0, 5.0, 5.0],
            [1e200, 0.0, 0.0],
            [0.0, 1e200, 0.0],
        ];
        // Collinear face, repeated index, out-of-range index, overflowing face.
        let t = vec![[0, 1, 2], [0, 0, 1], [0, 1, 99], [0, 4, 5]];
        let n = vertex_normals(&p, &t);
        assert_eq!(n.len(), 6);
        assert!(n.iter().flatten().all(|c| c.is_finite()));
        assert_eq!(n[1], FALLBACK_NORMAL);
        assert_eq!(n[3], FALLBACK_NORMAL); // unreferenced
        let f = face_normals(&p, &t);
        assert_eq!(f[0], FALLBACK_NORMAL);
        assert_eq!(f[2], FALLBACK_NORMAL);
        assert!(f.iter().flatten().all(|c| c.is_finite()));
        assert!(close(normalize_or_fallback([1e300, 1e300, 0.0]), {
            let s = 0.5f64.sqrt();
            [s, s, 0.0]
        }));
        assert!(close(
            normalize_or_fallback([3e-320, 0.0, 0.0]),
            [1.0, 0.0, 0.0]
        ));
        assert_eq!(normalize_or_fallback([f64::NAN, 1.0, 0.0]), FALLBACK_NORMAL);
    }

    #[test]
    fn into_reuses_buffer() {
        let p = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
        let mut buf = vec![[9.0; 3]; 10];
        vertex_normals_into(&p, &[[0, 1, 2]], &mut buf);
        assert_eq!(buf, vec![[0.0, 0.0, 1.0]; 3]);
    }
}
