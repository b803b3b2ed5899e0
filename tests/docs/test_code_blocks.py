"""Every code block of the README (and of the getting-started and package pages) runs.

Python blocks run as written, a page's blocks in order in one fresh interpreter (they
build on each other, as a reader runs them), in an empty folder; the Python blocks of
the usage and environment pages run too. Bash
blocks run line by line (continuations joined, comments dropped) in an empty folder
with the venv's `vsgym` on the PATH, except the commands of ``CHEAP``, which would run
the test suite inside itself or install packages: each has a named stand-in that
checks what can be checked cheaply. A new or changed command in a block is run as
written, so the pages cannot drift from what works.
"""

import importlib.metadata
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent
FENCE = re.compile(r"^```(\w*)\n(.*?)^```", re.S | re.M)
PAGES = ("README.md", "docs/getting-started.md", "docs/pypi.md")
PYTHON_PAGES = PAGES + ("docs/usage.md", "docs/envs/index.md")
EXTRAS = set(importlib.metadata.metadata("vsgym").get_all("Provides-Extra"))


def blocks(page):
    """(language, code) of each fenced block of a page, outside blockquotes."""
    text = (ROOT / page).read_text(encoding="utf-8")
    return [(lang, code) for lang, code in FENCE.findall(text)]


def commands(code):
    """The commands of a bash block: continuations joined, comments and blanks dropped."""
    joined = code.replace("\\\n", " ")
    out = []
    for line in joined.splitlines():
        line = line.split(" #", 1)[0].strip() if not line.lstrip().startswith("#") else ""
        if line:
            out.append(" ".join(line.split()))
    return out


def run(cmd, cwd, timeout=600):
    env = dict(os.environ, PATH=f"{BIN}{os.pathsep}{os.environ['PATH']}", MPLBACKEND="Agg")
    proc = subprocess.run(
        cmd, shell=True, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout
    )
    assert proc.returncode == 0, f"{cmd}\n{proc.stdout[-2000:]}\n{proc.stderr[-4000:]}"
    return proc.stdout


def make_demo(tmp_path):
    # the demo's own recipe (not its venv bootstrap), run for real into an empty folder
    recipe = run("make --no-print-directory -n -o .venv/.envs demo", ROOT)  # nested in make test
    assert recipe.count(".venv/bin/vsgym") == 2, recipe
    run(recipe.replace(".venv/bin/", f"{BIN}/"), tmp_path)
    assert (tmp_path / "runs/demo/summary.json").is_file()
    assert (tmp_path / "runs/demo/fisheye.mp4").stat().st_size > 10_000
    assert (tmp_path / "runs/demo/freecam/summary.json").is_file()


def make_test(tmp_path):
    # running the suite inside itself is out; its recipe is ruff and pytest
    recipe = run("make --no-print-directory -n -o .venv/.dev test", ROOT)
    assert ".venv/bin/ruff check ." in recipe and ".venv/bin/pytest" in recipe, recipe


def pip_install(cmd):
    # an install needs the package index: the stand-in checks each named extra exists
    for extra_set in re.findall(r"\[([\w,]+)\]", cmd):
        for extra in extra_set.split(","):
            assert extra in EXTRAS, (cmd, extra)
    if "torch==" in cmd:
        assert "--index-url https://download.pytorch.org/whl/cpu" in cmd, cmd


CHEAP = {"make demo": make_demo, "make test": make_test}


def _bash_cases():
    seen = set()  # a command on several pages runs once
    for page in PAGES:
        for i, (lang, code) in enumerate(blocks(page)):
            if lang == "bash":
                for cmd in commands(code):
                    if cmd not in seen:
                        seen.add(cmd)
                        yield pytest.param(cmd, id=f"{page}:{i}:{cmd[:40]}")


def _python_cases():
    for page in PYTHON_PAGES:
        code = "\n".join(code for lang, code in blocks(page) if lang == "python")
        if code:
            yield pytest.param(code, id=page)


def test_the_pages_only_have_runnable_or_plain_text_blocks():
    for page in PAGES:
        langs = {lang for lang, _ in blocks(page)}
        assert langs <= {"python", "bash", "text", "yaml"}, (page, langs)
    readme = [lang for lang, _ in blocks("README.md")]
    assert readme.count("bash") >= 2 and readme.count("python") >= 1


@pytest.mark.parametrize("cmd", list(_bash_cases()))
def test_bash_command_runs(cmd, tmp_path):
    if cmd in CHEAP:
        CHEAP[cmd](tmp_path)
        return
    if cmd.startswith("python3 -m venv"):
        run(cmd.split("&&")[0], tmp_path)  # the venv itself is cheap to make
        assert (tmp_path / ".venv/bin/python").exists()
    if shlex.split(cmd)[0] == "pip" or "pip install" in cmd:
        pip_install(cmd)
    elif not cmd.startswith("python3 -m venv"):
        assert shlex.split(cmd)[0] == "vsgym", f"add a stand-in for {cmd!r} to CHEAP"
        run(cmd, tmp_path)


@pytest.mark.parametrize("code", list(_python_cases()))
def test_python_block_runs(code, tmp_path):
    run(f"{shlex.quote(sys.executable)} -c {shlex.quote(code)}", tmp_path)


def test_readme_links_point_at_files():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    targets = re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", text)
    local = [t for t in targets if not re.match(r"https?://", t)]
    assert local, "the landing page links into the docs"
    for target in local:
        assert (ROOT / target).exists(), target
    assert len(text.splitlines()) <= 250  # a landing page, the rest is on the site


def test_module_qualified_id_needs_no_import_of_vsgym_envs(tmp_path):
    code = (
        "import sys\n"
        "import gymnasium as gym\n"
        "assert 'vsgym.envs' not in sys.modules\n"
        "env = gym.make('vsgym.envs:vsgym/PinholeServo-v0')\n"
        "assert 'vsgym.envs' in sys.modules\n"
        "obs, info = env.reset(seed=0)\n"
        "assert env.observation_space.contains(obs)\n"
        "print(env.spec.id)\n"
        "env.close()\n"
    )
    out = run(f"{shlex.quote(sys.executable)} -c {shlex.quote(code)}", tmp_path)
    assert out.strip().splitlines()[-1] == "vsgym/PinholeServo-v0"
