"""libigl runner of the comparison: ARAP (igl.arap_precomputation /
igl.arap_solve, 10 iterations from the rest pose) with the spokes and the
spokes-and-rims energies, and biharmonic editing (igl.harmonic, k=2), on one
mesh's scenarios.

    libigl_arap.py MESH.obj SCENARIO.json OUTDIR [REPS]

Writes OUTDIR/libigl_<method>_<scenario>.f64 (raw little-endian f64, #V x 3)
and prints one JSON line of timings per (method, scenario): precompute_s is
arap_precomputation for the fixed + handle set, solve_s one arap_solve (the
medians of REPS runs, default 5).  For biharmonic igl.harmonic does both in
one call: its whole time is reported as solve_s, precompute_s is null.
"""

import json
import os
import sys
import time

import igl
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import metrics  # noqa: E402

ENERGIES = {
    "arap_spokes": igl.ARAP_ENERGY_TYPE_SPOKES,
    "arap_spokes_and_rims": igl.ARAP_ENERGY_TYPE_SPOKES_AND_RIMS,
}
ITERATIONS = 10


def timed(reps, f):
    samples, out = [], None
    for _ in range(max(reps, 1)):
        t = time.perf_counter()
        out = f()
        samples.append(time.perf_counter() - t)
    return float(np.median(samples)), out


def main(argv):
    if len(argv) not in (4, 5):
        sys.exit(__doc__)
    obj, scen_path, outdir = argv[1:4]
    reps = int(argv[4]) if len(argv) == 5 else 5
    mesh = os.path.splitext(os.path.basename(obj))[0]
    V, F = metrics.load_obj(obj)
    fixed, handles, scen = metrics.load_scenarios(scen_path)
    b = np.concatenate([fixed, handles]).astype(np.int32)
    os.makedirs(outdir, exist_ok=True)

    def emit(method, sname, pre, solve, U, iterations):
        path = os.path.join(outdir, f"libigl_{method}_{sname}.f64")
        np.ascontiguousarray(U, dtype="<f8").tofile(path)
        print(json.dumps({
            "mesh": mesh, "scenario": sname, "library": "libigl",
            "method": method, "iterations": iterations,
            "precompute_s": pre, "solve_s": solve, "positions": path,
            "n_vertices": len(V), "n_faces": len(F), "reps": reps,
        }), flush=True)

    for method, energy in ENERGIES.items():
        def pre():
            data = igl.ARAPData()
            data.energy = energy
            data.max_iter = ITERATIONS
            igl.arap_precomputation(V, F, 3, b, data)
            return data

        t_pre, data = timed(reps, pre)
        for sname, targets in scen.items():
            bc = np.concatenate([V[fixed], targets])
            t_solve, U = timed(reps, lambda: igl.arap_solve(bc, data, V))
            emit(method, sname, t_pre, t_solve, U, ITERATIONS)

    for sname, targets in scen.items():
        bc = np.concatenate([V[fixed], targets])
        t, U = timed(reps, lambda: igl.harmonic(V, F, b, bc, 2))
        emit("biharmonic", sname, None, t, U, None)


if __name__ == "__main__":
    main(sys.argv)
