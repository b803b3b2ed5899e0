"""The built distribution's metadata: what the package index shows, checked by twine."""

import email
import re
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def dist(tmp_path_factory):
    """A wheel and an sdist built from the working tree (python -m build)."""
    out = tmp_path_factory.mktemp("dist")
    proc = subprocess.run(
        [sys.executable, "-m", "build", "--sdist", "--wheel", "--outdir", str(out), str(ROOT)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return out


def metadata(dist):
    (whl,) = dist.glob("vsgym-*.whl")
    z = zipfile.ZipFile(whl)
    (name,) = [n for n in z.namelist() if n.endswith(".dist-info/METADATA")]
    return email.message_from_bytes(z.read(name))


def test_twine_check_passes_on_wheel_and_sdist(dist):
    files = sorted(str(p) for p in dist.iterdir())
    assert len(files) == 2, files
    proc = subprocess.run(
        [sys.executable, "-m", "twine", "check", "--strict", *files],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert proc.stdout.count("PASSED") == 2, proc.stdout


def test_metadata_shows_license_urls_and_classifiers(dist):
    meta = metadata(dist)
    assert meta["License-Expression"] == "BSD-3-Clause"
    assert meta.get_all("License-File") == ["LICENSE"]
    urls = dict(u.split(", ", 1) for u in meta.get_all("Project-URL"))
    # the open-access records of the reproduced papers (no public repository is known)
    assert urls == {
        "Malis 2003 (HAL)": "https://hal.science/hal-04655116",
        "Malis 2003 (DOI)": "https://doi.org/10.1007/3-540-36224-X_17",
        "Tahri et al. 2010 (HAL)": "https://inria.hal.science/inria-00549098",
    }
    classifiers = meta.get_all("Classifier")
    assert "Programming Language :: Python :: 3.10" in classifiers
    assert "Topic :: Scientific/Engineering :: Artificial Intelligence" in classifiers
    assert "docs" in meta.get_all("Provides-Extra")
    requires = meta.get_all("Requires-Dist")
    assert any(r.startswith("moviepy") and 'extra == "envs"' in r for r in requires)


def test_long_description_has_no_repository_relative_images_or_links(dist):
    meta = metadata(dist)
    assert meta["Description-Content-Type"] == "text/markdown"
    description = meta.get_payload()
    assert description.startswith("# vsgym")
    assert description == (ROOT / "docs" / "pypi.md").read_text(encoding="utf-8")
    # the index renders neither: images and links must be absolute (there are none)
    links = re.findall(r"\]\(([^)]+)\)", description)
    for target in links + re.findall(r'src="([^"]+)"', description):
        assert re.match(r"https://", target), target
    assert "![" not in description
