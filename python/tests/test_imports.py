"""The import contract (python/.importlinter, import-linter): `corral.train` above the model
tools (`evaluate`, `export`) above the environments, nothing below importing training,
`corral.analysis` and `corral.train` apart, layers inside `corral.train`, and no import
circle between the siblings of any package. And that the check fails where it should: on
copies of the package with the circles the training code once had put back."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

PY = Path(__file__).resolve().parents[1]
CONFIG = PY / ".importlinter"


def lint(config: Path, path: Path) -> subprocess.CompletedProcess:
    """`lint-imports --config CONFIG` in a fresh interpreter that finds the packages in `path`."""
    code = ("import sys; from importlinter.cli import lint_imports; "
            f"sys.exit(lint_imports(config_filename={str(config)!r}, no_cache=True, no_logo=True))")
    return subprocess.run([sys.executable, "-c", code], cwd=path, env={"PYTHONPATH": str(path), "PATH": "/usr/bin:/bin"},
                          capture_output=True, text=True, timeout=60)


def test_the_package_keeps_its_import_contracts():
    r = lint(CONFIG, PY)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "3 kept, 0 broken" in r.stdout, r.stdout


def copy_of_corral(tmp_path: Path) -> Path:
    """The package's Python files (not the extension: the check reads sources only) under `tmp_path`."""
    shutil.copytree(PY / "corral", tmp_path / "corral", ignore=lambda d, names: [n for n in names if not (n.endswith(".py") or Path(d, n).is_dir())] + ["__pycache__"])
    return tmp_path


@pytest.mark.parametrize("module, line, broken", [
    # The three circles before corral.train: envs <-> sb3, ensemble <-> train_v2, rllib <-> throughput.
    ("envs.py", "from .train.sb3 import Sb3VecEnv", ["corral layers", "acyclic siblings"]),
    ("train/nets.py", "from .ensemble import member", ["corral.train layers", "acyclic siblings"]),
    ("train/rllib.py", "from .throughput import measure", ["corral.train layers", "acyclic siblings"]),
    # Analysis using training.
    ("analysis/__init__.py", "from ..train import runs", ["corral layers"]),
])
def test_an_import_against_the_contract_fails_the_check(tmp_path, module, line, broken):
    root = copy_of_corral(tmp_path)
    f = root / "corral" / module
    # A lazy import, inside a function, as the old circles were: it counts all the same.
    f.write_text(f.read_text() + f"\n\ndef _lazy():\n    {line}\n")
    r = lint(CONFIG, root)
    assert r.returncode == 1, r.stdout + r.stderr
    assert {name for name in ("corral layers", "corral.train layers", "acyclic siblings") if f"\n{name} BROKEN" in r.stdout} == set(broken), r.stdout


def test_a_circle_in_any_package_is_found(tmp_path):
    """The acyclic check on a tiny package of two modules that import each other (one lazily)."""
    pkg = tmp_path / "circ"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from . import b\n")
    (pkg / "b.py").write_text("def f():\n    from . import a\n")
    config = tmp_path / ".importlinter"
    config.write_text("[importlinter]\nroot_packages =\n    circ\n\n[importlinter:contract:c]\nname = no circles\ntype = acyclic_siblings\nancestors =\n    circ\n")
    r = lint(config, tmp_path)
    assert r.returncode == 1 and "\nno circles BROKEN" in r.stdout, r.stdout
    (pkg / "b.py").write_text("def f():\n    pass\n")
    assert lint(config, tmp_path).returncode == 0
