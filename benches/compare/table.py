"""Scores every program's output with metrics.py and prints the side-by-side
table of the comparison.

    table.py OUTDIR MESH [MESH ...]

OUTDIR/<mesh>/ holds deformd.jsonl (the engine bench's BENCH_JSONL rows),
libigl.jsonl and cgal.jsonl (the runners' lines; each names its positions
file).  deformd's positions are read from OUTDIR/<mesh>/deformd_<method>_
<scenario>.f64 when the engine bench wrote them (BENCH_POSITIONS_DIR);
otherwise its row is scored from the figures it reports itself (marked *).
"""

import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import metrics  # noqa: E402

ROOT = os.path.normpath(os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))

# (label, deformd method, deformd iterations, comparator method)
VARIANTS = [
    ("ARAP spokes", "arap", 10, "arap_spokes"),
    ("ARAP spokes+rims", "arap", 10, "arap_spokes_and_rims"),
    ("lap / igl biharm", "laplacian", None, "biharmonic"),
]


def read_jsonl(path):
    if not os.path.exists(path):
        return []
    with open(path) as fh:
        return [json.loads(line) for line in fh if line.strip()]


def fmt(x, spec):
    return "-" if x is None else format(x, spec)


def ratio(a, b):
    return None if a is None or b is None or b == 0 else a / b


def main(argv):
    if len(argv) < 3:
        sys.exit(__doc__)
    outdir, meshes = argv[1], argv[2:]
    head = [
        "mesh", "scenario", "variant",
        "deformd pre ms", "pre d/igl", "pre d/cgal",
        "deformd solve ms", "solve d/igl", "solve d/cgal",
        "E_rel deformd", "E_rel igl", "E_rel cgal",
        "max err d / igl / cgal", "flips d / igl / cgal",
    ]
    rows, starred = [], False
    for mesh in meshes:
        d = os.path.join(outdir, mesh)
        V, F = metrics.load_obj(os.path.join(ROOT, "tests/data/meshes", f"{mesh}.obj"))
        fixed, handles, scen = metrics.load_scenarios(
            os.path.join(ROOT, "tests/data/scenarios", f"{mesh}.json"))
        scale = metrics.rest_scale(V, F)
        own = read_jsonl(os.path.join(d, "deformd.jsonl"))
        others = read_jsonl(os.path.join(d, "libigl.jsonl")) + read_jsonl(os.path.join(d, "cgal.jsonl"))

        def scored(r):
            U = metrics.read_positions(r["positions"], len(V))
            return metrics.score(V, F, U, fixed, handles, scen[r["scenario"]])

        for sname in scen:
            for label, dm, dit, cm in VARIANTS:
                mine = [r for r in own if r["scenario"] == sname and r["method"] == dm
                        and r.get("iterations") == dit]
                if not mine:
                    continue
                m = mine[0]
                pos = os.path.join(d, f"deformd_{dm}_{sname}.f64")
                if os.path.exists(pos):
                    s_d = scored(dict(m, positions=pos))
                    star = ""
                else:
                    ec = m.get("energy_clamped")
                    s_d = {"energy_rel": None if ec is None else ec / scale,
                           "max_constraint_err": m["max_constraint_err"],
                           "flipped": m["flipped_triangles"]}
                    star, starred = "*", True
                by = {}
                for r in others:
                    if r["scenario"] == sname and r["method"] == cm:
                        by[r["library"]] = (r, scored(r))
                igl, cg = by.get("libigl"), by.get("cgal")
                if dm == "laplacian":  # igl.harmonic times both parts at once
                    t_d = m["precompute_s"] + m["solve_s"]
                    pre = [None, None, None]
                    solve = [t_d * 1e3, ratio(t_d, igl and igl[0]["solve_s"]), None]
                else:
                    pre = [m["precompute_s"] * 1e3,
                           ratio(m["precompute_s"], igl and igl[0]["precompute_s"]),
                           ratio(m["precompute_s"], cg and cg[0]["precompute_s"])]
                    solve = [m["solve_s"] * 1e3,
                             ratio(m["solve_s"], igl and igl[0]["solve_s"]),
                             ratio(m["solve_s"], cg and cg[0]["solve_s"])]

                def col(key, spec):
                    return [fmt(x[1][key], spec) if x else "-" for x in (igl, cg)]

                rows.append([
                    mesh, sname, label,
                    fmt(pre[0], ".2f"), fmt(pre[1], ".2f"), fmt(pre[2], ".2f"),
                    fmt(solve[0], ".2f"), fmt(solve[1], ".2f"), fmt(solve[2], ".2f"),
                    fmt(s_d["energy_rel"], ".5f") + star, *col("energy_rel", ".5f"),
                    " / ".join([fmt(s_d["max_constraint_err"], ".1e") + star] + col("max_constraint_err", ".1e")),
                    " / ".join([str(s_d["flipped"]) + star] + col("flipped", "d")),
                ])
    widths = [max(len(str(r[i])) for r in rows + [head]) for i in range(len(head))]
    for r in [head, ["-" * w for w in widths]] + rows:
        print(" | ".join(str(c).ljust(w) for c, w in zip(r, widths)))
    print("ratios < 1: deformd faster; solve = 10 ARAP iterations from rest "
          "(laplacian row: deformd precompute+solve vs one igl.harmonic call, k=2).")
    if starred:
        print("* deformd's own figures from its JSONL (energy_clamped / rest scale), "
              "not re-scored from positions.")


if __name__ == "__main__":
    main(sys.argv)
