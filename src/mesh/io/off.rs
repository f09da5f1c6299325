//! OFF import.
