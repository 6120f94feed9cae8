"""Ports of the estimator to other languages, checked against the NumPy reference.

* :mod:`hbao_ref.ports.glsl`: a GLSL compute-shader port run with moderngl on an
  EGL context (``pip install 'hbao-ref[gl]'``); see ``docs/glsl_port.md``.

Importing this package does not import moderngl; the port's module does so
only when a context is first needed.
"""

from .glsl import gl_available, run_glsl_hbao

__all__ = ["gl_available", "run_glsl_hbao"]
