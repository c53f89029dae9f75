"""Package hygiene: what `pip install ./python` (no extras) gives, the extras, the lazy
imports, and the maturin configuration next to the workspace build."""

import ast
import re
import subprocess
import sys
import tomllib
from importlib.metadata import packages_distributions
from pathlib import Path

import pytest
from packaging.requirements import Requirement

ROOT = Path(__file__).resolve().parents[2]
PY = ROOT / "python"
PACKAGE = PY / "corral"
PYPROJECT = tomllib.loads((PY / "pyproject.toml").read_text())

# What only the extras bring: none of it may be needed to import or run the environments.
HEAVY = ["torch", "stable_baselines3", "sb3_contrib", "pandas", "matplotlib", "scipy", "tqdm", "onnx", "onnxruntime", "onnxscript", "tensorboard", "similaritymeasures", "ray"]


def python(code: str) -> subprocess.CompletedProcess:
    """`code` in a fresh interpreter that finds `corral` in python/, as scripts/test runs pytest."""
    return subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, env={"PYTHONPATH": str(PY), "OMP_NUM_THREADS": "1", "PATH": "/usr/bin:/bin"},
        capture_output=True, text=True, timeout=120,
    )


def test_importing_corral_and_its_envs_imports_no_training_or_analysis_library():
    r = python(f"""
import sys
import corral, corral.envs
import gymnasium
from corral.envs import HerdingEnv, HerdingParallelEnv
env = gymnasium.make("corral/Herding-v0", time_limit_s=5.0)
env.reset(seed=0)
env.step(0)
par = HerdingParallelEnv(time_limit_s=5.0)
par.reset(seed=0)
par.step({{"herder_0": 0, "herder_1": 0}})
corral.envs.HerdingEnv  # attribute access too
import corral.train, corral.train.__main__, corral.train.throughput  # the training package and its entry point, as such
loaded = sorted({{m.split(".")[0] for m in sys.modules}} & set({HEAVY!r}))
assert not loaded, f"imported: {{loaded}}"
from corral.train.sb3 import Sb3VecEnv  # asked for: now SB3 (and torch) are imported
assert "stable_baselines3" in sys.modules and "torch" in sys.modules
print("ok")
""")
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr


def test_the_environments_run_with_only_the_base_install():
    # As after `pip install ./python`: every module of the extras made unimportable.
    r = python(f"""
import importlib.abc, sys
HEAVY = set({HEAVY!r})
class NotInstalled(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path, target=None):
        if name.split(".")[0] in HEAVY:
            raise ModuleNotFoundError(f"No module named {{name!r}}", name=name)
sys.meta_path.insert(0, NotInstalled())
import gymnasium
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import parallel_api_test
env = gymnasium.make("corral:corral/Herding-v0", time_limit_s=10.0)  # imports corral itself
check_env(env.unwrapped, skip_render_check=True)
import corral
from corral.envs import HerdingParallelEnv
parallel_api_test(HerdingParallelEnv(time_limit_s=10.0), num_cycles=100)
rows = corral.run_trials(["sca", "sca"], conditions="random:2:5", time_limit_s=5.0)
assert len(rows) == 2
import corral.train.throughput
from corral.train.__main__ import main
try:
    main(["--help"])
except SystemExit as e:
    assert e.code == 0, e
try:
    from corral.train.sb3 import Sb3VecEnv
except ModuleNotFoundError as e:
    assert e.name == "stable_baselines3", e
else:
    raise AssertionError("Sb3VecEnv without stable-baselines3")
try:
    import corral.train.rllib
except ModuleNotFoundError as e:
    assert e.name == "ray", e
else:
    raise AssertionError("corral.train.rllib without ray")
print("ok")
""")
    assert r.returncode == 0 and r.stdout.strip().endswith("ok"), r.stderr


def test_gymnasium_make_works_in_a_fresh_interpreter():
    # Registered by `import corral`; `corral:` makes gymnasium import it first.
    r = python("""
import gymnasium
assert "corral/Herding-v0" not in gymnasium.registry
env = gymnasium.make("corral:corral/Herding-v0", partner="sca", conditions="C")
assert type(env.unwrapped).__name__ == "HerdingEnv"
import corral, importlib
importlib.reload(corral)  # registering again is a no-op, not a second spec
print(len([k for k in gymnasium.registry if k.startswith("corral/")]))
""")
    assert r.returncode == 0 and r.stdout.split() == ["2"], r.stderr  # corral/Herding-v0 and corral/HerdingEvents-v0


def _name(req: str) -> str:
    return re.sub(r"[-_.]+", "-", Requirement(req).name).lower()


def _declared() -> dict[str, set[str]]:
    project = PYPROJECT["project"]
    out = {"base": {_name(r) for r in project["dependencies"]}}
    out |= {extra: {_name(r) for r in reqs} for extra, reqs in project["optional-dependencies"].items()}
    return out


def test_the_base_install_is_the_environments_and_the_extras_the_rest():
    d = _declared()
    assert d["base"] == {"numpy", "gymnasium", "pettingzoo"}
    assert {"torch", "stable-baselines3", "sb3-contrib", "onnx", "onnxruntime", "tqdm", "tensorboard"} <= d["train"]
    assert {"pandas", "matplotlib", "scipy", "similaritymeasures"} <= d["analysis"]
    assert "pytest" in d["test"]
    # RLlib only in its own extra (used with [train], whose export and checks it shares).
    assert d["rllib"] == {"ray"} and not {"ray"} & (d["base"] | d["train"] | d["analysis"] | d["test"])
    assert "rllib" in {x.lower() for r in PYPROJECT["project"]["optional-dependencies"]["rllib"] for x in Requirement(r).extras}


def _imports(files) -> set[str]:
    """Top-level third-party modules imported anywhere in `files` (function-level imports too)."""
    names = set()
    for f in files:
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.Import):
                names |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
    return {n for n in names if n not in sys.stdlib_module_names and n not in {"corral", "conftest", "__future__"}}


@pytest.mark.parametrize(
    "files, extras",
    [
        (["__init__.py", "envs.py", "train/__init__.py", "train/__main__.py", "train/options.py", "train/runs.py"], []),
        (["export.py", "evaluate.py", *(f"train/{m}.py" for m in ("curves", "dagger", "distill_ensemble", "ensemble", "nets", "ppo_v1", "retime",
                                                                  "sb3", "selection", "teacher_noise"))], ["train"]),
        (["train/rllib.py", "train/throughput.py"], ["train", "rllib"]),
        (["analysis"], ["analysis"]),
        (["../tests"], ["train", "rllib", "analysis", "test"]),
    ],
)
def test_every_imported_library_is_declared(files, extras):
    paths = [p for f in files for p in ((PACKAGE / f).rglob("*.py") if (PACKAGE / f).is_dir() else [PACKAGE / f])]
    assert paths
    d = _declared()
    allowed = d["base"].union(*(d[e] for e in extras))
    dists = packages_distributions()
    missing = {}
    for module in _imports(paths):
        names = {re.sub(r"[-_.]+", "-", n).lower() for n in dists.get(module, [module])}
        if not names & allowed:
            missing[module] = sorted(names)
    if "test" in extras:
        missing.pop("packaging", None)  # pytest's own dependency
    assert not missing, f"imported by {files} but not in {['base', *extras]}: {missing}"


def test_requirements_txt_pins_every_declared_package_within_its_bounds():
    # scripts/test installs python/requirements.txt (it builds the extension itself, so it
    # cannot `pip install './python[train,analysis,test]'`): the pins must be the extras.
    pins = {}
    for line in (PY / "requirements.txt").read_text().splitlines():
        line = line.split("#")[0].strip()
        if line:
            name, version = line.split("==")
            pins[_name(name)] = version
    declared = set().union(*_declared().values())
    assert declared - set(pins) == set(), "declared but not pinned"
    assert set(pins) - declared == {"maturin"}, "pinned but declared nowhere (maturin builds the package)"
    project = PYPROJECT["project"]
    for req in [*project["dependencies"], *(r for reqs in project["optional-dependencies"].values() for r in reqs)]:
        r = Requirement(req)
        assert r.specifier.contains(pins[_name(req)]), f"requirements.txt pins {r.name}=={pins[_name(req)]} outside {req}"
    build = Requirement(PYPROJECT["build-system"]["requires"][0])
    assert build.specifier.contains(pins["maturin"])


def test_maturin_builds_what_the_workspace_builds():
    # The same crate, profile and features as `cargo build --workspace --release` in
    # scripts/test, but for the crate's one default feature, `onnx` (tract), which a pip
    # install leaves off (docs/training.md, "Building the extension": what cargo still
    # resolves differently, and the build with ONNX).
    m = PYPROJECT["tool"]["maturin"]
    cargo = tomllib.loads((PY / m["manifest-path"]).read_text())
    workspace = tomllib.loads((ROOT / "Cargo.toml").read_text())
    assert "python" in workspace["workspace"]["members"] and (PY / m["manifest-path"]).resolve() == PY / "Cargo.toml"
    assert m["module-name"] == f"corral.{cargo['lib']['name']}" and cargo["lib"]["crate-type"] == ["cdylib"]
    assert m["profile"] == "release" and "release" in workspace["profile"]
    assert "cargo build --workspace --release" in (ROOT / "scripts" / "test").read_text()
    for feature in m.get("features", []):
        dep, _, feat = feature.partition("/")
        assert feat in cargo["dependencies"][dep]["features"], f"{feature}: enable it in python/Cargo.toml, where the workspace build sees it"
    assert not m.get("all-features") and m.get("no-default-features") is True and m.get("strip") is True
    assert cargo["features"]["default"] == ["onnx"] and cargo["features"]["onnx"] == ["corral-sim/onnx"], "the only difference is tract"
    assert "onnx" not in cargo["dependencies"]["corral-sim"].get("features", []), "else pip would build tract anyway"
