//! Integration tests of the mesh core on the shared test meshes: OBJ parsing,
//! topology figures against tests/data/meshes/SOURCES.md, index preservation
//! through welding, malformed-file errors, and OBJ/OFF round trips.

use std::time::Instant;

use deformd::mesh::io::obj::read_obj;
use deformd::mesh::io::off::read_off;
use deformd::mesh::io::{ImportError, Surface};
use deformd::mesh::templates::{builtin, BUILTIN_IDS};
use deformd::mesh::{weld, Topology, TriMesh};

mod common;

fn mesh_path(name: &str) -> std::path::PathBuf {
    common::data_path(&format!("meshes/{name}"))
}

/// Figures from tests/data/meshes/SOURCES.md.
struct Expected {
    file: &'static str,
    v: usize,
    f: usize,
    edges: usize,
    components: usize,
    boundary_edges: usize,
    boundary_loops: usize,
}

const EXPECTED: [Expected; 6] = [
    Expected {
        file: "bar.obj",
        v: 1410,
        f: 2816,
        edges: 4224,
        components: 1,
        boundary_edges: 0,
        boundary_loops: 0,
    },
    Expected {
        file: "knight.obj",
        v: 502,
        f: 1000,
        edges: 1500,
        components: 1,
        boundary_edges: 0,
        boundary_loops: 0,
    },
    Expected {
        file: "spot.obj",
        v: 2930,
        f: 5856,
        edges: 8784,
        components: 1,
        boundary_edges: 0,
        boundary_loops: 0,
    },
    Expected {
        file: "bunny.obj",
        v: 34834,
        f: 69451,
        edges: 104288,
        components: 1,
        boundary_edges: 223,
        boundary_loops: 5,
    },
    Expected {
        file: "armadillo.obj",
        v: 43243,
        f: 86482,
        edges: 129723,
        components: 1,
        boundary_edges: 0,
        boundary_loops: 0,
    },
    Expected {
        file: "armadillo_loop1.obj",
        v: 172966,
        f: 345928,
        edges: 518892,
        components: 1,
        boundary_edges: 0,
        boundary_loops: 0,
    },
];

fn consistently_oriented(t: &[[u32; 3]]) -> bool {
    let mut d: Vec<u64> = t
        .iter()
        .flat_map(|f| [(f[0], f[1]), (f[1], f[2]), (f[2], f[0])])
        .map(|(a, b)| ((a as u64) << 32) | b as u64)
        .collect();
    d.sort_unstable();
    d.windows(2).all(|w| w[0] != w[1])
}

fn check(e: &Expected) {
    let path = mesh_path(e.file);
    let bytes = std::fs::read(&path).unwrap_or_else(|err| panic!("{}: {err}", path.display()));
    let t0 = Instant::now();
    let s = read_obj(&bytes).expect(e.file);
    let parse = t0.elapsed();
    assert_eq!(s.positions.len(), e.v, "{}", e.file);
    assert_eq!(s.triangles.len(), e.f, "{}", e.file);
    assert!(s.texcoords.is_empty() && s.triangle_texcoords.is_none());

    // No duplicate positions: welding keeps every index.
    let w = weld(&s.positions);
    assert!(
        w.original_to_welded
            .iter()
            .enumerate()
            .all(|(i, &j)| i as u32 == j),
        "{}",
        e.file
    );

    let t1 = Instant::now();
    let mesh = TriMesh::new(s.positions, s.triangles).expect(e.file);
    let top = Topology::build(&mesh);
    let build = t1.elapsed();
    assert_eq!(top.edges().len(), e.edges, "{}", e.file);
    assert_eq!(top.component_count(), e.components, "{}", e.file);
    assert_eq!(top.boundary_edge_count(), e.boundary_edges, "{}", e.file);
    assert_eq!(top.boundary_loops().len(), e.boundary_loops, "{}", e.file);
    assert_eq!(
        top.boundary_loops().iter().map(Vec::len).sum::<usize>(),
        e.boundary_edges,
        "{}",
        e.file
    );
    assert_eq!(top.non_manifold_edges(), 0, "{}", e.file);
    assert!(top.unreferenced().is_empty(), "{}", e.file);
    assert_eq!(top.is_closed(), e.boundary_edges == 0, "{}", e.file);
    // Genus 0: χ = 2 − #loops.
    assert_eq!(
        top.euler_characteristic(),
        2 - e.boundary_loops as i64,
        "{}",
        e.file
    );
    // Degrees sum to twice the edges; vertex-face lists to three per face.
    let nv = mesh.vertex_count();
    assert_eq!((0..nv).map(|v| top.degree(v)).sum::<usize>(), 2 * e.edges);
    assert_eq!(
        (0..nv).map(|v| top.faces_of(v).len()).sum::<usize>(),
        3 * e.f
    );
    assert_eq!(mesh.validate_geometry(), Ok(vec![]), "{}", e.file);
    assert!(consistently_oriented(&mesh.triangles), "{}", e.file);
    if top.is_closed() {
        assert!(mesh.signed_volume() > 0.0, "{}", e.file);
    }
    eprintln!(
        "{}: parse {:.1} ms, topology {:.1} ms",
        e.file,
        parse.as_secs_f64() * 1e3,
        build.as_secs_f64() * 1e3
    );
}

#[test]
fn small_meshes_match_sources() {
    for e in &EXPECTED[..3] {
        check(e);
    }
}

#[test]
fn bunny_matches_sources() {
    check(&EXPECTED[3]);
}

#[test]
fn armadillo_matches_sources() {
    check(&EXPECTED[4]);
}

/// The one mesh that is not committed (15 MB).
#[test]
#[ignore = "needs tests/data/meshes/armadillo_loop1.obj: bash tests/data/make_armadillo_loop1.sh"]
fn armadillo_loop1_matches_sources() {
    check(&EXPECTED[5]);
}

#[test]
fn bunny_boundary_loops_follow_face_orientation() {
    let s = read_obj(&std::fs::read(mesh_path("bunny.obj")).unwrap()).unwrap();
    let mut directed: Vec<(u32, u32)> = s
        .triangles
        .iter()
        .flat_map(|f| [(f[0], f[1]), (f[1], f[2]), (f[2], f[0])])
        .collect();
    directed.sort_unstable();
    let mesh = TriMesh::new(s.positions, s.triangles).unwrap();
    let top = Topology::build(&mesh);
    for lp in top.boundary_loops() {
        assert!(lp.len() >= 3);
        for k in 0..lp.len() {
            let (a, b) = (lp[k], lp[(k + 1) % lp.len()]);
            assert!(directed.binary_search(&(a, b)).is_ok());
            assert!(directed.binary_search(&(b, a)).is_err());
        }
    }
}

fn syntax_line(r: Result<Surface, ImportError>) -> (&'static str, usize) {
    match r {
        Err(ImportError::Syntax { format, line, .. }) => (format, line),
        other => panic!("expected a syntax error, got {other:?}"),
    }
}

#[test]
fn malformed_obj_reports_the_line() {
    let ok = "v 0 0 0\nv 1 0 0\nv 0 1 0\n";
    assert_eq!(
        syntax_line(read_obj(format!("{ok}f 1 2 9\n").as_bytes())),
        ("OBJ", 4)
    );
    assert_eq!(
        syntax_line(read_obj(format!("{ok}\n\nv 1 2 abc\n").as_bytes())),
        ("OBJ", 6)
    );
    assert_eq!(
        syntax_line(read_obj(format!("{ok}f 1 2\n").as_bytes())),
        ("OBJ", 4)
    );
    assert_eq!(
        syntax_line(read_obj(format!("{ok}f 1 -5 2\n").as_bytes())),
        ("OBJ", 4)
    );
    let e = read_obj(format!("{ok}v 1e999 0 0\nf 1 2 3\n").as_bytes()).unwrap_err();
    assert!(e.to_string().contains("line 4"), "{e}");
    assert_eq!(read_obj(ok.as_bytes()), Err(ImportError::NoTriangles));
}

#[test]
fn malformed_off_reports_the_line() {
    let head = "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n";
    assert_eq!(
        syntax_line(read_off(format!("{head}3 0 1 3\n").as_bytes())),
        ("OFF", 6)
    );
    assert_eq!(
        syntax_line(read_off(b"OFF\n3 1 0\n0 0 0\n1 0 inf\n0 1 0\n3 0 1 2\n")),
        ("OFF", 4)
    );
    assert_eq!(
        syntax_line(read_off(b"OFF\n3 1 0\n0 0 0\n1 0 0\n")),
        ("OFF", 5)
    );
    assert_eq!(
        syntax_line(read_off(format!("{head}2 0 1\n").as_bytes())),
        ("OFF", 6)
    );
    let e = read_off(b"OFF\n3 1\n0 0 0\n1 0 0\n0 1 0\n3 0 1 -1\n").unwrap_err();
    assert!(e.to_string().contains("line 6"), "{e}");
}

#[test]
fn off_cube_round_trip() {
    let p: Vec<[f64; 3]> = (0..8)
        .map(|i| {
            [
                (i & 1) as f64,
                ((i >> 1) & 1) as f64,
                ((i >> 2) & 1) as f64 * 0.1,
            ]
        })
        .collect();
    let quads = [
        [0u32, 2, 3, 1],
        [4, 5, 7, 6],
        [0, 1, 5, 4],
        [2, 6, 7, 3],
        [0, 4, 6, 2],
        [1, 3, 7, 5],
    ];
    let mut off = format!("OFF\n# cube\n{} {} 12\n", p.len(), quads.len());
    for v in &p {
        off += &format!("{} {} {}\n", v[0], v[1], v[2]);
    }
    for q in &quads {
        off += &format!("4 {} {} {} {}\n", q[0], q[1], q[2], q[3]);
    }
    let s = read_off(off.as_bytes()).unwrap();
    assert_eq!(s.positions, p);
    assert_eq!(s.triangles.len(), 12);
    let mesh = TriMesh::new(s.positions, s.triangles).unwrap();
    let top = Topology::build(&mesh);
    assert!(top.is_closed());
    assert_eq!(top.euler_characteristic(), 2);
    assert!((mesh.signed_volume() - 0.1).abs() < 1e-15);
}

#[test]
fn templates_round_trip_through_obj_and_off() {
    for id in BUILTIN_IDS {
        let m = builtin(id).unwrap();
        let mut obj = String::new();
        let mut off = format!("OFF\n{} {} 0\n", m.positions.len(), m.triangles.len());
        for p in &m.positions {
            obj += &format!("v {:?} {:?} {:?}\n", p[0], p[1], p[2]);
            off += &format!("{:?} {:?} {:?}\n", p[0], p[1], p[2]);
        }
        for t in &m.triangles {
            obj += &format!("f {} {} {}\n", t[0] + 1, t[1] + 1, t[2] + 1);
            off += &format!("3 {} {} {}\n", t[0], t[1], t[2]);
        }
        for s in [
            read_obj(obj.as_bytes()).unwrap(),
            read_off(off.as_bytes()).unwrap(),
        ] {
            assert_eq!(s.positions, m.positions, "{id}");
            assert_eq!(s.triangles, m.triangles, "{id}");
        }
    }
}

#[test]
fn normals_of_large_mesh_are_unit_and_finite() {
    use deformd::mesh::normals::{vertex_normals, vertex_normals_into};
    let s = read_obj(&std::fs::read(mesh_path("armadillo.obj")).unwrap()).unwrap();
    let t0 = Instant::now();
    let n = vertex_normals(&s.positions, &s.triangles);
    let first = t0.elapsed();
    let mut buf = Vec::new();
    let t1 = Instant::now();
    vertex_normals_into(&s.positions, &s.triangles, &mut buf);
    vertex_normals_into(&s.positions, &s.triangles, &mut buf);
    let reuse = t1.elapsed() / 2;
    assert_eq!(n, buf);
    assert_eq!(n.len(), s.positions.len());
    for v in &n {
        let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        assert!((l - 1.0).abs() < 1e-12);
    }
    // Outward on average: the vertex normals point away from the centroid for
    // most vertices of this (star-shaped enough) closed scan.
    let c = s
        .positions
        .iter()
        .fold([0.0; 3], |a, p| [a[0] + p[0], a[1] + p[1], a[2] + p[2]]);
    let c = c.map(|x| x / s.positions.len() as f64);
    let outward = s
        .positions
        .iter()
        .zip(&n)
        .filter(|(p, v)| (0..3).map(|k| (p[k] - c[k]) * v[k]).sum::<f64>() > 0.0)
        .count();
    assert!(outward * 10 > s.positions.len() * 7, "{outward}");
    eprintln!(
        "vertex normals, {} V: {:.1} ms (reused buffer {:.1} ms)",
        n.len(),
        first.as_secs_f64() * 1e3,
        reuse.as_secs_f64() * 1e3
    );
}
