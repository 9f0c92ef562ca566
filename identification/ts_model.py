"""First-order Takagi–Sugeno (TS) fuzzy models with Gaussian memberships on a grid partition.

This is the model class of the article (§4.1, Eq. 36–37, Table 4) and of everything ANFIS trains
(:mod:`identification.anfis`).  Units are those of the article's boundary: angles in degrees and the
control signal in PWM counts.

Structure
---------
* ``n_in`` inputs; input ``i`` has ``n_mf[i]`` Gaussian membership functions
  ``mu_ij(x) = exp(-(x - c_ij)^2 / (2 sigma_ij^2))`` (Eq. 37).
* Grid partition: one rule per combination of MF indices, ``R = prod(n_mf)`` (Eq. 36).  Rule order
  is the article's: ``itertools.product(range(n_mf[0]), ..., range(n_mf[-1]))``, the LAST input
  varying fastest (rule 1 = Neg/Neg/Neg, rule 2 = Neg/Neg/Pos, ...).
* Rule firing ``w_r = prod_i mu_{i, j_r(i)}(x_i)``; normalised firing ``h_r = w_r / sum w``
  (Eq. 30).  Computed in the log domain (a softmax of ``log w``), which is the same number where
  ``sum w`` is representable and stays finite far outside the universe of discourse, where the
  product of Gaussians underflows.
* First-order consequents: ``y_r = p_r . x + r_r``; ``consequents[r] = [p_r1, ..., p_rn, r_r]``
  (coefficients in input order, then the constant, as MATLAB stores a linear output MF).

Ragged MF counts
----------------
``centers`` and ``sigmas`` are ``(n_in, max(n_mf))`` arrays.  Where an input has fewer MFs than
the maximum, its trailing entries are NaN; ``n_mf`` gives the count per input.  The article's model
has 2 MFs on each of its 3 inputs, so there its arrays have no padding.

Regressor names (NARX structures)
---------------------------------
Inputs named ``<signal>_k`` or ``<signal>_km<j>`` are the signal at sample ``k`` or ``k - j``,
where ``<signal>`` is :attr:`TSModel.output_signal` (default ``"theta"``) or
:attr:`TSModel.input_signal` (default ``"u"``).  Such a model predicts ``<output>(k + 1)`` and can
be run freely (:meth:`TSModel.simulate`).  Models with other input names (a static function, say)
support :meth:`firing` and :meth:`predict` only.
"""

from __future__ import annotations

import itertools
import json
import math
import os
import re
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from twin.errors import RehabTwinError
from twin.record import atomic_write_text

__all__ = ["TSModel", "TSModelError", "parse_regressor", "rule_indices"]

FORMAT = "rehabtwin.ts_model/1"
_REGRESSOR_RE = re.compile(r"^(?P<sig>[A-Za-z][A-Za-z0-9]*)_k(?:m(?P<lag>[0-9]+))?$")


class TSModelError(RehabTwinError, ValueError):
    """A TS model is malformed, or it was asked for something its structure does not support."""


def parse_regressor(name: str) -> tuple[str, int] | None:
    """Split a regressor name into ``(signal, lag)``.

    ``"theta_k"`` -> ``("theta", 0)``, ``"theta_km1"`` -> ``("theta", 1)``, ``"u_km2"`` ->
    ``("u", 2)``.  Returns ``None`` for names that are not of this form.
    """
    m = _REGRESSOR_RE.match(name)
    if m is None:
        return None
    return m.group("sig"), int(m.group("lag") or 0)


def rule_indices(n_mf: tuple[int, ...]) -> NDArray[np.intp]:
    """MF index of every input in every rule, shape ``(prod(n_mf), n_in)``, the article's order.

    Rule ``r`` uses MF ``rule_indices(n_mf)[r, i]`` of input ``i``; the last input varies fastest.
    """
    return np.array(list(itertools.product(*[range(m) for m in n_mf])), dtype=np.intp).reshape(
        -1, len(n_mf)
    )


@dataclass
class TSModel:
    """A first-order Takagi–Sugeno model with Gaussian MFs on a grid partition.

    Parameters
    ----------
    input_names : tuple of str
        Names of the inputs, in the order of the columns of ``X`` (e.g.
        ``("theta_k", "theta_km1", "u_k")``).
    centers : ndarray, shape (n_in, max_mf)
        Gaussian centres, in the input's unit (deg or PWM counts).  NaN-padded where an input has
        fewer MFs than ``max_mf``.
    sigmas : ndarray, shape (n_in, max_mf)
        Gaussian dispersions (same unit as the centres), strictly positive where defined.
    consequents : ndarray, shape (n_rules, n_in + 1)
        Rule ``r`` outputs ``consequents[r, :n_in] @ x + consequents[r, n_in]``.
    n_mf : tuple of int, optional
        MFs per input; inferred from the non-NaN entries of ``centers`` when omitted.
    mf_names : tuple of tuple of str, optional
        Linguistic labels per input (e.g. ``("Neg", "Pos")``); default ``("mf1", "mf2", ...)``.
    output_name : str
        Name of the output (e.g. ``"theta_kp1"``).
    Ts : float or None
        Sampling period in s of a NARX model, if known.
    name : str
        Free label.
    output_signal, input_signal : str
        Signal names used by the regressor names (defaults ``"theta"`` and ``"u"``).
    meta : dict
        JSON-serialisable provenance (training settings, notes).
    """

    input_names: tuple[str, ...]
    centers: NDArray[np.float64]
    sigmas: NDArray[np.float64]
    consequents: NDArray[np.float64]
    n_mf: tuple[int, ...] | None = None
    mf_names: tuple[tuple[str, ...], ...] | None = None
    output_name: str = "y"
    Ts: float | None = None
    name: str = ""
    output_signal: str = "theta"
    input_signal: str = "u"
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.input_names = tuple(str(n) for n in self.input_names)
        n_in = len(self.input_names)
        if n_in == 0:
            raise TSModelError("a TS model needs at least one input")
        if len(set(self.input_names)) != n_in:
            raise TSModelError(f"input names must be unique, got {self.input_names}")
        self.centers = np.atleast_2d(np.asarray(self.centers, dtype=float)).copy()
        self.sigmas = np.atleast_2d(np.asarray(self.sigmas, dtype=float)).copy()
        self.consequents = np.atleast_2d(np.asarray(self.consequents, dtype=float)).copy()
        if self.centers.shape[0] != n_in or self.centers.shape != self.sigmas.shape:
            raise TSModelError(
                f"centers {self.centers.shape} and sigmas {self.sigmas.shape} must both be "
                f"(n_inputs={n_in}, max_mf)"
            )
        if self.n_mf is None:
            n_mf = []
            for i in range(n_in):
                defined = ~np.isnan(self.centers[i])
                k = int(defined.sum())
                if not defined[:k].all():
                    raise TSModelError(f"input {self.input_names[i]!r}: NaN padding must trail")
                n_mf.append(k)
            self.n_mf = tuple(n_mf)
        self.n_mf = tuple(int(m) for m in self.n_mf)
        if len(self.n_mf) != n_in or min(self.n_mf) < 1 or max(self.n_mf) > self.centers.shape[1]:
            raise TSModelError(
                f"n_mf {self.n_mf} must give 1..{self.centers.shape[1]} MFs for each of "
                f"the {n_in} inputs"
            )
        for i, m in enumerate(self.n_mf):
            c, s = self.centers[i, :m], self.sigmas[i, :m]
            if not (np.isfinite(c).all() and np.isfinite(s).all()):
                raise TSModelError(f"input {self.input_names[i]!r}: centres/sigmas must be finite")
            if (s <= 0).any():
                raise TSModelError(
                    f"input {self.input_names[i]!r}: sigmas must be > 0, got {s.tolist()}"
                )
            self.centers[i, m:] = np.nan
            self.sigmas[i, m:] = np.nan
        n_rules = math.prod(self.n_mf)
        if self.consequents.shape != (n_rules, n_in + 1):
            raise TSModelError(
                f"consequents must be (n_rules={n_rules}, n_inputs+1={n_in + 1}), "
                f"got {self.consequents.shape}"
            )
        if not np.isfinite(self.consequents).all():
            raise TSModelError("consequents must be finite")
        if self.mf_names is None:
            self.mf_names = tuple(tuple(f"mf{j + 1}" for j in range(m)) for m in self.n_mf)
        self.mf_names = tuple(tuple(str(s) for s in names) for names in self.mf_names)
        if tuple(len(n) for n in self.mf_names) != self.n_mf:
            raise TSModelError(f"mf_names {self.mf_names} do not match n_mf {self.n_mf}")
        if self.Ts is not None:
            self.Ts = float(self.Ts)
            if not (math.isfinite(self.Ts) and self.Ts > 0):
                raise TSModelError(f"Ts must be a positive number of seconds, got {self.Ts}")
        self._rules = rule_indices(self.n_mf)

    # ------------------------------------------------------------------ structure
    @property
    def mf_counts(self) -> tuple[int, ...]:
        """MFs per input (``n_mf`` as validated: never None after construction)."""
        if self.n_mf is None:  # pragma: no cover - __post_init__ sets it
            raise TSModelError("n_mf is not set")
        return self.n_mf

    @property
    def n_inputs(self) -> int:
        """Number of inputs."""
        return len(self.input_names)

    @property
    def n_rules(self) -> int:
        """Number of rules, ``prod(n_mf)`` (Eq. 36)."""
        return int(self._rules.shape[0])

    @property
    def rules(self) -> NDArray[np.intp]:
        """MF index per input for every rule, shape ``(n_rules, n_inputs)``."""
        return self._rules.copy()

    def rule_labels(self) -> list[str]:
        """Human-readable premise of every rule, e.g. ``"theta_k is Neg and ... u_k is Pos"``."""
        assert self.mf_names is not None
        return [
            " and ".join(
                f"{self.input_names[i]} is {self.mf_names[i][j]}" for i, j in enumerate(row)
            )
            for row in self._rules
        ]

    def _check_X(self, X: ArrayLike) -> NDArray[np.float64]:
        X = np.asarray(X, dtype=float)
        if X.ndim == 1 and self.n_inputs == 1:
            X = X[:, None]
        if X.ndim == 1 and X.shape[0] == self.n_inputs:
            X = X[None, :]
        if X.ndim != 2 or X.shape[1] != self.n_inputs:
            raise TSModelError(
                f"X must have shape (N, {self.n_inputs}) with columns {self.input_names}, "
                f"got {X.shape}"
            )
        if not np.isfinite(X).all():
            raise TSModelError("X contains NaN or inf")
        return X

    # ------------------------------------------------------------------ evaluation
    def memberships(self, X: ArrayLike) -> list[NDArray[np.float64]]:
        """Membership degrees per input: a list of ``(N, n_mf[i])`` arrays (Eq. 37)."""
        X = self._check_X(X)
        out = []
        for i, m in enumerate(self.mf_counts):
            z = (X[:, i : i + 1] - self.centers[i, :m]) / self.sigmas[i, :m]
            out.append(np.exp(-0.5 * z * z))
        return out

    def log_firing(self, X: ArrayLike) -> NDArray[np.float64]:
        """Unnormalised log firing strengths ``log w_r``, shape ``(N, n_rules)``."""
        X = self._check_X(X)
        logw = np.zeros((X.shape[0], self.n_rules))
        for i, m in enumerate(self.mf_counts):
            z = (X[:, i : i + 1] - self.centers[i, :m]) / self.sigmas[i, :m]
            logw += (-0.5 * z * z)[:, self._rules[:, i]]
        return logw

    def firing(self, X: ArrayLike) -> NDArray[np.float64]:
        """Normalised firing strengths ``h_r(x)`` (Eq. 30), shape ``(N, n_rules)``, rows sum to 1.

        Parameters
        ----------
        X : array_like, shape (N, n_inputs)
            Inputs in the model's units (deg, PWM counts), columns in :attr:`input_names` order.
        """
        logw = self.log_firing(X)
        logw -= logw.max(axis=1, keepdims=True)
        w = np.exp(logw)
        return w / w.sum(axis=1, keepdims=True)

    def rule_outputs(self, X: ArrayLike) -> NDArray[np.float64]:
        """Consequent value of every rule, ``y_r = p_r . x + r_r``, shape ``(N, n_rules)``."""
        X = self._check_X(X)
        return X @ self.consequents[:, :-1].T + self.consequents[:, -1]

    def predict(self, X: ArrayLike) -> NDArray[np.float64]:
        """One-step prediction ``y = sum_r h_r(x) y_r(x)``, shape ``(N,)``.

        Parameters
        ----------
        X : array_like, shape (N, n_inputs)
            Inputs (deg, PWM counts) in :attr:`input_names` order.

        Returns
        -------
        ndarray, shape (N,)
            Model output (deg for the article's model: ``theta(k+1)``).
        """
        X = self._check_X(X)
        return np.einsum("nr,nr->n", self.firing(X), self.rule_outputs(X))

    # ------------------------------------------------------------------ NARX structure
    def regressors(self) -> list[tuple[str, int]]:
        """``(signal, lag)`` of every input; raises if an input is not a NARX regressor."""
        out = []
        for name in self.input_names:
            parsed = parse_regressor(name)
            if parsed is None or parsed[0] not in (self.output_signal, self.input_signal):
                raise TSModelError(
                    f"input {name!r} is not a NARX regressor: expected "
                    f"'{self.output_signal}_k', '{self.output_signal}_km<j>', "
                    f"'{self.input_signal}_k' or '{self.input_signal}_km<j>'"
                )
            out.append(parsed)
        if not any(sig == self.output_signal for sig, _ in out):
            raise TSModelError(f"a NARX model needs at least one '{self.output_signal}' regressor")
        return out

    @property
    def output_order(self) -> int:
        """Number of past outputs the model needs (max output lag + 1)."""
        return 1 + max(lag for sig, lag in self.regressors() if sig == self.output_signal)

    @property
    def input_order(self) -> int:
        """Number of past inputs the model needs (max input lag + 1; 0 without input)."""
        lags = [lag for sig, lag in self.regressors() if sig == self.input_signal]
        return 1 + max(lags) if lags else 0

    def simulate(
        self,
        u: ArrayLike,
        theta_init: ArrayLike,
        *,
        u_past: ArrayLike | None = None,
    ) -> NDArray[np.float64]:
        """Free-run simulation: feed the model its own past outputs.

        Parameters
        ----------
        u : array_like, shape (N,)
            Input sequence ``u(0), ..., u(N-1)`` (PWM counts for the article's model).  No
            saturation is applied here (:class:`identification.ts_plant.TSPlant` saturates).
        theta_init : array_like, shape (output_order,) or scalar
            Initial output history in chronological order ``[theta(-n+1), ..., theta(0)]``
            (deg); a scalar means the output rested there.
        u_past : array_like, shape (input_order - 1,), optional
            Inputs before ``u(0)``, chronological; zeros (motor off) when omitted.

        Returns
        -------
        ndarray, shape (N + 1,)
            ``theta(0), theta(1), ..., theta(N)``, where ``theta(k+1) = f(regressors at k)``.
            If the run diverges (overflow), the samples from there on are NaN.
        """
        regs = self.regressors()
        u = np.asarray(u, dtype=float).reshape(-1)
        if not np.isfinite(u).all():
            raise TSModelError("u contains NaN or inf")
        ny, nu = self.output_order, self.input_order
        th0 = np.asarray(theta_init, dtype=float).reshape(-1)
        if th0.size == 1:
            th0 = np.full(ny, th0[0])
        if th0.size != ny:
            raise TSModelError(
                f"theta_init needs the last {ny} outputs [theta(-{ny - 1}), ..., theta(0)], "
                f"got {th0.size} values"
            )
        up = np.zeros(max(nu - 1, 0)) if u_past is None else np.asarray(u_past, float).ravel()
        if up.size != max(nu - 1, 0):
            raise TSModelError(f"u_past needs {max(nu - 1, 0)} values, got {up.size}")
        n = u.size
        y = np.empty(ny - 1 + n + 1)
        y[:ny] = th0
        uu = np.concatenate([up, u])
        off_u = up.size
        x = np.empty((1, self.n_inputs))
        P, r = self.consequents[:, :-1], self.consequents[:, -1]
        cen = [self.centers[i, :m] for i, m in enumerate(self.mf_counts)]
        sig = [self.sigmas[i, :m] for i, m in enumerate(self.mf_counts)]
        rules = self._rules
        with np.errstate(over="ignore", invalid="ignore"):
            for k in range(n):
                if not self._sim_step(y, uu, x, k, ny, off_u, regs, P, r, cen, sig, rules):
                    y[ny + k :] = np.nan  # diverged: the rest of the run is undefined
                    break
        return y[ny - 1 :]

    def _sim_step(self, y, uu, x, k, ny, off_u, regs, P, r, cen, sig, rules) -> bool:
        """One free-run step in place; False once the output is no longer finite."""
        ky = ny - 1 + k
        for i, (s, lag) in enumerate(regs):
            x[0, i] = y[ky - lag] if s == self.output_signal else uu[off_u + k - lag]
        logw = np.zeros(self.n_rules)
        for i in range(self.n_inputs):
            z = (x[0, i] - cen[i]) / sig[i]
            logw += (-0.5 * z * z)[rules[:, i]]
        w = np.exp(logw - logw.max())
        y[ky + 1] = float(w @ (P @ x[0] + r)) / float(w.sum())
        return bool(np.isfinite(y[ky + 1]))

    def local_models(
        self,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Local affine models of every rule for the state ``x(k) = [theta(k), theta(k-1)]``.

        Rule ``r``: ``x(k+1) = A_r x(k) + B_r u(k) + c_r`` in companion form,
        ``A_r = [[a1, a2], [1, 0]]``, ``B_r = [[b], [0]]``, ``c_r = [r, 0]``.

        Returns
        -------
        A : ndarray, shape (n_rules, 2, 2)
        B : ndarray, shape (n_rules, 2, 1)
        c : ndarray, shape (n_rules, 2)

        Raises
        ------
        TSModelError
            If the inputs are not exactly ``theta_k``, ``theta_km1`` and ``u_k`` (any order).
        """
        want = {f"{self.output_signal}_k", f"{self.output_signal}_km1", f"{self.input_signal}_k"}
        if set(self.input_names) != want:
            raise TSModelError(
                f"local_models needs the inputs {sorted(want)} (state [theta(k), theta(k-1)], "
                f"input u(k)); this model has {self.input_names}"
            )
        idx = {n: i for i, n in enumerate(self.input_names)}
        P = self.consequents
        a1 = P[:, idx[f"{self.output_signal}_k"]]
        a2 = P[:, idx[f"{self.output_signal}_km1"]]
        b = P[:, idx[f"{self.input_signal}_k"]]
        r = P[:, -1]
        n = self.n_rules
        A = np.zeros((n, 2, 2))
        A[:, 0, 0], A[:, 0, 1], A[:, 1, 0] = a1, a2, 1.0
        B = np.zeros((n, 2, 1))
        B[:, 0, 0] = b
        c = np.zeros((n, 2))
        c[:, 0] = r
        return A, B, c

    # ------------------------------------------------------------------ constructors / IO
    @classmethod
    def article(cls) -> TSModel:
        """The article's model: Table 4 MFs and the 8 consequents of §4.1, signs reconstructed.

        Units: deg and PWM counts; ``Ts`` = 0.025 s (assumed, the article does not state it:
        ``docs/sampling_period.md``).  The reconstruction and its evidence are in
        ``docs/ts_reconstruction.md``.
        """
        text = resources.files("identification").joinpath("data/article_ts_model.json")
        return cls.from_dict(json.loads(text.read_text(encoding="utf-8")))

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable dict (NaN padding written as ``null``)."""

        def rows(a: NDArray[np.float64]) -> list[list[float | None]]:
            return [[None if np.isnan(v) else float(v) for v in row] for row in a]

        return {
            "format": FORMAT,
            "name": self.name,
            "input_names": list(self.input_names),
            "output_name": self.output_name,
            "output_signal": self.output_signal,
            "input_signal": self.input_signal,
            "n_mf": list(self.n_mf or ()),
            "mf_names": [list(n) for n in self.mf_names or ()],
            "centers": rows(self.centers),
            "sigmas": rows(self.sigmas),
            "consequents": rows(self.consequents),
            "Ts": self.Ts,
            "meta": self.meta,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TSModel:
        """Build a model from :meth:`to_dict` output (or the data file's layout)."""
        if d.get("format", FORMAT) != FORMAT:
            raise TSModelError(f"unknown TS model format {d.get('format')!r}; expected {FORMAT!r}")
        missing = [k for k in ("input_names", "centers", "sigmas", "consequents") if k not in d]
        if missing:
            raise TSModelError(f"TS model data lacks {missing}")

        def arr(rows: list[list[float | None]]) -> NDArray[np.float64]:
            width = max(len(r) for r in rows)
            return np.array(
                [
                    [np.nan if v is None else float(v) for v in r] + [np.nan] * (width - len(r))
                    for r in rows
                ]
            )

        mf_names = d.get("mf_names")
        return cls(
            input_names=tuple(d["input_names"]),
            centers=arr(d["centers"]),
            sigmas=arr(d["sigmas"]),
            consequents=np.asarray(d["consequents"], dtype=float),
            n_mf=tuple(d["n_mf"]) if d.get("n_mf") else None,
            mf_names=tuple(tuple(n) for n in mf_names) if mf_names else None,
            output_name=d.get("output_name", "y"),
            Ts=d.get("Ts"),
            name=d.get("name", ""),
            output_signal=d.get("output_signal", "theta"),
            input_signal=d.get("input_signal", "u"),
            meta=dict(d.get("meta", {})),
        )

    def to_json(self, path: str | os.PathLike[str]) -> Path:
        """Write the model as JSON to ``path`` atomically and return the path."""
        path = Path(path)
        atomic_write_text(path, json.dumps(self.to_dict(), indent=2) + "\n")
        return path

    @classmethod
    def from_json(cls, path: str | os.PathLike[str]) -> TSModel:
        """Load a model written by :meth:`to_json`."""
        path = Path(path)
        if not path.is_file():
            raise TSModelError(f"no TS model file at {str(path)!r}")
        try:
            d = json.loads(path.read_text(encoding="utf-8"))
        except json.JSONDecodeError as exc:
            raise TSModelError(f"{str(path)!r} is not valid JSON: {exc}") from None
        return cls.from_dict(d)
