"""The hot path compiled: the per-tick modules of every role built by Cython, loaded only while fresh.

The cluster on 2 cores is CPU-bound, and a role's main loop runs every tick on caches its 32
neighbours have just emptied, where interpreted Python pays most (docs/performance.md, "The hot path").  The
modules in `HOT` are compiled from their unchanged sources into `native_dir()` (`make` does it;
`python -m tasknet.build_native`), one extension per module and a manifest with the SHA-256 of the
source each was built from.  `install()` (called by the entry point, deploy/__main__.entry,
and by the benchmarks) puts a finder in front of the import system that loads a
module's extension only while its source still has that hash: an edited module is imported from its
source at once, never from a stale build.  The same source
runs either way (Cython compiles Python semantics; `annotation_typing` is off, so a type hint
never changes behaviour), and `TASKNET_PURE=1` switches the extensions off.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.abc
import importlib.machinery
import importlib.util
import json
import os
import sys
from pathlib import Path

# the modules (under tasknet.) a role runs every tick
HOT = ("bus.keys", "bus.wire", "bus.codec", "bus.session", "bus.runtime", "bus.links", "bus.impair", "bus.records",
       "bus.clock", "bus.recovery", "bus.telemetry", "bus.counters", "bus.health", "bus.tokens", "bus.control_actions",
       "bus.goings", "agents.inbox", "agents.process", "agents.rejoin", "agents.reports",
       "center.process", "center.inbox", "center.pace", "center.failover", "center.late", "center.certificate",
       "plant.process", "model.law", "model.estimator", "model.reference", "model.switching",
       "deploy.launch.recorder")
MANIFEST = "manifest.json"
CHECKOUT = Path(__file__).resolve().parent.parent


def native_dir() -> Path:
    """Where the extensions live: $TASKNET_NATIVE_DIR, else build/native in a checkout, else the user's cache."""
    if os.environ.get("TASKNET_NATIVE_DIR"):
        return Path(os.environ["TASKNET_NATIVE_DIR"])
    if (CHECKOUT / "pyproject.toml").is_file():
        return CHECKOUT / "build" / "native"
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "tasknet" / "native"


def source_of(name: str) -> Path:
    """The source file of tasknet.<name>, in a checkout or an installed package alike."""
    package, _, module = ("tasknet." + name).rpartition(".")
    for where in importlib.import_module(package).__path__:
        if (Path(where) / (module + ".py")).is_file():
            return Path(where) / (module + ".py")
    raise FileNotFoundError(f"no source for tasknet.{name}")


def source_hash(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _abi() -> str:
    return sys.implementation.cache_tag + "-" + sys.platform


def read_manifest(where: Path) -> dict:
    try:
        manifest = json.loads((where / MANIFEST).read_text())
    except (OSError, ValueError):
        return {}
    return manifest.get("modules", {}) if manifest.get("abi") == _abi() else {}


class _FreshExtensions(importlib.abc.MetaPathFinder):
    """tasknet.<module> from its extension while the source is the one it was built from."""

    def __init__(self, where: Path, built: dict) -> None:
        self.where, self.built = where, built

    def find_spec(self, fullname: str, path: object = None,
                  target: object = None) -> importlib.machinery.ModuleSpec | None:
        name = fullname.removeprefix("tasknet.")
        entry = self.built.get(name) if name != fullname else None
        if entry is None:
            return None
        ext = self.where / entry["file"]
        try:
            if not ext.is_file() or source_hash(source_of(name)) != entry["sha256"]:
                return None
        except OSError:
            return None
        loader = importlib.machinery.ExtensionFileLoader(fullname, str(ext))
        return importlib.util.spec_from_file_location(fullname, ext, loader=loader)


def _finder() -> _FreshExtensions | None:
    """The finder in use, else a new one over what is built (not installed); None when pure or nothing is built."""
    if os.environ.get("TASKNET_PURE") == "1":
        return None
    for finder in sys.meta_path:
        if isinstance(finder, _FreshExtensions):
            return finder
    where = native_dir()
    built = {name: entry for name, entry in read_manifest(where).items() if name in HOT}
    return _FreshExtensions(where, built) if built else None


def install() -> _FreshExtensions | None:
    """Put the finder in front of the import system (once); None when pure or nothing is built."""
    finder = _finder()
    if finder is not None and finder not in sys.meta_path:
        sys.meta_path.insert(0, finder)
    return finder


def fresh_modules() -> list[str]:
    """The HOT modules whose extension is fresh (what `install()` imports compiled), without installing."""
    finder = _finder()
    if finder is None:
        return []
    fresh = []
    for name, entry in finder.built.items():
        try:
            if (finder.where / entry["file"]).is_file() and source_hash(source_of(name)) == entry["sha256"]:
                fresh.append(name)
        except OSError:
            pass
    return sorted(fresh)


def status() -> str:
    """One phrase for a run's header: how much of the hot path runs compiled."""
    if os.environ.get("TASKNET_PURE") == "1":
        return "hot path interpreted (TASKNET_PURE=1)"
    n = len(fresh_modules())
    if n == 0:
        return "hot path interpreted (not built: make native)"
    return f"hot path compiled ({n} of {len(HOT)} modules)"


def compiled_modules() -> list[str]:
    """The modules of tasknet imported from an extension in this process."""
    return sorted(name for name in HOT if getattr(sys.modules.get("tasknet." + name), "__file__", "")
                  .endswith(tuple(importlib.machinery.EXTENSION_SUFFIXES)))


def build(where: Path | None = None, jobs: int = 2, modules: tuple[str, ...] = HOT) -> int:
    """Compile every one of `modules` whose source changed since its build; the number compiled."""
    import shutil
    import tempfile

    from Cython.Build import cythonize
    from setuptools import Distribution, Extension

    where = where or native_dir()
    where.mkdir(parents=True, exist_ok=True)
    built = read_manifest(where)
    todo = {name: source_hash(source_of(name)) for name in modules}
    todo = {name: digest for name, digest in todo.items()
            if built.get(name, {}).get("sha256") != digest or not (where / built[name]["file"]).is_file()}
    if todo:
        with tempfile.TemporaryDirectory() as tmp:
            # (-g0 -O1 after the interpreter's -g -O3: 32 modules in 68 s, not 184, on 2 cores; a tick as fast,
            # bench/ab.sh against -O3 over 6 rounds: geometric mean 1.02, 57.4 against 58.5 ms CPU a tick)
            exts = [Extension("tasknet." + name, [str(source_of(name))], extra_compile_args=["-g0", "-O1"])
                    for name in todo]
            exts = cythonize(exts, build_dir=tmp, quiet=True, nthreads=jobs, compiler_directives={
                "language_level": 3, "binding": True, "annotation_typing": False})
            cwd = os.getcwd()
            os.chdir(tmp)   # away from pyproject.toml: setuptools would read it as this build's config
            try:
                dist = Distribution({"name": "tasknet-native", "ext_modules": exts,
                                     "script_args": ["-q", "build_ext", "--build-lib", tmp + "/lib",
                                                     "--build-temp", tmp + "/obj", "-j", str(jobs)]})
                dist.parse_command_line()
                dist.run_commands()
            finally:
                os.chdir(cwd)
            for name, digest in todo.items():
                out = next((Path(tmp) / "lib" / "tasknet" / Path(*name.split(".")[:-1])).glob(
                    name.rsplit(".", 1)[-1] + ".*.so"))
                file = name + out.name[out.name.index("."):]
                shutil.copyfile(out, where / (file + ".new"))
                os.replace(where / (file + ".new"), where / file)   # a running process keeps its old one
                built[name] = {"file": file, "sha256": digest}
    (where / MANIFEST).write_text(json.dumps({"abi": _abi(), "modules": built}, indent=1, sort_keys=True))
    return len(todo)
