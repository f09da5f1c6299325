//! Discrete Laplacians, mass matrix and gradient operator (ALGORITHMS.md §1).
