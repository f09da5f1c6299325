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

use crate::deform::constraints::{new_stamp, Layout, LayoutKey};
use crate::deform::solver::{FactorLayout, FixedQuadratic, SolverError, SparseMatrix};

/// A factorized system, the key it answers for and its stamp.
#[derive(Debug)]
struct Prepared {
    key: LayoutKey,
    stamp: u64,
    system: FixedQuadratic,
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
    /// `soft` diagonal weights of `q`. Reuses the symbolic analysis when
    /// `known` is the one already factorized. On error nothing stays prepared.
    pub fn rebuild(
        &mut self,
        layout: &Layout,
        q: &SparseMatrix,
        known: &[usize],
        soft: &[(usize, f64)],
    ) -> Result<(), SolverError> {
        let system = match self.prepared.take() {
            Some(Prepared { mut system, .. }) if system.known() == known => {
                system.set_soft(soft)?;
                system
            }
            previous => {
                drop(previous);
                self.analyses += 1;
                let limit = self.max_factor_bytes.unwrap_or(usize::MAX);
                FixedQuadratic::with_layout(q.as_ref(), known, soft, self.layout, limit)?
            }
        };
        self.factorizations += 1;
        self.prepared = Some(Prepared {
            key: layout.key().clone(),
            stamp: new_stamp(),
            system,
        });
        Ok(())
    }

    /// The prepared system, if any.
    pub fn quadratic(&self) -> Option<&FixedQuadratic> {
        self.prepared.as_ref().map(|p| &p.system)
    }

    /// The prepared system for solving `layout`, or
    /// [`SolverError::NotPrepared`] when it was not prepared for its key.
    pub fn prepared_for(&mut self, layout: &Layout) -> Result<&mut FixedQuadratic, SolverError> {
        if !self.fits(layout) {
            return Err(SolverError::NotPrepared);
        }
        self.prepared
            .as_mut()
            .map(|p| &mut p.system)
            .ok_or(SolverError::NotPrepared)
    }

    /// Symbolic analyses so far (each new eliminated set).
    pub fn analyses(&self) -> usize {
        self.analyses
    }

    /// Numeric factorizations so far (analyses included).
    pub fn factorizations(&self) -> usize {
        self.factorizations
    }

    /// Bytes of the prepared system as the memory limit counts them.
    pub fn bytes(&self) -> usize {
        self.quadratic().map_or(0, FixedQuadratic::bytes)
    }

    /// Stored values of the factor (nnz(L) for a simplicial factor), 0 before a rebuild.
    pub fn factor_len(&self) -> usize {
        self.quadratic().map_or(0, FixedQuadratic::factor_len)
    }
}
