"""MuJoCo as an independent plant (optional extra ``hybridgen[mujoco]``).

* :mod:`hybridgen.mujoco.mjcf` -- :func:`build_mjcf`: the task's robot (from its Pinocchio
  model) and constraint surfaces as an MJCF scene (needs Pinocchio and MuJoCo);
* :mod:`hybridgen.mujoco.plant` -- :func:`simulate_mujoco`: a generated package's controller
  in closed loop with MuJoCo (needs only numpy, MuJoCo and the ctypes runtime).

The submodules are not imported here, so that ``import hybridgen.mujoco.plant`` stays free
of Pinocchio.
"""
