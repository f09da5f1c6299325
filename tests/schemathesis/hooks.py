"""Schemathesis hooks: how to generate the mesh bodies of POST /v1/templates, and
the sketch requests of /align and /strokes.

Loaded by run.sh through SCHEMATHESIS_HOOKS. Schemathesis knows none of the
model/* media types: GLB bodies get a mix of a small valid mesh (so uploads
succeed) and arbitrary bytes (so the importer's error paths are fuzzed); .gltf,
OBJ and OFF bodies are sent like JSON and text. Answers in model/gltf+json are
parsed as JSON and GLB answers are checked as containers, so response schema
validation covers them.

The sketch operations are sent, three times in four, to a live session on the
built-in `bar` template that run.sh opens (DEFORMD_FUZZ_SESSION, with its
vertex count in DEFORMD_FUZZ_VERTICES), mostly without a generated If-Match
(which that session's moving revision would make stale), and their generated bodies are
repaired, four times in five, where the schema cannot say what the server
needs: correspondences naming an existing stroke and a vertex of `bar`, a
Taubin `mu` that fits its `lambda`, the 4 correspondences an alignment needs,
and coordinates on the scale of `bar`. So most requests reach the alignment
and the fit rather than a 404 or a refusal by the parser; the rest still
exercise those. A refusal is a 422 problem that names its `field`, which the
spec's response schema for these operations requires.
"""

import base64
import json
import math
import os
import struct
import zlib
from collections.abc import MutableMapping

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


# ---------------------------------------------------------------------------
# /align and /strokes.

SKETCH_OPERATIONS = ["alignSession", "addStrokes"]
SESSION = os.environ.get("DEFORMD_FUZZ_SESSION", "")
VERTICES = int(os.environ.get("DEFORMD_FUZZ_VERTICES", "0") or 0)
# Default smoothing weight, when `smoothing` names a `mu` but no `lambda`.
DEFAULT_LAMBDA = 0.5
# Correspondences a similarity alignment needs.
MIN_ALIGN_PAIRS = 4


def _one_in(n: int, value: object) -> bool:
    """A stable 1-in-n choice by the value itself, so a case replays alike."""
    return zlib.crc32(json.dumps(value, sort_keys=True, default=str).encode()) % n == 0


def _fold(x: object) -> object:
    """A finite coordinate folded into [-1, 1], the scale of `bar` (0.2 x 1 x 0.2)."""
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        return x
    if isinstance(x, int):
        return float(x % 3 - 1)
    return math.fmod(x, 1.0) if math.isfinite(x) else x


def _point(p: object) -> object:
    return [_fold(x) for x in p] if isinstance(p, list) else p


def _repair(body: dict) -> dict:
    """`body` with what the schema cannot express made true on `bar`."""
    body = json.loads(json.dumps(body))
    strokes = body.get("strokes")
    if not isinstance(strokes, list):
        return body
    for s in strokes:
        if isinstance(s, dict) and isinstance(s.get("points"), list):
            s["points"] = [_point(p) for p in s["points"]]
    if not strokes:
        # Nothing to tie a correspondence to: no alignment either.
        body.pop("correspondences", None)
        body["align"] = False
    else:
        pairs = body.get("correspondences")
        pairs = [c for c in pairs if isinstance(c, dict)] if isinstance(pairs, list) else []
        for c in pairs:
            if isinstance(c.get("stroke"), int):
                c["stroke"] %= len(strokes)
            if isinstance(c.get("vertex"), int):
                c["vertex"] %= VERTICES
            c["point"] = _point(c.get("point"))
        # Pad to the pairs an alignment needs, on the strokes' first points.
        k = 0
        while body.get("align", True) is not False and len(pairs) < MIN_ALIGN_PAIRS:
            points = strokes[k % len(strokes)].get("points") or [[0, 0]]
            pairs.append({"stroke": k % len(strokes), "point": points[0], "vertex": (k * 577) % VERTICES})
            k += 1
        body["correspondences"] = pairs
    smoothing = body.get("smoothing")
    if isinstance(smoothing, dict) and isinstance(smoothing.get("mu"), (int, float)):
        lam = smoothing.get("lambda", DEFAULT_LAMBDA)
        if isinstance(lam, (int, float)) and not (-1 <= smoothing["mu"] < -lam):
            if lam < 1:
                smoothing["mu"] = -(lam + (1 - lam) / 2)
            else:
                del smoothing["mu"]
    return body


@schemathesis.hook("map_case").apply_to(operation_id=SKETCH_OPERATIONS)
def sketch_on_bar(ctx, case):
    """Send most sketch requests to the session on `bar`, with bodies it can fit."""
    if not SESSION or not VERTICES:
        return case
    if isinstance(case.path_parameters, dict) and not _one_in(4, case.path_parameters.get("id")):
        case.path_parameters = {**case.path_parameters, "id": SESSION}
        # The session's revision moves with every accepted write, so a generated
        # If-Match is almost always stale (412): keep one in four.
        headers = case.headers
        if isinstance(headers, MutableMapping) and "If-Match" in headers and not _one_in(4, dict(headers)):
            del headers["If-Match"]
    positive = case.meta is None or case.meta.generation.mode.name == "POSITIVE"
    if positive and isinstance(case.body, dict) and not _one_in(5, case.body):
        case.body = _repair(case.body)
    return case
