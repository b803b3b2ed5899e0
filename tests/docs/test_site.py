"""The site builds with --strict, and each env id's page agrees with its registration."""

import html
import inspect
import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "docs" / "hooks"))

import gymnasium as gym  # noqa: E402
import vsgym_docs  # noqa: E402  (docs/hooks, the generator of the env pages)
from gymnasium.envs.registration import load_env_creator  # noqa: E402

import vsgym.envs  # noqa: E402


def page_text(path: Path) -> str:
    """The visible text of a built page's article, whitespace collapsed."""
    source = path.read_text(encoding="utf-8")
    article = source[source.index("<article") : source.index("</article>")]
    text = html.unescape(re.sub(r"<[^>]+>", " ", article))
    return " ".join(text.split())


def squash(text: str) -> str:
    return " ".join(text.replace("``", "").split())


@pytest.mark.parametrize("env_id", vsgym.envs.ENV_IDS)
def test_env_page_agrees_with_spec_spaces_and_docstring(site, env_id):
    page = site / Path(vsgym_docs.env_page_path(env_id)).with_suffix("") / "index.html"
    text = page_text(page)
    spec = gym.spec(env_id)
    cls = load_env_creator(spec.entry_point)
    env = gym.make(env_id)
    try:
        spaces = (str(env.action_space), str(env.observation_space))
    finally:
        env.close()
    assert text.startswith(f"{env_id} ")  # the page's title
    assert f"entry point {spec.entry_point}" in text
    assert f"max_episode_steps {spec.max_episode_steps}" in text
    for key, value in spec.kwargs.items():
        assert f"{key}={value!r}" in text
    assert f"action space {spaces[0]}" in text
    assert f"observation space (default arguments) {spaces[1]}" in text
    # the class docstring, rendered: its summary line and every bold section heading
    doc = inspect.getdoc(cls)
    assert squash(doc.splitlines()[0]) in text
    sections = vsgym_docs.docstring_sections(cls)
    assert len(sections) >= 3, sections  # an env docstring is its spec
    for heading in sections:
        assert heading in text, heading
    assert "Version history" in text


def test_every_env_id_is_in_the_nav_and_the_overview(site):
    index = (site / "envs" / "index.html").read_text(encoding="utf-8")
    for env_id in vsgym.envs.ENV_IDS:
        name = env_id.split("/", 1)[1]
        assert f'href="../{name}/"' in index or f'href="{name}/"' in index, env_id


def test_reproduction_pages_show_their_figures(site):
    # every figure a page names is in the site next to it (a renamed figure breaks here)
    pages = list((ROOT / "docs").rglob("*.md"))
    figures = set()
    for md in pages:
        for target in re.findall(r"!\[[^\]]*\]\(([^)]+\.png)\)", md.read_text(encoding="utf-8")):
            resolved = (md.parent / target).resolve()
            assert resolved.is_file(), (md, target)
            figures.add(resolved.relative_to(ROOT / "docs"))
    assert len(figures) >= 10
    for fig in figures:
        assert (site / fig).is_file(), fig


def test_api_reference_covers_every_public_module(site):
    text = page_text(site / "api" / "envs" / "index.html")
    for module in ("vsgym.envs.servo_env", "vsgym.envs.task", "vsgym.envs.wrappers"):
        assert module in text
    assert "ServoEnv" in text and "ObservationLayout" in text
    controllers = page_text(site / "api" / "controllers" / "index.html")
    assert "vsgym.controllers.ibvs" in controllers and "IBVS" in controllers


def test_indented_docstring_lists_become_markdown_lists_and_sections_stay():
    from griffe_lists import markdown_lists

    doc = "**Reward**, per step:\n    - a: one\n      more\n    - b: two\nText.\n\nArgs:\n    x: y."
    assert markdown_lists(doc) == (
        "**Reward**, per step:\n\n- a: one\n  more\n- b: two\n\nText.\n\nArgs:\n    x: y."
    )
    closing = "Terms:\n    - a: one\n    - b: two\n    No term is c.\nNext."
    assert markdown_lists(closing) == "Terms:\n\n- a: one\n- b: two\n\nNo term is c.\nNext."
