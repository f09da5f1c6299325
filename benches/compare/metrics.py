"""One scoring module for every program's output in the comparison.

Definitions (the same for deformd, libigl and CGAL):

- ``energy_clamped``: ARAP spokes energy of the deformed positions U against
  the rest mesh V, ``sum_f sum_corners w * (|u_i-u_j - R_i e_ij|^2 +
  |u_j-u_i - R_j e_ji|^2)`` where, for the edge (i, j) opposite a corner,
  ``w = max(cot(angle)/2, 0)`` (clamped per corner, summed over the two faces
  of an interior edge), ``e_ij = v_i - v_j``, and ``R_i`` is the best rotation
  of vertex i: ``S_i = sum_j w_ij e_ij (u_i-u_j)^T = A diag(s) B^T``,
  ``R_i = B A^T``, with the column of A of the smallest singular value negated
  when ``det(R_i) < 0``.  This is the quantity deformd's engine bench reports
  as ``energy_clamped``.
- ``energy_rel``: ``energy_clamped / sum_f sum_corners 2 w |e_ij|^2``, the
  energy divided by the rest-energy scale (the same weighted sum of squared
  rest edge lengths), so meshes of different size and scale are comparable.
- ``max_constraint_err``: the largest Euclidean distance of a fixed vertex
  from its rest position or of a handle vertex from its target.
- ``flipped``: faces whose deformed normal has a negative dot product with
  the rest normal.

Command line: ``metrics.py MESH.obj SCENARIO.json SCENARIO_NAME POSITIONS.f64``
prints the scores as one JSON object (positions: raw little-endian f64, #V x 3).
"""

import json
import sys

import numpy as np


def load_obj(path):
    """Vertices (#V x 3) and triangles (#F x 3, 0-based) of an OBJ file;
    polygons are fanned."""
    vs, fs = [], []
    with open(path) as fh:
        for line in fh:
            p = line.split()
            if not p:
                continue
            if p[0] == "v":
                vs.append([float(x) for x in p[1:4]])
            elif p[0] == "f":
                idx = [int(t.split("/")[0]) for t in p[1:]]
                idx = [i - 1 if i > 0 else len(vs) + i for i in idx]
                for k in range(1, len(idx) - 1):
                    fs.append([idx[0], idx[k], idx[k + 1]])
    return np.asarray(vs, dtype=np.float64), np.asarray(fs, dtype=np.int64)


def load_scenarios(path):
    """(fixed ids, handle ids, {scenario name: #handles x 3 targets})."""
    with open(path) as fh:
        doc = json.load(fh)
    fixed = np.asarray(doc["fixed"], dtype=np.int64)
    handles = np.asarray(doc["handles"], dtype=np.int64)
    scen = {
        s["name"]: np.asarray(s["handle_targets"], dtype=np.float64)
        for s in doc["scenarios"]
    }
    return fixed, handles, scen


def _half_cots(V, F):
    """#F x 3: half cotangent of the angle at each corner."""
    out = np.zeros(F.shape, dtype=np.float64)
    for k in range(3):
        a = V[F[:, k]]
        b = V[F[:, (k + 1) % 3]]
        c = V[F[:, (k + 2) % 3]]
        e1, e2 = b - a, c - a
        cr = np.linalg.norm(np.cross(e1, e2), axis=1)
        dot = np.einsum("ij,ij->i", e1, e2)
        with np.errstate(divide="ignore", invalid="ignore"):
            out[:, k] = np.where(cr > 0, 0.5 * dot / cr, 0.0)
    return out


def _pairs(V, F):
    """Directed (i, j, w) for both directions of every face corner's edge."""
    w = np.maximum(_half_cots(V, F), 0.0)
    I, J, W = [], [], []
    for k in range(3):
        a, b = F[:, (k + 1) % 3], F[:, (k + 2) % 3]
        I += [a, b]
        J += [b, a]
        W += [w[:, k], w[:, k]]
    return np.concatenate(I), np.concatenate(J), np.concatenate(W)


def rest_scale(V, F):
    i, j, w = _pairs(V, F)
    e = V[i] - V[j]
    return float(np.sum(w * np.einsum("ij,ij->i", e, e)))


def energy_clamped(V, F, U):
    i, j, w = _pairs(V, F)
    e = V[i] - V[j]
    ed = U[i] - U[j]
    S = np.zeros((len(V), 3, 3))
    np.add.at(S, i, w[:, None, None] * e[:, :, None] * ed[:, None, :])
    A, _, Bt = np.linalg.svd(S)
    R = np.transpose(Bt, (0, 2, 1)) @ np.transpose(A, (0, 2, 1))
    neg = np.linalg.det(R) < 0
    if np.any(neg):
        A2 = A[neg].copy()
        A2[:, :, 2] *= -1
        R[neg] = np.transpose(Bt[neg], (0, 2, 1)) @ np.transpose(A2, (0, 2, 1))
    r = ed - np.einsum("nab,nb->na", R[i], e)
    return float(np.sum(w * np.einsum("ij,ij->i", r, r)))


def flipped(V, F, U):
    def nrm(P):
        return np.cross(P[F[:, 1]] - P[F[:, 0]], P[F[:, 2]] - P[F[:, 0]])

    return int(np.sum(np.einsum("ij,ij->i", nrm(V), nrm(U)) < 0))


def max_constraint_err(V, U, fixed, handles, targets):
    ef = np.linalg.norm(U[fixed] - V[fixed], axis=1) if len(fixed) else [0.0]
    eh = np.linalg.norm(U[handles] - targets, axis=1) if len(handles) else [0.0]
    return float(max(np.max(ef), np.max(eh)))


def score(V, F, U, fixed, handles, targets):
    ec = energy_clamped(V, F, U)
    return {
        "energy_clamped": ec,
        "energy_rel": ec / rest_scale(V, F),
        "max_constraint_err": max_constraint_err(V, U, fixed, handles, targets),
        "flipped": flipped(V, F, U),
    }


def read_positions(path, n):
    return np.fromfile(path, dtype="<f8").reshape(n, 3)


def main(argv):
    if len(argv) != 5:
        sys.exit(__doc__.split("Command line: ")[1])
    V, F = load_obj(argv[1])
    fixed, handles, scen = load_scenarios(argv[2])
    U = read_positions(argv[4], len(V))
    print(json.dumps(score(V, F, U, fixed, handles, scen[argv[3]])))


if __name__ == "__main__":
    main(sys.argv)
