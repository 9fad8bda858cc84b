"""Controller gains and their validation.

All gains are run-time parameters of the generated code (a parameter struct in
C); the task file only gives defaults.  Which gains exist, their shapes and rules are
declared once in :data:`hybridgen.interface.GAINS`.
"""

from __future__ import annotations

import numpy as np

from hybridgen.errors import GainError
from hybridgen.interface import GAINS, Dims

__all__ = ["Gains"]


class Gains:
    """Gains of every law, for ``nz = n - m`` motion and ``m`` force channels.

    The set of gains, their shapes, rules and defaults are those of
    :data:`hybridgen.interface.GAINS`; each is an attribute holding a full-size
    ndarray (vectors for diagonal gains, square matrices for ``As1``/``As2``).

    Parameters
    ----------
    **values : ndarray
        One full-size array per declared gain.
    """

    DEFAULTS = {f.name: f.default for f in GAINS}

    def __init__(self, **values):
        missing = set(self.DEFAULTS) - set(values)
        if missing:
            raise GainError(f"missing gain(s) {', '.join(sorted(missing))}")
        for k, v in values.items():
            setattr(self, k, v)

    def replace(self, **values) -> "Gains":
        """Copy with some full-size gain arrays replaced (not validated)."""
        unknown = set(values) - set(self.DEFAULTS)
        if unknown:
            raise GainError(f"unknown gain(s) {', '.join(sorted(unknown))}")
        return Gains(**{k: values.get(k, getattr(self, k)) for k in self.DEFAULTS})

    def __repr__(self):
        return "Gains(" + ", ".join(f"{k}={self.as_dict()[k]}" for k in self.DEFAULTS) + ")"

    def __eq__(self, other):
        return isinstance(other, Gains) and all(
            (getattr(self, k) is None and getattr(other, k) is None) or
            (getattr(self, k) is not None and getattr(other, k) is not None and
             np.array_equal(getattr(self, k), getattr(other, k))) for k in self.DEFAULTS)

    @classmethod
    def from_values(cls, nz: int, m: int, values: dict | None = None, where: str = "gains") -> "Gains":
        """Expand scalars / vectors / matrices to full size and validate.

        A scalar means ``s * ones`` for vectors and ``s * I`` for matrices; a list is a
        diagonal for matrices or the vector itself; a list of lists is a matrix.  Joint-sized
        gains have ``n = nz + m`` entries; scalar gains are 0-d arrays.  A gain whose default
        comes from the robot (``setting``, e.g. ``u_max`` from the URDF effort limits) is
        None until :meth:`resolve` fills it.
        """
        values = dict(values or {})
        unknown = set(values) - set(cls.DEFAULTS)
        if unknown:
            raise GainError(f"{where}: unknown gain(s) {', '.join(sorted(unknown))}; "
                            f"known: {', '.join(cls.DEFAULTS)}")
        dims = Dims(nz + m, m)
        out = {}
        for f in GAINS:
            v = values.get(f.name, f.default)
            if v is None:
                out[f.name] = None
                continue
            if not f.shape:
                try:
                    arr = np.asarray(v, dtype=float)
                except (TypeError, ValueError):
                    arr = None
                if arr is None or arr.ndim != 0:
                    raise GainError(key=f"{where}.{f.name}", message=f"must be a number, got {v!r}")
                out[f.name] = arr
                continue
            size = dims[f.shape[0]]
            try:
                arr = np.asarray(v, dtype=float)
            except (TypeError, ValueError):
                raise GainError(key=f"{where}.{f.name}",
                                message=f"must be a number or a list of numbers, got {v!r}") from None
            if f.matrix:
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
                    raise GainError(key=f"{where}.{f.name}",
                                    message=f"must be a scalar or {size} numbers, got shape {arr.shape}")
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
        for f in GAINS:
            v = getattr(self, f.name)
            if v is None:
                continue
            if not np.all(np.isfinite(v)):
                raise GainError(key=f"{where}.{f.name}", message=f"must be finite, got {v}")
        for f in GAINS:
            v = getattr(self, f.name)
            if v is None:
                continue
            if f.maximum is not None and np.any(v > f.maximum):
                raise GainError(key=f"{where}.{f.name}", message=f"must be <= {f.maximum:g}, got {v.tolist()}")
            if f.rule == "positive" and np.any(v <= 0):
                raise GainError(key=f"{where}.{f.name}", message=f"must be positive ({f.doc}), got {v.tolist()}")
            if f.rule == "nonnegative" and np.any(v < 0):
                raise GainError(key=f"{where}.{f.name}", message=f"must be >= 0 ({f.doc}), got {v.tolist()}")
            if f.rule == "hurwitz" and v.size and np.max(np.linalg.eigvals(v).real) >= 0:
                raise GainError(key=f"{where}.{f.name}",
                                message=f"must be Hurwitz (all eigenvalues with negative real part), "
                                f"got eigenvalues {np.round(np.linalg.eigvals(v), 6).tolist()}; "
                                f"use e.g. {f.name} = {f.default:g}")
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
        """JSON-able dict (lists; None for an unresolved robot default), in declaration order."""
        return {k: (None if getattr(self, k) is None else getattr(self, k).tolist()) for k in self.DEFAULTS}

    def resolve(self, defaults: dict) -> "Gains":
        """Copy with the unresolved gains (None) taken from ``defaults`` (name -> full-size array)."""
        missing = {k: np.asarray(defaults[k], dtype=float) for k in self.DEFAULTS if getattr(self, k) is None}
        return self.replace(**missing) if missing else self
