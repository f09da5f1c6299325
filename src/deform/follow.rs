//! Parts that nothing holds follow the deformation around them
//! (docs/algorithms.md §1.5).
//!
//! A connected component with no anchor, handle, projected point or vertex
//! outside the ROI is eliminated at rest in the system (it would make it
//! singular, §1.4). After the solve, [`Followers::apply`] moves it rigidly with
//! the held geometry nearest to it: the least-squares rigid motion (Kabsch;
//! Umeyama 1991, Horn 1987) that takes the rest positions of its
//! [`NEIGHBOURS`] nearest held vertices to their deformed positions, applied to
//! its rest positions.
//!
//! The neighbour sets depend only on the rest mesh and on which components are
//! free, so [`Followers::build`] computes them once (a k-d tree over the held
//! vertices, queried from every vertex of each free part) and a `Deformer`
//! keeps them while the free set stays the same; a solve then costs
//! O(#neighbours + #part vertices) per free part.

use std::num::NonZero;

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::{Matrix3, Vector3};

use crate::mesh::rotation::best_rotation;
use crate::mesh::{Connectivity, Topology};

/// Held vertices each free part follows.
pub const NEIGHBOURS: usize = 32;

/// Below this ratio of the second to the first principal spread, a point set
/// is taken as collinear: the rotation about its line is not determined and
/// the part follows the mean translation instead.
const COLLINEAR: f64 = 1e-3;

/// One free component and the held vertices it follows.
#[derive(Debug, Clone)]
struct Part {
    /// Its vertices, sorted.
    vertices: Vec<usize>,
    /// The held vertices nearest to it at rest, sorted.
    neighbours: Vec<usize>,
    /// Mean rest position of `neighbours`.
    rest_mean: Vector3<f64>,
    /// Whether the rest neighbours determine a rotation (not collinear).
    rotates: bool,
}

/// The free parts of one layout and what each follows.
#[derive(Debug, Clone)]
pub struct Followers {
    /// The free components this was built for, sorted (the cache key).
    components: Vec<usize>,
    parts: Vec<Part>,
}

impl Followers {
    /// Heap bytes of the neighbour sets.
    pub fn heap_bytes(&self) -> usize {
        use super::footprint::Footprint;
        self.components.heap_bytes()
            + self
                .parts
                .iter()
                .map(|p| {
                    std::mem::size_of::<Part>()
                        + p.vertices.heap_bytes()
                        + p.neighbours.heap_bytes()
                })
                .sum::<usize>()
    }

    /// Neighbour sets for the sorted free `components` of a mesh with `rest`
    /// positions and `topology`: per component, the [`NEIGHBOURS`] held
    /// vertices (those in any other component) of least distance to it at
    /// rest, `d(h, C) = min_{c ∈ C} |h − c|` (fewer when fewer are held).
    ///
    /// Those are among the union over `c ∈ C` of the `NEIGHBOURS` nearest
    /// held vertices of `c` (if `h` is among the nearest to `C`, realised at
    /// `c*`, any held vertex nearer to `c*` is nearer to `C` too), so one
    /// k-d tree query per vertex of `C` finds them exactly.
    pub fn build(
        rest: &[[f64; 3]],
        topology: &Topology,
        parts: Connectivity,
        components: &[usize],
    ) -> Followers {
        let mut is_free = vec![false; topology.part_count(parts)];
        for &k in components {
            if let Some(f) = is_free.get_mut(k) {
                *f = true;
            }
        }
        let mut slot = vec![usize::MAX; topology.part_count(parts)];
        for (i, &k) in components.iter().enumerate() {
            if k < slot.len() {
                slot[k] = i;
            }
        }
        let mut vertices = vec![Vec::new(); components.len()];
        let mut held = Vec::new();
        for v in 0..rest.len() {
            match topology.part_of(parts, v) {
                Some(k) if is_free[k] => vertices[slot[k]].push(v),
                Some(_) => held.push(v),
                None => {}
            }
        }
        let held_points: Vec<[f64; 3]> = held.iter().map(|&v| rest[v]).collect();
        let tree = NonZero::new(held.len().min(NEIGHBOURS)).and_then(|k| {
            ImmutableKdTree::<f64, 3>::new_from_slice(&held_points)
                .ok()
                .map(|t| (t, k))
        });
        // Least squared distance to the current part per held vertex found
        // (+∞ otherwise), and the ones found.
        let mut best = vec![f64::INFINITY; held.len()];
        let mut found = Vec::new();
        let parts = vertices
            .into_iter()
            .map(|vertices| {
                let neighbours = match &tree {
                    Some((tree, k)) => {
                        for &c in &vertices {
                            let near = tree
                                .query(&rest[c])
                                .nearest_n::<SquaredEuclidean<f64>>(*k)
                                .execute();
                            for r in near {
                                let i = r.item as usize;
                                if best[i] == f64::INFINITY {
                                    found.push(i);
                                }
                                best[i] = best[i].min(r.distance);
                            }
                        }
                        let mut ranked: Vec<(f64, usize)> = found
                            .drain(..)
                            .map(|i| (std::mem::replace(&mut best[i], f64::INFINITY), held[i]))
                            .collect();
                        ranked.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
                        let mut n: Vec<usize> =
                            ranked.into_iter().take(k.get()).map(|(_, v)| v).collect();
                        n.sort_unstable();
                        n.dedup();
                        n
                    }
                    None => Vec::new(),
                };
                let points: Vec<Vector3<f64>> =
                    neighbours.iter().map(|&v| Vector3::from(rest[v])).collect();
                let rest_mean = mean(&points);
                Part {
                    rotates: spans_a_plane(&points, &rest_mean),
                    vertices,
                    neighbours,
                    rest_mean,
                }
            })
            .collect();
        Followers {
            components: components.to_vec(),
            parts,
        }
    }

    /// Whether this was built for the sorted free `components`.
    pub fn fits(&self, components: &[usize]) -> bool {
        self.components == components
    }

    /// The held vertices free component `components[i]` follows, sorted.
    pub fn neighbours(&self, i: usize) -> &[usize] {
        self.parts.get(i).map_or(&[], |p| &p.neighbours)
    }

    /// Place every free part of `positions` (#V by 3, solved with the parts
    /// at rest): the rigid motion `x ↦ R (x − n̄) + n̄'` that best takes its
    /// neighbours' `rest` positions (mean `n̄`) to their solved ones (mean
    /// `n̄'`), `R` maximising `tr(R S)` over proper rotations for
    /// `S = Σ (n_j − n̄)(n'_j − n̄')ᵀ` (Kabsch / Umeyama 1991 eq. 40 without
    /// scale, with the reflection guard of [`best_rotation`]), applied to the
    /// part's rest positions. When the neighbours are collinear at rest or
    /// solved (the rotation about their line is not determined), the part
    /// moves by the mean translation `n̄' − n̄`; a part with no neighbour
    /// stays at rest.
    pub fn apply(&self, rest: &[[f64; 3]], positions: &mut [[f64; 3]]) {
        for part in &self.parts {
            if part.neighbours.is_empty()
                || part
                    .vertices
                    .iter()
                    .chain(&part.neighbours)
                    .any(|&v| v >= rest.len() || v >= positions.len())
            {
                continue;
            }
            let solved: Vec<Vector3<f64>> = part
                .neighbours
                .iter()
                .map(|&v| Vector3::from(positions[v]))
                .collect();
            let solved_mean = mean(&solved);
            let rotation = if part.rotates && spans_a_plane(&solved, &solved_mean) {
                let mut s = Matrix3::zeros();
                for (&v, q) in part.neighbours.iter().zip(&solved) {
                    s += (Vector3::from(rest[v]) - part.rest_mean) * (q - solved_mean).transpose();
                }
                best_rotation(&s)
            } else {
                Matrix3::identity()
            };
            for &v in &part.vertices {
                let x = rotation * (Vector3::from(rest[v]) - part.rest_mean) + solved_mean;
                positions[v] = [x.x, x.y, x.z];
            }
        }
    }
}

fn mean(points: &[Vector3<f64>]) -> Vector3<f64> {
    if points.is_empty() {
        return Vector3::zeros();
    }
    points.iter().sum::<Vector3<f64>>() / points.len() as f64
}

/// Whether the centred `points` span at least a plane: the second principal
/// spread is more than [`COLLINEAR`] times the first.
fn spans_a_plane(points: &[Vector3<f64>], mean: &Vector3<f64>) -> bool {
    if points.len() < 3 {
        return false;
    }
    let mut c = Matrix3::zeros();
    for p in points {
        let e = p - mean;
        c += e * e.transpose();
    }
    if !c.iter().all(|x| x.is_finite()) {
        return false;
    }
    let mut ev: Vec<f64> = c.symmetric_eigenvalues().iter().copied().collect();
    ev.sort_unstable_by(|a, b| b.total_cmp(a));
    // Eigenvalues of the scatter are squared spreads.
    ev[0] > 0.0 && ev[1] > COLLINEAR * COLLINEAR * ev[0]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::TriMesh;
    use nalgebra::Rotation3;

    /// A fan of `n` triangles around `(cx, cy, cz)` in the z = cz plane,
    /// appended to `p` and `t`.
    fn fan(p: &mut Vec<[f64; 3]>, t: &mut Vec<[u32; 3]>, c: [f64; 3], r: f64, n: usize) {
        let o = p.len() as u32;
        p.push(c);
        for i in 0..n {
            let a = std::f64::consts::TAU * i as f64 / n as f64;
            p.push([
                c[0] + r * a.cos(),
                c[1] + r * a.sin(),
                c[2] + 0.1 * r * a.sin(),
            ]);
        }
        for i in 0..n as u32 {
            t.push([o, o + 1 + i, o + 1 + (i + 1) % n as u32]);
        }
    }

    /// Three fans: two held (0, 2) and a free one (1) near the first.
    fn three_fans() -> (TriMesh, Topology) {
        let (mut p, mut t) = (Vec::new(), Vec::new());
        fan(&mut p, &mut t, [0.0, 0.0, 0.0], 1.0, 40);
        fan(&mut p, &mut t, [0.0, 0.0, 0.5], 0.3, 6);
        fan(&mut p, &mut t, [10.0, 0.0, 0.0], 1.0, 40);
        let m = TriMesh::new(p, t).unwrap();
        let topo = Topology::build(&m);
        (m, topo)
    }

    #[test]
    fn neighbours_are_the_nearest_held_vertices_by_brute_force() {
        let (m, topo) = three_fans();
        assert_eq!(topo.component_count(), 3);
        let f = Followers::build(&m.positions, &topo, Connectivity::Vertex, &[1]);
        let part: Vec<usize> = (0..m.positions.len())
            .filter(|&v| topo.component_of(v) == Some(1))
            .collect();
        let dist = |h: usize| {
            part.iter()
                .map(|&c| (Vector3::from(m.positions[h]) - Vector3::from(m.positions[c])).norm())
                .fold(f64::INFINITY, f64::min)
        };
        let mut held: Vec<usize> = (0..m.positions.len())
            .filter(|&v| topo.component_of(v) != Some(1))
            .collect();
        held.sort_by(|&a, &b| dist(a).total_cmp(&dist(b)).then(a.cmp(&b)));
        let mut expected = held[..NEIGHBOURS].to_vec();
        expected.sort_unstable();
        assert_eq!(f.neighbours(0), expected.as_slice());
        assert!(f.fits(&[1]) && !f.fits(&[1, 2]));
    }

    #[test]
    fn a_rigid_motion_of_the_neighbours_moves_the_part_with_them() {
        let (m, topo) = three_fans();
        let f = Followers::build(&m.positions, &topo, Connectivity::Vertex, &[1]);
        let r = Rotation3::from_euler_angles(0.4, -0.3, 1.2).into_inner();
        let t = Vector3::new(0.5, -2.0, 3.0);
        let moved = |p: [f64; 3]| {
            let x = r * Vector3::from(p) + t;
            [x.x, x.y, x.z]
        };
        // Everything moves rigidly but the free part, which is at rest.
        let mut x: Vec<[f64; 3]> = m
            .positions
            .iter()
            .enumerate()
            .map(|(v, &p)| {
                if topo.component_of(v) == Some(1) {
                    p
                } else {
                    moved(p)
                }
            })
            .collect();
        f.apply(&m.positions, &mut x);
        let e = x
            .iter()
            .zip(&m.positions)
            .map(|(a, &b)| (Vector3::from(*a) - Vector3::from(moved(b))).norm())
            .fold(0.0, f64::max);
        assert!(e < 1e-12, "{e}");
    }

    #[test]
    fn collinear_neighbours_give_the_mean_translation() {
        // A held sliver of two triangles along the x axis (its fourth vertex
        // 1e-9 off the line) and a small free triangle above it: its four
        // neighbours are collinear at rest.
        let mut p: Vec<[f64; 3]> = (0..3).map(|i| [i as f64, 0.0, 0.0]).collect();
        p.push([1.0, 1e-9, 0.0]);
        p.extend([[0.9, 0.0, 1.0], [1.1, 0.0, 1.0], [1.0, 0.1, 1.2]]);
        let t = vec![[0, 1, 3], [1, 2, 3], [4, 5, 6]];
        let m = TriMesh::new(p, t).unwrap();
        let topo = Topology::build(&m);
        let f = Followers::build(&m.positions, &topo, Connectivity::Vertex, &[1]);
        assert_eq!(f.neighbours(0), &[0, 1, 2, 3]);
        assert!(!f.parts[0].rotates);
        let mut x = m.positions.clone();
        // Shift the sliver and lift one vertex: a rotation about the line is
        // not determined by the rest neighbours, so the part only translates.
        let shift = [0.25, -0.5, 0.75];
        for (p, q) in x.iter_mut().zip(&m.positions).take(4) {
            *p = [q[0] + shift[0], q[1] + shift[1], q[2] + shift[2]];
        }
        x[3][2] += 0.3;
        f.apply(&m.positions, &mut x);
        let mean_shift = [shift[0], shift[1], shift[2] + 0.3 / 4.0];
        for (p, q) in x.iter().zip(&m.positions).skip(4) {
            for d in 0..3 {
                let want = q[d] + mean_shift[d];
                assert!((p[d] - want).abs() < 1e-12, "{d}: {p:?}");
            }
        }
    }

    #[test]
    fn a_part_with_nothing_held_stays_and_nan_never_appears_from_rest() {
        let (m, topo) = three_fans();
        let f = Followers::build(&m.positions, &topo, Connectivity::Vertex, &[0, 1, 2]);
        assert!(f.neighbours(0).is_empty());
        let mut x = m.positions.clone();
        f.apply(&m.positions, &mut x);
        assert_eq!(x, m.positions);
    }
}
