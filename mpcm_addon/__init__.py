"""MPCM engine: modularised predictive-coding motion synthesis (Hwang et al. 2020).

Pure numpy + scipy; never imports Blender. All DOFs step together as arrays.

Layers, lowest first. A module imports only from layers below its own, inside
functions too (``tests/test_layout.py`` checks it):

1. ``soa``, ``files``, ``version``, ``constraints``, ``bundles``, ``obstacles``: array
   arithmetic, whole-file writes, settings records, the bundles' dynamics, obstacle
   geometry; nothing of the engine below them.
2. ``rotations``, ``skeleton``, ``cuts``, ``metrics``, ``matchers``: rotations, the
   skeleton and its forward kinematics, jumps in a capture, the paper's metrics, the
   matchers.
3. ``dofs``, ``bvh``, ``mass_model``, ``motion_graph``, ``presets``, ``stepper``: a
   skeleton's DOFs, BVH files, body masses, the motion graph, body presets, the online
   stepper.
4. ``body``, ``kinematics``, ``smoothing``: which bones are the body, Jacobians of a pose,
   the zero-phase smoothing of DOF tracks.
5. ``capture``, ``clearance``, ``contacts``, ``provider``: the capture analysis, the body
   kept out of obstacles, contacts with the ground, the provider (the observation at a
   time stamp).
6. ``environment``, ``physics``: the constraints in the online loop, the physics check.
7. ``bake``: a whole bake, settings to result.
8. ``live``, ``report``, ``streaming``: the live preview's session, a bake's report, the
   streamed bake of very long takes.
"""

from .bake import BakeResult, BakeSettings, DivergedError, SettingsError, bake, bake_iter
from .bundles import BundleParams, DiscreteBundles, lqr_gain
from .bvh import BvhError, BvhFile, read_bvh, write_bvh
from .dofs import DofLayout
from .matchers import SOLVERS, Matcher
from .provider import Provider
from .skeleton import Motion, Skeleton
from .stepper import MODES, OnlineStepper
from .version import __version__


__all__ = [
    "BakeResult", "BakeSettings", "DivergedError", "SettingsError", "bake", "bake_iter",
    "BundleParams", "DiscreteBundles", "lqr_gain",
    "BvhError", "BvhFile", "read_bvh", "write_bvh",
    "DofLayout", "SOLVERS", "Matcher", "Provider", "Motion", "Skeleton",
    "MODES", "OnlineStepper", "__version__",
]
