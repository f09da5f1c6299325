//! The media types the service reads and writes, spelled once.

/// Binary glTF (GLB), the default mesh answer.
pub const GLB: &str = "model/gltf-binary";
/// glTF JSON (answers embed their buffers as base64 data URIs).
pub const GLTF: &str = "model/gltf+json";
/// Wavefront OBJ uploads.
pub const OBJ: &str = "model/obj";
/// Object File Format uploads.
pub const OFF: &str = "model/off";
/// JSON bodies and the JSON mesh answer.
pub const JSON: &str = "application/json";
/// RFC 9457 problem details, the one error shape.
pub const PROBLEM_JSON: &str = "application/problem+json";
