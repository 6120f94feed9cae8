"""The slow per-pixel estimator: :mod:`hbao_ref.reference.estimator`, part of the package, re-exported here."""

from hbao_ref.reference.estimator import *  # noqa: F401,F403
from hbao_ref.reference.estimator import __all__  # noqa: F401
