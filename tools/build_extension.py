"""Build the installable MPCM Bake extension: one zip per platform, each with its SciPy wheel.

    ./mpcm build                          # every platform into dist/
    ./mpcm build --platform linux-x64     # just one (repeat the option for more)

A platform the pinned SciPy publishes no wheel for (windows-arm64 with SciPy 1.15.3, see
``FIRST_SCIPY``) is left out with a note; asking for it is refused with the reason.

Blender ships numpy but not SciPy, so every archive bundles the SciPy wheel (the version
pinned in ``requirements-dev.txt``, CPython 3.11 as both Blender 4.5 and 5.0 embed) for
its platform. Wheels are fetched once with ``pip download`` into ``build/wheels/`` and
reused. The repository's manifest is never edited: a staging copy gets ``wheels`` and
``platforms``, then Blender's own extension tool (``blender_ext.py`` from the bpy wheel)
builds it with ``--split-platforms`` and validates every archive. Finally each archive's
file list is checked: runtime modules in, development files out.

Exit codes: 0 built, 1 build or check failed, 2 bad arguments, 3 a wheel could not be
downloaded (the index is unreachable or has no such wheel).
"""

from __future__ import annotations

import argparse
import importlib.util
import re
import shutil
import subprocess
import sys
import tempfile
import time
import tomllib
import zipfile
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MANIFEST = "blender_manifest.toml"
LICENSE = "LICENSE"  # the GPL-3.0 text the manifest's licence names: every zip ships it
PYTHON_VERSION = "3.11"  # the CPython embedded by Blender 4.5 LTS and 5.0
WHEELS_DIR = "wheels"  # inside the archive

# Blender platform -> pip platform tag. pip picks the newest wheel whose tag is not newer
# than the one given, so these are the oldest systems the bundled wheel must run on
# (SciPy 1.15 has no macOS arm64 wheel older than macOS 12; Blender itself needs 11.2).
PLATFORM_TAGS = {
    "linux-x64": "manylinux2014_x86_64",
    "windows-x64": "win_amd64",
    "windows-arm64": "win_arm64",  # Blender ships Windows on ARM since 4.4
    "macos-arm64": "macosx_12_0_arm64",
    "macos-x64": "macosx_10_13_x86_64",
}
# The first SciPy with a CPython 3.11 wheel for a platform, where that is newer than some
# pins: SciPy publishes no win_arm64 wheel before the 1.16 series (1.15.3 has none; 1.16.2
# is the oldest pip finds). A platform the pinned SciPy has no wheel for gets no zip,
# and the build says why; moving the pin (requirements-dev*.txt) past it builds the zip.
FIRST_SCIPY = {"windows-arm64": "1.16.2"}

# Development-only entries that must never reach an archive: folders (any path under
# them) and top-level files.
FORBIDDEN_FOLDERS = (
    "tests/", "sample_scenes/", "benchmarks/", "tools/", "dist/", "build/", "out/",
    ".venv", ".git", ".ci/",
)
FORBIDDEN_FILE = re.compile(r"^(mpcm|pytest\.ini|requirements-dev.*\.txt)$")
# Folders whose Python files are not part of the runtime (so need not be in the archive);
# hidden ones (.venv, .git, .ci) are skipped as hidden.
DEV_FOLDERS = {folder.rstrip("/") for folder in FORBIDDEN_FOLDERS if not folder.startswith(".")}
# Top-level entries not even copied to the staging folder (big, or build output).
STAGING_SKIP = {".git", "build", "dist", "out", ".pytest_cache"}


def unavailable(platform: str, scipy: str) -> str | None:
    """Why ``platform`` gets no zip with SciPy ``scipy`` (no wheel exists), or None if it can be built."""
    first = FIRST_SCIPY.get(platform)
    if first is None or _version_tuple(scipy) >= _version_tuple(first):
        return None
    return (f"no {platform} zip: SciPy {scipy} (pinned in requirements-dev.txt) has no CPython "
            f"{PYTHON_VERSION} {PLATFORM_TAGS[platform]} wheel; the first is SciPy {first} (see README)")


class BuildError(Exception):
    """A build step failed; ``code`` is the process exit code to use."""

    def __init__(self, message: str, code: int = 1):
        super().__init__(message)
        self.code = code


@dataclass
class Built:
    platform: str
    path: Path
    size: int


def pinned_version(package: str, requirements: Path = ROOT / "requirements-dev.txt") -> str:
    """The ``==`` pin of ``package`` in a requirements file."""
    pattern = re.compile(rf"^\s*{re.escape(package)}\s*==\s*([^\s#;]+)", re.IGNORECASE)
    for line in requirements.read_text(encoding="utf-8").splitlines():
        if match := pattern.match(line):
            return match.group(1)
    raise BuildError(f"{requirements.name} pins no version of {package} (expected '{package}==X.Y.Z')")


def blender_tools() -> tuple[Path, Path]:
    """``blender_ext.py`` and Blender's list of valid tags, from the installed bpy wheel."""
    spec = importlib.util.find_spec("bpy")
    if spec is None or not spec.submodule_search_locations:
        raise BuildError("the bpy module is not installed in this Python (run through ./mpcm build)")
    for bpy_dir in map(Path, spec.submodule_search_locations):
        for scripts in sorted(bpy_dir.glob("*/scripts")):
            tool = scripts / "addons_core" / "bl_pkg" / "cli" / "blender_ext.py"
            tags = scripts / "modules" / "_bpy_internal" / "extensions" / "tags.py"
            if tool.is_file():
                return tool, tags
    raise BuildError("Blender's extension tool blender_ext.py was not found in the bpy module")


def fetch_wheel(package: str, version: str, platform: str, cache: Path) -> Path:
    """The cached wheel of ``package==version`` for a Blender platform, downloading it once."""
    folder = cache / platform
    pattern = f"{package}-{version}-*.whl"
    if found := sorted(folder.glob(pattern)):
        return found[-1]
    folder.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=folder, prefix=".download-") as scratch:
        command = [
            sys.executable, "-m", "pip", "download", f"{package}=={version}",
            "--only-binary=:all:", "--no-deps", "--disable-pip-version-check", "--quiet",
            "--platform", PLATFORM_TAGS[platform], "--python-version", PYTHON_VERSION,
            "--implementation", "cp", "--dest", scratch,
        ]
        run = subprocess.run(command, capture_output=True, text=True)
        wheels = sorted(Path(scratch).glob(pattern))
        if run.returncode != 0 or not wheels:
            errors = [line.strip() for line in run.stderr.splitlines()
                      if line.strip() and "is ignored" not in line]
            network = [line for line in errors if re.search(r"connect|fetch url|timed out|resolve", line, re.I)]
            why = (network or errors or ["pip saved no wheel"])[-1]
            if "from versions: none" in run.stderr and not network:
                why += " (no release listed at all: is the package index reachable?)"
            raise BuildError(
                f"could not download {package}=={version} for {platform} "
                f"({PLATFORM_TAGS[platform]}, cp311): {why}", code=3)
        # Move into place only when complete, so an interrupted download leaves no wheel.
        return Path(shutil.move(str(wheels[-1]), folder / wheels[-1].name))


def _version_tuple(text: str) -> tuple[int, ...]:
    return tuple(int(part) for part in re.findall(r"\d+", text)[:3])


def _satisfies(version: str, specifier: str) -> bool:
    """Whether ``version`` meets a comma-separated specifier such as ``>=1.23.5,<2.5``."""
    have = _version_tuple(version)
    checks = {">=": lambda a, b: a >= b, "<=": lambda a, b: a <= b, "==": lambda a, b: a == b,
              "!=": lambda a, b: a != b, ">": lambda a, b: a > b, "<": lambda a, b: a < b}
    for clause in filter(None, (part.strip() for part in specifier.split(","))):
        operator = re.match(r"(>=|<=|==|!=|>|<)", clause)
        if operator is None or not checks[operator.group(1)](have, _version_tuple(clause[operator.end():])):
            return False
    return True


def check_numpy_compatible(wheel: Path, numpy_version: str) -> str:
    """Fail unless the wheel accepts the numpy Blender ships; return the wheel's requirement."""
    with zipfile.ZipFile(wheel) as archive:
        metadata_name = next(n for n in archive.namelist() if n.endswith(".dist-info/METADATA"))
        metadata = archive.read(metadata_name).decode("utf-8")
    requirement = next((m.group(1).strip() for m in re.finditer(
        r"^Requires-Dist:\s*numpy(?![\w.-])\s*([^;\n]*)", metadata, re.MULTILINE)), "")
    requirement = requirement.strip("()")
    if not _satisfies(numpy_version, requirement):
        raise BuildError(f"{wheel.name} needs numpy {requirement}, but Blender ships numpy {numpy_version}")
    return requirement or "any"


def read_manifest(path: Path) -> dict:
    """The repository's manifest, which must leave ``wheels`` and ``platforms`` to the build."""
    try:
        manifest = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as error:
        raise BuildError(f"{path.name} is not valid TOML: {error}") from None
    if declared := [key for key in ("wheels", "platforms") if key in manifest]:
        raise BuildError(f"{path.name} declares {' and '.join(declared)}; leave them out, the build adds them")
    return manifest


def stage(source: Path, staging: Path, wheels: list[Path], platforms: list[str]) -> None:
    """Copy the extension to ``staging`` and declare the wheels and platforms in its manifest."""
    def skipped(folder: str, names: list[str]) -> list[str]:
        top = Path(folder) == source
        return [n for n in names if n == "__pycache__" or top and (n in STAGING_SKIP or n.startswith(".venv"))]

    shutil.copytree(source, staging, ignore=skipped)
    (staging / WHEELS_DIR).mkdir()
    for wheel in wheels:
        shutil.copy2(wheel, staging / WHEELS_DIR / wheel.name)
    manifest = staging / MANIFEST
    lines = manifest.read_text(encoding="utf-8").splitlines(keepends=True)
    # Top-level keys must precede the first [table] of the TOML file.
    first_table = next((i for i, line in enumerate(lines) if line.lstrip().startswith("[")), len(lines))
    declared = [
        "# Added by tools/build_extension.py for this build only.\n",
        "platforms = [{}]\n".format(", ".join(f'"{p}"' for p in platforms)),
        "wheels = [{}]\n".format(", ".join(f'"./{WHEELS_DIR}/{w.name}"' for w in wheels)),
        "\n",
    ]
    manifest.write_text("".join(lines[:first_table] + declared + lines[first_table:]), encoding="utf-8")
    parsed = tomllib.loads(manifest.read_text(encoding="utf-8"))
    if parsed.get("platforms") != platforms or len(parsed.get("wheels", ())) != len(wheels):
        raise BuildError("the staged manifest did not take the wheels and platforms (is its TOML unusual?)")


def run_blender_ext(tool: Path, args: list[str]) -> None:
    """Run a ``blender_ext.py`` sub-command; raise with its error lines if it fails."""
    run = subprocess.run([sys.executable, str(tool), *args], capture_output=True, text=True)
    if run.returncode != 0:
        lines = [line.strip() for line in (run.stdout + run.stderr).splitlines() if line.strip()]
        errors = [line for line in lines if "error" in line.lower()] or lines[-3:]
        raise BuildError(f"blender_ext {args[0]} failed: " + " | ".join(errors))


def runtime_files(source: Path = ROOT) -> set[str]:
    """Archive paths that must ship: the manifest, the licence and every Python file of the add-on."""
    wanted = {MANIFEST, LICENSE}
    for path in source.rglob("*.py"):
        relative = path.relative_to(source)
        top = relative.parts[0]
        if top in DEV_FOLDERS or top.startswith(".") or "__pycache__" in relative.parts:
            continue
        wanted.add(relative.as_posix())
    return wanted


def check_archive(path: Path, platform: str, wheel: Path, required: set[str]) -> None:
    """The archive has the runtime files and its platform's wheel, and nothing for development."""
    with zipfile.ZipFile(path) as archive:
        names = archive.namelist()
        manifest = tomllib.loads(archive.read(MANIFEST).decode("utf-8"))
    stray = sorted(n for n in names if n.startswith(FORBIDDEN_FOLDERS) or FORBIDDEN_FILE.match(n))
    if stray:
        raise BuildError(f"{path.name} contains development files: {', '.join(stray[:5])}")
    if missing := sorted(required - set(names)):
        raise BuildError(f"{path.name} lacks runtime files: {', '.join(missing[:5])}")
    bundled = sorted(n for n in names if n.startswith(WHEELS_DIR + "/"))
    if bundled != [f"{WHEELS_DIR}/{wheel.name}"]:
        raise BuildError(f"{path.name} bundles {bundled}, expected only {WHEELS_DIR}/{wheel.name}")
    generated = manifest.get("build", {}).get("generated", {})
    if generated.get("platforms") != [platform]:
        raise BuildError(f"{path.name} declares platforms {generated.get('platforms')}, expected [{platform!r}]")


def build(platforms: list[str], output: Path, cache: Path, source: Path = ROOT) -> list[Built]:
    """Build, validate and check one archive per platform; return them in platform order."""
    tool, tags = blender_tools()
    scipy = pinned_version("scipy")
    if reasons := [why for p in platforms if (why := unavailable(p, scipy))]:
        raise BuildError("; ".join(reasons), code=2)
    wheels = {p: fetch_wheel("scipy", scipy, p, cache) for p in platforms}
    # Every Blender leg (requirements-dev*.txt) tests the SciPy that ships, with the numpy
    # that Blender ships; the bundled wheels must accept each of those numpy versions.
    for requirements in sorted(source.glob("requirements-dev*.txt")):
        if pinned_version("scipy", requirements) != scipy:
            raise BuildError(f"{requirements.name} pins another scipy than requirements-dev.txt ({scipy})")
        numpy = pinned_version("numpy", requirements)
        for wheel in wheels.values():
            check_numpy_compatible(wheel, numpy)
    manifest = read_manifest(source / MANIFEST)
    paths = {p: output / f"{manifest['id']}-{manifest['version']}-{p.replace('-', '_')}.zip" for p in platforms}
    output.mkdir(parents=True, exist_ok=True)
    scratch_root = source / "build"
    scratch_root.mkdir(exist_ok=True)
    try:
        with tempfile.TemporaryDirectory(dir=scratch_root, prefix="staging-") as scratch:
            staging = Path(scratch) / "mpcm"
            stage(source, staging, [wheels[p] for p in platforms], platforms)
            run_blender_ext(tool, ["build", "--source-dir", str(staging), "--output-dir", str(output),
                                   "--split-platforms", f"--valid-tags={tags}"])
        required = runtime_files(source)
        for platform, path in paths.items():
            if not path.is_file():
                raise BuildError(f"blender_ext build reported success but wrote no {path.name}")
            run_blender_ext(tool, ["validate", str(path), f"--valid-tags={tags}"])
            check_archive(path, platform, wheels[platform], required)
    except BaseException:
        for path in paths.values():  # dist/ never keeps an archive that did not pass every check
            path.unlink(missing_ok=True)
        raise
    return [Built(p, path, path.stat().st_size) for p, path in paths.items()]


def default_platforms() -> list[str]:
    """Every platform the pinned SciPy has a wheel for; each one left out is named on stderr."""
    scipy = pinned_version("scipy")
    chosen = []
    for platform in PLATFORM_TAGS:
        if (why := unavailable(platform, scipy)) is None:
            chosen.append(platform)
        else:
            print(f"mpcm build: note: {why}", file=sys.stderr)
    return chosen


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="./mpcm build", description="Build the MPCM Bake extension zips (one per platform, "
        "each bundling its SciPy wheel) and validate them with Blender's extension tool.")
    parser.add_argument("--platform", action="append", choices=list(PLATFORM_TAGS),
                        help="build only this platform (repeatable; default: every platform the pinned "
                             "SciPy has a wheel for)")
    parser.add_argument("--output-dir", type=Path, default=ROOT / "dist",
                        help="where the zips go (default: dist/)")
    parser.add_argument("--wheel-cache", type=Path, default=ROOT / "build" / "wheels",
                        help="downloaded wheels are kept here (default: build/wheels/)")
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    started = time.perf_counter()
    try:
        platforms = list(dict.fromkeys(args.platform or default_platforms()))  # keep order, drop repeats
        built = build(platforms, args.output_dir.resolve(), args.wheel_cache.resolve())
    except BuildError as error:
        print(f"mpcm build: {error}", file=sys.stderr)
        return error.code
    except OSError as error:
        print(f"mpcm build: {error.strerror or error}: {error.filename or ''}".rstrip(": "), file=sys.stderr)
        return 1
    for item in built:
        print(f"{item.path}  {item.size / 2**20:.1f} MiB  ({item.platform}, validated)")
    print(f"built {len(built)} archive(s) in {time.perf_counter() - started:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
