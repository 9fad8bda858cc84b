"""Gain design from stated requirements (``hybridgen tune``).

* :mod:`hybridgen.design.tune` -- the design on the model (CasADi + the symbolic layer):
  the equivalent disturbance in task coordinates along the desired trajectory over an
  uncertainty box, and every run-time gain from it, the control period and the torque limits;
* :mod:`hybridgen.design.validate` -- the Monte-Carlo validation on the generated package
  (numpy + the runtime: one C call per run, on a local process pool or a Dask cluster);
* :mod:`hybridgen.design.taskfile` -- ``--write``: rewrite only the ``[gains]`` table of a task file.

This layer spans the symbolic side and the runtime (like the command line); nothing imports it
but the command line and the benchmark scripts.
"""
