"""Script entry for the batch command line.

    python mpcm_cli.py bake IN.bvh -o OUT.bvh
    blender -b --python-exit-code 1 --python mpcm_cli.py -- bake IN.blend -o OUT.blend

Loads this folder as the package ``mpcm`` and hands the arguments (those after ``--``
when run inside Blender) to ``cli.main``.
"""

import importlib.util
import sys
from pathlib import Path


def _load_package():
    root = Path(__file__).resolve().parent
    name = "mpcm"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, root / "__init__.py",
                                                      submodule_search_locations=[str(root)])
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    return importlib.import_module(f"{name}.cli")


if __name__ == "__main__":
    args = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
    sys.exit(_load_package().main(args))
