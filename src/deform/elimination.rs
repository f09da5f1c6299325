//! Vertices without energy, shared by the per-coordinate linear methods
//! (`laplacian`, `gradient`): a vertex whose operator column is entirely zero
//! (in no face, or only in degenerate faces) would make the system singular.
//! Such a vertex is eliminated: it stays at rest when free, goes to its target
//! when it is a soft handle (the exact minimiser of its only energy term), and
//! takes its prescribed value when known.

use faer::{Mat, MatMut, MatRef};

use crate::deform::prepared::KeyedSystem;
use crate::deform::solver::{SolverError, SparseMatrix};
use crate::deform::{DeformError, Layout};

/// Whether each column of `a` (#R by #V) is entirely zero: #V flags.
pub(crate) fn zero_columns(a: &SparseMatrix) -> Vec<bool> {
    (0..a.ncols())
        .map(|c| a.val_of_col(c).iter().all(|&v| v == 0.0))
        .collect()
}

/// Where the value of an eliminated unknown comes from at solve time.
#[derive(Debug, Clone, Copy)]
enum Source {
    /// Row of `layout.known_values()`.
    Known(usize),
    /// Row of `layout.soft_targets()` (a soft handle on a vertex without energy).
    Soft(usize),
    /// The rest position of this vertex (a free vertex without energy).
    Rest(usize),
}

/// How a prepared layout maps onto the solver's unknowns once the vertices
/// without energy are eliminated.
#[derive(Debug)]
pub(crate) struct Elimination {
    /// One per eliminated vertex (the layout's known set plus energy-less vertices).
    sources: Vec<Source>,
    /// Rows of `layout.soft_targets()` for the soft entries given to the solver.
    soft_rows: Vec<usize>,
    /// #eliminated by 3 and #soft by 3 buffers filled at each solve.
    known_buf: Mat<f64>,
    soft_buf: Mat<f64>,
}

/// The solver's sets for a layout: sorted eliminated vertices and the soft
/// (vertex, weight) entries, with how to fill their values.
pub(crate) struct Sets {
    pub known: Vec<usize>,
    pub soft: Vec<(usize, f64)>,
    pub elimination: Elimination,
}

impl Elimination {
    /// The eliminated and soft sets of `layout` when the vertices flagged in
    /// `energyless` (#V) have no energy.
    pub(crate) fn sets(layout: &Layout, energyless: &[bool]) -> Sets {
        let (lknown, lsoft) = (layout.known(), layout.soft());
        let mut known = Vec::with_capacity(lknown.len());
        let mut sources = Vec::with_capacity(lknown.len());
        let mut soft = Vec::with_capacity(lsoft.len());
        let mut soft_rows = Vec::with_capacity(lsoft.len());
        let (mut kp, mut sp) = (0, 0);
        for (v, &without_energy) in energyless.iter().enumerate() {
            let in_known = lknown.get(kp) == Some(&v);
            let in_soft = lsoft.get(sp).map(|s| s.0) == Some(v);
            if in_known {
                known.push(v);
                sources.push(Source::Known(kp));
            } else if without_energy {
                known.push(v);
                sources.push(if in_soft {
                    Source::Soft(sp)
                } else {
                    Source::Rest(v)
                });
            } else if in_soft {
                soft.push(lsoft[sp]);
                soft_rows.push(sp);
            }
            kp += usize::from(in_known);
            sp += usize::from(in_soft);
        }
        Sets {
            elimination: Elimination {
                known_buf: Mat::zeros(known.len(), 3),
                soft_buf: Mat::zeros(soft_rows.len(), 3),
                sources,
                soft_rows,
            },
            known,
            soft,
        }
    }

    /// The values of the eliminated vertices (#K by 3) and the soft targets
    /// (#S by 3) for a solve of `layout`; `rest` is #V by 3.
    pub(crate) fn values(
        &mut self,
        layout: &Layout,
        rest: &[[f64; 3]],
    ) -> (MatRef<'_, f64>, MatRef<'_, f64>) {
        let (known_values, soft_targets) = (layout.known_values(), layout.soft_targets());
        for (row, src) in self.sources.iter().enumerate() {
            for d in 0..3 {
                self.known_buf[(row, d)] = match *src {
                    Source::Known(k) => known_values[(k, d)],
                    Source::Soft(s) => soft_targets[(s, d)],
                    Source::Rest(v) => rest[v][d],
                };
            }
        }
        for (row, &s) in self.soft_rows.iter().enumerate() {
            for d in 0..3 {
                self.soft_buf[(row, d)] = soft_targets[(s, d)];
            }
        }
        (self.known_buf.as_ref(), self.soft_buf.as_ref())
    }
}

/// A per-coordinate linear method's prepared system (`laplacian`,
/// `gradient`): the [`KeyedSystem`] of `Q` with the vertices without energy
/// eliminated, and how to fill their values at each solve.
#[derive(Debug, Default)]
pub(crate) struct EliminatedSystem {
    pub system: KeyedSystem,
    /// O(#constrained), left out of the factor bytes (which thus equal the
    /// limit check).
    mapping: Option<Elimination>,
}

impl EliminatedSystem {
    /// Factorize `q` (#V by #V) for `layout`, eliminating the vertices
    /// flagged in `energyless`. On error nothing stays prepared.
    pub(crate) fn factorize(
        &mut self,
        layout: &Layout,
        q: &SparseMatrix,
        energyless: &[bool],
    ) -> Result<(), DeformError> {
        let sets = Elimination::sets(layout, energyless);
        self.mapping = None;
        self.system
            .rebuild(layout, q, &sets.known, &sets.soft, Some(1.0))?;
        self.mapping = Some(sets.elimination);
        Ok(())
    }

    /// Solve the prepared system for `layout` with right-hand side `b` (#V by
    /// 3) into `x` (#V by 3); `rest` gives eliminated free vertices their
    /// value, `initial` the depth of gauged projected vertices.
    pub(crate) fn solve_into(
        &mut self,
        layout: &Layout,
        b: MatRef<'_, f64>,
        rest: &[[f64; 3]],
        initial: &[[f64; 3]],
        x: MatMut<'_, f64>,
    ) -> Result<(), DeformError> {
        let p = self.mapping.as_mut().ok_or(SolverError::NotPrepared)?;
        let (known, soft) = p.values(layout, rest);
        self.system.solve(layout, b, known, soft, initial, x)?;
        Ok(())
    }
}

/// The rows of a #V by 3 matrix as positions.
pub(crate) fn rows(x: &Mat<f64>) -> Vec<[f64; 3]> {
    (0..x.nrows())
        .map(|i| [x[(i, 0)], x[(i, 1)], x[(i, 2)]])
        .collect()
}
