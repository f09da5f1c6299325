//! The "factorize once" bookkeeping every method shares: a [`FixedQuadratic`]
//! kept together with the [`LayoutKey`] it was prepared for, and the memory
//! limit later factorizations must respect.
//!
//! [`KeyedSystem::fits`] is the one place where a layout is compared with the
//! prepared system: a stamp check when the layout was resolved against this
//! factorization (`Deformer::layout` stamps it), otherwise one key comparison
//! (no allocation either way). When it does not fit, the method calls
//! [`KeyedSystem::rebuild`] with its own eliminated and soft unknowns (vertex
//! indices for n×n methods, `d·n + v` for the 3n×3n LSE system). A rebuild
//! whose eliminated set is unchanged only refactorizes numerically on the kept
//! symbolic analysis (soft weights live on the diagonal).
//!
//! With projection constraints (docs/algorithms.md §8.3) a per-coordinate
//! method is solved in the view's frame: the two in-view coordinates share
//! one system (the method's soft weights plus the projected points'), depth
//! gets a second on the same symbolic analysis (the method's soft weights
//! plus a gauge on one projected vertex of each component nothing else
//! holds, §5.5). [`KeyedSystem::solve`]
//! rotates the right-hand side, the known values and the targets into the
//! frame, solves both, and rotates back.

use faer::{Mat, MatMut, MatRef};

use crate::deform::constraints::{new_stamp, Layout, LayoutKey};
use crate::deform::solver::{FactorLayout, FixedQuadratic, SolverError, SparseMatrix};

/// Weight of the depth gauge, relative to the mean diagonal of the system.
/// The gauge holds one vertex per component that only projected points hold
/// ([`ProjectedLayout::gauge`](crate::deform::ProjectedLayout::gauge)), which
/// fixes the depth translation without biasing the shape, so it can be as
/// strong as an ordinary coupling and keep the system well conditioned.
pub const DEPTH_GAUGE: f64 = 1.0;

/// A factorized system, the key it answers for and its stamp.
#[derive(Debug)]
struct Prepared {
    key: LayoutKey,
    stamp: u64,
    /// One system; or, with a projection, the in-view and the depth system.
    systems: Vec<FixedQuadratic>,
    /// The vertices the depth system gauges (empty without a projection).
    gauge: Vec<usize>,
}

/// A prepared system and the layout key it answers for.
#[derive(Debug, Default)]
pub struct KeyedSystem {
    layout: FactorLayout,
    /// Largest factor (bytes of values) a rebuild may create.
    max_factor_bytes: Option<usize>,
    prepared: Option<Prepared>,
    analyses: usize,
    factorizations: usize,
}

impl KeyedSystem {
    /// A system whose factorizations use `layout` (see [`FactorLayout`]).
    pub fn new(layout: FactorLayout) -> Self {
        KeyedSystem {
            layout,
            ..Default::default()
        }
    }

    /// Refuse ([`SolverError::TooLarge`]) later factorizations whose values
    /// would exceed `bytes`. The current factorization is kept.
    pub fn set_factor_limit(&mut self, bytes: usize) {
        self.max_factor_bytes = Some(bytes);
    }

    /// Whether the system is prepared for `layout`'s key: O(1) for a layout
    /// stamped with the current factorization, one key comparison otherwise.
    pub fn fits(&self, layout: &Layout) -> bool {
        self.prepared.as_ref().is_some_and(|p| {
            (layout.stamp() != 0 && layout.stamp() == p.stamp) || p.key == *layout.key()
        })
    }

    /// A number identifying the current factorization (0 when none): a
    /// layout carrying it fits without a key comparison.
    pub fn stamp(&self) -> u64 {
        self.prepared.as_ref().map_or(0, |p| p.stamp)
    }

    /// Prepare for `layout` with `known` (sorted) eliminated unknowns and
    /// `soft` diagonal weights of `q` (the method's soft handles).
    /// `frame`: `Some(scale)` for a per-coordinate method, whose projection
    /// constraints are solved in the view frame — their points, weights
    /// times `scale` (the method's factor between a weight and its diagonal
    /// entry), join the in-view system, and a depth system is built (see the
    /// module documentation); `None` for a coupled method, which puts a
    /// layout's projection into `soft` itself. Reuses the symbolic analysis when `known` is the one
    /// already factorized. On error nothing stays prepared.
    pub fn rebuild(
        &mut self,
        layout: &Layout,
        q: &SparseMatrix,
        known: &[usize],
        soft: &[(usize, f64)],
        frame: Option<f64>,
    ) -> Result<(), SolverError> {
        let soft_scale = frame.unwrap_or(1.0);
        let projection = frame.and(layout.projection());
        let mut in_view = soft.to_vec();
        if let Some(p) = projection {
            in_view.extend(p.points().iter().map(|&(v, w)| (v, soft_scale * w)));
        }
        let limit = self.max_factor_bytes.unwrap_or(usize::MAX);
        let (main, depth) = match self.prepared.take() {
            Some(Prepared { systems, .. }) if systems[0].known() == known => {
                let mut it = systems.into_iter();
                let mut main = it.next().expect("a prepared layout has a system");
                main.set_soft(&in_view)?;
                (main, it.next())
            }
            previous => {
                drop(previous);
                self.analyses += 1;
                let main =
                    FixedQuadratic::with_layout(q.as_ref(), known, &in_view, self.layout, limit)?;
                (main, None)
            }
        };
        let mut systems = vec![main];
        // A gauged vertex the method eliminates (it has no energy) would
        // leave its component's depth free: the next projected vertex of the
        // component takes the gauge.
        let gauged = projection.map_or_else(Vec::new, |p| p.gauge_avoiding(known));
        if projection.is_some() {
            let gauge = DEPTH_GAUGE * systems[0].mean_diagonal();
            let mut depth_soft = soft.to_vec();
            depth_soft.extend(gauged.iter().map(|&v| (v, gauge)));
            let depth = match depth {
                Some(mut d) => {
                    d.set_soft(&depth_soft)?;
                    d
                }
                None => {
                    systems[0].sibling(&depth_soft, limit.saturating_sub(systems[0].bytes()))?
                }
            };
            systems.push(depth);
        }
        self.factorizations += systems.len();
        self.prepared = Some(Prepared {
            key: layout.key().clone(),
            stamp: new_stamp(),
            systems,
            gauge: gauged,
        });
        Ok(())
    }

    /// The prepared system (the in-view one with a projection), if any.
    pub fn quadratic(&self) -> Option<&FixedQuadratic> {
        self.prepared.as_ref().map(|p| &p.systems[0])
    }

    /// The prepared system for solving `layout`, or
    /// [`SolverError::NotPrepared`] when it was not prepared for its key.
    /// For a coupled system (no projection: a projected layout needs
    /// [`solve`](Self::solve)).
    pub fn prepared_for(&mut self, layout: &Layout) -> Result<&mut FixedQuadratic, SolverError> {
        if !self.fits(layout) {
            return Err(SolverError::NotPrepared);
        }
        self.prepared
            .as_mut()
            .map(|p| &mut p.systems[0])
            .ok_or(SolverError::NotPrepared)
    }

    /// Solve a per-coordinate method's prepared system for `layout`: `b` is
    /// the #V by 3 right-hand side, `known_values` (#K by 3) and
    /// `soft_targets` (#S by 3) are in the order of the `known` and `soft`
    /// given to [`rebuild`](Self::rebuild), all in world coordinates; the
    /// depth gauge pulls projected vertices towards their depth in
    /// `reference` (#V by 3, the positions the solve starts from). Writes #V
    /// by 3 world positions into `out`, the eliminated rows exactly their
    /// `known_values`.
    pub fn solve(
        &mut self,
        layout: &Layout,
        b: MatRef<'_, f64>,
        known_values: MatRef<'_, f64>,
        soft_targets: MatRef<'_, f64>,
        reference: &[[f64; 3]],
        mut out: MatMut<'_, f64>,
    ) -> Result<(), SolverError> {
        if !self.fits(layout) {
            return Err(SolverError::NotPrepared);
        }
        let Prepared { systems, gauge, .. } =
            self.prepared.as_mut().ok_or(SolverError::NotPrepared)?;
        let Some(pl) = layout.projection() else {
            return systems[0].solve_into(b, known_values, soft_targets, out);
        };
        let [main, depth] = systems.as_mut_slice() else {
            return Err(SolverError::NotPrepared);
        };
        let r = pl.axes();
        // Rows of world coordinates into the frame: c = R p.
        let to_camera = |m: MatRef<'_, f64>| {
            Mat::from_fn(m.nrows(), 3, |i, e| {
                (0..3).map(|d| r[(e, d)] * m[(i, d)]).sum::<f64>()
            })
        };
        let (bc, kc, sc) = (
            to_camera(b),
            to_camera(known_values),
            to_camera(soft_targets),
        );
        let ns = sc.nrows();
        let np = pl.points().len();
        let in_view_targets = Mat::from_fn(ns + np, 2, |i, e| {
            if i < ns {
                sc[(i, e)]
            } else {
                pl.camera_target(i - ns, e)
            }
        });
        let depth_targets = Mat::from_fn(ns + gauge.len(), 1, |i, _| {
            if i < ns {
                sc[(i, 2)]
            } else {
                let v = gauge[i - ns];
                reference.get(v).map_or(0.0, |&p| pl.depth(p))
            }
        });
        let mut cam = Mat::zeros(bc.nrows(), 3);
        main.solve_into(
            bc.as_ref().subcols(0, 2),
            kc.as_ref().subcols(0, 2),
            in_view_targets.as_ref(),
            cam.as_mut().subcols_mut(0, 2),
        )?;
        depth.solve_into(
            bc.as_ref().subcols(2, 1),
            kc.as_ref().subcols(2, 1),
            depth_targets.as_ref(),
            cam.as_mut().subcols_mut(2, 1),
        )?;
        if out.nrows() != cam.nrows() || out.ncols() != 3 {
            return Err(SolverError::Shape(format!(
                "the output is {} by {}; expected {} by 3",
                out.nrows(),
                out.ncols(),
                cam.nrows()
            )));
        }
        // Back to world coordinates: p = Rᵀ c.
        for i in 0..cam.nrows() {
            for d in 0..3 {
                out[(i, d)] = (0..3).map(|e| r[(e, d)] * cam[(i, e)]).sum();
            }
        }
        // Eliminated vertices take their world values exactly: the round
        // trip through the frame would move an anchor by rounding.
        for (p, &k) in main.known().iter().enumerate() {
            for d in 0..3 {
                out[(k, d)] = known_values[(p, d)];
            }
        }
        Ok(())
    }

    /// Symbolic analyses so far (each new eliminated set).
    pub fn analyses(&self) -> usize {
        self.analyses
    }

    /// Numeric factorizations so far (analyses included).
    pub fn factorizations(&self) -> usize {
        self.factorizations
    }

    /// Bytes of the prepared systems as the memory limit counts them.
    pub fn bytes(&self) -> usize {
        self.prepared
            .as_ref()
            .map_or(0, |p| p.systems.iter().map(FixedQuadratic::bytes).sum())
    }

    /// Stored values of the factors (nnz(L) for a simplicial factor), 0
    /// before a rebuild.
    pub fn factor_len(&self) -> usize {
        self.prepared.as_ref().map_or(0, |p| {
            p.systems.iter().map(FixedQuadratic::factor_len).sum()
        })
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::Rotation3;

    use crate::deform::laplacian::Laplacian;
    use crate::deform::{Constraints, Layout, PreparedMethod, Projection, Weight, Weights};
    use crate::mesh::{Topology, TriMesh};

    /// A 4 by 4 vertex grid on [0, 3]², bumped in z.
    fn grid() -> TriMesh {
        let p = (0..16)
            .map(|i| {
                let (x, y) = ((i % 4) as f64, (i / 4) as f64);
                [x, y, 0.1 * (x * y).sin()]
            })
            .collect();
        let mut t = Vec::new();
        for j in 0..3 {
            for i in 0..3 {
                let a = j * 4 + i;
                t.push([a, a + 1, a + 5]);
                t.push([a, a + 5, a + 4]);
            }
        }
        TriMesh::new(p, t).unwrap()
    }

    #[test]
    fn held_vertices_keep_their_values_exactly_through_an_oblique_frame() {
        let mesh = grid();
        let topology = Topology::build(&mesh);
        let r = Rotation3::from_euler_angles(0.3, -0.7, 1.1).into_inner();
        let target = [3.25, 3.5, 0.75];
        let w = Weight::new(1.0).unwrap();
        let c = Constraints {
            anchors: vec![0, 1, 2, 3],
            handles: vec![(15, target)],
            projection: Some(Projection {
                axes: [0, 1, 2].map(|i| [r[(i, 0)], r[(i, 1)], r[(i, 2)]]),
                origin: [0.3, -0.2, 0.1],
                points: vec![(5, [0.4, 1.2], w), (10, [-0.3, 2.0], w)],
            }),
            ..Default::default()
        };
        let layout = Layout::resolve(&mesh.positions, &topology, &c).unwrap();
        let mut lap = Laplacian::new(&mesh, &topology, Weights::Cotangent);
        lap.prepare(&layout).unwrap();
        let x = lap
            .solve(&layout, &mesh.positions, 1, 0.0)
            .unwrap()
            .positions;
        assert_eq!(&x[..4], &mesh.positions[..4]);
        assert_eq!(x[15], target);
        assert!(x[5] != mesh.positions[5], "the sketch moves its points");
    }

    // A vertex only in a degenerate face has no energy and is eliminated; as
    // the first projected vertex of a part held by its sketch alone it would
    // take the depth gauge with it and leave the part's depth free. The next
    // projected vertex takes the gauge: the answer is the one without the
    // point on that vertex, and the gauged depth is kept.
    #[test]
    fn a_gauge_on_a_vertex_without_energy_moves_to_the_next_point() {
        let g = grid();
        let (a, b) = (g.positions[0], g.positions[1]);
        let mut p = vec![[
            0.5 * (a[0] + b[0]),
            0.5 * (a[1] + b[1]),
            0.5 * (a[2] + b[2]),
        ]];
        p.extend(g.positions.iter().copied());
        let mut t: Vec<[u32; 3]> = g.triangles.iter().map(|t| t.map(|i| i + 1)).collect();
        t.push([1, 2, 0]);
        let mesh = TriMesh::new(p, t).unwrap();
        let topology = Topology::build(&mesh);
        let r = Rotation3::from_euler_angles(0.3, -0.7, 1.1).into_inner();
        let w = Weight::new(1.0).unwrap();
        let sketch = |vertices: &[u32]| Constraints {
            projection: Some(Projection {
                axes: [0, 1, 2].map(|i| [r[(i, 0)], r[(i, 1)], r[(i, 2)]]),
                origin: [0.0; 3],
                points: vertices
                    .iter()
                    .map(|&v| {
                        let q = mesh.positions[v as usize];
                        let c = r * nalgebra::Vector3::new(q[0] + 0.2 * q[1], q[1], q[2]);
                        (v, [c.x, c.y], w)
                    })
                    .collect(),
            }),
            ..Default::default()
        };
        let solve = |c: &Constraints| {
            let layout = Layout::resolve(&mesh.positions, &topology, c).unwrap();
            let mut lap = Laplacian::new(&mesh, &topology, Weights::Cotangent);
            lap.prepare(&layout).unwrap();
            let x = lap
                .solve(&layout, &mesh.positions, 1, 0.0)
                .unwrap()
                .positions;
            (layout, x)
        };
        let (with, x) = solve(&sketch(&[0, 4, 8, 11, 16]));
        let (without, y) = solve(&sketch(&[4, 8, 11, 16]));
        assert_eq!(with.projection().unwrap().gauge(), &[0]);
        assert_eq!(with.projection().unwrap().gauge_avoiding(&[0]), vec![4]);
        assert_eq!(without.projection().unwrap().gauge(), &[4]);
        let depth = |p: [f64; 3]| r.row(2).dot(&nalgebra::Vector3::from(p).transpose());
        assert!((depth(x[4]) - depth(mesh.positions[4])).abs() < 1e-12);
        let e = x
            .iter()
            .zip(&y)
            .flat_map(|(p, q)| (0..3).map(move |d| (p[d] - q[d]).abs()))
            .fold(0.0, f64::max);
        assert!(e < 1e-12, "{e}");
    }
}
