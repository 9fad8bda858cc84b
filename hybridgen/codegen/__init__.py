"""Code generation: validate -> generate -> build -> load (see :mod:`hybridgen.codegen.pipeline`).

The pipeline verbs are re-exported lazily, so that :mod:`hybridgen.codegen.reuse`
(content-hash reuse checks) imports without CasADi.
"""

_EXPORTS = ("GenerationContext", "build", "build_kernels", "generate", "spec_dict", "validate", "load",
            "written_functions")

__all__ = list(_EXPORTS)


def __getattr__(name):
    """Import a pipeline verb on first use (PEP 562)."""
    if name in _EXPORTS:
        from hybridgen.codegen import pipeline
        return getattr(pipeline, name)
    raise AttributeError(f"module 'hybridgen.codegen' has no attribute {name!r}")
