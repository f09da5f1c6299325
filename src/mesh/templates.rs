//! Built-in templates generated in code: bar, cylinder, sphere, plane, torus.
//!
//! Each is deterministic (same bits on every run), has 2k–6k vertices, no
//! duplicate positions, no degenerate faces, and counter-clockwise faces seen
//! from outside (outward normals, positive signed volume for closed shapes).
//! Sizes are about one unit so that the same handle offsets make sense on all.

use std::collections::HashMap;
use std::f64::consts::{PI, TAU};

use crate::mesh::TriMesh;

/// Ids of the built-in templates, in listing order.
pub const BUILTIN_IDS: [&str; 5] = ["bar", "cylinder", "sphere", "plane", "torus"];

/// Bar cross-section cells per side (cell size 0.02).
const BAR_CELLS: usize = 10;
/// Cylinder: segments around, segments along, cap rings.
const CYL_AROUND: usize = 64;
const CYL_ALONG: usize = 40;
const CYL_RINGS: usize = 8;
const CYL_RADIUS: f64 = 0.25;
/// Icosphere subdivision level (10·4^k + 2 vertices).
const SPHERE_LEVEL: usize = 4;
const SPHERE_RADIUS: f64 = 0.5;
/// Plane cells per side.
const PLANE_CELLS: usize = 50;
/// Torus: segments around the axis and around the tube, radii.
const TORUS_MAJOR_SEGMENTS: usize = 96;
const TORUS_MINOR_SEGMENTS: usize = 36;
const TORUS_MAJOR: f64 = 0.4;
const TORUS_MINOR: f64 = 0.15;

/// One-line description of a built-in template.
pub fn description(id: &str) -> Option<&'static str> {
    Some(match id {
        "bar" => "closed box beam 0.2 x 1.0 x 0.2, long axis +Y (y from 0 to 1), 10 x 50 x 10 square cells",
        "cylinder" => "closed capped cylinder, radius 0.25, axis +Y (y from 0 to 1), 64 segments around, 40 along",
        "sphere" => "icosphere of radius 0.5 centred on the origin, 4 subdivisions (2562 vertices)",
        "plane" => "open 1 x 1 grid in the XZ plane centred on the origin, normal +Y, 50 x 50 square cells",
        "torus" => "closed torus around +Y centred on the origin, radii 0.4 and 0.15, 96 x 36 segments",
        _ => return None,
    })
}

/// The built-in template `id`, generated; `None` for an unknown id.
pub fn builtin(id: &str) -> Option<TriMesh> {
    let (positions, triangles) = match id {
        "bar" => bar(),
        "cylinder" => cylinder(),
        "sphere" => sphere(),
        "plane" => plane(),
        "torus" => torus(),
        _ => return None,
    };
    Some(TriMesh {
        positions,
        triangles,
    })
}

type Mesh = (Vec<[f64; 3]>, Vec<[u32; 3]>);

/// Two CCW triangles of the quad `a b c d` (counter-clockwise seen from the
/// side the faces should face).
fn quad(t: &mut Vec<[u32; 3]>, a: u32, b: u32, c: u32, d: u32) {
    t.push([a, b, c]);
    t.push([a, c, d]);
}

/// Surface of the lattice box with `n = [nx, ny, nz]` cells of size `h`,
/// starting at `origin`: one vertex per surface lattice point.
fn bar() -> Mesh {
    let h = 0.2 / BAR_CELLS as f64;
    let n = [BAR_CELLS, 5 * BAR_CELLS, BAR_CELLS];
    let origin = [-0.1, 0.0, -0.1];
    let dims = [n[0] + 1, n[1] + 1, n[2] + 1];
    let slot = |i: [usize; 3]| (i[2] * dims[1] + i[1]) * dims[0] + i[0];
    let mut index = vec![u32::MAX; dims[0] * dims[1] * dims[2]];
    let mut positions = Vec::new();
    let mut id = |i: [usize; 3], positions: &mut Vec<[f64; 3]>| -> u32 {
        let s = slot(i);
        if index[s] == u32::MAX {
            index[s] = positions.len() as u32;
            positions.push([
                origin[0] + i[0] as f64 * h,
                origin[1] + i[1] as f64 * h,
                origin[2] + i[2] as f64 * h,
            ]);
        }
        index[s]
    };
    let mut triangles = Vec::new();
    for d in 0..3 {
        for side in 0..2 {
            // In-face axes with u x v = +e_d; swapped for the -e_d side.
            let (mut u, mut v) = ((d + 1) % 3, (d + 2) % 3);
            if side == 0 {
                std::mem::swap(&mut u, &mut v);
            }
            for j in 0..n[v] {
                for i in 0..n[u] {
                    let corner = |di: usize, dj: usize| {
                        let mut c = [0usize; 3];
                        c[d] = side * n[d];
                        c[u] = i + di;
                        c[v] = j + dj;
                        c
                    };
                    let a = id(corner(0, 0), &mut positions);
                    let b = id(corner(1, 0), &mut positions);
                    let c = id(corner(1, 1), &mut positions);
                    let e = id(corner(0, 1), &mut positions);
                    quad(&mut triangles, a, b, c, e);
                }
            }
        }
    }
    (positions, triangles)
}

/// Cylinder side rings (`CYL_ALONG + 1` rings of `CYL_AROUND` vertices) and
/// two caps made of concentric rings with 8, 16, ... vertices stitched by
/// angle, so cap triangles stay well shaped (no thin central fan).
fn cylinder() -> Mesh {
    let (m, l, k) = (CYL_AROUND, CYL_ALONG, CYL_RINGS);
    let r = CYL_RADIUS;
    let mut positions = Vec::new();
    let mut triangles = Vec::new();
    let at = |angle: f64, radius: f64, y: f64| [radius * angle.cos(), y, radius * angle.sin()];
    for j in 0..=l {
        let y = j as f64 / l as f64;
        for s in 0..m {
            positions.push(at(TAU * s as f64 / m as f64, r, y));
        }
    }
    let side = |j: usize, s: usize| (j * m + s % m) as u32;
    for j in 0..l {
        for s in 0..m {
            // (up, around) = (+y, +angle): y x z = +x, outward at angle 0.
            quad(
                &mut triangles,
                side(j, s),
                side(j + 1, s),
                side(j + 1, s + 1),
                side(j, s + 1),
            );
        }
    }
    for (y, outer_ring, top) in [(0.0, 0usize, false), (1.0, l, true)] {
        // Ring q (1..=k) has q * m / k vertices; ring k is the side's end ring.
        let mut rings: Vec<Vec<u32>> = Vec::with_capacity(k + 1);
        rings.push(vec![positions.len() as u32]);
        positions.push([0.0, y, 0.0]);
        for q in 1..k {
            let count = q * m / k;
            let start = positions.len() as u32;
            for s in 0..count {
                positions.push(at(
                    TAU * s as f64 / count as f64,
                    r * q as f64 / k as f64,
                    y,
                ));
            }
            rings.push((start..start + count as u32).collect());
        }
        rings.push((0..m).map(|s| side(outer_ring, s)).collect());
        // Triangles listed with increasing angle (x towards z), which faces
        // -Y (z x x = +y, reversed); flip for the top cap.
        let mut push = |a: u32, b: u32, c: u32| {
            triangles.push(if top { [a, c, b] } else { [a, b, c] });
        };
        for w in rings.windows(2) {
            let (inner, outer) = (&w[0], &w[1]);
            let (ni, no) = (inner.len(), outer.len());
            let (mut i, mut o) = (0usize, 0usize);
            while i < ni || o < no {
                // Advance the ring whose next vertex comes first by angle:
                // (i + 1) / ni < (o + 1) / no.
                let advance_inner = o == no || (i < ni && (i + 1) * no < (o + 1) * ni);
                if advance_inner && ni > 1 {
                    push(inner[i % ni], outer[o % no], inner[(i + 1) % ni]);
                    i += 1;
                } else {
                    push(inner[i % ni], outer[o % no], outer[(o + 1) % no]);
                    o += 1;
                    if ni == 1 {
                        i = ni;
                    }
                }
            }
        }
    }
    (positions, triangles)
}

/// Icosphere: a regular icosahedron subdivided `SPHERE_LEVEL` times, new
/// vertices projected onto the sphere.
fn sphere() -> Mesh {
    let phi = (1.0 + 5f64.sqrt()) / 2.0;
    let mut positions: Vec<[f64; 3]> = [
        [-1.0, phi, 0.0],
        [1.0, phi, 0.0],
        [-1.0, -phi, 0.0],
        [1.0, -phi, 0.0],
        [0.0, -1.0, phi],
        [0.0, 1.0, phi],
        [0.0, -1.0, -phi],
        [0.0, 1.0, -phi],
        [phi, 0.0, -1.0],
        [phi, 0.0, 1.0],
        [-phi, 0.0, -1.0],
        [-phi, 0.0, 1.0],
    ]
    .iter()
    .map(|p| on_sphere(*p))
    .collect();
    let mut triangles: Vec<[u32; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for _ in 0..SPHERE_LEVEL {
        let mut mid: HashMap<(u32, u32), u32> = HashMap::new();
        let mut next = Vec::with_capacity(triangles.len() * 4);
        let mut midpoint = |a: u32, b: u32, positions: &mut Vec<[f64; 3]>| -> u32 {
            *mid.entry((a.min(b), a.max(b))).or_insert_with(|| {
                let (p, q) = (positions[a as usize], positions[b as usize]);
                positions.push(on_sphere([p[0] + q[0], p[1] + q[1], p[2] + q[2]]));
                (positions.len() - 1) as u32
            })
        };
        for &[a, b, c] in &triangles {
            let ab = midpoint(a, b, &mut positions);
            let bc = midpoint(b, c, &mut positions);
            let ca = midpoint(c, a, &mut positions);
            next.extend([[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
        }
        triangles = next;
    }
    (positions, triangles)
}

fn on_sphere(p: [f64; 3]) -> [f64; 3] {
    let l = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
    p.map(|x| x / l * SPHERE_RADIUS)
}

/// `PLANE_CELLS`² grid over [-0.5, 0.5]² in XZ at y = 0, faces towards +Y.
fn plane() -> Mesh {
    let n = PLANE_CELLS;
    let mut positions = Vec::with_capacity((n + 1) * (n + 1));
    for j in 0..=n {
        for i in 0..=n {
            positions.push([i as f64 / n as f64 - 0.5, 0.0, j as f64 / n as f64 - 0.5]);
        }
    }
    let id = |i: usize, j: usize| (j * (n + 1) + i) as u32;
    let mut triangles = Vec::with_capacity(2 * n * n);
    for j in 0..n {
        for i in 0..n {
            // (u, v) = (+z, +x): z x x = +y.
            quad(
                &mut triangles,
                id(i, j),
                id(i, j + 1),
                id(i + 1, j + 1),
                id(i + 1, j),
            );
        }
    }
    (positions, triangles)
}

/// Torus around the Y axis: angle θ around the axis, φ around the tube.
fn torus() -> Mesh {
    let (nu, nv) = (TORUS_MAJOR_SEGMENTS, TORUS_MINOR_SEGMENTS);
    let mut positions = Vec::with_capacity(nu * nv);
    for i in 0..nu {
        let theta = TAU * i as f64 / nu as f64;
        for j in 0..nv {
            let phi = 2.0 * PI * j as f64 / nv as f64;
            let rho = TORUS_MAJOR + TORUS_MINOR * phi.cos();
            positions.push([
                rho * theta.cos(),
                TORUS_MINOR * phi.sin(),
                rho * theta.sin(),
            ]);
        }
    }
    let id = |i: usize, j: usize| ((i % nu) * nv + j % nv) as u32;
    let mut triangles = Vec::with_capacity(2 * nu * nv);
    for i in 0..nu {
        for j in 0..nv {
            // At θ = 0, φ = 0: dθ is +z, dφ is +y; y x z = +x is outward, so
            // the quad runs (φ, θ) = (u, v).
            quad(
                &mut triangles,
                id(i, j),
                id(i, j + 1),
                id(i + 1, j + 1),
                id(i + 1, j),
            );
        }
    }
    (positions, triangles)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::normals::face_normals;
    use crate::mesh::{weld, Topology};

    /// Every directed edge is used at most once: consistent orientation.
    fn consistently_oriented(t: &[[u32; 3]]) -> bool {
        let mut d: Vec<(u32, u32)> = t
            .iter()
            .flat_map(|f| [(f[0], f[1]), (f[1], f[2]), (f[2], f[0])])
            .collect();
        d.sort_unstable();
        d.windows(2).all(|w| w[0] != w[1])
    }

    #[test]
    fn every_template_is_valid() {
        for id in BUILTIN_IDS {
            let m = builtin(id).unwrap();
            let m = TriMesh::new(m.positions, m.triangles).expect(id);
            let nv = m.vertex_count();
            assert!((2000..=6000).contains(&nv), "{id}: {nv} vertices");
            assert_eq!(m.validate_geometry(), Ok(vec![]), "{id}");
            assert_eq!(weld(&m.positions).positions.len(), nv, "{id}: duplicates");
            assert!(consistently_oriented(&m.triangles), "{id}");
            let top = Topology::build(&m);
            assert_eq!(top.component_count(), 1, "{id}");
            assert!(top.unreferenced().is_empty(), "{id}");
            assert_eq!(top.non_manifold_edges(), 0, "{id}");
            let closed = id != "plane";
            assert_eq!(top.is_closed(), closed, "{id}");
            let (loops, chi) = match id {
                "plane" => (1, 1),
                "torus" => (0, 0),
                _ => (0, 2),
            };
            assert_eq!(top.boundary_loops().len(), loops, "{id}");
            assert_eq!(top.euler_characteristic(), chi, "{id}");
            if closed {
                assert!(m.signed_volume() > 0.0, "{id}");
            }
            assert!(description(id).is_some());
            // Deterministic.
            assert_eq!(builtin(id), Some(m), "{id}");
        }
        assert_eq!(builtin("cube"), None);
        assert_eq!(description("cube"), None);
    }

    #[test]
    fn shapes_and_outward_faces() {
        let bar = builtin("bar").unwrap();
        assert_eq!(bar.bbox(), ([-0.1, 0.0, -0.1], [0.1, 1.0, 0.1]));
        let vol = bar.signed_volume();
        assert!((vol - 0.04).abs() < 1e-12, "bar volume {vol}");

        let s = builtin("sphere").unwrap();
        assert_eq!(s.vertex_count(), 2562);
        assert!(s
            .positions
            .iter()
            .all(|p| ((p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt() - 0.5).abs() < 1e-12));
        let exact = 4.0 / 3.0 * PI * 0.125;
        assert!((s.signed_volume() / exact - 1.0).abs() < 0.01);

        let c = builtin("cylinder").unwrap();
        let exact = PI * 0.25 * 0.25;
        assert!((c.signed_volume() / exact - 1.0).abs() < 0.01);

        let t = builtin("torus").unwrap();
        let exact = 2.0 * PI * PI * 0.4 * 0.15 * 0.15;
        assert!((t.signed_volume() / exact - 1.0).abs() < 0.01);

        let p = builtin("plane").unwrap();
        assert!(face_normals(&p.positions, &p.triangles)
            .iter()
            .all(|n| (n[1] - 1.0).abs() < 1e-12));
        assert!((p.area() - 1.0).abs() < 1e-12);

        // Convex shapes: every face normal points away from the centre.
        for (m, centre) in [
            (&bar, [0.0, 0.5, 0.0]),
            (&s, [0.0; 3]),
            (&c, [0.0, 0.5, 0.0]),
        ] {
            for (f, n) in face_normals(&m.positions, &m.triangles).iter().enumerate() {
                let p = m.positions[m.triangles[f][0] as usize];
                let d: f64 = (0..3).map(|k| n[k] * (p[k] - centre[k])).sum();
                assert!(d > 0.0);
            }
        }
    }

    #[test]
    fn cylinder_caps_are_well_shaped() {
        let c = builtin("cylinder").unwrap();
        let mut min_angle = f64::MAX;
        for t in &c.triangles {
            for k in 0..3 {
                let p = c.positions[t[k] as usize];
                let a = c.positions[t[(k + 1) % 3] as usize];
                let b = c.positions[t[(k + 2) % 3] as usize];
                let u: Vec<f64> = (0..3).map(|i| a[i] - p[i]).collect();
                let v: Vec<f64> = (0..3).map(|i| b[i] - p[i]).collect();
                let dot: f64 = (0..3).map(|i| u[i] * v[i]).sum();
                let nu = u.iter().map(|x| x * x).sum::<f64>().sqrt();
                let nv = v.iter().map(|x| x * x).sum::<f64>().sqrt();
                min_angle = min_angle.min((dot / (nu * nv)).acos().to_degrees());
            }
        }
        assert!(min_angle > 20.0, "min angle {min_angle}");
    }
}
