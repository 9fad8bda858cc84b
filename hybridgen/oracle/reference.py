"""Independent numeric reference implementation of the control laws (numpy + Pinocchio): the front door.

The oracle is split by concern:

* :mod:`hybridgen.oracle.jets` -- second-order forward jets of user expressions;
* :mod:`hybridgen.oracle.geometry` -- frames, constraint and coordinate terms, references
  and dynamics of a task (:class:`~hybridgen.oracle.geometry.TaskGeometry`);
* :mod:`hybridgen.oracle.laws` -- one function per law with its kernel's signature, and
  the registry :data:`hybridgen.oracle.laws.ORACLE`.

:class:`ReferenceLaws` is the task's geometry plus the laws as methods of the shapes used by
the tests and the benchmarks (``ref`` dicts and :class:`~hybridgen.spec.gains.Gains`), all
delegating to :mod:`hybridgen.oracle.laws`; :meth:`ReferenceLaws.step` and
:meth:`ReferenceLaws.init` run any law by name.  It serves as the comparison baseline of
the benchmarks and as a cross-check of the generated code (``tests/test_reference.py``,
``tests/test_oracle_laws.py``).

>>> from hybridgen.symbolic.task import load_task
>>> task = load_task("planar2_wall")
>>> ref_laws = ReferenceLaws(task)
>>> ref = ref_laws.references(0.0)
>>> u = ref_laws.ctc(task.q_guess, [0.0, 0.0], ref, task.gains)
"""

from __future__ import annotations

import numpy as np

import hybridgen.interface as interface
from hybridgen.oracle.geometry import Geometry, TaskGeometry
from hybridgen.oracle.laws import ORACLE
from hybridgen.spec.gains import Gains

__all__ = ["ReferenceLaws", "Geometry"]

_REFERENCE = tuple(f.name for f in interface.REFERENCE)


class ReferenceLaws(TaskGeometry):
    """Numeric (numpy + Pinocchio) implementation of every law, with ``ref`` dicts and gains.

    Parameters
    ----------
    task : hybridgen.symbolic.task.Task
        The task; its robot's Pinocchio model, constraint parts, coordinates, frame and
        reference expressions are used.  One Pinocchio ``Data`` is allocated and reused,
        so an instance is not thread-safe.

    Raises
    ------
    NotImplementedError
        If the task uses a constraint, coordinate or expression construct that the
        reference implementation does not support.

    Notes
    -----
    All methods take hybridgen coordinates (one per degree of freedom, angles for
    continuous joints) in hybridgen's joint order.  ``ref`` is a dict with ``z1d, z1d_dot,
    z1d_ddot`` (nz) and ``lamd, lamd_dot`` (m), as returned by :meth:`references` or by
    ``hybridgen.runtime.Package.references``.  ``gains`` is a :class:`~hybridgen.spec.gains.Gains`
    or a dict accepted by :meth:`Gains.from_values` (``As`` also as a flat column-major
    list); a dict is converted and validated at every call, so pass a ``Gains`` in loops.
    """

    # ------------------------------------------------------------------ any law
    def _gains(self, gains):
        if isinstance(gains, Gains):
            return gains
        values = {}
        for k, v in dict(gains).items():
            arr = np.asarray(v, dtype=float)
            if arr.ndim == 1 and interface.gain(k).matrix and arr.size > 1:
                arr = interface.gain(k).from_c(arr)  # the C parameter layout
            values[k] = arr
        return Gains.from_values(self.nz, self.m, values)

    def step(self, law: str, q, qdot, lam, ref, x, dt, gains) -> dict:
        """One evaluation of law ``law`` (:data:`hybridgen.oracle.laws.ORACLE`).

        Parameters
        ----------
        law : str
            A name of :data:`hybridgen.interface.LAWS`.
        q, qdot : array_like (n,)
            Measured state.
        lam : array_like (m,) or None
            Measured constraint force (None: zero).
        ref : dict
            ``z1d, z1d_dot, z1d_ddot, lamd, lamd_dot``.
        x : array_like (nx,) or None
            Law state (None: empty, for a stateless law).
        dt : float
            Control period.
        gains : Gains or dict

        Returns
        -------
        dict
            The kernel's outputs ``u, xdot, x_next, sigma, rcond, F``.
        """
        g = self._gains(gains)
        inputs = {k: ref[k] for k in _REFERENCE}
        inputs.update({k: getattr(g, k) for k in interface.law(law).gains})
        return ORACLE[law][0](self, q=q, qdot=qdot, lam=np.zeros(self.m) if lam is None else lam,
                              x=np.zeros(0) if x is None else x, dt=dt, **inputs)

    def init(self, law: str, q, qdot, lam, sigma0=None, gains=None) -> np.ndarray:
        """Initial state of law ``law`` at ``(q, q')`` with the measured force ``lam``.

        Parameters
        ----------
        law : str
            A name of :data:`hybridgen.interface.LAWS`.
        q, qdot : array_like (n,)
        lam : array_like (m,) or None
            Measured constraint force (None: zero).
        sigma0 : array_like (nsigma,), optional
            Initial switching functions of a sliding law (default 0: on the sliding surface).
        gains : Gains or dict, optional
            Default: the task's gains.

        Returns
        -------
        x0 : ndarray (nx,)
        """
        g = self._gains(self.task.gains if gains is None else gains)
        return ORACLE[law][1](self, q=q, qdot=qdot, lam=np.zeros(self.m) if lam is None else lam, sigma0=sigma0,
                              **{k: getattr(g, k) for k in interface.law(law).gains})

    # ------------------------------------------------------------------ the laws, one method each
    def ctc(self, q, qdot, ref, gains) -> np.ndarray:
        """Computed-torque law with the measured-velocity force feed-forward (:func:`hybridgen.oracle.laws.ctc`).

        Parameters
        ----------
        q, qdot : array_like (n,)
            Measured state.
        ref : dict
            ``z1d, z1d_dot, z1d_ddot, lamd, lamd_dot``.
        gains : Gains or dict
            Only ``K1``, ``K2`` are used.

        Returns
        -------
        u : ndarray (n,)
            Joint torques.
        """
        return self.step("ctc", q, qdot, None, ref, None, 0.0, gains)["u"]

    def ctc_desired(self, q, qdot, ref, gains) -> np.ndarray:
        """Computed-torque law with the desired-velocity feed-forward (:func:`hybridgen.oracle.laws.ctc_desired`).

        Parameters
        ----------
        q, qdot : array_like (n,)
            Measured state.
        ref : dict
            ``z1d, z1d_dot, z1d_ddot, lamd, lamd_dot``.
        gains : Gains or dict
            Only ``K1``, ``K2`` are used.

        Returns
        -------
        u : ndarray (n,)
            Joint torques.
        """
        return self.step("ctc_desired", q, qdot, None, ref, None, 0.0, gains)["u"]

    def vsc_step(self, q, qdot, lam, ref, x, dt, gains):
        """One evaluation of the variable-structure law (:func:`hybridgen.oracle.laws.vsc`).

        Parameters
        ----------
        q, qdot : array_like (n,)
            Measured state.
        lam : array_like (m,)
            Measured constraint force.
        ref : dict
            ``z1d, z1d_dot, z1d_ddot, lamd, lamd_dot``.
        x : array_like (nz + 2 m,)
            Law state ``[y1; y2; lamc]``.
        dt : float
            Control period (forward Euler step of the law state).
        gains : Gains or dict

        Returns
        -------
        u : ndarray (n,)
            Joint torques.
        x_next : ndarray (nz + 2 m,)
            Next law state.
        sigma : ndarray (nz + m,)
            Switching functions ``[sigma1; sigma2]``.
        """
        out = self.step("vsc", q, qdot, lam, ref, x, dt, gains)
        return out["u"], out["x_next"], out["sigma"]

    def vsc_init(self, q, qdot, lam, sigma0=None, gains=None) -> np.ndarray:
        """Initial VSC state ``x0 = [-z1' + sigma0_1; lam / K3 + sigma0_2; lam]``.

        Parameters
        ----------
        q, qdot : array_like (n,)
        lam : array_like (m,)
            Measured constraint force.
        sigma0 : array_like (nz + m,), optional
            Initial switching functions (default 0: start on the sliding surface).
        gains : Gains or dict, optional
            Only ``K3`` is used (default: the task's gains).

        Returns
        -------
        x0 : ndarray (nz + 2 m,)
        """
        return self.init("vsc", q, qdot, lam, sigma0, gains)

    def _baseline(self, law, q, qdot, lam, ref, x, dt, gains):
        out = self.step(law, q, qdot, lam, ref, x, dt, gains)
        return out["u"], out["x_next"]

    def rc_step(self, q, qdot, lam, ref, x, dt, gains):
        """Raibert-Craig hybrid law (:func:`hybridgen.oracle.laws.rc`); arguments as :meth:`vsc_step`.

        Returns
        -------
        u : ndarray (n,)
        x_next : ndarray (m,)
        """
        return self._baseline("rc", q, qdot, lam, ref, x, dt, gains)

    def osc_step(self, q, qdot, lam, ref, x, dt, gains):
        """Khatib operational-space law (:func:`hybridgen.oracle.laws.osc`); arguments as :meth:`vsc_step`.

        Returns
        -------
        u : ndarray (n,)
        x_next : ndarray (m,)
        """
        return self._baseline("osc", q, qdot, lam, ref, x, dt, gains)

    def imp_step(self, q, qdot, lam, ref, x, dt, gains):
        """Admittance (impedance) law (:func:`hybridgen.oracle.laws.imp`); arguments as :meth:`vsc_step`.

        Returns
        -------
        u : ndarray (n,)
        x_next : ndarray (2 m,)
        """
        return self._baseline("imp", q, qdot, lam, ref, x, dt, gains)

    def baseline_init(self, law, q, qdot, lam=None) -> np.ndarray:
        """Initial state of a baseline law: ``xi = 0`` (``rc``, ``osc``); ``[F(q); J q']`` (``imp``).

        Parameters
        ----------
        law : str
            ``rc``, ``osc`` or ``imp``.
        q, qdot : array_like (n,)
        lam : array_like (m,), optional

        Returns
        -------
        x0 : ndarray (nx,)

        Raises
        ------
        KeyError
            For another law.
        """
        if law not in ("rc", "osc", "imp"):
            raise KeyError(law)
        return self.init(law, q, qdot, lam)
