"""Benchmark: the project's ANFIS trainer against a plain numpy implementation of the same epochs.

Problem: 1 275 samples, 3 inputs, 2 Gaussian MFs each (8 rules): the article's Table 3 selected
configuration, 10 000 epochs (the article's count).

Baseline (the best alternative a user would write, :func:`plain_numpy_train`): the same hybrid
rule vectorised with numpy in the natural layout, samples along the first axis: memberships
``exp(-z^2/2)`` per input, the rule product by fancy indexing, the design matrix by broadcasting,
the consequents by ``np.linalg.solve`` on the ridge normal equations (the same end point as
MATLAB's sequential LSE; ``np.linalg.lstsq`` on the augmented system is 10x slower), the premise
gradient by
``einsum`` and ``np.add.at``, MATLAB's step-size rule.  What the project's trainer adds: a
transposed (inputs x samples) layout so that reductions run along contiguous rows, one-hot
products instead of scatter-adds, log-domain firing, the ridge normal equations by LAPACK
Cholesky (``potrf``/``potrs``) instead of a general LU solve, and in-place updates.  Both run
the full epoch count from the same initial model; their RMSE curves are compared so the ratio
compares equal work.  ``--per-sample N`` adds the pure-Python per-sample loop for N epochs.

Run: ``.venv/bin/python benchmarks/bench_anfis.py [--epochs 10000] [--repeats 3]``
"""

from __future__ import annotations

import os

# One BLAS thread unless told otherwise: on a small shared machine threaded BLAS on 32 x 32
# systems only adds contention (lstsq ran 50x slower with the default threads under load).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import math
import statistics
import time

import numpy as np

from identification.anfis import LSE_GAMMA, AnfisOptions, grid_initial_model, train_anfis


def make_data(n: int = 1275, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A staircase-driven second-order NARX data set (deg, PWM) of ``n`` samples."""
    rng = np.random.default_rng(seed)
    levels = rng.choice([-200, -120, -60, 0, 0, 60, 120, 200], size=n // 25 + 1)
    u = np.repeat(levels, 25)[: n + 1].astype(float)
    th = np.zeros(n + 2)
    for k in range(1, n + 1):
        v = th[k] - th[k - 1]
        th[k + 1] = th[k] + 0.8 * v + 0.02 * u[k] - 0.002 * th[k] + 0.05 * rng.normal()
    X = np.column_stack([th[1 : n + 1], th[0:n], u[1 : n + 1]])
    return X, th[2 : n + 2]


def per_sample_epoch(model, X, y, step):
    """One hybrid epoch written sample by sample (the baseline); mutates ``model``, returns RMSE."""
    n_in, R = model.n_inputs, model.n_rules
    rules = model.rules
    P = R * (n_in + 1)
    # forward pass: accumulate the normal equations sample by sample
    M = [[0.0] * P for _ in range(P)]
    b = [0.0] * P
    H = []
    for n in range(X.shape[0]):
        x = X[n]
        w = []
        for r in range(R):
            val = 1.0
            for i in range(n_in):
                j = rules[r, i]
                z = (x[i] - model.centers[i, j]) / model.sigmas[i, j]
                val *= math.exp(-0.5 * z * z)
            w.append(val)
        s = sum(w)
        h = [wi / s for wi in w]
        H.append(h)
        phi = []
        for r in range(R):
            phi.extend([h[r] * x[i] for i in range(n_in)] + [h[r]])
        for p in range(P):
            b[p] += phi[p] * y[n]
            for q in range(P):
                M[p][q] += phi[p] * phi[q]
    for p in range(P):
        M[p][p] += 1e-6
    theta = np.linalg.solve(np.array(M), np.array(b))
    model.consequents[:] = theta.reshape(R, n_in + 1)
    # error and gradient, sample by sample
    gc = np.zeros_like(model.centers)
    gs = np.zeros_like(model.sigmas)
    sse = 0.0
    for n in range(X.shape[0]):
        x, h = X[n], H[n]
        f = [
            sum(model.consequents[r, i] * x[i] for i in range(n_in)) + model.consequents[r, -1]
            for r in range(R)
        ]
        yhat = sum(h[r] * f[r] for r in range(R))
        e = y[n] - yhat
        sse += e * e
        for r in range(R):
            g = -2.0 * e * h[r] * (f[r] - yhat)
            for i in range(n_in):
                j = rules[r, i]
                z = (x[i] - model.centers[i, j]) / model.sigmas[i, j]
                gc[i, j] += g * z / model.sigmas[i, j]
                gs[i, j] += g * z * z / model.sigmas[i, j]
    norm = math.sqrt(float((gc**2).sum() + (gs**2).sum()))
    model.centers -= step * gc / norm
    model.sigmas -= step * gs / norm
    return math.sqrt(sse / X.shape[0])


def plain_numpy_train(model, X, y, epochs: int, step: float = 0.01) -> np.ndarray:
    """The hybrid rule in plain vectorised numpy (samples first); returns the RMSE per epoch."""
    rules = model.rules  # (R, d)
    R, d = rules.shape
    N = X.shape[0]
    c = model.centers.copy()  # (d, m)
    s = model.sigmas.copy()
    Xa = np.hstack([X, np.ones((N, 1))])  # (N, d+1)
    ridge = np.eye(R * (d + 1)) / LSE_GAMMA
    errs: list[float] = []
    last_inc = last_dec = 0
    for ep in range(epochs):
        z = (X[:, :, None] - c[None]) / s[None]  # (N, d, m)
        mu = np.exp(-0.5 * z**2)
        w = np.prod(mu[:, np.arange(d), rules], axis=2)  # (N, R)
        h = w / w.sum(axis=1, keepdims=True)
        Phi = (h[:, :, None] * Xa[:, None, :]).reshape(N, -1)  # (N, R (d+1))
        theta = np.linalg.solve(Phi.T @ Phi + ridge, Phi.T @ y)  # the ridge normal equations
        yhat = Phi @ theta
        e = y - yhat
        errs.append(float(np.sqrt(np.mean(e**2))))
        if ep == epochs - 1:
            break
        f = Xa @ theta.reshape(R, d + 1).T  # (N, R)
        G = -2.0 * e[:, None] * h * (f - yhat[:, None])  # dE / dlog w, (N, R)
        zr = z[:, np.arange(d), rules]  # (N, R, d)
        gc = np.zeros_like(c)
        gs = np.zeros_like(s)
        sr = s[np.arange(d), rules]  # (R, d)
        where = (np.broadcast_to(np.arange(d), (R, d)), rules)  # (input, MF) of every (rule, input)
        np.add.at(gc, where, np.einsum("nr,nrd->rd", G, zr) / sr)
        np.add.at(gs, where, np.einsum("nr,nrd->rd", G, zr**2) / sr)
        norm = np.sqrt((gc**2).sum() + (gs**2).sum())
        c -= step * gc / norm
        s -= step * gs / norm
        if ep >= 4:
            if (
                ep - last_dec >= 4
                and errs[ep] < errs[ep - 1] > errs[ep - 2] < errs[ep - 3] > errs[ep - 4]
            ):
                step *= 0.9
                last_dec = ep
            elif (
                ep - last_inc >= 4
                and errs[ep] < errs[ep - 1] < errs[ep - 2] < errs[ep - 3] < errs[ep - 4]
            ):
                step *= 1.1
                last_inc = ep
    return np.asarray(errs)


def main() -> int:
    """Run the benchmark and print medians and the speed-up."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--epochs", type=int, default=10_000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--per-sample", type=int, default=0, help="also time N per-sample epochs")
    args = ap.parse_args()
    X, y = make_data()
    print(f"ANFIS hybrid epochs: N={X.shape[0]}, 3 inputs x 2 MFs = 8 rules, {args.epochs} epochs")

    vec_runs, plain_runs, res, plain = [], [], None, None
    for _ in range(args.repeats):  # interleaved, so both see the same machine load
        t0 = time.perf_counter()
        res = train_anfis(X, y, 2, options=AnfisOptions(epochs=args.epochs))
        vec_runs.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        plain = plain_numpy_train(grid_initial_model(X, 2), X, y, args.epochs)
        plain_runs.append(time.perf_counter() - t0)
    assert res is not None and plain is not None
    vec_total, plain_total = statistics.median(vec_runs), statistics.median(plain_runs)
    n = min(len(res.train_rmse), len(plain))
    agree = float(np.max(np.abs(res.train_rmse[:n] - plain[:n]) / plain[:n]))
    print(
        f"RMSE curves: project {res.train_rmse[-1]:.6g}, plain numpy {plain[-1]:.6g} after "
        f"{n} epochs (max relative difference over all epochs {agree:.1e})"
    )
    print(
        f"project trainer: {vec_total:.2f} s (median of {args.repeats}), "
        f"{vec_total / len(res.train_rmse) * 1e3:.3f} ms/epoch"
    )
    print(
        f"plain numpy:     {plain_total:.2f} s (median of {args.repeats}), "
        f"{plain_total / len(plain) * 1e3:.3f} ms/epoch"
    )
    print(f"speed-up over plain numpy: {plain_total / vec_total:.2f}x")
    if args.per_sample > 0:
        model, times = grid_initial_model(X, 2), []
        for _ in range(args.per_sample):
            t0 = time.perf_counter()
            per_sample_epoch(model, X, y, 0.01)
            times.append(time.perf_counter() - t0)
        ps = statistics.median(times)
        print(
            f"per-sample Python loop: {ps * 1e3:.1f} ms/epoch (median of {args.per_sample}), "
            f"{ps / (vec_total / len(res.train_rmse)):.0f}x slower than the project's trainer"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
