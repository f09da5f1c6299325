//! Constraints of a deformation and their resolution into the solver's
//! known / soft / free unknowns.
//!
//! - *anchors* stay at their rest positions;
//! - *handles* go to target positions, hard (exact, eliminated) by default or
//!   soft (a diagonal weight) when a weight is given;
//! - a *region of interest*: vertices outside it are fixed at rest and drop out
//!   of the system (a handle outside it is an error).
//!
//! Policy for parts with nothing to hold them: a connected component that has no
//! anchor, no handle and no vertex outside the ROI would make the system
//! singular (translation null space, docs/algorithms.md §1.4). Such a component
//! **stays at rest**: all its vertices are treated as anchors. Unreferenced
//! vertices never move, for the same reason.

use faer::Mat;
use thiserror::Error;

use crate::mesh::Topology;

/// What the caller asks for, in solver vertex indices.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Constraints {
    /// Vertices fixed at their rest positions.
    pub anchors: Vec<u32>,
    /// (vertex, target position). A vertex listed twice takes the last target.
    pub handles: Vec<(u32, [f64; 3])>,
    /// `None`: hard handles. `Some(w)`: soft handles with weight `w > 0`.
    pub handle_weight: Option<f64>,
    /// `None`: every vertex may move. `Some(set)`: only these may.
    pub roi: Option<Vec<u32>>,
}

/// Why constraints were refused.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ConstraintError {
    #[error("vertex index {index} is out of range (the mesh has {count} vertices)")]
    IndexOutOfRange { index: u32, count: usize },
    #[error("handle target {index} is not finite")]
    NonFiniteTarget { index: usize },
    #[error("the handle weight must be a finite number > 0")]
    BadWeight,
    #[error("handle vertex {index} is outside the region of interest")]
    HandleOutsideRoi { index: u32 },
}

/// Role of each vertex in the system.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Role {
    Free,
    /// Fixed at rest: anchor, outside the ROI, unreferenced, or in a component
    /// with no constraint.
    Rest,
    /// Hard handle: eliminated, equal to its target.
    Hard,
    /// Soft handle with a weight.
    Soft,
}

/// Constraints resolved per vertex.
///
/// `known` (sorted) and `soft` decide the system matrix; `known_values` and
/// `soft_targets` only the right-hand side. Two layouts with equal
/// [`key`](Layout::key) share one factorization.
#[derive(Debug, Clone, PartialEq)]
pub struct Layout {
    pub roles: Vec<Role>,
    /// Sorted vertices with prescribed positions (rest or hard target).
    pub known: Vec<usize>,
    /// #K by 3 positions of `known`.
    pub known_values: Mat<f64>,
    /// (vertex, weight) of the soft handles, sorted by vertex.
    pub soft: Vec<(usize, f64)>,
    /// #S by 3 targets of `soft`.
    pub soft_targets: Mat<f64>,
    /// Number of components that were fixed at rest because nothing held them.
    pub components_at_rest: usize,
}

/// What decides the factorization: the known set and the soft weights.
#[derive(Debug, Clone, PartialEq)]
pub struct LayoutKey {
    pub known: Vec<usize>,
    pub soft: Vec<(usize, u64)>,
}

impl Layout {
    /// Resolve `c` on a mesh with `rest` positions (#V by 3) and `topology`.
    pub fn resolve(
        rest: &[[f64; 3]],
        topology: &Topology,
        c: &Constraints,
    ) -> Result<Layout, ConstraintError> {
        let n = rest.len();
        let check = |i: u32| {
            if (i as usize) < n {
                Ok(i as usize)
            } else {
                Err(ConstraintError::IndexOutOfRange { index: i, count: n })
            }
        };
        if let Some(w) = c.handle_weight {
            if !(w.is_finite() && w > 0.0) {
                return Err(ConstraintError::BadWeight);
            }
        }
        let mut roles = vec![Role::Free; n];
        let mut target = vec![[0.0; 3]; n];
        let mut inside_roi = None;
        if let Some(roi) = &c.roi {
            let mut inside = vec![false; n];
            for &i in roi {
                inside[check(i)?] = true;
            }
            for (r, &ins) in roles.iter_mut().zip(&inside) {
                if !ins {
                    *r = Role::Rest;
                }
            }
            inside_roi = Some(inside);
        }
        for &a in &c.anchors {
            roles[check(a)?] = Role::Rest;
        }
        let handle_role = if c.handle_weight.is_some() {
            Role::Soft
        } else {
            Role::Hard
        };
        for (h, &(v, t)) in c.handles.iter().enumerate() {
            let v = check(v)?;
            if inside_roi.as_ref().is_some_and(|inside| !inside[v]) {
                return Err(ConstraintError::HandleOutsideRoi { index: v as u32 });
            }
            if t.iter().any(|x| !x.is_finite()) {
                return Err(ConstraintError::NonFiniteTarget { index: h });
            }
            roles[v] = handle_role;
            target[v] = t;
        }
        // Unreferenced vertices and components with nothing holding them stay at rest.
        let ncomp = topology.component_count();
        let mut held = vec![false; ncomp];
        for (v, r) in roles.iter().enumerate() {
            if let Some(comp) = topology.component_of(v) {
                if *r != Role::Free {
                    held[comp] = true;
                }
            }
        }
        for (v, r) in roles.iter_mut().enumerate() {
            match topology.component_of(v) {
                None => *r = Role::Rest,
                Some(comp) if !held[comp] => *r = Role::Rest,
                _ => {}
            }
        }
        let components_at_rest = (0..ncomp).filter(|&k| !held[k]).count();

        let mut known = Vec::new();
        let mut soft = Vec::new();
        for (v, r) in roles.iter().enumerate() {
            match r {
                Role::Rest | Role::Hard => known.push(v),
                Role::Soft => soft.push((v, c.handle_weight.unwrap_or(1.0))),
                Role::Free => {}
            }
        }
        let known_values = Mat::from_fn(known.len(), 3, |i, d| {
            let v = known[i];
            if roles[v] == Role::Hard {
                target[v][d]
            } else {
                rest[v][d]
            }
        });
        let soft_targets = Mat::from_fn(soft.len(), 3, |i, d| target[soft[i].0][d]);
        Ok(Layout {
            roles,
            known,
            known_values,
            soft,
            soft_targets,
            components_at_rest,
        })
    }

    /// The part of the layout that decides the system matrix.
    pub fn key(&self) -> LayoutKey {
        LayoutKey {
            known: self.known.clone(),
            soft: self.soft.iter().map(|&(v, w)| (v, w.to_bits())).collect(),
        }
    }

    /// Whether `key` is this layout's key, without building it.
    pub fn has_key(&self, key: &LayoutKey) -> bool {
        key.known == self.known
            && key.soft.len() == self.soft.len()
            && key
                .soft
                .iter()
                .zip(&self.soft)
                .all(|(a, b)| a.0 == b.0 && a.1 == b.1.to_bits())
    }

    /// The position each constrained vertex must reach: (vertex, target) for
    /// hard and soft handles and for vertices held at rest.
    pub fn prescribed(&self) -> impl Iterator<Item = (usize, [f64; 3])> + '_ {
        let k = self.known.iter().enumerate().map(|(i, &v)| {
            (
                v,
                [
                    self.known_values[(i, 0)],
                    self.known_values[(i, 1)],
                    self.known_values[(i, 2)],
                ],
            )
        });
        let s = self.soft.iter().enumerate().map(|(i, &(v, _))| {
            (
                v,
                [
                    self.soft_targets[(i, 0)],
                    self.soft_targets[(i, 1)],
                    self.soft_targets[(i, 2)],
                ],
            )
        });
        k.chain(s)
    }

    /// Largest distance between a constrained vertex and its target.
    pub fn max_error(&self, positions: &[[f64; 3]]) -> f64 {
        self.prescribed()
            .map(|(v, t)| {
                let p = positions[v];
                ((p[0] - t[0]).powi(2) + (p[1] - t[1]).powi(2) + (p[2] - t[2]).powi(2)).sqrt()
            })
            .fold(0.0, f64::max)
    }
}
