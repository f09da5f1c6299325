//! Built-in templates generated in code: bar, cylinder, sphere, plane, torus.
