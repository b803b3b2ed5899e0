"""The package installs as one `vsgym` namespace, from a wheel as well as editable."""

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

BLOCK_HEAVY = """
import importlib.abc, sys
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] in {'pybullet', 'gymnasium', 'torch', 'stable_baselines3', 'ray'}:
            raise ImportError(f'{name} is blocked in this test')
sys.meta_path.insert(0, Block())
"""


def run_python(code, cwd, env=None):
    return subprocess.run(
        [sys.executable, "-c", code], cwd=cwd, env=env, capture_output=True, text=True, timeout=120
    )


def test_core_and_controllers_import_without_pybullet_gymnasium_torch(tmp_path):
    code = BLOCK_HEAVY + (
        "import vsgym.cameras, vsgym.geometry, vsgym.targets, vsgym.freecam, vsgym.controllers\n"
        "import vsgym.cli, vsgym.plotting, vsgym.parallel\n"
        "vsgym.cli.build_parser()\n"
        "heavy = {'pybullet', 'gymnasium', 'torch', 'ray'} & set(sys.modules)\n"
        "assert not heavy, heavy\n"
        "print('ok')\n"
    )
    proc = run_python(code, tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "ok"


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    out = tmp_path_factory.mktemp("dist")
    proc = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(out), str(ROOT)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    (whl,) = out.glob("vsgym-*.whl")
    return whl


def test_wheel_holds_one_namespace(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")}
    assert tops == {"vsgym"}, tops
    for sub in ("commands", "controllers", "envs", "training"):
        assert f"vsgym/{sub}/__init__.py" in names
    assert "vsgym/py.typed" in names
    # the shipped zoom agent and the record of how it was trained
    assert {"vsgym/envs/models/zoom_agent.zip", "vsgym/envs/models/zoom_agent.json"} <= set(names)
    assert "vsgym/envs/models/zoom_rules.json" in names  # the rules tuned with its budget
    # ZoomTrack: the residual's base rules and the rules tuned with the agents' budget
    assert {
        "vsgym/envs/models/zoom_track_rules.json",
        "vsgym/envs/models/zoom_track_rules_matched.json",
        "vsgym/envs/models/zoom_track_rules_8x40.json",
    } <= set(names)
    for model in ("residual-points-ppo", "rl-ppo"):  # the shipped models and their records
        assert f"vsgym/training/models/{model}.zip" in names
        assert f"vsgym/training/models/{model}.json" in names


def test_wheel_install_imports_outside_the_repo(wheel, tmp_path):
    site = tmp_path / "site"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "--no-deps",
            "-q",
            "--target",
            str(site),
            str(wheel),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert not {"controllers", "envs", "training"} & {p.name for p in site.iterdir()}
    env = dict(os.environ, PYTHONPATH=str(site))
    # drop the editable install's import hook: only the wheel's files may be found
    code = (
        "import sys\n"
        "sys.meta_path = [f for f in sys.meta_path if 'editable' not in type(f).__module__]\n"
        "import vsgym, vsgym.controllers, vsgym.envs, vsgym.training, vsgym.cameras\n"
        f"assert vsgym.controllers.__file__.startswith({str(site)!r}), vsgym.controllers.__file__\n"
        "from vsgym.cli import main\n"
        "print(main(['servo', '--seed', '1']))\n"
    )
    empty = tmp_path / "elsewhere"
    empty.mkdir()
    proc = run_python(code, empty, env)
    assert proc.returncode == 0, proc.stderr
    assert "converged" in proc.stdout


def test_wheel_metadata_has_license_file_classifiers_and_the_single_version(wheel):
    import email

    import vsgym

    z = zipfile.ZipFile(wheel)
    (meta_name,) = [n for n in z.namelist() if n.endswith(".dist-info/METADATA")]
    meta = email.message_from_bytes(z.read(meta_name))
    assert meta["Version"] == vsgym.__version__  # written once, in vsgym/__init__.py
    assert wheel.name.startswith(f"vsgym-{vsgym.__version__}-")
    assert meta["License-Expression"] == "BSD-3-Clause"
    assert meta.get_all("License-File") == ["LICENSE"]
    assert any(n.endswith(".dist-info/licenses/LICENSE") for n in z.namelist())
    classifiers = meta.get_all("Classifier")
    assert "Intended Audience :: Science/Research" in classifiers
    assert "visual servoing" in meta["Keywords"]


def test_citation_file_names_the_version_and_the_reproduced_papers():
    import yaml

    import vsgym

    cff = yaml.safe_load((ROOT / "CITATION.cff").read_text(encoding="utf-8"))
    assert cff["cff-version"] == "1.2.0" and cff["version"] == vsgym.__version__
    titles = " ".join(r["title"] for r in cff["references"])
    assert "invariant visual servoing" in titles and "unified projection model" in titles
    changelog = (ROOT / "CHANGELOG.md").read_text(encoding="utf-8")
    assert "## [Unreleased]" in changelog and f"## [{vsgym.__version__}]" in changelog
