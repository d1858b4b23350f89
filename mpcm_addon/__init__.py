"""MPCM engine: modularised predictive-coding motion synthesis (Hwang et al. 2020).

Pure numpy + scipy; never imports Blender. All DOFs step together as arrays.
"""

from .bake import BakeResult, BakeSettings, DivergedError, SettingsError, bake, bake_iter
from .bundles import BundleParams, DiscreteBundles, lqr_gain
from .bvh import BvhError, BvhFile, read_bvh, write_bvh
from .dofs import DofLayout
from .matchers import SOLVERS, Matcher
from .provider import Provider
from .skeleton import Motion, Skeleton
from .stepper import MODES, OnlineStepper

__version__ = "0.1.0"

__all__ = [
    "BakeResult", "BakeSettings", "DivergedError", "SettingsError", "bake", "bake_iter",
    "BundleParams", "DiscreteBundles", "lqr_gain",
    "BvhError", "BvhFile", "read_bvh", "write_bvh",
    "DofLayout", "SOLVERS", "Matcher", "Provider", "Motion", "Skeleton",
    "MODES", "OnlineStepper", "__version__",
]
