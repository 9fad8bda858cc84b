"""Runtime layer (numpy + ctypes only): load a generated package, run its laws and simulations."""

from hybridgen.runtime.package import (Controller, Package, Reference, SimResult, build, load)  # noqa: F401

__all__ = ["Controller", "Package", "Reference", "SimResult", "build", "load"]
