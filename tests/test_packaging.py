"""Packaging: the wheel and the sdist, and the installed `swarm` outside the source tree.

`python -m build` makes the sdist and, from it, the wheel (its default), and a second wheel
straight from the tree; both wheels must hold the same files. The wheel goes into a fresh
virtual environment in a temporary folder with `pip install --no-deps --no-index`, so the
test checks *our* wheel, not the package index: the third-party dependencies come from this
environment, but only the distributions the wheel's `Requires-Dist` asks for (and theirs),
linked into one folder that a `.pth` file adds to the new environment. A runtime import of a
package the wheel does not declare (a test or dev tool, `tests/`, `bench/`) fails there.
The commands run from the temporary folder, so the source tree is not importable; `swarm
up`'s children (`sys.executable -m gcs.cli`) run from the installed package too.

The guide's `pip install .` runs as written in a checkout (a copy of the tree) into another
fresh environment, with --no-deps (the dependencies come as above). Its build is isolated,
as `python -m build`'s: the build backend the project asks for is newer than this
environment's (PEP 639 licence metadata).
"""

from __future__ import annotations

import email
import hashlib
import importlib.metadata
import importlib.util
import json
import os
import shutil
import subprocess
import sys
import tarfile
import tomllib
import zipfile
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

import pytest
from packaging.requirements import Requirement  # pytest and build depend on packaging

pytestmark = [pytest.mark.slow, pytest.mark.timeout(420), pytest.mark.xdist_group("packaging")]

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("gcs", "vehicle_link", "estimator", "sim_vehicle")
#: Where nothing the installed `swarm` imports may come from.
SOURCE_DIRS = tuple(ROOT / name for name in (*PACKAGES, "tests", "bench"))
#: Test and dev tools: none may be a runtime requirement of the wheel.
DEV_ONLY = {"pytest", "hypothesis", "pytest-timeout", "mavproxy", "mavsdk", "build", "ruff",
            "mypy"}  # fmt: skip
#: What is not copied from the tree into the build folder (environments, caches, outputs).
TREE_JUNK = (".git", ".venv", "runs", "build", "dist", "*.egg-info", ".*_cache", ".hypothesis",
             "__pycache__", "*.py[cod]")  # fmt: skip


#: The guide's `pip install .` (tests/test_docs.py checks it starts with the guide's words).
SOURCE_INSTALL = ("install", ".", "--no-deps")


@dataclass(frozen=True)
class Built:
    sdist: Path
    wheel: Path  # built from the sdist
    tree_wheel: Path  # built from the source tree


@dataclass(frozen=True)
class Venv:
    root: Path
    python: Path
    swarm: Path
    site: Path
    cwd: Path  # a folder outside the source tree
    env: dict[str, str]

    def run(self, *argv: str | Path, timeout: float) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [str(a) for a in argv], cwd=self.cwd, env=self.env, capture_output=True,
            text=True, timeout=timeout, check=False,
        )  # fmt: skip


def _check(argv: list[str], timeout: float, cwd: Path | None = None) -> str:
    result = subprocess.run(
        argv, cwd=cwd, capture_output=True, text=True, timeout=timeout, check=False
    )
    assert result.returncode == 0, f"{argv}: {result.stdout[-3000:]}\n{result.stderr[-3000:]}"
    return result.stdout


def _source_files() -> set[str]:
    """The package files of the tree, as paths in a wheel: every module, scenario file and
    file of the web console's page."""
    out = set()
    for package in PACKAGES:
        for path in (ROOT / package).rglob("*"):
            if "__pycache__" in path.parts or not path.is_file():
                continue
            if (
                path.suffix == ".py"
                or path.match("mission/scenarios/*.toml")
                or path.match("web/static/*")
            ):
                out.add(path.relative_to(ROOT).as_posix())
    return out


def _wheel_hashes(wheel: Path) -> dict[str, str]:
    with zipfile.ZipFile(wheel) as zf:
        return {
            name: hashlib.sha256(zf.read(name)).hexdigest()
            for name in zf.namelist()
            if not name.endswith("/RECORD")
        }


def _wheel_metadata(wheel: Path) -> email.message.Message:
    with zipfile.ZipFile(wheel) as zf:
        (name,) = (n for n in zf.namelist() if n.endswith(".dist-info/METADATA"))
        return email.message_from_bytes(zf.read(name))


def _runtime_requirements(wheel: Path) -> list[Requirement]:
    reqs = [Requirement(r) for r in _wheel_metadata(wheel).get_all("Requires-Dist") or []]
    return [r for r in reqs if r.marker is None or r.marker.evaluate({"extra": ""})]


def _dependency_closure(reqs: list[Requirement]) -> list[importlib.metadata.Distribution]:
    """The installed distributions that reqs need, with their own requirements, here."""
    found: dict[str, importlib.metadata.Distribution] = {}
    todo = list(reqs)
    while todo:
        req = todo.pop()
        key = req.name.lower().replace("_", "-")
        if key in found:
            continue
        try:
            dist = importlib.metadata.distribution(req.name)
        except importlib.metadata.PackageNotFoundError:
            pytest.fail(
                f"dependency {req} of the wheel is not installed in this environment "
                f"({sys.prefix}); `make test` reinstalls .venv when pyproject.toml changes"
            )
        assert req.specifier.contains(dist.version, prereleases=True), (
            f"installed {dist.metadata['Name']} {dist.version} does not satisfy {req}"
        )
        found[key] = dist
        extras = {"", *req.extras}
        for text in dist.requires or []:
            sub = Requirement(text)
            if sub.marker is None or any(sub.marker.evaluate({"extra": e}) for e in extras):
                todo.append(sub)
    return list(found.values())


def _link_distributions(dists: list[importlib.metadata.Distribution], into: Path) -> None:
    """Mirror the installed files of dists (as their RECORDs list them) into one folder."""
    for dist in dists:
        files = dist.files
        assert files is not None, f"{dist.metadata['Name']} lists no files (no RECORD)"
        for rel in files:
            parts = PurePosixPath(str(rel)).parts
            if not parts or parts[0] in ("..", "__pycache__") or rel.suffix in (".pyc", ".pth"):
                continue
            source = Path(str(dist.locate_file(rel)))
            target = into.joinpath(*parts)
            if not source.exists() or target.exists():
                continue
            target.parent.mkdir(parents=True, exist_ok=True)
            target.symlink_to(source)


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> Built:
    """The sdist, the wheel built from it, and a wheel built from (a copy of) the tree."""
    if importlib.util.find_spec("build") is None:
        pytest.skip("`build` (in the test extra) makes the wheel and the sdist")
    base = tmp_path_factory.mktemp("packaging")
    tree = _copy_tree(base / "tree")
    build = [sys.executable, "-m", "build"]
    _check([*build, "--outdir", str(base / "dist"), str(tree)], timeout=240)
    _check([*build, "--wheel", "--outdir", str(base / "tree-dist"), str(tree)], timeout=240)
    (sdist,) = (base / "dist").glob("*.tar.gz")
    (wheel,) = (base / "dist").glob("*.whl")
    (tree_wheel,) = (base / "tree-dist").glob("*.whl")
    return Built(sdist, wheel, tree_wheel)


def _copy_tree(into: Path) -> Path:
    """A copy of the source tree without TREE_JUNK, so that a build leaves nothing in it."""
    shutil.copytree(ROOT, into, ignore=shutil.ignore_patterns(*TREE_JUNK), symlinks=True)
    return into


def _fresh_venv(base: Path, install: list[str], reqs: list[Requirement], cwd: Path) -> Venv:
    """A new virtual environment in base, the project installed by `pip INSTALL...` run in
    cwd, and the distributions reqs need linked in."""
    root = base / "venv"
    _check([sys.executable, "-m", "venv", "--without-pip", str(root)], timeout=60)
    python = root / "bin" / "python"
    # the project first, while only the new environment is on the path: nothing to replace
    _check([sys.executable, "-m", "pip", "--python", str(python), *install,
            "--disable-pip-version-check", "--quiet"], timeout=240, cwd=cwd)  # fmt: skip
    site = Path(_check([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()"
                        "['purelib'])"], timeout=30).strip())  # fmt: skip
    deps = base / "deps"
    _link_distributions(_dependency_closure(reqs), deps)
    (site / "zz_swarm_test_dependencies.pth").write_text(f"{deps}\n")
    work = base / "work"
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    env["VIRTUAL_ENV"] = str(root)
    env["PATH"] = f"{root / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    return Venv(root, python, root / "bin" / "swarm", site, work, env)


@pytest.fixture(scope="module")
def venv(built: Built, tmp_path_factory: pytest.TempPathFactory) -> Venv:
    """A fresh virtual environment with the wheel installed and the declared dependencies."""
    base = tmp_path_factory.mktemp("installed")
    install = ["install", "--no-deps", "--no-index", str(built.wheel)]
    return _fresh_venv(base, install, _runtime_requirements(built.wheel), cwd=base)


@pytest.fixture(scope="module")
def source_venv(tmp_path_factory: pytest.TempPathFactory) -> Venv:
    """The guide's `pip install .` in a checkout, into a fresh virtual environment."""
    base = tmp_path_factory.mktemp("pip-install-dot")
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    reqs = [Requirement(r) for r in project["dependencies"]]
    return _fresh_venv(base, list(SOURCE_INSTALL), reqs, cwd=_copy_tree(base / "checkout"))


def test_sdist_holds_what_a_build_needs(built: Built) -> None:
    with tarfile.open(built.sdist) as tf:
        names = {PurePosixPath(n).relative_to(PurePosixPath(n).parts[0]).as_posix()
                 for n in tf.getnames() if len(PurePosixPath(n).parts) > 1}  # fmt: skip
        top = PurePosixPath(tf.getnames()[0]).parts[0]
        license_file = tf.extractfile(f"{top}/LICENSE")
        pkg_info_file = tf.extractfile(f"{top}/PKG-INFO")
        assert license_file is not None and pkg_info_file is not None
        license_text = license_file.read().decode()
        pkg_info = email.message_from_bytes(pkg_info_file.read())
    assert {"pyproject.toml", "README.md", "LICENSE", "PKG-INFO"} <= names
    assert _source_files() <= names
    assert {"tests/procs.py", "tests/test_packaging.py", "bench/common.py"} <= names
    assert not any(n.endswith(".pyc") or n.startswith(".venv/") for n in names)
    assert license_text.startswith("MIT License")
    assert pkg_info["License-Expression"] == "MIT"


def test_wheel_holds_the_packages_and_the_scenarios(built: Built) -> None:
    with zipfile.ZipFile(built.wheel) as zf:
        names = set(zf.namelist())
        (entry_points,) = (n for n in names if n.endswith(".dist-info/entry_points.txt"))
        scripts = zf.read(entry_points).decode()
    packaged = {n for n in names if ".dist-info/" not in n}
    assert packaged == _source_files()
    assert {f"vehicle_link/mission/scenarios/paper-{i}.toml" for i in range(1, 5)} <= packaged
    assert any(n.endswith(".dist-info/licenses/LICENSE") for n in names)
    assert "swarm = gcs.cli:main" in scripts
    runtime = {r.name.lower() for r in _runtime_requirements(built.wheel)}
    assert runtime, "the wheel declares no runtime dependency"
    assert not runtime & DEV_ONLY, f"dev-only packages are runtime requirements: {runtime}"


def test_sdist_builds_the_same_wheel_as_the_tree(built: Built) -> None:
    assert _wheel_hashes(built.wheel) == _wheel_hashes(built.tree_wheel)


def test_installed_package_imports_outside_the_tree(venv: Venv) -> None:
    """Every module of the four packages imports in the new environment, from the wheel,
    with the declared dependencies only; the source tree is nowhere on the path."""
    probe = """
import importlib, importlib.util, json, pkgutil, sys
tops = [importlib.import_module(p) for p in ("gcs", "vehicle_link", "estimator", "sim_vehicle")]
failed = {}
for top in tops:
    for info in pkgutil.walk_packages(top.__path__, top.__name__ + "."):
        try:
            importlib.import_module(info.name)
        except Exception as exc:
            failed[info.name] = repr(exc)
files = {name: getattr(m, "__file__", None) for name, m in sys.modules.items()}
tools = ("pytest", "hypothesis", "MAVProxy", "mavsdk", "build", "tests", "bench")
leaked = [t for t in tools if importlib.util.find_spec(t) is not None]
print(json.dumps({"path": sys.path, "failed": failed, "files": files, "leaked": leaked}))
"""
    result = venv.run(venv.python, "-c", probe, timeout=120)
    assert result.returncode == 0, result.stderr[-3000:]
    report = json.loads(result.stdout)
    assert report["failed"] == {}
    assert report["leaked"] == []  # the test and dev tools of this environment stay out
    assert not [p for p in report["path"] if p and Path(p).resolve().is_relative_to(ROOT)]
    ours = {n: f for n, f in report["files"].items() if n.split(".")[0] in PACKAGES}
    assert len(ours) > 50
    for name, file in ours.items():
        assert file and Path(file).is_relative_to(venv.site), (name, file)
    for name, file in report["files"].items():
        resolved = Path(file).resolve() if file else None
        assert not (resolved and any(resolved.is_relative_to(d) for d in SOURCE_DIRS)), name


def test_installed_swarm_lists_and_simulates(venv: Venv) -> None:
    helped = venv.run(venv.swarm, "--help", timeout=60)
    assert helped.returncode == 0, helped.stderr
    assert "scenarios" in helped.stdout and "up" in helped.stdout

    listed = venv.run(venv.swarm, "scenarios", timeout=60)
    assert listed.returncode == 0, listed.stderr
    for i in range(1, 5):
        assert f"paper-{i}" in listed.stdout

    out = venv.cwd / "sim"
    sim = venv.run(venv.swarm, "sim", "paper-1", "--duration", "5", "--out", out, timeout=120)
    assert sim.returncode == 0, sim.stderr[-3000:]
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["scenario"] == "paper-1" and metrics["n_vehicles"] == 4
    assert (out / "figure.png").stat().st_size > 10_000
    assert (out / "trajectories.npz").is_file()


def test_installed_swarm_up_flies(venv: Venv) -> None:
    """The emulator, the agents and the ground station as children of the installed `swarm`
    (each `sys.executable -m gcs.cli`, the new environment's interpreter)."""
    out = venv.cwd / "up"
    up = venv.run(
        venv.swarm,
        "up",
        "paper-2",
        "--duration",
        "10",
        "--out",
        out,
        "--allow-degraded",
        timeout=240,
    )
    assert up.returncode == 0, up.stderr[-3000:]
    metrics = json.loads(up.stdout)
    assert metrics["scenario"] == "paper-2" and metrics["n_vehicles"] == 4
    assert metrics["target_rmse"] < 1.0
    (folder,) = out.iterdir()
    assert json.loads((folder / "metrics.json").read_text()) == metrics
    assert {p.name for p in (folder / "logs").iterdir()} == {
        "gcs.log", "emulator.log", "agents.log"
    }  # fmt: skip
    assert len(list((folder / "tlogs").glob("vehicle-*.tlog"))) == 4
    assert (folder / "figure.png").stat().st_size > 10_000


def test_pip_install_in_a_checkout_gives_a_working_swarm(source_venv: Venv) -> None:
    """`pip install .` installs the package (not a link to the checkout) and its `swarm`."""
    where = source_venv.run(source_venv.python, "-c", "import gcs; print(gcs.__file__)",
                            timeout=60)  # fmt: skip
    assert where.returncode == 0, where.stderr
    assert Path(where.stdout.strip()).is_relative_to(source_venv.site), where.stdout
    listed = source_venv.run(source_venv.swarm, "scenarios", timeout=60)
    assert listed.returncode == 0, listed.stderr
    assert all(f"paper-{i}" in listed.stdout for i in range(1, 5)), listed.stdout
