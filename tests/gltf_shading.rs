//! Authored shading survives deformation (docs/http.md "The same asset
//! back"): at zero displacement NORMAL and TANGENT come back bit for bit;
//! under a rigid motion they turn with it (through node transforms, keeping
//! the tangent's handedness); an asset without NORMAL gets none; no export
//! leaves an accessor unreferenced or adds one at rest.

use std::collections::BTreeSet;

use deformd::mesh::io::{Asset, ExportFormat, Format};
use nalgebra::{Matrix3, Rotation3, Vector3};
use serde_json::Value;

mod assets;
use assets::authored::{authored_assets, parse_gltf, HARD_EDGE_NODE};

/// What one exported primitive stores (local space).
struct Stored {
    json: Value,
    positions: Vec<[f32; 3]>,
    normals: Option<Vec<[f32; 3]>>,
    tangents: Option<Vec<[f32; 4]>>,
}

fn read(bytes: &[u8]) -> Stored {
    let (doc, json, buffers) = parse_gltf(bytes);
    let prim = doc.meshes().next().unwrap().primitives().next().unwrap();
    let r = prim.reader(|b| Some(&buffers[b.index()][..]));
    Stored {
        json,
        positions: r.read_positions().unwrap().collect(),
        normals: r.read_normals().map(|i| i.collect()),
        tangents: r.read_tangents().map(|i| i.collect()),
    }
}

fn import(bytes: &[u8]) -> Asset {
    Asset::import(bytes, Format::Gltf, 10_000).unwrap()
}

/// Accessor indices referenced by primitives (attributes, indices).
fn referenced_accessors(json: &Value) -> BTreeSet<u64> {
    let mut out = BTreeSet::new();
    for m in json["meshes"].as_array().unwrap() {
        for p in m["primitives"].as_array().unwrap() {
            out.extend(
                p["attributes"]
                    .as_object()
                    .unwrap()
                    .values()
                    .filter_map(Value::as_u64),
            );
            out.extend(p["indices"].as_u64());
        }
    }
    out
}

fn accessor_count(json: &Value) -> usize {
    json["accessors"].as_array().unwrap().len()
}

#[test]
fn zero_displacement_keeps_every_stored_frame_exactly() {
    for (name, bytes) in authored_assets() {
        let input = read(&bytes);
        let a = import(&bytes);
        for e in [ExportFormat::Gltf, ExportFormat::Glb] {
            let out = read(&a.export_rest(e).unwrap());
            assert_eq!(out.positions, input.positions, "{name} {e:?}: POSITION");
            assert_eq!(out.normals, input.normals, "{name} {e:?}: NORMAL");
            assert_eq!(out.tangents, input.tangents, "{name} {e:?}: TANGENT");
            assert_eq!(
                accessor_count(&out.json),
                accessor_count(&input.json),
                "{name}: accessors"
            );
            assert_eq!(
                out.json["meshes"], input.json["meshes"],
                "{name}: primitives re-pointed"
            );
        }
    }
}

/// `positions` moved by the rigid motion `x -> r x + (0.3, -0.2, 0.5)`.
fn rigid(positions: &[[f64; 3]], r: &Matrix3<f64>) -> Vec<[f64; 3]> {
    positions
        .iter()
        .map(|p| {
            let v = r * Vector3::new(p[0], p[1], p[2]) + Vector3::new(0.3, -0.2, 0.5);
            [v[0], v[1], v[2]]
        })
        .collect()
}

/// The linear part of [`HARD_EDGE_NODE`].
fn node_linear() -> Matrix3<f64> {
    let m = HARD_EDGE_NODE.map(f64::from);
    Matrix3::new(m[0], m[4], m[8], m[1], m[5], m[9], m[2], m[6], m[10])
}

fn v3(a: [f32; 3]) -> Vector3<f64> {
    Vector3::new(a[0].into(), a[1].into(), a[2].into())
}

#[test]
fn a_rigid_motion_turns_authored_normals_and_tangents_with_it() {
    let r = *Rotation3::from_euler_angles(0.4, -0.7, 1.2).matrix();
    for (name, bytes) in authored_assets() {
        let input = read(&bytes);
        let a = import(&bytes);
        // Local -> world for normals: the inverse transpose of the node's
        // linear part L; for tangents L itself.
        let l = if name == "hard-edge-cube" {
            node_linear()
        } else {
            Matrix3::identity()
        };
        let normal_to_world = l.try_inverse().unwrap().transpose();
        for e in [ExportFormat::Gltf, ExportFormat::Glb] {
            let out = read(&a.export(&rigid(&a.mesh().positions, &r), e).unwrap());
            match (&input.normals, &out.normals) {
                (None, None) => {}
                (Some(ni), Some(no)) => {
                    for (k, (x, y)) in ni.iter().zip(no).enumerate() {
                        let want = (r * normal_to_world * v3(*x)).normalize();
                        let got = (normal_to_world * v3(*y)).normalize();
                        assert!(
                            (want - got).norm() < 1e-5,
                            "{name} normal {k}: {want} vs {got}"
                        );
                        let len = v3(*y).norm();
                        assert!((len - 1.0).abs() < 1e-6, "{name}: stored normal {k} unit");
                    }
                }
                (i, o) => panic!("{name}: NORMAL {} in, {} out", i.is_some(), o.is_some()),
            }
            if let (Some(ti), Some(to)) = (&input.tangents, &out.tangents) {
                for (k, (x, y)) in ti.iter().zip(to).enumerate() {
                    let want = (r * l * v3([x[0], x[1], x[2]])).normalize();
                    let got = (l * v3([y[0], y[1], y[2]])).normalize();
                    assert!((want - got).norm() < 1e-5, "{name} tangent {k}");
                    assert_eq!(y[3], x[3], "{name}: handedness of tangent {k}");
                }
            } else {
                assert_eq!(
                    input.tangents.is_some(),
                    out.tangents.is_some(),
                    "{name}: TANGENT"
                );
            }
            // Moved in place: no new accessor, every accessor still used.
            assert_eq!(
                accessor_count(&out.json),
                accessor_count(&input.json),
                "{name}"
            );
            assert_eq!(
                referenced_accessors(&out.json).len(),
                accessor_count(&out.json),
                "{name}: unreferenced accessor"
            );
        }
    }
}

#[test]
fn an_asset_without_normals_gets_none_and_hard_edges_stay_hard() {
    let assets = authored_assets();
    let (_, flat) = assets.iter().find(|(n, _)| *n == "flat-cube").unwrap();
    let a = import(flat);
    // Squash the cube: no rigid motion, so every vertex turns by its own fit.
    let squashed: Vec<[f64; 3]> = a
        .mesh()
        .positions
        .iter()
        .map(|p| [p[0] * 1.5, p[1], p[2] * (1.0 + 0.3 * p[1])])
        .collect();
    for e in [ExportFormat::Gltf, ExportFormat::Glb] {
        let out = read(&a.export(&squashed, e).unwrap());
        assert!(out.normals.is_none(), "NORMAL added to a flat-shaded asset");
        assert!(out.json["meshes"][0]["primitives"][0]["attributes"]
            .get("NORMAL")
            .is_none());
    }

    // The hard-edge cube deformed: the 3 corners welded into one vertex
    // carry 3 different stored normals, turned by one rotation, so they stay
    // as far apart as they were (90 degrees, 180 for the flipped face).
    let (_, hard) = assets.iter().find(|(n, _)| *n == "hard-edge-cube").unwrap();
    let input = read(hard);
    let a = import(hard);
    let bent: Vec<[f64; 3]> = a
        .mesh()
        .positions
        .iter()
        .map(|p| [p[0] + 0.2 * p[2] * p[2], p[1], p[2]])
        .collect();
    let out = read(&a.export(&bent, ExportFormat::Glb).unwrap());
    let (ni, no) = (input.normals.unwrap(), out.normals.unwrap());
    // Angles are kept in world space (the node scales x by 2).
    let l = node_linear();
    let world = |n: [f32; 3]| (l.try_inverse().unwrap().transpose() * v3(n)).normalize();
    for i in 0..24 {
        for j in 0..24 {
            if input.positions[i] == input.positions[j] {
                let before = world(ni[i]).dot(&world(ni[j]));
                let after = world(no[i]).dot(&world(no[j]));
                assert!(
                    (before - after).abs() < 1e-5,
                    "corner {i}/{j}: {before} -> {after}"
                );
            }
        }
    }
    for n in &no {
        assert!(n.iter().all(|c| c.is_finite()) && (v3(*n).norm() - 1.0).abs() < 1e-6);
    }
}

#[test]
fn vertices_whose_neighbourhood_did_not_move_keep_their_stored_values() {
    let assets = authored_assets();
    let (_, grid) = assets
        .iter()
        .find(|(n, _)| *n == "normal-mapped-grid")
        .unwrap();
    let input = read(grid);
    let a = import(grid);
    // Lift one corner vertex only (grid vertex 0 is welded vertex 0).
    let mut moved = a.mesh().positions.clone();
    moved[0][2] += 0.25;
    let out = read(&a.export(&moved, ExportFormat::Gltf).unwrap());
    let (ni, no) = (input.normals.unwrap(), out.normals.unwrap());
    let (ti, to) = (input.tangents.unwrap(), out.tangents.unwrap());
    // Grid vertices 0, 1, 5, 6 touch vertex 0; the rest are two rings away.
    for k in 0..25 {
        let near = [0, 1, 5, 6].contains(&k);
        assert_eq!(no[k] == ni[k], !near, "normal {k}");
        assert_eq!(to[k] == ti[k], !near, "tangent {k}");
        assert_eq!(to[k][3], ti[k][3]);
    }
    assert_ne!(out.positions[0], input.positions[0]);
    assert_eq!(out.positions[1..], input.positions[1..]);
}
