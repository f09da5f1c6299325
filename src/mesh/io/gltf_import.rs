//! gltf_import (in development)
