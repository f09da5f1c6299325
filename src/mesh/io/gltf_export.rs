//! gltf_export (in development)
