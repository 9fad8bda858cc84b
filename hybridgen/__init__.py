"""hybridgen: CasADi code generation for hybrid position/force control of manipulators.

Implements Cheng Mian, *On hybrid position/force control of manipulators*: the
task-specification projection operators, the decoupled constrained dynamics, the
computed-torque hybrid law and the dynamic-compensator variable-structure law, and
exports them as allocation-free C.

Layers: the symbolic side (:mod:`robot`, :mod:`dynamics`, :mod:`constraint`,
:mod:`projection`, :mod:`laws`, :mod:`codegen`) imports CasADi and Pinocchio; the
runtime side (:mod:`hybridgen.runtime`) needs numpy and ctypes only.
"""

__version__ = "0.1.0"
ABI_VERSION = 1  # of the generated C API and spec.json; checked by hybridgen.runtime.load
