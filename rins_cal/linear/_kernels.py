"""Compiled recursions of the linear engine (the only sequential loops), of its white noise
and of the processes (:mod:`.process`). Imported at their first use: a budget on a stored
engine needs none of them (the white-noise paths: :mod:`.recursion`)."""
from __future__ import annotations

import numpy as np

from ..jit import numba


@numba.njit(cache=True, nogil=True)
def thermal_deltas(tau0, rho, kappa, taup0, dyn, typ, out, sums, sums2):
    """tau at each piece start, returned as delta = tau - tau_p(0) of the piece type;
    tau(next) = rho tau + kappa (exact for the first-order lag). Accumulates per type
    sums[t] = sum delta and sums2[t] = sum delta delta^T."""
    tau = tau0.copy()
    for n in range(dyn.shape[0]):
        k = dyn[n]
        j = typ[n]
        for a in range(3):
            out[n, a] = tau[a] - taup0[j, a]
        for a in range(3):
            sums[j, a] += out[n, a]
            for b in range(3):
                sums2[j, a, b] += out[n, a] * out[n, b]
        r = rho[k]
        for a in range(3):
            tau[a] = r * tau[a] + kappa[j, a]


@numba.njit(cache=True, nogil=True)
def propagate(phi, d, v, dyn, typ, delta, x0, x, s0, sd):
    """x[n+1] = phi[dyn] x[n] + d[typ] + sum_j delta[n, j] v[typ, j]   (x: (N+1, 7, q),
    x[0] = x0, j over the K columns of delta), adding per type s0 += sum x[n] and
    sd[j] += sum delta_j x[n] over the piece starts (so consecutive chunks accumulate)."""
    nst = x.shape[1]
    q = x.shape[2]
    nd = delta.shape[1]
    for a in range(nst):
        for c in range(q):
            x[0, a, c] = x0[a, c]
    for n in range(dyn.shape[0]):
        k = dyn[n]
        t = typ[n]
        for a in range(nst):
            for c in range(q):
                xv = x[n, a, c]
                s0[t, a, c] += xv
                acc = d[t, a, c]
                for j in range(nd):
                    dj = delta[n, j]
                    sd[t, j, a, c] += dj * xv
                    acc += dj * v[t, j, a, c]
                for b in range(nst):
                    acc += phi[k, a, b] * x[n, b, c]
                x[n + 1, a, c] = acc


@numba.njit(cache=True, nogil=True)
def noise_paths(phi, sq, step, z, x):
    """Sampled white-noise state at the output nodes: x[r, i+1] = phi x[r, i] + sq z[r, i]
    (x[:, 0] = 0). ``step[i]`` picks the (phi, sq) of interval i."""
    runs = x.shape[0]
    nst = x.shape[2]
    for r in range(runs):
        for a in range(nst):
            x[r, 0, a] = 0.0
        for i in range(step.shape[0]):
            k = step[i]
            for a in range(nst):
                acc = 0.0
                for b in range(nst):
                    acc += phi[k, a, b] * x[r, i, b] + sq[k, a, b] * z[r, i, b]
                x[r, i + 1, a] = acc


@numba.njit(cache=True, nogil=True)
def noise_covariance(phi, qd, wxx, c0, step, p_out):
    """P at the nodes (P(0) = 0) and the exact Int tr(C P C^T) dt."""
    nst = p_out.shape[1]
    total = 0.0
    for a in range(nst):
        for b in range(nst):
            p_out[0, a, b] = 0.0
    tmp = np.zeros((nst, nst))
    for i in range(step.shape[0]):
        k = step[i]
        acc = c0[k]
        for a in range(nst):
            for b in range(nst):
                acc += wxx[k, a, b] * p_out[i, b, a]
        total += acc
        for a in range(nst):
            for b in range(nst):
                s = 0.0
                for c in range(nst):
                    s += phi[k, a, c] * p_out[i, c, b]
                tmp[a, b] = s
        for a in range(nst):
            for b in range(nst):
                s = qd[k, a, b]
                for c in range(nst):
                    s += tmp[a, c] * phi[k, b, c]
                p_out[i + 1, a, b] = s
    return total


@numba.njit(cache=True, nogil=True)
def process_covariance(phi, qd, wxx, c0, step, p0, out, cdiag, var):
    """P over the steps from P(0) = p0; position variances (in R0 units, scaled states 5, 6
    times C) at the output nodes and the exact Int tr(C P C^T) (sum over pieces)."""
    n = p0.shape[0]
    p = p0.copy()
    tmp = np.zeros((n, n))
    total = 0.0
    k = 0
    for i in range(step.shape[0] + 1):
        while k < out.shape[0] and out[k] == i:
            var[k, 0] = cdiag[0] * cdiag[0] * p[5, 5]
            var[k, 1] = cdiag[1] * cdiag[1] * p[6, 6]
            k += 1
        if i == step.shape[0]:
            break
        s = step[i]
        acc = c0[s]
        for a in range(n):
            for b in range(n):
                acc += wxx[s, a, b] * p[b, a]
        total += acc
        for a in range(n):
            for b in range(n):
                v = 0.0
                for c in range(n):
                    v += phi[s, a, c] * p[c, b]
                tmp[a, b] = v
        for a in range(n):
            for b in range(a, n):
                v = qd[s, a, b]
                for c in range(n):
                    v += tmp[a, c] * phi[s, b, c]
                p[a, b] = v
                p[b, a] = v
    return total


@numba.njit(cache=True, nogil=True)
def process_paths(phi, sq, step, root0, z, out, ne):
    """x(0) = root0 z[0]; x[i+1] = phi x[i] + sq z[i+1]; scaled dL, cos L dlon at the outputs."""
    n = root0.shape[0]
    x = np.zeros(n)
    y = np.zeros(n)
    for a in range(n):
        v = 0.0
        for b in range(n):
            v += root0[a, b] * z[0, b]
        x[a] = v
    k = 0
    for i in range(step.shape[0] + 1):
        while k < out.shape[0] and out[k] == i:
            ne[k, 0] = x[5]
            ne[k, 1] = x[6]
            k += 1
        if i == step.shape[0]:
            break
        s = step[i]
        for a in range(n):
            v = 0.0
            for b in range(n):
                v += phi[s, a, b] * x[b] + sq[s, a, b] * z[i + 1, b]
            y[a] = v
        for a in range(n):
            x[a] = y[a]
