//! Wavefront OBJ import.
