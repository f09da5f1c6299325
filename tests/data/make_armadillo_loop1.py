#!/usr/bin/env python3
"""Write meshes/armadillo_loop1.obj: one Loop subdivision step of meshes/armadillo.obj.

Run through make_armadillo_loop1.sh, which provides libigl 2.6.3 (PyPI `libigl`)
in a private virtual environment. The output has the format of the other test
meshes (see meshes/SOURCES.md, "Processing"): two `#` header lines, then
`v x y z` with Python repr floats and `f a b c` with 1-based indices. Both the
input and the output are checked against their sha256; a mismatch is an error
and leaves no output file behind.

Usage: make_armadillo_loop1.py IN.obj OUT.obj
"""
import hashlib
import os
import sys
from importlib.metadata import version

import igl
import numpy as np

INPUT_SHA256 = "bebb47e96e88d1a466c44211962a2e7d7cf70c708a9bfcfdcdac3299b8026ac3"
OUTPUT_SHA256 = "f3377fae73065aaacc58d6b7ee2dad6f574aec98f170f2c5e51491bcd8e0f4c3"
HEADER = (
    "# derived: one Loop subdivision step (igl.loop, libigl 2.6.3 Python) of armadillo.obj\n"
    "# source: libigl/libigl-tutorial-data armadillo.obj\n"
)


def read_obj(data):
    """#V by 3 float64 positions and #F by 3 0-based triangles of a v/f-only OBJ."""
    v, f = [], []
    for line in data.decode("ascii").splitlines():
        parts = line.split()
        if not parts or parts[0].startswith("#"):
            continue
        if parts[0] == "v":
            v.append([float(x) for x in parts[1:4]])
        elif parts[0] == "f":
            if len(parts) != 4:
                raise ValueError(f"not a triangle: {line!r}")
            f.append([int(x) - 1 for x in parts[1:4]])
        else:
            raise ValueError(f"unexpected OBJ line: {line!r}")
    return np.array(v, dtype=np.float64), np.array(f, dtype=np.int64)


def main(src, dst):
    with open(src, "rb") as fh:
        data = fh.read()
    got = hashlib.sha256(data).hexdigest()
    if got != INPUT_SHA256:
        sys.exit(f"{src}: sha256 {got}, expected {INPUT_SHA256}")
    v, f = read_obj(data)
    nv, nf = igl.loop(v, f, 1)
    lines = [HEADER]
    lines += ["v %r %r %r\n" % tuple(float(c) for c in row) for row in nv]
    lines += ["f %d %d %d\n" % tuple(int(c) + 1 for c in row) for row in nf]
    out = "".join(lines).encode("ascii")
    got = hashlib.sha256(out).hexdigest()
    if got != OUTPUT_SHA256:
        sys.exit(
            f"armadillo_loop1.obj would have sha256 {got}, expected {OUTPUT_SHA256} "
            f"(libigl {version('libigl')}, numpy {np.__version__}); not written"
        )
    tmp = dst + ".tmp"
    with open(tmp, "wb") as fh:
        fh.write(out)
    os.replace(tmp, dst)
    print(f"wrote {dst}: {len(nv)} vertices, {len(nf)} triangles, sha256 {got}")


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2])
