//! Deformation gradients in their vertex-only Poisson form (docs/algorithms.md
//! §5; Sumner & Popović, "Deformation Transfer for Triangle Meshes", SIGGRAPH
//! 2004; Botsch, Sumner, Pauly & Gross, "Deformation Transfer for
//! Detail-Preserving Surface Editing", VMV 2006; the sketch-fitting thesis
//! eq. 4.1–4.4).
//!
//! Energy (thesis eq. 4.4 divided by the shape weight α):
//!
//! `E(x) = Σ_f ψ_f ‖(Ṽ_f V_f⁻¹ − T_f)‖²_F + w Σ_{s ∈ soft} |x_s − c_s|²`,
//!
//! with `T_f` the target transformation of face f (identity by default,
//! [`Gradient::set_face_targets`]), ψ_f the face area, and hard handles and
//! vertices held at rest eliminated. With the fourth vertex of Sumner &
//! Popović a free unknown, minimising over it leaves, per coordinate d ∈ {x,
//! y, z} (§5.3):
//!
//! `(GᵀΨG) x_d = GᵀΨ t_d`,  Ψ = diag(ψ ⊗ 1₃),
//!
//! where `G` is the 3·#F by #V gradient operator
//! ([`gradient_operator`]) and `t_d` stacks row d of every `T_f`. With ψ =
//! area, `GᵀΨG = −L_cot` (§1.2). One #V by #V matrix serves the three
//! coordinates; it is factorized once per constrained set and a change of
//! targets `T_f` or of handle positions is a back-substitution.
//!
//! Weights: only β/α of thesis eq. 4.4 matters. The soft handle weight `w`
//! of [`Constraints::handle_weight`](crate::deform::Constraints) *is* β/α:
//! the thesis' experiments (α = 0.2, β = 1.0) correspond to `w = 5`. The
//! energy above is twice the objective
//! [`FixedQuadratic`](crate::deform::solver::FixedQuadratic) minimises, so `w`
//! enters its diagonal unchanged.
//!
//! Projection constraints (sketch points, §8.3) are solved in the view frame
//! by the shared [`KeyedSystem`]: the targets rotate with the frame, since
//! the right-hand side `GᵀΨ t` is linear in the rows of `T_f`. Depth there
//! is gauged (§5.5), so a piece whose depth nothing else decides keeps it.
//!
//! Policy for vertices without energy (in no face with a non-zero gradient,
//! e.g. only in degenerate faces): as in [`laplacian`](crate::deform::laplacian),
//! they are eliminated ([`crate::deform::elimination`]).

use faer::sparse::linalg::matmul::sparse_sparse_matmul;
use faer::{Mat, Par};
use nalgebra::{Matrix3, Vector3};
use thiserror::Error;

use crate::deform::elimination::{rows, zero_columns, EliminatedSystem};
use crate::deform::footprint;
use crate::deform::operators::{face_areas, gradient_operator};
use crate::deform::prepared::KeyedSystem;
use crate::deform::rotation_field::RotationField;
use crate::deform::solver::{SolverError, SparseMatrix};
use crate::deform::{DeformError, Layout, PreparedMethod, Solution};
use crate::mesh::{Topology, TriMesh};

/// Why face targets or face weights were refused.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum GradientError {
    #[error("{given} face values for a mesh with {faces} faces")]
    FaceCount { given: usize, faces: usize },
    #[error("the target of face {face} is not finite")]
    NonFiniteTarget { face: usize },
    #[error("the weight of face {face} must be a finite number > 0")]
    BadFaceWeight { face: usize },
}

/// `GᵀΨG` for a 3·#F by #V `g` and #F face weights `psi` (#V by #V,
/// symmetric PSD; docs/algorithms.md §5.3).
pub fn poisson_matrix(g: &SparseMatrix, psi: &[f64]) -> SparseMatrix {
    let m = psi.len();
    let mut wg = g.clone();
    for c in 0..g.ncols() {
        for (v, &r) in wg.val_of_col_mut(c).iter_mut().zip(g.row_idx_of_col_raw(c)) {
            *v *= psi[r % m];
        }
    }
    let gt = g
        .as_ref()
        .transpose()
        .to_col_major()
        .expect("transposing allocates only");
    sparse_sparse_matmul(gt.as_ref(), wg.as_ref(), 1.0, Par::Seq)
        .expect("the product of two in-range sparse matrices allocates only")
}

/// The deformation-gradient method: `GᵀΨG`, the targets' right-hand side
/// and the factorized system.
pub struct Gradient {
    rest: Vec<[f64; 3]>,
    /// 3·#F by #V gradient operator.
    g: SparseMatrix,
    /// #F face weights ψ.
    psi: Vec<f64>,
    /// #F unit rest normals (zero for faces without gradient).
    normals: Vec<Vector3<f64>>,
    /// #V by #V `GᵀΨG`.
    k: SparseMatrix,
    /// #F targets `T_f`.
    targets: Vec<Matrix3<f64>>,
    /// #V by 3 `GᵀΨ t_d`.
    b: Mat<f64>,
    /// Vertices with a zero column of `G` (no energy).
    energyless: Vec<bool>,
    solver: EliminatedSystem,
    /// #V by 3 solve output.
    x: Mat<f64>,
    /// Propagates a layout's rotation groups to face targets.
    field: RotationField,
    /// The rotation groups the current targets were made from.
    applied: Vec<(Vec<u32>, Matrix3<f64>)>,
}

impl std::fmt::Debug for Gradient {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Gradient")
            .field("n", &self.rest.len())
            .field("faces", &self.psi.len())
            .field("prepared", &self.solver.system.quadratic().is_some())
            .finish()
    }
}

impl Gradient {
    /// The method on a rest mesh with ψ = face area and identity targets.
    pub fn new(mesh: &TriMesh, _topology: &Topology) -> Self {
        Self::build(mesh, face_areas(mesh))
    }

    /// The method with caller-chosen face weights ψ (#F, each finite > 0;
    /// Popa et al.'s "stiffness", thesis eq. 4.1) and identity targets.
    pub fn with_face_weights(
        mesh: &TriMesh,
        _topology: &Topology,
        psi: &[f64],
    ) -> Result<Self, GradientError> {
        let faces = mesh.triangles.len();
        if psi.len() != faces {
            return Err(GradientError::FaceCount {
                given: psi.len(),
                faces,
            });
        }
        if let Some(face) = psi.iter().position(|w| !(w.is_finite() && *w > 0.0)) {
            return Err(GradientError::BadFaceWeight { face });
        }
        Ok(Self::build(mesh, psi.to_vec()))
    }

    fn build(mesh: &TriMesh, psi: Vec<f64>) -> Self {
        let n = mesh.positions.len();
        let m = mesh.triangles.len();
        let g = gradient_operator(mesh);
        let k = poisson_matrix(&g, &psi);
        let energyless = zero_columns(&g);
        let areas = face_areas(mesh);
        let field = if psi == areas {
            RotationField::with_operators(mesh, &g, k.clone())
        } else {
            RotationField::with_operators(mesh, &g, poisson_matrix(&g, &areas))
        };
        let normals = mesh
            .triangles
            .iter()
            .map(|t| {
                let p = |i: usize| {
                    mesh.positions
                        .get(t[i] as usize)
                        .map_or(Vector3::zeros(), |q| Vector3::from(*q))
                };
                let c = (p(1) - p(0)).cross(&(p(2) - p(0)));
                c.try_normalize(0.0).unwrap_or_else(Vector3::zeros)
            })
            .collect();
        let mut this = Gradient {
            rest: mesh.positions.clone(),
            g,
            psi,
            normals,
            k,
            targets: vec![Matrix3::identity(); m],
            b: Mat::zeros(n, 3),
            energyless,
            solver: EliminatedSystem::default(),
            x: Mat::zeros(n, 3),
            field,
            applied: Vec::new(),
        };
        this.update_rhs();
        this
    }

    /// Replace the per-face targets `T_f` (#F; identity at construction).
    /// Changes only the right-hand side: the factorization is kept.
    pub fn set_face_targets(&mut self, targets: &[Matrix3<f64>]) -> Result<(), GradientError> {
        let faces = self.psi.len();
        if targets.len() != faces {
            return Err(GradientError::FaceCount {
                given: targets.len(),
                faces,
            });
        }
        if let Some(face) = targets
            .iter()
            .position(|t| t.iter().any(|x| !x.is_finite()))
        {
            return Err(GradientError::NonFiniteTarget { face });
        }
        self.targets.copy_from_slice(targets);
        self.update_rhs();
        Ok(())
    }

    /// The current #F targets.
    pub fn face_targets(&self) -> &[Matrix3<f64>] {
        &self.targets
    }

    /// The #F face weights ψ.
    pub fn face_weights(&self) -> &[f64] {
        &self.psi
    }

    /// The #V by #V system matrix `GᵀΨG` before elimination.
    pub fn system_matrix(&self) -> &SparseMatrix {
        &self.k
    }

    /// The 3·#F by #V gradient operator.
    pub fn gradient(&self) -> &SparseMatrix {
        &self.g
    }

    /// Numeric factorizations so far (a projected layout makes two).
    pub fn factorizations(&self) -> usize {
        self.solver.system.factorizations()
    }

    /// `b_d = GᵀΨ t_d`: `(b_d)_v = Σ_{f ∋ v} ψ_f ∇φ_v^f · T_f[d, :]` (the
    /// divergence of the target field, docs/algorithms.md §5.3).
    fn update_rhs(&mut self) {
        let m = self.psi.len();
        self.b.fill(0.0);
        for v in 0..self.g.ncols() {
            for (&r, &gv) in self
                .g
                .row_idx_of_col_raw(v)
                .iter()
                .zip(self.g.val_of_col(v))
            {
                let (f, c) = (r % m, r / m);
                let w = gv * self.psi[f];
                for d in 0..3 {
                    self.b[(v, d)] += w * self.targets[f][(d, c)];
                }
            }
        }
    }

    /// Make the face targets those of `layout`'s rotation groups (identity
    /// without groups); nothing is recomputed while the groups stay the same.
    fn apply_rotations(&mut self, layout: &Layout) -> Result<(), DeformError> {
        if layout.rotations() == self.applied.as_slice() {
            return Ok(());
        }
        let targets = if layout.rotations().is_empty() {
            vec![Matrix3::identity(); self.psi.len()]
        } else {
            self.field
                .face_targets(layout.rotations())
                .map_err(|e| SolverError::Construction(e.to_string()))?
        };
        self.set_face_targets(&targets)
            .map_err(|e| SolverError::Construction(e.to_string()))?;
        self.applied = layout.rotations().to_vec();
        Ok(())
    }

    /// `Σ_f ψ_f ‖(∇x − T_f) P_f‖²_F` with `P_f` the projection on face f's
    /// plane: the Sumner–Popović term with its fourth vertex at the optimum
    /// (the normal part of `T_f` is free, docs/algorithms.md §5.3), zero at
    /// rest for `T = I` and for a rigid motion with `T = R`.
    fn shape_energy(&self, x: &Mat<f64>) -> f64 {
        let m = self.psi.len();
        let mut gx = Mat::<f64>::zeros(3 * m, 3);
        for v in 0..self.g.ncols() {
            for (&r, &gv) in self
                .g
                .row_idx_of_col_raw(v)
                .iter()
                .zip(self.g.val_of_col(v))
            {
                for d in 0..3 {
                    gx[(r, d)] += gv * x[(v, d)];
                }
            }
        }
        let mut e = 0.0;
        for f in 0..m {
            let nf = self.normals[f];
            if nf == Vector3::zeros() {
                continue;
            }
            for d in 0..3 {
                let grad = Vector3::new(gx[(f, d)], gx[(m + f, d)], gx[(2 * m + f, d)]);
                let r = grad - self.targets[f].row(d).transpose();
                e += self.psi[f] * (r - r.dot(&nf) * nf).norm_squared();
            }
        }
        e
    }
}

impl PreparedMethod for Gradient {
    fn vertex_count(&self) -> usize {
        self.rest.len()
    }

    fn state_bytes(&self) -> usize {
        footprint::total(&[
            &self.rest,
            &self.g,
            &self.psi,
            &self.normals,
            &self.k,
            &self.targets,
            &self.b,
            &self.energyless,
            &self.x,
        ]) + self.field.heap_bytes()
    }

    fn system(&self) -> &KeyedSystem {
        &self.solver.system
    }

    fn system_mut(&mut self) -> &mut KeyedSystem {
        &mut self.solver.system
    }

    fn factorize(&mut self, layout: &Layout) -> Result<(), DeformError> {
        self.solver.factorize(layout, &self.k, &self.energyless)
    }

    /// One back-substitution (two with a projection); `iterations` and
    /// `tolerance` are not used (the energy is quadratic), `initial` only for
    /// the depth gauge of projected vertices.
    fn solve(
        &mut self,
        layout: &Layout,
        initial: &[[f64; 3]],
        _iterations: usize,
        _tolerance: f64,
    ) -> Result<Solution, DeformError> {
        self.apply_rotations(layout)?;
        self.solver.solve_into(
            layout,
            self.b.as_ref(),
            &self.rest,
            initial,
            self.x.as_mut(),
        )?;
        let shape = self.shape_energy(&self.x);
        let positions = rows(&self.x);
        Ok(Solution::linear(layout, positions, shape))
    }
}
