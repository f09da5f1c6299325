"""Schemathesis hooks: how to generate the mesh bodies of POST /v1/templates.

Loaded by run.sh through SCHEMATHESIS_HOOKS. Schemathesis knows none of the
model/* media types: GLB bodies get a mix of a small valid mesh (so uploads
succeed) and arbitrary bytes (so the importer's error paths are fuzzed); .gltf,
OBJ and OFF bodies are sent like JSON and text. Answers in model/gltf+json are
parsed as JSON and GLB answers are checked as containers, so response schema
validation covers them.
"""

import base64
import json
import struct

import schemathesis
from hypothesis import strategies as st

# A tetrahedron: 4 vertices, 4 outward triangles.
POSITIONS = [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)]
TRIANGLES = [(0, 2, 1), (0, 1, 3), (0, 3, 2), (1, 2, 3)]


def _gltf(uri_buffer: bool) -> tuple[dict, bytes]:
    pos = b"".join(struct.pack("<3f", *p) for p in POSITIONS)
    idx = b"".join(struct.pack("<3H", *t) for t in TRIANGLES)
    buf = pos + idx
    doc = {
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1}]}],
        "buffers": [{"byteLength": len(buf)}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": len(pos), "target": 34962},
            {"buffer": 0, "byteOffset": len(pos), "byteLength": len(idx), "target": 34963},
        ],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3", "min": [0, 0, 0], "max": [1, 1, 1]},
            {"bufferView": 1, "componentType": 5123, "count": 12, "type": "SCALAR"},
        ],
    }
    if uri_buffer:
        doc["buffers"][0]["uri"] = "data:application/octet-stream;base64," + base64.b64encode(buf).decode()
    return doc, buf


def _glb() -> bytes:
    doc, buf = _gltf(uri_buffer=False)
    js = json.dumps(doc, separators=(",", ":")).encode()
    js += b" " * (-len(js) % 4)
    buf += b"\0" * (-len(buf) % 4)
    body = struct.pack("<II", len(js), 0x4E4F534A) + js + struct.pack("<II", len(buf), 0x004E4942) + buf
    return struct.pack("<III", 0x46546C67, 2, 12 + len(body)) + body


def _mix(*valid: bytes) -> st.SearchStrategy[bytes]:
    return st.one_of(st.sampled_from(list(valid)), st.binary(max_size=512))


# .gltf is JSON: send it (examples, generated documents) the way application/json is sent.
schemathesis.serializer.alias("model/gltf+json", "application/json")

schemathesis.openapi.media_type("model/gltf-binary", _mix(_glb()))
# OBJ and OFF are text: the spec's examples (valid meshes) and generated strings
# are sent as text/plain is. (A registered strategy would refuse the text examples.)
schemathesis.serializer.alias(["model/obj", "model/off"], "text/plain")


@schemathesis.deserializer("model/gltf+json")
def _read_gltf(ctx, response):
    """A .gltf answer is a JSON document: validated against GltfDocument."""
    return json.loads(response.content)


@schemathesis.deserializer("model/gltf-binary")
def _read_glb(ctx, response):
    """A GLB answer: check the container (magic, version 2, total length, a JSON
    chunk first, chunks 4-byte aligned) and return the JSON chunk's text, which
    the BinaryMesh schema (a string) accepts. A malformed GLB fails the check."""
    data = response.content
    if len(data) < 20:
        raise ValueError(f"GLB too short: {len(data)} bytes")
    magic, version, length = struct.unpack_from("<III", data, 0)
    if magic != 0x46546C67 or version != 2:
        raise ValueError(f"not a glTF 2 binary: magic {magic:#x}, version {version}")
    if length != len(data):
        raise ValueError(f"GLB header length {length} != body length {len(data)}")
    offset, chunks = 12, []
    while offset < length:
        if offset + 8 > length:
            raise ValueError("truncated GLB chunk header")
        size, kind = struct.unpack_from("<II", data, offset)
        if size % 4 or offset + 8 + size > length:
            raise ValueError(f"GLB chunk at {offset}: bad length {size}")
        chunks.append((kind, data[offset + 8 : offset + 8 + size]))
        offset += 8 + size
    if not chunks or chunks[0][0] != 0x4E4F534A:
        raise ValueError("the first GLB chunk is not JSON")
    doc = json.loads(chunks[0][1].decode("utf-8"))
    if doc.get("asset", {}).get("version") != "2.0":
        raise ValueError("GLB JSON chunk has no asset.version 2.0")
    return chunks[0][1].decode("utf-8")
