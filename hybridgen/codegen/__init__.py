"""Code generation: validate -> generate -> build -> load (see :mod:`hybridgen.codegen.pipeline`)."""

from hybridgen.codegen.pipeline import (GenerationContext, build, build_kernels, generate,  # noqa: F401
                                        spec_dict, validate, load)

__all__ = ["GenerationContext", "build", "build_kernels", "generate", "spec_dict", "validate", "load"]
