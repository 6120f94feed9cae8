"""The slow per-pixel N.V estimator: :mod:`hbao_ref.reference.ndotv`, part of the package, re-exported here."""

from hbao_ref.reference.ndotv import *  # noqa: F401,F403
from hbao_ref.reference.ndotv import __all__  # noqa: F401
