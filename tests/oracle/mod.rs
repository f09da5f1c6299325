//! Test meshes and measures shared by the engine tests: the bumpy strips of
//! the numpy oracles in `tests/oracle/numpy/mesh.py`.
#![allow(dead_code)]

use deformd::mesh::TriMesh;

/// The oracle's `grid(nx, ny, lx, ly, bump)`: an (nx+1)×(ny+1) vertex strip on
/// [0,lx]×[0,ly] with `z = bump·sin(2x)·cos(3y)`, faces (a,b,d), (a,d,c).
pub fn grid(nx: usize, ny: usize, lx: f64, ly: f64, bump: f64) -> TriMesh {
    let mut p = Vec::new();
    for j in 0..=ny {
        for i in 0..=nx {
            let x = lx * i as f64 / nx as f64;
            let y = ly * j as f64 / ny as f64;
            p.push([x, y, bump * (2.0 * x).sin() * (3.0 * y).cos()]);
        }
    }
    let mut t = Vec::new();
    for j in 0..ny {
        for i in 0..nx {
            let a = (j * (nx + 1) + i) as u32;
            let b = a + 1;
            let c = a + nx as u32 + 1;
            let d = c + 1;
            t.push([a, b, d]);
            t.push([a, d, c]);
        }
    }
    TriMesh::new(p, t).unwrap()
}

/// Bounding-box diagonal of #V by 3 positions.
pub fn diag(p: &[[f64; 3]]) -> f64 {
    let (lo, hi) = deformd::mesh::trimesh::bbox(p);
    ((hi[0] - lo[0]).powi(2) + (hi[1] - lo[1]).powi(2) + (hi[2] - lo[2]).powi(2)).sqrt()
}

/// Largest coordinate difference between two #V by 3 position lists.
pub fn max_err(a: &[[f64; 3]], b: &[[f64; 3]]) -> f64 {
    a.iter()
        .zip(b)
        .flat_map(|(p, q)| (0..3).map(move |d| (p[d] - q[d]).abs()))
        .fold(0.0, f64::max)
}
