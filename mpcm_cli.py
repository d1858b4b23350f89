"""Script entry for the batch command line.

    python mpcm_cli.py bake IN.bvh -o OUT.bvh
    blender -b --python-exit-code 1 --python mpcm_cli.py -- bake IN.blend -o OUT.blend

Loads this folder as the package ``mpcm`` (as Blender loads an extension) and hands
the arguments (those after ``--`` when run inside Blender) to ``cli.main``. Tests and
benchmarks use :func:`load_package` the same way.
"""

import importlib
import importlib.util
import sys
from pathlib import Path

PACKAGE = "mpcm"


def load_package():
    """Import the repository root as the package ``mpcm`` and return it."""
    if PACKAGE not in sys.modules:
        root = Path(__file__).resolve().parent
        spec = importlib.util.spec_from_file_location(
            PACKAGE, root / "__init__.py", submodule_search_locations=[str(root)]
        )
        module = importlib.util.module_from_spec(spec)
        sys.modules[PACKAGE] = module
        spec.loader.exec_module(module)
    return sys.modules[PACKAGE]


def engine_only(args: list[str]) -> bool:
    """Whether ``args`` are a plain ``.bvh`` bake, which needs the engine (numpy, SciPy)
    and not Blender: no ``.blend``, no obstacle meshes (Blender's importers read those).
    Such a bake skips importing ``bpy``: a long take has its memory, a batch its time."""
    return (len(args) >= 2 and args[0] == "bake" and args[1].lower().endswith(".bvh")
            and not any(a.startswith("--ob") for a in args))  # --obstacle, or argparse's abbreviation of it


if __name__ == "__main__":
    args = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
    if engine_only(args) and "bpy" not in sys.modules:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        import mpcm_worker

        mpcm_worker.load_engine()
    else:
        load_package()
    sys.exit(importlib.import_module(f"{PACKAGE}.cli").main(args))
