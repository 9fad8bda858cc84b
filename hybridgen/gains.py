"""Controller gains and their validation.

All gains are run-time parameters of the generated code (a parameter struct in
C); the task file only gives defaults.  Diagonal gains are vectors; ``As1`` and
``As2`` are full matrices that must be Hurwitz.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from .errors import GainError

__all__ = ["Gains"]


@dataclass
class Gains:
    """Gains of both laws, for ``nz = n - m`` motion and ``m`` force channels.

    Attributes
    ----------
    K1, K2 : ndarray (nz,)
        Damping and stiffness of the motion error dynamics ``e'' + K1 e' + K2 e = 0`` (> 0).
    K3 : ndarray (m,)
        Force-error rate, ``(lam - lamd)' + K3 (lam - lamd) = 0`` (> 0).
    As1, As2 : ndarray (nz, nz), (m, m)
        Linear part of the reaching law ``sigma' = As sigma - K sgn(sigma)`` (Hurwitz).
    Ks1, Ks2 : ndarray (nz,), (m,)
        Switching gains (> 0).
    phi1, phi2 : ndarray (nz,), (m,)
        Boundary-layer widths (>= 0; 0 means pure ``sgn``).
    """

    K1: np.ndarray
    K2: np.ndarray
    K3: np.ndarray
    As1: np.ndarray
    As2: np.ndarray
    Ks1: np.ndarray
    Ks2: np.ndarray
    phi1: np.ndarray
    phi2: np.ndarray

    DEFAULTS = {"K1": 20.0, "K2": 100.0, "K3": 50.0, "As1": -30.0, "As2": -30.0,
                "Ks1": 2.0, "Ks2": 2.0, "phi1": 0.0, "phi2": 0.0}

    @classmethod
    def from_values(cls, nz: int, m: int, values: dict | None = None, where: str = "gains") -> "Gains":
        """Expand scalars / vectors / matrices to full size and validate.

        A scalar means ``s * ones`` for vectors and ``s * I`` for ``As``; a list is a
        diagonal for ``As`` or the vector itself; a list of lists is a matrix.
        """
        values = dict(values or {})
        unknown = set(values) - set(cls.DEFAULTS)
        if unknown:
            raise GainError(f"{where}: unknown gain(s) {', '.join(sorted(unknown))}; "
                            f"known: {', '.join(cls.DEFAULTS)}")
        out = {}
        for f in fields(cls):
            size = nz if f.name in ("K1", "K2", "As1", "Ks1", "phi1") else m
            v = values.get(f.name, cls.DEFAULTS[f.name])
            try:
                arr = np.asarray(v, dtype=float)
            except (TypeError, ValueError):
                raise GainError(key=f"{where}.{f.name}", message=f"must be a number or a list of numbers, got {v!r}") from None
            if f.name.startswith("As"):
                if arr.ndim == 0:
                    arr = arr * np.eye(size)
                elif arr.ndim == 1:
                    arr = np.diag(arr) if arr.size == size else arr
                if arr.shape != (size, size):
                    raise GainError(key=f"{where}.{f.name}", message=f"must be a scalar, {size} diagonal entries or a "
                                    f"{size}x{size} matrix, got shape {np.shape(v)}")
            else:
                if arr.ndim == 0:
                    arr = np.full(size, float(arr))
                if arr.shape != (size,):
                    raise GainError(key=f"{where}.{f.name}", message=f"must be a scalar or {size} numbers, got shape {arr.shape}")
            out[f.name] = arr
        g = cls(**out)
        g.validate(where)
        return g

    def validate(self, where: str = "gains", period: float | None = None) -> None:
        """Raise :class:`GainError` unless the gains meet the stability conditions.

        With the control ``period`` dt, a boundary layer must also be wide enough for
        the sampled loop: inside the layer the reaching law is linear with rate
        ``|As_ii| + K_i / phi_i``, and forward Euler at dt is stable only if that rate
        times dt is below 2, i.e. ``phi_i > K_i dt / (2 - |As_ii| dt)``.
        """
        for name in ("K1", "K2", "K3", "Ks1", "Ks2", "phi1", "phi2", "As1", "As2"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise GainError(key=f"{where}.{name}", message=f"must be finite, got {getattr(self, name)}")
        for name in ("K1", "K2", "K3"):
            v = getattr(self, name)
            if np.any(v <= 0):
                raise GainError(key=f"{where}.{name}", message=f"must be positive (a positive-definite diagonal gain), "
                                f"got {v.tolist()}")
        for name in ("Ks1", "Ks2"):
            v = getattr(self, name)
            if np.any(v <= 0):
                raise GainError(key=f"{where}.{name}", message=f"switching gain K must be positive, got {v.tolist()}")
        for name in ("phi1", "phi2"):
            v = getattr(self, name)
            if np.any(v < 0):
                raise GainError(key=f"{where}.{name}", message=f"boundary-layer width phi must be >= 0 "
                                f"(0 = pure sgn), got {v.tolist()}")
        for name in ("As1", "As2"):
            M = getattr(self, name)
            if M.size and np.max(np.linalg.eigvals(M).real) >= 0:
                raise GainError(key=f"{where}.{name}", message=f"must be Hurwitz (all eigenvalues with negative real part), "
                                f"got eigenvalues {np.round(np.linalg.eigvals(M), 6).tolist()}; "
                                f"use e.g. As = -30")
        if period is not None:
            for K, phi, As in (("Ks1", "phi1", "As1"), ("Ks2", "phi2", "As2")):
                Kv, ph, a = getattr(self, K), getattr(self, phi), np.abs(np.diag(getattr(self, As)))
                for i in range(Kv.size):
                    if ph[i] > 0 and period * (a[i] + Kv[i] / ph[i]) >= 2:
                        need = Kv[i] * period / max(2 - a[i] * period, 1e-12)
                        raise GainError(key=f"{where}.{phi}", message=(
                            f"boundary layer {phi}[{i}] = {ph[i]:g} is too thin for the control period "
                            f"{period:g} s: the sampled loop inside it is unstable; use {phi}[{i}] > {need:.3g} "
                            f"(= {K} dt / (2 - |{As}| dt)) or 0 for a pure sgn"))

    def as_dict(self) -> dict:
        """JSON-able dict (lists)."""
        return {f.name: getattr(self, f.name).tolist() for f in fields(self)}
