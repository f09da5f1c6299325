//! The "factorize once" bookkeeping every method shares: a [`FixedQuadratic`]
//! kept together with the [`LayoutKey`] it was prepared for.
//!
//! A method asks [`KeyedSystem::matches`] first (no allocation: a handle move
//! with the same constrained set and weights does nothing here), and otherwise
//! calls [`KeyedSystem::rebuild`] with its own eliminated and soft unknowns
//! (vertex indices for n×n methods, `d·n + v` for the 3n×3n LSE system). A
//! rebuild whose eliminated set is unchanged only refactorizes numerically on
//! the kept symbolic analysis (soft weights live on the diagonal).

use crate::deform::constraints::{Layout, LayoutKey};
use crate::deform::solver::{FactorLayout, FixedQuadratic, SolverError, SparseMatrix};

/// A prepared system and the layout key it answers for.
#[derive(Debug, Default)]
pub struct KeyedSystem {
    layout: FactorLayout,
    /// Largest factor (bytes of values) a rebuild may create.
    max_factor_bytes: Option<usize>,
    prepared: Option<(LayoutKey, FixedQuadratic)>,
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

    /// Whether the system was prepared for exactly `layout`'s key.
    pub fn matches(&self, layout: &Layout) -> bool {
        self.prepared
            .as_ref()
            .is_some_and(|(key, _)| layout.has_key(key))
    }

    /// Prepare for `key` with `known` (sorted) eliminated unknowns and `soft`
    /// diagonal weights of `q`. Reuses the symbolic analysis when `known` is
    /// the one already factorized. On error nothing stays prepared.
    pub fn rebuild(
        &mut self,
        key: LayoutKey,
        q: &SparseMatrix,
        known: &[usize],
        soft: &[(usize, f64)],
    ) -> Result<(), SolverError> {
        let previous = self.prepared.take();
        let fq = match previous {
            Some((_, mut fq)) if fq.known() == known => {
                fq.set_soft(soft)?;
                fq
            }
            _ => {
                drop(previous);
                self.analyses += 1;
                let limit = self.max_factor_bytes.unwrap_or(usize::MAX);
                FixedQuadratic::with_layout(q.as_ref(), known, soft, self.layout, limit)?
            }
        };
        self.factorizations += 1;
        self.prepared = Some((key, fq));
        Ok(())
    }

    /// The prepared system, if any.
    pub fn system(&self) -> Option<&FixedQuadratic> {
        self.prepared.as_ref().map(|(_, fq)| fq)
    }

    /// The prepared system for solving, or an error if none is prepared.
    pub fn system_mut(&mut self) -> Result<&mut FixedQuadratic, SolverError> {
        self.prepared
            .as_mut()
            .map(|(_, fq)| fq)
            .ok_or_else(|| SolverError::Construction("the system was not prepared".into()))
    }

    /// Symbolic analyses so far (each new eliminated set).
    pub fn analyses(&self) -> usize {
        self.analyses
    }

    /// Numeric factorizations so far (analyses included).
    pub fn factorizations(&self) -> usize {
        self.factorizations
    }

    pub fn bytes(&self) -> usize {
        self.system().map_or(0, FixedQuadratic::bytes)
    }

    pub fn factor_len(&self) -> usize {
        self.system().map_or(0, FixedQuadratic::factor_len)
    }
}
